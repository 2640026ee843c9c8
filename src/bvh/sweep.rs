//! Full sweep split search: every boundary between centroid-sorted primitives on all three axes.

use std::ops::Range;

use std::sync::atomic::{AtomicBool, Ordering::Relaxed};

use glam::Vec3;
use rayon::prelude::*;

use super::pricer::{best_plane, plane_costs, Pricer};
use super::topdown::{Bx, NodeP, Prim, Split, SplitSearcher, TopDown};
use crate::geom::Aabb;

/// What every [`Sweep`] of one build shares: the primitives sorted by centroid once per axis (ties
/// by index), every primitive prepared for the pricer once per build, and each primitive's side
/// of the split being applied.
pub(super) struct SweepData<A> {
    pub(super) order: [Vec<u32>; 3],
    prep: Vec<A>,
    /// Written and read only for the primitives of the range being split, which no other
    /// searcher touches (atomics only so that searchers of disjoint ranges can share it).
    goes_left: Vec<AtomicBool>,
}

impl<A: Copy + Send + Sync> SweepData<A> {
    pub(super) fn new<P: Pricer<Acc = A>>(pricer: &P, prims: &[Prim]) -> Self {
        // Sorted by centroid (`f32::total_cmp`), ties by index: as one u64 key per primitive,
        // the centroid's bits mapped to an unsigned integer of the same order above the index,
        // so the sort compares plain integers (all distinct: any sort gives the same order).
        let order = [0, 1, 2].map(|ax| {
            let mut keys: Vec<u64> = prims
                .par_iter()
                .enumerate()
                .map(|(i, p)| (u64::from(total_order_key(p.c()[ax])) << 32) | i as u64)
                .collect();
            keys.par_sort_unstable();
            keys.par_iter().map(|&k| k as u32).collect::<Vec<u32>>()
        });
        let prep = prims.par_iter().map(|p| pricer.prep(&p.b)).collect();
        Self {
            order,
            prep,
            goes_left: (0..prims.len()).map(|_| AtomicBool::new(false)).collect(),
        }
    }
}

/// Full sweep over one range of the primitive order (positions `offset..`), kept sorted per axis
/// by a stable partition of the two axes not split on.
pub(super) struct Sweep<'a, P: Pricer> {
    pricer: P,
    order: [&'a mut [u32]; 3],
    offset: usize,
    prep: &'a [P::Acc],
    goes_left: &'a [AtomicBool],
    /// Per plane, the right side's term of its cost (see [`best_plane`]).
    right: Vec<f64>,
    tmp: Vec<u32>,
}

impl<'a, P: Pricer> Sweep<'a, P> {
    /// A searcher over every primitive of `data`.
    pub(super) fn over(pricer: P, data: &'a mut SweepData<P::Acc>) -> Self {
        let [a, b, c] = &mut data.order;
        Self::part(pricer, [a, b, c], 0, &data.prep, &data.goes_left)
    }

    fn part(
        pricer: P,
        order: [&'a mut [u32]; 3],
        offset: usize,
        prep: &'a [P::Acc],
        goes_left: &'a [AtomicBool],
    ) -> Self {
        let n = order[0].len();
        Self {
            pricer,
            order,
            offset,
            prep,
            goes_left,
            right: vec![0.0; n],
            tmp: Vec::with_capacity(n),
        }
    }

    /// Positions `r` in the orders.
    #[inline(always)]
    fn local(&self, r: Range<usize>) -> Range<usize> {
        r.start - self.offset..r.end - self.offset
    }
}

impl<P: Pricer> Sweep<'_, P> {
    /// The split of a node (positions `range` of the orders) re-priced under the exact metric
    /// ([`super::hybrid`]), as the binned search's: every plane's SIROH cost, then exact costs in
    /// increasing SIROH cost while a plane could still beat the best exact cost (no cap: see
    /// [`super::hybrid::MAX_PLANES`]); the best by exact cost, scaled to the node's SIROH p
    /// (`p_s`) for the leaf decision.
    fn find_exact(
        &mut self,
        h: &super::hybrid::Hybrid,
        base: &TopDown,
        range: Range<usize>,
        bounds: &Bx,
        p_s: f64,
    ) -> Option<Split> {
        let n = range.len();
        let (ct, ci) = (base.cfg.ct, base.cfg.ci);
        // (SIROH cost, axis, primitives on the left) of every plane.
        let mut planes: Vec<(f64, usize, usize)> = Vec::with_capacity(3 * n);
        for ax in 0..3 {
            let ord = &self.order[ax][range.clone()];
            let prep = self.prep;
            plane_costs(
                &self.pricer,
                n,
                |i| prep[ord[i] as usize],
                |_| 1,
                &mut self.right,
                (p_s * ct, ci),
                |j, c| planes.push((c, ax, j + 1)),
            );
        }
        let p_e = h.p(bounds);
        let order = &self.order;
        let union = |s: &[u32]| {
            s.iter()
                .fold(Bx::EMPTY, |a, &p| a.union(base.prims[p as usize].b))
        };
        // Per axis, built when first needed: the union of the first k·BLOCK primitives and of
        // those from k·BLOCK on, so that a side's box is one of them joined with fewer than
        // BLOCK primitives' (unions are exact: the same box as one fold over the side).
        const BLOCK: usize = 64;
        let mut blocks: [Option<(Vec<Bx>, Vec<Bx>)>; 3] = [None, None, None];
        let best = super::hybrid::choose(h, &mut planes, usize::MAX, |ax, pos| {
            let ord = &order[ax][range.clone()];
            let (pre, suf) = blocks[ax].get_or_insert_with(|| {
                let k = n.div_ceil(BLOCK);
                let mut pre = vec![Bx::EMPTY; k + 1];
                let mut suf = vec![Bx::EMPTY; k + 1];
                for i in 0..k {
                    pre[i + 1] = pre[i].union(union(&ord[i * BLOCK..((i + 1) * BLOCK).min(n)]));
                }
                for i in (0..k).rev() {
                    suf[i] = suf[i + 1].union(union(&ord[i * BLOCK..((i + 1) * BLOCK).min(n)]));
                }
                (pre, suf)
            });
            let (lo_k, hi_k) = (pos / BLOCK, pos.div_ceil(BLOCK));
            let l = pre[lo_k].union(union(&ord[lo_k * BLOCK..pos]));
            let r = union(&ord[pos..(hi_k * BLOCK).min(n)]).union(suf[hi_k]);
            let c_e = p_e * ct + ci * (h.p(&l) * pos as f64 + h.p(&r) * (n - pos) as f64);
            (c_e, l, r)
        });
        let (c_e, axis, pos, l, r) = best?;
        let cost = super::hybrid::in_siroh_units(c_e, p_s, p_e);
        Some(Split::new(cost, axis, pos, l, r))
    }
}

impl<P: Pricer> SplitSearcher for Sweep<'_, P> {
    type Fork<'b>
        = Sweep<'b, P>
    where
        Self: 'b;

    fn find(
        &mut self,
        base: &TopDown,
        range: Range<usize>,
        bounds: &Bx,
        _cb: Bx,
        p_parent: NodeP,
    ) -> Option<Split> {
        let p_parent = p_parent.exact_or(|| self.p(bounds));
        let n = range.len();
        let range = self.local(range);
        let pricer = self.pricer;
        if let Some(h) = pricer.hybrid() {
            if h.applies(p_parent, n) {
                return self.find_exact(h, base, range, bounds, p_parent);
            }
        }
        let mut best: Option<(usize, usize)> = None;
        let mut best_cost = f64::INFINITY;
        let (base_cost, ci) = (p_parent * base.cfg.ct, base.cfg.ci);
        for ax in 0..3 {
            let ord = &self.order[ax][range.clone()];
            let prep = self.prep;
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
        Some(Split::new(
            best_cost,
            axis,
            pos,
            union(&ord[..pos]),
            union(&ord[pos..]),
        ))
    }

    fn apply(&mut self, _base: &TopDown, range: Range<usize>, split: &mut Split) -> usize {
        let mid = range.start + split.pos;
        let range = self.local(range);
        let m = range.start + split.pos;
        let goes_left = self.goes_left;
        for &p in &self.order[split.axis][range.start..m] {
            goes_left[p as usize].store(true, Relaxed);
        }
        for &p in &self.order[split.axis][m..range.end] {
            goes_left[p as usize].store(false, Relaxed);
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
                if goes_left[p as usize].load(Relaxed) {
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
        let pos = range.len() / 2;
        let range = self.local(range);
        let c = |ax: usize, i: usize| base.prims[self.order[ax][i] as usize].c()[ax];
        let last = range.end - 1;
        let ext = Vec3::new(
            c(0, last) - c(0, range.start),
            c(1, last) - c(1, range.start),
            c(2, last) - c(2, range.start),
        );
        let axis = Aabb::new(Vec3::ZERO, ext).longest_axis();
        let m = range.start + pos;
        let ord = &self.order[axis];
        let left = (range.start..m).fold(Bx::EMPTY, |a, i| a.union(base.prims[ord[i] as usize].b));
        let right = (m..range.end).fold(Bx::EMPTY, |a, i| a.union(base.prims[ord[i] as usize].b));
        Split {
            is_median: true,
            ..Split::new(f64::INFINITY, axis, pos, left, right)
        }
    }

    fn prim(&self, i: usize) -> u32 {
        self.order[0][i - self.offset]
    }

    #[inline(always)]
    fn p(&self, b: &Bx) -> f64 {
        self.pricer.p(&self.pricer.prep(b))
    }

    fn fork(&mut self, range: Range<usize>, mid: usize) -> (Sweep<'_, P>, Sweep<'_, P>) {
        let r = self.local(range.clone());
        let m = mid - range.start;
        let [a, b, c] = &mut self.order;
        let (a0, a1) = a[r.clone()].split_at_mut(m);
        let (b0, b1) = b[r.clone()].split_at_mut(m);
        let (c0, c1) = c[r].split_at_mut(m);
        (
            Sweep::part(
                self.pricer,
                [a0, b0, c0],
                range.start,
                self.prep,
                self.goes_left,
            ),
            Sweep::part(self.pricer, [a1, b1, c1], mid, self.prep, self.goes_left),
        )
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
