//! Greedy top-down build whose top levels choose between two proposals by the cost they lead to
//! (`BuildConfig::lookahead`, issue 16, explanation (b)).
//!
//! The greedy proxy prices a candidate split as if both children were leaves (`p·N·C_I` each).
//! For SIROH a big child's `p` carries the volume term of the origin-inside model while its
//! descendants are small boxes priced almost as SAH prices them. Measured on Conference (box
//! centres, binned): the greedy SIROH tree costs 29.12 *under SIROH*, the greedy SAH tree 27.56 —
//! the metric's own greedy build does not minimize it. Choosing, at each of the top levels,
//! between the metric's proposal and the other's by the greedy subtrees they lead to, each built
//! by its own proxy (the first trial of this module) did not help (29.12 → 28.95 at 8 levels):
//! the SIROH-proxy subtrees are dearer under SIROH at every level, not just at the top.
//!
//! So here, at each node of the top `levels` levels, whole greedy subtrees are built over the
//! node's primitives by several proxies — the metric's own and the closed-form metrics' it is not
//! (SAH and SIROH propose for each other; the fitted metric `rays` gets three proposals) — and
//! the node takes the root split of the one that costs less *under the metric* (its own on a
//! tie); below the top levels, and at nodes of fewer than [`LOOK_MIN`] primitives, it keeps that
//! cheapest subtree whole. A node's proposals include the subtree the parent's choice holds for
//! it, so the tree never costs more under the metric than any proposal's greedy tree (the tests
//! in `tests/bvh_lookahead.rs`). Each level costs about one greedy build per other proposal over
//! the level's primitives (the chosen proposal's subtrees come from the parent). Every
//! probability is relative to the scene box; a node's choice depends on its primitives only, so
//! any number of threads gives the same tree. The exact metric is not offered: pricing every
//! proposal under it at every node is what its hybrid build avoids.

use std::time::Instant;

use super::topdown::{bounds_of, greedy_in, Prim};
use super::tree::{Bvh, BvhNode, NodeKind};
use super::{BuildConfig, Heuristic};
use crate::geom::Aabb;

/// Nodes with fewer primitives keep the chosen greedy subtree whole (a root this small is the
/// cheapest of the proposals' greedy trees).
pub(super) const LOOK_MIN: usize = 64;

/// The tree over `prims` (checked; `scene` their box) with lookahead at the top `levels` levels
/// (see the module docs): its nodes in preorder and the primitive order.
pub(super) fn build(
    prims: &[Prim],
    scene: &Aabb,
    cfg: &BuildConfig,
    levels: u32,
    filter: bool,
) -> (Vec<BvhNode>, Vec<u32>) {
    let look = Look {
        prims,
        scene,
        cfg,
        filter,
    };
    let ids: Vec<u32> = (0..prims.len() as u32).collect();
    let sub = look.node(ids, Vec::new(), levels, 0);
    (sub.nodes, sub.order)
}

/// A subtree: its nodes in preorder (child indices and leaf ranges local to it) and its
/// primitives (indices into the records) in leaf order.
struct Sub {
    nodes: Vec<BvhNode>,
    order: Vec<u32>,
}

struct Look<'a> {
    prims: &'a [Prim],
    scene: &'a Aabb,
    cfg: &'a BuildConfig,
    filter: bool,
}

impl Look<'_> {
    /// The proposals: the metric's own proxy first, then the closed-form metrics it is not.
    fn heuristics(&self) -> Vec<Heuristic> {
        let h = self.cfg.heuristic;
        let mut hs = vec![h];
        hs.extend(
            [Heuristic::Sah, Heuristic::Siroh]
                .into_iter()
                .filter(|&o| o != h),
        );
        hs
    }

    /// The greedy tree of `heuristic` over the primitives `ids` (its `prim_order` indexes
    /// `ids`), for a node at `depth` (the depth cap counts from the whole tree's root).
    fn greedy(&self, ids: &[u32], heuristic: Heuristic, depth: u32) -> Bvh {
        let recs: Vec<Prim> = ids.iter().map(|&i| self.prims[i as usize]).collect();
        let cfg = BuildConfig {
            heuristic,
            optimize: false,
            lookahead: 0,
            max_depth: self.cfg.max_depth - depth,
            ..*self.cfg
        };
        let root = bounds_of(&recs);
        greedy_in(recs, self.scene, &root, &cfg, self.filter, Instant::now())
    }

    /// The subtree over `ids` at `depth`, with lookahead at its top `levels` levels; `given`
    /// the proposals' greedy trees over `ids` (in [`Look::heuristics`] order) where the parent
    /// holds them.
    fn node(&self, ids: Vec<u32>, given: Vec<Option<Bvh>>, levels: u32, depth: u32) -> Sub {
        let hs = self.heuristics();
        let small = ids.len() < LOOK_MIN;
        let mut given = given;
        if small {
            if let Some(t) = given.iter_mut().find_map(Option::take) {
                // The parent's choice, kept whole.
                return sub_of(t, &ids);
            }
        }
        given.resize_with(hs.len(), || None);
        let trees: Vec<Bvh> = hs
            .iter()
            .zip(given)
            .map(|(&h, g)| g.unwrap_or_else(|| self.greedy(&ids, h, depth)))
            .collect();
        // The cheapest proposal under the metric; the first of equals (the metric's own first).
        let h = self.cfg.heuristic;
        let (mut which, mut least) = (0, f64::INFINITY);
        for (i, t) in trees.iter().enumerate() {
            let c = t.cost(h, self.cfg);
            if c < least {
                (which, least) = (i, c);
            }
        }
        let mut trees = trees;
        // Where every proposal built the same tree, each side's proposals are that tree's
        // subtrees again (a greedy subtree is the greedy tree of its primitives), so the choice
        // below is made: the tree is kept whole.
        let agree = trees
            .iter()
            .all(|t| t.nodes == trees[which].nodes && t.prim_order == trees[which].prim_order);
        let best = trees.swap_remove(which);
        drop(trees);
        if levels == 0 || small || agree || is_leaf(&best) {
            return sub_of(best, &ids);
        }
        let bounds = best.nodes[0].bounds;
        let [(l_ids, l_tree), (r_ids, r_tree)] = sides(best, &ids);
        drop(ids);
        // Each side's greedy tree of the chosen proposal is a subtree of the chosen tree.
        let given = |t: Bvh| {
            let mut g: Vec<Option<Bvh>> = (0..hs.len()).map(|_| None).collect();
            g[which] = Some(t);
            g
        };
        let (l, r) = rayon::join(
            || self.node(l_ids, given(l_tree), levels - 1, depth + 1),
            || self.node(r_ids, given(r_tree), levels - 1, depth + 1),
        );
        join(bounds, l, r)
    }
}

fn is_leaf(t: &Bvh) -> bool {
    matches!(t.nodes[0].kind, NodeKind::Leaf { .. })
}

/// The two subtrees of `t`'s root (an inner node; `t` over the primitives `ids`), each with the
/// primitives it is over, in its leaf order (its `prim_order` then counts 0, 1, …).
fn sides(t: Bvh, ids: &[u32]) -> [(Vec<u32>, Bvh); 2] {
    let NodeKind::Inner { right, .. } = t.nodes[0].kind else {
        unreachable!("the sides of a leaf");
    };
    let right = right as usize;
    // The right subtree's first leaf starts after the left subtree's primitives.
    let mut i = right;
    let k = loop {
        match t.nodes[i].kind {
            NodeKind::Leaf { first, .. } => break first as usize,
            NodeKind::Inner { left, .. } => i = left as usize,
        }
    };
    let order: Vec<u32> = t.prim_order.iter().map(|&j| ids[j as usize]).collect();
    let part = |nodes: &[BvhNode], by: u32, prims: std::ops::Range<usize>| {
        let bvh = Bvh {
            nodes: nodes
                .iter()
                .map(|&n| shift(n, by, prims.start as u32, true))
                .collect(),
            prim_order: (0..prims.len() as u32).collect(),
            scene: t.scene,
            config: t.config,
            build_ms: 0.0,
            optimize: Vec::new(),
            exact_pricing: None,
        };
        (order[prims].to_vec(), bvh)
    };
    [
        part(&t.nodes[1..right], 1, 0..k),
        part(&t.nodes[right..], right as u32, k..order.len()),
    ]
}

/// `t` built over the primitives `ids` as a subtree.
fn sub_of(t: Bvh, ids: &[u32]) -> Sub {
    Sub {
        order: t.prim_order.iter().map(|&j| ids[j as usize]).collect(),
        nodes: t.nodes,
    }
}

/// The inner node with box `bounds` over `l` and `r`.
fn join(bounds: Aabb, l: Sub, r: Sub) -> Sub {
    let (nl, pl) = (l.nodes.len() as u32, l.order.len() as u32);
    let mut nodes = Vec::with_capacity(1 + l.nodes.len() + r.nodes.len());
    nodes.push(BvhNode {
        bounds,
        kind: NodeKind::Inner {
            left: 1,
            right: 1 + nl,
        },
    });
    nodes.extend(l.nodes.into_iter().map(|n| shift(n, 1, 0, false)));
    nodes.extend(r.nodes.into_iter().map(|n| shift(n, 1 + nl, pl, false)));
    let mut order = l.order;
    order.extend(r.order);
    Sub { nodes, order }
}

/// `n` with its child indices moved by `by` and its first primitive by `prims_by`: down (`down`)
/// or up.
fn shift(n: BvhNode, by: u32, prims_by: u32, down: bool) -> BvhNode {
    let mv = |x: u32, d: u32| if down { x - d } else { x + d };
    BvhNode {
        bounds: n.bounds,
        kind: match n.kind {
            NodeKind::Inner { left, right } => NodeKind::Inner {
                left: mv(left, by),
                right: mv(right, by),
            },
            NodeKind::Leaf { first, count } => NodeKind::Leaf {
                first: mv(first, prims_by),
                count,
            },
        },
    }
}
