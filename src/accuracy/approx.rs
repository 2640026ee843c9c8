//! The metrics on random boxes (issue 6, "Metric accuracy"): the exact interior metric against a
//! Monte Carlo estimate, SIROH's area-ratio approximation and SAH against the exact metric, and
//! the time one evaluation of each metric takes.
//!
//! Scenes: the 2×1×1 box of SPEC §2's check, then random boxes (edges 1…10, seeded). Node boxes come
//! in two families:
//! - `pair`: the box spanned by two points uniform in S (the reference oracle's random cases),
//! - `small`: centre uniform in S, each edge 10^(−3u) of the scene's edge on that axis (u uniform),
//!   clipped to S — the small, deep nodes a real tree is mostly made of.
//!
//! Monte Carlo: rays with origins uniform in S and directions uniform, unbounded, f64 slab tests;
//! the fraction meeting N estimates p_exact(N) with standard error sqrt(p(1 − p)/n).
//! Approximation errors are `p / p_exact − 1` (signed; > 0 over-predicts).

use std::hint::black_box;
use std::time::Instant;

use glam::DVec3;
use rayon::prelude::*;
use serde::Serialize;

use super::visits::ErrorStats;
use crate::bench::Spread;
use crate::bvh::{p_exact, p_sah, p_siroh, Box3, Heuristic, Metric};
use crate::geom::Aabb;
use crate::rays::rng::random_u32;

/// Settings of the random-box study.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ApproxConfig {
    /// Random scenes besides the 2×1×1 one.
    pub random_scenes: usize,
    /// Boxes per scene and family for the approximation errors.
    pub boxes: usize,
    /// Boxes per scene and family checked by Monte Carlo.
    pub mc_boxes: usize,
    /// Monte Carlo rays per scene (shared by its boxes).
    pub mc_rays: usize,
    /// Timed rounds per metric (after one warm-up round), each over every box of a scene.
    pub timing_rounds: usize,
    /// Seed.
    pub seed: u32,
}

impl Default for ApproxConfig {
    /// 7 random scenes, 2,000 boxes, 16 Monte Carlo boxes with 400,000 rays, 9 timed rounds.
    fn default() -> Self {
        Self {
            random_scenes: 7,
            boxes: 2_000,
            mc_boxes: 16,
            mc_rays: 400_000,
            timing_rounds: 9,
            seed: 2009,
        }
    }
}

/// How node boxes are drawn (module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum BoxFamily {
    /// Spanned by two uniform points.
    Pair,
    /// Small: log-uniform edges from 1e-3 to 1 of the scene's.
    Small,
}

impl BoxFamily {
    /// Both families.
    pub const ALL: [BoxFamily; 2] = [BoxFamily::Pair, BoxFamily::Small];

    /// Name in the report.
    pub fn name(self) -> &'static str {
        match self {
            BoxFamily::Pair => "pair",
            BoxFamily::Small => "small",
        }
    }
}

/// Uniform in [0, 1) with 32 random bits.
fn unit(seed: u32, i: u32, dim: u32) -> f64 {
    random_u32(seed, i, dim) as f64 * (1.0 / 4_294_967_296.0)
}

fn unit3(seed: u32, i: u32, dim: u32) -> DVec3 {
    DVec3::new(
        unit(seed, i, dim),
        unit(seed, i, dim + 1),
        unit(seed, i, dim + 2),
    )
}

/// Scene `k` of the study: 0 is [0,2]×[0,1]×[0,1]; the others have edges uniform in 1…10 and a
/// lower corner uniform in [−10, 10)³.
pub fn scene_box(k: usize, seed: u32) -> Box3 {
    if k == 0 {
        return Box3::new(DVec3::ZERO, DVec3::new(2.0, 1.0, 1.0));
    }
    let s = seed.wrapping_add(0x5ce_0000);
    let lo = (unit3(s, k as u32, 0) - 0.5) * 20.0;
    let e = 1.0 + unit3(s, k as u32, 3) * 9.0;
    Box3::new(lo, lo + e)
}

/// Box `i` of `family` inside scene `s`.
pub fn node_box(family: BoxFamily, s: &Box3, i: u32, seed: u32) -> Box3 {
    let e = s.extent();
    match family {
        BoxFamily::Pair => {
            let a = s.lo + unit3(seed, i, 0) * e;
            let b = s.lo + unit3(seed, i, 3) * e;
            Box3::new(a.min(b), a.max(b))
        }
        BoxFamily::Small => {
            let c = s.lo + unit3(seed, i, 6) * e;
            let u = unit3(seed, i, 9);
            let half =
                e * DVec3::new(
                    10f64.powf(-3.0 * u.x),
                    10f64.powf(-3.0 * u.y),
                    10f64.powf(-3.0 * u.z),
                ) * 0.5;
            Box3::new(c - half, c + half).clip(s)
        }
    }
}

/// Fraction of `n` interior rays of scene `s` (origins uniform in S, directions uniform) meeting
/// each of `nodes`, in f64.
pub fn monte_carlo(s: &Box3, nodes: &[Box3], n: usize, seed: u32) -> Vec<f64> {
    let e = s.extent();
    let counts = (0..n as u32)
        .into_par_iter()
        .fold(
            || vec![0u64; nodes.len()],
            |mut acc, i| {
                let o = s.lo + unit3(seed, i, 0) * e;
                let z = 1.0 - 2.0 * unit(seed, i, 3);
                let r = (1.0 - z * z).max(0.0).sqrt();
                let phi = std::f64::consts::TAU * unit(seed, i, 4);
                let inv = DVec3::ONE / DVec3::new(r * phi.cos(), r * phi.sin(), z);
                for (c, b) in acc.iter_mut().zip(nodes) {
                    let t0 = (b.lo - o) * inv;
                    let t1 = (b.hi - o) * inv;
                    let near = t0.min(t1).max_element().max(0.0);
                    let far = t0.max(t1).min_element();
                    *c += u64::from(near <= far);
                }
                acc
            },
        )
        .reduce(
            || vec![0u64; nodes.len()],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    *x += y;
                }
                a
            },
        );
    counts
        .into_iter()
        .map(|c| c as f64 / n.max(1) as f64)
        .collect()
}

/// Exact metric against Monte Carlo, for one box family over every scene.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MonteCarloCheck {
    /// Box family.
    pub family: BoxFamily,
    /// Boxes checked.
    pub boxes: usize,
    /// Rays per scene.
    pub rays: usize,
    /// Largest |f − p_exact| / σ.
    pub max_abs_z: f64,
    /// Fraction of boxes with |z| ≤ 2 (≈ 95% expected).
    pub within_2_sigma: f64,
    /// p_exact / f − 1 over the boxes expecting at least [`MC_MIN_EXPECTED_HITS`] hits (for the
    /// others the relative error is mostly Monte Carlo noise; their z still counts).
    pub error: ErrorStats,
}

/// Fewest expected Monte Carlo hits for a box's relative error to be reported (≤ 5% noise).
pub const MC_MIN_EXPECTED_HITS: f64 = 400.0;

/// One metric against the exact metric, for one scene group and box family.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ApproxError {
    /// "2×1×1" or "random".
    pub scenes: String,
    /// Box family.
    pub family: BoxFamily,
    /// The approximating metric (SIROH or SAH).
    pub metric: Heuristic,
    /// p / p_exact − 1 over the boxes.
    pub error: ErrorStats,
    /// Fraction of boxes whose error lies in [`SPEC_SIROH_BAND`].
    pub in_spec_band: f64,
}

/// Cost of one evaluation of a metric.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvalCost {
    /// The metric.
    pub metric: Heuristic,
    /// "f64 function" (`p_sah`, `p_siroh`, `p_exact` on [`Box3`]) or "builder" ([`Metric`] on
    /// f32 boxes, what the split searches call).
    pub path: String,
    /// Nanoseconds per evaluation over the timed rounds (median, min, max), one thread.
    pub ns: Spread,
}

/// The random-box study.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ApproxReport {
    /// The settings.
    pub config: ApproxConfig,
    /// Exact metric against Monte Carlo, per family.
    pub monte_carlo: Vec<MonteCarloCheck>,
    /// SIROH and SAH against exact.
    pub errors: Vec<ApproxError>,
    /// Time per evaluation.
    pub cost: Vec<EvalCost>,
}

/// The boxes of scene `k` and `family` used for the approximation errors.
fn boxes_of(k: usize, family: BoxFamily, n: usize, seed: u32) -> (Box3, Vec<Box3>) {
    let s = scene_box(k, seed);
    let fseed = seed ^ (k as u32).wrapping_mul(0x9e37_79b9) ^ family as u32;
    let boxes = (0..n as u32)
        .map(|i| node_box(family, &s, i, fseed))
        .collect();
    (s, boxes)
}

/// Monte Carlo check of p_exact, per family, over every scene.
pub fn monte_carlo_checks(cfg: &ApproxConfig) -> Vec<MonteCarloCheck> {
    BoxFamily::ALL
        .iter()
        .map(|&family| {
            let mut z = Vec::new();
            let mut err = Vec::new();
            for k in 0..=cfg.random_scenes {
                let (s, nodes) = boxes_of(k, family, cfg.mc_boxes, cfg.seed);
                let f = monte_carlo(&s, &nodes, cfg.mc_rays, cfg.seed.wrapping_add(k as u32));
                for (nd, &f) in nodes.iter().zip(&f) {
                    let p = p_exact(nd, &s);
                    let sigma = (p * (1.0 - p) / cfg.mc_rays.max(1) as f64).sqrt();
                    z.push(if sigma > 0.0 { (f - p) / sigma } else { 0.0 });
                    if p * cfg.mc_rays as f64 >= MC_MIN_EXPECTED_HITS && f > 0.0 {
                        err.push(p / f - 1.0);
                    }
                }
            }
            MonteCarloCheck {
                family,
                boxes: z.len(),
                rays: cfg.mc_rays,
                max_abs_z: z.iter().fold(0.0, |m: f64, x| m.max(x.abs())),
                within_2_sigma: z.iter().filter(|x| x.abs() <= 2.0).count() as f64
                    / z.len().max(1) as f64,
                error: ErrorStats::of(&err),
            }
        })
        .collect()
}

/// SIROH and SAH against p_exact: the 2×1×1 scene and the random scenes, per family.
pub fn approximation_errors(cfg: &ApproxConfig) -> Vec<ApproxError> {
    let mut out = Vec::new();
    for (label, scenes) in [("2×1×1", 0..1), ("random", 1..cfg.random_scenes + 1)] {
        if scenes.is_empty() {
            continue;
        }
        for family in BoxFamily::ALL {
            let mut e_siroh = Vec::new();
            let mut e_sah = Vec::new();
            for k in scenes.clone() {
                let (s, nodes) = boxes_of(k, family, cfg.boxes, cfg.seed);
                let rel: Vec<(f64, f64)> = nodes
                    .par_iter()
                    .filter_map(|nd| {
                        let p = p_exact(nd, &s);
                        (p > 0.0).then(|| (p_siroh(nd, &s) / p - 1.0, p_sah(nd, &s) / p - 1.0))
                    })
                    .collect();
                e_siroh.extend(rel.iter().map(|r| r.0));
                e_sah.extend(rel.iter().map(|r| r.1));
            }
            for (metric, e) in [(Heuristic::Siroh, &e_siroh), (Heuristic::Sah, &e_sah)] {
                let (lo, hi) = SPEC_SIROH_BAND;
                let inside = e.iter().filter(|&&x| (lo..=hi).contains(&x)).count();
                out.push(ApproxError {
                    scenes: label.to_string(),
                    family,
                    metric,
                    error: ErrorStats::of(e),
                    in_spec_band: inside as f64 / e.len().max(1) as f64,
                });
            }
        }
    }
    out
}

/// A visit probability as a plain function of node and scene box.
type MetricFn = fn(&Box3, &Box3) -> f64;

/// Nanoseconds per evaluation of each metric, one thread: the f64 functions and the builder's
/// [`Metric`], over the `pair` and `small` boxes of the first random scene (or the 2×1×1 one).
pub fn evaluation_cost(cfg: &ApproxConfig) -> Vec<EvalCost> {
    let k = usize::from(cfg.random_scenes > 0);
    let (s, mut nodes) = boxes_of(k, BoxFamily::Pair, cfg.boxes.max(1), cfg.seed);
    nodes.extend(boxes_of(k, BoxFamily::Small, cfg.boxes.max(1), cfg.seed).1);
    let aabbs: Vec<Aabb> = nodes
        .iter()
        .map(|b| Aabb::new(b.lo.as_vec3(), b.hi.as_vec3()))
        .collect();
    let scene = Aabb::new(s.lo.as_vec3(), s.hi.as_vec3());
    let time = |eval: &dyn Fn() -> f64| -> Spread {
        black_box(eval());
        let ns: Vec<f64> = (0..cfg.timing_rounds.max(1))
            .map(|_| {
                let t = Instant::now();
                black_box(eval());
                t.elapsed().as_secs_f64() * 1e9 / nodes.len() as f64
            })
            .collect();
        Spread::of(&ns)
    };
    let mut out = Vec::new();
    let free: [(Heuristic, MetricFn); 3] = [
        (Heuristic::Sah, p_sah),
        (Heuristic::Siroh, p_siroh),
        (Heuristic::Exact, p_exact),
    ];
    for (h, f) in free {
        let ns = time(&|| nodes.iter().map(|b| f(black_box(b), &s)).sum());
        out.push(EvalCost {
            metric: h,
            path: "f64 function".into(),
            ns,
        });
    }
    for h in Heuristic::ALL {
        let m = Metric::new(h, &scene);
        let ns = time(&|| {
            aabbs
                .iter()
                .map(|b| m.visit_probability(black_box(b)))
                .sum()
        });
        out.push(EvalCost {
            metric: h,
            path: "builder".into(),
            ns,
        });
    }
    out
}

/// The whole study.
pub fn approx_report(cfg: &ApproxConfig) -> ApproxReport {
    ApproxReport {
        config: *cfg,
        monte_carlo: monte_carlo_checks(cfg),
        errors: approximation_errors(cfg),
        cost: evaluation_cost(cfg),
    }
}

fn pct(x: f64) -> String {
    format!("{:+.2}%", 100.0 * x)
}

fn pct_abs(x: f64) -> String {
    format!("{:.2}%", 100.0 * x)
}

/// The band SPEC §2 states for SIROH against the true interior probability (2×1×1 scene, from a
/// small Monte Carlo sample): −9% … +16%.
pub const SPEC_SIROH_BAND: (f64, f64) = (-0.09, 0.16);

impl ApproxReport {
    /// Markdown: the Monte Carlo check, the approximation errors, the evaluation cost.
    pub fn markdown(&self) -> String {
        let c = &self.config;
        let mut s = format!(
            "Random boxes (seed {}): the 2×1×1 scene and {} random scenes; `pair` = box spanned \
             by two uniform points, `small` = log-uniform edges 1e-3…1 of the scene's.\n\n\
             Exact metric against Monte Carlo ({} interior rays per scene, f64):\n\n\
             | family | boxes | max abs z | within 2σ | boxes ≥ 400 expected hits | median abs err | max abs err |\n\
             |---|---|---|---|---|---|---|\n",
            c.seed, c.random_scenes, c.mc_rays
        );
        for m in &self.monte_carlo {
            s.push_str(&format!(
                "| {} | {} | {:.2} | {:.1}% | {} | {} | {} |\n",
                m.family.name(),
                m.boxes,
                m.max_abs_z,
                100.0 * m.within_2_sigma,
                m.error.nodes,
                pct_abs(m.error.median_abs),
                pct_abs(m.error.min.abs().max(m.error.max.abs())),
            ));
        }
        s.push_str(&format!(
            "\nApproximation error p / p_exact − 1 ({} boxes per scene and family):\n\n\
             | scenes | family | metric | boxes | median abs | p90 abs | min | max | bias (median) | bias (mean) | in −9%…+16% |\n\
             |---|---|---|---|---|---|---|---|---|---|---|\n",
            c.boxes
        ));
        for e in &self.errors {
            s.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.1}% |\n",
                crate::text::md_cell(&e.scenes),
                e.family.name(),
                e.metric,
                e.error.nodes,
                pct_abs(e.error.median_abs),
                pct_abs(e.error.p90_abs),
                pct(e.error.min),
                pct(e.error.max),
                pct(e.error.median_signed),
                pct(e.error.mean_signed),
                100.0 * e.in_spec_band,
            ));
        }
        s.push_str(&format!(
            "\nCost of one evaluation, one thread, ns (median, min–max of {} rounds):\n\n\
             | metric | path | ns median | ns min | ns max |\n|---|---|---|---|---|\n",
            c.timing_rounds
        ));
        for e in &self.cost {
            s.push_str(&format!(
                "| {} | {} | {:.1} | {:.1} | {:.1} |\n",
                e.metric, e.path, e.ns.median, e.ns.min, e.ns.max
            ));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small_cfg() -> ApproxConfig {
        ApproxConfig {
            random_scenes: 2,
            boxes: 400,
            mc_boxes: 8,
            mc_rays: 60_000,
            timing_rounds: 3,
            seed: 17,
        }
    }

    /// Monte Carlo agrees with the exact metric within 5σ on every box, and within 2σ on most.
    #[test]
    fn exact_metric_matches_monte_carlo() {
        let checks = monte_carlo_checks(&small_cfg());
        assert_eq!(checks.len(), 2);
        for c in &checks {
            assert_eq!(c.boxes, 3 * 8);
            assert!(c.max_abs_z < 5.0, "{:?}: max z {}", c.family, c.max_abs_z);
            assert!(c.max_abs_z > 0.0, "no noise: not measured");
            assert!(
                c.within_2_sigma >= 0.75,
                "{:?}: {}",
                c.family,
                c.within_2_sigma
            );
        }
    }

    /// SPEC §2 reports SIROH within −9%…+16% of the true probability on random boxes of the
    /// 2×1×1 scene, from a small sample. On 400 boxes (and on 2,000, docs/ACCURACY-visits.md) a
    /// few fall outside it (measured −16%…+24%), so this checks what does hold: the median and
    /// the 90th percentile of |error| lie inside the band, at least 85% of the boxes do, no box is
    /// off by more than 30%, SIROH under-predicts on the median, and SAH's p90 error is larger.
    #[test]
    fn siroh_error_band_in_2x1x1_scene() {
        let errs = approximation_errors(&small_cfg());
        let get = |fam, m| {
            errs.iter()
                .find(|e| e.scenes == "2×1×1" && e.family == fam && e.metric == m)
                .unwrap()
                .error
        };
        let siroh = get(BoxFamily::Pair, Heuristic::Siroh);
        assert_eq!(siroh.nodes, 400);
        let (_, hi) = SPEC_SIROH_BAND;
        assert!(siroh.median_abs < 0.09 && siroh.p90_abs < hi, "{siroh:?}");
        assert!(siroh.min > -0.3 && siroh.max < 0.3, "{siroh:?}");
        assert!(siroh.median_signed < 0.0, "{siroh:?}");
        let band = errs
            .iter()
            .find(|e| {
                e.scenes == "2×1×1" && e.family == BoxFamily::Pair && e.metric == Heuristic::Siroh
            })
            .unwrap()
            .in_spec_band;
        assert!(band >= 0.85, "{band}");
        let sah = get(BoxFamily::Pair, Heuristic::Sah);
        assert!(sah.p90_abs > siroh.p90_abs);
        assert!(sah.min > -0.1, "SAH over-predicts interior visits: {sah:?}");
        for e in &errs {
            assert!(e.error.min.is_finite() && e.error.max.is_finite());
        }
    }

    #[test]
    fn boxes_lie_inside_their_scene() {
        for k in 0..4 {
            let s = scene_box(k, 5);
            assert!(s.volume() > 0.0);
            for fam in BoxFamily::ALL {
                for i in 0..200 {
                    let b = node_box(fam, &s, i, 9);
                    assert!(!b.is_empty());
                    assert!(b.lo.cmpge(s.lo).all() && b.hi.cmple(s.hi).all());
                }
            }
        }
    }

    #[test]
    fn deterministic_and_timed() {
        let cfg = small_cfg();
        assert_eq!(approximation_errors(&cfg), approximation_errors(&cfg));
        assert_eq!(monte_carlo_checks(&cfg), monte_carlo_checks(&cfg));
        let cost = evaluation_cost(&cfg);
        assert_eq!(cost.len(), 6);
        for c in &cost {
            assert!(c.ns.median > 0.0 && c.ns.min <= c.ns.median && c.ns.median <= c.ns.max);
        }
        let md = ApproxReport {
            config: cfg,
            monte_carlo: Vec::new(),
            errors: approximation_errors(&cfg),
            cost,
        }
        .markdown();
        assert!(md.contains("| 2×1×1 | pair | siroh |"));
    }
}
