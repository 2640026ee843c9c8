//! End-point overlap (EPO) of a tree (Aila, Karras & Laine 2013, "On quality metrics of bounding
//! volume hierarchies", HPG 2013): how much of the scene's surface — where rays end — lies inside
//! boxes of nodes that do not hold it. A ray that ends on such a surface cannot have culled that
//! node by its hit distance, so SAH, which assumes rays pass through every box they meet, misses
//! this cost.
//!
//! With S the scene's surface (every triangle), Q(n) the triangles of node n's subtree, box(n)
//! the node's closed box and A(·) area:
//!
//! ```text
//! EPO = Σ_n c(n) · A((S \ Q(n)) ∩ box(n)) / A(S),   c(n) = C_T for inner nodes, C_I·N(n) for leaves
//! ```
//!
//! (N(n) the leaf's triangle count: the work a ray ending in the leaf's box does there, as in the
//! SAH cost of this crate). The three sums are kept apart ([`Epo`]), so the paper's other leaf
//! weighting (C_I per leaf) is `ct·inner + ci·leaf`.
//!
//! Computed exactly (up to f64 rounding): per triangle, in parallel, the tree is walked from the
//! root into every node whose box meets it; the triangle is clipped to that box (Sutherland–Hodgman
//! against the six planes, in f64) and the clipped polygon's area added, except on the triangle's
//! own path from the root to its leaf (those nodes hold it). A child's box lies inside its parent's,
//! so a node whose box holds none of the triangle's area is not descended. Boxes are closed: a
//! triangle lying in a face of a box counts as inside (a ray ending there enters the box).

use glam::DVec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::tree::{Bvh, NodeKind};
use crate::geom::{Aabb, Triangle};
use crate::layout::{Child, FlatBvh};

/// A tree's end-point overlap, and its parts (each a sum over nodes of the overlapping area,
/// divided by the total triangle area).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Epo {
    /// `ct·inner + ci·leaf_tris`: the EPO of the module docs.
    pub epo: f64,
    /// Σ over inner nodes of the foreign area in the node's box / total area.
    pub inner: f64,
    /// Σ over leaves of the foreign area in the leaf's box / total area.
    pub leaf: f64,
    /// Σ over leaves of triangle count × the foreign area in the leaf's box / total area.
    pub leaf_tris: f64,
    /// Total area of the scene's triangles (the normaliser).
    pub total_area: f64,
    /// Time to compute it, ms.
    pub ms: f64,
}

/// One node of the tree as EPO sees it: box, depth, and children or a leaf's triangle range.
#[derive(Clone, Copy, Debug)]
struct Node {
    lo: DVec3,
    hi: DVec3,
    depth: u32,
    /// Inner: the two children's indices; leaf: `(first, count)` into the triangle list.
    a: u32,
    b: u32,
    leaf: bool,
}

/// A tree flattened for the EPO walk: nodes (root 0), triangles in leaf order, per triangle its
/// leaf, per node its parent.
struct View {
    nodes: Vec<Node>,
    parent: Vec<u32>,
    tris: Vec<[DVec3; 3]>,
    leaf_of: Vec<u32>,
}

fn dvec(v: glam::Vec3) -> DVec3 {
    v.as_dvec3()
}

impl View {
    fn push(&mut self, bounds: &Aabb, depth: u32, parent: u32) -> u32 {
        let i = self.nodes.len() as u32;
        self.nodes.push(Node {
            lo: dvec(bounds.min),
            hi: dvec(bounds.max),
            depth,
            a: 0,
            b: 0,
            leaf: false,
        });
        self.parent.push(parent);
        i
    }

    fn set_leaf(&mut self, i: u32, first: u32, count: u32) {
        let n = &mut self.nodes[i as usize];
        (n.a, n.b, n.leaf) = (first, count, true);
        for k in first..first + count {
            self.leaf_of[k as usize] = i;
        }
    }

    /// From the builder's tree; `triangles` indexed as the tree's primitives.
    fn of_bvh(bvh: &Bvh, triangles: &[Triangle]) -> View {
        let tris: Vec<[DVec3; 3]> = bvh
            .prim_order
            .iter()
            .map(|&p| triangles[p as usize].v.map(dvec))
            .collect();
        let mut v = View {
            nodes: Vec::with_capacity(bvh.nodes.len()),
            parent: Vec::with_capacity(bvh.nodes.len()),
            leaf_of: vec![u32::MAX; tris.len()],
            tris,
        };
        // (builder node, view parent, depth); the view's index of each node is its push order.
        let mut stack = vec![(0u32, u32::MAX, 0u32)];
        let mut children: Vec<(u32, u32)> = Vec::new();
        while let Some((i, parent, depth)) = stack.pop() {
            let node = &bvh.nodes[i as usize];
            let at = v.push(&node.bounds, depth, parent);
            if parent != u32::MAX {
                children.push((parent, at));
            }
            match node.kind {
                NodeKind::Leaf { first, count } => v.set_leaf(at, first, count),
                NodeKind::Inner { left, right } => {
                    stack.push((right, at, depth + 1));
                    stack.push((left, at, depth + 1));
                }
            }
        }
        v.link(&children);
        v
    }

    /// From the GPU layout (inner nodes holding both children's boxes); empty children (count 0,
    /// the one-leaf tree's right slot) are left out.
    fn of_flat(flat: &FlatBvh) -> View {
        let tris: Vec<[DVec3; 3]> = flat
            .triangles
            .iter()
            .map(|t| [t.v0, t.v1, t.v2].map(|a| DVec3::from(a.map(f64::from))))
            .collect();
        let mut v = View {
            nodes: Vec::with_capacity(2 * flat.nodes.len() + 1),
            parent: Vec::with_capacity(2 * flat.nodes.len() + 1),
            leaf_of: vec![u32::MAX; tris.len()],
            tris,
        };
        let mut children: Vec<(u32, u32)> = Vec::new();
        if flat.nodes.is_empty() {
            return v;
        }
        let root_box = |n: &crate::layout::GpuNode| {
            let (l, r) = (n.left(), n.right());
            let mut b = Aabb::EMPTY;
            for (c, lo, hi) in [(l, n.left_min, n.left_max), (r, n.right_min, n.right_max)] {
                if !matches!(c, Child::Leaf { count: 0, .. }) {
                    b = b.union(Aabb::new(lo.into(), hi.into()));
                }
            }
            b
        };
        // The flat root is an inner node, except for a one-leaf tree (its left slot).
        let root = &flat.nodes[0];
        if let Child::Leaf { count: 0, .. } = root.right() {
            if let Child::Leaf { first, count } = root.left() {
                let at = v.push(&root_box(root), 0, u32::MAX);
                v.set_leaf(at, first, count);
                return v;
            }
        }
        let at = v.push(&root_box(root), 0, u32::MAX);
        let mut stack = vec![(0u32, at)];
        while let Some((i, at)) = stack.pop() {
            let n = &flat.nodes[i as usize];
            let depth = v.nodes[at as usize].depth + 1;
            for (c, lo, hi) in [
                (n.left(), n.left_min, n.left_max),
                (n.right(), n.right_min, n.right_max),
            ] {
                let b = Aabb::new(lo.into(), hi.into());
                match c {
                    Child::Leaf { count: 0, .. } => {}
                    Child::Leaf { first, count } => {
                        let c_at = v.push(&b, depth, at);
                        children.push((at, c_at));
                        v.set_leaf(c_at, first, count);
                    }
                    Child::Inner(j) => {
                        let c_at = v.push(&b, depth, at);
                        children.push((at, c_at));
                        stack.push((j, c_at));
                    }
                }
            }
        }
        v.link(&children);
        v
    }

    /// Record each inner node's two children (in the order they were pushed).
    fn link(&mut self, children: &[(u32, u32)]) {
        let mut seen = vec![0u8; self.nodes.len()];
        for &(p, c) in children {
            let n = &mut self.nodes[p as usize];
            if seen[p as usize] == 0 {
                n.a = c;
            } else {
                n.b = c;
            }
            seen[p as usize] += 1;
        }
    }
}

/// The area of triangle `t` inside the closed box `[lo, hi]`: the triangle clipped against the six
/// planes (Sutherland–Hodgman), then the clipped polygon's area. Degenerate (zero-area) triangles
/// give 0; a triangle in a face plane of the box counts as inside it.
pub fn clipped_area(t: &[DVec3; 3], lo: DVec3, hi: DVec3) -> f64 {
    // A convex polygon clipped by 6 planes gains at most one vertex per plane: 3 + 6.
    const MAX: usize = 9;
    let mut poly = [DVec3::ZERO; MAX];
    let mut next = [DVec3::ZERO; MAX];
    poly[..3].copy_from_slice(t);
    let mut n = 3;
    for axis in 0..3 {
        for (bound, keep_above) in [(lo[axis], true), (hi[axis], false)] {
            // Signed distance inside the half-space: ≥ 0 is kept.
            let d = |p: DVec3| {
                if keep_above {
                    p[axis] - bound
                } else {
                    bound - p[axis]
                }
            };
            let mut m = 0;
            for i in 0..n {
                let (p, q) = (poly[i], poly[(i + 1) % n]);
                let (dp, dq) = (d(p), d(q));
                if dp >= 0.0 {
                    next[m] = p;
                    m += 1;
                }
                if (dp >= 0.0) != (dq >= 0.0) {
                    let s = dp / (dp - dq);
                    let mut x = p + (q - p) * s;
                    // The crossing lies on the plane: put it there exactly.
                    x[axis] = bound;
                    next[m] = x;
                    m += 1;
                }
            }
            n = m;
            if n < 3 {
                return 0.0;
            }
            std::mem::swap(&mut poly, &mut next);
        }
    }
    polygon_area(&poly[..n])
}

/// Area of a planar polygon in 3-D: half the length of the sum of its edges' cross products.
fn polygon_area(p: &[DVec3]) -> f64 {
    let mut s = DVec3::ZERO;
    for i in 1..p.len() - 1 {
        s += (p[i] - p[0]).cross(p[i + 1] - p[0]);
    }
    0.5 * s.length()
}

fn triangle_area(t: &[DVec3; 3]) -> f64 {
    0.5 * (t[1] - t[0]).cross(t[2] - t[0]).length()
}

/// Per-triangle sums: (inner area, leaf area, leaf area × count).
type Sums = (f64, f64, f64);

/// Triangles per chunk of the EPO sum.
const EPO_CHUNK: usize = 1024;

fn add(a: Sums, b: Sums) -> Sums {
    (a.0 + b.0, a.1 + b.1, a.2 + b.2)
}

impl View {
    /// The area triangle `k` puts into boxes of nodes not on its own path, per kind of node.
    /// `path` (one entry per depth) and `stack` are scratch space.
    fn foreign_area(&self, k: usize, path: &mut [u32], stack: &mut Vec<u32>) -> Sums {
        let t = &self.tris[k];
        let (tlo, thi) = (t[0].min(t[1]).min(t[2]), t[0].max(t[1]).max(t[2]));
        let full = triangle_area(t);
        // The triangle's own path, by depth; deeper entries cleared (left from another triangle).
        let mut at = self.leaf_of[k];
        let leaf_depth = self
            .nodes
            .get(at as usize)
            .map_or(0, |n| n.depth as usize + 1);
        path[leaf_depth..].fill(u32::MAX);
        while at != u32::MAX {
            path[self.nodes[at as usize].depth as usize] = at;
            at = self.parent[at as usize];
        }
        let mut sums = (0.0, 0.0, 0.0);
        stack.clear();
        stack.push(0);
        while let Some(i) = stack.pop() {
            let n = &self.nodes[i as usize];
            if tlo.cmpgt(n.hi).any() || thi.cmplt(n.lo).any() {
                continue;
            }
            if path[n.depth as usize] != i {
                let area = if tlo.cmpge(n.lo).all() && thi.cmple(n.hi).all() {
                    full
                } else {
                    clipped_area(t, n.lo, n.hi)
                };
                if area <= 0.0 {
                    continue;
                }
                if n.leaf {
                    sums.1 += area;
                    sums.2 += area * n.b as f64;
                } else {
                    sums.0 += area;
                }
            }
            if !n.leaf {
                stack.push(n.b);
                stack.push(n.a);
            }
        }
        sums
    }

    fn epo(&self, ct: f64, ci: f64) -> Epo {
        let start = std::time::Instant::now();
        let total_area: f64 = self.tris.iter().map(triangle_area).sum();
        let (inner, leaf, leaf_tris) = if self.nodes.is_empty() {
            (0.0, 0.0, 0.0)
        } else {
            let depths = self.nodes.iter().map(|n| n.depth).max().unwrap_or(0) as usize + 1;
            // Fixed chunks summed in order, then the chunk sums in order: the same value for
            // any thread count and schedule (a rayon `reduce` associates as the work was stolen).
            let n = self.tris.len();
            let parts: Vec<Sums> = (0..n.div_ceil(EPO_CHUNK))
                .into_par_iter()
                .map_init(
                    || (vec![u32::MAX; depths], Vec::with_capacity(2 * depths)),
                    |(path, stack), c| {
                        (c * EPO_CHUNK..((c + 1) * EPO_CHUNK).min(n))
                            .map(|k| self.foreign_area(k, path, stack))
                            .fold((0.0, 0.0, 0.0), add)
                    },
                )
                .collect();
            parts.into_iter().fold((0.0, 0.0, 0.0), add)
        };
        let norm = |x: f64| {
            if total_area > 0.0 {
                x / total_area
            } else {
                0.0
            }
        };
        let (inner, leaf, leaf_tris) = (norm(inner), norm(leaf), norm(leaf_tris));
        Epo {
            epo: ct * inner + ci * leaf_tris,
            inner,
            leaf,
            leaf_tris,
            total_area,
            ms: start.elapsed().as_secs_f64() * 1e3,
        }
    }
}

/// The EPO of the builder's tree `bvh` over `triangles` (indexed as its primitives), with node
/// costs `ct` (inner) and `ci` (per triangle of a leaf).
pub fn epo(bvh: &Bvh, triangles: &[Triangle], ct: f64, ci: f64) -> Epo {
    View::of_bvh(bvh, triangles).epo(ct, ci)
}

/// The EPO of a flattened tree (its triangles are the ones it stores): the same value as [`epo`]
/// of the tree it was flattened from.
pub fn epo_flat(flat: &FlatBvh, ct: f64, ci: f64) -> Epo {
    View::of_flat(flat).epo(ct, ci)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::{build, BuildConfig, Heuristic, SplitSearch};
    use glam::Vec3;

    fn d(x: f64, y: f64, z: f64) -> DVec3 {
        DVec3::new(x, y, z)
    }

    /// The definition, node by node: every node, every triangle not in its subtree.
    fn brute(v: &View, ct: f64, ci: f64) -> (f64, f64, f64) {
        let total: f64 = v.tris.iter().map(triangle_area).sum();
        let (mut inner, mut leaf_tris) = (0.0, 0.0);
        for (i, n) in v.nodes.iter().enumerate() {
            // The subtree's triangles.
            let mut own = vec![false; v.tris.len()];
            let mut stack = vec![i];
            while let Some(j) = stack.pop() {
                let m = &v.nodes[j];
                if m.leaf {
                    for k in m.a..m.a + m.b {
                        own[k as usize] = true;
                    }
                } else {
                    stack.push(m.a as usize);
                    stack.push(m.b as usize);
                }
            }
            for (k, t) in v.tris.iter().enumerate() {
                if !own[k] {
                    let a = clipped_area(t, n.lo, n.hi);
                    if n.leaf {
                        leaf_tris += a * n.b as f64;
                    } else {
                        inner += a;
                    }
                }
            }
        }
        (
            inner / total,
            leaf_tris / total,
            (ct * inner + ci * leaf_tris) / total,
        )
    }

    fn random_scene(seed: u32, n: usize, size: f32) -> Vec<Triangle> {
        let r = |i: u32| crate::rays::rng::random_f32(seed, i, 0);
        (0..n as u32)
            .map(|i| {
                let c = Vec3::new(r(9 * i), r(9 * i + 1), r(9 * i + 2)) * 10.0;
                let v = |j: u32| {
                    c + Vec3::new(r(9 * i + 3 * j), r(9 * i + 3 * j + 1), r(9 * i + 3 * j + 2))
                        * size
                };
                Triangle::new(v(1), v(2), v(0) + Vec3::splat(0.1 * size))
            })
            .collect()
    }

    fn tree(tris: &[Triangle], heuristic: Heuristic, split: SplitSearch, max_leaf: u32) -> Bvh {
        let boxes: Vec<Aabb> = tris.iter().map(|t| t.bounds()).collect();
        let cfg = BuildConfig {
            heuristic,
            split,
            max_leaf,
            ..BuildConfig::default()
        };
        build(&boxes, &cfg).unwrap()
    }

    #[test]
    fn matches_the_brute_force_on_random_scenes() {
        for seed in 0..6u32 {
            for (n, size) in [(40, 3.0), (120, 1.5), (7, 6.0)] {
                let tris = random_scene(seed * 31 + n as u32, n, size);
                for (h, split, leaf) in [
                    (Heuristic::Sah, SplitSearch::Sweep, 4),
                    (Heuristic::Siroh, SplitSearch::Binned { bins: 8 }, 1),
                    (Heuristic::Sah, SplitSearch::Binned { bins: 4 }, 8),
                ] {
                    let bvh = tree(&tris, h, split, leaf);
                    let (ct, ci) = (1.2, 0.7);
                    let e = epo(&bvh, &tris, ct, ci);
                    let (inner, leaf_tris, total) = brute(&View::of_bvh(&bvh, &tris), ct, ci);
                    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1e-12);
                    assert!(
                        close(e.inner, inner) && close(e.leaf_tris, leaf_tris),
                        "seed {seed} n {n}: {e:?} vs brute {inner} {leaf_tris}"
                    );
                    assert!(close(e.epo, total), "{} vs {total}", e.epo);
                    if n >= 40 {
                        assert!(e.epo > 0.0, "overlapping random triangles give overlap");
                    }
                    // The flattened tree gives the same sums.
                    let f = epo_flat(&bvh.flatten(&tris), ct, ci);
                    assert!(
                        close(f.epo, e.epo) && close(f.leaf, e.leaf),
                        "{f:?} vs {e:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn half_a_triangle_inside_a_box_is_half_its_area() {
        let t = [d(0.0, 0.0, 0.0), d(2.0, 0.0, 0.0), d(0.0, 2.0, 0.0)];
        assert_eq!(triangle_area(&t), 2.0);
        // The box keeps the part with x ≤ 1: the area 2 less the corner (1,0),(2,0),(1,1) of 0.5.
        let a = clipped_area(&t, d(-1.0, -1.0, -1.0), d(1.0, 3.0, 1.0));
        assert!((a - 1.5).abs() < 1e-15, "{a}");
        // A right triangle cut by its symmetry plane: (0,0),(2,0),(1,1) halved by x = 1.
        let t = [d(0.0, 0.0, 5.0), d(2.0, 0.0, 5.0), d(1.0, 1.0, 5.0)];
        let a = clipped_area(&t, d(1.0, -1.0, 0.0), d(9.0, 9.0, 9.0));
        assert!((a - 0.5 * triangle_area(&t)).abs() < 1e-15, "{a}");
        // Fully inside, fully outside, and in a face plane of the box (closed box: inside).
        assert!((clipped_area(&t, d(-1.0, -1.0, 4.0), d(3.0, 3.0, 6.0)) - 1.0).abs() < 1e-15);
        assert_eq!(clipped_area(&t, d(3.0, 3.0, 3.0), d(4.0, 4.0, 4.0)), 0.0);
        assert!((clipped_area(&t, d(-1.0, -1.0, 5.0), d(3.0, 3.0, 6.0)) - 1.0).abs() < 1e-15);
        // A corner of the box inside the triangle: the unit square [0,1]² of the triangle
        // (0,0),(4,0),(0,4) lies entirely under its hypotenuse.
        let big = [d(0.0, 0.0, 0.0), d(4.0, 0.0, 0.0), d(0.0, 4.0, 0.0)];
        let a = clipped_area(&big, d(0.0, 0.0, -1.0), d(1.0, 1.0, 1.0));
        assert!((a - 1.0).abs() < 1e-15, "{a}");
        // A tilted triangle: the box keeps z ≤ 0.5 of the triangle (0,0,0),(1,0,1),(0,1,1):
        // a similar triangle of half the size, a quarter of the area.
        let tilt = [d(0.0, 0.0, 0.0), d(1.0, 0.0, 1.0), d(0.0, 1.0, 1.0)];
        let a = clipped_area(&tilt, d(-5.0, -5.0, -5.0), d(5.0, 5.0, 0.5));
        assert!((a - 0.25 * triangle_area(&tilt)).abs() < 1e-15, "{a}");
    }

    #[test]
    fn clipping_agrees_with_sampling_the_triangle() {
        // An independent estimate: the fraction of uniform points on the triangle inside the box.
        let r = |i: u32, dim: u32| f64::from(crate::rays::rng::random_f32(77, i, dim));
        let mut partial = 0;
        for case in 0..24u32 {
            let p = |j: u32| d(r(case, 3 * j), r(case, 3 * j + 1), r(case, 3 * j + 2)) * 2.0;
            let t = [p(0), p(1), p(2)];
            let lo = p(3) * 0.5 + DVec3::splat(0.2);
            let hi = lo + DVec3::ONE + p(4) * 0.25;
            let exact = clipped_area(&t, lo, hi);
            let n = 20_000u32;
            let inside = (0..n)
                .filter(|&i| {
                    let (mut u, mut v) = (r(1000 + case, 2 * i), r(1000 + case, 2 * i + 1));
                    if u + v > 1.0 {
                        (u, v) = (1.0 - u, 1.0 - v);
                    }
                    let x = t[0] + (t[1] - t[0]) * u + (t[2] - t[0]) * v;
                    x.cmpge(lo).all() && x.cmple(hi).all()
                })
                .count();
            let f = inside as f64 / n as f64;
            let sigma = (f * (1.0 - f) / n as f64).sqrt().max(1.0 / n as f64);
            let est = f * triangle_area(&t);
            assert!(
                (exact - est).abs() <= 5.0 * sigma * triangle_area(&t),
                "case {case}: clipped {exact}, sampled {est}"
            );
            partial += usize::from(exact > 0.0 && exact < 0.99 * triangle_area(&t));
        }
        assert!(partial >= 6, "only {partial} of 24 cases cut the triangle");
    }

    #[test]
    fn a_triangle_half_inside_a_foreign_leaf_adds_half_its_area() {
        // Two leaves: a large triangle, and a small one whose leaf box covers half of it.
        // Leaf A: the triangle (0,0,0),(2,0,0),(1,1,0); leaf B: a triangle spanning
        // x ∈ [1, 3], y ∈ [0, 1], z ∈ [0, 1] so its box holds A's right half (x ≥ 1).
        let a = Triangle::new(
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
        );
        let b = Triangle::new(
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(3.0, 1.0, 0.5),
            Vec3::new(3.0, 0.0, 1.0),
        );
        let bvh = tree(&[a, b], Heuristic::Sah, SplitSearch::Sweep, 1);
        assert_eq!(bvh.nodes.len(), 3);
        let e = epo(&bvh, &[a, b], 1.0, 1.0);
        // A's box [0,2]×[0,1]×[0,0] holds B's part with z = 0: B's vertex (1,0,0) only (zero
        // area). B's box holds A's right half: area 0.5 of A's 1.
        let total = a.area() + b.area();
        assert!((e.leaf - 0.5 / total).abs() < 1e-12, "{e:?}");
        assert_eq!(e.inner, 0.0, "the root holds every triangle");
        assert!((e.epo - 0.5 / total).abs() < 1e-12);
    }

    #[test]
    fn disjoint_leaves_have_no_overlap() {
        // A row of separated triangles along x: any split of the centroids along x leaves two
        // disjoint boxes, so every sibling pair is disjoint and no box meets a foreign triangle.
        let tris: Vec<Triangle> = (0..24)
            .map(|i| {
                let o = Vec3::new(3.0 * i as f32, (i % 3) as f32, (i % 5) as f32);
                Triangle::new(
                    o,
                    o + Vec3::new(1.0, 0.0, 0.5),
                    o + Vec3::new(0.0, 1.0, 1.0),
                )
            })
            .collect();
        for leaf in [1, 2, 4] {
            let bvh = tree(&tris, Heuristic::Sah, SplitSearch::Sweep, leaf);
            let e = epo(&bvh, &tris, 1.0, 1.0);
            assert_eq!((e.epo, e.inner, e.leaf), (0.0, 0.0, 0.0), "{e:?}");
            assert!(e.total_area > 0.0);
        }
    }

    #[test]
    fn degenerate_triangles_add_nothing_and_one_leaf_trees_work() {
        // A zero-area (collinear) triangle clips to zero area everywhere.
        let line = [d(0.0, 0.0, 0.0), d(1.0, 1.0, 1.0), d(2.0, 2.0, 2.0)];
        assert_eq!(
            clipped_area(&line, d(-1.0, -1.0, -1.0), d(5.0, 5.0, 5.0)),
            0.0
        );
        let point = [d(1.0, 1.0, 1.0); 3];
        assert_eq!(
            clipped_area(&point, d(0.0, 0.0, 0.0), d(2.0, 2.0, 2.0)),
            0.0
        );
        // Degenerate triangles inside other nodes' boxes: no overlap from them, and the sums stay
        // finite. A scene of only degenerate triangles has total area 0 and EPO 0.
        let collinear = Triangle::new(Vec3::ZERO, Vec3::ONE, Vec3::splat(2.0));
        let mut tris = random_scene(5, 20, 2.0);
        tris.push(collinear);
        tris.push(Triangle::new(
            Vec3::splat(5.0),
            Vec3::splat(5.0),
            Vec3::splat(5.0),
        ));
        let bvh = tree(&tris, Heuristic::Sah, SplitSearch::Sweep, 2);
        let e = epo(&bvh, &tris, 1.0, 1.0);
        let (inner, leaf_tris, _) = brute(&View::of_bvh(&bvh, &tris), 1.0, 1.0);
        assert!(e.epo.is_finite() && (e.inner - inner).abs() <= 1e-9 * inner);
        assert!((e.leaf_tris - leaf_tris).abs() <= 1e-9 * leaf_tris.max(1e-12));
        let only = [collinear; 3];
        let e = epo(
            &tree(&only, Heuristic::Sah, SplitSearch::Sweep, 1),
            &only,
            1.0,
            1.0,
        );
        assert_eq!((e.epo, e.total_area), (0.0, 0.0));
        // One leaf: the root is the leaf and holds everything.
        let one = random_scene(1, 3, 1.0);
        let boxes: Vec<Aabb> = one.iter().map(|t| t.bounds()).collect();
        let cfg = BuildConfig {
            min_leaf: 4,
            ..BuildConfig::default()
        };
        let bvh = build(&boxes, &cfg).unwrap();
        assert_eq!(bvh.nodes.len(), 1);
        assert_eq!(epo(&bvh, &one, 1.0, 1.0).epo, 0.0);
        assert_eq!(epo_flat(&bvh.flatten(&one), 1.0, 1.0).epo, 0.0);
    }
}
