//! The numerical-stability hard cases of SPEC §5 (issue 6), on the GPU (every test under the
//! validation layer) and on the CPU reference, compared per ray with `siroh::agreement` and, where
//! the case is about correctness, with the f64 brute force. Each test states the behaviour it
//! expects. CPU-only variants that already live in `src/trace/tests.rs` (octahedron leaks, the unit
//! cube with ±0 directions, the far fan) are not repeated; this file adds the GPU side, the jittered
//! icosphere at the origin and far from it, and the cases that had no test.

mod common;

use glam::{DVec3, Vec3};
use siroh::accuracy::graze;
use siroh::accuracy::meshes::jittered_sphere;
use siroh::accuracy::speed_error::{leak_cases, sphere_case};
use siroh::agreement::{compare, Agreement, DEFAULT_REL_TOL};
use siroh::bvh::{build, build_triangles, BuildConfig, BvhError, Heuristic, SplitSearch};
use siroh::constants::NO_HIT;
use siroh::geom::{Aabb, Ray, Triangle};
use siroh::gpu::trace::{DeviceTree, RayBatch, TraceStatus, Tracer, TriangleTest, Variant};
use siroh::gpu::Gpu;
use siroh::layout::{Child, FlatBvh, GpuHit, GpuNode, GpuTriangle};
use siroh::rays::{self, rng::random_f32};
use siroh::scene::{self, LoadOptions, SceneError};
use siroh::trace::{
    brute_closest_f64, trace_any_all, trace_closest, trace_closest_all, triangles_of, TraceResult,
    TriTest,
};

/// Rays from inside each closed mesh: at least 10^6, so a leak rate is "per million".
const INSIDE_RAYS: usize = 1 << 20;

fn flat(tris: &[Triangle], cfg: &BuildConfig) -> FlatBvh {
    build_triangles(tris, cfg)
        .expect("hard-case scene builds")
        .flatten(tris)
}

fn mt() -> Variant {
    Variant {
        test: TriangleTest::MollerTrumbore,
        ..Variant::closest(false)
    }
}

/// Trace `rays` through `tree` on the GPU with variant `v` (prepared in `tracer`).
fn gpu_trace(
    gpu: &Gpu,
    tracer: &Tracer,
    tree: &FlatBvh,
    rays: &[Ray],
    v: Variant,
) -> (Vec<GpuHit>, TraceStatus) {
    let dev = DeviceTree::upload(gpu, "hard case", tree).unwrap();
    let mut batch = RayBatch::new(gpu, rays.len() as u32).unwrap();
    batch.upload(gpu, &rays::to_gpu(rays)).unwrap();
    let set = tracer.bind(&dev, &batch).unwrap();
    let (_, status) = tracer.trace(gpu, &set, &batch, v).unwrap();
    assert_eq!(status.overflowed, 0, "{v:?}: stack overflow {status:?}");
    (batch.hits(gpu).unwrap(), status)
}

fn hits_of(cpu: &[TraceResult]) -> Vec<GpuHit> {
    cpu.iter().map(|r| r.hit).collect()
}

/// The f64 brute force's answer for every ray, as hits (t rounded to f32).
fn brute_all(tree: &FlatBvh, rays: &[Ray]) -> Vec<GpuHit> {
    use rayon::prelude::*;
    let tris = triangles_of(tree);
    rays.par_iter()
        .map(|r| brute_closest_f64(&tris, r).to_gpu_hit())
        .collect()
}

/// GPU = CPU per ray (same primitive or an equal-t tie), the counters excluded; where the device's
/// division is not correctly rounded, on all but at most the fraction of rays `siroh validate`
/// allows (README, "What validate demands"; none on lavapipe).
fn assert_same(dev: &Gpu, what: &str, gpu: &[GpuHit], cpu: &[GpuHit]) -> Agreement {
    let a = compare(gpu, cpu, DEFAULT_REL_TOL);
    let allowed = if common::division_exact(dev) {
        0
    } else {
        (siroh::cli::validate::COUNTER_MAX_DIFF_FRACTION * a.rays as f64) as usize
    };
    assert!(
        a.mismatches <= allowed,
        "{what}: GPU against CPU ({allowed} mismatches allowed on this device): {a:?}"
    );
    a
}

/// The watertight kernel's builds this device runs, each with its CPU reference's triangle test:
/// f32 (what every timing run traces) and, with shaderFloat64, the double-precision fallback.
fn watertight_builds(gpu: &Gpu) -> Vec<(bool, TriTest)> {
    let mut builds = vec![(false, TriTest::Watertight)];
    if gpu.info().shader_float64 {
        builds.push((true, TriTest::WatertightFp64));
    }
    builds
}

/// Closest hits of `rays` through `tracer`'s watertight kernel, asserted equal per ray to the CPU
/// reference with triangle test `test`. With the f32 test, the quantized kernel (`--kernel
/// quantized`, its boxes rounded outwards) is asserted to give the same hits on the same tree.
fn gpu_equals_cpu(
    what: &str,
    gpu: &Gpu,
    tracer: &Tracer,
    tree: &FlatBvh,
    rays: &[Ray],
    test: TriTest,
) -> Vec<GpuHit> {
    let (hits, _) = gpu_trace(gpu, tracer, tree, rays, Variant::closest(false));
    let cpu = hits_of(&siroh::trace::trace_all_ref(
        tree,
        rays,
        false,
        siroh::trace::Traversal::Ordered,
        test,
    ));
    assert_same(gpu, what, &hits, &cpu);
    if test == TriTest::Watertight {
        let q = siroh::gpu::trace::KernelChoice::Quantized
            .variant(siroh::gpu::trace::Query::Closest, false);
        let qtracer = Tracer::with_fp64(gpu, &[q], 2, false).unwrap();
        let quantized = siroh::qbvh::quantize(tree).unwrap();
        let dev = DeviceTree::upload_quantized(gpu, "hard case", tree, Some(&quantized)).unwrap();
        let mut batch = RayBatch::new(gpu, rays.len() as u32).unwrap();
        batch.upload(gpu, &rays::to_gpu(rays)).unwrap();
        let set = qtracer.bind(&dev, &batch).unwrap();
        let (_, status) = qtracer.trace(gpu, &set, &batch, q).unwrap();
        assert_eq!(status.overflowed, 0, "{what} quantized: {status:?}");
        let qhits = batch.hits(gpu).unwrap();
        for (i, (a, b)) in qhits.iter().zip(&hits).enumerate() {
            assert_eq!(
                (a.prim_id, a.t.to_bits()),
                (b.prim_id, b.t.to_bits()),
                "{what} quantized kernel ray {i}"
            );
        }
    }
    hits
}

fn misses(hits: &[GpuHit]) -> usize {
    hits.iter().filter(|h| h.prim_id == NO_HIT).count()
}

/// An axis-aligned box as 12 triangles, outward faces.
fn cube(lo: Vec3, hi: Vec3) -> Vec<Triangle> {
    let c = |i: usize| {
        Vec3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        )
    };
    let quads = [
        [0, 2, 6, 4],
        [1, 5, 7, 3],
        [0, 4, 5, 1],
        [2, 3, 7, 6],
        [0, 1, 3, 2],
        [4, 6, 7, 5],
    ];
    quads
        .iter()
        .flat_map(|q| {
            [
                Triangle::new(c(q[0]), c(q[1]), c(q[2])),
                Triangle::new(c(q[0]), c(q[2]), c(q[3])),
            ]
        })
        .collect()
}

fn one_leaf(tris: &[Triangle]) -> FlatBvh {
    let b = tris.iter().fold(Aabb::EMPTY, |b, t| {
        // Non-finite vertices would poison the box; the box covers the finite ones and more.
        if t.v.iter().all(|v| v.is_finite()) {
            b.union(t.bounds())
        } else {
            b
        }
    });
    let b = Aabb::new(b.min - Vec3::ONE, b.max + Vec3::ONE);
    FlatBvh {
        nodes: vec![GpuNode::new(
            b,
            Child::Leaf {
                first: 0,
                count: tris.len() as u32,
            },
            Aabb::EMPTY,
            Child::Leaf { first: 0, count: 0 },
        )],
        triangles: tris
            .iter()
            .enumerate()
            .map(|(i, t)| GpuTriangle::new(t, i as u32))
            .collect(),
    }
}

/// Closed jittered icosphere (5120 triangles), 2^20 rays from inside, at the origin, at
/// ~(1.5e5, 1e3, −2e5) and at ~1e7. Expected: the watertight kernel never lets a ray escape (0
/// misses, asserted at every placement); the CPU reference agrees per ray. Möller–Trumbore's miss
/// rate is printed beside it, not asserted (it is allowed to leak: that is what it is measured for).
#[test]
fn closed_mesh_rays_from_inside_never_escape() {
    common::validated(|gpu| {
        let tracer = Tracer::new(gpu, &[Variant::closest(false), mt()], 2).unwrap();
        for (k, (name, center, radius)) in leak_cases().into_iter().enumerate() {
            let (tris, rays) = sphere_case(center, radius, INSIDE_RAYS, 11 + k as u32);
            let tree = flat(&tris, &BuildConfig::default());
            let (hits, status) = gpu_trace(gpu, &tracer, &tree, &rays, Variant::closest(false));
            assert_eq!(status.invalid, 0, "{name}");
            let (mt_hits, _) = gpu_trace(gpu, &tracer, &tree, &rays, mt());
            let cpu = hits_of(&trace_closest_all(&tree, &rays));
            let per_million = |m: usize| m as f64 * 1e6 / rays.len() as f64;
            eprintln!(
                "{name}: {} rays from inside: watertight GPU {} misses ({:.2}/M), CPU {} misses, \
                 Moller-Trumbore GPU {} misses ({:.2}/M)",
                rays.len(),
                misses(&hits),
                per_million(misses(&hits)),
                misses(&cpu),
                misses(&mt_hits),
                per_million(misses(&mt_hits)),
            );
            assert_eq!(misses(&hits), 0, "{name}: watertight GPU kernel leaked");
            assert_eq!(misses(&cpu), 0, "{name}: CPU reference leaked");
            assert_same(gpu, name.as_str(), &hits, &cpu);
        }
    });
}

/// Rays grazing axis-aligned flat boxes (quads) and a thin slab, aimed at the edges and corners of
/// the rectangles whose triangles lie in the box faces, at the origin, at ~(1.5e5, 1e3, −2e5) and at
/// ~1e7 (`siroh::accuracy::graze`). A false miss by box culling is a ray that the f64 brute force
/// and the box-free f32 watertight test both hit and the traversal misses. Expected: the default
/// (Ize, 1 + 2γ(3)) padding has none at every placement, on the GPU kernel and the CPU reference
/// alike; the unpadded kernel (`pad0`) has some (measured: hundreds per placement at 2^14 rays); the
/// GPU and the CPU reference with the same padding agree on every ray's hit or miss.
#[test]
fn padded_slab_test_never_culls_a_grazed_flat_box() {
    const RAYS: usize = 1 << 14;
    common::validated(|gpu| {
        let ize = Variant::closest(false);
        let pad0 = Variant {
            pad_ulps: Some(0),
            ..ize
        };
        // The f32 kernels (what every timing run traces) and, where the device has it, the
        // double-precision fallback, each against the CPU reference of its own triangle test.
        let builds = watertight_builds(gpu);
        for (fp64, test) in builds {
            let tracer = Tracer::with_fp64(gpu, &[ize, pad0], 2, fp64).unwrap();
            for (k, (name, center, size)) in graze::placements().into_iter().enumerate() {
                let case = graze::graze_case(&name, center, size, RAYS, 40 + k as u32);
                let tree = flat(&case.triangles, &BuildConfig::default());
                let refs = graze::References::new(&tree, &case.rays, test);
                let mut counts = Vec::new();
                for (v, factor) in [(ize, siroh::trace::SLAB_PAD), (pad0, 1.0)] {
                    let (hits, status) = gpu_trace(gpu, &tracer, &tree, &case.rays, v);
                    assert_eq!(status.invalid, 0, "{name}");
                    let gpu_hit: Vec<bool> = hits.iter().map(|h| h.prim_id != NO_HIT).collect();
                    let cpu_hit: Vec<bool> = case
                        .rays
                        .iter()
                        .map(|r| graze::reach(&tree, r, factor, test).prim_id != NO_HIT)
                        .collect();
                    for i in 0..case.rays.len() {
                        assert_eq!(
                            gpu_hit[i], cpu_hit[i],
                            "{name} {v:?} fp64 {fp64}: ray {i}: GPU against CPU reference {:?}",
                            case.rays[i]
                        );
                    }
                    counts.push(graze::FalseMisses::count(&gpu_hit, &refs));
                }
                let (padded, unpadded) = (counts[0], counts[1]);
                eprintln!("{name}: default padding {padded:?}; unpadded {unpadded:?}");
                assert!(
                    padded.f64_hits > RAYS / 4,
                    "{name}: too few hits {padded:?}"
                );
                assert_eq!(
                    padded.vs_f64_culled, 0,
                    "{name}: the padded slab test culled a box the ray hits"
                );
                assert!(
                    unpadded.vs_f64_culled > 0,
                    "{name}: the unpadded slab test culled nothing here {unpadded:?}"
                );
                // Padding only ever adds hits: every miss of the padded kernel is one of the unpadded.
                assert!(padded.vs_f64 <= unpadded.vs_f64, "{name}");
            }
        }
    });
}

/// Rays from the centre aimed exactly at every shared vertex and every edge midpoint of a jittered
/// icosphere (star-shaped about its centre, so each such ray crosses the surface once, at t ≈ 1).
/// Expected: every ray hits (at least one triangle), on the GPU and the CPU, at every placement.
#[test]
fn rays_at_shared_vertices_and_edge_midpoints_hit() {
    common::validated(|gpu| {
        let tracer = Tracer::new(gpu, &[Variant::closest(false)], 2).unwrap();
        for (k, (name, center, radius)) in leak_cases().into_iter().enumerate() {
            let tris = jittered_sphere(3, 0.25, 40 + k as u32, center, radius);
            let mut targets = Vec::new();
            let mut seen = std::collections::HashSet::new();
            for t in &tris {
                for i in 0..3 {
                    let (a, b) = (t.v[i], t.v[(i + 1) % 3]);
                    for p in [a, (a + b) * 0.5] {
                        if seen.insert(p.to_array().map(f32::to_bits)) {
                            targets.push(p);
                        }
                    }
                }
            }
            let rays: Vec<Ray> = targets
                .iter()
                .map(|&p| Ray::new(center, p - center, 0.0, f32::INFINITY))
                .collect();
            let tree = flat(&tris, &BuildConfig::default());
            let (hits, _) = gpu_trace(gpu, &tracer, &tree, &rays, Variant::closest(false));
            let cpu = hits_of(&trace_closest_all(&tree, &rays));
            assert_eq!(misses(&hits), 0, "{name}: GPU missed a vertex or edge");
            assert_eq!(misses(&cpu), 0, "{name}: CPU missed a vertex or edge");
            // The hit lies at the aimed point up to the rounding of that point: a vertex is exact,
            // a midpoint (a + b)/2 is rounded to the coordinate's f32 grid (ULP 1/64 at 1.5e5, 1 at
            // 1e7) and so may sit up to about one ULP off the edge. Allowed: 16 ULPs along the ray.
            let ulp = |x: f32| f32::from_bits(x.abs().to_bits() + 1) - x.abs();
            let off: Vec<_> = hits
                .iter()
                .zip(&rays)
                .filter(|(h, r)| {
                    let target = r.origin + r.dir;
                    let allowed = 16.0 * ulp(target.abs().max_element()) + 1e-5 * r.dir.length();
                    (h.t - 1.0).abs() * r.dir.length() > allowed
                })
                .take(5)
                .collect();
            assert!(
                off.is_empty(),
                "{name}: vertex/edge hits away from the aimed point: {off:?}"
            );
            assert_same(gpu, name.as_str(), &hits, &cpu);
            eprintln!("{name}: {} vertex/edge-midpoint rays, all hit", rays.len());
        }
    });
}

/// A closed box around a jittered sphere, rays along ±axes with +0 and −0 in the other components,
/// origins on the slab planes of the tree's nodes with a zero direction on that axis (0·inf = NaN
/// in the slab test), and denormal direction components. Expected: every ray whose origin is
/// strictly inside the box hits; GPU = CPU per ray; CPU = f64 brute force per ray.
#[test]
fn signed_zero_slab_plane_and_denormal_directions() {
    common::validated(|gpu| {
        let mut tris = cube(Vec3::splat(-2.0), Vec3::splat(2.0));
        tris.extend(jittered_sphere(2, 0.2, 5, Vec3::new(0.3, -0.2, 0.1), 1.0));
        let tree = flat(&tris, &BuildConfig::default());
        let mut rays = Vec::new();
        let rnd = |i: u32, d: u32| random_f32(77, i, d);
        let inside = |i: u32| Vec3::new(rnd(i, 0), rnd(i, 1), rnd(i, 2)) * 3.8 - 1.9;
        // Axis-aligned with signed zeros.
        let mut i = 0u32;
        for axis in 0..3 {
            for sign in [1.0f32, -1.0] {
                for zeros in [[0.0f32, 0.0], [-0.0, 0.0], [0.0, -0.0], [-0.0, -0.0]] {
                    for _ in 0..64 {
                        let mut d = [0.0f32; 3];
                        d[axis] = sign;
                        d[(axis + 1) % 3] = zeros[0];
                        d[(axis + 2) % 3] = zeros[1];
                        rays.push(Ray::new(inside(i), Vec3::from(d), 0.0, f32::INFINITY));
                        i += 1;
                    }
                }
            }
        }
        // Origins on node slab planes, zero (±0) direction on that axis.
        for n in &tree.nodes {
            for (lo, hi) in [(n.left_min, n.left_max), (n.right_min, n.right_max)] {
                for axis in 0..3 {
                    for plane in [lo[axis], hi[axis]] {
                        if !plane.is_finite() || plane.abs() >= 2.0 {
                            continue;
                        }
                        let mut o = inside(i).to_array();
                        o[axis] = plane;
                        let mut d = (rays::uniform_sphere(rnd(i, 3), rnd(i, 4))).to_array();
                        d[axis] = if i % 2 == 0 { 0.0 } else { -0.0 };
                        rays.push(Ray::new(Vec3::from(o), Vec3::from(d), 0.0, f32::INFINITY));
                        i += 1;
                    }
                }
            }
        }
        // Denormal components (f32::MIN_POSITIVE is the smallest normal).
        let tiny = [1e-40f32, -3e-42, f32::MIN_POSITIVE / 2.0, -1e-45];
        for axis in 0..3 {
            for k in 0..64u32 {
                let mut d = [0.0f32; 3];
                d[axis] = if k % 2 == 0 { 1.0 } else { -1.0 };
                d[(axis + 1) % 3] = tiny[(k % 4) as usize];
                d[(axis + 2) % 3] = tiny[((k / 4) % 4) as usize];
                rays.push(Ray::new(inside(i), Vec3::from(d), 0.0, f32::INFINITY));
                i += 1;
            }
        }
        assert!(rays.iter().all(|r| r.origin.abs().max_element() < 2.0));
        let tracer = Tracer::new(gpu, &[Variant::closest(false), Variant::any(false)], 2).unwrap();
        let (hits, status) = gpu_trace(gpu, &tracer, &tree, &rays, Variant::closest(false));
        assert_eq!(status.invalid, 0);
        let (any, _) = gpu_trace(gpu, &tracer, &tree, &rays, Variant::any(false));
        let cpu = hits_of(&trace_closest_all(&tree, &rays));
        let cpu_any = hits_of(&trace_any_all(&tree, &rays));
        assert_eq!(misses(&hits), 0, "a ray from inside the box escaped (GPU)");
        assert_eq!(misses(&cpu), 0, "a ray from inside the box escaped (CPU)");
        assert_eq!(misses(&any), 0, "any-hit missed from inside the box (GPU)");
        assert_eq!(
            misses(&cpu_any),
            0,
            "any-hit missed from inside the box (CPU)"
        );
        assert_same(gpu, "±0 / slab plane / denormal", &hits, &cpu);
        let b = compare(&cpu, &brute_all(&tree, &rays), 1e-4);
        assert_eq!(b.mismatches, 0, "CPU against f64 brute force: {b:?}");
        eprintln!(
            "{} axis-aligned, slab-plane and denormal rays agree",
            rays.len()
        );
    });
}

/// Secondary rays spawned from hits with Wächter & Binder's offset, 1000 directions per hit (half
/// cosine-weighted, half uniform over the hemisphere the offset points into), from the inner and
/// the outer side of a jittered sphere at scales 1, ~2.5e5 and ~1.7e7. Expected: no spawned ray hits
/// its source triangle, on the GPU or the CPU; GPU = CPU per ray.
#[test]
fn spawned_secondary_rays_never_rehit_their_source() {
    common::validated(|gpu| {
        let tracer = Tracer::new(gpu, &[Variant::closest(false)], 2).unwrap();
        let placements = [
            ("unit sphere at origin", Vec3::ZERO, 1.0f32),
            (
                "sphere at (1.5e5, 1e3, -2e5)",
                Vec3::new(1.5e5, 1e3, -2e5),
                10.0,
            ),
            ("sphere at 1e7, r 1e3", Vec3::splat(1e7), 1e3),
        ];
        const HITS_PER_SIDE: u32 = 24;
        const DIRS: u32 = 1000;
        for (k, (name, center, radius)) in placements.into_iter().enumerate() {
            let seed = 90 + k as u32;
            let tris = jittered_sphere(3, 0.25, seed, center, radius);
            let tree = flat(&tris, &BuildConfig::default());
            let primary: Vec<Ray> = (0..2 * HITS_PER_SIDE)
                .map(|i| {
                    let d = rays::uniform_sphere(random_f32(seed, i, 0), random_f32(seed, i, 1));
                    if i < HITS_PER_SIDE {
                        Ray::new(center, d, 0.0, f32::INFINITY) // hits the inner side
                    } else {
                        Ray::new(center + d * 3.0 * radius, -d, 0.0, f32::INFINITY)
                        // outer side
                    }
                })
                .collect();
            let first = trace_closest_all(&tree, &primary);
            assert!(
                first.iter().all(TraceResult::is_hit),
                "{name}: primary miss"
            );
            let hb = rays::HitBuffer::from_hits(&primary, &hits_of(&first), &tris);
            let mut spawned = Vec::new();
            let mut source = Vec::new();
            for (e, (&p, &src)) in hb.points.iter().zip(&hb.source).enumerate() {
                let s = src as usize;
                // The geometric normal turned towards the side the primary ray came from.
                let n = hb.normals[e].normalize();
                let n = if n.dot(hb.incoming[e]) > 0.0 { -n } else { n };
                let o = rays::offset_ray_origin(p, hb.errors[e], n);
                for j in 0..DIRS {
                    let index = src * DIRS + j;
                    let (u1, u2) = (random_f32(seed, index, 5), random_f32(seed, index, 6));
                    let d = if j % 2 == 0 {
                        rays::cosine_hemisphere(n, u1, u2)
                    } else {
                        let d = rays::uniform_sphere(u1, u2);
                        if d.dot(n) < 0.0 {
                            -d
                        } else {
                            d
                        }
                    };
                    spawned.push(Ray::new(o, d, 0.0, f32::INFINITY));
                    source.push(first[s].hit.prim_id);
                }
            }
            let (hits, _) = gpu_trace(gpu, &tracer, &tree, &spawned, Variant::closest(false));
            let cpu = hits_of(&trace_closest_all(&tree, &spawned));
            let rehit = |hs: &[GpuHit]| {
                hs.iter()
                    .zip(&source)
                    .filter(|(h, s)| h.prim_id == **s)
                    .count()
            };
            eprintln!(
                "{name}: {} spawned rays, source re-hit GPU {} CPU {}",
                spawned.len(),
                rehit(&hits),
                rehit(&cpu)
            );
            assert_eq!(rehit(&hits), 0, "{name}: GPU self-intersection");
            assert_eq!(rehit(&cpu), 0, "{name}: CPU self-intersection");
            assert_same(gpu, name, &hits, &cpu);
        }
    });
}

/// Grazing rays on a quad in z = 0 (two triangles): rays arriving at angles 1e-2 … 1e-6 above the
/// plane aimed at interior points away from the diagonal, and rays exactly in the plane. Expected:
/// the grazing rays hit the triangle the f64 brute force hits (t within the error that the angle
/// amplifies: 2e-8 / angle relative; measured worst 2.4e-9 / angle on lavapipe), the in-plane rays miss, GPU = CPU per ray.
#[test]
fn grazing_rays_match_the_f64_reference() {
    common::validated(|gpu| {
        let (a, b, c, d) = (
            Vec3::new(-1.0, -1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(-1.0, 1.0, 0.0),
        );
        let tris = vec![Triangle::new(a, b, c), Triangle::new(a, c, d)];
        let tree = flat(&tris, &BuildConfig::default());
        let mut rays = Vec::new();
        let mut angle = Vec::new();
        for i in 0..4000u32 {
            let r = |d| random_f32(123, i, d);
            // Target inside the quad, at least 0.05 off the diagonal x = y and off the rim.
            let (mut x, mut y) = (r(0) * 1.8 - 0.9, r(1) * 1.8 - 0.9);
            if (x - y).abs() < 0.05 {
                y = (y + 0.1).min(0.9);
                x = (x - 0.1).max(-0.9);
            }
            let target = Vec3::new(x, y, 0.0);
            let phi = std::f32::consts::TAU * r(2);
            let along = Vec3::new(phi.cos(), phi.sin(), 0.0);
            let theta = [1e-2f32, 1e-3, 1e-4, 1e-5, 1e-6, 0.0][(i % 6) as usize];
            let from_above = if i % 12 < 6 { 1.0 } else { -1.0 };
            let o = target - along * 2.0 + Vec3::Z * (2.0 * theta.tan() * from_above);
            rays.push(Ray::new(o, target - o, 0.0, f32::INFINITY));
            angle.push(theta);
        }
        let tracer = Tracer::new(gpu, &[Variant::closest(false)], 2).unwrap();
        let (hits, _) = gpu_trace(gpu, &tracer, &tree, &rays, Variant::closest(false));
        let cpu = hits_of(&trace_closest_all(&tree, &rays));
        let brute = brute_all(&tree, &rays);
        assert_same(gpu, "grazing", &hits, &cpu);
        let mut worst = 0.0f64;
        for (i, theta) in angle.iter().enumerate() {
            if *theta == 0.0 {
                // Exactly in the plane (in f32 the origin's z is 0): every test sees det = 0.
                assert_eq!(rays[i].origin.z, 0.0);
                assert_eq!(brute[i].prim_id, NO_HIT, "ray {i}: in-plane f64 hit");
                assert_eq!(cpu[i].prim_id, NO_HIT, "ray {i}: in-plane hit {:?}", cpu[i]);
                continue;
            }
            assert_ne!(
                brute[i].prim_id, NO_HIT,
                "ray {i} (angle {theta}): f64 miss"
            );
            assert_eq!(
                cpu[i].prim_id, brute[i].prim_id,
                "ray {i} (angle {theta}): CPU {:?} f64 {:?}",
                cpu[i], brute[i]
            );
            let rel = (cpu[i].t as f64 - brute[i].t as f64).abs() / brute[i].t as f64;
            worst = worst.max(rel * *theta as f64);
            assert!(
                rel <= 2e-8 / *theta as f64 + 1e-6,
                "ray {i} (angle {theta}): t {} against f64 {}",
                cpu[i].t,
                brute[i].t
            );
        }
        eprintln!("grazing: worst relative t error × angle = {worst:.3e}");
    });
}

/// Zero-area (collinear and point), needle (aspect 1e6) and tiny (1e-6, seen from 1e3 away)
/// triangles, with a 1e-4 sphere and a 1e5 sphere in the same tree. Expected: rays aimed at the
/// needle, the tiny triangle and each sphere hit what they aim at, rays aimed at the zero-area
/// triangles miss, GPU = CPU = f64 brute force per ray, every metric's tree cost finite.
#[test]
fn degenerate_needle_tiny_and_mixed_scale_triangles() {
    common::validated(|gpu| {
        let mut tris = vec![
            // 0: tiny, 1e-6 at the origin.
            Triangle::new(
                Vec3::ZERO,
                Vec3::new(1e-6, 0.0, 0.0),
                Vec3::new(0.0, 1e-6, 0.0),
            ),
            // 1: needle, 1 long and 1e-6 wide.
            Triangle::new(
                Vec3::new(10.0, 0.0, 0.0),
                Vec3::new(11.0, 0.0, 0.0),
                Vec3::new(10.5, 1e-6, 0.0),
            ),
            // 2: collinear (zero area).
            Triangle::new(
                Vec3::new(20.0, 0.0, 0.0),
                Vec3::new(21.0, 0.0, 0.0),
                Vec3::new(22.0, 0.0, 0.0),
            ),
            // 3: a point.
            Triangle::new(
                Vec3::new(30.0, 0.0, 0.0),
                Vec3::new(30.0, 0.0, 0.0),
                Vec3::new(30.0, 0.0, 0.0),
            ),
        ];
        let small_c = Vec3::new(0.0, 5.0, 0.0);
        let big_c = Vec3::new(3e5, 0.0, 0.0);
        let small = jittered_sphere(1, 0.1, 3, small_c, 1e-4);
        let big = jittered_sphere(1, 0.1, 4, big_c, 1e5);
        let small_ids = tris.len() as u32..(tris.len() + small.len()) as u32;
        tris.extend(small);
        let big_ids = small_ids.end..small_ids.end + big.len() as u32;
        tris.extend(big);
        let mut rays = Vec::new();
        let mut expect: Vec<Option<std::ops::Range<u32>>> = Vec::new();
        let down = Vec3::new(0.0, 0.0, -1.0);
        for k in 0..16 {
            let f = (k as f32 + 0.5) / 16.0;
            // Inside the tiny triangle (x + y < 1e-6), from z = 1e3.
            rays.push(Ray::new(
                Vec3::new(f * 5e-7, (1.0 - f) * 4e-7, 1e3),
                down,
                0.0,
                f32::INFINITY,
            ));
            expect.push(Some(0..1));
            // Along the needle, at a quarter of its local width.
            let x = 10.0 + 0.1 + 0.8 * f;
            let w = 1e-6 * (1.0 - (x - 10.5).abs() * 2.0);
            rays.push(Ray::new(
                Vec3::new(x, w * 0.25, 1.0),
                down,
                0.0,
                f32::INFINITY,
            ));
            expect.push(Some(1..2));
            // The zero-area ones: nothing there to hit.
            rays.push(Ray::new(
                Vec3::new(20.0 + 2.0 * f, 0.0, 1.0),
                down,
                0.0,
                f32::INFINITY,
            ));
            expect.push(None);
            rays.push(Ray::new(
                Vec3::new(30.0, 0.0, 1.0),
                down,
                0.0,
                f32::INFINITY,
            ));
            expect.push(None);
            // From each sphere's centre outwards, and from outside at its centre.
            let d = rays::uniform_sphere(random_f32(8, k, 0), random_f32(8, k, 1));
            rays.push(Ray::new(small_c, d, 0.0, f32::INFINITY));
            expect.push(Some(small_ids.clone()));
            rays.push(Ray::new(small_c + d * 1e-3, -d, 0.0, f32::INFINITY));
            expect.push(Some(small_ids.clone()));
            rays.push(Ray::new(big_c, d, 0.0, f32::INFINITY));
            expect.push(Some(big_ids.clone()));
        }
        let tracer = Tracer::new(gpu, &[Variant::closest(false)], 2).unwrap();
        for heuristic in Heuristic::ALL {
            let cfg = BuildConfig {
                heuristic,
                ..Default::default()
            };
            let bvh = build_triangles(&tris, &cfg).unwrap();
            let st = bvh.stats(&cfg);
            assert!(
                [st.sah_cost, st.siroh_cost, st.exact_cost]
                    .iter()
                    .all(|c| c.is_finite() && *c > 0.0),
                "{heuristic}: {st:?}"
            );
            let tree = bvh.flatten(&tris);
            let (hits, _) = gpu_trace(gpu, &tracer, &tree, &rays, Variant::closest(false));
            let cpu = hits_of(&trace_closest_all(&tree, &rays));
            assert_same(gpu, &format!("{heuristic}"), &hits, &cpu);
            let b = compare(&cpu, &brute_all(&tree, &rays), 1e-4);
            assert_eq!(b.mismatches, 0, "{heuristic}: CPU against f64: {b:?}");
            for (i, e) in expect.iter().enumerate() {
                match e {
                    Some(ids) => assert!(
                        ids.contains(&hits[i].prim_id),
                        "{heuristic} ray {i}: hit {:?}, expected a prim in {ids:?}",
                        hits[i]
                    ),
                    None => assert_eq!(hits[i].prim_id, NO_HIT, "{heuristic} ray {i}"),
                }
            }
        }
    });
}

/// Needle triangles seen from afar: strips (two triangles each) 100 and 10,000 long and 1e-2 or
/// 1e-4 of that wide, tilted out of the coordinate planes, hit by rays from 0.5–1 strip lengths
/// away at 15–75° to the strip, aimed inside its middle 80 % of length and width. The
/// watertight test's own t, (U·az + V·bz + W·cz)/det, erred by up to 2.7e-4 of t here (a
/// 10,000 × 1 strip from 5,000 away: 1.5 units), beyond `siroh validate`'s 1e-5, so validate
/// failed on valid meshes; the kernels now take t from the plane. Expected, for the f32 kernel
/// and the f64 fallback where the device has it: GPU = CPU reference on every ray, every ray a
/// hit within 1e-6 relative of the f64 brute force.
#[test]
fn needle_strips_seen_from_afar_keep_their_distance() {
    common::validated(|gpu| {
        let builds = watertight_builds(gpu);
        let tracers: Vec<_> = builds
            .iter()
            .map(|&(fp64, _)| Tracer::with_fp64(gpu, &[Variant::closest(false)], 2, fp64).unwrap())
            .collect();
        for (s, &(len, aspect)) in [(100.0f64, 1e-2f64), (100.0, 1e-4), (1e4, 1e-2), (1e4, 1e-4)]
            .iter()
            .enumerate()
        {
            // A tilted frame: the strip along `a`, its width along `b`, its normal `n`.
            let a = DVec3::new(1.0, 0.2 + 0.1 * s as f64, -0.3).normalize();
            let b = a.cross(DVec3::new(0.1, 1.0, 0.3)).normalize();
            let n = a.cross(b);
            let origin = DVec3::new(-0.5 * len, -50.0, 20.0 * s as f64);
            let w = len * aspect;
            let p = |u: f64, v: f64| (origin + a * u + b * v).as_vec3();
            let tris = vec![
                Triangle::new(p(0.0, 0.0), p(len, 0.0), p(len, w)),
                Triangle::new(p(0.0, 0.0), p(len, w), p(0.0, w)),
            ];
            let mut rays = Vec::new();
            for k in 0..512u32 {
                let r = |d| random_f32(700 + s as u32, k, d) as f64;
                // A target in the strip's inner 80 % (of length and width).
                let target = origin + a * (len * (0.1 + 0.8 * r(0))) + b * (w * (0.1 + 0.8 * r(1)));
                let elevation = (15.0 + 60.0 * r(2)).to_radians();
                let azimuth = std::f64::consts::TAU * r(3);
                let along = (a * azimuth.cos() + b * azimuth.sin()) * elevation.cos();
                let side = if k % 2 == 0 { 1.0 } else { -1.0 };
                let dir = along + n * (side * elevation.sin());
                let o32 = (target - dir * (len * (0.5 + 0.5 * r(4)))).as_vec3();
                rays.push(Ray::new(
                    o32,
                    (target - o32.as_dvec3()).normalize().as_vec3(),
                    0.0,
                    f32::INFINITY,
                ));
            }
            let tree = flat(&tris, &BuildConfig::default());
            let tri_list = triangles_of(&tree);
            let brute: Vec<_> = rays
                .iter()
                .map(|r| brute_closest_f64(&tri_list, r))
                .collect();
            for (&(fp64, test), tracer) in builds.iter().zip(&tracers) {
                let what = format!("strip {len} x {w}, fp64 {fp64}");
                let hits = gpu_equals_cpu(&what, gpu, tracer, &tree, &rays, test);
                let mut worst = 0.0f64;
                for (i, (h, b)) in hits.iter().zip(&brute).enumerate() {
                    // (Rays near the shared diagonal may be ambiguous between the two
                    // triangles, which are coplanar: either is right, at the same t.)
                    assert!(
                        b.prim_id != NO_HIT,
                        "{what}: ray {i}: the f64 reference {b:?}"
                    );
                    assert!(h.prim_id != NO_HIT, "{what}: ray {i} {:?} missed", rays[i]);
                    let rel = (h.t as f64 - b.t).abs() / b.t;
                    worst = worst.max(rel);
                    assert!(
                        rel <= 1e-6,
                        "{what}: ray {i} {:?}: t {} against the exact {} ({rel:.2e} relative)",
                        rays[i],
                        h.t,
                        b.t
                    );
                }
                eprintln!("{what}: worst relative t error {worst:.2e}");
            }
        }
    });
}

/// Long floor triangles reaching behind the camera: a 10,000 × 1 strip and a 10,000-unit floor
/// triangle at y = 0, seen from 0.05–2 units above, rays aimed 0.5–20 units ahead. With vertices
/// behind the origin the watertight test's own certification of t > tmin (its conditions (a)
/// and (b)) fails for hits near the camera (measured: 1,016 of 4,024 primary pixels of the strip's
/// default flight missed, the f64 brute force calling them ambiguous); the plane's t certifies
/// them (condition (c)). Expected: every ray hits, GPU = CPU, none ambiguous for the f64
/// reference, f32 and fp64 kernels.
#[test]
fn long_floor_triangles_reaching_behind_the_camera_are_hit_near_it() {
    common::validated(|gpu| {
        let builds = watertight_builds(gpu);
        let scenes = [
            (
                "strip",
                vec![
                    Triangle::new(
                        Vec3::ZERO,
                        Vec3::new(1e4, 0.0, 0.0),
                        Vec3::new(1e4, 0.0, 1.0),
                    ),
                    Triangle::new(
                        Vec3::ZERO,
                        Vec3::new(1e4, 0.0, 1.0),
                        Vec3::new(0.0, 0.0, 1.0),
                    ),
                ],
                (5000.0f32, 0.5f32),
            ),
            (
                "floor",
                vec![Triangle::new(
                    Vec3::new(-5e3, 0.0, -5e3),
                    Vec3::new(5e3, 0.0, -5e3),
                    Vec3::new(0.0, 0.0, 5e3),
                )],
                (0.0, 0.0),
            ),
        ];
        for (name, tris, (cx, cz)) in scenes {
            let mut rays = Vec::new();
            for k in 0..512u32 {
                let r = |d| random_f32(900, k, d);
                let h = 0.05 + 1.95 * r(0);
                let o = Vec3::new(cx, h, cz);
                let ahead = 0.5 + 19.5 * r(1);
                let angle = std::f32::consts::TAU * r(2);
                let mut target = Vec3::new(cx + ahead * angle.cos(), 0.0, cz + ahead * angle.sin());
                if name == "strip" {
                    target.z = 0.1 + 0.8 * r(3);
                }
                rays.push(Ray::new(o, (target - o).normalize(), 0.0, f32::INFINITY));
            }
            let tree = flat(&tris, &BuildConfig::default());
            let tri_list = triangles_of(&tree);
            for (i, r) in rays.iter().enumerate() {
                let b = brute_closest_f64(&tri_list, r);
                assert!(b.prim_id != NO_HIT && !b.ambiguous, "{name} ray {i}: {b:?}");
            }
            for &(fp64, test) in &builds {
                let tracer = Tracer::with_fp64(gpu, &[Variant::closest(false)], 2, fp64).unwrap();
                let what = format!("{name} fp64 {fp64}");
                let hits = gpu_equals_cpu(&what, gpu, &tracer, &tree, &rays, test);
                let missed = misses(&hits);
                assert_eq!(
                    missed,
                    0,
                    "{name} fp64 {fp64}: {missed} of {} rays missed",
                    rays.len()
                );
            }
        }
    });
}

/// Exact copies of one triangle scattered through the scene's primitive ids (and so through
/// different leaves: `max_leaf = 1`), among other triangles. Expected: every ray through the
/// copies reports the lowest copy id, exactly (not merely an equal-t tie), on the CPU and the GPU,
/// from both sides, for every metric.
#[test]
fn coplanar_copies_report_the_lowest_primitive_id() {
    common::validated(|gpu| {
        let base = Triangle::new(
            Vec3::new(-1.0, -1.0, 0.25),
            Vec3::new(1.0, -1.0, 0.25),
            Vec3::new(0.0, 1.0, 0.25),
        );
        let mut tris = jittered_sphere(2, 0.2, 6, Vec3::new(0.0, 0.0, 5.0), 1.0);
        let copies = [150usize, 7, 99, 42, 300, 23];
        for &at in &copies {
            tris.insert(at.min(tris.len()), base);
        }
        let ids: Vec<u32> = (0..tris.len() as u32)
            .filter(|&i| tris[i as usize] == base)
            .collect();
        assert_eq!(ids.len(), copies.len());
        let lowest = ids[0];
        let rays: Vec<Ray> = (0..512u32)
            .map(|i| {
                let (u, v) = (random_f32(3, i, 0), random_f32(3, i, 1));
                let (u, v) = if u + v > 1.0 {
                    (1.0 - u, 1.0 - v)
                } else {
                    (u, v)
                };
                // Keep clear of the edges, where rounding may put the aimed point outside.
                let (u, v) = (0.05 + 0.8 * u, 0.05 + 0.8 * v);
                let p = base.v[0] + (base.v[1] - base.v[0]) * u + (base.v[2] - base.v[0]) * v;
                let (o, d) = if i % 2 == 0 {
                    (p + Vec3::new(0.1, 0.0, 1.0), Vec3::new(-0.1, 0.0, -1.0))
                } else {
                    (p - Vec3::new(0.0, 0.1, 1.0), Vec3::new(0.0, 0.1, 1.0))
                };
                Ray::new(o, d, 0.0, 4.0)
            })
            .collect();
        let tracer = Tracer::new(gpu, &[Variant::closest(false)], 2).unwrap();
        for (heuristic, split) in [
            (Heuristic::Sah, SplitSearch::Sweep),
            (Heuristic::Siroh, SplitSearch::Binned { bins: 16 }),
            (Heuristic::Exact, SplitSearch::Sweep),
        ] {
            let cfg = BuildConfig {
                heuristic,
                split,
                max_leaf: 1,
                ..Default::default()
            };
            let tree = flat(&tris, &cfg);
            let (hits, _) = gpu_trace(gpu, &tracer, &tree, &rays, Variant::closest(false));
            let cpu = trace_closest_all(&tree, &rays);
            for (i, (g, c)) in hits.iter().zip(&cpu).enumerate() {
                assert_eq!(c.hit.prim_id, lowest, "{heuristic} ray {i}: CPU {c:?}");
                assert_eq!(g.prim_id, lowest, "{heuristic} ray {i}: GPU {g:?}");
            }
        }
    });
}

/// A flat scene (every triangle in z = 0, the scene box has zero volume) and point-, line- and
/// plane-shaped primitive boxes. Expected: every metric and split search builds a valid tree whose
/// three costs are finite and positive; rays onto the flat scene hit it, GPU = CPU per ray.
#[test]
fn flat_scene_and_point_and_line_boxes_have_finite_costs() {
    common::validated(|gpu| {
        let n = 24;
        let mut tris = Vec::new();
        for i in 0..n {
            for j in 0..n {
                let p = |a: usize, b: usize| Vec3::new(a as f32, b as f32, 0.0);
                tris.push(Triangle::new(p(i, j), p(i + 1, j), p(i + 1, j + 1)));
                tris.push(Triangle::new(p(i, j), p(i + 1, j + 1), p(i, j + 1)));
            }
        }
        let rays: Vec<Ray> = (0..4096u32)
            .map(|i| {
                let t = Vec3::new(random_f32(9, i, 0), random_f32(9, i, 1), 0.0) * n as f32;
                let o = t + Vec3::new(random_f32(9, i, 2) - 0.5, random_f32(9, i, 3) - 0.5, 1.0);
                Ray::new(o, t - o, 0.0, f32::INFINITY)
            })
            .collect();
        let tracer = Tracer::new(gpu, &[Variant::closest(false)], 2).unwrap();
        let configs: Vec<BuildConfig> = Heuristic::ALL
            .iter()
            .flat_map(|&heuristic| {
                [SplitSearch::Sweep, SplitSearch::Binned { bins: 8 }].map(|split| BuildConfig {
                    heuristic,
                    split,
                    ..Default::default()
                })
            })
            .collect();
        for cfg in &configs {
            let bvh = build_triangles(&tris, cfg).unwrap();
            let st = bvh.stats(cfg);
            assert!(
                [st.sah_cost, st.siroh_cost, st.exact_cost]
                    .iter()
                    .all(|c| c.is_finite() && *c > 0.0),
                "flat {cfg:?}: {st:?}"
            );
            let tree = bvh.flatten(&tris);
            let (hits, _) = gpu_trace(gpu, &tracer, &tree, &rays, Variant::closest(false));
            let cpu = hits_of(&trace_closest_all(&tree, &rays));
            assert_eq!(misses(&hits), 0, "flat {cfg:?}: GPU missed the plane");
            assert_same(gpu, "flat", &hits, &cpu);
        }
        // Primitive boxes that are points, segments along x, and squares in z = 0.
        type Shape = fn(f32) -> Aabb;
        let shapes: [(&str, Shape); 3] = [
            ("points", |x| {
                Aabb::new(Vec3::new(x, 1.0, 2.0), Vec3::new(x, 1.0, 2.0))
            }),
            ("lines", |x| {
                Aabb::new(Vec3::new(x, 0.0, 0.0), Vec3::new(x + 0.5, 0.0, 0.0))
            }),
            ("planes", |x| {
                Aabb::new(Vec3::new(x, x, 0.0), Vec3::new(x + 1.0, x + 2.0, 0.0))
            }),
        ];
        for (name, shape) in shapes {
            let boxes: Vec<Aabb> = (0..200u32)
                .map(|i| shape(random_f32(10, i, 0) * 50.0))
                .collect();
            for cfg in &configs {
                let bvh = build(&boxes, cfg).unwrap();
                bvh.validate(&boxes).unwrap();
                let st = bvh.stats(cfg);
                assert!(
                    [st.sah_cost, st.siroh_cost, st.exact_cost]
                        .iter()
                        .all(|c| c.is_finite() && *c > 0.0),
                    "{name} {cfg:?}: {st:?}"
                );
            }
        }
    });
}

fn temp_obj(tag: &str, text: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("siroh-hard-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(format!("{tag}.obj"));
    std::fs::write(&p, text).unwrap();
    p
}

/// NaN and infinite vertices. Expected: the OBJ loader rejects each with an error naming the file,
/// the line and the value; the builder rejects such a triangle with `BvhError::BadPrimitive` naming
/// its index; in a hand-made tree (which bypasses the builder) neither kernel ever hits them and the
/// good triangle beside them is still hit, GPU = CPU.
#[test]
fn nan_and_inf_vertices_are_rejected_and_never_hit() {
    for (k, value) in ["nan", "NaN", "inf", "-inf"].iter().enumerate() {
        let text = format!("v 0 0 0\nv 1 0 0\nv 0 {value} 0\nf 1 2 3\n");
        let path = temp_obj(&format!("nonfinite{k}"), &text);
        let err = scene::load(path.to_str().unwrap(), None, LoadOptions::default())
            .err()
            .unwrap_or_else(|| panic!("{value}: loaded"));
        assert!(
            matches!(err, SceneError::NonFinite { line: Some(3), .. }),
            "{value}: {err:?}"
        );
        let msg = err.to_string();
        assert!(msg.contains(&format!("{}:3", path.display())), "{msg}");
        assert!(msg.contains("non-finite"), "{msg}");
    }
    // 1e39 is finite as written: named as written, beyond f32's range (not "non-finite inf").
    let path = temp_obj("beyond", "v 0 0 0\nv 1 0 0\nv 0 1e39 0\nf 1 2 3\n");
    let err =
        scene::load(path.to_str().unwrap(), None, LoadOptions::default()).expect_err("1e39 loaded");
    assert!(
        matches!(err, SceneError::BadValue { line: 3, .. }),
        "{err:?}"
    );
    assert!(
        err.to_string().contains("`1e39` is beyond f32's range"),
        "{err}"
    );
    let good = Triangle::new(
        Vec3::new(-1.0, -1.0, 1.0),
        Vec3::new(1.0, -1.0, 1.0),
        Vec3::new(0.0, 1.0, 1.0),
    );
    let bad = [
        Triangle::new(
            Vec3::new(f32::NAN, 0.0, 0.5),
            Vec3::new(1.0, 0.0, 0.5),
            Vec3::new(0.0, 1.0, 0.5),
        ),
        Triangle::new(
            Vec3::new(-1.0, -1.0, 0.5),
            Vec3::new(f32::INFINITY, -1.0, 0.5),
            Vec3::new(0.0, 1.0, 0.5),
        ),
        Triangle::new(
            Vec3::new(-1.0, -1.0, 0.5),
            Vec3::new(1.0, -1.0, 0.5),
            Vec3::new(0.0, f32::NEG_INFINITY, 0.5),
        ),
    ];
    for (k, b) in bad.iter().enumerate() {
        let tris = vec![good, *b];
        match build_triangles(&tris, &BuildConfig::default()) {
            Err(e @ BvhError::BadPrimitive { index: 1, .. }) => {
                assert!(e.to_string().starts_with("primitive 1:"), "{e}")
            }
            other => panic!("bad triangle {k}: {:?}", other.map(|b| b.nodes.len())),
        }
    }
    common::validated(|gpu| {
        let mut tris = bad.to_vec();
        tris.insert(1, good);
        let tree = one_leaf(&tris);
        let rays: Vec<Ray> = (0..256u32)
            .map(|i| {
                let o = Vec3::new(
                    random_f32(4, i, 0) * 0.5 - 0.25,
                    random_f32(4, i, 1) - 0.7,
                    0.0,
                );
                Ray::new(o, Vec3::Z, 0.0, f32::INFINITY)
            })
            .collect();
        let tracer = Tracer::new(
            gpu,
            &[Variant::closest(false), Variant::any(false), mt()],
            2,
        )
        .unwrap();
        for v in [Variant::closest(false), Variant::any(false), mt()] {
            let (hits, _) = gpu_trace(gpu, &tracer, &tree, &rays, v);
            let cpu = if v.query == siroh::gpu::trace::Query::Any {
                trace_any_all(&tree, &rays)
            } else {
                trace_closest_all(&tree, &rays)
            };
            for (i, h) in hits.iter().enumerate() {
                assert_eq!(h.prim_id, 1, "{v:?} ray {i}: {h:?}");
                assert_eq!(h.t, 1.0, "{v:?} ray {i}: {h:?}");
                assert_eq!(cpu[i].hit.prim_id, 1, "{v:?} ray {i}: CPU {cpu:?}");
            }
        }
    });
}

/// NaN/Inf origins and directions, zero directions, NaN bounds and tmin > tmax, mixed with valid
/// rays, through a real tree, with every kernel variant, under GPU-assisted validation (which
/// checks every buffer access). Expected: each invalid ray is a clean miss with zero counters and
/// is counted as invalid, the dispatch returns (no hang), the valid rays hit, GPU = CPU.
#[test]
fn invalid_rays_are_clean_misses_under_gpu_assisted_validation() {
    let tris = jittered_sphere(2, 0.2, 1, Vec3::ZERO, 1.0);
    let tree = flat(&tris, &BuildConfig::default());
    let (nan, inf) = (f32::NAN, f32::INFINITY);
    let z = Vec3::Z;
    let invalid = [
        Ray::new(Vec3::new(nan, 0.0, 0.0), z, 0.0, inf),
        Ray::new(Vec3::new(0.0, inf, 0.0), z, 0.0, inf),
        Ray::new(Vec3::new(0.0, 0.0, -inf), z, 0.0, inf),
        Ray::new(Vec3::ZERO, Vec3::new(nan, 0.0, 1.0), 0.0, inf),
        Ray::new(Vec3::ZERO, Vec3::new(0.0, -inf, 1.0), 0.0, inf),
        Ray::new(Vec3::ZERO, Vec3::splat(nan), 0.0, inf),
        Ray::new(Vec3::ZERO, Vec3::ZERO, 0.0, inf),
        Ray::new(Vec3::ZERO, Vec3::new(-0.0, 0.0, -0.0), 0.0, inf),
        Ray::new(Vec3::ZERO, z, 2.0, 1.0),
        Ray::new(Vec3::ZERO, z, inf, 1.0),
        Ray::new(Vec3::ZERO, z, nan, inf),
        Ray::new(Vec3::ZERO, z, 0.0, nan),
        Ray::new(Vec3::ZERO, z, nan, nan),
    ];
    let mut rays = Vec::new();
    for i in 0..64u32 {
        let d = rays::uniform_sphere(random_f32(2, i, 0), random_f32(2, i, 1));
        rays.push(Ray::new(Vec3::ZERO, d, 0.0, inf));
        rays.push(invalid[i as usize % invalid.len()]);
    }
    let n_invalid = rays.len() / 2;
    let variants = [
        Variant::closest(false),
        Variant::closest(true),
        Variant::any(false),
        Variant::any(true),
        mt(),
    ];
    common::validated_with(common::options(true), |gpu| {
        let tracer = Tracer::new(gpu, &variants, 2).unwrap();
        let dev = DeviceTree::upload(gpu, "sphere", &tree).unwrap();
        let mut batch = RayBatch::new(gpu, rays.len() as u32).unwrap();
        batch.upload(gpu, &rays::to_gpu(&rays)).unwrap();
        let set = tracer.bind(&dev, &batch).unwrap();
        for v in variants {
            let (_, status) = tracer.trace(gpu, &set, &batch, v).unwrap();
            assert_eq!(status.invalid as usize, n_invalid, "{v:?}: {status:?}");
            assert_eq!(status.overflowed, 0, "{v:?}");
            let hits = batch.hits(gpu).unwrap();
            for (i, h) in hits.iter().enumerate() {
                if i % 2 == 1 {
                    assert_eq!(h.prim_id, NO_HIT, "{v:?} invalid ray {i}: {h:?}");
                    assert!(h.t.is_infinite() && h.t > 0.0, "{v:?} ray {i}: {h:?}");
                } else {
                    assert_ne!(h.prim_id, NO_HIT, "{v:?} valid ray {i} missed");
                }
            }
            if v.counters {
                let c = batch.counters(gpu).unwrap();
                for i in (1..rays.len()).step_by(2) {
                    assert_eq!(c[i], [0, 0], "{v:?} invalid ray {i} was traversed");
                }
            }
            if v.query == siroh::gpu::trace::Query::Closest && v.test == TriangleTest::Watertight {
                let cpu = hits_of(&trace_closest_all(&tree, &rays));
                assert_same(gpu, "invalid rays", &hits, &cpu);
            }
        }
    });
}

/// The empty scene and a one-triangle scene. Expected: an OBJ with no face and the builder over no
/// primitive are errors naming the emptiness; an empty tree cannot be uploaded (a clear error) and
/// the CPU traces it as a miss; the one-triangle tree is one node whose rays hit exactly the
/// triangle's interior, GPU = CPU, closest and any.
#[test]
fn empty_and_one_triangle_scenes() {
    let path = temp_obj("empty", "# nothing\nv 0 0 0\nv 1 0 0\n");
    match scene::load(path.to_str().unwrap(), None, LoadOptions::default()) {
        Err(e @ SceneError::Empty { .. }) => assert!(e.to_string().contains("no triangles"), "{e}"),
        other => panic!("empty OBJ: {:?}", other.map(|s| s.triangles.len())),
    }
    for cfg in [
        BuildConfig::default(),
        BuildConfig {
            heuristic: Heuristic::Exact,
            split: SplitSearch::Sweep,
            ..Default::default()
        },
    ] {
        assert_eq!(build(&[], &cfg).err(), Some(BvhError::Empty));
    }
    let empty = FlatBvh::default();
    let r = trace_closest(&empty, &Ray::new(Vec3::ZERO, Vec3::Z, 0.0, f32::INFINITY));
    assert_eq!(r, TraceResult::MISS);
    let tri = Triangle::new(
        Vec3::new(0.0, 0.0, 2.0),
        Vec3::new(1.0, 0.0, 2.0),
        Vec3::new(0.0, 1.0, 2.0),
    );
    let tree = flat(&[tri], &BuildConfig::default());
    assert_eq!(tree.nodes.len(), 1);
    let rays: Vec<Ray> = (0..1024u32)
        .map(|i| {
            let o = Vec3::new(
                random_f32(5, i, 0) * 1.2 - 0.1,
                random_f32(5, i, 1) * 1.2 - 0.1,
                0.0,
            );
            Ray::new(o, Vec3::Z, 0.0, f32::INFINITY)
        })
        .collect();
    let inside = |r: &Ray| r.origin.x >= 0.0 && r.origin.y >= 0.0 && r.origin.x + r.origin.y <= 1.0;
    common::validated(|gpu| {
        let err = DeviceTree::upload(gpu, "empty", &empty)
            .err()
            .expect("empty tree uploaded");
        assert!(err.to_string().contains("empty"), "{err}");
        let tracer = Tracer::new(gpu, &[Variant::closest(false), Variant::any(false)], 2).unwrap();
        for v in [Variant::closest(false), Variant::any(false)] {
            let (hits, _) = gpu_trace(gpu, &tracer, &tree, &rays, v);
            let cpu = hits_of(&trace_closest_all(&tree, &rays));
            assert_same(gpu, "one triangle", &hits, &cpu);
            for (r, h) in rays.iter().zip(&hits) {
                // Points within a rounding of the boundary may go either way; elsewhere exact.
                let o = r.origin;
                let margin = o.x.min(o.y).min(1.0 - o.x - o.y).abs();
                if margin > 1e-6 {
                    assert_eq!(h.prim_id != NO_HIT, inside(r), "{v:?} {r:?}: {h:?}");
                }
                if h.prim_id != NO_HIT {
                    assert_eq!((h.prim_id, h.t), (0, 2.0), "{v:?} {r:?}");
                }
            }
        }
    });
}

/// Four stacked quads at z = 1, 2, 4, 8 (powers of two, so an axis-aligned ray's t is exact) and
/// axis-aligned rays from z = 0, 1 and 3. The ray interval is `(tmin, tmax]`. Expected, on the GPU
/// and the CPU, closest and any hit: tmax = 1 hits the z = 1 layer (closed at tmax); tmax one ULP
/// below 1 misses; tmin one ULP above 1 skips to the z = 2 layer; tmin = tmax = 1 misses (open at
/// tmin); tmin = 1 skips the layer at t = 1; from z = 1 (on a layer) the layer under the origin
/// (t = 0 going +z, t = −0 going −z) is not hit; from z = 3 the layers behind the origin are never
/// hit (the ray going +z hits z = 4 at t = 1, the ray going −z hits z = 2 at t = 1); with
/// `tmin < 0` they are, the closest being the one of smallest t (the slab test padded a negative far
/// t towards zero and so culled every flat box behind the origin: the Cornell box's walls).
#[test]
fn hits_at_tmax_and_behind_the_origin() {
    let mut tris = Vec::new();
    for z in [1.0f32, 2.0, 4.0, 8.0] {
        let p = |x: f32, y: f32| Vec3::new(x, y, z);
        tris.push(Triangle::new(p(-1.0, -1.0), p(1.0, -1.0), p(1.0, 1.0)));
        tris.push(Triangle::new(p(-1.0, -1.0), p(1.0, 1.0), p(-1.0, 1.0)));
    }
    let tree = flat(
        &tris,
        &BuildConfig {
            max_leaf: 2,
            ..Default::default()
        },
    );
    let below = f32::from_bits(1.0f32.to_bits() - 1);
    let above = f32::from_bits(1.0f32.to_bits() + 1);
    let inf = f32::INFINITY;
    // (origin z, dir z, tmin, tmax, expected layer z or None).
    let cases: [(f32, f32, f32, f32, Option<f32>); 14] = [
        (0.0, 1.0, 0.0, 1.0, Some(1.0)),
        (0.0, 1.0, 0.0, below, None),
        (0.0, 1.0, above, inf, Some(2.0)),
        (0.0, 1.0, 1.0, 1.0, None),
        (0.0, 1.0, 1.0, inf, Some(2.0)),
        (1.0, 1.0, 0.0, inf, Some(2.0)),
        (1.0, -1.0, 0.0, inf, None),
        (0.0, -1.0, 0.0, inf, None),
        (3.0, 1.0, 0.0, inf, Some(4.0)),
        (3.0, -1.0, 0.0, inf, Some(2.0)),
        // tmin < 0: the interval reaches behind the origin, and the closest hit is the one of
        // smallest t there (from z = 3 going +z: z = 1 at t = −2 before z = 2 at t = −1).
        (3.0, 1.0, -2.5, inf, Some(1.0)),
        (3.0, 1.0, -1.5, inf, Some(2.0)),
        (3.0, -1.0, -1.5, inf, Some(4.0)),
        (3.0, -1.0, -6.0, 0.5, Some(8.0)),
    ];
    let mut rays = Vec::new();
    let mut expect = Vec::new();
    for i in 0..64u32 {
        let (mut x, mut y) = (
            random_f32(6, i, 0) * 1.8 - 0.9,
            random_f32(6, i, 1) * 1.8 - 0.9,
        );
        if (x - y).abs() < 0.01 {
            x = -0.5;
            y = 0.5;
        }
        for &(oz, dz, tmin, tmax, layer) in &cases {
            rays.push(Ray::new(
                Vec3::new(x, y, oz),
                Vec3::new(0.0, 0.0, dz),
                tmin,
                tmax,
            ));
            expect.push(layer.map(|z| ((z - oz) / dz, z)));
        }
    }
    let check = |what: &str, hits: &[GpuHit]| {
        for (i, (h, e)) in hits.iter().zip(&expect).enumerate() {
            match e {
                Some((t, z)) => {
                    assert_ne!(h.prim_id, NO_HIT, "{what} ray {i} {:?}: miss", rays[i]);
                    assert_eq!(tris[h.prim_id as usize].v[0].z, *z, "{what} ray {i}: {h:?}");
                    // Within 2 ULP (the watertight test's t is a ratio of two rounded sums).
                    assert!(
                        (h.t - *t).abs() <= 2.0 * f32::EPSILON * t.abs(),
                        "{what} ray {i}: {h:?}, expected t {t}"
                    );
                }
                None => assert_eq!(h.prim_id, NO_HIT, "{what} ray {i} {:?}: {h:?}", rays[i]),
            }
        }
    };
    check("CPU closest", &hits_of(&trace_closest_all(&tree, &rays)));
    common::validated(|gpu| {
        let tracer = Tracer::new(gpu, &[Variant::closest(false), Variant::any(false)], 2).unwrap();
        let (hits, _) = gpu_trace(gpu, &tracer, &tree, &rays, Variant::closest(false));
        check("GPU closest", &hits);
        // Any hit: with one layer in range per case, any hit is the closest one.
        let (any, _) = gpu_trace(gpu, &tracer, &tree, &rays, Variant::any(false));
        let in_range_layers = |r: &Ray| {
            [1.0f32, 2.0, 4.0, 8.0]
                .iter()
                .filter(|&&z| {
                    let t = (z - r.origin.z) / r.dir.z;
                    t > r.tmin && t <= r.tmax
                })
                .count()
        };
        for (i, r) in rays.iter().enumerate() {
            assert_eq!(
                any[i].prim_id != NO_HIT,
                in_range_layers(r) > 0,
                "GPU any ray {i}: {r:?}"
            );
        }
        let cpu_any = hits_of(&trace_any_all(&tree, &rays));
        for (i, (g, c)) in any.iter().zip(&cpu_any).enumerate() {
            assert_eq!(g.prim_id != NO_HIT, c.prim_id != NO_HIT, "any ray {i}");
        }
    });
}

/// A scene too large for one descriptor (issue 15 part 4): a single buffer one byte over
/// `maxStorageBufferRange` is refused with an error naming the limit; a flattened tree whose node
/// array is one node over it (where the limit is small enough to build on the host, as lavapipe's
/// 128 MiB) is uploaded split, nodes in 2 chunks; and a tree needing more chunks than the kernels
/// bind (with a test chunk limit of 8 KiB) fails before anything is allocated, with one error
/// naming the size, the chunk count and the limit. No validation message.
#[test]
fn scene_beyond_max_storage_buffer_range_is_split_or_a_clear_error() {
    let node = GpuNode::new(
        Aabb::EMPTY,
        Child::Leaf { first: 0, count: 1 },
        Aabb::EMPTY,
        Child::Leaf { first: 0, count: 0 },
    );
    let tri = one_leaf(&[Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y)]).triangles;
    let node_bytes = std::mem::size_of::<GpuNode>() as u64;
    common::validated(|gpu| {
        let limit = gpu.info().max_storage_buffer_range as u64;
        let err = gpu
            .buffer(
                "one byte too many",
                limit + 1,
                ash::vk::BufferUsageFlags::STORAGE_BUFFER,
                gpu_allocator::MemoryLocation::GpuOnly,
            )
            .err()
            .expect("a buffer over maxStorageBufferRange was created");
        let msg = err.to_string();
        assert!(
            msg.contains("maxStorageBufferRange") && msg.contains(&limit.to_string()),
            "{msg}"
        );
        if limit <= 256 << 20 {
            let count = (limit / node_bytes + 1) as usize;
            let big = FlatBvh {
                nodes: vec![node; count],
                triangles: tri.clone(),
            };
            let dev = DeviceTree::upload(gpu, "too big", &big).expect("uploaded split");
            assert!(dev.is_split(), "{}", dev.describe());
            assert_eq!(
                (dev.nodes.plan.chunks, dev.triangles.plan.chunks),
                (2, 1),
                "{}",
                dev.describe()
            );
            eprintln!("{count} nodes: {}", dev.describe());
        } else {
            eprintln!("limit {limit} bytes: only the one-byte-over buffer is tried (no host tree)");
        }
    });
    let mut opts = common::options(false);
    opts.max_chunk_bytes = Some(8192);
    common::validated_with(opts, |gpu| {
        // 8 KiB chunks hold 128 nodes: 12 chunks fit, one node more needs 13.
        let max = siroh::constants::MAX_CHUNKS as usize;
        for (count, ok) in [(max * 128, true), (max * 128 + 1, false)] {
            let big = FlatBvh {
                nodes: vec![node; count],
                triangles: tri.clone(),
            };
            match DeviceTree::upload(gpu, "too big", &big) {
                Ok(dev) => {
                    assert!(ok, "{count} nodes uploaded: {}", dev.describe());
                    assert_eq!(dev.nodes.plan.chunks as usize, max);
                }
                Err(e) => {
                    let msg = e.to_string();
                    assert!(!ok, "{count} nodes: {msg}");
                    assert!(
                        msg.contains("too big nodes")
                            && msg.contains(&format!("{} bytes", count as u64 * node_bytes))
                            && msg.contains("13 chunks")
                            && msg.contains("SIROH_MAX_CHUNK_BYTES")
                            && msg.contains("8192"),
                        "{msg}"
                    );
                }
            }
        }
    });
}
