//! CPU reference traversal over the flattened tree ([`FlatBvh`]) — the algorithm the GPU kernels
//! run, written so that it ports line for line to GLSL — and an f64 brute-force reference.
//!
//! # The traversal (closest hit, [`trace_closest`]; any hit, [`trace_any`])
//!
//! Aila & Laine 2009 style, one fixed stack of [`STACK_DEPTH`] entries, one inner node or one leaf
//! per step ([`Traversal::Ordered`]; the speculative loop, [`Traversal::Speculative`], reorders the
//! same steps):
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
//!   2⁻²⁴), or by `1 − 2·γ(3)` where it is negative (a box behind the origin, reached when
//!   `tmin < 0`), so rounding never culls a box the ray meets; the running `[tnear, tfar]` is narrowed by
//!   compare-and-select (`if t > tnear { tnear = t }`), so a NaN from `0·inf` (origin on a slab plane
//!   with a zero direction component) is ignored (conservatively treated as inside that slab).
//! - Ray/triangle: the watertight test of Woop, Benthin & Wald 2013 ("Watertight Ray/Triangle
//!   Intersection", JCGT 2(1)), no backface culling, with the paper's f64 fallback when an edge
//!   function is exactly 0. Barycentrics: `u` = weight of v1, `v` = weight of v2. Every acceptance is
//!   a positive comparison, so NaN vertices never produce a hit.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::constants::{FLAG_STACK_OVERFLOW, NO_HIT, STACK_DEPTH};
use crate::geom::{Ray, Triangle};
use crate::layout::{Child, FlatBvh, GpuHit, GpuNode, GpuTriangle};

mod brute;
pub mod cwbvh;
mod intersect;
#[cfg(test)]
mod tests;
pub mod wide;

pub use brute::{brute_any_f64, brute_any_f64_checked, brute_closest_f64, BruteAny, BruteHit};
pub use intersect::{RayPrep, TriTest, SLAB_PAD};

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

/// How the traversal loop is organised. Every kernel variant is one of these; the CPU reference
/// follows each step for step, so hits and counters match per ray.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Traversal {
    /// One inner node or one leaf per loop pass ("if-if" in Aila & Laine's terms). The kernels'
    /// "while-while" (an inner loop over inner nodes until a leaf is reached, then a leaf loop)
    /// and "persistent" (a fixed grid fetching rays through an atomic counter) loops visit the
    /// same nodes in the same order, so this is their reference too.
    Ordered,
    /// Aila & Laine's speculative traversal, per ray: the first leaf found is postponed and
    /// traversal of inner nodes goes on until a second leaf is reached (or the stack runs empty);
    /// then the postponed leaf and the reached one are tested, in that order. Closest hit may test
    /// more nodes (the postponed leaf's hit does not cull the nodes visited meanwhile); the hit is
    /// the same. (Their warp vote, which ends the speculation when every lane holds a leaf, is
    /// left out so that a ray's counters do not depend on its neighbours.)
    Speculative,
}

/// The state of one ray's traversal: the best hit so far, the stack, the counters.
struct Walk<'a> {
    bvh: &'a FlatBvh,
    /// Per first triangle, the exact box its leaf is tested against before its triangles (the
    /// quantized kernels, [`crate::qbvh`]); `None`: no such test.
    leaf_boxes: Option<&'a [LeafBox]>,
    ray: &'a Ray,
    prep: RayPrep,
    test: TriTest,
    any_hit: bool,
    best_t: f32,
    best_prim: u32,
    best_u: f32,
    best_v: f32,
    stack: [StackEntry; STACK_DEPTH as usize],
    sp: usize,
    out: TraceResult,
}

impl<'a> Walk<'a> {
    fn new(
        bvh: &'a FlatBvh,
        leaf_boxes: Option<&'a [LeafBox]>,
        ray: &'a Ray,
        any_hit: bool,
        test: TriTest,
    ) -> Self {
        Walk {
            bvh,
            leaf_boxes,
            ray,
            prep: RayPrep::new(ray),
            test,
            any_hit,
            best_t: ray.tmax,
            best_prim: NO_HIT,
            best_u: 0.0,
            best_v: 0.0,
            stack: [StackEntry {
                link: 0,
                count: 0,
                t: 0.0,
            }; STACK_DEPTH as usize],
            sp: 0,
            out: TraceResult::MISS,
        }
    }

    /// Step 3: test both children of inner node `i`; the child to go to next (the other pushed),
    /// or `None` when neither box is hit.
    fn inner(&mut self, i: u32) -> Option<Child> {
        self.out.nodes_visited += 1;
        let node: &GpuNode = &self.bvh.nodes[i as usize];
        let (tmin, best_t) = (self.ray.tmin, self.best_t);
        let (hit_l, t_l) = self.prep.slab(&node.left_min, &node.left_max, tmin, best_t);
        let (hit_r, t_r) = self
            .prep
            .slab(&node.right_min, &node.right_max, tmin, best_t);
        if hit_l && hit_r {
            let right_first = t_r < t_l;
            let (near, far, t_far) = if right_first {
                (node.right(), node.left(), t_l)
            } else {
                (node.left(), node.right(), t_r)
            };
            if self.sp < STACK_DEPTH as usize {
                let (link, count) = far.encode();
                self.stack[self.sp] = StackEntry {
                    link,
                    count,
                    t: t_far,
                };
                self.sp += 1;
            } else {
                self.out.flags |= FLAG_STACK_OVERFLOW;
            }
            Some(near)
        } else if hit_l {
            Some(node.left())
        } else if hit_r {
            Some(node.right())
        } else {
            None
        }
    }

    /// Step 4: test the leaf's triangles; true when an any-hit query is answered. With leaf
    /// boxes, a leaf whose exact box the ray misses (within the best hit) tests none.
    fn leaf(&mut self, first: u32, count: u32) -> bool {
        if let (Some(boxes), true) = (self.leaf_boxes, count > 0) {
            let b = &boxes[first as usize];
            if !self.prep.slab(&b.0, &b.1, self.ray.tmin, self.best_t).0 {
                return false;
            }
        }
        for k in first..first + count {
            self.out.tris_tested += 1;
            let tri: &GpuTriangle = &self.bvh.triangles[k as usize];
            if let Some((t, u, v)) =
                self.prep
                    .intersect_with(self.test, tri, self.ray.tmin, self.best_t)
            {
                if t < self.best_t || (t == self.best_t && tri.prim_id < self.best_prim) {
                    self.best_t = t;
                    self.best_prim = tri.prim_id;
                    self.best_u = u;
                    self.best_v = v;
                    if self.any_hit {
                        return true;
                    }
                }
            }
        }
        false
    }

    /// Step 5: the next stack entry that can still hold a hit, or `None` when the stack is empty.
    fn pop(&mut self) -> Option<Child> {
        while self.sp > 0 {
            self.sp -= 1;
            let e = self.stack[self.sp];
            if self.any_hit || e.t <= self.best_t {
                return Some(Child::decode(e.link, e.count));
            }
        }
        None
    }

    fn finish(mut self) -> TraceResult {
        if self.best_prim != NO_HIT {
            self.out.hit = GpuHit {
                t: self.best_t,
                prim_id: self.best_prim,
                u: self.best_u,
                v: self.best_v,
            };
        }
        self.out
    }

    /// The ordered loop: one inner node or one leaf per pass.
    fn ordered(mut self) -> TraceResult {
        let mut cur = Some(Child::Inner(0));
        while let Some(c) = cur {
            cur = match c {
                Child::Inner(i) => match self.inner(i) {
                    Some(next) => Some(next),
                    None => self.pop(),
                },
                Child::Leaf { first, count } => {
                    if self.leaf(first, count) {
                        break;
                    }
                    self.pop()
                }
            };
        }
        self.finish()
    }

    /// The speculative loop ([`Traversal::Speculative`]).
    fn speculative(mut self) -> TraceResult {
        let mut cur = Some(Child::Inner(0));
        while cur.is_some() {
            // Inner phase: postpone the first leaf reached, stop at the second.
            let mut postponed = None;
            while let Some(c) = cur {
                match c {
                    Child::Inner(i) => cur = self.inner(i).or_else(|| self.pop()),
                    leaf @ Child::Leaf { .. } if postponed.is_none() => {
                        postponed = Some(leaf);
                        cur = self.pop();
                    }
                    Child::Leaf { .. } => break,
                }
            }
            // Leaf phase: the postponed leaf, then the one reached (if any).
            if let Some(Child::Leaf { first, count }) = postponed {
                if self.leaf(first, count) {
                    return self.finish();
                }
            }
            if let Some(Child::Leaf { first, count }) = cur {
                if self.leaf(first, count) {
                    return self.finish();
                }
                cur = self.pop();
            }
        }
        self.finish()
    }
}

/// A leaf's exact box (lower, upper corner) for [`trace_all_leaf_boxes`].
pub type LeafBox = ([f32; 3], [f32; 3]);

fn traverse(
    bvh: &FlatBvh,
    leaf_boxes: Option<&[LeafBox]>,
    ray: &Ray,
    any_hit: bool,
    traversal: Traversal,
    test: TriTest,
) -> TraceResult {
    if !ray_is_valid(ray) || bvh.nodes.is_empty() {
        return TraceResult::MISS;
    }
    let walk = Walk::new(bvh, leaf_boxes, ray, any_hit, test);
    match traversal {
        Traversal::Ordered => walk.ordered(),
        Traversal::Speculative => walk.speculative(),
    }
}

/// [`trace_closest_all`] or [`trace_any_all`] with the loop organised as `traversal`, in
/// parallel (rayon), results in ray order.
pub fn trace_all_with(
    bvh: &FlatBvh,
    rays: &[Ray],
    any_hit: bool,
    traversal: Traversal,
) -> Vec<TraceResult> {
    trace_all_ref(bvh, rays, any_hit, traversal, TriTest::WatertightFp64)
}

/// [`trace_all_with`] with the triangle test `test`: the reference of a kernel built without the
/// f64 fallback ([`TriTest::Watertight`]) or with Möller–Trumbore.
pub fn trace_all_ref(
    bvh: &FlatBvh,
    rays: &[Ray],
    any_hit: bool,
    traversal: Traversal,
    test: TriTest,
) -> Vec<TraceResult> {
    trace_all_leaf_boxes(bvh, None, rays, any_hit, traversal, test)
}

/// [`trace_all_ref`] where, with `leaf_boxes` (indexed by a leaf's first triangle), a leaf is
/// entered only when the ray also meets its exact box within the best hit: the reference of the
/// quantized kernels ([`crate::qbvh::QuantizedBvh::reference`]).
pub fn trace_all_leaf_boxes(
    bvh: &FlatBvh,
    leaf_boxes: Option<&[LeafBox]>,
    rays: &[Ray],
    any_hit: bool,
    traversal: Traversal,
    test: TriTest,
) -> Vec<TraceResult> {
    rays.par_iter()
        .map(|r| traverse(bvh, leaf_boxes, r, any_hit, traversal, test))
        .collect()
}

/// Closest hit of `ray` in `bvh` (see the module docs for the algorithm and the tie-break).
pub fn trace_closest(bvh: &FlatBvh, ray: &Ray) -> TraceResult {
    traverse(
        bvh,
        None,
        ray,
        false,
        Traversal::Ordered,
        TriTest::WatertightFp64,
    )
}

/// Any hit of `ray` in `bvh` with t in `(tmin, tmax]`: stops at the first one found.
pub fn trace_any(bvh: &FlatBvh, ray: &Ray) -> TraceResult {
    traverse(
        bvh,
        None,
        ray,
        true,
        Traversal::Ordered,
        TriTest::WatertightFp64,
    )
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
