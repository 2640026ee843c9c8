//! How split searches price boxes under a [`Metric`]: the [`Pricer`] trait (prepare once, join,
//! price), one pricer per metric, and [`best_plane`], the plane search over prepared items that
//! both split searches share.

use super::filter::Siroh32;
use super::metric::{Metric, SirohBox};
use super::topdown::Bx;
#[cfg(test)]
use super::Heuristic;
#[cfg(test)]
use crate::geom::Aabb;
#[cfg(test)]
use glam::Vec3;

/// A bin's primitive count, padded to the size of a bin's box, so that the bin index scaled once
/// addresses both (see [`super::binned`]).
#[derive(Clone, Copy)]
#[repr(C, align(32))]
pub(super) struct BinCount(pub(super) u32);
const _: () = assert!(std::mem::size_of::<BinCount>() == std::mem::size_of::<Bx>());

/// How a split search prices boxes: primitives or bins are prepared once ([`Pricer::prep`]),
/// prefixes and suffixes of them combined ([`Pricer::join`]) and priced ([`Pricer::p`]) — for SIROH
/// the slab divisions then happen once per primitive or bin, not twice per candidate plane. Every
/// pricer gives the same value as [`Metric::visit_probability`] on the combined box.
pub(super) trait Pricer: Copy + Send + Sync {
    /// A prepared box.
    type Acc: Copy + Send + Sync;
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
    /// The f32 filter of the binned search ([`super::filter`]), for a pricer that has one: SIROH
    /// in a scene it applies to.
    #[inline(always)]
    fn filter(&self) -> Option<&Siroh32> {
        None
    }
    /// The exact re-pricing of [`super::hybrid`], for the pricer that has it.
    #[inline(always)]
    fn hybrid(&self) -> Option<&super::hybrid::Hybrid<'_>> {
        None
    }
    /// `(p(a), p(b))`, bit for bit what [`Pricer::side_costs`] multiplies by the counts.
    #[inline(always)]
    fn side_ps(&self, a: &Self::Acc, b: &Self::Acc) -> (f64, f64) {
        (self.p(a), self.p(b))
    }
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
pub(super) fn best_plane<P: Pricer>(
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

/// Every plane's cost through `k` prepared items in order (as [`best_plane`] numbers and prices
/// them): `out(j, cost)` for each plane `j` in `0..k − 1`; `right` is scratch of at least `k − 1`.
pub(super) fn plane_costs<P: Pricer>(
    pr: &P,
    k: usize,
    item: impl Fn(usize) -> P::Acc,
    count: impl Fn(usize) -> u32,
    right: &mut [f64],
    (base, ci): (f64, f64),
    mut out: impl FnMut(usize, f64),
) {
    if k < 2 {
        return;
    }
    let planes = k - 1;
    let (mut acc, mut n_r) = (P::EMPTY, 0u32);
    for j in (0..planes).rev() {
        acc = P::join(acc, item(j + 1));
        n_r += count(j + 1);
        right[j] = pr.side_cost(&acc, n_r);
    }
    let (mut acc, mut n_l) = (P::EMPTY, 0u32);
    for (j, &r) in right[..planes].iter().enumerate() {
        acc = P::join(acc, item(j));
        n_l += count(j);
        out(j, base + ci * (pr.side_cost(&acc, n_l) + r));
    }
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
#[derive(Clone, Copy)]
pub(super) struct SahPricer {
    pub(super) metric: Metric,
    /// 1 / A(S) > 0 (read by the SSE2 plane cost; the scalar one goes through `metric`).
    #[cfg_attr(
        not(all(target_arch = "x86_64", target_feature = "sse2")),
        allow(dead_code)
    )]
    pub(super) inv_area: f64,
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

/// SIROH: [`SirohBox`]es, whose union needs no division, and the binned search's f32 filter
/// where the scene allows it.
#[derive(Clone, Copy)]
pub(super) struct SirohPricer {
    metric: Metric,
    filter: Option<Siroh32>,
}

impl SirohPricer {
    /// The pricer of `metric` (a SIROH metric), with the f32 filter where it applies.
    pub(super) fn new(metric: Metric) -> Self {
        Self {
            metric,
            filter: metric.siroh32(),
        }
    }

    /// The pricer without the filter: every plane priced in f64 (what the filter must agree
    /// with; the tests compare the two).
    pub(super) fn without_filter(metric: Metric) -> Self {
        Self {
            metric,
            filter: None,
        }
    }
}

impl Pricer for SirohPricer {
    type Acc = SirohBox;
    const EMPTY: SirohBox = SirohBox::EMPTY;
    #[inline(always)]
    fn prep(&self, b: &Bx) -> SirohBox {
        self.metric.siroh_prepare(b.min, b.max)
    }
    #[inline(always)]
    fn join(a: SirohBox, b: SirohBox) -> SirohBox {
        a.union(b)
    }
    #[inline(always)]
    fn p(&self, a: &SirohBox) -> f64 {
        self.metric.siroh_p(a)
    }
    #[inline(always)]
    fn side_ps(&self, a: &SirohBox, b: &SirohBox) -> (f64, f64) {
        self.metric.siroh_p2(a, b)
    }
    #[inline(always)]
    fn side_costs(&self, a: &SirohBox, b: &SirohBox, n_a: u32, n_b: u32) -> (f64, f64) {
        let (pa, pb) = self.side_ps(a, b);
        (pa * f64::from(n_a), pb * f64::from(n_b))
    }
    #[inline(always)]
    fn filter(&self) -> Option<&Siroh32> {
        self.filter.as_ref()
    }
}

/// Any other metric (exact, fitted): boxes, joined by union and priced by a function of the box
/// (for the exact metric [`Metric::visit_probability`], for the fitted one
/// [`RayField::p_inside`](super::rayfield::RayField::p_inside): the builder's boxes lie inside the
/// scene box).
#[derive(Clone, Copy)]
pub(super) struct BoxPricer<F>(pub(super) F);

impl<F: Fn(&Bx) -> f64 + Copy + Send + Sync> Pricer for BoxPricer<F> {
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
        (self.0)(a)
    }
}

/// [`BoxPricer`] over [`Metric::visit_probability`].
pub(super) fn any_pricer(metric: Metric) -> BoxPricer<impl Fn(&Bx) -> f64 + Copy + Send + Sync> {
    BoxPricer(move |b: &Bx| metric.visit_probability(&b.aabb()))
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
        let siroh = SirohPricer::new(Metric::new(Heuristic::Siroh, &scene));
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
