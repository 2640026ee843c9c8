//! The CPU reference traversal of compressed 8-wide trees ([`crate::cwbvh::CwBvh`], issue 18):
//! Ylitie, Karras & Laine's (HPG 2017, §4) node-group traversal, step for step what
//! `glsl/trace_cwbvh.comp` runs, with the binary traversal's slab test (on the decoded f32 box),
//! watertight triangle test, tie rule (equal t: the lower primitive id) and counters.
//!
//! A **node group** is a node's children not yet visited: the base index of its inner children,
//! an 8-bit hit mask in bits 24…31 and the node's `imask`. Child slot k of a visited node, hit by
//! the slab test against `(tmin, best t]`, sets bit `24 + (k ^ (7 ^ oct))` for an inner child
//! (oct: bit 2 the sign of dir.x, bit 1 of dir.y, bit 0 of dir.z) and the bits of its triangles
//! (`tri_base + bit`, bits 0…23) for a leaf. The node's triangles hit are tested at once
//! (highest bit first); then the node's inner child hit with the smallest entry t (the first
//! slot of equals) is taken, the rest of the group pushed (when not empty), and that child
//! visited; a group taken from the stack gives its highest bit first (slot order by the ray's
//! octant: slot `oct` first); an empty group pops the stack. So one entry t per node is kept only
//! while its children are tested: culling happens when a node's children are tested. The nearest
//! child first (instead of Ylitie et al.'s octant order for every child) tests 6–13 % fewer
//! triangles per interior and diffuse ray on Sibenik (CPU counts, 2026-12-20). Counters: nodes visited
//! (nodes whose child boxes were tested), child boxes tested (non-empty slots), triangles tested.

use rayon::prelude::*;

use super::wide::WideTrace;
use super::{ray_is_valid, RayPrep, TraceResult, TriTest};
use crate::constants::{CW_STACK_DEPTH, FLAG_STACK_OVERFLOW, NO_HIT};
use crate::cwbvh::CwBvh;
use crate::geom::Ray;
use crate::layout::GpuHit;

/// The ray's octant: bit 2 set when dir.x's sign bit is, bit 1 dir.y, bit 0 dir.z.
pub fn octant(prep: &RayPrep) -> u32 {
    (u32::from(prep.neg[0]) << 2) | (u32::from(prep.neg[1]) << 1) | u32::from(prep.neg[2])
}

/// Closest hit (`any_hit` false) or any hit of `ray` in `tree`.
pub fn trace_cw(tree: &CwBvh, ray: &Ray, any_hit: bool) -> WideTrace {
    trace_cw_with(tree, ray, any_hit, TriTest::WatertightFp64)
}

/// [`trace_cw`] with the triangle test `test` (the reference of the kernel built without the f64
/// fallback: [`TriTest::Watertight`]).
pub fn trace_cw_with(tree: &CwBvh, ray: &Ray, any_hit: bool, test: TriTest) -> WideTrace {
    let mut out = WideTrace {
        result: TraceResult::MISS,
        boxes_tested: 0,
    };
    if !ray_is_valid(ray) || tree.nodes.is_empty() {
        return out;
    }
    let prep = RayPrep::new(ray);
    let oct_inv = 7 ^ octant(&prep);
    let (mut best_t, mut best_prim, mut best_u, mut best_v) = (ray.tmax, NO_HIT, 0.0, 0.0);
    let mut stack = [(0u32, 0u32); CW_STACK_DEPTH as usize];
    let mut sp = 0usize;
    // The root as a group of one: base 0, bit 31 (any slot with imask 0 is rank 0).
    let mut group = (0u32, 0x8000_0000u32);
    // The bit to take next when the last node had inner children hit: its nearest one's.
    let mut nearest: Option<u32> = None;
    'walk: loop {
        let bit = match nearest.take() {
            Some(b) => b,
            None => {
                if group.1 & 0xFF00_0000 == 0 {
                    if sp == 0 {
                        break;
                    }
                    sp -= 1;
                    group = stack[sp];
                }
                31 - group.1.leading_zeros()
            }
        };
        group.1 &= !(1 << bit);
        if group.1 & 0xFF00_0000 != 0 {
            if sp < stack.len() {
                stack[sp] = group;
                sp += 1;
            } else {
                out.result.flags |= FLAG_STACK_OVERFLOW;
            }
        }
        let slot = (bit - 24) ^ oct_inv;
        let imask = group.1 & 0xFF;
        let index = group.0 + (imask & ((1 << slot) - 1)).count_ones();
        let node = &tree.nodes[index as usize];
        out.result.nodes_visited += 1;
        let mut hits = 0u32;
        let mut near_t = f32::INFINITY;
        for k in 0..8 {
            let m = u32::from(node.meta[k]);
            if m == 0 {
                continue;
            }
            out.boxes_tested += 1;
            let (lo, hi) = node.child_box(k);
            let (hit, tn) = prep.slab(&lo, &hi, ray.tmin, best_t);
            if hit {
                if m & 0b11000 == 0b11000 {
                    let b = (m & 31) ^ oct_inv;
                    hits |= 1 << b;
                    if tn < near_t {
                        (near_t, nearest) = (tn, Some(b));
                    }
                } else {
                    hits |= (m >> 5) << (m & 31);
                }
            }
        }
        let mut tri_hits = hits & 0x00FF_FFFF;
        while tri_hits != 0 {
            let b = 31 - tri_hits.leading_zeros();
            tri_hits &= !(1 << b);
            out.result.tris_tested += 1;
            let tri = &tree.triangles[(node.tri_base + b) as usize];
            if let Some((t, u, v)) = prep.intersect_with(test, tri, ray.tmin, best_t) {
                if t < best_t || (t == best_t && tri.prim_id < best_prim) {
                    (best_t, best_prim, best_u, best_v) = (t, tri.prim_id, u, v);
                    if any_hit {
                        break 'walk;
                    }
                }
            }
        }
        group = (
            node.child_base,
            (hits & 0xFF00_0000) | u32::from(node.imask),
        );
    }
    if best_prim != NO_HIT {
        out.result.hit = GpuHit {
            t: best_t,
            prim_id: best_prim,
            u: best_u,
            v: best_v,
        };
    }
    out
}

/// [`trace_cw`] for every ray, in parallel (rayon), results in ray order.
pub fn trace_cw_all(tree: &CwBvh, rays: &[Ray], any_hit: bool) -> Vec<WideTrace> {
    trace_cw_all_with(tree, rays, any_hit, TriTest::WatertightFp64)
}

/// [`trace_cw_with`] for every ray, in parallel (rayon), results in ray order.
pub fn trace_cw_all_with(
    tree: &CwBvh,
    rays: &[Ray],
    any_hit: bool,
    test: TriTest,
) -> Vec<WideTrace> {
    rays.par_iter()
        .map(|r| trace_cw_with(tree, r, any_hit, test))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::testutil::{interior_rays, random_triangles, Rng};
    use crate::bvh::{build_triangles, collapse, BuildConfig, Heuristic};
    use crate::cwbvh::compressed_config;
    use crate::geom::{Aabb, Triangle};
    use crate::trace::{trace_any, trace_closest};
    use glam::Vec3;

    /// The compressed traversal finds the binary traversal's hit for every ray (closest: the same
    /// primitive and t; any hit: hit or not), on random, large-triangle, coplanar-copy and
    /// far-from-origin scenes (where the quantized boxes' f32 decode rounds), SAH and SIROH
    /// trees, leaf bounds 3 and 8 (big leaves split); a visited node tests at most 8 boxes; no
    /// overflow.
    #[test]
    fn compressed_traversal_finds_the_binary_traversals_hits() {
        let mut rng = Rng::new(31);
        let unit = Aabb::new(Vec3::ZERO, Vec3::new(10.0, 4.0, 6.0));
        let far = Aabb::new(
            Vec3::splat(-2.0e5),
            Vec3::new(-2.0e5 + 10.0, -2.0e5 + 4.0, -2.0e5 + 6.0),
        );
        let mut scenes = vec![
            random_triangles(&mut rng, 2000, &unit, 0.8),
            random_triangles(&mut rng, 300, &unit, 4.0),
            random_triangles(&mut rng, 1500, &far, 0.6),
        ];
        let base = random_triangles(&mut rng, 100, &unit, 1.0);
        scenes.push(base.iter().chain(base.iter()).copied().collect());
        for tris in &scenes {
            let bounds = tris.iter().fold(Aabb::EMPTY, |a, t| a.union(t.bounds()));
            let rays = interior_rays(&mut rng, 3000, &bounds);
            for h in [Heuristic::Sah, Heuristic::Siroh] {
                for max_leaf in [3, 8] {
                    let cfg = BuildConfig {
                        heuristic: h,
                        max_leaf,
                        ..BuildConfig::default()
                    };
                    let bin = build_triangles(tris, &cfg).unwrap();
                    let flat = bin.flatten(tris);
                    let wide = collapse(&bin, 8, &compressed_config(&cfg)).unwrap();
                    let cw = CwBvh::new(&wide, tris).unwrap();
                    cw.validate().unwrap();
                    let (mut hits, mut misses) = (0, 0);
                    for r in &rays {
                        let a = trace_closest(&flat, r);
                        let b = trace_cw(&cw, r, false);
                        assert_eq!(
                            (a.hit.prim_id, a.hit.t.to_bits()),
                            (b.result.hit.prim_id, b.result.hit.t.to_bits()),
                            "{h} leaf {max_leaf}: closest hit differs for {r:?}"
                        );
                        assert_eq!(b.result.flags, 0);
                        let c = trace_any(&flat, r);
                        let d = trace_cw(&cw, r, true);
                        assert_eq!(c.is_hit(), d.result.is_hit(), "{h}: any hit");
                        assert!(b.boxes_tested <= 8 * b.result.nodes_visited);
                        assert!(b.result.nodes_visited >= 1);
                        assert!(d.result.tris_tested <= b.result.tris_tested || d.result.is_hit());
                        if a.is_hit() {
                            hits += 1;
                        } else {
                            misses += 1;
                        }
                    }
                    assert!(hits > 100 && misses > 0, "{h}: {hits} hits");
                }
            }
        }
    }

    /// Invalid rays are misses with zero counters; a valid ray through a one-triangle scene hits.
    #[test]
    fn invalid_rays_are_misses() {
        let tris = vec![Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y)];
        let cfg = compressed_config(&BuildConfig::default());
        let wide = collapse(&build_triangles(&tris, &cfg).unwrap(), 8, &cfg).unwrap();
        let cw = CwBvh::new(&wide, &tris).unwrap();
        for r in [
            Ray::new(Vec3::NAN, Vec3::Z, 0.0, 1.0),
            Ray::new(Vec3::ZERO, Vec3::ZERO, 0.0, 1.0),
            Ray::new(Vec3::ZERO, Vec3::Z, 2.0, 1.0),
            Ray::new(Vec3::ZERO, Vec3::new(f32::INFINITY, 0.0, 1.0), 0.0, 1.0),
        ] {
            let t = trace_cw(&cw, &r, false);
            assert!(!t.result.is_hit());
            assert_eq!((t.result.nodes_visited, t.boxes_tested), (0, 0));
        }
        for dir in [Vec3::Z, -Vec3::Z] {
            let o = Vec3::new(0.2, 0.2, 0.0) - dir;
            let r = Ray::new(o, dir, 0.0, f32::INFINITY);
            let t = trace_cw(&cw, &r, false);
            assert!(t.result.is_hit(), "{dir}");
            assert_eq!((t.result.nodes_visited, t.result.tris_tested), (1, 1));
        }
    }
}
