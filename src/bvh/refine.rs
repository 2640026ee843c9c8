//! Leaf refinement before a collapse (issue 18): every binary leaf of more than one primitive
//! replaced by a greedy subtree over its primitives, down to one primitive per leaf, so that the
//! collapse's dynamic programme ([`super::collapse`]) chooses the wide tree's leaves itself —
//! Ylitie, Karras & Laine collapse from a binary tree of one triangle per leaf for the same reason.
//!
//! The subtree of a leaf is the metric's sweep: per axis the primitives sorted by the centres of
//! their boxes (ties by index), every boundary priced `p(L)·|L| + p(R)·|R|` under the tree's metric
//! (SIROH for the exact metric) relative to the tree's scene box, the cheapest taken (ties: the lower axis, then the earlier
//! boundary); the same recursion on both sides (a leaf of more than 32 primitives, which only a
//! tree file can hold, is first halved at the median on the longest axis of the box centres). The
//! rest of the tree is kept node for node.
//!
//! What it buys: a collapse may keep a refined subtree whole as a leaf (same cost as the original
//! leaf when it holds at most `max_leaf` primitives) or open it, so the collapse of the refined tree
//! is never dearer under the metric than the collapse of the original wherever the original's
//! leaves fit `max_leaf`; where they do not (the compressed format's 3 triangles per leaf), the
//! programme splits them instead of [`crate::cwbvh`]'s fallback of cutting them into runs.

use std::borrow::Cow;

use super::metric::Metric;
use super::tree::{Bvh, BvhNode, NodeKind};
use super::{BuildConfig, Heuristic};
use crate::geom::Aabb;

/// Leaves of more primitives than this (a tree file may hold any) are first halved at the median,
/// so that the refinement's depth stays `log2(n / SWEEP_MAX) + SWEEP_MAX` at most: the sweep alone
/// can peel one primitive per level (identical boxes tie on every boundary and take the first).
const SWEEP_MAX: usize = 32;

/// `tree` with every leaf of more than one primitive replaced by its greedy subtree under
/// `cfg`'s metric (module docs); `boxes[i]` is primitive i's box. Nodes in preorder; a tree whose
/// leaves hold one primitive each is returned as it is (borrowed).
pub fn refine_leaves<'a>(tree: &'a Bvh, boxes: &[Aabb], cfg: &BuildConfig) -> Cow<'a, Bvh> {
    let leafy = tree
        .nodes
        .iter()
        .any(|n| matches!(n.kind, NodeKind::Leaf { count, .. } if count > 1));
    if !leafy {
        return Cow::Borrowed(tree);
    }
    // The exact metric's subtrees are chosen under SIROH, its closed form (hundreds of times
    // cheaper; a leaf's few small boxes rank the same way under both almost always): the
    // collapse that follows prices every node exactly anyway.
    let h = match cfg.heuristic {
        Heuristic::Exact => Heuristic::Siroh,
        h => h,
    };
    let metric = Metric::with_config(h, cfg, &tree.scene);
    let mut out = Refine {
        tree,
        boxes,
        metric: &metric,
        nodes: Vec::with_capacity(2 * tree.prim_order.len()),
        order: Vec::with_capacity(tree.prim_order.len()),
    };
    out.node(0);
    Cow::Owned(Bvh {
        nodes: out.nodes,
        prim_order: out.order,
        scene: tree.scene,
        config: tree.config,
        build_ms: tree.build_ms,
        optimize: Vec::new(),
        exact_pricing: None,
    })
}

struct Refine<'a> {
    tree: &'a Bvh,
    boxes: &'a [Aabb],
    metric: &'a Metric,
    nodes: Vec<BvhNode>,
    order: Vec<u32>,
}

impl Refine<'_> {
    /// Emits the original node `i` and its subtree; returns its new index.
    fn node(&mut self, i: usize) -> u32 {
        let n = self.tree.nodes[i];
        match n.kind {
            NodeKind::Inner { left, right } => {
                let at = self.push(n.bounds, NodeKind::Inner { left: 0, right: 0 });
                let l = self.node(left as usize);
                let r = self.node(right as usize);
                self.nodes[at as usize].kind = NodeKind::Inner { left: l, right: r };
                at
            }
            NodeKind::Leaf { first, count } => {
                let prims = self.tree.prim_order[first as usize..(first + count) as usize].to_vec();
                self.subtree(n.bounds, prims)
            }
        }
    }

    fn push(&mut self, bounds: Aabb, kind: NodeKind) -> u32 {
        self.nodes.push(BvhNode { bounds, kind });
        (self.nodes.len() - 1) as u32
    }

    /// Emits the greedy subtree over `prims` (box `bounds`); returns its root's index.
    fn subtree(&mut self, bounds: Aabb, prims: Vec<u32>) -> u32 {
        if prims.len() == 1 {
            let first = self.order.len() as u32;
            self.order.push(prims[0]);
            return self.push(bounds, NodeKind::Leaf { first, count: 1 });
        }
        let (left, right) = self.split(prims);
        let at = self.push(bounds, NodeKind::Inner { left: 0, right: 0 });
        let lb = self.bounds_of(&left);
        let rb = self.bounds_of(&right);
        let l = self.subtree(lb, left);
        let r = self.subtree(rb, right);
        self.nodes[at as usize].kind = NodeKind::Inner { left: l, right: r };
        at
    }

    fn bounds_of(&self, prims: &[u32]) -> Aabb {
        prims
            .iter()
            .fold(Aabb::EMPTY, |b, &p| b.union(self.boxes[p as usize]))
    }

    /// The cheapest sweep split of ≥ 2 primitives (module docs); above [`SWEEP_MAX`] primitives
    /// the median on the longest axis of the box centres.
    fn split(&self, mut prims: Vec<u32>) -> (Vec<u32>, Vec<u32>) {
        let n = prims.len();
        let sort = |prims: &mut [u32], axis: usize| {
            let key = |p: u32| {
                let b = &self.boxes[p as usize];
                b.min[axis] + b.max[axis]
            };
            prims.sort_by(|&a, &b| key(a).total_cmp(&key(b)).then(a.cmp(&b)));
        };
        if n > SWEEP_MAX {
            let c = prims.iter().fold(Aabb::EMPTY, |b, &p| {
                let x = &self.boxes[p as usize];
                b.union(Aabb::new(x.min + x.max, x.min + x.max))
            });
            sort(&mut prims, c.longest_axis());
            let right = prims.split_off(n / 2);
            return (prims, right);
        }
        let mut best = (f64::INFINITY, 0, 1);
        let mut right_p = vec![0.0; n];
        for axis in 0..3 {
            sort(&mut prims, axis);
            let mut acc = Aabb::EMPTY;
            for k in (1..n).rev() {
                acc = acc.union(self.boxes[prims[k] as usize]);
                right_p[k] = self.metric.visit_probability(&acc) * (n - k) as f64;
            }
            let mut acc = Aabb::EMPTY;
            for k in 1..n {
                acc = acc.union(self.boxes[prims[k - 1] as usize]);
                let c = self.metric.visit_probability(&acc) * k as f64 + right_p[k];
                if c < best.0 {
                    best = (c, axis, k);
                }
            }
        }
        sort(&mut prims, best.1);
        let right = prims.split_off(best.2);
        (prims, right)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::tests::test_scenes;
    use crate::bvh::{build_triangles, collapse, SplitSearch};
    use crate::geom::Triangle;

    #[test]
    fn refined_trees_are_valid_single_leaf_trees_and_collapse_no_dearer() {
        for (name, tris) in test_scenes() {
            let boxes: Vec<Aabb> = tris.iter().map(Triangle::bounds).collect();
            for h in [Heuristic::Sah, Heuristic::Siroh, Heuristic::Exact] {
                if h == Heuristic::Exact && tris.len() > 3000 {
                    continue;
                }
                let cfg = BuildConfig {
                    heuristic: h,
                    split: SplitSearch::Sweep,
                    ..BuildConfig::default()
                };
                let t = build_triangles(&tris, &cfg).unwrap();
                let r = refine_leaves(&t, &boxes, &cfg);
                r.validate(&boxes)
                    .unwrap_or_else(|e| panic!("{name} {h}: refined tree invalid: {e}"));
                assert!(r
                    .nodes
                    .iter()
                    .all(|n| !matches!(n.kind, NodeKind::Leaf { count, .. } if count != 1)));
                assert_eq!(r.nodes.len(), 2 * tris.len() - 1, "{name} {h}");
                // Idempotent on a tree of single leaves.
                assert!(matches!(refine_leaves(&r, &boxes, &cfg), Cow::Borrowed(_)));
                for w in [4, 8] {
                    let a = collapse(&t, w, &cfg).unwrap().cost(h, cfg.ct, cfg.ci);
                    let b = collapse(&r, w, &cfg).unwrap().cost(h, cfg.ct, cfg.ci);
                    assert!(
                        b <= a * (1.0 + 1e-12),
                        "{name} {h} width {w}: refined {b} > original {a}"
                    );
                }
            }
        }
    }

    /// A tree file may hold one leaf of any size: 20,000 identical triangles (every sweep boundary
    /// ties) refine to a valid tree of bounded depth.
    #[test]
    fn a_huge_leaf_refines_to_a_shallow_tree() {
        let n = 20_000;
        let tris = vec![Triangle::new(glam::Vec3::ZERO, glam::Vec3::X, glam::Vec3::Y); n];
        let boxes: Vec<Aabb> = tris.iter().map(Triangle::bounds).collect();
        let cfg = BuildConfig::default();
        let tree = Bvh {
            nodes: vec![BvhNode {
                bounds: boxes[0],
                kind: NodeKind::Leaf {
                    first: 0,
                    count: n as u32,
                },
            }],
            prim_order: (0..n as u32).collect(),
            scene: boxes[0],
            config: cfg,
            build_ms: 0.0,
            optimize: Vec::new(),
            exact_pricing: None,
        };
        let r = refine_leaves(&tree, &boxes, &cfg);
        r.validate(&boxes).unwrap();
        assert_eq!(r.nodes.len(), 2 * n - 1);
        fn depth(t: &Bvh, i: u32) -> u32 {
            match t.nodes[i as usize].kind {
                NodeKind::Leaf { .. } => 0,
                NodeKind::Inner { left, right } => 1 + depth(t, left).max(depth(t, right)),
            }
        }
        let d = depth(&r, 0);
        assert!(d <= 10 + SWEEP_MAX as u32, "depth {d}");
        collapse(&r, 8, &cfg).unwrap();
    }
}
