//! Binned split search: equal-width centroid bins per axis, planes between bins.

use std::ops::Range;

use glam::Vec3A;
use rayon::prelude::*;

use super::filter::{Bin32, Siroh32, TAU};
use super::pricer::{best_plane, plane_costs, BinCount, Pricer};
use super::topdown::{Bx, NodeP, Prim, Split, SplitSearcher, TopDown};

/// Fewest bins a node uses (see [`Binned`]).
const MIN_BINS: usize = 4;

/// Most bins a node can use: the largest count [`BuildConfig::check`](super::BuildConfig::check) accepts. The bin arrays have
/// this fixed size, so a bin index that is a `u8` needs no bounds check.
const MAX_BINS: usize = 256;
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
pub(super) struct Binned<'a, P: Pricer> {
    pricer: P,
    /// The primitive order of this searcher's range, which starts at position `offset`.
    idx: &'a mut [u32],
    offset: usize,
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
    /// The f32 filter's scratch, for a pricer that has one ([`Pricer::filter`]).
    filtered: Option<Box<Filtered>>,
}

/// Scratch of the f32 filter ([`super::filter`]): one axis' non-empty bins prepared, their counts
/// and per plane the right side's f32 term; and for all three axes (`st` entries each) per plane
/// the left non-empty bin's index, the left side's count, the scaled f32 cost, the two sides'
/// boxes and f32 prices.
struct Filtered {
    st: usize,
    bins: Vec<Bin32>,
    n: Vec<u32>,
    right: Vec<f32>,
    at: Vec<u8>,
    n_left: Vec<u32>,
    cost: Vec<f32>,
    left_box: Vec<Bx>,
    right_box: Vec<Bx>,
    t_left: Vec<f32>,
    t_right: Vec<f32>,
    /// The re-priced winner's f64 cost, the node's and its sides' visit probabilities.
    cost_exact: (f64, f64, f64, f64),
    /// C_I, the cost unit C_I / V(S) and its inverse (computed once per C_I).
    units: (f64, f64, f64),
}

impl Filtered {
    /// Scratch for nodes of at most `bins` bins.
    fn new(bins: usize) -> Box<Filtered> {
        Box::new(Filtered {
            st: bins,
            bins: vec![Bin32::EMPTY; bins],
            n: vec![0; bins],
            right: vec![0.0; bins],
            at: vec![0; 3 * bins],
            n_left: vec![0; 3 * bins],
            cost: vec![0.0; 3 * bins],
            left_box: vec![Bx::EMPTY; 3 * bins],
            right_box: vec![Bx::EMPTY; 3 * bins],
            t_left: vec![0.0; 3 * bins],
            t_right: vec![0.0; 3 * bins],
            cost_exact: (0.0, 0.0, 0.0, 0.0),
            units: (f64::NAN, f64::NAN, f64::NAN),
        })
    }

    /// The cost unit C_I / V(S) of the filter `f` and its inverse.
    #[inline(always)]
    fn units(&mut self, f: &Siroh32, ci: f64) -> (f64, f64) {
        if self.units.0 != ci {
            self.units = (ci, ci * f.inv_vol(), f.vol() / ci);
        }
        (self.units.1, self.units.2)
    }
}

impl<'a, P: Pricer> Binned<'a, P> {
    /// A searcher over positions `offset..offset + idx.len()`, whose primitives `idx` holds.
    pub(super) fn new(pricer: P, idx: &'a mut [u32], offset: usize, bins: usize) -> Self {
        debug_assert!((2..=MAX_BINS).contains(&bins));
        Self {
            pricer,
            idx,
            offset,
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
            filtered: pricer.filter().map(|_| Filtered::new(bins)),
        }
    }
}

impl<P: Pricer> Binned<'_, P> {
    /// Positions `r` in `idx`.
    #[inline(always)]
    fn local(&self, r: Range<usize>) -> Range<usize> {
        r.start - self.offset..r.end - self.offset
    }

    /// [`SplitSearcher::find`] for a node of two primitives at `first`, `first + 1` with centroid
    /// extent `ext` (the binning transform already set): the same split the binned search picks,
    /// without binning. On every axis of positive extent the two centroids fall in the first and
    /// the last bin, so all separating planes give the same two sides at the same cost, and the
    /// search keeps the first: the first plane of the first such axis.
    fn find_pair(
        &mut self,
        base: &TopDown,
        first: usize,
        ext: Vec3A,
        bounds: &Bx,
        p_parent: NodeP,
    ) -> Option<Split> {
        // An axis binned (positive scale; see `find`), as `apply` partitions by the bins.
        let axis = (0..3).find(|&ax| ext[ax] > 0.0 && self.cb_scale[ax] > 0.0)?;
        let first = first - self.offset;
        let (a, b) = (
            &base.prims[self.idx[first] as usize],
            &base.prims[self.idx[first + 1] as usize],
        );
        let (l, r) = if a.c()[axis] < b.c()[axis] {
            (a, b)
        } else {
            (b, a)
        };
        let mut split = Split {
            n_left: 1,
            ..Split::new(f64::NAN, axis, 1, l.b, r.b)
        };
        let pr = &self.pricer;
        match (p_parent, pr.filter()) {
            // Bounds on the cost from the f32 prices (see `find_filtered`).
            (NodeP::Bounds { lo, mid, hi }, Some(f)) => {
                let ct = base.cfg.ct;
                let fs = self
                    .filtered
                    .as_deref_mut()
                    .expect("a filtered pricer's searcher has the scratch");
                let (unit, inv_unit) = fs.units(f, base.cfg.ci);
                let base32 = (mid * ct * inv_unit) as f32;
                let c32 = base32 + (f.t(&f.prep(&l.b)) + f.t(&f.prep(&r.b)));
                let slack = 2.0 * f.slack(bounds) + base_slack(lo, hi, ct, inv_unit);
                split.cost_bounds = Some(cost_bounds(c32, slack, unit));
            }
            (p, _) => {
                let p = p.exact_or(|| self.p(bounds));
                let base_cost = p * base.cfg.ct;
                split.cost =
                    pr.plane_cost(&pr.prep(&l.b), &pr.prep(&r.b), 1, 1, base_cost, base.cfg.ci);
                split.p_node = Some(p);
            }
        }
        Some(split)
    }
}

/// How far the exact split cost's first term `p·C_T` (p in `[lo, hi]`) may lie from
/// `mid·C_T` (mid in `[lo, hi]`), in units of `1 / inv_unit` (see `find_filtered`).
#[inline(always)]
fn base_slack(lo: f64, hi: f64, ct: f64, inv_unit: f64) -> f64 {
    ((hi - lo) * ct + 4.0 * f64::EPSILON * hi * ct) * inv_unit * (1.0 + 8.0 * f64::EPSILON)
}

/// Bounds on a split's f64 cost from its scaled f32 cost `c32` (see `find_filtered`): within
/// `TAU·c32 + slack` of `c32`, times `unit` (doubled, for the rounding of these few f64
/// operations).
#[inline(always)]
fn cost_bounds(c32: f32, slack: f64, unit: f64) -> (f64, f64) {
    let c = f64::from(c32);
    (
        ((1.0 - 2.0 * TAU) * c - 2.0 * slack) * unit,
        ((1.0 + 2.0 * TAU) * c + 2.0 * slack) * unit,
    )
}

impl<P: Pricer> Binned<'_, P> {
    /// The rest of [`SplitSearcher::find`] (the bins filled) through the f32 filter `f` (see
    /// [`super::filter`]): every plane priced in f32; the planes whose f32 cost is within the
    /// error bound of the least are the candidates. Where they all have the same sides (one
    /// plane, or one partition found on several axes), the first is the f64 search's split, and
    /// its cost and sides' visit probabilities are left as bounds; otherwise the candidates are
    /// re-priced in f64 (with the node's exact visit probability), in the order the f64 search
    /// takes them — the same split and cost as [`best_plane`] over every axis gives.
    #[allow(clippy::too_many_arguments)]
    fn find_filtered(
        &mut self,
        f: &Siroh32,
        base: &TopDown,
        n: usize,
        nb: usize,
        ext: Vec3A,
        bounds: &Bx,
        p_parent: NodeP,
    ) -> Option<Split> {
        let fs = self
            .filtered
            .as_deref_mut()
            .expect("a filtered pricer's searcher has the scratch");
        let st = fs.st;
        let (ct, ci) = (base.cfg.ct, base.cfg.ci);
        // Costs in units of C_I / V(S) (see the module docs of `filter`); the first term from
        // the node's probability or an estimate of it.
        let (unit, inv_unit) = fs.units(f, ci);
        let (p_mid, base_err) = match p_parent {
            NodeP::Exact(p) => (p, 0.0),
            NodeP::Bounds { lo, mid, hi } => (mid, base_slack(lo, hi, ct, inv_unit)),
        };
        let base32 = (p_mid * ct * inv_unit) as f32;
        let mut planes = [0usize; 3];
        // The least f32 cost, the first plane that has it, and the second least (equal to the
        // least where two planes have it).
        let (mut min32, mut min32_at, mut second32) = (f32::INFINITY, (0, 0), f32::INFINITY);
        for ax in 0..3 {
            if ext[ax] <= 0.0 {
                continue;
            }
            let (bins, cnt) = (&self.bin_box[ax][..nb], &self.bin_cnt[ax][..nb]);
            let (at, counts) = (&mut fs.at[ax * st..ax * st + nb], &mut fs.n[..nb]);
            // Branch-free, as `Pricer::prep_nonempty`.
            let mut k = 0;
            for (i, &BinCount(c)) in cnt.iter().enumerate() {
                counts[k] = c;
                at[k] = i as u8;
                k += usize::from(c > 0);
            }
            if k < 2 {
                continue;
            }
            for (p, &i) in fs.bins.iter_mut().zip(&at[..k]) {
                *p = f.prep(&bins[usize::from(i)]);
            }
            // Plane j has the non-empty bins ..=j on its left.
            let planes_ax = k - 1;
            let (mut acc, mut n_r) = (Bin32::EMPTY, 0u32);
            let (right_box, t_right) = (
                &mut fs.right_box[ax * st..(ax + 1) * st],
                &mut fs.t_right[ax * st..(ax + 1) * st],
            );
            for j in (0..planes_ax).rev() {
                // The new bin first: the box is then the one a union from the left gives, bit
                // for bit (`minps` keeps its second operand of two equal zeros).
                acc = fs.bins[j + 1].join(&acc);
                n_r += counts[j + 1];
                let t = f.t(&acc);
                t_right[j] = t;
                fs.right[j] = t * n_r as f32;
                right_box[j] = acc.bx();
            }
            let (mut acc, mut n_l) = (Bin32::EMPTY, 0u32);
            let (cost, n_left, left_box, t_left) = (
                &mut fs.cost[ax * st..(ax + 1) * st],
                &mut fs.n_left[ax * st..(ax + 1) * st],
                &mut fs.left_box[ax * st..(ax + 1) * st],
                &mut fs.t_left[ax * st..(ax + 1) * st],
            );
            for j in 0..planes_ax {
                acc = acc.join(&fs.bins[j]);
                n_l += counts[j];
                let t = f.t(&acc);
                let c = base32 + (t * n_l as f32 + fs.right[j]);
                cost[j] = c;
                t_left[j] = t;
                n_left[j] = n_l;
                left_box[j] = acc.bx();
                // Not `f32::min`: no NaN can occur, and this is one instruction.
                // Branch-free selects (no NaN can occur), not `f32::min`.
                let above = if c > min32 { c } else { min32 };
                second32 = if above < second32 { above } else { second32 };
                let lt = c < min32;
                min32 = if lt { c } else { min32 };
                min32_at = if lt { (ax, j) } else { min32_at };
            }
            planes[ax] = planes_ax;
        }
        if planes == [0; 3] {
            return None;
        }
        // Every plane's f64 cost C has |C / unit − c32| ≤ TAU·c32 + slack.
        let slack = n as f64 * f.slack(bounds) + base_err;
        const UP: f64 = 1.0 + 16.0 * f64::EPSILON;
        let threshold = ((1.0 + TAU) * f64::from(min32) + 2.0 * slack) * (UP / (1.0 - TAU));
        // The least f32 value at least `threshold`: c32 ≤ threshold exactly when c32 ≤ it.
        let mut threshold32 = threshold as f32;
        if f64::from(threshold32) < threshold {
            // The next f32 up (`threshold` > 0: the slack is positive).
            threshold32 = f32::from_bits(threshold32.to_bits() + 1);
        }
        // The first candidate, and whether another one has other sides.
        let same = |fs: &Filtered, (a, i): (usize, usize), (b, j): (usize, usize)| {
            fs.n_left[a * st + i] == fs.n_left[b * st + j]
                && same_bits(&fs.left_box[a * st + i], &fs.left_box[b * st + j])
                && same_bits(&fs.right_box[a * st + i], &fs.right_box[b * st + j])
        };
        // One candidate when the second least cost is above the threshold: the least's plane.
        let mut first = (second32 > threshold32).then_some(min32_at);
        let mut others = false;
        'scan: for (ax, &planes_ax) in planes.iter().enumerate() {
            if first.is_some() && !others && second32 > threshold32 {
                break;
            }
            for j in 0..planes_ax {
                if fs.cost[ax * st + j] <= threshold32 {
                    match first {
                        None => first = Some((ax, j)),
                        Some(a) if !same(fs, a, (ax, j)) => {
                            others = true;
                            break 'scan;
                        }
                        Some(_) => {}
                    }
                }
            }
        }
        let first = first.expect("the least f32 cost is under the threshold");
        // Tests price every plane in f64 (with the exact probability) and check the bound.
        #[cfg(test)]
        {
            let p = p_parent.exact_or(|| self.pricer.p(&self.pricer.prep(bounds)));
            let pr = &self.pricer;
            for (ax, &planes_ax) in planes.iter().enumerate() {
                for j in 0..planes_ax {
                    let (l, r) = (fs.left_box[ax * st + j], fs.right_box[ax * st + j]);
                    let (n_l, n_r) = (fs.n_left[ax * st + j], n as u32 - fs.n_left[ax * st + j]);
                    let (p_l, p_r) = pr.side_ps(&pr.prep(&l), &pr.prep(&r));
                    let c = p * ct + ci * (p_l * f64::from(n_l) + p_r * f64::from(n_r));
                    let c32 = f64::from(fs.cost[ax * st + j]);
                    assert!(
                        (c / unit - c32).abs() <= TAU * c32 + slack,
                        "f32 filter bound broken: f64 cost {c}, f32 cost {c32}·{unit}, slack {slack}"
                    );
                    let (lo, hi) = side_bounds(f, fs.t_left[ax * st + j], &l);
                    assert!(lo <= p_l && p_l <= hi, "left p {p_l} outside [{lo}, {hi}]");
                    let (lo, hi) = side_bounds(f, fs.t_right[ax * st + j], &r);
                    assert!(lo <= p_r && p_r <= hi, "right p {p_r} outside [{lo}, {hi}]");
                }
            }
        }
        let (axis, j) = if others {
            // Re-priced in f64, as the f64 search would (the first strict minimum).
            let p = p_parent.exact_or(|| self.pricer.p(&self.pricer.prep(bounds)));
            let base_cost = p * ct;
            let pr = &self.pricer;
            let mut best: Option<(f64, (usize, usize), f64, f64)> = None;

            for (ax, &planes_ax) in planes.iter().enumerate() {
                for j in 0..planes_ax {
                    let c32 = fs.cost[ax * st + j];
                    if c32 > threshold32 {
                        continue;
                    }
                    // The same sides as the best so far (the same partition found on another
                    // axis): the same f64 cost, which does not replace it.
                    if best.is_some_and(|b| same(fs, b.1, (ax, j))) {
                        continue;
                    }
                    let (l, r) = (fs.left_box[ax * st + j], fs.right_box[ax * st + j]);
                    let (n_l, n_r) = (fs.n_left[ax * st + j], n as u32 - fs.n_left[ax * st + j]);
                    let (p_l, p_r) = pr.side_ps(&pr.prep(&l), &pr.prep(&r));
                    // `Pricer::plane_cost`'s operations.
                    let c = base_cost + ci * (p_l * f64::from(n_l) + p_r * f64::from(n_r));
                    if cfg!(debug_assertions) {
                        let c32 = f64::from(c32);
                        assert!(
                            (c / unit - c32).abs() <= TAU * c32 + slack,
                            "f32 filter bound broken: f64 cost {c}, f32 cost {c32}·{unit}"
                        );
                    }
                    if best.is_none_or(|b| c < b.0) {
                        best = Some((c, (ax, j), p_l, p_r));
                    }
                }
            }
            let (c, at, p_l, p_r) = best.expect("a candidate");
            fs.cost_exact = (c, p, p_l, p_r);
            at
        } else {
            first
        };
        let pos = usize::from(fs.at[axis * st + j]) + 1;
        // pos: the first right bin, the one after the plane's left non-empty bin.
        let mut split = Split {
            n_left: fs.n_left[axis * st + j],
            ..Split::new(
                f64::NAN,
                axis,
                pos,
                fs.left_box[axis * st + j],
                fs.right_box[axis * st + j],
            )
        };
        if others {
            let (c, p, p_l, p_r) = fs.cost_exact;
            split.cost = c;
            split.p_node = Some(p);
            split.p_sides = Some((NodeP::Exact(p_l), NodeP::Exact(p_r)));
        } else {
            split.cost_bounds = Some(cost_bounds(fs.cost[axis * st + j], slack, unit));
            let side = |t: f32, b: &Bx| {
                let (lo, hi) = side_bounds(f, t, b);
                NodeP::Bounds {
                    lo,
                    mid: f64::from(t) * f.inv_vol(),
                    hi,
                }
            };
            split.p_sides = Some((
                side(fs.t_left[axis * st + j], &fs.left_box[axis * st + j]),
                side(fs.t_right[axis * st + j], &fs.right_box[axis * st + j]),
            ));
        }
        Some(split)
    }
}

/// Bounds on the f64 visit probability of box `b` from its f32 price `t` (= p·V(S), see
/// [`super::filter`]): within `TAU·t + slack`, over V(S), and in [0, 1] (doubled, for the
/// rounding of these few f64 operations).
#[inline(always)]
fn side_bounds(f: &Siroh32, t: f32, b: &Bx) -> (f64, f64) {
    let (t, slack) = (f64::from(t), f.slack(b));
    (
        (((1.0 - 2.0 * TAU) * t - 2.0 * slack) * f.inv_vol()).max(0.0),
        (((1.0 + 2.0 * TAU) * t + 2.0 * slack) * f.inv_vol()).min(1.0),
    )
}

/// Whether two boxes are the same, bit for bit.
#[inline(always)]
fn same_bits(a: &Bx, b: &Bx) -> bool {
    let bits = |v: Vec3A| v.to_array().map(f32::to_bits);
    bits(a.min) == bits(b.min) && bits(a.max) == bits(b.max)
}

/// Nodes of at least this many primitives are binned on several threads, in chunks of half as
/// many.
const PAR_BIN: usize = 1 << 16;

/// The map from a centroid to its three bin positions (truncated to bin indices).
struct BinTransform {
    lo: Vec3A,
    scale: Vec3A,
    /// The last bin's index in every lane.
    last: Vec3A,
}

/// One chunk's bins (see [`PAR_BIN`]).
struct Bins(Box<[[Bx; MAX_BINS]; 3]>, Box<[[BinCount; MAX_BINS]; 3]>);

impl Bins {
    fn empty() -> Bins {
        Bins(
            Box::new([[Bx::EMPTY; MAX_BINS]; 3]),
            Box::new([[BinCount(0); MAX_BINS]; 3]),
        )
    }

    fn merge(&mut self, o: &Bins, nb: usize) {
        for ax in 0..3 {
            for i in 0..nb {
                self.0[ax][i] = self.0[ax][i].union(o.0[ax][i]);
                self.1[ax][i].0 += o.1[ax][i].0;
            }
        }
    }
}

/// Adds the primitives `idx` of `prims` to the bins, on all three axes in one pass.
#[inline(always)]
fn bin(
    prims: &[Prim],
    idx: &[u32],
    to: &BinTransform,
    bin_box: &mut [[Bx; MAX_BINS]; 3],
    bin_cnt: &mut [[BinCount; MAX_BINS]; 3],
) {
    let (lo, scale, last) = (to.lo, to.scale, to.last);
    let bin_box_flat = bin_box.as_flattened_mut();
    let bin_cnt_flat = bin_cnt.as_flattened_mut();
    for &p in idx {
        debug_assert!((p as usize) < prims.len());
        // SAFETY: `idx` is a permutation of `0..prims.len()` (built so for the root, only ever
        // permuted since), so `p` is in bounds. Measured: the bounds check is 2 of the ~45
        // instructions per primitive of this loop and of the partition's.
        let pr = unsafe { prims.get_unchecked(p as usize) };
        let f = ((pr.c() - lo) * scale).min(last);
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
}

impl<P: Pricer> Binned<'_, P> {
    /// The split of a node re-priced under the exact metric ([`super::hybrid`]): every plane's
    /// SIROH cost, then exact costs in increasing SIROH cost while a plane could still beat the
    /// best exact cost; the best by exact cost, its cost scaled to the node's SIROH p (`p_s`) for
    /// the leaf decision.
    #[allow(clippy::too_many_arguments)]
    fn find_exact(
        &mut self,
        h: &super::hybrid::Hybrid,
        base: &TopDown,
        n: usize,
        nb: usize,
        ext: Vec3A,
        bounds: &Bx,
        p_s: f64,
    ) -> Option<Split> {
        let (ct, ci) = (base.cfg.ct, base.cfg.ci);
        // (SIROH cost, axis, first right bin) of every distinct plane.
        let mut planes: Vec<(f64, usize, usize)> = Vec::with_capacity(3 * nb);
        for ax in 0..3 {
            if ext[ax] <= 0.0 {
                continue;
            }
            let k = self.pricer.prep_nonempty(
                &self.bin_box[ax][..nb],
                &self.bin_cnt[ax][..nb],
                &mut self.prep,
                &mut self.prep_n,
                &mut self.prep_at,
            );
            let (prep, prep_n, at) = (&self.prep, &self.prep_n, &self.prep_at);
            plane_costs(
                &self.pricer,
                k,
                |i| prep[i],
                |i| prep_n[i],
                &mut self.right,
                (p_s * ct, ci),
                |j, c| planes.push((c, ax, usize::from(at[j]) + 1)),
            );
        }
        let p_e = h.p(bounds);
        let union = |b: &[Bx]| b.iter().fold(Bx::EMPTY, |a, &b| a.union(b));
        let (bin_box, bin_cnt) = (&self.bin_box, &self.bin_cnt);
        let best = super::hybrid::choose(h, &mut planes, super::hybrid::MAX_PLANES, |ax, pos| {
            let bins = &bin_box[ax][..nb];
            let (l, r) = (union(&bins[..pos]), union(&bins[pos..]));
            let n_l: u32 = bin_cnt[ax][..pos].iter().map(|c| c.0).sum();
            let n_r = n as u32 - n_l;
            let c_e = p_e * ct + ci * (h.p(&l) * f64::from(n_l) + h.p(&r) * f64::from(n_r));
            (c_e, l, r)
        });
        let (c_e, axis, pos, l, r) = best?;
        let cost = super::hybrid::in_siroh_units(c_e, p_s, p_e);
        Some(Split::new(cost, axis, pos, l, r))
    }
}

impl<P: Pricer> SplitSearcher for Binned<'_, P> {
    type Fork<'b>
        = Binned<'b, P>
    where
        Self: 'b;

    fn find(
        &mut self,
        base: &TopDown,
        range: Range<usize>,
        bounds: &Bx,
        cb: Bx,
        p_parent: NodeP,
    ) -> Option<Split> {
        let ext = cb.max - cb.min;
        let n = range.len();
        self.cur_bins = self.bins.min(n.max(MIN_BINS));
        let nb = self.cur_bins;
        let k = nb as f32;
        let lo = cb.min;
        // An axis whose extent is so small (subnormal) that k / extent overflows is binned as
        // flat (every centroid in bin 0: no plane there), as one of zero extent.
        let s = Vec3A::splat(k) / ext;
        let scale = Vec3A::select(
            ext.cmpgt(Vec3A::ZERO) & s.cmplt(Vec3A::splat(f32::INFINITY)),
            s,
            Vec3A::ZERO,
        );
        (self.cb_min, self.cb_scale) = (lo, scale);
        if n == 2 {
            return self.find_pair(base, range.start, ext, bounds, p_parent);
        }
        // Rounding that would put the maximum centroid at `nb` is clamped.
        let last = Vec3A::splat((nb - 1) as f32);
        let to = BinTransform { lo, scale, last };
        let r = range.start - self.offset..range.end - self.offset;
        let idx = &self.idx[r];
        let (bin_box, bin_cnt) = (&mut *self.bin_box, &mut *self.bin_cnt);
        for ax in 0..3 {
            bin_box[ax][..nb].fill(Bx::EMPTY);
            bin_cnt[ax][..nb].fill(BinCount(0));
        }
        if idx.len() >= PAR_BIN && rayon::current_num_threads() > 1 {
            // Chunks binned on several threads, then merged: boxes by union and counts by
            // addition, both exact, so the bins are the ones one thread gives.
            let merged = idx
                .par_chunks(PAR_BIN / 2)
                .fold(Bins::empty, |mut b, chunk| {
                    bin(base.prims, chunk, &to, &mut b.0, &mut b.1);
                    b
                })
                .reduce_with(|mut a, b| {
                    a.merge(&b, nb);
                    a
                })
                .expect("a node of at least PAR_BIN primitives");
            for ax in 0..3 {
                bin_box[ax][..nb].copy_from_slice(&merged.0[ax][..nb]);
                bin_cnt[ax][..nb].copy_from_slice(&merged.1[ax][..nb]);
            }
        } else {
            bin(base.prims, idx, &to, bin_box, bin_cnt);
        }
        if let Some(f) = self.pricer.filter() {
            let f = *f;
            return self.find_filtered(&f, base, n, nb, ext, bounds, p_parent);
        }
        // Plane j lies between bins j and j + 1. A plane right of an empty bin repeats its
        // neighbour exactly (same sides), and the plane right of the last non-empty bin has no
        // right side, so per axis only the planes between consecutive non-empty bins are priced:
        // over the non-empty bins, prepared once each.
        let p_parent = p_parent.exact_or(|| self.p(bounds));
        let pricer = self.pricer;
        if let Some(h) = pricer.hybrid() {
            if h.applies(p_parent, n) {
                return self.find_exact(h, base, n, nb, ext, bounds, p_parent);
            }
        }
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
        Some(Split::new(
            best_cost,
            axis,
            pos,
            union(&bins[..pos]),
            union(&bins[pos..]),
        ))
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
        let r = self.local(range);
        let idx = &mut self.idx[r];
        let (mut i, mut j) = (0, idx.len());
        while i < j {
            debug_assert!((idx[i] as usize) < base.prims.len());
            // SAFETY: as in `find`'s binning loop, `idx` holds indices into `base.prims`.
            let c = unsafe { base.prims.get_unchecked(idx[i] as usize) }.c();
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
        let r = self.local(range.clone());
        self.idx[r].select_nth_unstable_by(pos, |&a, &b| {
            c[a as usize].c()[axis]
                .total_cmp(&c[b as usize].c()[axis])
                .then(a.cmp(&b))
        });
        let mid = range.start + pos;
        Split {
            left_cb: base.centroid_bounds(self, range.start..mid),
            right_cb: base.centroid_bounds(self, mid..range.end),
            is_median: true,
            ..Split::new(
                f64::INFINITY,
                axis,
                pos,
                base.union_of(self, range.start..mid),
                base.union_of(self, mid..range.end),
            )
        }
    }

    fn prim(&self, i: usize) -> u32 {
        self.idx[i - self.offset]
    }

    #[inline(always)]
    fn p(&self, b: &Bx) -> f64 {
        self.pricer.p(&self.pricer.prep(b))
    }

    fn fork(&mut self, range: Range<usize>, mid: usize) -> (Binned<'_, P>, Binned<'_, P>) {
        let r = self.local(range.clone());
        let (l, r) = self.idx[r].split_at_mut(mid - range.start);
        (
            Binned::new(self.pricer, l, range.start, self.bins),
            Binned::new(self.pricer, r, mid, self.bins),
        )
    }
}
