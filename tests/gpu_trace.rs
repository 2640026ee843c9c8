//! Traversal kernels on the GPU under validation: layout round trip, hits against a brute force,
//! invalid rays, stack overflow detection.

mod common;

use ash::vk;
use glam::Vec3;
use gpu_allocator::MemoryLocation;
use siroh::constants::{NO_HIT, STACK_DEPTH};
use siroh::geom::Aabb;
use siroh::gpu::trace::{DeviceTree, RayBatch, Tracer, Variant};
use siroh::layout::{Child, FlatBvh, GpuNode, GpuRay, GpuTriangle};

fn tri(a: Vec3, b: Vec3, c: Vec3, prim: u32) -> GpuTriangle {
    GpuTriangle {
        v0: a.to_array(),
        prim_id: prim,
        v1: b.to_array(),
        pad1: 0,
        v2: c.to_array(),
        pad2: 0,
    }
}

fn ray(o: Vec3, d: Vec3, tmin: f32, tmax: f32) -> GpuRay {
    GpuRay {
        origin: o.to_array(),
        tmin,
        dir: d.to_array(),
        tmax,
    }
}

use common::Lcg;

fn bounds(t: &GpuTriangle) -> Aabb {
    Aabb::from_points(&[Vec3::from(t.v0), Vec3::from(t.v1), Vec3::from(t.v2)])
}

/// A one-node tree: every triangle in the left leaf, the right child empty.
fn one_leaf(tris: Vec<GpuTriangle>) -> FlatBvh {
    let b = tris.iter().fold(Aabb::EMPTY, |b, t| b.union(bounds(t)));
    let n = GpuNode::new(
        b,
        Child::Leaf {
            first: 0,
            count: tris.len() as u32,
        },
        Aabb::EMPTY,
        Child::Leaf { first: 0, count: 0 },
    );
    FlatBvh {
        nodes: vec![n],
        triangles: tris,
    }
}

#[test]
fn layout_round_trips_through_the_glsl_decoders() {
    common::validated(|gpu| {
        let mut rng = Lcg(7);
        let tris: Vec<GpuTriangle> = (0..37)
            .map(|i| tri(rng.v(), rng.v(), rng.v(), 1000 + i))
            .collect();
        let b = Aabb::new(Vec3::new(-1.0, -2.0, -3.0), Vec3::new(4.0, 5.0, 6.0));
        let nodes = vec![
            GpuNode::new(
                b,
                Child::Inner(1),
                Aabb::EMPTY,
                Child::Leaf { first: 5, count: 3 },
            ),
            GpuNode::new(
                b,
                Child::Leaf {
                    first: 0x7FFF_FFFF,
                    count: 1,
                },
                b,
                Child::Inner(0),
            ),
        ];
        let rays: Vec<GpuRay> = (0..19)
            .map(|i| ray(rng.v(), rng.v(), i as f32, f32::INFINITY))
            .collect();
        let usage = vk::BufferUsageFlags::STORAGE_BUFFER;
        let nb = gpu.upload("rt nodes", &nodes, usage).unwrap();
        let tb = gpu.upload("rt tris", &tris, usage).unwrap();
        let rb = gpu.upload("rt rays", &rays, usage).unwrap();
        let words = nodes.len() * 16 + tris.len() * 12 + rays.len() * 8;
        let out = gpu
            .buffer(
                "rt out",
                words as u64 * 4,
                usage | vk::BufferUsageFlags::TRANSFER_SRC,
                MemoryLocation::GpuOnly,
            )
            .unwrap();
        let k = gpu.kernel("layout_roundtrip", "base", 4, 12).unwrap();
        let set = k.bind(&[&nb, &tb, &rb, &out]).unwrap();
        let push: Vec<u8> = [nodes.len() as u32, tris.len() as u32, rays.len() as u32]
            .iter()
            .flat_map(|w| w.to_ne_bytes())
            .collect();
        gpu.run("roundtrip", |r| {
            r.dispatch(&k, &set, &push, [1, 1, 1]);
            Ok(())
        })
        .unwrap();
        let got: Vec<u32> = gpu.download(&out, words).unwrap();
        let mut want: Vec<u32> = bytemuck::cast_slice(&nodes).to_vec();
        want.extend_from_slice(bytemuck::cast_slice(&tris));
        want.extend_from_slice(bytemuck::cast_slice(&rays));
        assert_eq!(got, want);
    });
}

/// f64 brute force: nearest hit (t, prim), ties towards the lower prim; Moller-Trumbore in f64 with
/// no epsilon (only used on well-conditioned random rays here).
fn brute_force(tris: &[GpuTriangle], r: &GpuRay) -> Option<(f64, u32)> {
    let o = Vec3::from(r.origin).as_dvec3();
    let d = Vec3::from(r.dir).as_dvec3();
    let mut best: Option<(f64, u32)> = None;
    for t in tris {
        let (a, b, c) = (
            Vec3::from(t.v0).as_dvec3(),
            Vec3::from(t.v1).as_dvec3(),
            Vec3::from(t.v2).as_dvec3(),
        );
        let (e1, e2) = (b - a, c - a);
        let p = d.cross(e2);
        let det = e1.dot(p);
        if det == 0.0 {
            continue;
        }
        let s = o - a;
        let u = s.dot(p) / det;
        let q = s.cross(e1);
        let v = d.dot(q) / det;
        let tt = e2.dot(q) / det;
        if u < 0.0 || v < 0.0 || u + v > 1.0 || tt < r.tmin as f64 || tt > r.tmax as f64 {
            continue;
        }
        if best.is_none_or(|(bt, bp)| tt < bt || (tt == bt && t.prim_id < bp)) {
            best = Some((tt, t.prim_id));
        }
    }
    best
}

#[test]
fn closest_and_any_hit_match_brute_force_on_random_triangles() {
    common::validated(|gpu| {
        let mut rng = Lcg(42);
        let tris: Vec<GpuTriangle> = (0..300)
            .map(|i| {
                let c = rng.v() * 10.0;
                tri(c, c + (rng.v() - 0.5) * 3.0, c + (rng.v() - 0.5) * 3.0, i)
            })
            .collect();
        let rays: Vec<GpuRay> = (0..4000)
            .map(|_| {
                let o = rng.v() * 10.0;
                let d = (rng.v() - 0.5).normalize_or(Vec3::X);
                ray(o, d, 0.0, f32::INFINITY)
            })
            .collect();
        let flat = one_leaf(tris.clone());
        let tracer = Tracer::new(
            gpu,
            &[
                Variant::closest(true),
                Variant::closest(false),
                Variant::any(false),
            ],
            2,
        )
        .unwrap();
        let tree = DeviceTree::upload(gpu, "random", &flat).unwrap();
        let mut batch = RayBatch::new(gpu, rays.len() as u32).unwrap();
        batch.upload(gpu, &rays).unwrap();
        let set = tracer.bind(&tree, &batch).unwrap();

        let (ns, status) = tracer
            .trace(gpu, &set, &batch, Variant::closest(true))
            .unwrap();
        assert!(ns > 0.0);
        assert_eq!(status.overflowed, 0);
        assert_eq!(status.invalid, 0);
        let hits = batch.hits(gpu).unwrap();
        let counters = batch.counters(gpu).unwrap();
        let mut hit_count = 0;
        for (i, (r, h)) in rays.iter().zip(&hits).enumerate() {
            let want = brute_force(&tris, r);
            match want {
                None => assert_eq!(
                    h.prim_id, NO_HIT,
                    "ray {i}: GPU hit {h:?}, brute force none"
                ),
                Some((t, p)) => {
                    hit_count += 1;
                    let tie = ((h.t as f64) - t).abs() <= 1e-5 * t.max(1.0);
                    assert!(
                        h.prim_id == p || tie,
                        "ray {i}: GPU {h:?}, brute force ({t}, {p})"
                    );
                    assert!(
                        ((h.t as f64) - t).abs() <= 1e-4 * t.max(1.0),
                        "ray {i}: t {} vs {t}",
                        h.t
                    );
                }
            }
            // One node, and every triangle of its leaf is tested (no early exit for closest hit).
            assert_eq!(counters[i], [1, tris.len() as u32], "ray {i}");
        }
        assert!(
            hit_count > 1000,
            "only {hit_count} hits: the test scene is too sparse to mean much"
        );

        // Without counters: same hits.
        tracer
            .trace(gpu, &set, &batch, Variant::closest(false))
            .unwrap();
        assert_eq!(batch.hits(gpu).unwrap(), hits);
        // Any hit: occlusion agrees with closest hit.
        tracer
            .trace(gpu, &set, &batch, Variant::any(false))
            .unwrap();
        let any = batch.hits(gpu).unwrap();
        for (i, (a, c)) in any.iter().zip(&hits).enumerate() {
            assert_eq!(a.prim_id == NO_HIT, c.prim_id == NO_HIT, "ray {i}");
        }
    });
}

#[test]
fn invalid_rays_are_clean_misses() {
    common::validated(|gpu| {
        let t = tri(
            Vec3::new(-1.0, -1.0, 1.0),
            Vec3::new(1.0, -1.0, 1.0),
            Vec3::new(0.0, 1.0, 1.0),
            0,
        );
        let flat = one_leaf(vec![t]);
        let nan = f32::NAN;
        let inf = f32::INFINITY;
        let z = Vec3::Z;
        let rays = vec![
            ray(Vec3::ZERO, z, 0.0, inf),                        // valid, hits
            ray(Vec3::new(nan, 0.0, 0.0), z, 0.0, inf),          // NaN origin
            ray(Vec3::ZERO, Vec3::new(0.0, nan, 1.0), 0.0, inf), // NaN direction
            ray(Vec3::ZERO, Vec3::new(0.0, 0.0, inf), 0.0, inf), // infinite direction
            ray(Vec3::ZERO, Vec3::ZERO, 0.0, inf),               // zero direction
            ray(Vec3::ZERO, z, 2.0, 1.0),                        // tmin > tmax
            ray(Vec3::ZERO, z, nan, inf),                        // NaN tmin
            ray(Vec3::ZERO, z, 0.0, nan),                        // NaN tmax
            ray(Vec3::ZERO, z, 0.0, 0.5),                        // valid, stops short: miss
            ray(Vec3::ZERO, z, 0.0, 1.0),                        // valid, hit exactly at tmax
            ray(Vec3::new(0.0, 0.0, 2.0), z, 0.0, inf), // valid, triangle behind the origin
        ];
        let tracer = Tracer::new(gpu, &[Variant::closest(false)], 2).unwrap();
        let tree = DeviceTree::upload(gpu, "one", &flat).unwrap();
        let mut batch = RayBatch::new(gpu, rays.len() as u32).unwrap();
        batch.upload(gpu, &rays).unwrap();
        let set = tracer.bind(&tree, &batch).unwrap();
        let (_, status) = tracer
            .trace(gpu, &set, &batch, Variant::closest(false))
            .unwrap();
        assert_eq!(status.invalid, 7, "{status:?}");
        let hits = batch.hits(gpu).unwrap();
        let hit: Vec<bool> = hits.iter().map(|h| h.prim_id != NO_HIT).collect();
        assert_eq!(
            hit,
            [true, false, false, false, false, false, false, false, false, true, false]
        );
        assert_eq!(hits[0].t, 1.0);
        assert!(hits[1].t.is_infinite());
    });
}

#[test]
fn stack_overflow_is_detected_not_silent() {
    common::validated(|gpu| {
        // A chain deeper than the stack where every node's two children overlap the ray: each level
        // pushes one entry, so traversal must overflow.
        let depth = STACK_DEPTH as usize + 8;
        let t = tri(
            Vec3::new(-1.0, -1.0, 1.0),
            Vec3::new(1.0, -1.0, 1.0),
            Vec3::new(0.0, 1.0, 1.0),
            0,
        );
        let b = bounds(&t);
        let mut nodes = Vec::new();
        for i in 0..depth {
            let next = if i + 1 < depth {
                Child::Inner(i as u32 + 1)
            } else {
                Child::Leaf { first: 0, count: 1 }
            };
            nodes.push(GpuNode::new(b, next, b, Child::Leaf { first: 0, count: 1 }));
        }
        let flat = FlatBvh {
            nodes,
            triangles: vec![t],
        };
        let tracer = Tracer::new(gpu, &[Variant::closest(false)], 2).unwrap();
        let tree = DeviceTree::upload(gpu, "deep", &flat).unwrap();
        let rays = vec![
            ray(Vec3::new(0.0, 0.0, -1.0), Vec3::Z, 0.0, f32::INFINITY),
            ray(Vec3::new(5.0, 5.0, -1.0), Vec3::Z, 0.0, f32::INFINITY),
        ];
        let mut batch = RayBatch::new(gpu, 2).unwrap();
        batch.upload(gpu, &rays).unwrap();
        let set = tracer.bind(&tree, &batch).unwrap();
        let (_, status) = tracer
            .trace(gpu, &set, &batch, Variant::closest(false))
            .unwrap();
        assert_eq!(status.overflowed, 1, "{status:?}");
        assert_eq!(status.first_overflow, 0);
    });
}

#[test]
fn gpu_primary_rays_match_the_cpu_generator() {
    common::validated(|gpu| {
        use siroh::gpu::trace::PrimaryRaygen;
        let scene = siroh::scene::load("room", None, Default::default()).unwrap();
        let (w, h) = (37u32, 23u32);
        let raygen = PrimaryRaygen::new(gpu).unwrap();
        let mut batch = RayBatch::new(gpu, w * h).unwrap();
        let set = raygen.bind(&batch).unwrap();
        for frame in [0, 5] {
            let cam = scene.camera(frame, 16);
            raygen.generate(gpu, &set, &mut batch, &cam, w, h).unwrap();
            let got = batch.rays(gpu).unwrap();
            let want = siroh::rays::primary(&cam, w, h);
            assert_eq!(got.len(), want.len());
            for (i, (g, c)) in got.iter().zip(&want).enumerate() {
                assert_eq!(Vec3::from(g.origin), c.origin, "ray {i}");
                assert_eq!((g.tmin, g.tmax), (c.tmin, c.tmax), "ray {i}");
                let err = (Vec3::from(g.dir) - c.dir).length();
                assert!(err < 1e-6, "ray {i}: dir {:?} vs {:?}", g.dir, c.dir);
            }
        }
    });
}

#[test]
fn gpu_spawned_secondary_rays_match_the_cpu_generators() {
    // The room as it is, and scaled by 1e10 (6e10 across, inside the loader's ±6.9e10; cells 1e10):
    // there a floor triangle's |normal|² overflows f32, and the GPU spawner's normal was 0.
    for factor in [1.0f32, 1e10] {
        spawned_rays_match(factor);
    }
}

fn spawned_rays_match(factor: f32) {
    common::validated(|gpu| {
        use siroh::gpu::spawn::{SecondaryRaygen, SpawnSpec};
        use siroh::gpu::trace::PrimaryRaygen;
        use siroh::rays::{HitBuffer, RayKind};
        let mut scene = siroh::scene::load("room", None, Default::default()).unwrap();
        for t in &mut scene.triangles {
            for v in &mut t.v {
                *v *= factor;
            }
        }
        scene.light.position *= factor;
        let mut camera = scene.camera(2, 16);
        camera.position *= factor;
        camera.look_at *= factor;
        let bounds = scene.bounds();
        let flat = siroh::bvh::build_triangles(&scene.triangles, &Default::default())
            .unwrap()
            .flatten(&scene.triangles);
        let (w, h) = (48u32, 32u32);
        let tracer = Tracer::new(gpu, &[Variant::closest(false)], 2).unwrap();
        let tree = DeviceTree::upload(gpu, "room", &flat).unwrap();
        let raygen = PrimaryRaygen::new(gpu).unwrap();
        let mut primary = RayBatch::new(gpu, w * h).unwrap();
        let rg = raygen.bind(&primary).unwrap();
        raygen
            .generate(gpu, &rg, &mut primary, &camera, w, h)
            .unwrap();
        let set = tracer.bind(&tree, &primary).unwrap();
        tracer
            .trace(gpu, &set, &primary, Variant::closest(false))
            .unwrap();
        let prays: Vec<siroh::geom::Ray> = primary
            .rays(gpu)
            .unwrap()
            .into_iter()
            .map(Into::into)
            .collect();
        let phits = primary.hits(gpu).unwrap();
        let hb = HitBuffer::from_hits(&prays, &phits, &scene.triangles);
        assert!(
            hb.points.len() > (w * h) as usize / 2,
            "too few primary hits"
        );
        let k = 3;
        let spawner = SecondaryRaygen::new(gpu, &scene.triangles, w * h).unwrap();
        let mut out = RayBatch::new(gpu, w * h * k).unwrap();
        let sset = spawner.bind(&primary, &out).unwrap();
        let dist = siroh::rays::default_ao_distance(&bounds);
        for kind in [
            RayKind::Shadow,
            RayKind::Diffuse,
            RayKind::Ao,
            RayKind::Interior,
            RayKind::Exterior,
        ] {
            let spec = SpawnSpec {
                kind,
                light: scene.light.position,
                seed: 77,
                ao_rays: k,
                ao_distance: dist,
                bounds,
                count: w * h,
            };
            let n = spawner
                .generate(gpu, &sset, &primary, &mut out, &spec)
                .unwrap();
            let got = out.rays(gpu).unwrap();
            let want = match kind {
                RayKind::Shadow => siroh::rays::shadow(&hb.as_hits(), &scene.light),
                RayKind::Diffuse => {
                    // Every diffuse ray leaves on the side its primary ray came from (the normal,
                    // in f64, turned against the incoming ray): at 1e10 the CPU's normal fell back
                    // to the incoming direction and the GPU's was 0.
                    let rays = siroh::rays::diffuse(&hb.as_hits(), 77);
                    for (i, r) in rays.iter().enumerate() {
                        let n = hb.normals[i].as_dvec3();
                        let inc = hb.incoming[i].as_dvec3();
                        let facing = if n.dot(inc) > 0.0 { -n } else { n };
                        assert!(
                            r.dir.as_dvec3().dot(facing) > 0.0,
                            "scale {factor} diffuse ray {i} leaves into the surface"
                        );
                    }
                    rays
                }
                RayKind::Interior => siroh::rays::interior(&bounds, (w * h) as usize, 77),
                RayKind::Exterior => siroh::rays::exterior(&bounds, (w * h) as usize, 77),
                _ => siroh::rays::ao(&hb.as_hits(), k, dist, 77),
            };
            assert_eq!(n as usize, want.len(), "{kind}");
            for (i, (g, c)) in got.iter().zip(&want).enumerate() {
                let scale = c.origin.abs().max_element().max(1.0);
                assert!(
                    (Vec3::from(g.origin) - c.origin).length() <= 1e-5 * scale,
                    "{kind} ray {i}: origin {:?} vs {:?}",
                    g.origin,
                    c.origin
                );
                assert!(
                    (Vec3::from(g.dir) - c.dir).length() <= 1e-4,
                    "scale {factor} {kind} ray {i}: dir {:?} vs {:?}",
                    g.dir,
                    c.dir
                );
                assert_eq!(g.tmin, c.tmin);
                assert!(
                    g.tmax == c.tmax || (g.tmax - c.tmax).abs() <= 1e-5 * c.tmax.abs(),
                    "{kind} ray {i}: tmax {} vs {}",
                    g.tmax,
                    c.tmax
                );
            }
        }
    });
}

/// The division probe of `siroh validate` runs under validation and reports every pair; lavapipe
/// (llvmpipe) divides correctly rounded, as the CPU does, so there its counters must match exactly.
#[test]
fn division_probe_reports_how_the_device_rounds() {
    common::validated(|gpu| {
        use siroh::gpu::rounding::{probe_division, PROBE_PAIRS};
        let p = probe_division(gpu).unwrap();
        assert_eq!(p.pairs, PROBE_PAIRS);
        assert!(p.reciprocal_differences <= p.pairs && p.quotient_differences <= p.pairs);
        if gpu.info().name.contains("llvmpipe") {
            assert!(p.exact(), "{p:?}");
        }
    });
}
