//! The exact metric where it could change a decision ("exact where needed", issue 15 part 3): the
//! binned search prices every plane under SIROH, its closed-form approximation (hundreds of times
//! cheaper), and re-prices planes under the exact metric only where the two could rank the best
//! planes differently.
//!
//! At a node whose share of the tree's cost can matter — its SIROH leaf cost `p·n` at least
//! [`MIN_SHARE`] of the root's, `n` the whole scene's primitive count — the planes are taken in
//! increasing SIROH cost `c_s`: the SIROH-best is priced exactly (`c_e`, the node's own p exact
//! too), and so is each next plane while it could still beat the best exact cost found, `c_s·ρ <
//! c_e*`, with `ρ` the smallest ratio `c_e / c_s` seen at the node so far less [`SLACK`] (SIROH's
//! error relative to the exact metric, measured where it matters: at this node, on its own
//! candidates; across a node's candidates it varies far less than SIROH's −9 … +16 % error over
//! arbitrary boxes). The node takes the best plane by exact cost. Below (nodes deep in the tree,
//! whose share of the cost is small), the node is SIROH's. The root's neighbourhood is always
//! re-priced (its nodes have the largest `p·n`).
//!
//! The leaf-or-split decision compares the split cost with `p·n·C_I` in the node's own
//! probability: a re-priced node's exact split cost is scaled by `p_SIROH / p_exact` of the node,
//! which makes that comparison the exact metric's own. The build counts the nodes re-priced and
//! the exact evaluations ([`ExactPricing`]).

use std::sync::atomic::{AtomicU64, Ordering};

use serde::{Deserialize, Serialize};

use super::metric::Metric;
use super::pricer::{Pricer, SirohPricer};
use super::topdown::Bx;
use crate::bvh::metric::SirohBox;

/// Nodes whose SIROH leaf cost `p·n` is below this fraction of the root's (the scene's primitive
/// count) are SIROH's alone.
pub const MIN_SHARE: f64 = 1e-4;

/// How far below the smallest exact-to-SIROH cost ratio seen at a node another plane's ratio is
/// assumed possible (relative).
pub const SLACK: f64 = 0.03;

/// Most planes a node of the binned search prices exactly (a bound on the work; its nodes price
/// about three). The sweep search takes no such bound: its neighbouring planes differ by one
/// primitive, so that hundreds lie within [`SLACK`] of the best (measured on Sponza: capped at 32
/// its tree was 0.77 % dearer than the all-exact sweep's; uncapped, it is as cheap, 40× faster).
pub const MAX_PLANES: usize = 32;

/// How much exact pricing a build did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ExactPricing {
    /// Nodes whose planes were (partly) priced under the exact metric.
    pub nodes: u64,
    /// Exact visit-probability evaluations (node and side boxes).
    pub evaluations: u64,
}

/// The counters behind [`ExactPricing`], shared by a build's tasks.
#[derive(Default)]
pub(super) struct ExactTally {
    nodes: AtomicU64,
    evaluations: AtomicU64,
}

impl ExactTally {
    pub(super) fn add(&self, evaluations: u64) {
        self.nodes.fetch_add(1, Ordering::Relaxed);
        self.evaluations.fetch_add(evaluations, Ordering::Relaxed);
    }

    pub(super) fn get(&self) -> ExactPricing {
        ExactPricing {
            nodes: self.nodes.load(Ordering::Relaxed),
            evaluations: self.evaluations.load(Ordering::Relaxed),
        }
    }
}

/// What the binned search needs to re-price a node's planes exactly.
#[derive(Clone, Copy)]
pub(super) struct Hybrid<'a> {
    /// The exact metric of the scene.
    pub(super) exact: Metric,
    /// The scene's primitive count (the root's leaf cost per unit p).
    pub(super) total: f64,
    pub(super) tally: &'a ExactTally,
}

impl Hybrid<'_> {
    /// Whether a node of `n` primitives and SIROH visit probability `p` is re-priced.
    #[inline]
    pub(super) fn applies(&self, p: f64, n: usize) -> bool {
        p * n as f64 >= MIN_SHARE * self.total
    }

    /// The exact visit probability of a box.
    #[inline]
    pub(super) fn p(&self, b: &Bx) -> f64 {
        self.exact.visit_probability(&b.aabb())
    }
}

/// The planes taken in increasing SIROH cost (`planes`: `(SIROH cost, axis, position)`; ties in
/// their given order): each priced exactly by `exact(axis, position)` — `(exact cost, left box,
/// right box)`, two exact evaluations — while it could still beat the best exact cost found
/// (module docs), at most `cap` of them; the best by exact cost. Counts the node and its
/// evaluations (one more for the node's own p, which the caller evaluated).
pub(super) fn choose(
    h: &Hybrid,
    planes: &mut [(f64, usize, usize)],
    cap: usize,
    mut exact: impl FnMut(usize, usize) -> (f64, Bx, Bx),
) -> Option<(f64, usize, usize, Bx, Bx)> {
    // Sorted lazily: the first `HEAD` planes, then (rarely) the rest.
    const HEAD: usize = 2 * MAX_PLANES;
    let by_cost = |a: &(f64, usize, usize), b: &(f64, usize, usize)| {
        a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2))
    };
    let head = planes.len().min(HEAD);
    if planes.len() > HEAD {
        planes.select_nth_unstable_by(HEAD, by_cost);
    }
    planes[..head].sort_unstable_by(by_cost);
    let mut evaluations = 1u64;
    let mut rho = f64::INFINITY;
    let mut best: Option<(f64, usize, usize, Bx, Bx)> = None;
    let mut i = 0;
    while i < planes.len() {
        if i == head {
            planes[head..].sort_unstable_by(by_cost);
        }
        let (c_s, ax, pos) = planes[i];
        i += 1;
        if let Some((c_best, ..)) = best {
            if c_s * rho * (1.0 - SLACK) >= c_best || i > cap {
                break;
            }
        }
        let (c_e, l, r) = exact(ax, pos);
        evaluations += 2;
        rho = rho.min(c_e / c_s);
        if best.is_none_or(|(c, ..)| c_e < c) {
            best = Some((c_e, ax, pos, l, r));
        }
    }
    h.tally.add(evaluations);
    best
}

/// A re-priced node's exact split cost `c_e` in the units of its SIROH probability `p_s` (`p_e`
/// its exact one), so that the leaf decision `cost < p_s·n·C_I` is the exact metric's
/// `c_e < p_e·n·C_I` (module docs).
pub(super) fn in_siroh_units(c_e: f64, p_s: f64, p_e: f64) -> f64 {
    if p_e > 0.0 {
        c_e * (p_s / p_e)
    } else {
        c_e
    }
}

/// SIROH's pricer (every plane in f64, no f32 filter) with the exact re-pricing of [`Hybrid`].
#[derive(Clone, Copy)]
pub(super) struct HybridPricer<'a> {
    pub(super) siroh: SirohPricer,
    pub(super) hybrid: Hybrid<'a>,
}

impl Pricer for HybridPricer<'_> {
    type Acc = SirohBox;
    const EMPTY: SirohBox = SirohBox::EMPTY;
    #[inline(always)]
    fn prep(&self, b: &Bx) -> SirohBox {
        self.siroh.prep(b)
    }
    #[inline(always)]
    fn join(a: SirohBox, b: SirohBox) -> SirohBox {
        a.union(b)
    }
    #[inline(always)]
    fn p(&self, a: &SirohBox) -> f64 {
        self.siroh.p(a)
    }
    #[inline(always)]
    fn side_ps(&self, a: &SirohBox, b: &SirohBox) -> (f64, f64) {
        self.siroh.side_ps(a, b)
    }
    #[inline(always)]
    fn side_costs(&self, a: &SirohBox, b: &SirohBox, n_a: u32, n_b: u32) -> (f64, f64) {
        self.siroh.side_costs(a, b, n_a, n_b)
    }
    #[inline(always)]
    fn hybrid(&self) -> Option<&Hybrid<'_>> {
        Some(&self.hybrid)
    }
}
