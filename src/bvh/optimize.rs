//! The optimizer: lowers a finished tree's total cost `C_T·Σ_inner p + C_I·Σ_leaf p·n` under any
//! [`Metric`] that prices a box — the stage after the top-down build, taking and returning a
//! [`Bvh`].
//!
//! **Treelet restructuring** (Karras & Aila, "Fast Parallel Construction of High-Quality Bounding
//! Volume Hierarchies", HPG 2013): every inner node, bottom-up, roots a treelet grown by repeatedly
//! opening the treelet leaf of largest visit probability (their "largest surface area", here the
//! metric's own p) until it has [`OptimizeConfig::treelet_leaves`] leaves; a dynamic programme over
//! the treelet's leaf subsets then finds the topology of least cost over those leaves — exactly,
//! since a node's p depends on its box alone and every subtree below a treelet leaf keeps its cost.
//! **Leaf collapse** is part of the programme: a subset of at most `max_leaf` primitives may become
//! one leaf (`C_I·p·n`) when that is cheaper than any inner node over it.
//!
//! Properties: the cost never rises (a treelet is rewritten only when the programme's optimum is
//! below its current cost), the depth cap of the build configuration holds (a rewrite that would
//! exceed it is not made), boxes stay tight (unions of the same primitive boxes), and the result
//! depends on the input tree alone (one fixed order, no threads, ties to the first candidate).
//! Passes repeat until one lowers the cost by less than [`OptimizeConfig::min_gain`] (relative) or
//! [`OptimizeConfig::max_passes`] have run.
//!
//! **Incremental passes.** After the first pass a treelet is formed again only at a node whose
//! subtree changed since it was last examined (`stale`): the treelet and its optimum depend on the
//! subtree alone, so skipping the others changes nothing. Reinsertion, whose search reads the whole
//! tree, tries only the nodes near the last pass's changes (`dirty`: a node changed, or its parent
//! or sibling did) — a heuristic, so a pass of that kind gaining less than the minimum is followed
//! by one that tries every node, and only such a pass can stop the optimizer. Measured on Sibenik
//! and Conference (docs/RESULTS.md, 2026-12-23): about the same costs in 0.5–0.75× the time.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::metric::Metric;
use super::tree::{Bvh, BvhNode, NodeKind};
use super::{BuildConfig, Heuristic};
use crate::geom::Aabb;

/// Largest treelet the programme handles (its tables have 2^n entries).
pub const MAX_TREELET_LEAVES: usize = 10;

/// Most candidate places one reinsertion's branch-and-bound search examines (the best found so
/// far is taken). Real scenes need about 42 (Conference); where every box contains one point the
/// bound prunes nothing and each search read the whole tree: full optimization 4.5, 20, 83 and
/// 341 s at 12.5k–100k such triangles.
pub const MAX_REINSERT_STEPS: usize = 512;

/// How hard `--optimize` works ([`super::BuildConfig::optimize_effort`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Effort {
    /// Two starts (the metric's own greedy tree and the other closed-form metric's, optimized
    /// under it), each optimized until a pass gains < 0.01 %, then an iterated local search
    /// ([`super::build_with_progress`]): the cheapest trees, in 100–160× the binned SAH build's
    /// time (Conference, Sibenik, Sponza; docs/RESULTS.md "The fast optimizer").
    #[default]
    Full,
    /// One start (the metric's own greedy tree) and [`OptimizeConfig::fast`]: on Conference
    /// 96–98 % of the full effort's gain in 3.25–3.9× the binned SAH build's time, greedy tree
    /// included (71–88 % on Sibenik and Sponza).
    Fast,
    /// One start, every leaf the optimizer's (Karras & Aila 2013's setup): the metric's greedy
    /// tree built with C_T = 0 (split while any split helps: one primitive per leaf, the planes
    /// those of the real C_T), then optimized under the real costs until a pass gains < 0.01 %,
    /// no second start and no iterated local search. A leaf the full effort's greedy start
    /// collapsed is never split again (treelets and reinsertion only merge); here every collapse
    /// is the optimizer's. Its cost is a little above the full effort's (SIROH: +0.01 … +0.40 %
    /// on Sponza, Sibenik, Conference and the forest), its interior work per ray lower on all
    /// four (Conference −2.6 %), in 0.26–0.36 of its time (docs/RESULTS.md, "One start from
    /// single-primitive leaves").
    Single,
}

impl Effort {
    /// The name on the command line and in JSON ("full", "fast").
    pub fn name(self) -> &'static str {
        match self {
            Effort::Full => "full",
            Effort::Fast => "fast",
            Effort::Single => "single",
        }
    }
}

impl std::fmt::Display for Effort {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Effort {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "full" => Ok(Effort::Full),
            "fast" => Ok(Effort::Fast),
            "single" => Ok(Effort::Single),
            _ => Err(format!(
                "unknown optimizer effort `{s}` (full, fast or single)"
            )),
        }
    }
}

/// Settings of [`optimize`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OptimizeConfig {
    /// Treelet restructuring in every pass.
    pub treelets: bool,
    /// Leaves per treelet (3..=[`MAX_TREELET_LEAVES`]; Karras & Aila use 7).
    pub treelet_leaves: u32,
    /// Reinsertion in every pass (after the treelets).
    pub reinsertion: bool,
    /// Most passes over the tree.
    pub max_passes: u32,
    /// Stop when a pass lowers the cost by less than this fraction of it.
    pub min_gain: f64,
    /// Incremental passes (module docs): treelets only over changed subtrees, reinsertion only
    /// near changes with a confirming pass over every node. Off: every pass visits every node
    /// (the reference the tests compare with).
    #[serde(default = "yes")]
    pub incremental: bool,
    /// The fraction of a reinsertion pass's candidates tried, those of largest visit probability
    /// first (1: every candidate). Measured on Conference: the tenth of largest p gives about
    /// the whole pass's gain in a fifth of its time (module docs).
    #[serde(default = "one")]
    pub reinsert_fraction: f64,
}

fn yes() -> bool {
    true
}

fn one() -> f64 {
    1.0
}

impl Default for OptimizeConfig {
    fn default() -> Self {
        Self {
            treelets: true,
            treelet_leaves: 7,
            reinsertion: true,
            max_passes: 16,
            min_gain: 1e-4,
            incremental: true,
            reinsert_fraction: 1.0,
        }
    }
}

impl OptimizeConfig {
    /// The settings of [`Effort::Fast`]: 5-leaf treelets, at most 3 passes, reinsertion of the
    /// tenth of the nodes of largest p. Measured on Conference (docs/RESULTS.md, "The fast
    /// optimizer"): 5-leaf treelets take about a third of 7-leaf ones' time for 0.1–0.4 % more
    /// cost, the tenth of largest p about the whole reinsertion's gain, and the passes after the
    /// third gain < 0.5 %.
    pub fn fast() -> Self {
        Self {
            treelet_leaves: 5,
            max_passes: 3,
            reinsert_fraction: 0.1,
            ..Self::default()
        }
    }

    /// Checks every field, naming the first bad one.
    pub fn check(&self) -> Result<(), super::BvhError> {
        let bad = |field: &'static str, value: String| {
            Err(super::BvhError::InvalidConfig { field, value })
        };
        if !(3..=MAX_TREELET_LEAVES as u32).contains(&self.treelet_leaves) {
            return bad("treelet_leaves", self.treelet_leaves.to_string());
        }
        if self.max_passes == 0 {
            return bad("max_passes", self.max_passes.to_string());
        }
        if !(self.min_gain.is_finite() && self.min_gain >= 0.0) {
            return bad("min_gain", self.min_gain.to_string());
        }
        if !(self.reinsert_fraction > 0.0 && self.reinsert_fraction <= 1.0) {
            return bad("reinsert_fraction", self.reinsert_fraction.to_string());
        }
        Ok(())
    }
}

/// One pass of [`optimize`]: the tree's cost under the metric after it, and what it did.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PassReport {
    /// The metric optimized.
    pub heuristic: Heuristic,
    /// The metric of the greedy tree the optimization started from.
    pub start: Heuristic,
    /// Pass number (1 = first).
    pub pass: u32,
    /// Cost after the pass.
    pub cost: f64,
    /// Treelets rewritten.
    pub rewritten: u64,
    /// Treelets examined.
    pub treelets: u64,
    /// Nodes the reinsertion tried to move.
    pub tried: u64,
    /// Nodes it moved.
    pub moved: u64,
    /// Wall-clock time of the treelet part of the pass (ms; the rest of `ms` is reinsertion).
    #[serde(default)]
    pub treelet_ms: f64,
    /// Wall-clock time of the pass (ms).
    pub ms: f64,
}

/// What [`optimize`] did: the cost before and after each pass.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OptimizeReport {
    /// The metric optimized.
    pub heuristic: Option<Heuristic>,
    /// The metric of the greedy tree the optimization started from.
    pub start: Option<Heuristic>,
    /// The settings it ran with.
    pub config: Option<OptimizeConfig>,
    /// Cost of the input tree under the metric.
    pub initial_cost: f64,
    /// Every pass, in order.
    pub passes: Vec<PassReport>,
    /// Wall-clock time of the whole optimization (ms), conversion included.
    pub ms: f64,
}

const NONE: u32 = u32::MAX;

/// A place the reinsertion search may put a node: beside `node` at `depth`, with the growth of its
/// ancestors' cost `induced`. Ordered for a min-heap on `induced`, ties by node index.
#[derive(Clone, Copy, Debug)]
struct Candidate {
    induced: f64,
    node: u32,
    depth: u32,
}

impl PartialEq for Candidate {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == std::cmp::Ordering::Equal
    }
}
impl Eq for Candidate {}
impl PartialOrd for Candidate {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Candidate {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        o.induced
            .total_cmp(&self.induced)
            .then(o.node.cmp(&self.node))
    }
}

/// The optimizer's node: the tree with subtree sums kept up to date.
#[derive(Clone, Copy, Debug)]
struct Node {
    bounds: Aabb,
    /// Children (NONE for an input leaf). A collapsed node keeps its children, so its primitives
    /// stay reachable, and is a leaf.
    left: u32,
    right: u32,
    /// Parent (NONE for the root; kept by reinsertion, not read by the treelet pass).
    parent: u32,
    /// For an input leaf: its range in the input's `prim_order`.
    first: u32,
    /// Primitives below.
    count: u32,
    /// Traversed as a leaf (an input leaf, or a collapsed subtree).
    leaf: bool,
    /// Visit probability of `bounds`.
    p: f64,
    /// Cost of the subtree (this node's term included).
    cost: f64,
    /// Height of the subtree as traversed (a leaf: 0).
    height: u32,
}

/// Optimizes `tree` under the metric `cfg.heuristic` with the costs of `cfg` (see the module
/// docs). `on_pass` is called after every pass. The tree's own configuration is kept, with
/// `optimize` set.
pub fn optimize(
    tree: &Bvh,
    cfg: &BuildConfig,
    opt: &OptimizeConfig,
    on_pass: &mut dyn FnMut(&PassReport),
) -> Result<(Bvh, OptimizeReport), super::BvhError> {
    cfg.check()?;
    opt.check()?;
    if cfg.heuristic == super::Heuristic::Rays && cfg.rays.is_none() {
        return Err(super::BvhError::NoRayField);
    }
    let start = Instant::now();
    let start_metric = tree
        .optimize
        .first()
        .and_then(|r| r.start)
        .unwrap_or(tree.config.heuristic);
    let metric = Metric::for_config(cfg, &tree.scene);
    let mut o = Optimizer::new(tree, cfg, opt, metric);
    let initial_cost = o.nodes[o.root as usize].cost;
    let mut report = OptimizeReport {
        heuristic: Some(cfg.heuristic),
        start: Some(start_metric),
        config: Some(*opt),
        initial_cost,
        passes: Vec::new(),
        ms: 0.0,
    };
    let mut cost = initial_cost;
    for pass in 1..=opt.max_passes {
        let t = Instant::now();
        // Whether this pass's reinsertion tries every node (the first, and the confirming pass
        // below) or only those near the last pass's changes.
        let full = o.dirty.is_none();
        let (treelets, rewritten) = if opt.treelets { o.pass() } else { (0, 0) };
        let treelet_ms = t.elapsed().as_secs_f64() * 1e3;
        let (tried, moved) = if opt.reinsertion {
            o.reinsertion_pass()
        } else {
            (0, 0)
        };
        let new_cost = o.nodes[o.root as usize].cost;
        let r = PassReport {
            heuristic: cfg.heuristic,
            start: start_metric,
            pass,
            cost: new_cost,
            rewritten,
            treelets,
            tried,
            moved,
            treelet_ms,
            ms: t.elapsed().as_secs_f64() * 1e3,
        };
        on_pass(&r);
        report.passes.push(r);
        let gain = cost - new_cost;
        cost = new_cost;
        // NaN-safe: a NaN gain stops too.
        let gained = gain > opt.min_gain * cost.abs();
        if !gained {
            // A pass that tried only the nodes near changes is confirmed by one that tries all:
            // the search stops where no node anywhere moves for the minimum gain.
            if opt.reinsertion && !full && gain.is_finite() {
                o.dirty = None;
                continue;
            }
            break;
        }
    }
    let mut out = o.emit(tree);
    report.ms = start.elapsed().as_secs_f64() * 1e3;
    out.build_ms = tree.build_ms + report.ms;
    out.config = BuildConfig {
        optimize: true,
        ..*cfg
    };
    out.optimize = tree.optimize.clone();
    out.optimize.push(report.clone());
    Ok((out, report))
}

struct Optimizer<'a> {
    nodes: Vec<Node>,
    /// The root's index (reinsertion can put a new node above the old root).
    root: u32,
    cfg: &'a BuildConfig,
    metric: Metric,
    k: usize,
    // Per-treelet scratch, 2^k entries each.
    boxes: Vec<Aabb>,
    p: Vec<f64>,
    n: Vec<u32>,
    c: Vec<f64>,
    h: Vec<u32>,
    /// Best left subset of each subset, or 0 for "collapse to a leaf".
    choice: Vec<u32>,
    /// Nodes a treelet rewrite or a reinsertion changed since the last reinsertion pass (`None`:
    /// every node, before the first).
    dirty: Option<Vec<bool>>,
    /// Whether a node's subtree may have changed since its treelet was last examined (upward
    /// closed: a stale node's parent is stale). A treelet over an unchanged subtree is the same
    /// treelet with the same optimum, so the treelet pass skips it; one rejected only by the
    /// depth cap stays stale (its depth can shrink).
    stale: Vec<bool>,
    /// [`OptimizeConfig::incremental`].
    incremental: bool,
    /// [`OptimizeConfig::reinsert_fraction`].
    reinsert_fraction: f64,
}

impl<'a> Optimizer<'a> {
    fn new(tree: &Bvh, cfg: &'a BuildConfig, opt: &OptimizeConfig, metric: Metric) -> Self {
        let k = opt.treelet_leaves as usize;
        let mut nodes: Vec<Node> = tree
            .nodes
            .iter()
            .map(|n| {
                let (left, right, first, count, leaf) = match n.kind {
                    NodeKind::Leaf { first, count } => (NONE, NONE, first, count, true),
                    NodeKind::Inner { left, right } => (left, right, 0, 0, false),
                };
                Node {
                    bounds: n.bounds,
                    left,
                    right,
                    parent: NONE,
                    first,
                    count,
                    leaf,
                    p: metric.visit_probability(&n.bounds),
                    cost: 0.0,
                    height: 0,
                }
            })
            .collect();
        for i in 0..nodes.len() {
            if !nodes[i].leaf {
                let (l, r) = (nodes[i].left, nodes[i].right);
                nodes[l as usize].parent = i as u32;
                nodes[r as usize].parent = i as u32;
            }
        }
        let m = 1usize << k;
        let n_nodes = nodes.len();
        let mut o = Self {
            nodes,
            root: 0,
            cfg,
            metric,
            k,
            boxes: vec![Aabb::EMPTY; m],
            p: vec![0.0; m],
            n: vec![0; m],
            c: vec![0.0; m],
            h: vec![0; m],
            choice: vec![0; m],
            dirty: None,
            stale: vec![true; n_nodes],
            incremental: opt.incremental,
            reinsert_fraction: opt.reinsert_fraction,
        };
        o.resum();
        o
    }

    /// One pass: every inner node roots a treelet, children before parents. Returns the number of
    /// treelets examined and rewritten.
    fn pass(&mut self) -> (u64, u64) {
        // Depth of every traversed node, and the inner nodes in post-order (a restructure moves
        // nodes only inside the treelet's subtree, whose nodes all come earlier in the order, so
        // the order and the depths of the nodes still to come stay valid).
        let mut depth = vec![0u32; self.nodes.len()];
        let mut post = Vec::with_capacity(self.nodes.len() / 2);
        let mut stack = vec![(self.root, false)];
        while let Some((i, expanded)) = stack.pop() {
            let nd = self.nodes[i as usize];
            if nd.leaf {
                continue;
            }
            if expanded {
                post.push(i);
                continue;
            }
            stack.push((i, true));
            for c in [nd.right, nd.left] {
                depth[c as usize] = depth[i as usize] + 1;
                stack.push((c, false));
            }
        }
        let (mut treelets, mut rewritten) = (0u64, 0u64);
        for &r in &post {
            if !self.stale[r as usize] {
                continue;
            }
            treelets += 1;
            if self.restructure(r, depth[r as usize]) {
                rewritten += 1;
            }
        }
        (treelets, rewritten)
    }

    /// Forms the treelet at inner node `root` (at `depth`) and rewrites it when its optimal
    /// topology is cheaper. Returns whether it did.
    fn restructure(&mut self, root: u32, depth: u32) -> bool {
        let k = self.k;
        let root_node = self.nodes[root as usize];
        let mut leaves: Vec<u32> = vec![root_node.left, root_node.right];
        let mut inner: Vec<u32> = vec![root];
        while leaves.len() < k {
            // Open the treelet leaf of largest p that is an inner node (the first of equals).
            let mut best: Option<usize> = None;
            for (j, &l) in leaves.iter().enumerate() {
                let nd = &self.nodes[l as usize];
                if !nd.leaf && best.is_none_or(|b| nd.p > self.nodes[leaves[b] as usize].p) {
                    best = Some(j);
                }
            }
            let Some(j) = best else { break };
            let l = leaves[j];
            let nd = self.nodes[l as usize];
            leaves[j] = nd.left;
            leaves.push(nd.right);
            inner.push(l);
        }
        let n = leaves.len();
        let full = (1u32 << n) - 1;
        let (ct, ci, max_leaf) = (self.cfg.ct, self.cfg.ci, self.cfg.max_leaf);
        for (j, &l) in leaves.iter().enumerate() {
            let nd = &self.nodes[l as usize];
            let s = 1usize << j;
            self.boxes[s] = nd.bounds;
            self.p[s] = nd.p;
            self.n[s] = nd.count;
            self.c[s] = nd.cost;
            self.h[s] = nd.height;
        }
        for s in 1..=full {
            if s & (s - 1) == 0 {
                continue;
            }
            let su = s as usize;
            let low = s & s.wrapping_neg();
            let rest = (s ^ low) as usize;
            let b = self.boxes[rest].union(self.boxes[low as usize]);
            self.boxes[su] = b;
            let p = self.metric.visit_probability(&b);
            self.p[su] = p;
            let cnt = self.n[rest] + self.n[low as usize];
            self.n[su] = cnt;
            // Partitions {a, s \ a} with a holding the lowest member (each unordered pair once).
            let (mut best, mut best_a) = (f64::INFINITY, 0u32);
            let others = s ^ low;
            let mut d = 0u32;
            loop {
                // `d` runs over the subsets of `others` except `others` itself (a ≠ s).
                if d != others {
                    let a = d | low;
                    let c = self.c[a as usize] + self.c[(s ^ a) as usize];
                    if c < best {
                        (best, best_a) = (c, a);
                    }
                }
                d = d.wrapping_sub(others) & others;
                if d == 0 {
                    break;
                }
            }
            let inner_cost = ct * p + best;
            let leaf_cost = ci * p * f64::from(cnt);
            if cnt <= max_leaf && leaf_cost < inner_cost {
                self.c[su] = leaf_cost;
                self.choice[su] = 0;
                self.h[su] = 0;
            } else {
                self.c[su] = inner_cost;
                self.choice[su] = best_a;
                self.h[su] = 1 + self.h[best_a as usize].max(self.h[(s ^ best_a) as usize]);
            }
        }
        let fu = full as usize;
        let old = root_node.cost;
        let cheaper = self.c[fu] < old - 1e-12 * old.abs();
        if !cheaper {
            self.stale[root as usize] = !self.incremental;
            return false;
        }
        if depth + self.h[fu] > self.cfg.max_depth {
            return false;
        }
        // Rewrite: the root keeps its index, the other opened nodes are reused in order.
        let mut free = inner[1..].iter().copied();
        let mut todo = vec![(root, full, false)];
        let mut post: Vec<(u32, u32)> = Vec::with_capacity(n);
        while let Some((idx, s, in_leaf)) = todo.pop() {
            if s & (s - 1) == 0 {
                continue;
            }
            let su = s as usize;
            let collapse = !in_leaf && self.choice[su] == 0;
            // Inside a collapsed subset the topology is any (never traversed): lowest member
            // against the rest.
            let a = if in_leaf || collapse {
                s & s.wrapping_neg()
            } else {
                self.choice[su]
            };
            let child = |t: u32, free: &mut dyn Iterator<Item = u32>| -> u32 {
                if t & (t - 1) == 0 {
                    leaves[t.trailing_zeros() as usize]
                } else {
                    free.next()
                        .expect("a binary tree over n leaves has n - 1 inner nodes")
                }
            };
            let (l, r) = (child(a, &mut free), child(s ^ a, &mut free));
            self.nodes[l as usize].parent = idx;
            self.nodes[r as usize].parent = idx;
            let nd = &mut self.nodes[idx as usize];
            nd.left = l;
            nd.right = r;
            nd.bounds = self.boxes[su];
            nd.p = self.p[su];
            nd.count = self.n[su];
            nd.leaf = in_leaf || collapse;
            post.push((idx, s));
            todo.push((l, a, in_leaf || collapse));
            todo.push((r, s ^ a, in_leaf || collapse));
        }
        // Sums bottom-up over the rewritten nodes (children were pushed after their parent).
        for &(idx, _) in post.iter().rev() {
            self.sum(idx);
        }
        // The treelet's height may have changed (its box has not): the ancestors' heights follow,
        // which the depth cap's checks read (left stale, a later rewrite or reinsertion above it
        // took a deeper subtree for a shallower one: trees 57–59 deep under a cap of 56). Their
        // boxes are unchanged, so the refit changes no p.
        self.refit_up(self.nodes[root as usize].parent);
        for &i in inner.iter().chain(&leaves) {
            self.mark(i);
        }
        // Its subtree changed: the root and every ancestor are examined again (the ancestors
        // later in this pass, the root's rewritten treelet in the next).
        for &i in &inner {
            self.stale[i as usize] = true;
        }
        self.make_stale_up(root);
        true
    }

    /// Marks `i` and its ancestors stale, up to the first that already is.
    fn make_stale_up(&mut self, mut i: u32) {
        while i != NONE {
            self.stale[i as usize] = true;
            let par = self.nodes[i as usize].parent;
            if par == NONE || self.stale[par as usize] {
                break;
            }
            i = par;
        }
    }

    /// Records that node `i` changed (see [`Self::dirty`]).
    fn mark(&mut self, i: u32) {
        if let Some(d) = &mut self.dirty {
            d[i as usize] = true;
        }
    }

    /// Subtree sums (primitive count, cost, height) of every traversed node, children first.
    fn resum(&mut self) {
        let mut post = Vec::with_capacity(self.nodes.len());
        let mut stack = vec![(self.root, false)];
        while let Some((i, expanded)) = stack.pop() {
            let nd = self.nodes[i as usize];
            if nd.leaf || expanded {
                post.push(i);
                continue;
            }
            stack.push((i, true));
            stack.push((nd.right, false));
            stack.push((nd.left, false));
        }
        for i in post {
            self.sum(i);
        }
    }

    /// Node `i`'s subtree sums from its children's (a leaf: its own term): primitive count, cost
    /// `C_T·p + cost(left) + cost(right)` or `C_I·p·n`, height.
    fn sum(&mut self, i: u32) {
        let nd = self.nodes[i as usize];
        if nd.leaf {
            let n = &mut self.nodes[i as usize];
            n.cost = self.cfg.ci * nd.p * f64::from(nd.count);
            n.height = 0;
        } else {
            let (l, r) = (self.nodes[nd.left as usize], self.nodes[nd.right as usize]);
            let n = &mut self.nodes[i as usize];
            n.count = l.count + r.count;
            n.cost = self.cfg.ct * nd.p + l.cost + r.cost;
            n.height = 1 + l.height.max(r.height);
        }
    }

    /// One reinsertion pass (Bittner, Hapala & Havran 2013): every traversed node below the root's
    /// children, largest p first, is taken out (its parent removed, its sibling moved up) and put
    /// back where the tree's cost is least — a branch-and-bound search from the root, bounded by
    /// the monotonicity of p — when that is cheaper than where it was. Returns the nodes tried
    /// and moved.
    fn reinsertion_pass(&mut self) -> (u64, u64) {
        let mut cand = Vec::with_capacity(self.nodes.len());
        let mut stack = vec![(self.root, 0u32)];
        // After the first pass only nodes near a change are tried: a node changed since the last
        // reinsertion pass, or whose parent or sibling did.
        let dirty = if self.incremental {
            self.dirty.replace(vec![false; self.nodes.len()])
        } else {
            None
        };
        let near = |i: u32, nodes: &[Node]| {
            let Some(d) = &dirty else { return true };
            let par = nodes[i as usize].parent;
            d[i as usize]
                || (par != NONE
                    && (d[par as usize]
                        || d[nodes[par as usize].left as usize]
                        || d[nodes[par as usize].right as usize]))
        };
        while let Some((i, d)) = stack.pop() {
            let nd = self.nodes[i as usize];
            if d >= 2 && near(i, &self.nodes) {
                cand.push(i);
            }
            if !nd.leaf {
                stack.push((nd.right, d + 1));
                stack.push((nd.left, d + 1));
            }
        }
        let p_of = |i: &u32| self.nodes[*i as usize].p;
        cand.sort_by(|a, b| p_of(b).total_cmp(&p_of(a)).then(a.cmp(b)));
        if self.reinsert_fraction < 1.0 {
            let keep = (cand.len() as f64 * self.reinsert_fraction).ceil() as usize;
            cand.truncate(keep);
        }
        let tol = 1e-12 * self.nodes[self.root as usize].cost.abs();
        let (mut tried, mut moved) = (0u64, 0u64);
        let mut heap = std::collections::BinaryHeap::new();
        for n in cand {
            tried += 1;
            if self.reinsert(n, tol, &mut heap) {
                moved += 1;
            }
        }
        self.resum();
        (tried, moved)
    }

    /// Replaces child `old` of `parent` by `new` (or makes `new` the root).
    fn replace_child(&mut self, parent: u32, old: u32, new: u32) {
        self.nodes[new as usize].parent = parent;
        if parent == NONE {
            self.root = new;
            return;
        }
        let pn = &mut self.nodes[parent as usize];
        if pn.left == old {
            pn.left = new;
        } else {
            debug_assert_eq!(pn.right, old);
            pn.right = new;
        }
    }

    /// Refits boxes, p and heights from `a` towards the root, stopping at the first node where
    /// neither changes (counts are redone by [`Self::resum`] after the pass); returns
    /// `C_T·Σ (p_old − p_new)` over the refitted nodes.
    fn refit_up(&mut self, mut a: u32) -> f64 {
        let ct = self.cfg.ct;
        let mut saved = 0.0;
        while a != NONE {
            let nd = self.nodes[a as usize];
            let (l, r) = (self.nodes[nd.left as usize], self.nodes[nd.right as usize]);
            let b = l.bounds.union(r.bounds);
            let h = 1 + l.height.max(r.height);
            if b == nd.bounds && h == nd.height {
                break;
            }
            let n = &mut self.nodes[a as usize];
            if b != nd.bounds {
                let p = self.metric.visit_probability(&b);
                saved += ct * (nd.p - p);
                n.bounds = b;
                n.p = p;
            }
            n.height = h;
            a = nd.parent;
        }
        saved
    }

    /// Takes node `n` out and puts it back at the cheapest place (see [`Self::reinsertion_pass`]);
    /// returns whether it moved.
    fn reinsert(
        &mut self,
        n: u32,
        tol: f64,
        heap: &mut std::collections::BinaryHeap<Candidate>,
    ) -> bool {
        let ct = self.cfg.ct;
        let par = self.nodes[n as usize].parent;
        if par == NONE {
            return false;
        }
        let g = self.nodes[par as usize].parent;
        if g == NONE {
            return false;
        }
        let pn = self.nodes[par as usize];
        let (sib, n_was_left) = if pn.left == n {
            (pn.right, true)
        } else {
            (pn.left, false)
        };
        // Out: the sibling takes the parent's place.
        self.replace_child(g, par, sib);
        let removal = ct * pn.p + self.refit_up(g);
        // Where is it cheapest back in? Induced cost: the growth of the candidate's ancestors.
        let nb = self.nodes[n as usize].bounds;
        let (pn_n, hn) = (self.nodes[n as usize].p, self.nodes[n as usize].height);
        let floor = ct * pn_n;
        let max_depth = self.cfg.max_depth;
        // Bounded from the start by the cost of putting it back where it was (= `removal`): only
        // places strictly cheaper are searched.
        let (mut best, mut best_x) = (removal - tol, NONE);
        heap.clear();
        heap.push(Candidate {
            induced: 0.0,
            node: self.root,
            depth: 0,
        });
        let mut steps = 0usize;
        while let Some(Candidate {
            induced,
            node: x,
            depth,
        }) = heap.pop()
        {
            if induced + floor >= best || steps == MAX_REINSERT_STEPS {
                break;
            }
            steps += 1;
            let xn = self.nodes[x as usize];
            let u = xn.bounds.union(nb);
            let pu = self.metric.visit_probability(&u);
            let total = induced + ct * pu;
            if total < best && depth + 1 + hn.max(xn.height) <= max_depth {
                (best, best_x) = (total, x);
            }
            if !xn.leaf {
                let child = induced + ct * (pu - xn.p);
                if child + floor < best {
                    for c in [xn.left, xn.right] {
                        heap.push(Candidate {
                            induced: child,
                            node: c,
                            depth: depth + 1,
                        });
                    }
                }
            }
        }
        let moved = best_x != NONE && best_x != sib;
        let x = if moved { best_x } else { sib };
        // In: the parent's slot becomes the new node over `x` and `n`.
        let xp = self.nodes[x as usize].parent;
        self.replace_child(xp, x, par);
        let (l, r) = if moved || n_was_left { (n, x) } else { (x, n) };
        let q = &mut self.nodes[par as usize];
        q.left = l;
        q.right = r;
        q.bounds = Aabb::EMPTY;
        q.p = 0.0;
        q.height = u32::MAX;
        self.nodes[n as usize].parent = par;
        self.nodes[x as usize].parent = par;
        self.refit_up(par);
        if moved {
            for i in [n, par, sib, x, g, xp] {
                if i != NONE {
                    self.mark(i);
                }
            }
            // Both places' subtrees changed (the new node `par` over `x` and `n`, and `g`, which
            // lost it).
            self.make_stale_up(par);
            self.make_stale_up(g);
        }
        moved
    }

    /// The optimized tree in the builder's layout: nodes in depth-first order (children after
    /// their parent), each leaf's primitives contiguous in the new primitive order.
    fn emit(&self, tree: &Bvh) -> Bvh {
        let mut nodes: Vec<BvhNode> = Vec::with_capacity(self.nodes.len());
        let mut prim_order: Vec<u32> = Vec::with_capacity(tree.prim_order.len());
        // (optimizer node, index of the output node to point at it: its parent slot).
        let mut stack: Vec<(u32, u32, bool)> = vec![(self.root, NONE, false)];
        let mut gather: Vec<u32> = Vec::new();
        while let Some((i, parent, is_right)) = stack.pop() {
            let nd = self.nodes[i as usize];
            let out = nodes.len() as u32;
            if parent != NONE {
                if let NodeKind::Inner { left, right } = &mut nodes[parent as usize].kind {
                    if is_right {
                        *right = out;
                    } else {
                        *left = out;
                    }
                }
            }
            if nd.leaf {
                let first = prim_order.len() as u32;
                gather.clear();
                gather.push(i);
                while let Some(g) = gather.pop() {
                    let gn = &self.nodes[g as usize];
                    if gn.left == NONE {
                        let (f, c) = (gn.first as usize, gn.count as usize);
                        prim_order.extend_from_slice(&tree.prim_order[f..f + c]);
                    } else {
                        gather.push(gn.right);
                        gather.push(gn.left);
                    }
                }
                nodes.push(BvhNode {
                    bounds: nd.bounds,
                    kind: NodeKind::Leaf {
                        first,
                        count: nd.count,
                    },
                });
            } else {
                nodes.push(BvhNode {
                    bounds: nd.bounds,
                    kind: NodeKind::Inner {
                        left: NONE,
                        right: NONE,
                    },
                });
                stack.push((nd.right, out, true));
                stack.push((nd.left, out, false));
            }
        }
        Bvh {
            nodes,
            prim_order,
            scene: tree.scene,
            config: tree.config,
            build_ms: tree.build_ms,
            optimize: Vec::new(),
            exact_pricing: tree.exact_pricing,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::testutil::{random_triangles, Rng};
    use crate::bvh::{build, SplitSearch};
    use crate::geom::Triangle;
    use glam::Vec3;

    fn boxes_of(tris: &[Triangle]) -> Vec<Aabb> {
        tris.iter().map(Triangle::bounds).collect()
    }

    /// The least cost of any tree over the primitives in `s` (a bit set), every leaf of at most
    /// `max_leaf` of them: an independent recursion over all partitions.
    fn brute(s: u32, boxes: &[Aabb], m: &Metric, cfg: &BuildConfig, memo: &mut [f64]) -> f64 {
        if !memo[s as usize].is_nan() {
            return memo[s as usize];
        }
        let b = (0..boxes.len())
            .filter(|i| s >> i & 1 == 1)
            .fold(Aabb::EMPTY, |a, i| a.union(boxes[i]));
        let p = m.visit_probability(&b);
        let n = s.count_ones();
        let mut best = if n <= cfg.max_leaf {
            cfg.ci * p * f64::from(n)
        } else {
            f64::INFINITY
        };
        if n >= 2 {
            let mut a = (s - 1) & s;
            while a > 0 {
                let c =
                    cfg.ct * p + brute(a, boxes, m, cfg, memo) + brute(s ^ a, boxes, m, cfg, memo);
                best = best.min(c);
                a = (a - 1) & s;
            }
        }
        memo[s as usize] = best;
        best
    }

    /// On inputs of at most 7 single-primitive leaves the root's treelet holds the whole tree, so
    /// one treelet pass finds the global optimum over all trees (leaf collapse included): equal
    /// to the brute force, under every metric, for leaf bounds 1 and 3.
    #[test]
    fn treelet_pass_finds_the_global_optimum_of_small_trees() {
        let mut rng = Rng::new(16);
        for trial in 0..60 {
            let n = 2 + trial % 6;
            let size = 0.1 + 3.0 * rng.f32();
            let tris = random_triangles(
                &mut rng,
                n,
                &Aabb::new(Vec3::ZERO, Vec3::new(10.0, 4.0, 7.0)),
                size,
            );
            let boxes = boxes_of(&tris);
            for h in Heuristic::ALL {
                for max_leaf in [1, 3] {
                    let cfg = BuildConfig {
                        heuristic: h,
                        split: SplitSearch::Sweep,
                        max_leaf,
                        ..BuildConfig::default()
                    };
                    let greedy = build(&boxes, &BuildConfig { max_leaf: 1, ..cfg }).unwrap();
                    let opt = OptimizeConfig {
                        treelets: true,
                        reinsertion: false,
                        max_passes: 1,
                        ..OptimizeConfig::default()
                    };
                    let (t, _) = optimize(&greedy, &cfg, &opt, &mut |_| {}).unwrap();
                    t.validate(&boxes).unwrap();
                    let m = Metric::new(h, &t.scene);
                    let mut memo = vec![f64::NAN; 1 << n];
                    let want = brute((1u32 << n) - 1, &boxes, &m, &cfg, &mut memo);
                    let got = t.cost(h, &cfg);
                    assert!(
                        (got - want).abs() <= 1e-9 * want,
                        "trial {trial} {h} max_leaf {max_leaf}: {got} vs optimum {want}"
                    );
                }
            }
        }
    }

    /// `n` random triangles of about `size` in a cube of edge `edge`, and their greedy SAH and
    /// SIROH trees under the depth cap `max_depth` (with each tree's metric and configuration).
    fn greedy_starts(
        rng: &mut Rng,
        n: usize,
        edge: f32,
        size: f32,
        max_depth: u32,
    ) -> (Vec<Aabb>, Vec<(Heuristic, BuildConfig, Bvh)>) {
        let tris = random_triangles(rng, n, &Aabb::new(Vec3::ZERO, Vec3::splat(edge)), size);
        let boxes = boxes_of(&tris);
        let starts = [Heuristic::Sah, Heuristic::Siroh]
            .into_iter()
            .map(|h| {
                let cfg = BuildConfig {
                    heuristic: h,
                    max_depth,
                    ..BuildConfig::default()
                };
                (h, cfg, build(&boxes, &cfg).unwrap())
            })
            .collect();
        (boxes, starts)
    }

    /// Boxes of every size sharing one centre (the binned search cannot split them: its greedy
    /// tree is the median fallback, as deep as the cap allows): the optimizer's rewrites deepen
    /// subtrees under ancestors whose heights must follow, or later rewrites and reinsertions
    /// above them break the cap (trees 57–59 deep under 56, which `siroh` could not read back).
    #[test]
    fn the_depth_cap_holds_where_every_centre_coincides() {
        let mut rng = Rng::new(23);
        for (n, max_depth) in [(2000, 12), (6000, 14)] {
            let boxes: Vec<Aabb> = (0..n)
                .map(|_| {
                    let h = Vec3::new(rng.f32(), rng.f32(), rng.f32()) * 10.0 + Vec3::splat(0.01);
                    Aabb::new(-h, h)
                })
                .collect();
            for h in [Heuristic::Sah, Heuristic::Siroh] {
                let cfg = BuildConfig {
                    heuristic: h,
                    max_depth,
                    ..BuildConfig::default()
                };
                let greedy = build(&boxes, &cfg).unwrap();
                assert!(greedy.stats(&cfg).max_depth <= max_depth);
                let (t, _) =
                    optimize(&greedy, &cfg, &OptimizeConfig::default(), &mut |_| {}).unwrap();
                t.validate(&boxes).unwrap();
                let d = t.stats(&cfg).max_depth;
                assert!(
                    d <= max_depth,
                    "{h} n {n}: depth {d} over the cap {max_depth}"
                );
                assert!(t.cost(h, &cfg) < greedy.cost(h, &cfg), "{h} n {n}: no gain");
            }
        }
    }

    /// Every pass lowers the cost or stops; the result validates, keeps leaves within
    /// `max_leaf`, respects a tight depth cap, and its cost is the reported one.
    #[test]
    fn passes_never_raise_the_cost_and_the_depth_cap_holds() {
        let mut rng = Rng::new(17);
        for (n, max_depth) in [(3000, 13), (3000, MAX_DEPTH_TEST), (500, 9)] {
            let (boxes, starts) = greedy_starts(&mut rng, n, 50.0, 2.0, max_depth);
            for (h, cfg, greedy) in starts {
                let mut costs = vec![greedy.cost(h, &cfg)];
                let (t, rep) = optimize(&greedy, &cfg, &OptimizeConfig::default(), &mut |r| {
                    costs.push(r.cost)
                })
                .unwrap();
                t.validate(&boxes).unwrap();
                assert!(costs.windows(2).all(|w| w[1] <= w[0]), "{h}: {costs:?}");
                assert!(!rep.passes.is_empty());
                let got = t.cost(h, &cfg);
                let last = *costs.last().unwrap();
                assert!((got - last).abs() <= 1e-9 * got, "{got} vs reported {last}");
                assert!(got < costs[0], "{h} n {n}: no gain at all");
                let st = t.stats(&cfg);
                assert!(st.max_depth <= max_depth, "{h}: depth {}", st.max_depth);
                assert!(st.leaf_size_histogram.len() <= cfg.max_leaf as usize + 1);
                // The same input gives the same tree.
                let (again, _) =
                    optimize(&greedy, &cfg, &OptimizeConfig::default(), &mut |_| {}).unwrap();
                assert_eq!(t.nodes, again.nodes);
                assert_eq!(t.prim_order, again.prim_order);
            }
        }
    }

    /// Skipping the treelets over unchanged subtrees changes nothing: treelet-only passes give
    /// the same tree, pass by pass, with incremental passes as without, under SAH and SIROH and
    /// with a tight depth cap (whose rejected treelets stay stale), while examining fewer treelets.
    #[test]
    fn incremental_treelet_passes_are_exact() {
        let mut rng = Rng::new(18);
        for (n, max_depth) in [(4000, MAX_DEPTH_TEST), (2000, 12)] {
            let (_, starts) = greedy_starts(&mut rng, n, 40.0, 3.0, max_depth);
            for (h, cfg, greedy) in starts {
                let run = |incremental: bool| {
                    let opt = OptimizeConfig {
                        reinsertion: false,
                        min_gain: 0.0,
                        incremental,
                        ..OptimizeConfig::default()
                    };
                    let mut passes = Vec::new();
                    let (t, _) = optimize(&greedy, &cfg, &opt, &mut |r| passes.push(*r)).unwrap();
                    (t, passes)
                };
                let (a, pa) = run(true);
                let (b, pb) = run(false);
                assert_eq!(a.nodes, b.nodes, "{h} n {n}");
                assert_eq!(a.prim_order, b.prim_order);
                let costs = |p: &[PassReport]| p.iter().map(|r| r.cost).collect::<Vec<_>>();
                assert_eq!(costs(&pa), costs(&pb));
                assert!(pa.len() >= 2, "{h}: {} passes", pa.len());
                let examined = |p: &[PassReport]| p.iter().map(|r| r.treelets).sum::<u64>();
                assert!(examined(&pa) < examined(&pb), "{h}: no treelet skipped");
            }
        }
    }

    const MAX_DEPTH_TEST: u32 = crate::bvh::MAX_DEPTH;

    #[test]
    fn bad_settings_are_named() {
        let bad = OptimizeConfig {
            treelet_leaves: 11,
            ..OptimizeConfig::default()
        };
        assert!(bad
            .check()
            .unwrap_err()
            .to_string()
            .contains("treelet_leaves"));
        let bad = OptimizeConfig {
            min_gain: f64::NAN,
            ..OptimizeConfig::default()
        };
        assert!(bad.check().unwrap_err().to_string().contains("min_gain"));
        for f in [0.0, -0.1, 1.5, f64::NAN] {
            let bad = OptimizeConfig {
                reinsert_fraction: f,
                ..OptimizeConfig::default()
            };
            assert!(
                bad.check()
                    .unwrap_err()
                    .to_string()
                    .contains("reinsert_fraction"),
                "{f}"
            );
        }
    }

    /// `reinsert_fraction` < 1: a reinsertion pass tries that share of its candidates, rounded
    /// up (those of largest p), and the tree stays valid and no dearer than its start.
    #[test]
    fn reinsertion_tries_the_fraction_of_largest_p() {
        let mut rng = Rng::new(27);
        let (boxes, starts) = greedy_starts(&mut rng, 3000, 40.0, 3.0, MAX_DEPTH_TEST);
        for (h, cfg, greedy) in starts {
            let first = |frac: f64| {
                let opt = OptimizeConfig {
                    treelets: false,
                    max_passes: 1,
                    reinsert_fraction: frac,
                    ..OptimizeConfig::default()
                };
                let mut passes = Vec::new();
                let (t, _) = optimize(&greedy, &cfg, &opt, &mut |r| passes.push(*r)).unwrap();
                t.validate(&boxes).unwrap();
                assert!(t.cost(cfg.heuristic, &cfg) <= greedy.cost(cfg.heuristic, &cfg));
                passes[0].tried
            };
            let all = first(1.0);
            assert!(all > 100, "{h}: {all} candidates");
            assert_eq!(first(0.1), (all as f64 * 0.1).ceil() as u64, "{h}");
        }
    }
}
