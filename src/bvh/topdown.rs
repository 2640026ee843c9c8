//! The shared top-down driver: one base ([`build`]) that checks the input, decides leaf or split,
//! enforces the depth cap and records nodes, over the split searches ([`super::sweep`],
//! [`super::binned`]) that price every candidate with the same [`Metric`] through a
//! [`super::pricer::Pricer`].
//!
//! Split cost `C = p_P·C_T + p_L·N_L·C_I + p_R·N_R·C_I`, leaf cost `p_P·N_P·C_I` (SPEC §2), every p
//! relative to the scene box.

use std::mem::MaybeUninit;
use std::ops::Range;
use std::time::Instant;

use glam::{Vec3, Vec3A};
use rayon::prelude::*;

use super::binned::Binned;
use super::hybrid::{ExactTally, Hybrid, HybridPricer};
use super::metric::Metric;
use super::optimize::{optimize, Effort, OptimizeConfig, PassReport};
use super::pricer::{any_pricer, BoxPricer, Pricer, SahPricer, SirohPricer};
use super::sweep::{Sweep, SweepData};
use super::tree::{Bvh, BvhNode, NodeKind};
use super::{BuildConfig, BvhError, Heuristic, SplitSearch};
use crate::geom::{Aabb, Triangle};

/// Builds a tree over primitives given by their boxes (SPEC §2); each is split on its box centre.
///
/// Errors on an empty input, an empty or non-finite box (or one whose centre overflows), or a bad
/// configuration. In debug builds the result is checked with [`Bvh::validate`].
pub fn build(boxes: &[Aabb], cfg: &BuildConfig) -> Result<Bvh, BvhError> {
    build_with_progress(boxes, cfg, &mut |_| {})
}

/// [`build`], calling `on_pass` after every pass of the optimizer (when `cfg.optimize` is set).
pub fn build_with_progress(
    boxes: &[Aabb],
    cfg: &BuildConfig,
    on_pass: &mut dyn FnMut(&PassReport),
) -> Result<Bvh, BvhError> {
    check_input(boxes, cfg)?;
    if !cfg.optimize {
        return Ok(greedy(boxes, cfg, true));
    }
    match cfg.optimize_effort {
        Effort::Fast => return one_start(boxes, cfg, &OptimizeConfig::fast(), cfg.ct, on_pass),
        // C_T = 0: a split never costs more than the leaf it replaces, so the greedy tree
        // splits down to single primitives, on the planes the real C_T picks (C_T·p_P is the
        // same for every plane of a node).
        Effort::Single => return one_start(boxes, cfg, &OptimizeConfig::default(), 0.0, on_pass),
        Effort::Full => {}
    }
    // The optimizer is a local search, so where it starts matters: it starts from the metric's
    // own greedy tree and from the other closed-form metric's tree (greedy, optimized under that
    // metric), and keeps the cheaper result under the metric (the first of equals). The exact metric optimizes under SIROH, its
    // closed-form approximation hundreds of times cheaper to evaluate, and refines the cheaper
    // of the two under the exact metric itself.
    let own = match cfg.heuristic {
        Heuristic::Exact => Heuristic::Siroh,
        h => h,
    };
    let other = match own {
        Heuristic::Sah => Heuristic::Siroh,
        _ => Heuristic::Sah,
    };
    let t0 = Instant::now();
    let opt = OptimizeConfig::default();
    // The greedy starts are built with `cfg.lookahead`; the optimizer's own configurations,
    // which name the exact metric too, without.
    let greedy_cfg = *cfg;
    let cfg = &BuildConfig {
        lookahead: 0,
        ..*cfg
    };
    let mut best: Option<(f64, Bvh)> = None;
    for start in [own, other] {
        let g = greedy(
            boxes,
            &BuildConfig {
                heuristic: start,
                optimize: false,
                ..greedy_cfg
            },
            true,
        );
        // The other metric's start is first optimized under its own metric.
        let g = if start == own {
            g
        } else {
            let under = BuildConfig {
                heuristic: start,
                ..*cfg
            };
            optimize(&g, &under, &opt, on_pass)?.0
        };
        let under = BuildConfig {
            heuristic: own,
            ..*cfg
        };
        let (t, _) = optimize(&g, &under, &opt, on_pass)?;
        let c = t.cost(cfg.heuristic, cfg);
        if best.as_ref().is_none_or(|(b, _)| c < *b) {
            best = Some((c, t));
        }
    }
    // Iterated local search: the best tree, optimized under the other metric and then under the
    // metric again, leaves a local optimum the metric's own moves do not (measured on Sibenik:
    // optimizing the SIROH tree under SAH lowered its SIROH cost); repeated while it gains. SIROH
    // (and the exact metric, which searches under SIROH) is also kicked under the exact metric
    // where that is cheap (at most EXACT_KICK_PRIMS primitives): the exact metric's tree is the
    // SIROH search's result refined under the exact metric, which can lower its SIROH cost too
    // (the room, 0.06 %); SIROH then tries that move itself (tests/bvh_optimize.rs checks that no
    // other metric's optimized tree is cheaper under SIROH; it is not a proof: the exact metric's
    // own search accepts kicks by the exact cost, so its path can differ).
    // Not on a thin scene (smallest extent under EXACT_KICK_MIN_ASPECT of the largest: a floor, a
    // terrain), where the exact integrals of nodes spanning the thin axis cost ~10× more and a
    // kick pass took 19 s on an 1,800-triangle floor; the decision is the geometry's, so the tree
    // stays the same on any machine.
    let mut kicks = vec![other];
    let extent = boxes.iter().fold(Aabb::EMPTY, |a, b| a.union(*b)).extent();
    let thin = extent.min_element() < EXACT_KICK_MIN_ASPECT * extent.max_element();
    if own == Heuristic::Siroh && boxes.len() <= EXACT_KICK_PRIMS && !thin {
        kicks.push(Heuristic::Exact);
    }
    'rounds: for _ in 0..PERTURBATIONS {
        for &k in &kicks {
            let (c, t) = best.as_ref().expect("two starts");
            let o = BuildConfig {
                heuristic: k,
                ..*cfg
            };
            let under = BuildConfig {
                heuristic: own,
                ..*cfg
            };
            let kicked = optimize(t, &o, &opt, on_pass)?.0;
            let (t2, _) = optimize(&kicked, &under, &opt, on_pass)?;
            let c2 = t2.cost(cfg.heuristic, cfg);
            if c2 < *c {
                // Kept however small the gain; a new round only after a gain of at least the
                // optimizer's minimum per pass (else the round's remaining kicks are tried).
                let again = *c - c2 > opt.min_gain * c2.abs();
                best = Some((c2, t2));
                if again {
                    continue 'rounds;
                }
            }
        }
        break;
    }
    let (_, mut bvh) = best.expect("two starts");
    if own != cfg.heuristic {
        bvh = optimize(&bvh, cfg, &opt, on_pass)?.0;
    }
    bvh.config = greedy_cfg;
    // Everything: both starts' greedy builds and optimizations.
    bvh.build_ms = t0.elapsed().as_secs_f64() * 1e3;
    #[cfg(debug_assertions)]
    if let Err(e) = bvh.validate(boxes) {
        panic!("the optimizer produced an invalid tree: {e}");
    }
    Ok(bvh)
}

/// [`Effort::Fast`] and [`Effort::Single`]: the metric's own greedy tree (built with traversal
/// cost `greedy_ct`) optimized once with `opt` under the real costs (the exact metric: under
/// SIROH, then under the exact metric itself).
fn one_start(
    boxes: &[Aabb],
    cfg: &BuildConfig,
    opt: &OptimizeConfig,
    greedy_ct: f64,
    on_pass: &mut dyn FnMut(&PassReport),
) -> Result<Bvh, BvhError> {
    let t0 = Instant::now();
    let own = match cfg.heuristic {
        Heuristic::Exact => Heuristic::Siroh,
        h => h,
    };
    let g = greedy(
        boxes,
        &BuildConfig {
            heuristic: own,
            optimize: false,
            ct: greedy_ct,
            ..*cfg
        },
        true,
    );
    let under = BuildConfig {
        heuristic: own,
        lookahead: 0,
        ..*cfg
    };
    let mut bvh = optimize(&g, &under, opt, on_pass)?.0;
    if own != cfg.heuristic {
        let exact = BuildConfig {
            lookahead: 0,
            ..*cfg
        };
        bvh = optimize(&bvh, &exact, opt, on_pass)?.0;
    }
    bvh.config = *cfg;
    bvh.build_ms = t0.elapsed().as_secs_f64() * 1e3;
    #[cfg(debug_assertions)]
    if let Err(e) = bvh.validate(boxes) {
        panic!("the optimizer produced an invalid tree: {e}");
    }
    Ok(bvh)
}

/// The input checks of [`build`].
fn check_input(boxes: &[Aabb], cfg: &BuildConfig) -> Result<(), BvhError> {
    check_config(boxes.len(), cfg)?;
    for (i, b) in boxes.iter().enumerate() {
        check_prim(i, b, b.center())?;
    }
    Ok(())
}

/// The checks of [`build`] that need only the configuration and the primitive count `n`.
fn check_config(n: usize, cfg: &BuildConfig) -> Result<(), BvhError> {
    cfg.check()?;
    if cfg.heuristic == Heuristic::Rays && cfg.rays.is_none() {
        return Err(BvhError::NoRayField);
    }
    if n == 0 {
        return Err(BvhError::Empty);
    }
    if n >= crate::constants::LEAF_BIT as usize {
        return Err(BvhError::TooMany(n));
    }
    Ok(())
}

/// Most rounds of the optimizer's iterated local search (see [`build_with_progress`]).
const PERTURBATIONS: usize = 3;

/// Largest input whose SIROH optimization is also kicked under the exact metric (its boxes are
/// priced by solid-angle integrals, hundreds of times SIROH's cost; at this size a pass takes
/// well under a second).
const EXACT_KICK_PRIMS: usize = 5000;

/// Smallest ratio of the scene's smallest to its largest extent at which the SIROH optimization
/// is kicked under the exact metric (see [`EXACT_KICK_PRIMS`]): thinner scenes (floors, terrains)
/// are not. A 30 × 30 floor of 1,800 triangles took 19.3 s with the kick (of which the exact pass
/// 19.0 s; 12 s at relief 1e-3 of its size), 0.03 s without; a terrain of relief 1/10 of its size
/// takes 1.5 s with it.
const EXACT_KICK_MIN_ASPECT: f32 = 1e-2;

/// [`build`] of the greedy tree (`cfg.optimize` ignored) with every SIROH plane priced in f64,
/// not through the binned search's f32 filter ([`super::filter`]): the reference the filtered
/// build must equal bit for bit (tests and `examples/build_bench --check-filter` compare them).
#[doc(hidden)]
pub fn build_unfiltered(boxes: &[Aabb], cfg: &BuildConfig) -> Result<Bvh, BvhError> {
    check_input(boxes, cfg)?;
    Ok(greedy(boxes, cfg, false))
}

/// The greedy top-down tree of `cfg` (the input already checked), built on the calling thread's
/// rayon pool (see [`FORK_SIDE`]: the same tree for any number of threads); `filter`: whether
/// SIROH's binned search uses its f32 filter (the same tree either way).
fn greedy(boxes: &[Aabb], cfg: &BuildConfig, filter: bool) -> Bvh {
    let start = Instant::now();
    let prims: Vec<Prim> = boxes.par_iter().map(|b| Prim { b: Bx::from(b) }).collect();
    greedy_prims(prims, cfg, filter, start)
}

/// [`greedy`] over the primitive records (checked), the build having started at `start`.
fn greedy_prims(prims: Vec<Prim>, cfg: &BuildConfig, filter: bool, start: Instant) -> Bvh {
    let scene = bounds_of(&prims);
    if cfg.lookahead == 0 {
        return greedy_in(prims, &scene, &scene, cfg, filter, start);
    }
    let (nodes, prim_order) = super::lookahead::build(&prims, &scene, cfg, cfg.lookahead, filter);
    let bvh = Bvh {
        nodes,
        prim_order,
        scene,
        config: *cfg,
        build_ms: start.elapsed().as_secs_f64() * 1e3,
        optimize: Vec::new(),
        exact_pricing: None,
    };
    #[cfg(debug_assertions)]
    {
        let boxes: Vec<Aabb> = prims.iter().map(|p| p.b.aabb()).collect();
        if let Err(e) = bvh.validate(&boxes) {
            panic!("the lookahead build produced an invalid tree: {e}");
        }
    }
    bvh
}

/// The box of the records.
pub(super) fn bounds_of(prims: &[Prim]) -> Aabb {
    prims
        .par_iter()
        .fold(|| Bx::EMPTY, |a, p| a.union(p.b))
        .reduce(|| Bx::EMPTY, Bx::union)
        .aabb()
}

/// The greedy tree over `prims` (checked; `root` their box), every visit probability relative to
/// `scene` (which contains them: for a subset of a scene's primitives, the scene's box).
pub(super) fn greedy_in(
    prims: Vec<Prim>,
    scene: &Aabb,
    root: &Aabb,
    cfg: &BuildConfig,
    filter: bool,
    start: Instant,
) -> Bvh {
    let (scene, root) = (*scene, *root);
    let metric = Metric::for_config(cfg, &scene);
    let base = TopDown { prims: &prims, cfg };
    let tally = ExactTally::default();
    let (nodes, prim_order) = match cfg.heuristic {
        // A scene of zero area gives every box p = 1 under SAH, which the general pricer does.
        Heuristic::Sah => match metric.sah_inv_area() {
            Some(inv_area) => search(&base, SahPricer { metric, inv_area }, &root),
            None => search(&base, any_pricer(metric), &root),
        },
        Heuristic::Siroh if filter => search(&base, SirohPricer::new(metric), &root),
        Heuristic::Siroh => search(&base, SirohPricer::without_filter(metric), &root),
        Heuristic::Exact if !cfg.exact_everywhere => {
            let siroh = Metric::new(Heuristic::Siroh, &scene);
            let hybrid = Hybrid {
                exact: metric,
                total: prims.len() as f64,
                tally: &tally,
            };
            let pricer = HybridPricer {
                siroh: SirohPricer::without_filter(siroh),
                hybrid,
            };
            search(&base, pricer, &root)
        }
        Heuristic::Exact => search(&base, any_pricer(metric), &root),
        Heuristic::Rays => match metric.rays_field() {
            Some(f) => search(
                &base,
                BoxPricer(move |b: &Bx| {
                    f.p_inside(Vec3::from(b.min).as_dvec3(), Vec3::from(b.max).as_dvec3())
                }),
                &root,
            ),
            None => search(&base, any_pricer(metric), &root),
        },
    };
    // The records are not needed to compact the nodes: freed first, they are not resident
    // beside the nodes' compaction, which touches slots the build left untouched (on 16 M
    // triangles the end of the build was the process's peak).
    #[cfg(debug_assertions)]
    let boxes: Vec<Aabb> = prims.iter().map(|p| p.b.aabb()).collect();
    drop(prims);
    let nodes = nodes.finish();
    let build_ms = start.elapsed().as_secs_f64() * 1e3;
    let bvh = Bvh {
        nodes,
        prim_order,
        scene,
        config: *cfg,
        build_ms,
        optimize: Vec::new(),
        exact_pricing: (cfg.heuristic == Heuristic::Exact && !cfg.exact_everywhere)
            .then(|| tally.get()),
    };
    // A subset's tree is checked as a tree of its own box (`validate` wants the root's box to be
    // the scene's).
    #[cfg(debug_assertions)]
    let bvh = {
        let mut bvh = bvh;
        bvh.scene = root;
        if let Err(e) = bvh.validate(&boxes) {
            panic!("BVH builder produced an invalid tree: {e}");
        }
        bvh.scene = scene;
        bvh
    };
    bvh
}

/// The node slots of a finished search: a subtree over m primitives was given 2m − 1 slots
/// and wrote the first of them, in preorder (see [`TopDown::node`]); [`Slots::finish`] moves
/// the nodes to the front.
struct Slots(Vec<BvhNode>);

impl Slots {
    /// The nodes, compacted: root first, in preorder, the vector's spare capacity released.
    fn finish(self) -> Vec<BvhNode> {
        let mut nodes = self.0;
        let cap = nodes.capacity();
        let count = compact(&mut nodes.spare_capacity_mut()[..cap]);
        // SAFETY: `compact` initialised the first `count` slots (count ≤ capacity).
        unsafe { nodes.set_len(count) };
        nodes.shrink_to_fit();
        nodes
    }
}

/// The split search of `base.cfg` with pricer `pr`, from the root (box `root`); returns the node
/// slots (to be compacted) and the primitive order.
fn search<P: Pricer>(base: &TopDown, pr: P, root: &Aabb) -> (Slots, Vec<u32>) {
    let n = base.prims.len();
    // A subtree over m primitives has at most 2m − 1 nodes: each gets that many slots (see
    // `TopDown::node`), reserved here but only written (and so only resident) where used.
    let mut nodes: Vec<BvhNode> = Vec::with_capacity(2 * n - 1);
    let slots = &mut nodes.spare_capacity_mut()[..2 * n - 1];
    let order = match base.cfg.split {
        SplitSearch::Sweep => {
            let mut data = SweepData::new(&pr, base.prims);
            let mut s = Sweep::over(pr, &mut data);
            base.node(&mut s, slots, 0, 0..n, Bx::from(root), Bx::EMPTY, None, 0);
            let [order, _, _] = data.order;
            order
        }
        SplitSearch::Binned { bins } => {
            let mut idx: Vec<u32> = (0..n as u32).collect();
            let cb = base
                .prims
                .par_iter()
                .fold(|| Bx::EMPTY, |b, p| b.grow(p.c()))
                .reduce(|| Bx::EMPTY, Bx::union);
            let mut s = Binned::new(pr, &mut idx, 0, bins as usize);
            base.node(&mut s, slots, 0, 0..n, Bx::from(root), cb, None, 0);
            idx
        }
    };
    (Slots(nodes), order)
}

/// Moves the nodes reachable from slot 0 to the front of `slots` in preorder (their slots are in
/// preorder already, with gaps), rewriting child indices; returns their number. Every node's new
/// index is its rank in preorder, at most its slot, and nodes are taken in slot order, so each is
/// read before anything is written over it.
fn compact(slots: &mut [MaybeUninit<BvhNode>]) -> usize {
    // (slot of a right child still to move, new index of its parent).
    let mut pending: Vec<(usize, usize)> = Vec::new();
    let mut next = 0usize;
    let mut at = Some((0usize, None::<usize>));
    while let Some((old, parent)) = at {
        // SAFETY: `TopDown::node` wrote every slot reachable from the root, and the slots before
        // `next` hold moved nodes only (next ≤ old: see above), so slot `old` still holds its node.
        let node = unsafe { slots[old].assume_init_read() };
        let new = next;
        next += 1;
        if let Some(p) = parent {
            // SAFETY: slot p < new was written in this pass.
            let pn = unsafe { slots[p].assume_init_mut() };
            if let NodeKind::Inner { left, .. } = pn.kind {
                pn.kind = NodeKind::Inner {
                    left,
                    right: new as u32,
                };
            }
        }
        match node.kind {
            NodeKind::Inner { left, right } => {
                debug_assert_eq!(left as usize, old + 1);
                slots[new].write(BvhNode {
                    bounds: node.bounds,
                    kind: NodeKind::Inner {
                        left: new as u32 + 1,
                        right: u32::MAX,
                    },
                });
                pending.push((right as usize, new));
                at = Some((left as usize, None));
            }
            NodeKind::Leaf { .. } => {
                slots[new].write(node);
                at = pending.pop().map(|(o, p)| (o, Some(p)));
            }
        }
    }
    next
}

/// [`build`] over the triangles' boxes, the same tree; a triangle with a non-finite vertex is an
/// error (its box alone would hide a NaN vertex: min/max skip NaN). Without the optimizer the
/// builder's records are made from the triangles directly, with no array of boxes beside them
/// (on millions of triangles that is 24 bytes per triangle less at the peak).
pub fn build_triangles(tris: &[Triangle], cfg: &BuildConfig) -> Result<Bvh, BvhError> {
    check_config(tris.len(), cfg)?;
    for (i, t) in tris.iter().enumerate() {
        check_prim(i, &t.bounds(), t.center())?;
    }
    if cfg.optimize {
        let boxes: Vec<Aabb> = tris.iter().map(Triangle::bounds).collect();
        return build(&boxes, cfg);
    }
    let start = Instant::now();
    let prims: Vec<Prim> = tris
        .par_iter()
        .map(|t| Prim {
            b: Bx::from(&t.bounds()),
        })
        .collect();
    Ok(greedy_prims(prims, cfg, true, start))
}

/// Primitive `index` is usable when its box is non-empty and finite and its centre `c` (the box's
/// `(min + max) / 2`; NaN for a triangle with a non-finite vertex) is finite; else the error
/// naming it.
fn check_prim(index: usize, b: &Aabb, c: Vec3) -> Result<(), BvhError> {
    if b.is_empty() || !b.min.is_finite() || !b.max.is_finite() || !c.is_finite() {
        return Err(BvhError::BadPrimitive {
            index,
            bounds: format!(
                "{}..{}",
                crate::text::point(b.min.to_array()),
                crate::text::point(b.max.to_array())
            ),
            centroid: crate::text::point(c.to_array()),
        });
    }
    Ok(())
}

/// One primitive as the builder sees it: its box; the point it is split on is the box centre.
#[derive(Clone, Copy, Debug)]
pub(super) struct Prim {
    pub(super) b: Bx,
}

impl Prim {
    /// The split point: the box centre, `(min + max) / 2` (the input check guarantees it finite,
    /// hence inside the box).
    #[inline(always)]
    pub(super) fn c(&self) -> Vec3A {
        (self.b.min + self.b.max) * 0.5
    }
}

/// The builder's internal box: SIMD-friendly corners (glam's 16-byte `Vec3A`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Bx {
    pub(super) min: Vec3A,
    pub(super) max: Vec3A,
}

impl Bx {
    pub(super) const EMPTY: Bx = Bx {
        min: Vec3A::splat(f32::INFINITY),
        max: Vec3A::splat(f32::NEG_INFINITY),
    };

    #[inline(always)]
    pub(super) fn union(self, o: Bx) -> Bx {
        Bx {
            min: self.min.min(o.min),
            max: self.max.max(o.max),
        }
    }

    #[inline(always)]
    pub(super) fn grow(self, p: Vec3A) -> Bx {
        Bx {
            min: self.min.min(p),
            max: self.max.max(p),
        }
    }

    #[inline(always)]
    pub(super) fn aabb(&self) -> Aabb {
        Aabb::new(Vec3::from(self.min), Vec3::from(self.max))
    }

    pub(super) fn longest_axis(&self) -> usize {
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

/// A node's visit probability, as its parent's search left it: the exact value
/// ([`SplitSearcher::p`] of its box), or bounds on it (from the binned SIROH search's f32 filter,
/// [`super::filter`]), which the node's own search and leaf decision use unless they cannot
/// decide without the exact value.
#[derive(Clone, Copy, Debug)]
pub(super) enum NodeP {
    Exact(f64),
    /// `lo ≤ p ≤ hi` for the exact value p; `mid` an estimate of it.
    Bounds {
        lo: f64,
        mid: f64,
        hi: f64,
    },
}

impl NodeP {
    /// The exact value, `exact()` where only bounds are known.
    #[inline(always)]
    pub(super) fn exact_or(self, exact: impl FnOnce() -> f64) -> f64 {
        match self {
            NodeP::Exact(p) => p,
            NodeP::Bounds { .. } => exact(),
        }
    }

    /// Lower and upper bounds on the exact value.
    #[inline(always)]
    pub(super) fn range(self) -> (f64, f64) {
        match self {
            NodeP::Exact(p) => (p, p),
            NodeP::Bounds { lo, hi, .. } => (lo, hi),
        }
    }
}

/// A chosen split: the node's primitives in `range` are partitioned so that
/// `range.start..mid` go left.
pub(super) struct Split {
    /// Split cost (unused for forced splits, and where `cost_bounds` is set).
    pub(super) cost: f64,
    /// Bounds on the split cost where the search did not compute it exactly (the binned SIROH
    /// search's f32 filter); [`SplitSearcher::exact_cost`] gives it.
    pub(super) cost_bounds: Option<(f64, f64)>,
    /// The node's exact visit probability, where the search computed it.
    pub(super) p_node: Option<f64>,
    /// Primitives on the left side (where `cost_bounds` is set).
    pub(super) n_left: u32,
    pub(super) axis: usize,
    /// Search-specific position (sweep: index in the axis order; binned: first right bin).
    pub(super) pos: usize,
    pub(super) left: Bx,
    pub(super) right: Bx,
    /// Centroid bounds of each side (binned search only, filled in by its `apply` or `median`; the
    /// sweep reads them off its orders).
    pub(super) left_cb: Bx,
    pub(super) right_cb: Bx,
    /// A median split, whose search already partitioned the range.
    pub(super) is_median: bool,
    /// The two sides' visit probabilities (the values [`SplitSearcher::p`] gives `left` and
    /// `right`, bit for bit) or bounds on them, where the search computed them.
    pub(super) p_sides: Option<(NodeP, NodeP)>,
}

impl Split {
    /// A split at (`axis`, `pos`) with side boxes `left` and `right` and cost `cost`: no centroid
    /// bounds, side probabilities, cost bounds or node probability yet, not a median split.
    pub(super) fn new(cost: f64, axis: usize, pos: usize, left: Bx, right: Bx) -> Split {
        Split {
            cost,
            cost_bounds: None,
            p_node: None,
            n_left: 0,
            axis,
            pos,
            left,
            right,
            left_cb: Bx::EMPTY,
            right_cb: Bx::EMPTY,
            is_median: false,
            p_sides: None,
        }
    }
}

/// What the shared base needs from a split search. A searcher covers one range of the primitive
/// order (positions are absolute) and can hand its two sides to two new searchers, which the base
/// runs in parallel.
pub(super) trait SplitSearcher: Send {
    /// The searchers [`SplitSearcher::fork`] gives.
    type Fork<'b>: SplitSearcher
    where
        Self: 'b;
    /// Best split of `range` (box `bounds`; both sides non-empty; centroid bounds `cb` where the search keeps
    /// them), or `None` when no plane separates it.
    fn find(
        &mut self,
        base: &TopDown,
        range: Range<usize>,
        bounds: &Bx,
        cb: Bx,
        p_parent: NodeP,
    ) -> Option<Split>;
    /// The exact cost of `split` (found by this search, with `cost_bounds` set) of a node of
    /// `n` primitives and exact visit probability `p_parent`, and its sides' visit
    /// probabilities: the values the search's f64 pricing gives, bit for bit.
    fn exact_cost(
        &self,
        base: &TopDown,
        split: &Split,
        n: usize,
        p_parent: f64,
    ) -> (f64, f64, f64) {
        let (p_l, p_r) = (self.p(&split.left), self.p(&split.right));
        let n_l = split.n_left;
        let n_r = n as u32 - n_l;
        let c =
            p_parent * base.cfg.ct + base.cfg.ci * (p_l * f64::from(n_l) + p_r * f64::from(n_r));
        (c, p_l, p_r)
    }
    /// Reorders `range` so the split's left side comes first (completing `split` where the search
    /// does that while partitioning); returns the boundary.
    fn apply(&mut self, base: &TopDown, range: Range<usize>, split: &mut Split) -> usize;
    /// Median split by count on the longest centroid axis (always succeeds for ≥ 2 primitives).
    fn median(&mut self, base: &TopDown, range: Range<usize>) -> Split;
    /// The primitive at position `i`.
    fn prim(&self, i: usize) -> u32;
    /// The visit probability of a node's box through the search's pricer (the value
    /// [`Metric::visit_probability`] gives, bit for bit).
    fn p(&self, b: &Bx) -> f64;
    /// Searchers over `range.start..mid` and `mid..range.end` of an applied split, borrowing
    /// this one's order.
    fn fork(&mut self, range: Range<usize>, mid: usize) -> (Self::Fork<'_>, Self::Fork<'_>);
}

/// Both sides of a split with at least this many primitives are built as separate tasks
/// (`rayon::join`). Every node's split depends on its primitives only, never on the task or the
/// number of threads, and the nodes end up in the preorder of a build by one task (see
/// `TopDown::node` and `compact`): every thread count gives the same tree.
const FORK_SIDE: usize = 2048;

pub(super) struct TopDown<'a> {
    pub(super) prims: &'a [Prim],
    pub(super) cfg: &'a BuildConfig,
}

fn ceil_log2(n: usize) -> u32 {
    if n <= 1 {
        0
    } else {
        usize::BITS - (n - 1).leading_zeros()
    }
}

impl TopDown<'_> {
    /// Builds the subtree over `range` with box `bounds` (centroid bounds `cb`) at `depth`, its
    /// root at node index `at`, into `slots`: the slots `at..at + 2·range.len() − 1` (a subtree
    /// over m primitives has at most 2m − 1 nodes). The left subtree's slots follow the root's,
    /// the right one's follow those, so subtrees write disjoint slots — on separate tasks where
    /// both sides have [`FORK_SIDE`] primitives — and the used slots are in preorder.
    #[allow(clippy::too_many_arguments)]
    fn node<S: SplitSearcher>(
        &self,
        s: &mut S,
        slots: &mut [MaybeUninit<BvhNode>],
        at: usize,
        range: Range<usize>,
        bounds: Bx,
        cb: Bx,
        p_known: Option<NodeP>,
        depth: u32,
    ) {
        let n = range.len();
        debug_assert_eq!(slots.len(), 2 * n - 1);
        if n < 2 * FORK_SIDE {
            // No node below forks: the subtree is built into a vector of just its nodes, then
            // moved to the front of its slots, so its unused slots stay together, at the end
            // (never written, so never resident).
            let mut local = Vec::with_capacity(2 * n.div_ceil(self.cfg.max_leaf as usize) + 1);
            self.node_local(s, &mut local, range, bounds, cb, p_known, depth);
            for (slot, mut node) in slots.iter_mut().zip(local) {
                if let NodeKind::Inner { left, right } = &mut node.kind {
                    *left += at as u32;
                    *right += at as u32;
                }
                slot.write(node);
            }
            return;
        }
        let leaf = BvhNode {
            bounds: bounds.aabb(),
            kind: NodeKind::Leaf {
                first: range.start as u32,
                count: n as u32,
            },
        };
        let Some(mut split) = self.choose(s, range.clone(), bounds, cb, p_known, depth) else {
            slots[0].write(leaf);
            return;
        };
        let mid = s.apply(self, range.clone(), &mut split);
        debug_assert!(mid > range.start && mid < range.end);
        let (l, r) = (range.start..mid, mid..range.end);
        let (root, rest) = slots.split_at_mut(1);
        let (ls, rs) = rest.split_at_mut(2 * l.len() - 1);
        let (left, right) = (at + 1, at + 2 * l.len());
        let (p_l, p_r) = split.p_sides.unzip();
        if l.len() >= FORK_SIDE && r.len() >= FORK_SIDE {
            let (mut sl, mut sr) = s.fork(range, mid);
            rayon::join(
                || {
                    let (b, cb) = (split.left, split.left_cb);
                    self.node(&mut sl, ls, left, l, b, cb, p_l, depth + 1)
                },
                || {
                    let (b, cb) = (split.right, split.right_cb);
                    self.node(&mut sr, rs, right, r, b, cb, p_r, depth + 1)
                },
            );
        } else {
            let (b, cb) = (split.left, split.left_cb);
            self.node(s, ls, left, l, b, cb, p_l, depth + 1);
            let (b, cb) = (split.right, split.right_cb);
            self.node(s, rs, right, r, b, cb, p_r, depth + 1);
        }
        root[0].write(BvhNode {
            bounds: leaf.bounds,
            kind: NodeKind::Inner {
                left: left as u32,
                right: right as u32,
            },
        });
    }

    /// [`TopDown::node`] for a subtree that does not fork, into `out` (pushed in preorder);
    /// returns its root's index there.
    #[allow(clippy::too_many_arguments)]
    fn node_local<S: SplitSearcher>(
        &self,
        s: &mut S,
        out: &mut Vec<BvhNode>,
        range: Range<usize>,
        bounds: Bx,
        cb: Bx,
        p_known: Option<NodeP>,
        depth: u32,
    ) -> u32 {
        let index = out.len() as u32;
        let n = range.len();
        out.push(BvhNode {
            bounds: bounds.aabb(),
            kind: NodeKind::Leaf {
                first: range.start as u32,
                count: n as u32,
            },
        });
        let Some(mut split) = self.choose(s, range.clone(), bounds, cb, p_known, depth) else {
            return index;
        };
        let mid = s.apply(self, range.clone(), &mut split);
        debug_assert!(mid > range.start && mid < range.end);
        let (p_l, p_r) = split.p_sides.unzip();
        let (b, cb) = (split.left, split.left_cb);
        let left = self.node_local(s, out, range.start..mid, b, cb, p_l, depth + 1);
        let (b, cb) = (split.right, split.right_cb);
        let right = self.node_local(s, out, mid..range.end, b, cb, p_r, depth + 1);
        out[index as usize].kind = NodeKind::Inner { left, right };
        index
    }

    /// The split of the node over `range` (box `bounds`, centroid bounds `cb`, visit probability
    /// `p_known` where the parent's search computed it) at `depth`, or
    /// `None` for a leaf: a leaf when it is small enough or at the depth cap; else a median split
    /// when only median splits still reach leaves of ≤ max_leaf within the depth cap; else the
    /// search's best split when it costs less than a leaf, a median split when none does and the
    /// node is too big for a leaf, a leaf otherwise.
    fn choose<S: SplitSearcher>(
        &self,
        s: &mut S,
        range: Range<usize>,
        bounds: Bx,
        cb: Bx,
        p_known: Option<NodeP>,
        depth: u32,
    ) -> Option<Split> {
        let n = range.len();
        let max_leaf = self.cfg.max_leaf as usize;
        if n <= self.cfg.min_leaf as usize || n < 2 || depth >= self.cfg.max_depth {
            return None;
        }
        let need = ceil_log2(n.div_ceil(max_leaf));
        if need >= self.cfg.max_depth - depth {
            return Some(s.median(self, range));
        }
        let p = p_known.unwrap_or_else(|| NodeP::Exact(s.p(&bounds)));
        #[cfg(any(test, debug_assertions))]
        {
            let exact = s.p(&bounds);
            match p {
                NodeP::Exact(q) => assert_eq!(q.to_bits(), exact.to_bits(), "a node's p"),
                NodeP::Bounds { lo, hi, .. } => {
                    assert!(lo <= exact && exact <= hi, "p {exact} outside [{lo}, {hi}]")
                }
            }
        }
        if let Some(mut sp) = s.find(self, range.clone(), &bounds, cb, p) {
            if self.cheaper_than_leaf(s, &mut sp, n, &bounds, p) {
                return Some(sp);
            }
        }
        if n > max_leaf {
            Some(s.median(self, range))
        } else {
            None
        }
    }

    /// Whether split `sp` of the node over `n` primitives with box `bounds` and visit
    /// probability `p` costs less than a leaf: `sp.cost < p·n·C_I` in f64, decided from the
    /// bounds on both sides where they suffice, else from the exact values (then filled in).
    #[inline(always)]
    fn cheaper_than_leaf<S: SplitSearcher>(
        &self,
        s: &S,
        sp: &mut Split,
        n: usize,
        bounds: &Bx,
        p: NodeP,
    ) -> bool {
        let ci = self.cfg.ci;
        let p = sp.p_node.map_or(p, NodeP::Exact);
        if let (NodeP::Exact(p), None) = (p, sp.cost_bounds) {
            return sp.cost < p * n as f64 * ci;
        }
        // The leaf cost `p·n·C_I` (two roundings) within 4 ε of its exact value.
        const LO: f64 = 1.0 - 4.0 * f64::EPSILON;
        const HI: f64 = 1.0 + 4.0 * f64::EPSILON;
        let (c_lo, c_hi) = sp.cost_bounds.unwrap_or((sp.cost, sp.cost));
        let (p_lo, p_hi) = p.range();
        let (leaf_lo, leaf_hi) = (p_lo * n as f64 * ci * LO, p_hi * n as f64 * ci * HI);
        if c_hi < leaf_lo {
            return true;
        }
        if c_lo >= leaf_hi {
            return false;
        }
        let p = p.exact_or(|| s.p(bounds));
        if sp.cost_bounds.is_some() {
            let (c, p_l, p_r) = s.exact_cost(self, sp, n, p);
            sp.cost = c;
            sp.cost_bounds = None;
            sp.p_sides = Some((NodeP::Exact(p_l), NodeP::Exact(p_r)));
        }
        sp.cost < p * n as f64 * ci
    }

    pub(super) fn union_of(&self, s: &impl SplitSearcher, range: Range<usize>) -> Bx {
        range.fold(Bx::EMPTY, |a, i| a.union(self.prims[s.prim(i) as usize].b))
    }

    pub(super) fn centroid_bounds(&self, s: &impl SplitSearcher, range: Range<usize>) -> Bx {
        range.fold(Bx::EMPTY, |a, i| a.grow(self.prims[s.prim(i) as usize].c()))
    }
}
