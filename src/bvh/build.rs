//! The top-down builder: one shared base ([`build`]) that decides leaf or split, enforces the depth
//! cap and records nodes, over two split searches — a full sweep ([`Sweep`]) and a binned search
//! ([`Binned`]) — that price every candidate with the same [`Metric`].
//!
//! Split cost `C = p_P·C_T + p_L·N_L·C_I + p_R·N_R·C_I`, leaf cost `p_P·N_P·C_I` (SPEC §2), every p
//! relative to the scene box.

use std::ops::Range;
use std::time::Instant;

use glam::Vec3;

use super::metric::Metric;
use super::{BuildConfig, BvhError, SplitSearch};
use crate::geom::{Aabb, Triangle};

/// What a builder node is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NodeKind {
    /// Primitives `prim_order[first..first + count]`.
    Leaf {
        /// First entry in [`Bvh::prim_order`].
        first: u32,
        /// Number of primitives (≥ 1).
        count: u32,
    },
    /// Two children, by index into [`Bvh::nodes`].
    Inner {
        /// Left child.
        left: u32,
        /// Right child.
        right: u32,
    },
}

/// One node of the builder's tree.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BvhNode {
    /// Tight box of the node's primitives.
    pub bounds: Aabb,
    /// Leaf or inner.
    pub kind: NodeKind,
}

/// A built tree: the builder's own node array (root at index 0), the primitive order its leaves
/// index, and the scene box every probability is relative to.
#[derive(Clone, Debug)]
pub struct Bvh {
    /// Nodes, root first; children always after their parent.
    pub nodes: Vec<BvhNode>,
    /// Primitive indices in leaf order.
    pub prim_order: Vec<u32>,
    /// Scene box (= root box).
    pub scene: Aabb,
    /// The configuration it was built with.
    pub config: BuildConfig,
    /// Wall-clock build time in milliseconds (the split searches and node output, not validation).
    pub build_ms: f64,
}

/// Builds a tree over primitives given by their boxes and centroids (SPEC §2).
///
/// Errors on an empty input, mismatched lengths, an empty or non-finite box or centroid, or a bad
/// configuration. In debug builds the result is checked with [`Bvh::validate`].
pub fn build(boxes: &[Aabb], centroids: &[Vec3], cfg: &BuildConfig) -> Result<Bvh, BvhError> {
    cfg.check()?;
    if boxes.len() != centroids.len() {
        return Err(BvhError::LengthMismatch {
            boxes: boxes.len(),
            centroids: centroids.len(),
        });
    }
    if boxes.is_empty() {
        return Err(BvhError::Empty);
    }
    if boxes.len() >= crate::constants::LEAF_BIT as usize {
        return Err(BvhError::TooMany(boxes.len()));
    }
    for (i, (b, c)) in boxes.iter().zip(centroids).enumerate() {
        if b.is_empty() || !b.min.is_finite() || !b.max.is_finite() || !c.is_finite() {
            return Err(BvhError::BadPrimitive {
                index: i,
                bounds: format!("{:?}..{:?}", b.min, b.max),
                centroid: format!("{c:?}"),
            });
        }
    }
    let start = Instant::now();
    let scene = boxes.iter().fold(Aabb::EMPTY, |a, b| a.union(*b));
    let metric = Metric::new(cfg.heuristic, &scene);
    let mut base = TopDown {
        boxes,
        centroids,
        cfg,
        metric,
        nodes: Vec::with_capacity(2 * boxes.len() / cfg.max_leaf.max(1) as usize + 1),
    };
    let n = boxes.len();
    let prim_order = match cfg.split {
        SplitSearch::Sweep => {
            let mut s = Sweep::new(boxes, centroids);
            base.node(&mut s, 0..n, scene, 0);
            std::mem::take(&mut s.order[0])
        }
        SplitSearch::Binned { bins } => {
            let mut s = Binned::new(n, bins as usize);
            base.node(&mut s, 0..n, scene, 0);
            s.idx
        }
    };
    let build_ms = start.elapsed().as_secs_f64() * 1e3;
    let bvh = Bvh {
        nodes: base.nodes,
        prim_order,
        scene,
        config: *cfg,
        build_ms,
    };
    #[cfg(debug_assertions)]
    if let Err(e) = bvh.validate(boxes) {
        panic!("BVH builder produced an invalid tree: {e}");
    }
    Ok(bvh)
}

/// [`build`] over triangles: their boxes and centroids.
pub fn build_triangles(tris: &[Triangle], cfg: &BuildConfig) -> Result<Bvh, BvhError> {
    let boxes: Vec<Aabb> = tris.iter().map(Triangle::bounds).collect();
    let centroids: Vec<Vec3> = tris.iter().map(Triangle::centroid).collect();
    build(&boxes, &centroids, cfg)
}

/// A chosen split: the node's primitives in `range` are partitioned so that
/// `range.start..mid` go left.
struct Split {
    /// Split cost (unused for forced splits).
    cost: f64,
    axis: usize,
    /// Search-specific position (sweep: index in the axis order; binned: first right bin).
    pos: usize,
    left: Aabb,
    right: Aabb,
    /// A median split, whose search already partitioned the range.
    is_median: bool,
}

/// What the shared base needs from a split search.
trait SplitSearcher {
    /// Best split of `range` (both sides non-empty), or `None` when no plane separates it.
    fn find(&mut self, base: &TopDown, range: Range<usize>, p_parent: f64) -> Option<Split>;
    /// Reorders `range` so the split's left side comes first; returns the boundary.
    fn apply(&mut self, base: &TopDown, range: Range<usize>, split: &Split) -> usize;
    /// Median split by count on the longest centroid axis (always succeeds for ≥ 2 primitives).
    fn median(&mut self, base: &TopDown, range: Range<usize>) -> Split;
    /// The primitive at position `i`.
    fn prim(&self, i: usize) -> u32;
}

struct TopDown<'a> {
    boxes: &'a [Aabb],
    centroids: &'a [Vec3],
    cfg: &'a BuildConfig,
    metric: Metric,
    nodes: Vec<BvhNode>,
}

fn ceil_log2(n: usize) -> u32 {
    if n <= 1 {
        0
    } else {
        usize::BITS - (n - 1).leading_zeros()
    }
}

impl TopDown<'_> {
    /// Builds the subtree over `range` with box `bounds` at `depth`; returns its node index.
    fn node<S: SplitSearcher>(
        &mut self,
        s: &mut S,
        range: Range<usize>,
        bounds: Aabb,
        depth: u32,
    ) -> u32 {
        let index = self.nodes.len() as u32;
        let n = range.len();
        let leaf = BvhNode {
            bounds,
            kind: NodeKind::Leaf {
                first: range.start as u32,
                count: n as u32,
            },
        };
        self.nodes.push(leaf);
        let max_leaf = self.cfg.max_leaf as usize;
        if n <= self.cfg.min_leaf as usize || n < 2 || depth >= self.cfg.max_depth {
            return index;
        }
        // Median splits from here on still reach leaves of ≤ max_leaf within the depth cap.
        let need = ceil_log2(n.div_ceil(max_leaf));
        let split = if need >= self.cfg.max_depth - depth {
            s.median(self, range.clone())
        } else {
            let p_parent = self.metric.visit_probability(&bounds);
            let leaf_cost = p_parent * n as f64 * self.cfg.ci;
            match s.find(self, range.clone(), p_parent) {
                Some(sp) if sp.cost < leaf_cost => sp,
                // Too big for a leaf and no split pays off: fall back to a median split.
                _ if n > max_leaf => s.median(self, range.clone()),
                _ => return index,
            }
        };
        let mid = s.apply(self, range.clone(), &split);
        debug_assert!(mid > range.start && mid < range.end);
        let left = self.node(s, range.start..mid, split.left, depth + 1);
        let right = self.node(s, mid..range.end, split.right, depth + 1);
        self.nodes[index as usize].kind = NodeKind::Inner { left, right };
        index
    }

    fn union_of(&self, s: &impl SplitSearcher, range: Range<usize>) -> Aabb {
        range.fold(Aabb::EMPTY, |a, i| a.union(self.boxes[s.prim(i) as usize]))
    }

    fn centroid_bounds(&self, s: &impl SplitSearcher, range: Range<usize>) -> Aabb {
        range.fold(Aabb::EMPTY, |a, i| {
            a.grow(self.centroids[s.prim(i) as usize])
        })
    }

    #[inline]
    fn split_cost(&self, p_parent: f64, p_l: f64, n_l: usize, p_r: f64, n_r: usize) -> f64 {
        p_parent * self.cfg.ct + self.cfg.ci * (p_l * n_l as f64 + p_r * n_r as f64)
    }
}

/// Full sweep: the primitives sorted by centroid once per axis (ties by index), kept sorted in every
/// node's range by a stable partition of the two axes not split on.
struct Sweep {
    order: [Vec<u32>; 3],
    /// `right_p[i]`: visit probability of the box of `order[axis][i..end]`.
    right_p: Vec<f64>,
    right_box: Vec<Aabb>,
    goes_left: Vec<bool>,
    tmp: Vec<u32>,
}

impl Sweep {
    fn new(_boxes: &[Aabb], centroids: &[Vec3]) -> Self {
        let n = centroids.len();
        let order = [0, 1, 2].map(|ax| {
            let mut o: Vec<u32> = (0..n as u32).collect();
            o.sort_unstable_by(|&a, &b| {
                centroids[a as usize][ax]
                    .total_cmp(&centroids[b as usize][ax])
                    .then(a.cmp(&b))
            });
            o
        });
        Self {
            order,
            right_p: vec![0.0; n],
            right_box: vec![Aabb::EMPTY; n],
            goes_left: vec![false; n],
            tmp: Vec::with_capacity(n),
        }
    }
}

impl SplitSearcher for Sweep {
    fn find(&mut self, base: &TopDown, range: Range<usize>, p_parent: f64) -> Option<Split> {
        let n = range.len();
        let mut best: Option<Split> = None;
        let mut best_cost = f64::INFINITY;
        for ax in 0..3 {
            let ord = &self.order[ax][range.clone()];
            let mut acc = Aabb::EMPTY;
            for i in (1..n).rev() {
                acc = acc.union(base.boxes[ord[i] as usize]);
                self.right_box[i] = acc;
                self.right_p[i] = base.metric.visit_probability(&acc);
            }
            let mut left = Aabb::EMPTY;
            let mut best_i = 0;
            for i in 1..n {
                left = left.union(base.boxes[ord[i - 1] as usize]);
                let p_l = base.metric.visit_probability(&left);
                let c = base.split_cost(p_parent, p_l, i, self.right_p[i], n - i);
                if c < best_cost {
                    best_cost = c;
                    best_i = i;
                }
            }
            if best_i > 0 {
                let left = ord[..best_i]
                    .iter()
                    .fold(Aabb::EMPTY, |a, &p| a.union(base.boxes[p as usize]));
                best = Some(Split {
                    cost: best_cost,
                    axis: ax,
                    pos: best_i,
                    left,
                    right: self.right_box[best_i],
                    is_median: false,
                });
            }
        }
        best
    }

    fn apply(&mut self, _base: &TopDown, range: Range<usize>, split: &Split) -> usize {
        let mid = range.start + split.pos;
        for &p in &self.order[split.axis][range.start..mid] {
            self.goes_left[p as usize] = true;
        }
        for &p in &self.order[split.axis][mid..range.end] {
            self.goes_left[p as usize] = false;
        }
        for ax in 0..3 {
            if ax == split.axis {
                continue;
            }
            let seg = &mut self.order[ax][range.clone()];
            self.tmp.clear();
            let mut w = 0;
            for k in 0..seg.len() {
                let p = seg[k];
                if self.goes_left[p as usize] {
                    seg[w] = p;
                    w += 1;
                } else {
                    self.tmp.push(p);
                }
            }
            seg[w..].copy_from_slice(&self.tmp);
        }
        mid
    }

    fn median(&mut self, base: &TopDown, range: Range<usize>) -> Split {
        let axis = base.centroid_bounds(self, range.clone()).longest_axis();
        let pos = range.len() / 2;
        let mid = range.start + pos;
        let ord = &self.order[axis];
        let left =
            (range.start..mid).fold(Aabb::EMPTY, |a, i| a.union(base.boxes[ord[i] as usize]));
        let right = (mid..range.end).fold(Aabb::EMPTY, |a, i| a.union(base.boxes[ord[i] as usize]));
        Split {
            cost: f64::INFINITY,
            axis,
            pos,
            left,
            right,
            is_median: true,
        }
    }

    fn prim(&self, i: usize) -> u32 {
        self.order[0][i]
    }
}

/// One bin: primitive boxes, centroid bounds and count.
#[derive(Clone, Copy)]
struct Bin {
    bounds: Aabb,
    count: u32,
}

impl Bin {
    const EMPTY: Bin = Bin {
        bounds: Aabb::EMPTY,
        count: 0,
    };
}

/// Binned search: equal-width centroid bins per axis, in-place partition of one index array.
struct Binned {
    idx: Vec<u32>,
    bins: usize,
    bin: [Vec<Bin>; 3],
    right_p: Vec<f64>,
    right_box: Vec<Aabb>,
    /// Centroid bounds of the range `find` last looked at (for `apply`).
    cb_min: Vec3,
    cb_scale: Vec3,
}

impl Binned {
    fn new(n: usize, bins: usize) -> Self {
        Self {
            idx: (0..n as u32).collect(),
            bins,
            bin: [0, 1, 2].map(|_| vec![Bin::EMPTY; bins]),
            right_p: vec![0.0; bins],
            right_box: vec![Aabb::EMPTY; bins],
            cb_min: Vec3::ZERO,
            cb_scale: Vec3::ZERO,
        }
    }

    #[inline]
    fn bin_of(&self, c: f32, ax: usize) -> usize {
        let b = ((c - self.cb_min[ax]) * self.cb_scale[ax]) as usize;
        b.min(self.bins - 1)
    }
}

impl SplitSearcher for Binned {
    fn find(&mut self, base: &TopDown, range: Range<usize>, p_parent: f64) -> Option<Split> {
        let cb = base.centroid_bounds(self, range.clone());
        let ext = cb.extent();
        let k = self.bins as f32;
        self.cb_min = cb.min;
        self.cb_scale = Vec3::select(ext.cmpgt(Vec3::ZERO), Vec3::splat(k) / ext, Vec3::ZERO);
        // Guard against rounding putting the maximum centroid at bin `bins`: bin_of clamps.
        for ax in 0..3 {
            self.bin[ax].fill(Bin::EMPTY);
        }
        for &p in &self.idx[range.clone()] {
            let c = base.centroids[p as usize];
            let b = base.boxes[p as usize];
            for ax in 0..3 {
                let i = self.bin_of(c[ax], ax);
                let bin = &mut self.bin[ax][i];
                bin.bounds = bin.bounds.union(b);
                bin.count += 1;
            }
        }
        let n = range.len();
        let mut best: Option<Split> = None;
        let mut best_cost = f64::INFINITY;
        for ax in 0..3 {
            if ext[ax] <= 0.0 {
                continue;
            }
            let bins = &self.bin[ax];
            let mut acc = Aabb::EMPTY;
            for i in (1..self.bins).rev() {
                acc = acc.union(bins[i].bounds);
                self.right_box[i] = acc;
                self.right_p[i] = base.metric.visit_probability(&acc);
            }
            let mut left = Aabb::EMPTY;
            let mut n_l = 0usize;
            for i in 1..self.bins {
                left = left.union(bins[i - 1].bounds);
                n_l += bins[i - 1].count as usize;
                if n_l == 0 || n_l == n {
                    continue;
                }
                let p_l = base.metric.visit_probability(&left);
                let c = base.split_cost(p_parent, p_l, n_l, self.right_p[i], n - n_l);
                if c < best_cost {
                    best_cost = c;
                    best = Some(Split {
                        cost: c,
                        axis: ax,
                        pos: i,
                        left,
                        right: self.right_box[i],
                        is_median: false,
                    });
                }
            }
        }
        best
    }

    fn apply(&mut self, base: &TopDown, range: Range<usize>, split: &Split) -> usize {
        if split.is_median {
            return range.start + split.pos;
        }
        let (mut i, mut j) = (range.start, range.end);
        while i < j {
            let p = self.idx[i];
            if self.bin_of(base.centroids[p as usize][split.axis], split.axis) < split.pos {
                i += 1;
            } else {
                j -= 1;
                self.idx.swap(i, j);
            }
        }
        i
    }

    fn median(&mut self, base: &TopDown, range: Range<usize>) -> Split {
        let axis = base.centroid_bounds(self, range.clone()).longest_axis();
        let pos = range.len() / 2;
        let c = base.centroids;
        self.idx[range.clone()].select_nth_unstable_by(pos, |&a, &b| {
            c[a as usize][axis]
                .total_cmp(&c[b as usize][axis])
                .then(a.cmp(&b))
        });
        let mid = range.start + pos;
        Split {
            cost: f64::INFINITY,
            axis,
            pos,
            left: base.union_of(self, range.start..mid),
            right: base.union_of(self, mid..range.end),
            is_median: true,
        }
    }

    fn prim(&self, i: usize) -> u32 {
        self.idx[i]
    }
}
