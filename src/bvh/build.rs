//! The top-down builder: one shared base ([`build`]) that decides leaf or split, enforces the depth
//! cap and records nodes, over two split searches — a full sweep ([`Sweep`]) and a binned search
//! ([`Binned`]) — that price every candidate with the same [`Metric`].
//!
//! Split cost `C = p_P·C_T + p_L·N_L·C_I + p_R·N_R·C_I`, leaf cost `p_P·N_P·C_I` (SPEC §2), every p
//! relative to the scene box.

use std::ops::Range;
use std::time::Instant;

use glam::{Vec3, Vec3A};

use super::metric::{Metric, SirohBox};
use super::{BuildConfig, BvhError, Heuristic, SplitSearch};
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
    let prims: Vec<Prim> = boxes
        .iter()
        .zip(centroids)
        .map(|(b, &c)| Prim {
            b: Bx::from(b),
            c: c.into(),
        })
        .collect();
    let mut base = TopDown {
        prims: &prims,
        cfg,
        metric,
        nodes: Vec::with_capacity(2 * boxes.len() / cfg.max_leaf.max(1) as usize + 1),
    };
    let prim_order = match cfg.heuristic {
        // A scene of zero area gives every box p = 1 under SAH, which the general pricer does.
        Heuristic::Sah => match metric.sah_inv_area() {
            Some(inv_area) => search(&mut base, SahPricer { metric, inv_area }, &scene),
            None => search(&mut base, AnyPricer(metric), &scene),
        },
        Heuristic::Siroh => search(&mut base, SirohPricer(metric), &scene),
        Heuristic::Exact => search(&mut base, AnyPricer(metric), &scene),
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

/// The split search of `base.cfg` with pricer `pr`, from the root; returns the primitive order.
fn search<P: Pricer>(base: &mut TopDown, pr: P, scene: &Aabb) -> Vec<u32> {
    let n = base.prims.len();
    match base.cfg.split {
        SplitSearch::Sweep => {
            let mut s = Sweep::new(pr, base.prims);
            base.node(&mut s, 0..n, Bx::from(scene), Bx::EMPTY, 0);
            std::mem::take(&mut s.order[0])
        }
        SplitSearch::Binned { bins } => {
            let mut s = Binned::new(pr, n, bins as usize);
            let cb = base.prims.iter().fold(Bx::EMPTY, |b, p| b.grow(p.c));
            base.node(&mut s, 0..n, Bx::from(scene), cb, 0);
            s.idx
        }
    }
}

/// How a split search prices boxes: primitives or bins are prepared once ([`Pricer::prep`]),
/// prefixes and suffixes of them combined ([`Pricer::join`]) and priced ([`Pricer::p`]) — for SIROH
/// the slab divisions then happen once per primitive or bin, not twice per candidate plane. Every
/// pricer gives the same value as [`Metric::visit_probability`] on the combined box.
trait Pricer {
    /// A prepared box.
    type Acc: Copy;
    /// The identity of `join` (never priced).
    const EMPTY: Self::Acc;
    fn prep(&self, b: &Bx) -> Self::Acc;
    /// The non-empty bins (`bins[i]` holding `cnt[i]` primitives) prepared, in order, into
    /// `acc`, with their counts in `n` and their bin indices in `at`; returns how many there are.
    /// Every slice is at least as long as `bins`.
    #[inline(always)]
    fn prep_nonempty(
        &self,
        bins: &[Bx],
        cnt: &[BinCount],
        acc: &mut [Self::Acc],
        n: &mut [u32],
        at: &mut [u8],
    ) -> usize {
        // Branch-free (whether a bin is empty is unpredictable): every bin's count and index is
        // written at the next free place, which only a non-empty one advances; then the
        // non-empty ones are prepared.
        let (n, at) = (&mut n[..bins.len()], &mut at[..bins.len()]);
        let mut k = 0;
        for (i, &BinCount(c)) in cnt.iter().enumerate() {
            // `k ≤ i < bins.len()`, the length of both (checked once above).
            n[k] = c;
            at[k] = i as u8;
            k += usize::from(c > 0);
        }
        for (a, &i) in acc.iter_mut().zip(&at[..k]) {
            *a = self.prep(&bins[usize::from(i)]);
        }
        k
    }
    fn join(a: Self::Acc, b: Self::Acc) -> Self::Acc;
    fn p(&self, a: &Self::Acc) -> f64;
    /// The side terms `p(a)·n_a` and `p(b)·n_b` of split costs (see [`Pricer::plane_cost`]).
    /// Counts are `u32` (the builder takes fewer than `LEAF_BIT` primitives): converting those to
    /// f64 is one instruction.
    #[inline(always)]
    fn side_costs(&self, a: &Self::Acc, b: &Self::Acc, n_a: u32, n_b: u32) -> (f64, f64) {
        (self.p(a) * f64::from(n_a), self.p(b) * f64::from(n_b))
    }
    /// [`Pricer::side_costs`] of one side.
    #[inline(always)]
    fn side_cost(&self, a: &Self::Acc, n_a: u32) -> f64 {
        self.p(a) * f64::from(n_a)
    }
    /// Split cost `base + ci·(p(l)·n_l + p(r)·n_r)` of a plane with prepared sides `l` and `r`;
    /// `base` is `p_parent·C_T`: the split cost of SPEC §2. [`best_plane`] computes the same
    /// value from the two side terms.
    #[inline(always)]
    fn plane_cost(
        &self,
        l: &Self::Acc,
        r: &Self::Acc,
        n_l: u32,
        n_r: u32,
        base: f64,
        ci: f64,
    ) -> f64 {
        let (a, b) = self.side_costs(l, r, n_l, n_r);
        base + ci * (a + b)
    }
}

/// The best plane through `k` prepared items in order (`item(i)` with `count(i)` primitives; plane
/// `j` has items `..=j` on its left and `j + 1..` on its right): `(cost, j)` of the first plane
/// whose cost is below `bound`, or `None`. Two passes: from the right, the right side's term
/// `p(R)·n_R` of every plane into `right` (one f64 per plane, not a prepared box); from the left,
/// each plane's cost `base + ci·(p(L)·n_L + right[j])` — the value [`Pricer::plane_cost`] gives,
/// bit for bit. Consecutive planes' sides are priced in pairs ([`Pricer::side_costs`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn best_plane<P: Pricer>(
    pr: &P,
    k: usize,
    item: impl Fn(usize) -> P::Acc,
    count: impl Fn(usize) -> u32,
    right: &mut [f64],
    base: f64,
    ci: f64,
    bound: f64,
) -> Option<(f64, usize)> {
    if k < 2 {
        return None;
    }
    let planes = k - 1;
    let right = &mut right[..planes];
    // From the right: plane j's right side is items j + 1.. .
    let (mut acc, mut n_r) = (P::EMPTY, 0u32);
    let mut j = planes;
    while j >= 2 {
        let a1 = P::join(acc, item(j));
        let n1 = n_r + count(j);
        let a2 = P::join(a1, item(j - 1));
        let n2 = n1 + count(j - 1);
        (right[j - 1], right[j - 2]) = pr.side_costs(&a1, &a2, n1, n2);
        (acc, n_r) = (a2, n2);
        j -= 2;
    }
    if j == 1 {
        right[0] = pr.side_cost(&P::join(acc, item(1)), n_r + count(1));
    }
    // From the left, pricing each plane (the first of equals wins).
    let (mut acc, mut n_l) = (P::EMPTY, 0u32);
    let (mut best, mut best_j) = (bound, usize::MAX);
    let mut j = 0;
    while j + 2 <= planes {
        let a1 = P::join(acc, item(j));
        let n1 = n_l + count(j);
        let a2 = P::join(a1, item(j + 1));
        let n2 = n1 + count(j + 1);
        let (l1, l2) = pr.side_costs(&a1, &a2, n1, n2);
        let c1 = base + ci * (l1 + right[j]);
        let c2 = base + ci * (l2 + right[j + 1]);
        if c1 < best {
            (best, best_j) = (c1, j);
        }
        if c2 < best {
            (best, best_j) = (c2, j + 1);
        }
        (acc, n_l) = (a2, n2);
        j += 2;
    }
    if j < planes {
        let a1 = P::join(acc, item(j));
        let c1 = base + ci * (pr.side_cost(&a1, n_l + count(j)) + right[j]);
        if c1 < best {
            (best, best_j) = (c1, j);
        }
    }
    (best_j != usize::MAX).then_some((best, best_j))
}

/// [`Pricer::side_costs`] under SAH with SSE2 (in the x86-64 baseline): both sides priced at once
/// in the two f64 lanes, every operation the one [`Metric::sah_p`] and the default
/// [`Pricer::side_costs`] do, in their order, so the terms are the same bit for bit. `inv_area` is
/// 1 / A(S) > 0.
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
#[inline(always)]
fn sah_side_costs_sse2(a: &Bx, b: &Bx, n_a: u32, n_b: u32, inv_area: f64) -> (f64, f64) {
    use std::arch::x86_64::*;
    // SAFETY: the intrinsics need SSE2, which this function is compiled for (its `cfg`); they
    // only compute on values, none touches memory.
    unsafe {
        // Edge lengths in f64: [x, y] and [z, -] of a box.
        let ext = |bx: &Bx| {
            let (lo, hi): (__m128, __m128) = (bx.min.into(), bx.max.into());
            (
                _mm_sub_pd(_mm_cvtps_pd(hi), _mm_cvtps_pd(lo)),
                _mm_sub_pd(
                    _mm_cvtps_pd(_mm_movehl_ps(hi, hi)),
                    _mm_cvtps_pd(_mm_movehl_ps(lo, lo)),
                ),
            )
        };
        let ((lxy, lz), (rxy, rz)) = (ext(a), ext(b));
        // Lanes: [a, b].
        let x = _mm_unpacklo_pd(lxy, rxy);
        let y = _mm_unpackhi_pd(lxy, rxy);
        let z = _mm_unpacklo_pd(lz, rz);
        let s = _mm_add_pd(
            _mm_add_pd(_mm_mul_pd(x, y), _mm_mul_pd(y, z)),
            _mm_mul_pd(z, x),
        );
        // `min(p, 1)` gives 1 for a NaN p, as `f64::min` does.
        let p = _mm_min_pd(
            _mm_mul_pd(_mm_mul_pd(_mm_set1_pd(2.0), s), _mm_set1_pd(inv_area)),
            _mm_set1_pd(1.0),
        );
        let t = _mm_mul_pd(p, _mm_set_pd(f64::from(n_b), f64::from(n_a)));
        (_mm_cvtsd_f64(t), _mm_cvtsd_f64(_mm_unpackhi_pd(t, t)))
    }
}

/// SAH on a scene of positive area: boxes as they are.
struct SahPricer {
    metric: Metric,
    /// 1 / A(S) > 0 (read by the SSE2 plane cost; the scalar one goes through `metric`).
    #[cfg_attr(
        not(all(target_arch = "x86_64", target_feature = "sse2")),
        allow(dead_code)
    )]
    inv_area: f64,
}

impl Pricer for SahPricer {
    type Acc = Bx;
    const EMPTY: Bx = Bx::EMPTY;
    #[inline(always)]
    fn prep(&self, b: &Bx) -> Bx {
        *b
    }
    /// Branch-free (whether a bin is empty is unpredictable): every bin is written at the next
    /// free place, which only a non-empty one advances.
    #[inline(always)]
    fn prep_nonempty(
        &self,
        bins: &[Bx],
        cnt: &[BinCount],
        acc: &mut [Bx],
        n: &mut [u32],
        at: &mut [u8],
    ) -> usize {
        let (acc, n, at) = (
            &mut acc[..bins.len()],
            &mut n[..bins.len()],
            &mut at[..bins.len()],
        );
        let mut k = 0;
        for (i, (b, &BinCount(c))) in bins.iter().zip(cnt).enumerate() {
            // `k ≤ i < bins.len()`, the length of all three (checked once above).
            acc[k] = *b;
            n[k] = c;
            at[k] = i as u8;
            k += usize::from(c > 0);
        }
        k
    }
    #[inline(always)]
    fn join(a: Bx, b: Bx) -> Bx {
        a.union(b)
    }
    #[inline(always)]
    fn p(&self, a: &Bx) -> f64 {
        self.metric.sah_p(a.min, a.max)
    }
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    #[inline(always)]
    fn side_costs(&self, a: &Bx, b: &Bx, n_a: u32, n_b: u32) -> (f64, f64) {
        sah_side_costs_sse2(a, b, n_a, n_b, self.inv_area)
    }
}

/// SIROH: [`SirohBox`]es, whose union needs no division.
struct SirohPricer(Metric);

impl Pricer for SirohPricer {
    type Acc = SirohBox;
    const EMPTY: SirohBox = SirohBox::EMPTY;
    #[inline(always)]
    fn prep(&self, b: &Bx) -> SirohBox {
        self.0.siroh_prepare(b.min, b.max)
    }
    #[inline(always)]
    fn join(a: SirohBox, b: SirohBox) -> SirohBox {
        a.union(b)
    }
    #[inline(always)]
    fn p(&self, a: &SirohBox) -> f64 {
        self.0.siroh_p(a)
    }
    #[inline(always)]
    fn side_costs(&self, a: &SirohBox, b: &SirohBox, n_a: u32, n_b: u32) -> (f64, f64) {
        let (pa, pb) = self.0.siroh_p2(a, b);
        (pa * f64::from(n_a), pb * f64::from(n_b))
    }
}

/// Any metric (the exact one): boxes, priced by [`Metric::visit_probability`].
struct AnyPricer(Metric);

impl Pricer for AnyPricer {
    type Acc = Bx;
    const EMPTY: Bx = Bx::EMPTY;
    #[inline(always)]
    fn prep(&self, b: &Bx) -> Bx {
        *b
    }
    #[inline(always)]
    fn join(a: Bx, b: Bx) -> Bx {
        a.union(b)
    }
    #[inline(always)]
    fn p(&self, a: &Bx) -> f64 {
        self.0.visit_probability(&a.aabb())
    }
}

/// [`build`] over triangles: their boxes and centroids.
pub fn build_triangles(tris: &[Triangle], cfg: &BuildConfig) -> Result<Bvh, BvhError> {
    let boxes: Vec<Aabb> = tris.iter().map(Triangle::bounds).collect();
    let centroids: Vec<Vec3> = tris.iter().map(Triangle::centroid).collect();
    build(&boxes, &centroids, cfg)
}

/// One primitive as the builder sees it: box and centroid, side by side.
#[derive(Clone, Copy, Debug)]
struct Prim {
    b: Bx,
    c: Vec3A,
}

/// The builder's internal box: SIMD-friendly corners (glam's 16-byte `Vec3A`).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Bx {
    min: Vec3A,
    max: Vec3A,
}

impl Bx {
    const EMPTY: Bx = Bx {
        min: Vec3A::splat(f32::INFINITY),
        max: Vec3A::splat(f32::NEG_INFINITY),
    };

    #[inline(always)]
    fn union(self, o: Bx) -> Bx {
        Bx {
            min: self.min.min(o.min),
            max: self.max.max(o.max),
        }
    }

    #[inline(always)]
    fn grow(self, p: Vec3A) -> Bx {
        Bx {
            min: self.min.min(p),
            max: self.max.max(p),
        }
    }

    #[inline(always)]
    fn aabb(&self) -> Aabb {
        Aabb::new(Vec3::from(self.min), Vec3::from(self.max))
    }

    fn longest_axis(&self) -> usize {
        self.aabb().longest_axis()
    }
}

impl From<&Aabb> for Bx {
    fn from(b: &Aabb) -> Self {
        Bx {
            min: b.min.into(),
            max: b.max.into(),
        }
    }
}

/// A chosen split: the node's primitives in `range` are partitioned so that
/// `range.start..mid` go left.
struct Split {
    /// Split cost (unused for forced splits).
    cost: f64,
    axis: usize,
    /// Search-specific position (sweep: index in the axis order; binned: first right bin).
    pos: usize,
    left: Bx,
    right: Bx,
    /// Centroid bounds of each side (binned search only, filled in by its `apply` or `median`; the
    /// sweep reads them off its orders).
    left_cb: Bx,
    right_cb: Bx,
    /// A median split, whose search already partitioned the range.
    is_median: bool,
}

/// What the shared base needs from a split search.
trait SplitSearcher {
    /// Best split of `range` (both sides non-empty; centroid bounds `cb` where the search keeps
    /// them), or `None` when no plane separates it.
    fn find(&mut self, base: &TopDown, range: Range<usize>, cb: Bx, p_parent: f64)
        -> Option<Split>;
    /// Reorders `range` so the split's left side comes first (completing `split` where the search
    /// does that while partitioning); returns the boundary.
    fn apply(&mut self, base: &TopDown, range: Range<usize>, split: &mut Split) -> usize;
    /// Median split by count on the longest centroid axis (always succeeds for ≥ 2 primitives).
    fn median(&mut self, base: &TopDown, range: Range<usize>) -> Split;
    /// The primitive at position `i`.
    fn prim(&self, i: usize) -> u32;
}

struct TopDown<'a> {
    prims: &'a [Prim],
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
    /// Builds the subtree over `range` with box `bounds` (centroid bounds `cb`) at `depth`;
    /// returns its node index.
    fn node<S: SplitSearcher>(
        &mut self,
        s: &mut S,
        range: Range<usize>,
        bounds: Bx,
        cb: Bx,
        depth: u32,
    ) -> u32 {
        let index = self.nodes.len() as u32;
        let n = range.len();
        self.nodes.push(BvhNode {
            bounds: bounds.aabb(),
            kind: NodeKind::Leaf {
                first: range.start as u32,
                count: n as u32,
            },
        });
        let max_leaf = self.cfg.max_leaf as usize;
        if n <= self.cfg.min_leaf as usize || n < 2 || depth >= self.cfg.max_depth {
            return index;
        }
        // Median splits from here on still reach leaves of ≤ max_leaf within the depth cap.
        let need = ceil_log2(n.div_ceil(max_leaf));
        let split = if need >= self.cfg.max_depth - depth {
            s.median(self, range.clone())
        } else {
            let p_parent = self.p(&bounds);
            let leaf_cost = p_parent * n as f64 * self.cfg.ci;
            match s.find(self, range.clone(), cb, p_parent) {
                Some(sp) if sp.cost < leaf_cost => sp,
                // Too big for a leaf and no split pays off: fall back to a median split.
                _ if n > max_leaf => s.median(self, range.clone()),
                _ => return index,
            }
        };
        let mut split = split;
        let mid = s.apply(self, range.clone(), &mut split);
        debug_assert!(mid > range.start && mid < range.end);
        let left = self.node(s, range.start..mid, split.left, split.left_cb, depth + 1);
        let right = self.node(s, mid..range.end, split.right, split.right_cb, depth + 1);
        self.nodes[index as usize].kind = NodeKind::Inner { left, right };
        index
    }

    #[inline(always)]
    fn p(&self, b: &Bx) -> f64 {
        self.metric.visit_probability(&b.aabb())
    }

    fn union_of(&self, s: &impl SplitSearcher, range: Range<usize>) -> Bx {
        range.fold(Bx::EMPTY, |a, i| a.union(self.prims[s.prim(i) as usize].b))
    }

    fn centroid_bounds(&self, s: &impl SplitSearcher, range: Range<usize>) -> Bx {
        range.fold(Bx::EMPTY, |a, i| a.grow(self.prims[s.prim(i) as usize].c))
    }
}

/// Full sweep: the primitives sorted by centroid once per axis (ties by index), kept sorted in every
/// node's range by a stable partition of the two axes not split on. Every primitive is prepared for
/// the pricer once per build.
struct Sweep<P: Pricer> {
    pricer: P,
    order: [Vec<u32>; 3],
    /// Prepared primitive boxes.
    prep: Vec<P::Acc>,
    /// Per plane, the right side's term of its cost (see [`best_plane`]).
    right: Vec<f64>,
    goes_left: Vec<bool>,
    tmp: Vec<u32>,
}

impl<P: Pricer> Sweep<P> {
    fn new(pricer: P, prims: &[Prim]) -> Self {
        let n = prims.len();
        // Sorted by centroid (`f32::total_cmp`), ties by index: as one u64 key per primitive,
        // the centroid's bits mapped to an unsigned integer of the same order above the index,
        // so the sort compares plain integers.
        let mut keys: Vec<u64> = Vec::with_capacity(n);
        let order = [0, 1, 2].map(|ax| {
            keys.clear();
            keys.extend(
                prims
                    .iter()
                    .enumerate()
                    .map(|(i, p)| (u64::from(total_order_key(p.c[ax])) << 32) | i as u64),
            );
            keys.sort_unstable();
            keys.iter().map(|&k| k as u32).collect::<Vec<u32>>()
        });
        let prep = prims.iter().map(|p| pricer.prep(&p.b)).collect();
        Self {
            pricer,
            order,
            prep,
            right: vec![0.0; n],
            goes_left: vec![false; n],
            tmp: Vec::with_capacity(n),
        }
    }
}

impl<P: Pricer> SplitSearcher for Sweep<P> {
    fn find(
        &mut self,
        base: &TopDown,
        range: Range<usize>,
        _cb: Bx,
        p_parent: f64,
    ) -> Option<Split> {
        let n = range.len();
        let mut best: Option<(usize, usize)> = None;
        let mut best_cost = f64::INFINITY;
        let (base_cost, ci) = (p_parent * base.cfg.ct, base.cfg.ci);
        for ax in 0..3 {
            let ord = &self.order[ax][range.clone()];
            let prep = &self.prep;
            // Plane j of `best_plane` has primitives `..=j` on its left: position j + 1 here.
            if let Some((c, j)) = best_plane(
                &self.pricer,
                n,
                |i| prep[ord[i] as usize],
                |_| 1,
                &mut self.right,
                base_cost,
                ci,
                best_cost,
            ) {
                best_cost = c;
                best = Some((ax, j + 1));
            }
        }
        let (axis, pos) = best?;
        let ord = &self.order[axis][range];
        let union = |s: &[u32]| {
            s.iter()
                .fold(Bx::EMPTY, |a, &p| a.union(base.prims[p as usize].b))
        };
        Some(Split {
            cost: best_cost,
            axis,
            pos,
            left: union(&ord[..pos]),
            right: union(&ord[pos..]),
            left_cb: Bx::EMPTY,
            right_cb: Bx::EMPTY,
            is_median: false,
        })
    }

    fn apply(&mut self, _base: &TopDown, range: Range<usize>, split: &mut Split) -> usize {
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
        // The orders are sorted, so the centroid bounds are their end points.
        let c = |ax: usize, i: usize| base.prims[self.order[ax][i] as usize].c[ax];
        let last = range.end - 1;
        let ext = Vec3::new(
            c(0, last) - c(0, range.start),
            c(1, last) - c(1, range.start),
            c(2, last) - c(2, range.start),
        );
        let axis = Aabb::new(Vec3::ZERO, ext).longest_axis();
        let pos = range.len() / 2;
        let mid = range.start + pos;
        let ord = &self.order[axis];
        let left =
            (range.start..mid).fold(Bx::EMPTY, |a, i| a.union(base.prims[ord[i] as usize].b));
        let right = (mid..range.end).fold(Bx::EMPTY, |a, i| a.union(base.prims[ord[i] as usize].b));
        Split {
            cost: f64::INFINITY,
            axis,
            pos,
            left,
            right,
            left_cb: Bx::EMPTY,
            right_cb: Bx::EMPTY,
            is_median: true,
        }
    }

    fn prim(&self, i: usize) -> u32 {
        self.order[0][i]
    }
}

/// `x` as an unsigned integer whose order is [`f32::total_cmp`]'s: negative values (sign bit set)
/// have all bits flipped, the others only the sign bit.
#[inline(always)]
fn total_order_key(x: f32) -> u32 {
    let b = x.to_bits();
    if b >> 31 == 1 {
        !b
    } else {
        b | 0x8000_0000
    }
}

/// Fewest bins a node uses (see [`Binned`]).
const MIN_BINS: usize = 4;

/// Most bins a node can use: the largest count [`BuildConfig::check`] accepts. The bin arrays have
/// this fixed size, so a bin index that is a `u8` needs no bounds check.
const MAX_BINS: usize = 256;

/// A bin's primitive count, padded to the size of a bin's box, so that the bin index scaled once
/// addresses both.
#[derive(Clone, Copy)]
#[repr(C, align(32))]
struct BinCount(u32);
const _: () = assert!(std::mem::size_of::<BinCount>() == std::mem::size_of::<Bx>());

/// Byte offsets of the bins of the three lanes of `f` in an array of 32-byte elements: the bin
/// index (truncated, then masked below [`MAX_BINS`]) times 32, computed for all
/// three lanes at once.
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
#[inline(always)]
fn bin_offsets(f: Vec3A) -> [usize; 3] {
    use std::arch::x86_64::*;
    const _: () = assert!(MAX_BINS == 256 && std::mem::size_of::<Bx>() == 32);
    // SAFETY: the intrinsics need SSE2, which this function is compiled for (its `cfg`); they
    // only compute on registers.
    let o = unsafe {
        let v = _mm_slli_epi32::<5>(_mm_and_si128(
            _mm_cvttps_epi32(f.into()),
            _mm_set1_epi32(0xff),
        ));
        [
            _mm_cvtsi128_si32(v),
            _mm_cvtsi128_si32(_mm_srli_si128::<4>(v)),
            _mm_cvtsi128_si32(_mm_srli_si128::<8>(v)),
        ]
    };
    // Each is in 0..=255 · 32 (the mask), so non-negative.
    o.map(|o| o as u32 as usize)
}

/// Bin indices of the three lanes of `f` (each in `0..=MAX_BINS - 1`, fractions truncated):
/// [`bin_offsets`] without SSE2.
#[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
#[inline(always)]
fn bin_index(f: Vec3A) -> [usize; 3] {
    [f.x as u8 as usize, f.y as u8 as usize, f.z as u8 as usize]
}

/// Binned search: equal-width centroid bins per axis, in-place partition of one index array. A node
/// of `n` primitives uses `min(bins, max(MIN_BINS, n))` bins: more planes than primitives buy
/// little, and the saved metric evaluations dominate small nodes. One pass over the node's
/// primitives bins all three axes. Each non-empty bin is prepared for the pricer once; a plane right
/// of an empty bin repeats the plane before it and is skipped. The partition collects the
/// children's centroid bounds.
struct Binned<P: Pricer> {
    pricer: P,
    idx: Vec<u32>,
    /// Configured bin count (the most any node uses).
    bins: usize,
    /// Bins used for the node `find` last looked at (for `apply`).
    cur_bins: usize,
    /// Per axis and bin: the box of the primitives binned there, and their number.
    bin_box: Box<[[Bx; MAX_BINS]; 3]>,
    bin_cnt: Box<[[BinCount; MAX_BINS]; 3]>,
    /// Scratch for one axis: the non-empty bins prepared, their counts and bin indices, and per
    /// plane the right side's cost term (see [`best_plane`]).
    prep: Vec<P::Acc>,
    prep_n: Vec<u32>,
    prep_at: Vec<u8>,
    right: Vec<f64>,
    /// Binning transform of the node `find` last looked at (for `apply`).
    cb_min: Vec3A,
    cb_scale: Vec3A,
}

impl<P: Pricer> Binned<P> {
    fn new(pricer: P, n: usize, bins: usize) -> Self {
        debug_assert!((2..=MAX_BINS).contains(&bins));
        Self {
            pricer,
            idx: (0..n as u32).collect(),
            bins,
            cur_bins: bins,
            bin_box: Box::new([[Bx::EMPTY; MAX_BINS]; 3]),
            bin_cnt: Box::new([[BinCount(0); MAX_BINS]; 3]),
            prep: vec![P::EMPTY; bins],
            prep_n: vec![0; bins],
            prep_at: vec![0; bins],
            right: vec![0.0; bins],
            cb_min: Vec3A::ZERO,
            cb_scale: Vec3A::ZERO,
        }
    }
}

impl<P: Pricer> Binned<P> {
    /// [`SplitSearcher::find`] for a node of two primitives at `first`, `first + 1` with centroid
    /// extent `ext` (the binning transform already set): the same split the binned search picks,
    /// without binning. On every axis of positive extent the two centroids fall in the first and
    /// the last bin, so all separating planes give the same two sides at the same cost, and the
    /// search keeps the first: the first plane of the first such axis.
    fn find_pair(&self, base: &TopDown, first: usize, ext: Vec3A, p_parent: f64) -> Option<Split> {
        let axis = (0..3).find(|&ax| ext[ax] > 0.0)?;
        let (a, b) = (
            &base.prims[self.idx[first] as usize],
            &base.prims[self.idx[first + 1] as usize],
        );
        let (l, r) = if a.c[axis] < b.c[axis] {
            (a, b)
        } else {
            (b, a)
        };
        let pr = &self.pricer;
        let base_cost = p_parent * base.cfg.ct;
        let cost = pr.plane_cost(&pr.prep(&l.b), &pr.prep(&r.b), 1, 1, base_cost, base.cfg.ci);
        Some(Split {
            cost,
            axis,
            pos: 1,
            left: l.b,
            right: r.b,
            left_cb: Bx::EMPTY,
            right_cb: Bx::EMPTY,
            is_median: false,
        })
    }
}

impl<P: Pricer> SplitSearcher for Binned<P> {
    fn find(
        &mut self,
        base: &TopDown,
        range: Range<usize>,
        cb: Bx,
        p_parent: f64,
    ) -> Option<Split> {
        let ext = cb.max - cb.min;
        let n = range.len();
        self.cur_bins = self.bins.min(n.max(MIN_BINS));
        let nb = self.cur_bins;
        let k = nb as f32;
        let lo = cb.min;
        let scale = Vec3A::select(ext.cmpgt(Vec3A::ZERO), Vec3A::splat(k) / ext, Vec3A::ZERO);
        (self.cb_min, self.cb_scale) = (lo, scale);
        if n == 2 {
            return self.find_pair(base, range.start, ext, p_parent);
        }
        let (bin_box, bin_cnt) = (&mut *self.bin_box, &mut *self.bin_cnt);
        for ax in 0..3 {
            bin_box[ax][..nb].fill(Bx::EMPTY);
            bin_cnt[ax][..nb].fill(BinCount(0));
        }
        // Rounding that would put the maximum centroid at `nb` is clamped.
        let last = Vec3A::splat((nb - 1) as f32);
        let prims = base.prims;
        let bin_box_flat = bin_box.as_flattened_mut();
        let bin_cnt_flat = bin_cnt.as_flattened_mut();
        for &p in &self.idx[range] {
            debug_assert!((p as usize) < prims.len());
            // SAFETY: `idx` is a permutation of `0..prims.len()` (built so in `new`, only ever
            // permuted since), so `p` is in bounds. Measured: the bounds check is 2 of the ~45
            // instructions per primitive of this loop and of the partition's.
            let pr = unsafe { prims.get_unchecked(p as usize) };
            let f = ((pr.c - lo) * scale).min(last);
            #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
            {
                let off = bin_offsets(f);
                let (boxes, counts) = (bin_box_flat.as_mut_ptr(), bin_cnt_flat.as_mut_ptr());
                for (ax, &off) in off.iter().enumerate() {
                    // SAFETY: `off` is a bin index below MAX_BINS (masked in `bin_offsets`) times
                    // the 32-byte stride both arrays have, and `ax * MAX_BINS` bins precede the
                    // axis' own in the flat arrays of 3 · MAX_BINS, so both pointers address an
                    // element of their array (aligned: the offset is a multiple of the stride).
                    // Measured: 909 → 867 M instructions for Conference (SAH, binned) against
                    // indexing, which zero-extends and scales the index per axis.
                    unsafe {
                        let b = &mut *boxes.add(ax * MAX_BINS).cast::<u8>().add(off).cast::<Bx>();
                        *b = b.union(pr.b);
                        let c = &mut *counts
                            .add(ax * MAX_BINS)
                            .cast::<u8>()
                            .add(off)
                            .cast::<BinCount>();
                        c.0 += 1;
                    }
                }
            }
            #[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
            for (ax, &i) in bin_index(f).iter().enumerate() {
                let k = ax * MAX_BINS + i;
                let b = &mut bin_box_flat[k];
                *b = b.union(pr.b);
                bin_cnt_flat[k].0 += 1;
            }
        }
        // Plane j lies between bins j and j + 1. A plane right of an empty bin repeats its
        // neighbour exactly (same sides), and the plane right of the last non-empty bin has no
        // right side, so per axis only the planes between consecutive non-empty bins are priced:
        // over the non-empty bins, prepared once each.
        let mut best: Option<(usize, usize)> = None;
        let mut best_cost = f64::INFINITY;
        let pricer = &self.pricer;
        let base_cost = p_parent * base.cfg.ct;
        for ax in 0..3 {
            if ext[ax] <= 0.0 {
                continue;
            }
            let k = pricer.prep_nonempty(
                &self.bin_box[ax][..nb],
                &self.bin_cnt[ax][..nb],
                &mut self.prep,
                &mut self.prep_n,
                &mut self.prep_at,
            );
            let (prep, prep_n) = (&self.prep, &self.prep_n);
            if let Some((c, j)) = best_plane(
                pricer,
                k,
                |i| prep[i],
                |i| prep_n[i],
                &mut self.right,
                base_cost,
                base.cfg.ci,
                best_cost,
            ) {
                best_cost = c;
                // First right bin: the one after the plane's left non-empty bin.
                best = Some((ax, usize::from(self.prep_at[j]) + 1));
            }
        }
        let (axis, pos) = best?;
        let bins = &self.bin_box[axis][..nb];
        let union = |b: &[Bx]| b.iter().fold(Bx::EMPTY, |a, &b| a.union(b));
        Some(Split {
            cost: best_cost,
            axis,
            pos,
            left: union(&bins[..pos]),
            right: union(&bins[pos..]),
            left_cb: Bx::EMPTY,
            right_cb: Bx::EMPTY,
            is_median: false,
        })
    }

    fn apply(&mut self, base: &TopDown, range: Range<usize>, split: &mut Split) -> usize {
        if split.is_median {
            return range.start + split.pos;
        }
        // The binning transform of `find` on all three lanes (so the bin positions are the ones
        // it binned by), then lane `axis`. First right bin as a float: the bin index is the
        // truncation of f ≥ 0, and trunc(f) < pos exactly when f < pos.
        let (lo, scale) = (self.cb_min, self.cb_scale);
        let last = Vec3A::splat((self.cur_bins - 1) as f32);
        let pos = Vec3A::splat(split.pos as f32);
        let lane = 1 << split.axis;
        let (mut left_cb, mut right_cb) = (Bx::EMPTY, Bx::EMPTY);
        let start = range.start;
        let idx = &mut self.idx[range];
        let (mut i, mut j) = (0, idx.len());
        while i < j {
            debug_assert!((idx[i] as usize) < base.prims.len());
            // SAFETY: as in `find`'s binning loop, `idx` holds indices into `base.prims`.
            let c = unsafe { base.prims.get_unchecked(idx[i] as usize) }.c;
            let f = ((c - lo) * scale).min(last);
            if f.cmplt(pos).bitmask() & lane != 0 {
                left_cb = left_cb.grow(c);
                i += 1;
            } else {
                right_cb = right_cb.grow(c);
                j -= 1;
                idx.swap(i, j);
            }
        }
        let i = start + i;
        split.left_cb = left_cb;
        split.right_cb = right_cb;
        i
    }

    fn median(&mut self, base: &TopDown, range: Range<usize>) -> Split {
        let axis = base.centroid_bounds(self, range.clone()).longest_axis();
        let pos = range.len() / 2;
        let c = base.prims;
        self.idx[range.clone()].select_nth_unstable_by(pos, |&a, &b| {
            c[a as usize].c[axis]
                .total_cmp(&c[b as usize].c[axis])
                .then(a.cmp(&b))
        });
        let mid = range.start + pos;
        Split {
            cost: f64::INFINITY,
            axis,
            pos,
            left: base.union_of(self, range.start..mid),
            right: base.union_of(self, mid..range.end),
            left_cb: base.centroid_bounds(self, range.start..mid),
            right_cb: base.centroid_bounds(self, mid..range.end),
            is_median: true,
        }
    }

    fn prim(&self, i: usize) -> u32 {
        self.idx[i]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::testutil::Rng;

    /// The SAH pricer's plane cost (two lanes with SSE2) is the scalar split cost over
    /// [`Metric::sah_p`] bit for bit: random, tiny, flat and scene-sized boxes in a plain and a
    /// far-off scene.
    #[test]
    fn sah_plane_cost_equals_split_cost_exactly() {
        let mut rng = Rng::new(5);
        let scenes = [
            Aabb::new(Vec3::new(-20.1, -15.3, -8.5), Vec3::new(20.1, 15.3, 8.5)),
            Aabb::new(
                Vec3::splat(1.0e7),
                Vec3::splat(1.0e7) + Vec3::new(30.0, 1.0, 7.0),
            ),
        ];
        for s in scenes {
            let metric = Metric::new(Heuristic::Sah, &s);
            let inv_area = metric.sah_inv_area().expect("positive area");
            let pricer = SahPricer { metric, inv_area };
            let random_box = |rng: &mut Rng| {
                let a = rng.in_box(&s);
                let b = match rng.next_u64() % 4 {
                    0 => a + Vec3::splat(1e-4 * rng.f32()),
                    1 => Vec3::new(a.x, rng.in_box(&s).y, a.z),
                    2 => s.max,
                    _ => rng.in_box(&s),
                };
                Bx::from(&Aabb::new(a.min(b), a.max(b)))
            };
            for _ in 0..2000 {
                let (l, r) = (random_box(&mut rng), random_box(&mut rng));
                let (n_l, n_r) = (
                    1 + (rng.next_u64() % 1000) as u32,
                    1 + (rng.next_u64() % 7) as u32,
                );
                let (p_parent, ct, ci) = (rng.f64(), 0.5 + rng.f64(), 0.5 + rng.f64());
                let want = p_parent * ct
                    + ci * (metric.sah_p(l.min, l.max) * f64::from(n_l)
                        + metric.sah_p(r.min, r.max) * f64::from(n_r));
                let got = pricer.plane_cost(&l, &r, n_l, n_r, p_parent * ct, ci);
                assert_eq!(
                    got.to_bits(),
                    want.to_bits(),
                    "{l:?} {r:?}: {got} vs {want}"
                );
            }
        }
    }
}

#[cfg(test)]
mod plane_tests {
    use super::*;
    use crate::bvh::testutil::Rng;

    /// The naive plane search `best_plane` replaces: every plane's cost from its two joined sides
    /// by [`Pricer::plane_cost`], first minimum below `bound`.
    fn naive<P: Pricer>(
        pr: &P,
        items: &[P::Acc],
        counts: &[u32],
        base: f64,
        ci: f64,
        bound: f64,
    ) -> Option<(f64, usize)> {
        let mut best = (bound, usize::MAX);
        let total: u32 = counts.iter().sum();
        for j in 0..items.len().saturating_sub(1) {
            let l = items[..=j].iter().fold(P::EMPTY, |a, &b| P::join(a, b));
            let r = items[j + 1..].iter().fold(P::EMPTY, |a, &b| P::join(a, b));
            let n_l: u32 = counts[..=j].iter().sum();
            let c = pr.plane_cost(&l, &r, n_l, total - n_l, base, ci);
            if c < best.0 {
                best = (c, j);
            }
        }
        (best.1 != usize::MAX).then_some(best)
    }

    fn check<P: Pricer>(pr: &P, boxes: &[Bx], rng: &mut Rng) {
        let items: Vec<P::Acc> = boxes.iter().map(|b| pr.prep(b)).collect();
        let counts: Vec<u32> = boxes
            .iter()
            .map(|_| 1 + (rng.next_u64() % 5) as u32)
            .collect();
        let (base, ci) = (rng.f64(), 0.5 + rng.f64());
        for bound in [f64::INFINITY, base + ci * 2.0 * rng.f64()] {
            let mut right = vec![0.0; items.len()];
            let got = best_plane(
                pr,
                items.len(),
                |i| items[i],
                |i| counts[i],
                &mut right,
                base,
                ci,
                bound,
            );
            let want = naive(pr, &items, &counts, base, ci, bound);
            assert_eq!(
                got.map(|(c, j)| (c.to_bits(), j)),
                want.map(|(c, j)| (c.to_bits(), j)),
                "{} items, bound {bound}",
                items.len()
            );
        }
    }

    /// `best_plane` (right terms stored, sides priced in pairs) picks the plane, and gives the cost
    /// bit for bit, that pricing every plane from scratch does: SAH and SIROH, item counts 0 to 40
    /// (odd and even, so both pair loops end either way), ties included (repeated boxes).
    #[test]
    fn best_plane_equals_the_naive_search_exactly() {
        let mut rng = Rng::new(31);
        let scene = Aabb::new(Vec3::new(-3.0, -1.0, -2.0), Vec3::new(5.0, 1.5, 2.0));
        let sah = Metric::new(Heuristic::Sah, &scene);
        let sah = SahPricer {
            metric: sah,
            inv_area: sah.sah_inv_area().expect("area"),
        };
        let siroh = SirohPricer(Metric::new(Heuristic::Siroh, &scene));
        for k in 0..=40 {
            for _ in 0..20 {
                let mut boxes: Vec<Bx> = (0..k)
                    .map(|_| {
                        let (a, b) = (rng.in_box(&scene), rng.in_box(&scene));
                        Bx::from(&Aabb::new(a.min(b), a.max(b)))
                    })
                    .collect();
                // Some repeats, so that equal costs occur.
                for i in 1..boxes.len() {
                    if rng.next_u64() % 4 == 0 {
                        boxes[i] = boxes[i - 1];
                    }
                }
                check(&sah, &boxes, &mut rng);
                check(&siroh, &boxes, &mut rng);
            }
        }
    }
}

#[cfg(test)]
mod order_tests {
    use super::total_order_key;

    /// The sweep's integer sort keys order floats as `f32::total_cmp` does.
    #[test]
    fn total_order_key_orders_as_total_cmp() {
        let xs = [
            f32::NEG_INFINITY,
            -3.0e38,
            -1.0,
            -1e-45,
            -0.0,
            0.0,
            1e-45,
            1.0,
            2.0,
            3.0e38,
            f32::INFINITY,
        ];
        for a in xs {
            for b in xs {
                assert_eq!(
                    total_order_key(a).cmp(&total_order_key(b)),
                    a.total_cmp(&b),
                    "{a} {b}"
                );
            }
        }
    }
}
