//! Traversal tests: CPU BVH = brute force per ray, and the hard cases of SPEC §5.

use glam::Vec3;
use rayon::prelude::*;

use super::*;
use crate::bvh::testutil::{exterior_rays, interior_rays, random_triangles, Rng};
use crate::bvh::{build_triangles, BuildConfig, Heuristic, SplitSearch};
use crate::geom::Aabb;
use crate::layout::GpuNode;

fn flat_of(tris: &[Triangle], cfg: &BuildConfig) -> FlatBvh {
    build_triangles(tris, cfg).expect("build").flatten(tris)
}

/// f32 brute force with the very same triangle test: the BVH must return the identical hit.
fn brute_f32(tris: &[Triangle], ray: &Ray) -> (f32, u32) {
    if !ray_is_valid(ray) {
        return (f32::INFINITY, NO_HIT);
    }
    let prep = RayPrep::new(ray);
    let mut best = (ray.tmax, NO_HIT);
    for (i, t) in tris.iter().enumerate() {
        let g = GpuTriangle {
            v0: t.v[0].to_array(),
            prim_id: i as u32,
            v1: t.v[1].to_array(),
            pad1: 0,
            v2: t.v[2].to_array(),
            pad2: 0,
        };
        if let Some((t, _, _)) = prep.intersect(&g, ray.tmin, best.0) {
            if t < best.0 || (i as u32) < best.1 {
                best = (t, i as u32);
            }
        }
    }
    if best.1 == NO_HIT {
        (f32::INFINITY, NO_HIT)
    } else {
        best
    }
}

/// Compares the BVH with both brute forces on every ray; returns (hits, f64 ties accepted). A ray
/// the f64 reference flags `ambiguous` (an exact hit within the f32 test's error bound of the
/// origin, which the f32 test cannot certify) may differ from it; such rays are counted in the
/// ties and printed.
fn compare(tris: &[Triangle], flat: &FlatBvh, rays: &[Ray], what: &str) -> (usize, usize) {
    let indexed: Vec<(u32, Triangle)> = tris
        .iter()
        .enumerate()
        .map(|(i, t)| (i as u32, *t))
        .collect();
    let results = trace_closest_all(flat, rays);
    let any = trace_any_all(flat, rays);
    let outcomes: Vec<(bool, bool)> = rays
        .par_iter()
        .zip(&results)
        .zip(&any)
        .enumerate()
        .map(|(k, ((ray, r), a))| {
            assert_eq!(r.flags, 0, "{what} ray {k}: overflow");
            let (t32, id32) = brute_f32(tris, ray);
            assert_eq!(
                (r.hit.prim_id, r.hit.t.to_bits()),
                (id32, t32.to_bits()),
                "{what} ray {k}: BVH {:?} vs f32 brute force ({t32}, {id32})",
                r.hit
            );
            let b = brute_closest_f64(&indexed, ray);
            let tie = if b.prim_id == r.hit.prim_id {
                false
            } else if b.ambiguous {
                eprintln!(
                    "{what} ray {k}: ambiguous (near the origin or an edge): BVH {:?} vs f64 {b:?}",
                    r.hit
                );
                true
            } else {
                // Different triangle: only an equal-t tie (shared edge/vertex, overlap) is allowed.
                assert!(
                    b.prim_id != NO_HIT && r.is_hit(),
                    "{what} ray {k}: hit/miss disagreement: BVH {:?} vs f64 {:?}",
                    r.hit,
                    b
                );
                let rel = (b.t - r.hit.t as f64).abs() / b.t.abs().max(1e-30);
                assert!(
                    rel <= 1e-5,
                    "{what} ray {k}: BVH {:?} vs f64 {:?}",
                    r.hit,
                    b
                );
                true
            };
            assert_eq!(a.is_hit(), r.is_hit(), "{what} ray {k}: any-hit disagrees");
            let any64 = brute_any_f64_checked(&indexed, ray);
            assert!(
                a.is_hit() == (any64.hit || tie) || any64.ambiguous,
                "{what} ray {k}: any vs f64 {any64:?}"
            );
            (r.is_hit(), tie)
        })
        .collect();
    (
        outcomes.iter().filter(|o| o.0).count(),
        outcomes.iter().filter(|o| o.1).count(),
    )
}

#[test]
fn bvh_equals_brute_force_for_every_builder() {
    let mut rng = Rng::new(42);
    let scene = Aabb::new(Vec3::ZERO, Vec3::new(4.0, 2.0, 3.0));
    let tris = random_triangles(&mut rng, 400, &scene, 0.4);
    let mut rays = interior_rays(&mut rng, 1500, &scene);
    rays.extend(exterior_rays(&mut rng, 1500, &scene));
    for cfg in crate::bvh::tests::all_configs() {
        let flat = flat_of(&tris, &cfg);
        let what = format!("{} {}", cfg.heuristic, cfg.split);
        let (hits, _) = compare(&tris, &flat, &rays, &what);
        assert!(hits > 500, "{what}: too few hits ({hits}) to be a test");
    }
}

/// The 100k rays per distribution, on one builder (the others get the smaller test above).
#[test]
fn bvh_equals_brute_force_100k_rays_per_distribution() {
    let mut rng = Rng::new(4242);
    let scene = Aabb::new(Vec3::new(-3.0, -1.0, -2.0), Vec3::new(3.0, 1.0, 2.0));
    let tris = random_triangles(&mut rng, 400, &scene, 0.8);
    let cfg = BuildConfig {
        heuristic: Heuristic::Siroh,
        split: SplitSearch::Binned { bins: 16 },
        ..BuildConfig::default()
    };
    let flat = flat_of(&tris, &cfg);
    for (name, rays) in [
        ("interior", interior_rays(&mut rng, 100_000, &scene)),
        ("exterior", exterior_rays(&mut rng, 100_000, &scene)),
    ] {
        let (hits, ties) = compare(&tris, &flat, &rays, name);
        eprintln!("{name}: {hits} hits, {ties} equal-t ties");
        assert!(hits > 10_000, "{name}: only {hits} hits");
    }
}

#[test]
fn degenerate_scenes_trace_like_brute_force() {
    let mut rng = Rng::new(9);
    for (name, tris) in crate::bvh::tests::test_scenes() {
        let b = tris.iter().fold(Aabb::EMPTY, |a, t| a.union(t.bounds()));
        let grown = Aabb::new(
            b.min - (b.extent() * 0.1 + 1e-3),
            b.max + (b.extent() * 0.1 + 1e-3),
        );
        let mut rays = interior_rays(&mut rng, 500, &grown);
        rays.extend(exterior_rays(&mut rng, 500, &grown));
        for cfg in crate::bvh::tests::all_configs() {
            let flat = flat_of(&tris, &cfg);
            compare(&tris, &flat, &rays, name);
        }
    }
}

/// A closed, jittered mesh (a subdivided octahedron pushed to a sphere): rays from inside
/// never escape (watertightness), including rays aimed exactly at its vertices.
#[test]
fn closed_mesh_has_no_leaks() {
    let mut rng = Rng::new(77);
    let mut tris = Vec::new();
    let verts = [
        Vec3::X,
        Vec3::NEG_X,
        Vec3::Y,
        Vec3::NEG_Y,
        Vec3::Z,
        Vec3::NEG_Z,
    ];
    let faces = [
        (0, 2, 4),
        (2, 1, 4),
        (1, 3, 4),
        (3, 0, 4),
        (2, 0, 5),
        (1, 2, 5),
        (3, 1, 5),
        (0, 3, 5),
    ];
    let n = 24;
    // Shared jittered vertices: a grid on each face, keyed by exact grid position.
    let mut cache = std::collections::HashMap::new();
    let mut vertex = |a: Vec3, b: Vec3, c: Vec3, i: u32, j: u32, rng: &mut Rng| -> Vec3 {
        let p = a + (b - a) * (i as f32 / n as f32) + (c - a) * (j as f32 / n as f32);
        let key = (p * 1e4).round().as_ivec3();
        *cache.entry((key.x, key.y, key.z)).or_insert_with(|| {
            p.normalize() * (1.0 + 0.05 * (rng.f32() - 0.5)) * 3.0 + Vec3::new(0.3, -0.2, 0.1)
        })
    };
    for (fa, fb, fc) in faces {
        let (a, b, c) = (verts[fa], verts[fb], verts[fc]);
        for i in 0..n {
            for j in 0..n - i {
                let p00 = vertex(a, b, c, i, j, &mut rng);
                let p10 = vertex(a, b, c, i + 1, j, &mut rng);
                let p01 = vertex(a, b, c, i, j + 1, &mut rng);
                tris.push(Triangle::new(p00, p10, p01));
                if i + j + 1 < n {
                    let p11 = vertex(a, b, c, i + 1, j + 1, &mut rng);
                    tris.push(Triangle::new(p10, p11, p01));
                }
            }
        }
    }
    let flat = flat_of(&tris, &BuildConfig::default());
    let centre = Vec3::new(0.3, -0.2, 0.1);
    let mut rays: Vec<Ray> = (0..20_000)
        .map(|_| {
            Ray::new(
                centre + (Vec3::new(rng.f32(), rng.f32(), rng.f32()) - 0.5),
                rng.dir(),
                0.0,
                f32::INFINITY,
            )
        })
        .collect();
    // Aimed exactly at shared vertices and edge midpoints.
    for t in tris.iter().take(2000) {
        rays.push(Ray::new(centre, t.v[0] - centre, 0.0, f32::INFINITY));
        rays.push(Ray::new(
            centre,
            (t.v[0] + t.v[1]) * 0.5 - centre,
            0.0,
            f32::INFINITY,
        ));
    }
    let res = trace_closest_all(&flat, &rays);
    let escapes = res.iter().filter(|r| !r.is_hit()).count();
    assert_eq!(
        escapes,
        0,
        "{escapes} of {} rays escaped the closed mesh",
        rays.len()
    );
    let any = trace_any_all(&flat, &rays);
    assert!(any.iter().all(TraceResult::is_hit));
}

fn one_tri_scene() -> (Vec<Triangle>, FlatBvh) {
    let tris = vec![Triangle::new(
        Vec3::new(-1.0, -1.0, 5.0),
        Vec3::new(1.0, -1.0, 5.0),
        Vec3::new(0.0, 1.0, 5.0),
    )];
    let flat = flat_of(&tris, &BuildConfig::default());
    (tris, flat)
}

#[test]
fn invalid_rays_are_clean_misses() {
    let (_, flat) = one_tri_scene();
    let good = Ray::new(Vec3::ZERO, Vec3::Z, 0.0, f32::INFINITY);
    assert!(trace_closest(&flat, &good).is_hit());
    let bad = [
        Ray::new(Vec3::new(f32::NAN, 0.0, 0.0), Vec3::Z, 0.0, f32::INFINITY),
        Ray::new(
            Vec3::ZERO,
            Vec3::new(0.0, f32::NAN, 1.0),
            0.0,
            f32::INFINITY,
        ),
        Ray::new(
            Vec3::ZERO,
            Vec3::new(0.0, 0.0, f32::INFINITY),
            0.0,
            f32::INFINITY,
        ),
        Ray::new(
            Vec3::new(f32::INFINITY, 0.0, 0.0),
            Vec3::Z,
            0.0,
            f32::INFINITY,
        ),
        Ray::new(Vec3::ZERO, Vec3::ZERO, 0.0, f32::INFINITY),
        Ray::new(Vec3::ZERO, Vec3::Z, f32::NAN, f32::INFINITY),
        Ray::new(Vec3::ZERO, Vec3::Z, 0.0, f32::NAN),
        Ray::new(Vec3::ZERO, Vec3::Z, 10.0, 1.0),
    ];
    for r in bad {
        for res in [trace_closest(&flat, &r), trace_any(&flat, &r)] {
            assert_eq!(res, TraceResult::MISS, "{r:?}");
        }
    }
    // An empty tree is a miss too.
    assert_eq!(trace_closest(&FlatBvh::default(), &good), TraceResult::MISS);
}

#[test]
fn t_range_is_honoured() {
    let (_, flat) = one_tri_scene();
    let r = |tmin, tmax| Ray::new(Vec3::ZERO, Vec3::Z, tmin, tmax);
    assert_eq!(
        trace_closest(&flat, &r(0.0, 5.0)).hit.t,
        5.0,
        "hit at t == tmax counts"
    );
    assert!(!trace_closest(&flat, &r(0.0, 4.999)).is_hit());
    assert!(!trace_any(&flat, &r(0.0, 4.999)).is_hit());
    assert!(trace_any(&flat, &r(0.0, 5.0)).is_hit());
    assert!(!trace_closest(&flat, &r(5.001, 9.0)).is_hit());
    // Behind the origin.
    let back = Ray::new(Vec3::new(0.0, 0.0, 10.0), Vec3::Z, 0.0, f32::INFINITY);
    assert!(!trace_closest(&flat, &back).is_hit());
    // Direction not normalised: t in units of |dir|.
    let long = Ray::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 2.0), 0.0, f32::INFINITY);
    assert_eq!(trace_closest(&flat, &long).hit.t, 2.5);
}

#[test]
fn barycentrics_locate_the_hit() {
    let (tris, flat) = one_tri_scene();
    let mut rng = Rng::new(1);
    for _ in 0..200 {
        let target = Vec3::new(rng.f32() * 0.8 - 0.4, rng.f32() * 0.8 - 0.6, 5.0);
        let o = Vec3::new(rng.f32(), rng.f32(), -1.0);
        let r = trace_closest(&flat, &Ray::new(o, target - o, 0.0, f32::INFINITY));
        assert!(r.is_hit());
        let t = &tris[0];
        let p = t.v[0] * (1.0 - r.hit.u - r.hit.v) + t.v[1] * r.hit.u + t.v[2] * r.hit.v;
        assert!((p - target).length() < 1e-4, "{p} vs {target}");
    }
}

#[test]
fn axis_aligned_and_signed_zero_directions() {
    // A unit cube of 12 triangles; rays along ±axes with ±0 in the other components, from inside
    // and from outside, some with origins exactly on slab planes.
    let c = |x: f32, y: f32, z: f32| Vec3::new(x, y, z);
    let q =
        |a: Vec3, b: Vec3, cc: Vec3, d: Vec3| [Triangle::new(a, b, cc), Triangle::new(a, cc, d)];
    let mut tris = Vec::new();
    for s in [0.0f32, 1.0] {
        tris.extend(q(
            c(s, 0.0, 0.0),
            c(s, 1.0, 0.0),
            c(s, 1.0, 1.0),
            c(s, 0.0, 1.0),
        ));
        tris.extend(q(
            c(0.0, s, 0.0),
            c(1.0, s, 0.0),
            c(1.0, s, 1.0),
            c(0.0, s, 1.0),
        ));
        tris.extend(q(
            c(0.0, 0.0, s),
            c(1.0, 0.0, s),
            c(1.0, 1.0, s),
            c(0.0, 1.0, s),
        ));
    }
    let indexed: Vec<(u32, Triangle)> = tris
        .iter()
        .enumerate()
        .map(|(i, t)| (i as u32, *t))
        .collect();
    for cfg in crate::bvh::tests::all_configs() {
        let flat = flat_of(&tris, &cfg);
        for ax in 0..3 {
            for sign in [1.0f32, -1.0] {
                for zero in [0.0f32, -0.0] {
                    let mut d = Vec3::splat(zero);
                    d[ax] = sign;
                    for o in [
                        c(0.5, 0.5, 0.5),
                        c(0.0, 0.5, 0.25),
                        c(0.25, 1.0, 0.5),
                        c(0.5, 0.5, 0.0),
                        c(1.0, 1.0, 0.5),
                        c(-2.0, 0.5, 0.5),
                        c(0.5, 3.0, 0.5),
                    ] {
                        let ray = Ray::new(o, d, 0.0, f32::INFINITY);
                        let r = trace_closest(&flat, &ray);
                        let b = brute_closest_f64(&indexed, &ray);
                        assert_eq!(r.is_hit(), b.prim_id != NO_HIT, "{ray:?}: {r:?} vs {b:?}");
                        if r.is_hit() {
                            assert_eq!(r.hit.t as f64, b.t, "{ray:?}");
                        }
                    }
                }
            }
        }
    }
    // A ray inside the cube always hits (denormal direction components included).
    let flat = flat_of(&tris, &BuildConfig::default());
    let d = Vec3::new(1e-40, -1e-42, 1.0);
    assert!(trace_closest(&flat, &Ray::new(c(0.5, 0.5, 0.5), d, 0.0, f32::INFINITY)).is_hit());
}

#[test]
fn coplanar_overlaps_break_ties_by_lowest_prim_id() {
    // Five copies of the same triangle plus shuffled overlapping ones in the same plane.
    let base = Triangle::new(
        Vec3::new(-1.0, -1.0, 2.0),
        Vec3::new(1.0, -1.0, 2.0),
        Vec3::new(0.0, 1.0, 2.0),
    );
    let mut tris = vec![
        Triangle::new(
            Vec3::new(5.0, 5.0, 5.0),
            Vec3::new(6.0, 5.0, 5.0),
            Vec3::new(5.0, 6.0, 5.0)
        );
        3
    ];
    tris.extend(std::iter::repeat_n(base, 5));
    tris.push(Triangle::new(
        Vec3::new(-2.0, -2.0, 2.0),
        Vec3::new(2.0, -2.0, 2.0),
        Vec3::new(0.0, 2.0, 2.0),
    ));
    let mut rng = Rng::new(3);
    for cfg in crate::bvh::tests::all_configs() {
        let flat = flat_of(
            &tris,
            &BuildConfig {
                max_leaf: 2,
                min_leaf: 1,
                ..cfg
            },
        );
        for _ in 0..50 {
            let o = Vec3::new(rng.f32() * 0.2 - 0.1, rng.f32() * 0.2 - 0.3, -1.0);
            let r = trace_closest(
                &flat,
                &Ray::new(o, Vec3::new(0.0, 0.0, 1.0), 0.0, f32::INFINITY),
            );
            // Exact copies (3..=7) tie exactly: the lowest wins. The larger coplanar triangle 8
            // computes its own rounding of the same t and may be a hair nearer; either way the
            // BVH agrees with the brute force.
            let ray = Ray::new(o, Vec3::new(0.0, 0.0, 1.0), 0.0, f32::INFINITY);
            assert!(
                !(4..=7).contains(&r.hit.prim_id),
                "{} {}",
                cfg.heuristic,
                cfg.split
            );
            assert_eq!(r.hit.prim_id, brute_f32(&tris, &ray).1);
        }
    }
}

#[test]
fn far_from_origin_shared_edges_do_not_leak() {
    // A fan of triangles around a shared vertex, far from the origin; rays aimed at the shared
    // vertex and at the shared edges must hit.
    for offset in [1.5e5f32, 1.0e7] {
        let centre = Vec3::new(offset, offset * 0.5, -offset);
        let k = 16;
        let rim = |i: u32| {
            let a = i as f32 / k as f32 * std::f32::consts::TAU;
            centre + Vec3::new(a.cos(), a.sin(), 0.0) * (offset * 1e-3)
        };
        let tris: Vec<Triangle> = (0..k)
            .map(|i| Triangle::new(centre, rim(i), rim(i + 1)))
            .collect();
        let flat = flat_of(&tris, &BuildConfig::default());
        let eye = centre + Vec3::new(offset * 1e-4, offset * -2e-4, offset * 1e-2);
        let mut targets = vec![centre];
        // The centre vertex and points along the shared spokes (the rim is the fan's outer
        // boundary, where a miss is legitimate).
        for i in 0..k {
            for f in [0.5f32, 0.1, 0.9] {
                targets.push(centre + (rim(i) - centre) * f);
            }
        }
        for t in targets {
            let r = trace_closest(&flat, &Ray::new(eye, t - eye, 0.0, f32::INFINITY));
            assert!(r.is_hit(), "offset {offset}: ray at {t} leaked");
        }
    }
}

/// A floor's *outer* edges far from the origin, where no neighbour catches a ray: rays from
/// integer origins aimed exactly at points on the edges and corners (as a quantized camera at 1e7
/// does). The f32 test's edge functions err by up to a few hundredths of a unit there, so it may
/// call such a ray a hit where f64 calls it a miss or the reverse; the f64 reference flags those
/// rays ambiguous (hits or near misses within the edge bound), and every other ray must agree.
/// `compare` checks the BVH against the f32 brute force bit for bit and against f64 with only
/// ties and ambiguous rays excused. Before the edge bound, 3 of 512 exterior rays of such a scene
/// failed `siroh validate`.
#[test]
fn outer_edges_far_from_origin_are_ambiguous_not_mismatches() {
    let mut rng = Rng::new(0x0ed9e);
    for offset in [0.0f32, 1.5e5, 1.0e7, 3.0e7] {
        let c = Vec3::splat(offset);
        let h = 100.0;
        let v = |x: f32, z: f32| c + Vec3::new(x, 0.0, z);
        let tris = vec![
            Triangle::new(v(-h, -h), v(h, -h), v(h, h)),
            Triangle::new(v(-h, -h), v(h, h), v(-h, h)),
        ];
        let flat = flat_of(&tris, &BuildConfig::default());
        let mut rays = Vec::new();
        for i in 0..2000 {
            let o = c + Vec3::new(
                (rng.f32() * 300.0 - 150.0).round(),
                (rng.f32() * 100.0 + 10.0).round(),
                (rng.f32() * 300.0 - 150.0).round(),
            );
            let k = (rng.f32() * 2.0 * h - h).round();
            let target = match i % 5 {
                0 => v(h, k),
                1 => v(-h, k),
                2 => v(k, h),
                3 => v(k, -h),
                _ => v(
                    if k > 0.0 { h } else { -h },
                    if i % 2 == 0 { h } else { -h },
                ),
            };
            rays.push(Ray::new(o, target - o, 0.0, f32::INFINITY));
        }
        compare(&tris, &flat, &rays, &format!("floor edges at {offset}"));
        let indexed: Vec<(u32, Triangle)> = tris
            .iter()
            .copied()
            .enumerate()
            .map(|(i, t)| (i as u32, t))
            .collect();
        let ambiguous = rays
            .iter()
            .filter(|r| brute_closest_f64(&indexed, r).ambiguous)
            .count();
        // Rays exactly on an edge are within any bound: the case is exercised at every offset.
        assert!(ambiguous > 0, "offset {offset}: no ray flagged");
        // Rays at the floor's inside, a unit or more from every edge (the shared diagonal x = z
        // included), are never ambiguous.
        let inside = (0..500)
            .filter(|_| {
                let o = c + Vec3::new(0.0, 50.0, 0.0);
                let (x, mut z) = (rng.f32() * 180.0 - 90.0, rng.f32() * 180.0 - 90.0);
                if (x - z).abs() < 2.0 {
                    z = if x > 0.0 { x - 10.0 } else { x + 10.0 };
                }
                let t = v(x, z);
                brute_closest_f64(&indexed, &Ray::new(o, t - o, 0.0, f32::INFINITY)).ambiguous
            })
            .count();
        assert_eq!(
            inside, 0,
            "offset {offset}: rays inside the floor flagged ambiguous"
        );
    }
}

#[test]
fn stack_overflow_is_flagged() {
    // A hand-made chain deeper than the stack: every node's right child is a leaf the ray also
    // meets, so each level pushes one entry.
    let tri = GpuTriangle {
        v0: [-1.0, -1.0, 5.0],
        prim_id: 0,
        v1: [1.0, -1.0, 5.0],
        pad1: 0,
        v2: [0.0, 1.0, 5.0],
        pad2: 0,
    };
    let b = Aabb::new(Vec3::new(-1.0, -1.0, 5.0), Vec3::new(1.0, 1.0, 5.0));
    let depth = STACK_DEPTH + 4;
    let mut nodes: Vec<GpuNode> = (0..depth)
        .map(|i| {
            GpuNode::new(
                b,
                Child::Inner(i + 1),
                b,
                Child::Leaf { first: 0, count: 1 },
            )
        })
        .collect();
    nodes.push(GpuNode::new(
        b,
        Child::Leaf { first: 0, count: 1 },
        Aabb::EMPTY,
        Child::Leaf { first: 0, count: 0 },
    ));
    let flat = FlatBvh {
        nodes,
        triangles: vec![tri],
    };
    let r = trace_closest(&flat, &Ray::new(Vec3::ZERO, Vec3::Z, 0.0, f32::INFINITY));
    assert_eq!(r.flags & FLAG_STACK_OVERFLOW, FLAG_STACK_OVERFLOW);
    assert!(r.is_hit());
    // A chain that fits does not flag.
    let (_, ok) = one_tri_scene();
    assert_eq!(
        trace_closest(&ok, &Ray::new(Vec3::ZERO, Vec3::Z, 0.0, f32::INFINITY)).flags,
        0
    );
}

#[test]
fn counters_follow_their_definitions() {
    let (_, flat) = one_tri_scene();
    let r = trace_closest(&flat, &Ray::new(Vec3::ZERO, Vec3::Z, 0.0, f32::INFINITY));
    assert_eq!((r.nodes_visited, r.tris_tested), (1, 1));
    let miss = trace_closest(
        &flat,
        &Ray::new(Vec3::ZERO, Vec3::NEG_Z, 0.0, f32::INFINITY),
    );
    assert_eq!((miss.nodes_visited, miss.tris_tested), (1, 0));
}

#[test]
fn slab_padding_is_conservative() {
    // Boxes grazed at their far corner are not culled by rounding.
    let mut rng = Rng::new(17);
    for _ in 0..20_000 {
        let lo = Vec3::new(rng.f32(), rng.f32(), rng.f32()) * 100.0;
        let hi = lo + Vec3::new(rng.f32(), rng.f32(), rng.f32()) * 10.0;
        let o = Vec3::new(rng.f32(), rng.f32(), rng.f32()) * 300.0 - 100.0;
        let target = Vec3::new(
            if rng.f32() < 0.5 { lo.x } else { hi.x },
            lo.y + (hi.y - lo.y) * rng.f32(),
            lo.z + (hi.z - lo.z) * rng.f32(),
        );
        let ray = Ray::new(o, target - o, 0.0, f32::INFINITY);
        let p = RayPrep::new(&ray);
        assert!(
            p.slab(&lo.to_array(), &hi.to_array(), 0.0, f32::INFINITY).0,
            "{ray:?} {lo} {hi}"
        );
        // The same box behind the origin (tmin < 0), and flat: the far t is negative and must
        // be padded up, not down.
        let back = Ray::new(o, o - target, f32::NEG_INFINITY, 0.0);
        let p = RayPrep::new(&back);
        for (lo, hi) in [
            (lo, hi),
            (
                Vec3::new(target.x, lo.y, lo.z),
                Vec3::new(target.x, hi.y, hi.z),
            ),
        ] {
            assert!(
                p.slab(&lo.to_array(), &hi.to_array(), back.tmin, back.tmax)
                    .0,
                "{back:?} {lo} {hi}"
            );
        }
    }
}

/// Rays whose `tmax` is their own f32 hit distance, one ULP below it or one above (visibility
/// rays to a surface point): the f32 t may lie on the other side of `tmax` than the exact t, so
/// the f64 reference flags such rays ambiguous instead of counting a mismatch (it counted 57 of
/// 512 primary rays of the room at one ULP below); every ray still equals the f32 brute force.
#[test]
fn hits_at_tmax_within_rounding_are_ambiguous_not_mismatches() {
    let mut rng = Rng::new(43);
    let tris: Vec<Triangle> = (0..3000)
        .map(|_| {
            let c = Vec3::new(rng.f32(), rng.f32(), rng.f32()) * 50.0;
            let e = |r: &mut Rng| Vec3::new(r.f32() - 0.5, r.f32() - 0.5, r.f32() - 0.5) * 12.0;
            Triangle::new(c, c + e(&mut rng), c + e(&mut rng))
        })
        .collect();
    let flat = flat_of(&tris, &BuildConfig::default());
    let base: Vec<Ray> = (0..3000)
        .map(|_| {
            let o = Vec3::new(rng.f32(), rng.f32(), rng.f32()) * 50.0;
            let d = Vec3::new(rng.f32() - 0.5, rng.f32() - 0.5, rng.f32() - 0.5);
            Ray::new(o, d, 0.0, f32::INFINITY)
        })
        .collect();
    let first = trace_closest_all(&flat, &base);
    let mut rays = Vec::new();
    for (r, h) in base.iter().zip(&first) {
        if h.is_hit() {
            let t = h.hit.t;
            for tmax in [crate::rays::next_down(t), t, crate::rays::next_up(t)] {
                rays.push(Ray::new(r.origin, r.dir, 0.0, tmax));
            }
        }
    }
    assert!(rays.len() > 6000, "{} rays", rays.len());
    let (hits, _) = compare(&tris, &flat, &rays, "tmax at the hit");
    assert!(hits * 3 >= rays.len() * 2 - 100, "{hits} of {}", rays.len());
}

/// Rays with `tmin < 0` (`(tmin, tmax]` reaches behind the origin; README "Ray files") in a
/// scene of random triangles and axis-aligned walls (flat boxes): the BVH returns the f32 brute
/// force's hit, the one of smallest t, and agrees with the f64 reference. Before, the slab test
/// padded a negative far t towards zero, culling every flat box behind the origin.
#[test]
fn rays_reaching_behind_the_origin_equal_brute_force() {
    let mut rng = Rng::new(41);
    let mut tris = Vec::new();
    for _ in 0..400 {
        let c = Vec3::new(rng.f32(), rng.f32(), rng.f32()) * 20.0;
        let e = |r: &mut Rng| Vec3::new(r.f32() - 0.5, r.f32() - 0.5, r.f32() - 0.5) * 3.0;
        tris.push(Triangle::new(c, c + e(&mut rng), c + e(&mut rng)));
    }
    for ax in 0..3 {
        for k in 0..4 {
            let (u, v) = ((ax + 1) % 3, (ax + 2) % 3);
            let p = |a: f32, b: f32| {
                let mut q = Vec3::ZERO;
                q[ax] = k as f32 * 20.0 / 3.0;
                q[u] = a;
                q[v] = b;
                q
            };
            tris.push(Triangle::new(p(0.0, 0.0), p(20.0, 0.0), p(20.0, 20.0)));
            tris.push(Triangle::new(p(0.0, 0.0), p(20.0, 20.0), p(0.0, 20.0)));
        }
    }
    let flat = flat_of(&tris, &BuildConfig::default());
    let mut rays = Vec::new();
    for i in 0..4000 {
        let o = Vec3::new(rng.f32(), rng.f32(), rng.f32()) * 20.0;
        let d = Vec3::new(rng.f32() - 0.5, rng.f32() - 0.5, rng.f32() - 0.5);
        let tmin = [-0.05, -1.0, -1e3, f32::NEG_INFINITY][i % 4];
        let tmax = if i % 8 < 4 { f32::INFINITY } else { 0.5 };
        rays.push(Ray::new(o, d, tmin, tmax));
    }
    let (hits, _) = compare(&tris, &flat, &rays, "tmin < 0");
    assert!(hits > 2500, "{hits} hits");
    // At least one closest hit lies behind the origin on a wall.
    let results = trace_closest_all(&flat, &rays);
    assert!(results
        .iter()
        .any(|r| r.is_hit() && r.hit.t < -1.0 && r.hit.prim_id as usize >= 400));
}

#[test]
fn mixed_scales_degenerate_needle_and_tiny_triangles() {
    // Mixed scales 1e-4 and 1e5, zero-area (collinear and point) triangles, needles and tiny ones.
    let mut rng = Rng::new(31);
    let mut tris = random_triangles(
        &mut rng,
        150,
        &Aabb::new(Vec3::splat(-1e5), Vec3::splat(1e5)),
        4e4,
    );
    tris.extend(random_triangles(
        &mut rng,
        150,
        &Aabb::new(Vec3::splat(-1.0), Vec3::splat(1.0)),
        1e-4,
    ));
    for k in 0..50 {
        let p = rng.in_box(&Aabb::new(Vec3::splat(-2.0), Vec3::splat(2.0)));
        let d = rng.dir();
        tris.push(Triangle::new(p, p + d, p + d * 2.0)); // collinear: zero area
        tris.push(Triangle::new(p, p, p)); // a point
        tris.push(Triangle::new(
            p,
            p + d * 3.0,
            p + d * 3.0 + rng.dir() * 1e-5,
        )); // needle
        if k % 10 == 0 {
            tris.push(Triangle::new(p, p + Vec3::X * 1e-6, p + Vec3::Y * 1e-6));
            // tiny
        }
    }
    let all = Aabb::new(Vec3::splat(-2.0), Vec3::splat(2.0));
    let mut rays = interior_rays(&mut rng, 3000, &all);
    rays.extend(exterior_rays(&mut rng, 2000, &all));
    rays.extend(exterior_rays(
        &mut rng,
        1000,
        &Aabb::new(Vec3::splat(-1e5), Vec3::splat(1e5)),
    ));
    for cfg in [
        BuildConfig::default(),
        BuildConfig {
            heuristic: Heuristic::Exact,
            ..BuildConfig::default()
        },
    ] {
        let flat = flat_of(&tris, &cfg);
        compare(&tris, &flat, &rays, "mixed scales");
    }
}

#[test]
fn nan_and_inf_vertices_never_hit() {
    // The builder rejects non-finite boxes, so the flattened tree is made by hand: one leaf holding
    // a good triangle between NaN and Inf ones, under a box that covers everything.
    let tri = |v0: [f32; 3], v1: [f32; 3], v2: [f32; 3], id| GpuTriangle {
        v0,
        prim_id: id,
        v1,
        pad1: 0,
        v2,
        pad2: 0,
    };
    let nan = f32::NAN;
    let inf = f32::INFINITY;
    let tris = vec![
        tri([nan, 0.0, 5.0], [1.0, -1.0, 5.0], [0.0, 1.0, 5.0], 0),
        tri([-1.0, -1.0, 4.0], [inf, -1.0, 4.0], [0.0, 1.0, 4.0], 1),
        tri([-1.0, -1.0, 6.0], [1.0, -1.0, 6.0], [0.0, 1.0, 6.0], 2),
        tri([-inf, -inf, 3.0], [inf, -inf, 3.0], [0.0, inf, 3.0], 3),
    ];
    let b = Aabb::new(Vec3::splat(-10.0), Vec3::splat(10.0));
    let flat = FlatBvh {
        nodes: vec![GpuNode::new(
            b,
            Child::Leaf { first: 0, count: 4 },
            Aabb::EMPTY,
            Child::Leaf { first: 0, count: 0 },
        )],
        triangles: tris,
    };
    let r = trace_closest(&flat, &Ray::new(Vec3::ZERO, Vec3::Z, 0.0, f32::INFINITY));
    assert_eq!(r.hit.prim_id, 2, "{r:?}");
    assert_eq!(r.hit.t, 6.0);
    assert!(r.hit.u.is_finite() && r.hit.v.is_finite());
}

#[test]
fn grazing_and_in_plane_rays() {
    // Rays in the plane of a triangle (grazing) must not report a hit inside the t range with a
    // NaN t, and rays skimming its edge agree with the brute force.
    let tris = vec![Triangle::new(
        Vec3::new(-1.0, -1.0, 0.0),
        Vec3::new(1.0, -1.0, 0.0),
        Vec3::new(0.0, 1.0, 0.0),
    )];
    let flat = flat_of(&tris, &BuildConfig::default());
    let mut rng = Rng::new(8);
    for _ in 0..2000 {
        let o = Vec3::new(rng.f32() * 6.0 - 3.0, rng.f32() * 6.0 - 3.0, 0.0);
        let d = Vec3::new(rng.f32() - 0.5, rng.f32() - 0.5, 0.0);
        let r = trace_closest(&flat, &Ray::new(o, d, 0.0, f32::INFINITY));
        assert!(!r.is_hit() || r.hit.t.is_finite(), "{r:?}");
        let skim = Ray::new(
            Vec3::new(o.x, -1.0, -1.0),
            Vec3::new(0.0, 1e-7 * (rng.f32() - 0.5), 1.0),
            0.0,
            f32::INFINITY,
        );
        let (t, id) = brute_f32(&tris, &skim);
        let r = trace_closest(&flat, &skim);
        assert_eq!((r.hit.prim_id, r.hit.t.to_bits()), (id, t.to_bits()));
    }
}

/// Speculative traversal finds the same closest hit (prim and t bit for bit) and the same any-hit
/// answer as the ordered loop; it tests at least as many triangles in total for closest hit (a
/// postponed leaf's hit cannot cull the nodes visited meanwhile), and the loops differ somewhere.
#[test]
fn speculative_traversal_finds_the_same_hits() {
    let mut rng = Rng::new(77);
    let scene = Aabb::new(Vec3::ZERO, Vec3::new(4.0, 2.0, 3.0));
    let tris = random_triangles(&mut rng, 2000, &scene, 0.3);
    let mut rays = interior_rays(&mut rng, 4000, &scene);
    rays.extend(exterior_rays(&mut rng, 4000, &scene));
    for cfg in crate::bvh::tests::all_configs() {
        let flat = flat_of(&tris, &cfg);
        for any_hit in [false, true] {
            let ordered = trace_all_with(&flat, &rays, any_hit, Traversal::Ordered);
            let spec = trace_all_with(&flat, &rays, any_hit, Traversal::Speculative);
            let mut differing_counters = 0;
            for (k, (o, s)) in ordered.iter().zip(&spec).enumerate() {
                if any_hit {
                    assert_eq!(o.is_hit(), s.is_hit(), "ray {k}");
                } else {
                    assert_eq!(
                        (o.hit.prim_id, o.hit.t.to_bits()),
                        (s.hit.prim_id, s.hit.t.to_bits()),
                        "ray {k}"
                    );
                }
                differing_counters += usize::from(
                    (o.nodes_visited, o.tris_tested) != (s.nodes_visited, s.tris_tested),
                );
            }
            let tris_of = |r: &[TraceResult]| r.iter().map(|t| t.tris_tested as u64).sum::<u64>();
            if !any_hit {
                assert!(tris_of(&spec) >= tris_of(&ordered));
            }
            assert!(
                differing_counters > 0,
                "{any_hit}: speculation changed nothing"
            );
        }
    }
}

/// A ray leaving a mesh vertex (tmin = 0) does not hit the triangles that share it (their exact t
/// is 0, outside `(0, tmax]`) in the f64 brute force either: no hit and nothing ambiguous on short
/// rays from every vertex of a closed box, as the f32 traversal finds (the rounded plane equation
/// gave t ≈ 1e-17 and flagged half of such rays ambiguous). With tmin < 0 the vertex itself is hit
/// at t = 0.
#[test]
fn rays_from_a_vertex_do_not_hit_its_own_triangles() {
    let (lo, hi) = (Vec3::new(-0.3, -0.2, -0.7), Vec3::new(0.9, 0.45, 0.35));
    // Rotated, so that no face lies in a coordinate plane (there the plane equation is exact).
    let rot = glam::Mat3::from_euler(glam::EulerRot::XYZ, 0.3, -0.7, 1.1);
    let corner = |i: usize| {
        rot * Vec3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        )
    };
    let faces = [
        [0, 1, 3, 2],
        [4, 6, 7, 5],
        [0, 4, 5, 1],
        [2, 3, 7, 6],
        [0, 2, 6, 4],
        [1, 5, 7, 3],
    ];
    let mut tris = Vec::new();
    for f in faces {
        let [a, b, c, d] = f.map(corner);
        tris.push(crate::geom::Triangle::new(a, b, c));
        tris.push(crate::geom::Triangle::new(a, c, d));
    }
    let ids: Vec<(u32, crate::geom::Triangle)> = tris
        .iter()
        .enumerate()
        .map(|(i, t)| (i as u32, *t))
        .collect();
    let centre = rot * ((lo + hi) * 0.5);
    let mut checked = 0;
    for i in 0..8 {
        let o = corner(i);
        for target in [
            centre,
            centre + Vec3::new(0.1, -0.05, 0.02),
            o + (centre - o) * Vec3::new(1.0, 0.3, 0.6),
        ] {
            let short = Ray::new(o, target - o, 0.0, 1e-3);
            let h = brute_closest_f64(&ids, &short);
            assert!(
                h.prim_id == NO_HIT && !h.ambiguous,
                "vertex {i} towards {target:?}: {h:?}"
            );
            let back = Ray::new(o, target - o, -1e-3, 1e-3);
            let h = brute_closest_f64(&ids, &back);
            assert!(
                h.prim_id != NO_HIT && h.t == 0.0,
                "vertex {i}, tmin < 0: {h:?}"
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 24);
}
