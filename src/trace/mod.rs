//! CPU reference traversal over the flattened tree ([`FlatBvh`]) — the algorithm the GPU kernels
//! run, written so that it ports line for line to GLSL — and an f64 brute-force reference.
//!
//! # The traversal (closest hit, [`trace_closest`]; any hit, [`trace_any`])
//!
//! Aila & Laine 2009 style, while-while, one fixed stack of [`STACK_DEPTH`] entries:
//!
//! 1. Reject invalid rays up front with a clean miss and zero counters: any NaN or infinite origin or
//!    direction component, a zero direction, a NaN `tmin`/`tmax`, or `tmin > tmax`.
//! 2. `best = (t: tmax, prim: NO_HIT)`. Start at inner node 0 (a tree with no node is a miss).
//! 3. **Inner node**: `nodes_visited += 1`. Slab-test both children's boxes (see below) against
//!    `[tmin, best.t]` (any hit: `[tmin, tmax]`). Both hit: go to the nearer one (smaller entry t;
//!    at equal entry t the **left**), push the other with its entry t. One hit: go to it. None: pop.
//! 4. **Leaf**: test its triangles in array order (`tris_tested += 1` each). A hit at `t` in
//!    `(tmin, best.t]`, certified beyond `tmin` ([`RayPrep::intersect`]), replaces `best` when `t < best.t`, or `t == best.t` and its prim id is lower
//!    (deterministic tie-break for coplanar overlaps). Any hit returns at the first accepted hit.
//!    Then pop.
//! 5. **Pop**: take the top entry; closest hit skips entries whose entry t is `> best.t`. Empty stack:
//!    done. A push onto a full stack drops that child and sets [`FLAG_STACK_OVERFLOW`] in the result
//!    (the builder caps depth so this never happens for its trees; the flag makes it visible).
//!
//! Counter definitions (the GPU's counting kernel copies them): `nodes_visited` = inner nodes whose
//! two child boxes were tested; `tris_tested` = ray/triangle tests performed.
//!
//! # The tests
//!
//! - Slab test after Ize 2013 ("Robust BVH Ray Traversal", JCGT 2(2)) as in pbrt-v3: per axis the
//!   near/far planes are chosen by the sign bit of the direction, `t = (plane − o)·(1/d)` with
//!   `1/±0 = ±inf`; the far t of each axis is multiplied by `1 + 2·γ(3)` (γ(n) = nε/(1 − nε), ε =
//!   2⁻²⁴) so rounding never culls a box the ray meets; the running `[tnear, tfar]` is narrowed by
//!   compare-and-select (`if t > tnear { tnear = t }`), so a NaN from `0·inf` (origin on a slab plane
//!   with a zero direction component) is ignored (conservatively treated as inside that slab).
//! - Ray/triangle: the watertight test of Woop, Benthin & Wald 2013 ("Watertight Ray/Triangle
//!   Intersection", JCGT 2(1)), no backface culling, with the paper's f64 fallback when an edge
//!   function is exactly 0. Barycentrics: `u` = weight of v1, `v` = weight of v2. Every acceptance is
//!   a positive comparison, so NaN vertices never produce a hit.

use rayon::prelude::*;

use crate::constants::{FLAG_STACK_OVERFLOW, NO_HIT, STACK_DEPTH};
use crate::geom::{Ray, Triangle};
use crate::layout::{Child, FlatBvh, GpuHit, GpuNode, GpuTriangle};

mod brute;
mod intersect;
#[cfg(test)]
mod tests;

pub use brute::{brute_any_f64, brute_any_f64_checked, brute_closest_f64, BruteAny, BruteHit};
pub use intersect::{RayPrep, SLAB_PAD};

/// A traced ray: the hit (or a miss: `t = +inf`, `prim_id = NO_HIT`), counters and flags.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TraceResult {
    /// Hit distance, primitive id and barycentrics (a miss has `t = +inf`, `prim_id = NO_HIT`).
    pub hit: GpuHit,
    /// Inner nodes whose two child boxes were tested.
    pub nodes_visited: u32,
    /// Ray/triangle tests performed.
    pub tris_tested: u32,
    /// [`FLAG_STACK_OVERFLOW`] when a push found the stack full (result not trusted).
    pub flags: u32,
}

impl TraceResult {
    /// A miss with zero counters.
    pub const MISS: TraceResult = TraceResult {
        hit: GpuHit {
            t: f32::INFINITY,
            prim_id: NO_HIT,
            u: 0.0,
            v: 0.0,
        },
        nodes_visited: 0,
        tris_tested: 0,
        flags: 0,
    };

    /// True when the ray hit a triangle.
    pub fn is_hit(&self) -> bool {
        self.hit.prim_id != NO_HIT
    }
}

/// True when the ray can be traced (step 1 of the module docs).
pub fn ray_is_valid(ray: &Ray) -> bool {
    ray.origin.is_finite()
        && ray.dir.is_finite()
        && ray.dir != glam::Vec3::ZERO
        && !ray.tmin.is_nan()
        && !ray.tmax.is_nan()
        && ray.tmin <= ray.tmax
}

#[derive(Clone, Copy)]
struct StackEntry {
    link: u32,
    count: u32,
    t: f32,
}

fn traverse(bvh: &FlatBvh, ray: &Ray, any_hit: bool) -> TraceResult {
    let mut out = TraceResult::MISS;
    if !ray_is_valid(ray) || bvh.nodes.is_empty() {
        return out;
    }
    let prep = RayPrep::new(ray);
    let mut best_t = ray.tmax;
    let mut best_prim = NO_HIT;
    let (mut best_u, mut best_v) = (0.0f32, 0.0f32);
    let mut stack = [StackEntry {
        link: 0,
        count: 0,
        t: 0.0,
    }; STACK_DEPTH as usize];
    let mut sp = 0usize;
    let mut cur = Child::Inner(0);
    loop {
        match cur {
            Child::Inner(i) => {
                out.nodes_visited += 1;
                let node: &GpuNode = &bvh.nodes[i as usize];
                let (hit_l, t_l) = prep.slab(&node.left_min, &node.left_max, ray.tmin, best_t);
                let (hit_r, t_r) = prep.slab(&node.right_min, &node.right_max, ray.tmin, best_t);
                if hit_l && hit_r {
                    let right_first = t_r < t_l;
                    let (near, far, t_far) = if right_first {
                        (node.right(), node.left(), t_l)
                    } else {
                        (node.left(), node.right(), t_r)
                    };
                    if sp < STACK_DEPTH as usize {
                        let (link, count) = far.encode();
                        stack[sp] = StackEntry {
                            link,
                            count,
                            t: t_far,
                        };
                        sp += 1;
                    } else {
                        out.flags |= FLAG_STACK_OVERFLOW;
                    }
                    cur = near;
                    continue;
                } else if hit_l {
                    cur = node.left();
                    continue;
                } else if hit_r {
                    cur = node.right();
                    continue;
                }
            }
            Child::Leaf { first, count } => {
                for k in first..first + count {
                    out.tris_tested += 1;
                    let tri: &GpuTriangle = &bvh.triangles[k as usize];
                    if let Some((t, u, v)) = prep.intersect(tri, ray.tmin, best_t) {
                        if t < best_t || (t == best_t && tri.prim_id < best_prim) {
                            best_t = t;
                            best_prim = tri.prim_id;
                            best_u = u;
                            best_v = v;
                            if any_hit {
                                out.hit = GpuHit {
                                    t,
                                    prim_id: best_prim,
                                    u,
                                    v,
                                };
                                return out;
                            }
                        }
                    }
                }
            }
        }
        // Pop the next entry that can still hold a hit.
        loop {
            if sp == 0 {
                if best_prim != NO_HIT {
                    out.hit = GpuHit {
                        t: best_t,
                        prim_id: best_prim,
                        u: best_u,
                        v: best_v,
                    };
                }
                return out;
            }
            sp -= 1;
            let e = stack[sp];
            if any_hit || e.t <= best_t {
                cur = Child::decode(e.link, e.count);
                break;
            }
        }
    }
}

/// Closest hit of `ray` in `bvh` (see the module docs for the algorithm and the tie-break).
pub fn trace_closest(bvh: &FlatBvh, ray: &Ray) -> TraceResult {
    traverse(bvh, ray, false)
}

/// Any hit of `ray` in `bvh` with t in `(tmin, tmax]`: stops at the first one found.
pub fn trace_any(bvh: &FlatBvh, ray: &Ray) -> TraceResult {
    traverse(bvh, ray, true)
}

/// [`trace_closest`] for every ray, in parallel (rayon), results in ray order.
pub fn trace_closest_all(bvh: &FlatBvh, rays: &[Ray]) -> Vec<TraceResult> {
    rays.par_iter().map(|r| trace_closest(bvh, r)).collect()
}

/// [`trace_any`] for every ray, in parallel (rayon), results in ray order.
pub fn trace_any_all(bvh: &FlatBvh, rays: &[Ray]) -> Vec<TraceResult> {
    rays.par_iter().map(|r| trace_any(bvh, r)).collect()
}

/// The scene's triangles as the flattened tree stores them, for the brute-force references.
pub fn triangles_of(bvh: &FlatBvh) -> Vec<(u32, Triangle)> {
    bvh.triangles
        .iter()
        .map(|t| {
            (
                t.prim_id,
                Triangle::new(t.v0.into(), t.v1.into(), t.v2.into()),
            )
        })
        .collect()
}
