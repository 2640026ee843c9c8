//! Secondary rays on large triangles near a coordinate plane (issue 12), procedural, needing no file:
//! the failure class where an f32 triangle test re-hits the surface a ray was spawned from because
//! its error is set by the triangle's vertices (hundreds of units from the origin) while the hit
//! point lies just off a coordinate plane.
//!
//! Cases ([`FloorRoom`]): a floor of 50–130 × 300-unit strips at y = −0.0602 − [0, 0.002] with a wall
//! at x = 0.0417 and 60 boxes resting on the floor (the room a user's scene failed on); the same
//! exactly flat at y = 0, at 10² units; 10⁴ units; and translated by 10⁵ (horizontally, so the floor
//! stays near y = 0, and diagonally). Per case, on the CPU reference and on the GPU under the
//! validation layer:
//!
//! 1. ≥ 2¹⁸ rays spawned by `rays::{shadow, ao, diffuse}` from points on the floor and the wall
//!    triangles: inside, on their (shared) edges and at their corners (vertices);
//! 2. 2¹⁸ AO rays (and one shadow and one diffuse ray per hit) spawned on the GPU by
//!    `glsl/spawn.comp` from a 256 × 256 frame's primary hits.
//!
//! Expected: no ray hits the triangle it was spawned from; GPU = CPU per ray (the same primitive and
//! t, bit for bit); the CPU = the f64 brute force per ray (no mismatch; a ray whose f64 hit lies
//! within the f32 test's error bound of the origin is "ambiguous" and printed — none is expected
//! here, and at most 1 in 10⁴ is allowed).

mod common;

use glam::Vec3;
use rayon::prelude::*;
use siroh::agreement::{compare_with_oracle, Agreement};
use siroh::bvh::{build_triangles, BuildConfig};
use siroh::cli::validate::{BRUTE_ABS_TOL_PER_DIAGONAL, BRUTE_REL_TOL};
use siroh::constants::NO_HIT;
use siroh::geom::Ray;
use siroh::gpu::spawn::{SecondaryRaygen, SpawnSpec};
use siroh::gpu::trace::{DeviceTree, PrimaryRaygen, RayBatch, Tracer, Variant};
use siroh::gpu::Gpu;
use siroh::layout::{FlatBvh, GpuHit};
use siroh::rays::{self, rng::random_f32, HitBuffer, RayKind};
use siroh::scene::procedural::{floor_room, floor_room_part, FloorRoom};
use siroh::scene::Scene;
use siroh::trace::{
    brute_any_f64_checked, brute_closest_f64, trace_any_all, trace_closest_all, triangles_of,
};

/// Surface points per case; each spawns 1 shadow, 1 diffuse and [`AO_K`] AO rays.
const POINTS: usize = (1 << 18) / (2 + AO_K as usize) + 1;
const AO_K: u32 = 4;
/// GPU-spawned frame size: 256 × 256 primary rays, so 2¹⁸ AO rays when every pixel hits.
const FRAME: u32 = 256;

fn cases() -> Vec<(&'static str, FloorRoom)> {
    let room = FloorRoom::default();
    vec![
        ("floor y=-0.0602, 750 units, uneven", room),
        (
            "flat floor y=0, 100 units",
            FloorRoom {
                extent: 100.0,
                floor_y: 0.0,
                uneven: 0.0,
                wall_x: 0.0,
                seed: 21,
                ..room
            },
        ),
        (
            "floor y=-0.0602, 10^4 units, uneven",
            FloorRoom {
                extent: 1e4,
                seed: 22,
                ..room
            },
        ),
        (
            "flat floor y=-0.0602, 750 units, offset (1e5, 0, -1e5)",
            FloorRoom {
                uneven: 0.0,
                offset: Vec3::new(1e5, 0.0, -1e5),
                seed: 23,
                ..room
            },
        ),
        (
            "floor y=-0.0602, 750 units, offset (-1e5, 1e5, 1e5)",
            FloorRoom {
                offset: Vec3::new(-1e5, 1e5, 1e5),
                seed: 24,
                ..room
            },
        ),
    ]
}

/// Barycentrics `(u, v)` of surface point `j`: 5 in 8 inside the triangle, 2 in 8 on one of its
/// edges (shared with a neighbour strip, the quad diagonal, or the floor's border), 1 in 8 at a
/// corner.
fn barycentrics(seed: u32, j: u32) -> (f32, f32) {
    let r = |d: u32| random_f32(seed, j, d);
    let s = r(1);
    match j % 8 {
        0..=4 => {
            let (a, b) = (r(1), r(2));
            if a + b > 1.0 {
                (1.0 - a, 1.0 - b)
            } else {
                (a, b)
            }
        }
        5 | 6 => match (r(3) * 3.0) as u32 {
            0 => (s, 0.0),
            1 => (0.0, s),
            _ => (s, 1.0 - s),
        },
        _ => [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)][((r(3) * 3.0) as usize).min(2)],
    }
}

/// Hits on the floor and the wall triangles of `scene`, as a primary pass would record them (the
/// incoming ray arrives from the room's side: floor from above, wall from +x), and their prims.
fn surface_hits(scene: &Scene, seed: u32) -> (HitBuffer, Vec<u32>) {
    let large: Vec<u32> = (0..scene.triangles.len() as u32)
        .filter(|&i| {
            let id = scene.object_ids.get(i as usize).unwrap();
            id == floor_room_part::FLOOR || id == floor_room_part::WALL
        })
        .collect();
    let mut rays = Vec::with_capacity(POINTS);
    let mut hits = Vec::with_capacity(POINTS);
    for j in 0..POINTS as u32 {
        let prim =
            large[((random_f32(seed, j, 0) * large.len() as f32) as usize).min(large.len() - 1)];
        let (u, v) = barycentrics(seed, j);
        let inward = if scene.object_ids.get(prim as usize) == Some(floor_room_part::FLOOR) {
            Vec3::NEG_Y
        } else {
            Vec3::NEG_X
        };
        rays.push(Ray::new(Vec3::ZERO, inward, 0.0, f32::INFINITY));
        hits.push(GpuHit {
            t: 1.0,
            prim_id: prim,
            u,
            v,
        });
    }
    let prims = hits.iter().map(|h| h.prim_id).collect();
    (HitBuffer::from_hits(&rays, &hits, &scene.triangles), prims)
}

/// Vertices (f64) of every triangle of `flat`, indexed by primitive id.
fn tris_by_prim(flat: &FlatBvh) -> Vec<[glam::DVec3; 3]> {
    let mut out = vec![[glam::DVec3::ZERO; 3]; flat.triangles.len()];
    for t in &flat.triangles {
        out[t.prim_id as usize] = [t.v0, t.v1, t.v2].map(|v| Vec3::from(v).as_dvec3());
    }
    out
}

/// Trace `rays` (any hit for shadow and AO) on the GPU and the CPU, check GPU = CPU bit for bit,
/// no re-hit of `source`, and CPU = f64 brute force; returns (rays, ambiguous, hits).
/// One case's device, kernels and tree (uploaded and on the host).
struct Case<'a> {
    gpu: &'a Gpu,
    tracer: &'a Tracer,
    dev: &'a DeviceTree,
    flat: &'a FlatBvh,
}

fn check(
    case: &Case<'_>,
    what: &str,
    kind: RayKind,
    rays: &[Ray],
    source: &[u32],
) -> (usize, usize, usize) {
    let Case {
        gpu,
        tracer,
        dev,
        flat,
    } = *case;
    assert_eq!(rays.len(), source.len(), "{what}");
    let mut batch = RayBatch::new(gpu, rays.len() as u32).unwrap();
    batch.upload(gpu, &rays::to_gpu(rays)).unwrap();
    let set = tracer.bind(dev, &batch).unwrap();
    let variant = if kind.any_hit() {
        Variant::any(false)
    } else {
        Variant::closest(false)
    };
    let (_, status) = tracer.trace(gpu, &set, &batch, variant).unwrap();
    assert_eq!((status.overflowed, status.invalid), (0, 0), "{what} {kind}");
    let gpu_hits = batch.hits(gpu).unwrap();
    let cpu = if kind.any_hit() {
        trace_any_all(flat, rays)
    } else {
        trace_closest_all(flat, rays)
    };
    // A ray that leaves its source triangle's plane (in f64: the origin and the direction on the
    // same side) must not hit it. A shadow ray towards a light behind its surface enters the
    // surface: it is occluded by it, correctly, and is not counted.
    let by_prim = tris_by_prim(flat);
    let leaves: Vec<bool> = rays
        .iter()
        .zip(source)
        .map(|(r, &s)| {
            let [a, b, c] = by_prim[s as usize];
            let n = (b - a).cross(c - a);
            let side = (r.origin.as_dvec3() - a).dot(n);
            side * r.dir.as_dvec3().dot(n) > 0.0
        })
        .collect();
    let self_hits = |h: &[GpuHit]| {
        h.iter()
            .zip(source)
            .zip(&leaves)
            .filter(|((h, &s), &l)| l && h.prim_id == s)
            .count()
    };
    let cpu_hits: Vec<GpuHit> = cpu.iter().map(|r| r.hit).collect();
    assert_eq!(
        self_hits(&cpu_hits),
        0,
        "{what} {kind}: CPU re-hits its source"
    );
    assert_eq!(
        self_hits(&gpu_hits),
        0,
        "{what} {kind}: GPU re-hits its source"
    );
    let mut check = common::HitCheck::of(gpu);
    for (i, (g, c)) in gpu_hits.iter().zip(&cpu_hits).enumerate() {
        let at = || format!("{what} {kind} ray {i}: {:?}", rays[i]);
        if kind.any_hit() {
            check.any(g.prim_id != NO_HIT, c.prim_id != NO_HIT, at);
        } else {
            check.closest(g, c, at);
        }
    }
    check.finish(&format!("{what} {kind}"));
    let tris = triangles_of(flat);
    let occl = |h: &GpuHit| GpuHit {
        t: 0.0,
        prim_id: if h.prim_id == NO_HIT { NO_HIT } else { 0 },
        u: 0.0,
        v: 0.0,
    };
    let (brute, ambiguous): (Vec<GpuHit>, Vec<bool>) = rays
        .par_iter()
        .map(|r| {
            if kind.any_hit() {
                let a = brute_any_f64_checked(&tris, r);
                (
                    occl(&GpuHit {
                        t: 0.0,
                        prim_id: if a.hit { 0 } else { NO_HIT },
                        u: 0.0,
                        v: 0.0,
                    }),
                    a.ambiguous,
                )
            } else {
                let b = brute_closest_f64(&tris, r);
                (b.to_gpu_hit(), b.ambiguous)
            }
        })
        .unzip();
    let mine: Vec<GpuHit> = if kind.any_hit() {
        cpu_hits.iter().map(occl).collect()
    } else {
        cpu_hits.clone()
    };
    // Equal t within `siroh validate`'s tolerances against the brute force (the f32 t of a hit on a
    // large triangle near the origin is off by up to ~1e-4 of the scene).
    let diagonal = triangles_of(flat)
        .iter()
        .fold(siroh::geom::Aabb::EMPTY, |b, (_, t)| b.union(t.bounds()))
        .extent()
        .as_dvec3()
        .length();
    let a: Agreement = compare_with_oracle(
        &mine,
        &brute,
        &ambiguous,
        BRUTE_REL_TOL,
        BRUTE_ABS_TOL_PER_DIAGONAL * diagonal,
    );
    for d in &a.worst {
        eprintln!(
            "  {what} {kind} ray {}: CPU ({}, {}) vs f64 ({}, {}) {:?}",
            d.ray, d.a.0, d.a.1, d.b.0, d.b.1, rays[d.ray]
        );
    }
    assert_eq!(
        a.mismatches, 0,
        "{what} {kind}: CPU against the f64 brute force: {a:?}"
    );
    assert!(
        a.ambiguous * 10_000 <= rays.len(),
        "{what} {kind}: {} ambiguous rays",
        a.ambiguous
    );
    let hits = cpu_hits.iter().filter(|h| h.prim_id != NO_HIT).count();
    (rays.len(), a.ambiguous, hits)
}

/// Rays spawned on the CPU from points inside, on the edges and at the corners of the large
/// triangles, and on the GPU from a frame's primary hits, never re-hit their source and agree
/// GPU = CPU = f64 brute force.
#[test]
fn spawned_rays_on_large_triangles_near_a_coordinate_plane() {
    common::validated(|gpu| {
        let variants = [Variant::closest(false), Variant::any(false)];
        let tracer = Tracer::new(gpu, &variants, 2).unwrap();
        for (k, (name, spec)) in cases().into_iter().enumerate() {
            let scene = floor_room(&spec);
            let bounds = scene.bounds();
            let flat = build_triangles(&scene.triangles, &BuildConfig::default())
                .unwrap()
                .flatten(&scene.triangles);
            let dev = DeviceTree::upload(gpu, name, &flat).unwrap();
            let case = Case {
                gpu,
                tracer: &tracer,
                dev: &dev,
                flat: &flat,
            };
            let dist = rays::default_ao_distance(&bounds);
            let seed = 100 + k as u32;

            // 1. CPU-spawned from designed surface points.
            let (hb, prims) = surface_hits(&scene, seed);
            assert_eq!(
                hb.points.len(),
                prims.len(),
                "{name}: every designed point is a hit"
            );
            let sh = hb.as_hits();
            let sets = [
                (RayKind::Shadow, rays::shadow(&sh, &scene.light), 1),
                (RayKind::Diffuse, rays::diffuse(&sh, seed), 1),
                (RayKind::Ao, rays::ao(&sh, AO_K, dist, seed), AO_K as usize),
            ];
            let mut total = (0, 0);
            for (kind, rs, per) in &sets {
                let source: Vec<u32> = prims
                    .iter()
                    .flat_map(|&p| std::iter::repeat_n(p, *per))
                    .collect();
                let (n, amb, hits) = check(&case, name, *kind, rs, &source);
                eprintln!("{name}: CPU-spawned {kind}: {n} rays, {hits} hits, {amb} ambiguous");
                total = (total.0 + n, total.1 + amb);
            }
            assert!(total.0 >= 1 << 18, "{name}: {} rays", total.0);

            // 2. GPU-spawned from the primary hits of frame 0.
            let raygen = PrimaryRaygen::new(gpu).unwrap();
            let mut primary = RayBatch::new(gpu, FRAME * FRAME).unwrap();
            let rg = raygen.bind(&primary).unwrap();
            raygen
                .generate(gpu, &rg, &mut primary, &scene.camera(0, 6), FRAME, FRAME)
                .unwrap();
            let set = tracer.bind(&dev, &primary).unwrap();
            tracer
                .trace(gpu, &set, &primary, Variant::closest(false))
                .unwrap();
            let phits = primary.hits(gpu).unwrap();
            let hit_prims: Vec<u32> = phits
                .iter()
                .filter(|h| h.prim_id != NO_HIT && h.t.is_finite())
                .map(|h| h.prim_id)
                .collect();
            assert!(
                hit_prims.len() * 10 >= (FRAME * FRAME) as usize * 9,
                "{name}: only {} primary hits",
                hit_prims.len()
            );
            let spawner = SecondaryRaygen::new(gpu, &scene.triangles, FRAME * FRAME).unwrap();
            let mut out = RayBatch::new(gpu, FRAME * FRAME * AO_K).unwrap();
            let sset = spawner.bind(&primary, &out).unwrap();
            for (kind, per) in [
                (RayKind::Ao, AO_K as usize),
                (RayKind::Shadow, 1),
                (RayKind::Diffuse, 1),
            ] {
                let spec = SpawnSpec {
                    kind,
                    light: scene.light.position,
                    seed,
                    ao_rays: AO_K,
                    ao_distance: dist,
                    bounds,
                    count: FRAME * FRAME,
                };
                let n = spawner
                    .generate(gpu, &sset, &primary, &mut out, &spec)
                    .unwrap() as usize;
                let rs: Vec<Ray> = out.rays(gpu).unwrap()[..n]
                    .iter()
                    .map(|&r| r.into())
                    .collect();
                let source: Vec<u32> = hit_prims
                    .iter()
                    .flat_map(|&p| std::iter::repeat_n(p, per))
                    .collect();
                let (n, amb, hits) = check(&case, name, kind, &rs, &source);
                eprintln!("{name}: GPU-spawned {kind}: {n} rays, {hits} hits, {amb} ambiguous");
            }
        }
    });
}
