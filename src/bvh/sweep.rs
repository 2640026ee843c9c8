//! Full sweep split search: every boundary between centroid-sorted primitives on all three axes.

use std::ops::Range;

use glam::Vec3;

use super::pricer::{best_plane, Pricer};
use super::topdown::{Bx, Prim, Split, SplitSearcher, TopDown};
use crate::geom::Aabb;

/// Full sweep: the primitives sorted by centroid once per axis (ties by index), kept sorted in every
/// node's range by a stable partition of the two axes not split on. Every primitive is prepared for
/// the pricer once per build.
pub(super) struct Sweep<P: Pricer> {
    pricer: P,
    pub(super) order: [Vec<u32>; 3],
    /// Prepared primitive boxes.
    prep: Vec<P::Acc>,
    /// Per plane, the right side's term of its cost (see [`best_plane`]).
    right: Vec<f64>,
    goes_left: Vec<bool>,
    tmp: Vec<u32>,
}

impl<P: Pricer> Sweep<P> {
    pub(super) fn new(pricer: P, prims: &[Prim]) -> Self {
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
