//! Wide BVHs (issue 18): any binary tree collapsed to nodes of up to 4 or 8 children by the
//! dynamic programme of Ylitie, Karras & Laine ("Efficient Incoherent Ray Traversal on GPUs
//! Through Compressed Wide BVHs", HPG 2017, §3.1), minimising the chosen metric's cost of the wide
//! tree — `C_T·Σ_wide nodes p + C_I·Σ_leaves p·n`, every p relative to the scene box, the binary
//! tree's cost formula with a wide node's C_T — under SAH, SIROH or the exact metric.
//!
//! For every binary node n (children first) and every number of slots i = 1…w, `c(n, i)` is the
//! cheapest cost of n's subtree as a forest of at most i roots, each a leaf or a wide node:
//!
//! - `c(n, 1) = min(leaf(n), p(n)·C_T + dist(n, w))`, `leaf(n) = p(n)·C_I·|n|` when n holds at most
//!   `max_leaf` primitives (a binary leaf is always allowed as a leaf: it cannot be opened);
//! - `dist(n, j) = min_{0<k<j} c(left, k) + c(right, j − k)`;
//! - `c(n, i) = min(c(n, i − 1), dist(n, i))` for i > 1.
//!
//! The root becomes a wide node whose children are `dist(root, w)`'s roots (a binary root that is
//! a leaf: one leaf child). Ties go to the leaf, then to fewer slots, then to the first split, so
//! the result depends on the input alone. A collapsed leaf's primitives are laid out contiguously
//! in the wide tree's own primitive order, in the binary subtree's leaf order.

use std::fmt;

use rayon::prelude::*;
use serde::Serialize;

use super::metric::Metric;
use super::tree::{Bvh, NodeKind};
use super::{BuildConfig, Heuristic};
use crate::geom::Aabb;

/// The widths a tree can be collapsed to (2: the binary tree re-optimized with leaf collapse).
pub const WIDTHS: [u32; 3] = [2, 4, 8];

/// What a wide node's child is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum WideKind {
    /// A wide node, by index into [`WideBvh::nodes`].
    Node(u32),
    /// Primitives `prim_order[first..first + count]`.
    Leaf {
        /// First entry in [`WideBvh::prim_order`].
        first: u32,
        /// Number of primitives (≥ 1).
        count: u32,
    },
}

/// One child of a wide node: its box and what it is.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct WideChild {
    /// Tight box of the child's primitives.
    pub bounds: Aabb,
    /// Node or leaf.
    pub kind: WideKind,
}

/// A wide node: its box and 1…width children (1 only for a root over a single leaf).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WideNode {
    /// Tight box of the node's primitives.
    pub bounds: Aabb,
    /// Children, in the binary tree's left-to-right order.
    pub children: Vec<WideChild>,
}

/// A wide tree: nodes (root first, children after their parent), the primitive order its leaves
/// index, the scene box, the width and the costs it was collapsed under.
#[derive(Clone, Debug)]
pub struct WideBvh {
    /// Largest number of children of a node.
    pub width: u32,
    /// Nodes, root first.
    pub nodes: Vec<WideNode>,
    /// Primitive indices in leaf order.
    pub prim_order: Vec<u32>,
    /// Scene box (= root box).
    pub scene: Aabb,
    /// The metric and costs (`ct` per wide node, `ci` per primitive, `max_leaf`) of the collapse.
    pub config: BuildConfig,
    /// Wall-clock time of the collapse, ms.
    pub collapse_ms: f64,
}

/// Why a collapse was refused.
#[derive(Clone, Debug, PartialEq)]
pub enum WideError {
    /// A width other than 2, 4 or 8.
    BadWidth(u32),
    /// The binary tree has no nodes.
    Empty,
}

impl fmt::Display for WideError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WideError::BadWidth(w) => write!(f, "width {w}: a tree is 2, 4 or 8 wide"),
            WideError::Empty => write!(f, "cannot collapse an empty tree"),
        }
    }
}

impl std::error::Error for WideError {}

/// The DP's decisions for one binary node.
#[derive(Clone, Copy)]
struct Choice {
    /// `c(n, 1)` is the leaf (else the wide node over `dist(n, w)`).
    leaf: bool,
    /// Per i = 2…w: whether `c(n, i)` is `dist(n, i)` (else `c(n, i − 1)`), and `dist(n, i)`'s k.
    use_dist: [bool; 9],
    k: [u8; 9],
}

/// Collapses `tree` to a tree of nodes with at most `width` children, minimising the cost under
/// `cfg.heuristic` with `cfg.ct` per wide node, `cfg.ci` per primitive and leaves of at most
/// `cfg.max_leaf` primitives (bigger binary leaves are kept whole).
pub fn collapse(tree: &Bvh, width: u32, cfg: &BuildConfig) -> Result<WideBvh, WideError> {
    if !WIDTHS.contains(&width) {
        return Err(WideError::BadWidth(width));
    }
    if tree.nodes.is_empty() {
        return Err(WideError::Empty);
    }
    let t0 = std::time::Instant::now();
    let w = width as usize;
    let metric = Metric::for_config(cfg, &tree.scene);
    let p: Vec<f64> = tree
        .nodes
        .par_iter()
        .map(|n| metric.visit_probability(&n.bounds))
        .collect();
    let n = tree.nodes.len();
    // Children before parents: the reverse of a preorder.
    let order = preorder(tree);
    let mut count = vec![0u32; n];
    let mut c = vec![[f64::INFINITY; 9]; n];
    let mut choice = vec![
        Choice {
            leaf: true,
            use_dist: [false; 9],
            k: [0; 9],
        };
        n
    ];
    for &i in order.iter().rev() {
        let i = i as usize;
        match tree.nodes[i].kind {
            NodeKind::Leaf { count: m, .. } => {
                count[i] = m;
                let leaf = p[i] * cfg.ci * f64::from(m);
                c[i][1..=w].fill(leaf);
            }
            NodeKind::Inner { left, right } => {
                let (l, r) = (left as usize, right as usize);
                count[i] = count[l] + count[r];
                let mut dist = [f64::INFINITY; 9];
                let mut ch = Choice {
                    leaf: false,
                    use_dist: [false; 9],
                    k: [0; 9],
                };
                for j in 2..=w {
                    for k in 1..j {
                        let v = c[l][k] + c[r][j - k];
                        if v < dist[j] {
                            dist[j] = v;
                            ch.k[j] = k as u8;
                        }
                    }
                }
                let internal = p[i] * cfg.ct + dist[w];
                let leaf = if count[i] <= cfg.max_leaf {
                    p[i] * cfg.ci * f64::from(count[i])
                } else {
                    f64::INFINITY
                };
                ch.leaf = leaf <= internal;
                c[i][1] = leaf.min(internal);
                for j in 2..=w {
                    if dist[j] < c[i][j - 1] {
                        c[i][j] = dist[j];
                        ch.use_dist[j] = true;
                    } else {
                        c[i][j] = c[i][j - 1];
                    }
                }
                choice[i] = ch;
            }
        }
    }
    // Output: wide nodes in preorder, each leaf's primitives appended to the new order.
    let mut out = WideBvh {
        width,
        nodes: Vec::new(),
        prim_order: Vec::with_capacity(tree.prim_order.len()),
        scene: tree.scene,
        config: *cfg,
        collapse_ms: 0.0,
    };
    let mut w_ctx = Emit {
        tree,
        choice: &choice,
        w,
        out: &mut out,
    };
    match tree.nodes[0].kind {
        NodeKind::Leaf { .. } => {
            let child = w_ctx.leaf_child(0);
            w_ctx.out.nodes.push(WideNode {
                bounds: tree.nodes[0].bounds,
                children: vec![child],
            });
        }
        NodeKind::Inner { .. } => {
            w_ctx.node(0);
        }
    }
    out.collapse_ms = t0.elapsed().as_secs_f64() * 1e3;
    Ok(out)
}

/// The binary tree's nodes in preorder (root first).
fn preorder(tree: &Bvh) -> Vec<u32> {
    let mut order = Vec::with_capacity(tree.nodes.len());
    let mut stack = vec![0u32];
    while let Some(i) = stack.pop() {
        order.push(i);
        if let NodeKind::Inner { left, right } = tree.nodes[i as usize].kind {
            stack.push(right);
            stack.push(left);
        }
    }
    order
}

struct Emit<'a> {
    tree: &'a Bvh,
    choice: &'a [Choice],
    w: usize,
    out: &'a mut WideBvh,
}

impl Emit<'_> {
    /// The roots of `c(n, i)`, in left-to-right order.
    fn gather(&self, n: usize, i: usize, roots: &mut Vec<usize>) {
        if i >= 2 && self.choice[n].use_dist[i] {
            let NodeKind::Inner { left, right } = self.tree.nodes[n].kind else {
                unreachable!("only inner nodes distribute");
            };
            let k = usize::from(self.choice[n].k[i]);
            self.gather(left as usize, k, roots);
            self.gather(right as usize, i - k, roots);
        } else if i >= 2 {
            self.gather(n, i - 1, roots);
        } else {
            roots.push(n);
        }
    }

    /// Emits the wide node of binary inner node `n` (its children: `dist(n, w)`'s roots); returns
    /// its index.
    fn node(&mut self, n: usize) -> u32 {
        let NodeKind::Inner { left, right } = self.tree.nodes[n].kind else {
            unreachable!("a wide node comes from an inner node");
        };
        let k = usize::from(self.choice[n].k[self.w]);
        let mut roots = Vec::with_capacity(self.w);
        self.gather(left as usize, k, &mut roots);
        self.gather(right as usize, self.w - k, &mut roots);
        let index = self.out.nodes.len() as u32;
        self.out.nodes.push(WideNode {
            bounds: self.tree.nodes[n].bounds,
            children: Vec::with_capacity(roots.len()),
        });
        for r in roots {
            let child = if self.choice[r].leaf {
                self.leaf_child(r)
            } else {
                WideChild {
                    bounds: self.tree.nodes[r].bounds,
                    kind: WideKind::Node(self.node(r)),
                }
            };
            self.out.nodes[index as usize].children.push(child);
        }
        index
    }

    /// A leaf child holding every primitive of binary subtree `n`.
    fn leaf_child(&mut self, n: usize) -> WideChild {
        let first = self.out.prim_order.len() as u32;
        let mut stack = vec![n as u32];
        while let Some(i) = stack.pop() {
            match self.tree.nodes[i as usize].kind {
                NodeKind::Leaf { first, count } => self.out.prim_order.extend_from_slice(
                    &self.tree.prim_order[first as usize..(first + count) as usize],
                ),
                NodeKind::Inner { left, right } => {
                    stack.push(right);
                    stack.push(left);
                }
            }
        }
        WideChild {
            bounds: self.tree.nodes[n].bounds,
            kind: WideKind::Leaf {
                first,
                count: self.out.prim_order.len() as u32 - first,
            },
        }
    }
}

/// Shape, memory and cost of a wide tree.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WideStats {
    /// Largest number of children of a node.
    pub width: u32,
    /// Wide nodes.
    pub nodes: usize,
    /// Leaves.
    pub leaves: usize,
    /// Mean children per wide node.
    pub mean_children: f64,
    /// Depth of the deepest leaf (root = 0).
    pub max_depth: u32,
    /// Cost under SAH, SIROH and the exact metric (`ct` per wide node, `ci` per primitive).
    pub sah_cost: f64,
    /// Cost under SIROH.
    pub siroh_cost: f64,
    /// Cost under the exact metric (NaN when not priced).
    pub exact_cost: f64,
    /// Node bytes per triangle in an uncompressed layout of `width`-child nodes (32 bytes per
    /// child slot: box and link), the binary layout's 64-byte node at width 2.
    pub node_bytes_per_triangle: f64,
    /// The collapse's time, ms.
    pub collapse_ms: f64,
}

impl WideBvh {
    /// Cost under `h`: `ct·Σ_nodes p + ci·Σ_leaves p·n`.
    pub fn cost(&self, h: Heuristic, ct: f64, ci: f64) -> f64 {
        let m = Metric::new(h, &self.scene);
        let per_node = |n: &WideNode| {
            let mut c = ct * m.visit_probability(&n.bounds);
            for ch in &n.children {
                if let WideKind::Leaf { count, .. } = ch.kind {
                    c += ci * f64::from(count) * m.visit_probability(&ch.bounds);
                }
            }
            c
        };
        if h == Heuristic::Exact {
            crate::stats::det_par_sum(&self.nodes, per_node)
        } else {
            self.nodes.iter().map(per_node).sum()
        }
    }

    /// Statistics, pricing under the exact metric only when `exact` is set.
    pub fn stats(&self, exact: bool) -> WideStats {
        let (ct, ci) = (self.config.ct, self.config.ci);
        let children: usize = self.nodes.iter().map(|n| n.children.len()).sum();
        let leaves = self
            .nodes
            .iter()
            .flat_map(|n| &n.children)
            .filter(|c| matches!(c.kind, WideKind::Leaf { .. }))
            .count();
        let mut max_depth = 0;
        let mut stack = vec![(0u32, 0u32)];
        while let Some((i, d)) = stack.pop() {
            for c in &self.nodes[i as usize].children {
                match c.kind {
                    WideKind::Node(j) => stack.push((j, d + 1)),
                    WideKind::Leaf { .. } => max_depth = max_depth.max(d + 1),
                }
            }
        }
        let tris = self.prim_order.len().max(1) as f64;
        WideStats {
            width: self.width,
            nodes: self.nodes.len(),
            leaves,
            mean_children: children as f64 / self.nodes.len().max(1) as f64,
            max_depth,
            sah_cost: self.cost(Heuristic::Sah, ct, ci),
            siroh_cost: self.cost(Heuristic::Siroh, ct, ci),
            exact_cost: if exact {
                self.cost(Heuristic::Exact, ct, ci)
            } else {
                f64::NAN
            },
            node_bytes_per_triangle: self.nodes.len() as f64 * 32.0 * f64::from(self.width) / tris,
            collapse_ms: self.collapse_ms,
        }
    }

    /// Checks the tree against the primitives' boxes: every primitive in exactly one leaf, every
    /// child box the tight box of its primitives, every node box the union of its children's,
    /// 1…width children per node (2 or more below the root), every node reached once.
    pub fn validate(&self, prim_boxes: &[Aabb]) -> Result<(), String> {
        let n = prim_boxes.len();
        if self.prim_order.len() != n {
            return Err(format!(
                "{} primitives in the order, {n} in the scene",
                self.prim_order.len()
            ));
        }
        let mut seen = vec![false; n];
        for &p in &self.prim_order {
            let s = seen
                .get_mut(p as usize)
                .ok_or(format!("primitive {p} out of range"))?;
            if *s {
                return Err(format!("primitive {p} appears twice"));
            }
            *s = true;
        }
        let mut covered = vec![false; n];
        let mut reached = vec![false; self.nodes.len()];
        let mut stack = vec![0u32];
        while let Some(i) = stack.pop() {
            let r = reached
                .get_mut(i as usize)
                .ok_or(format!("node {i} out of range"))?;
            if *r {
                return Err(format!("node {i} reached twice"));
            }
            *r = true;
            let node = &self.nodes[i as usize];
            let k = node.children.len();
            if k == 0 || k > self.width as usize || (i != 0 && k < 2) {
                return Err(format!("node {i} has {k} children (width {})", self.width));
            }
            let mut union = Aabb::EMPTY;
            for c in &node.children {
                union = union.union(c.bounds);
                match c.kind {
                    WideKind::Node(j) => {
                        if j <= i {
                            return Err(format!("node {i}'s child {j} is not after it"));
                        }
                        let cb = self
                            .nodes
                            .get(j as usize)
                            .ok_or(format!("node {j} out of range"))?
                            .bounds;
                        if cb != c.bounds {
                            return Err(format!("node {j}'s box differs from its parent's copy"));
                        }
                        stack.push(j);
                    }
                    WideKind::Leaf { first, count } => {
                        let (a, b) = (first as usize, (first + count) as usize);
                        if count == 0 || b > n {
                            return Err(format!("node {i}: leaf {a}..{b} out of range"));
                        }
                        let mut tight = Aabb::EMPTY;
                        for &p in &self.prim_order[a..b] {
                            if covered[p as usize] {
                                return Err(format!("primitive {p} in two leaves"));
                            }
                            covered[p as usize] = true;
                            tight = tight.union(prim_boxes[p as usize]);
                        }
                        if tight != c.bounds {
                            return Err(format!("node {i}: a leaf box is not tight"));
                        }
                    }
                }
            }
            if union != node.bounds {
                return Err(format!("node {i}'s box is not the union of its children's"));
            }
        }
        if let Some(p) = covered.iter().position(|&c| !c) {
            return Err(format!("primitive {p} is in no leaf"));
        }
        if let Some(i) = reached.iter().position(|&r| !r) {
            return Err(format!("node {i} is unreachable"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::testutil::{random_triangles, Rng};
    use crate::bvh::{build_triangles, SplitSearch, DEFAULT_BINS};
    use crate::geom::Triangle;
    use glam::Vec3;

    fn boxes(tris: &[Triangle]) -> Vec<Aabb> {
        tris.iter().map(Triangle::bounds).collect()
    }

    /// Every width and metric gives a valid tree whose cost never exceeds the binary tree's (the
    /// binary tree is one of the wide trees the programme chooses from when its leaves fit) and
    /// never rises with the width (a 4-wide tree is an 8-wide one too): random, large-triangle,
    /// identical and one-triangle scenes.
    #[test]
    fn collapses_are_valid_and_no_dearer_than_narrower_trees() {
        let mut rng = Rng::new(3);
        let unit = Aabb::new(Vec3::ZERO, Vec3::new(8.0, 3.0, 5.0));
        let scenes = [
            random_triangles(&mut rng, 3000, &unit, 0.4),
            random_triangles(&mut rng, 500, &unit, 2.0),
            vec![Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y); 50],
            vec![Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y)],
        ];
        for tris in &scenes {
            for h in Heuristic::ALL {
                let cfg = BuildConfig {
                    heuristic: h,
                    split: if tris.len() > 1000 && h == Heuristic::Exact {
                        SplitSearch::Binned { bins: 8 }
                    } else {
                        SplitSearch::Binned { bins: DEFAULT_BINS }
                    },
                    ..BuildConfig::default()
                };
                let bin = build_triangles(tris, &cfg).unwrap();
                let binary = bin.cost(h, &cfg);
                let mut prev = f64::INFINITY;
                for w in WIDTHS {
                    let t = collapse(&bin, w, &cfg).unwrap();
                    t.validate(&boxes(tris))
                        .unwrap_or_else(|e| panic!("{h} width {w}: {e}"));
                    let c = t.cost(h, cfg.ct, cfg.ci);
                    // (A binary tree that is one leaf pays no node; its wide tree pays the root.)
                    let root_leaf = matches!(bin.nodes[0].kind, NodeKind::Leaf { .. });
                    assert!(
                        root_leaf || c <= binary * (1.0 + 1e-12),
                        "{h} width {w}: {c} > {binary}"
                    );
                    assert!(c <= prev * (1.0 + 1e-12), "{h} width {w}: {c} > {prev}");
                    prev = c;
                }
            }
        }
    }

    /// The programme is exact: on small trees its wide tree's cost equals the cheapest of every
    /// wide tree over the binary tree's nodes, found by brute force — every assignment of keep (a
    /// wide node), open (its children join its parent's) or leaf (its whole subtree one leaf, if
    /// it fits) to each inner node — for widths 2, 4, 8, every metric and leaf bounds 1, 2 and 8.
    #[test]
    fn collapse_is_the_brute_force_optimum_on_small_trees() {
        #[derive(Clone, Copy, PartialEq)]
        enum A {
            Keep,
            Open,
            Leaf,
        }
        // Cost of the wide tree an assignment gives, or None when a node has too many children
        // or a leaf too many primitives.
        fn eval(
            t: &Bvh,
            a: &[A],
            w: usize,
            p: &[f64],
            cnt: &[u32],
            cfg: &BuildConfig,
        ) -> Option<f64> {
            fn expand(t: &Bvh, a: &[A], n: usize, out: &mut Vec<usize>) {
                match t.nodes[n].kind {
                    NodeKind::Inner { left, right } if a[n] == A::Open => {
                        expand(t, a, left as usize, out);
                        expand(t, a, right as usize, out);
                    }
                    _ => out.push(n),
                }
            }
            let mut cost = 0.0;
            let mut stack = vec![0usize];
            while let Some(n) = stack.pop() {
                let NodeKind::Inner { left, right } = t.nodes[n].kind else {
                    unreachable!()
                };
                cost += p[n] * cfg.ct;
                let mut kids = Vec::new();
                expand(t, a, left as usize, &mut kids);
                expand(t, a, right as usize, &mut kids);
                if kids.len() > w {
                    return None;
                }
                for k in kids {
                    let inner = matches!(t.nodes[k].kind, NodeKind::Inner { .. });
                    if inner && a[k] == A::Keep {
                        stack.push(k);
                    } else {
                        if inner && cnt[k] > cfg.max_leaf {
                            return None;
                        }
                        cost += p[k] * cfg.ci * f64::from(cnt[k]);
                    }
                }
            }
            Some(cost)
        }
        let mut rng = Rng::new(9);
        let unit = Aabb::new(Vec3::ZERO, Vec3::new(4.0, 2.0, 3.0));
        let mut checked = 0;
        for case in 0..18 {
            let tris = random_triangles(&mut rng, 5 + case, &unit, 0.6);
            for max_leaf in [1, 2, 8] {
                let h = Heuristic::ALL[case % 3];
                let cfg = BuildConfig {
                    heuristic: h,
                    max_leaf,
                    ..BuildConfig::default()
                };
                let bin = build_triangles(&tris, &cfg).unwrap();
                let inner: Vec<usize> = (0..bin.nodes.len())
                    .filter(|&i| i != 0 && matches!(bin.nodes[i].kind, NodeKind::Inner { .. }))
                    .collect();
                if !matches!(bin.nodes[0].kind, NodeKind::Inner { .. }) || inner.len() > 10 {
                    continue;
                }
                let m = Metric::new(h, &bin.scene);
                let p: Vec<f64> = bin
                    .nodes
                    .iter()
                    .map(|n| m.visit_probability(&n.bounds))
                    .collect();
                let mut cnt = vec![0u32; bin.nodes.len()];
                for &i in preorder(&bin).iter().rev() {
                    cnt[i as usize] = match bin.nodes[i as usize].kind {
                        NodeKind::Leaf { count, .. } => count,
                        NodeKind::Inner { left, right } => cnt[left as usize] + cnt[right as usize],
                    };
                }
                for w in WIDTHS {
                    let mut best = f64::INFINITY;
                    let mut a = vec![A::Keep; bin.nodes.len()];
                    for code in 0..3usize.pow(inner.len() as u32) {
                        let mut c = code;
                        for &i in &inner {
                            a[i] = [A::Keep, A::Open, A::Leaf][c % 3];
                            c /= 3;
                        }
                        if let Some(v) = eval(&bin, &a, w as usize, &p, &cnt, &cfg) {
                            best = best.min(v);
                        }
                    }
                    let t = collapse(&bin, w, &cfg).unwrap();
                    t.validate(&boxes(&tris)).unwrap();
                    let got = t.cost(h, cfg.ct, cfg.ci);
                    let rel = (got - best).abs() / best;
                    assert!(
                        rel < 1e-12,
                        "case {case} {h} leaf ≤ {max_leaf} width {w}: {got} vs {best}"
                    );
                    checked += 1;
                }
            }
        }
        assert!(checked >= 60, "only {checked} cases small enough");
    }

    #[test]
    fn bad_widths_and_empty_trees_are_errors() {
        let tris = vec![Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y)];
        let cfg = BuildConfig::default();
        let bin = build_triangles(&tris, &cfg).unwrap();
        for w in [0, 1, 3, 16] {
            assert_eq!(collapse(&bin, w, &cfg).unwrap_err(), WideError::BadWidth(w));
        }
        let empty = Bvh {
            nodes: Vec::new(),
            ..bin
        };
        assert_eq!(collapse(&empty, 4, &cfg).unwrap_err(), WideError::Empty);
    }

    /// A validation failure is found: a leaf that lost a primitive, a duplicated one.
    #[test]
    fn validate_catches_broken_trees() {
        let mut rng = Rng::new(4);
        let unit = Aabb::new(Vec3::ZERO, Vec3::splat(3.0));
        let tris = random_triangles(&mut rng, 200, &unit, 0.5);
        let cfg = BuildConfig::default();
        let t = collapse(&build_triangles(&tris, &cfg).unwrap(), 4, &cfg).unwrap();
        let b = boxes(&tris);
        t.validate(&b).unwrap();
        let mut dup = t.clone();
        dup.prim_order[1] = dup.prim_order[0];
        assert!(dup.validate(&b).is_err());
        let mut loose = t.clone();
        loose.nodes[0].bounds.max += Vec3::ONE;
        assert!(loose.validate(&b).is_err());
    }
}
