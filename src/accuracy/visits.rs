//! Measured visit probabilities against each metric's prediction (issue 6, "Metric accuracy").
//!
//! For a built tree, rays that ignore hits (unbounded, `t ∈ [0, +inf)`) are traced through the
//! boxes alone and every node whose box a ray crosses is counted: a CPU box-only traversal with f64
//! slab tests, over all cores. A node's measured visit frequency is then compared with the
//! probability each metric predicts for it (SPEC §2: p_sah, p_siroh, p_exact, relative to the scene
//! box S = the root box).
//!
//! Conditioning, made explicit so that measurement and metric mean the same thing:
//! - `interior` rays (origins uniform in S, directions uniform): frequency = count / rays. Every
//!   ray starts in the root, so the root's frequency is 1. This is exactly the event p_exact
//!   predicts, and the one SIROH approximates.
//! - rays from outside S: frequency = P(ray meets N | ray meets root) = count(N) / count(root).
//!   For `isotropic` lines ([`isotropic_lines`]) that conditional probability is A(N)/A(S)
//!   exactly (Cauchy–Crofton): SAH's own assumption, so SAH should sit at the noise floor there.
//!   The project's `exterior` rays ([`crate::rays::exterior`]: origins on S's bounding sphere,
//!   aimed at a point uniform in S) all meet the root but are not isotropic lines, so no metric
//!   is exact for them; they are measured because they are what `siroh bench` traces.
//!
//! A node is judged only when it was met by at least [`VisitConfig::min_hits`] rays (default 400,
//! a relative standard error ≤ 5% on its frequency); the rest are counted as skipped. The relative
//! error of a prediction p against a frequency f is `p / f − 1` (signed; > 0 over-predicts).
//! Correlation is Pearson's r on `ln p` against `ln f` over the judged nodes.
//!
//! A ray with a zero direction component whose origin lies exactly on that axis' box plane is
//! counted as missing that box (an event of probability zero for these distributions).

use std::time::Instant;

use glam::DVec3;
use rayon::prelude::*;
use serde::Serialize;

use crate::bvh::{p_exact, p_sah, p_siroh, Box3, Bvh, Heuristic, NodeKind};
use crate::geom::{Aabb, Ray};
use crate::rays::{self, rng::random_f32};

/// Settings of a visit measurement.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct VisitConfig {
    /// Rays per distribution.
    pub rays: usize,
    /// Seed of the ray generators.
    pub seed: u32,
    /// Fewest rays that must meet a node for it to be judged.
    pub min_hits: u64,
    /// Depth levels per depth bucket.
    pub depth_bucket: u32,
}

impl Default for VisitConfig {
    /// 200,000 rays, seed 6, 400 hits, buckets of 4 levels.
    fn default() -> Self {
        Self {
            rays: 200_000,
            seed: 6,
            min_hits: 400,
            depth_bucket: 4,
        }
    }
}

/// The ray distributions measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum VisitRays {
    /// [`rays::interior`]: origins uniform in S, directions uniform (SIROH's assumption).
    Interior,
    /// [`rays::exterior`]: origins on S's bounding sphere, aimed at a point uniform in S (the
    /// project's exterior distribution, weighted by chord length through S).
    Exterior,
    /// Isotropic lines ([`isotropic_lines`]): uniform direction, uniform offset over the bounding
    /// sphere's cross-section. For these P(meet N | meet S) = A(N)/A(S) exactly (Cauchy–Crofton),
    /// SAH's own assumption.
    Isotropic,
}

impl VisitRays {
    /// Name in the report.
    pub fn name(self) -> &'static str {
        match self {
            VisitRays::Interior => "interior",
            VisitRays::Exterior => "exterior",
            VisitRays::Isotropic => "isotropic",
        }
    }

    /// True when frequencies are conditioned on meeting the root (rays that start outside S).
    pub fn conditioned_on_root(self) -> bool {
        self != VisitRays::Interior
    }
}

impl std::fmt::Display for VisitRays {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The distributions measured, in report order.
pub const DISTRIBUTIONS: [VisitRays; 3] = [
    VisitRays::Interior,
    VisitRays::Exterior,
    VisitRays::Isotropic,
];

/// `n` isotropic lines through the bounding sphere of `scene` (centre C, radius R), as rays: a
/// direction d uniform on the sphere, a point p uniform on the disk of radius R through C
/// perpendicular to d, origin p − 2R·d (outside the sphere), direction d. Many miss the box.
pub fn isotropic_lines(scene: &Aabb, n: usize, seed: u32) -> Vec<Ray> {
    if scene.is_empty() {
        return Vec::new();
    }
    let (centre, radius) = rays::bounding_sphere(scene);
    (0..n as u32)
        .map(|i| {
            let d = rays::uniform_sphere(random_f32(seed, i, 0), random_f32(seed, i, 1));
            let (t, b) = rays::orthonormal_basis(d);
            let r = radius * random_f32(seed, i, 2).sqrt();
            let phi = std::f32::consts::TAU * random_f32(seed, i, 3);
            let p = centre + t * (r * phi.cos()) + b * (r * phi.sin());
            Ray::new(p - d * (2.0 * radius), d, 0.0, f32::INFINITY)
        })
        .collect()
}

/// A ray prepared for f64 slab tests.
#[derive(Clone, Copy, Debug)]
struct SlabRay {
    origin: DVec3,
    inv_dir: DVec3,
}

impl SlabRay {
    fn new(r: &Ray) -> Self {
        let d = r.dir.as_dvec3();
        Self {
            origin: r.origin.as_dvec3(),
            inv_dir: DVec3::ONE / d,
        }
    }

    /// True when the half-line `t ∈ [0, +inf)` meets box `b` (boundaries included).
    #[inline(always)]
    fn crosses(&self, b: &Aabb) -> bool {
        let t0 = (b.min.as_dvec3() - self.origin) * self.inv_dir;
        let t1 = (b.max.as_dvec3() - self.origin) * self.inv_dir;
        let near = t0.min(t1);
        let far = t0.max(t1);
        let t_near = near.x.max(near.y).max(near.z).max(0.0);
        let t_far = far.x.min(far.y).min(far.z);
        t_near <= t_far
    }
}

/// For every node of `bvh`, how many of `rays` cross its box, ignoring hits and ray extents (each
/// ray is the half-line `t ≥ 0`). A node is tested when its parent was crossed; since every child
/// box lies inside its parent's, that counts every crossed box.
pub fn count_visits(bvh: &Bvh, rays: &[Ray]) -> Vec<u64> {
    let n = bvh.nodes.len();
    if n == 0 {
        return Vec::new();
    }
    let counts = rays
        .par_chunks(2048)
        .fold(
            || vec![0u32; n],
            |mut acc, chunk| {
                let mut stack: Vec<u32> = Vec::with_capacity(128);
                for r in chunk {
                    let ray = SlabRay::new(r);
                    stack.clear();
                    stack.push(0);
                    while let Some(i) = stack.pop() {
                        let node = &bvh.nodes[i as usize];
                        if !ray.crosses(&node.bounds) {
                            continue;
                        }
                        acc[i as usize] += 1;
                        if let NodeKind::Inner { left, right } = node.kind {
                            stack.push(right);
                            stack.push(left);
                        }
                    }
                }
                acc
            },
        )
        .map(|v| v.into_iter().map(u64::from).collect::<Vec<u64>>())
        .reduce(
            || vec![0u64; n],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    *x += y;
                }
                a
            },
        );
    counts
}

/// Depth of every node (root 0), from the parent-before-child order of [`Bvh::nodes`].
pub fn node_depths(bvh: &Bvh) -> Vec<u32> {
    let mut depth = vec![0u32; bvh.nodes.len()];
    for (i, node) in bvh.nodes.iter().enumerate() {
        if let NodeKind::Inner { left, right } = node.kind {
            depth[left as usize] = depth[i] + 1;
            depth[right as usize] = depth[i] + 1;
        }
    }
    depth
}

/// Each metric's visit probability for every node, relative to the tree's scene box, in the
/// order of [`Heuristic::ALL`].
pub fn predictions(bvh: &Bvh) -> [Vec<f64>; 3] {
    let scene = Box3::from(bvh.scene);
    let of = |f: fn(&Box3, &Box3) -> f64| -> Vec<f64> {
        bvh.nodes
            .par_iter()
            .map(|nd| f(&Box3::from(nd.bounds), &scene))
            .collect()
    };
    [of(p_sah), of(p_siroh), of(p_exact)]
}

/// Distribution of a signed relative error over a set of nodes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ErrorStats {
    /// Nodes in the set.
    pub nodes: usize,
    /// Median of |p/f − 1|.
    pub median_abs: f64,
    /// 90th percentile of |p/f − 1|.
    pub p90_abs: f64,
    /// Median of p/f − 1 (the bias; > 0 over-predicts).
    pub median_signed: f64,
    /// Mean of p/f − 1.
    pub mean_signed: f64,
    /// Smallest p/f − 1.
    pub min: f64,
    /// Largest p/f − 1.
    pub max: f64,
}

/// Quantile `q ∈ [0, 1]` of sorted `s` by linear interpolation (0 when empty).
pub fn quantile(s: &[f64], q: f64) -> f64 {
    if s.is_empty() {
        return 0.0;
    }
    let pos = q.clamp(0.0, 1.0) * (s.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    s[lo] + (s[hi] - s[lo]) * (pos - lo as f64)
}

impl ErrorStats {
    /// Of signed relative errors `e` (any order).
    pub fn of(e: &[f64]) -> Self {
        if e.is_empty() {
            return Self::default();
        }
        let mut signed = e.to_vec();
        signed.sort_by(f64::total_cmp);
        let mut abs: Vec<f64> = e.iter().map(|x| x.abs()).collect();
        abs.sort_by(f64::total_cmp);
        Self {
            nodes: e.len(),
            median_abs: quantile(&abs, 0.5),
            p90_abs: quantile(&abs, 0.9),
            median_signed: quantile(&signed, 0.5),
            mean_signed: e.iter().sum::<f64>() / e.len() as f64,
            min: signed[0],
            max: signed[signed.len() - 1],
        }
    }
}

/// Pearson's correlation of `x` and `y` (0 when undefined: fewer than 2 points or no spread).
pub fn pearson(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len().min(y.len());
    if n < 2 {
        return 0.0;
    }
    let mx = x[..n].iter().sum::<f64>() / n as f64;
    let my = y[..n].iter().sum::<f64>() / n as f64;
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x[..n].iter().zip(&y[..n]) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    if sxx > 0.0 && syy > 0.0 {
        sxy / (sxx * syy).sqrt()
    } else {
        0.0
    }
}

/// Errors of the nodes of one depth bucket.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DepthBucket {
    /// Shallowest depth in the bucket.
    pub depth_lo: u32,
    /// Deepest depth in the bucket.
    pub depth_hi: u32,
    /// The errors of the judged nodes in the bucket.
    pub error: ErrorStats,
}

/// One metric's accuracy on one tree and distribution.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MetricAccuracy {
    /// The metric.
    pub metric: Heuristic,
    /// Over all judged nodes.
    pub error: ErrorStats,
    /// Per depth bucket (empty buckets left out).
    pub by_depth: Vec<DepthBucket>,
    /// Pearson's r of ln p against ln f over the judged nodes.
    pub pearson_log: f64,
}

/// The measurement of one tree under one distribution.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DistributionVisits {
    /// The distribution.
    pub distribution: VisitRays,
    /// Rays traced.
    pub rays: usize,
    /// Rays that crossed the root box (the denominator of frequencies conditioned on the root).
    pub root_hits: u64,
    /// Boxes crossed per ray, mean.
    pub boxes_per_ray: f64,
    /// Wall-clock time of the box-only traversal, milliseconds, all cores.
    pub trace_ms: f64,
    /// Nodes judged (at least `min_hits` rays met them).
    pub judged: usize,
    /// Nodes skipped for too few hits.
    pub skipped: usize,
    /// Median over judged nodes of the frequency's relative standard error sqrt((1 − f)/(f·n)):
    /// the noise floor under the relative errors.
    pub noise_median: f64,
    /// Per metric, in the order of [`Heuristic::ALL`].
    pub metrics: Vec<MetricAccuracy>,
}

/// One tree's measurement over every distribution.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TreeVisits {
    /// Scene name.
    pub scene: String,
    /// The metric the tree was built with.
    pub built_with: Heuristic,
    /// Nodes in the tree.
    pub nodes: usize,
    /// Depth of the deepest node.
    pub max_depth: u32,
    /// Wall-clock time to evaluate the three metrics on every node, milliseconds.
    pub predict_ms: f64,
    /// Per distribution, in the order of [`DISTRIBUTIONS`].
    pub distributions: Vec<DistributionVisits>,
}

/// The measured frequency of every node (see the module docs for the conditioning): count / rays
/// for interior rays, count / root count for rays from outside ([`VisitRays::conditioned_on_root`]).
pub fn frequencies(kind: VisitRays, counts: &[u64], rays: usize) -> Vec<f64> {
    let denom = denominator(kind, counts, rays) as f64;
    counts
        .iter()
        .map(|&c| if denom > 0.0 { c as f64 / denom } else { 0.0 })
        .collect()
}

/// The rays a frequency is relative to: all of them, or those that met the root.
fn denominator(kind: VisitRays, counts: &[u64], rays: usize) -> u64 {
    if kind.conditioned_on_root() {
        counts.first().copied().unwrap_or(0)
    } else {
        rays as u64
    }
}

/// The rays of `kind` for scene box `scene`.
pub fn distribution_rays(kind: VisitRays, scene: &Aabb, n: usize, seed: u32) -> Vec<Ray> {
    match kind {
        VisitRays::Interior => rays::interior(scene, n, seed),
        VisitRays::Exterior => rays::exterior(scene, n, seed),
        VisitRays::Isotropic => isotropic_lines(scene, n, seed),
    }
}

/// Compare counts with predictions for one distribution.
fn judge(
    kind: VisitRays,
    counts: &[u64],
    n_rays: usize,
    preds: &[Vec<f64>; 3],
    depths: &[u32],
    cfg: &VisitConfig,
) -> (usize, usize, f64, Vec<MetricAccuracy>) {
    let freq = frequencies(kind, counts, n_rays);
    let denom = denominator(kind, counts, n_rays);
    let judged: Vec<usize> = (0..counts.len())
        .filter(|&i| counts[i] >= cfg.min_hits.max(1) && freq[i] > 0.0)
        .collect();
    let skipped = counts.len() - judged.len();
    let mut noise: Vec<f64> = judged
        .iter()
        .map(|&i| ((1.0 - freq[i]).max(0.0) / (freq[i] * denom as f64)).sqrt())
        .collect();
    noise.sort_by(f64::total_cmp);
    let bucket = cfg.depth_bucket.max(1);
    let max_depth = judged.iter().map(|&i| depths[i]).max().unwrap_or(0);
    let metrics = Heuristic::ALL
        .iter()
        .zip(preds)
        .map(|(&metric, p)| {
            let err: Vec<f64> = judged.iter().map(|&i| p[i] / freq[i] - 1.0).collect();
            let by_depth = (0..=max_depth / bucket)
                .filter_map(|b| {
                    let e: Vec<f64> = judged
                        .iter()
                        .zip(&err)
                        .filter(|(&i, _)| depths[i] / bucket == b)
                        .map(|(_, &e)| e)
                        .collect();
                    (!e.is_empty()).then(|| DepthBucket {
                        depth_lo: b * bucket,
                        depth_hi: b * bucket + bucket - 1,
                        error: ErrorStats::of(&e),
                    })
                })
                .collect();
            let (lp, lf): (Vec<f64>, Vec<f64>) = judged
                .iter()
                .filter(|&&i| p[i] > 0.0)
                .map(|&i| (p[i].ln(), freq[i].ln()))
                .unzip();
            MetricAccuracy {
                metric,
                error: ErrorStats::of(&err),
                by_depth,
                pearson_log: pearson(&lp, &lf),
            }
        })
        .collect();
    (judged.len(), skipped, quantile(&noise, 0.5), metrics)
}

/// Measure one tree: for every distribution of [`DISTRIBUTIONS`], `cfg.rays` rays through the boxes
/// of `bvh`, each node's frequency compared with p_sah, p_siroh and p_exact.
pub fn measure_tree(scene: &str, bvh: &Bvh, cfg: &VisitConfig) -> TreeVisits {
    let start = Instant::now();
    let preds = predictions(bvh);
    let predict_ms = start.elapsed().as_secs_f64() * 1e3;
    let depths = node_depths(bvh);
    let distributions = DISTRIBUTIONS
        .iter()
        .map(|&kind| {
            let rays = distribution_rays(kind, &bvh.scene, cfg.rays, cfg.seed);
            let start = Instant::now();
            let counts = count_visits(bvh, &rays);
            let trace_ms = start.elapsed().as_secs_f64() * 1e3;
            let total: u64 = counts.iter().sum();
            let (judged, skipped, noise_median, metrics) =
                judge(kind, &counts, rays.len(), &preds, &depths, cfg);
            DistributionVisits {
                distribution: kind,
                rays: rays.len(),
                root_hits: counts.first().copied().unwrap_or(0),
                boxes_per_ray: total as f64 / rays.len().max(1) as f64,
                trace_ms,
                judged,
                skipped,
                noise_median,
                metrics,
            }
        })
        .collect();
    TreeVisits {
        scene: scene.to_string(),
        built_with: bvh.config.heuristic,
        nodes: bvh.nodes.len(),
        max_depth: depths.iter().copied().max().unwrap_or(0),
        predict_ms,
        distributions,
    }
}

/// Every measured tree, with the settings used.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct VisitReport {
    /// The settings.
    pub config: VisitConfig,
    /// One entry per tree.
    pub trees: Vec<TreeVisits>,
}

fn pct(x: f64) -> String {
    format!("{:+.1}%", 100.0 * x)
}

fn pct_abs(x: f64) -> String {
    format!("{:.1}%", 100.0 * x)
}

impl VisitReport {
    /// The report over `trees`, measured with `config`.
    pub fn new(config: VisitConfig, trees: Vec<TreeVisits>) -> Self {
        Self { config, trees }
    }

    /// Markdown tables: a summary (one row per tree, distribution and metric; the best median per
    /// tree and distribution in bold), then the error per depth bucket.
    pub fn markdown(&self) -> String {
        let c = &self.config;
        let mut s = format!(
            "Visit frequencies measured with {} rays per distribution (seed {}), unbounded rays \
             that ignore hits, every crossed box counted (f64 slab tests). Error = p/f − 1 \
             (prediction over measured frequency); interior f = count/rays; exterior and isotropic \
             (rays from outside S) f = count/root count, i.e. P(meet N | meet S). Nodes met by fewer than {} rays are skipped. r = Pearson on ln p \
             vs ln f. noise = median relative standard error of f over the judged nodes.\n\n",
            c.rays, c.seed, c.min_hits
        );
        s.push_str(
            "| scene | tree | rays | judged / skipped | noise | boxes/ray | trace ms | metric \
             | median abs err | p90 abs err | bias (median) | min | max | r (ln) |\n",
        );
        s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        for t in &self.trees {
            for d in &t.distributions {
                let best = d
                    .metrics
                    .iter()
                    .map(|m| m.error.median_abs)
                    .fold(f64::INFINITY, f64::min);
                for m in &d.metrics {
                    let med = pct_abs(m.error.median_abs);
                    let med = if m.error.median_abs == best && m.error.nodes > 0 {
                        format!("**{med}**")
                    } else {
                        med
                    };
                    s.push_str(&format!(
                        "| {} | {} | {} | {} / {} | {} | {:.0} | {:.0} | {} | {} | {} | {} | {} | {} | {:.4} |\n",
                        crate::text::md_cell(&t.scene),
                        t.built_with,
                        d.distribution,
                        d.judged,
                        d.skipped,
                        pct_abs(d.noise_median),
                        d.boxes_per_ray,
                        d.trace_ms,
                        m.metric,
                        med,
                        pct_abs(m.error.p90_abs),
                        pct(m.error.median_signed),
                        pct(m.error.min),
                        pct(m.error.max),
                        m.pearson_log,
                    ));
                }
            }
        }
        s.push_str(&format!(
            "\nMedian abs error (p90 abs error, bias) per depth bucket of {} levels:\n",
            c.depth_bucket
        ));
        for t in &self.trees {
            for d in &t.distributions {
                s.push_str(&format!(
                    "\n{} {} tree ({} nodes, depth {}), {} rays:\n\n| depths | nodes |",
                    t.scene, t.built_with, t.nodes, t.max_depth, d.distribution
                ));
                for m in &d.metrics {
                    s.push_str(&format!(" {} |", m.metric));
                }
                s.push_str("\n|---|---|");
                s.push_str(&"---|".repeat(d.metrics.len()));
                s.push('\n');
                let Some(first) = d.metrics.first() else {
                    continue;
                };
                for (k, b) in first.by_depth.iter().enumerate() {
                    s.push_str(&format!(
                        "| {}–{} | {} |",
                        b.depth_lo, b.depth_hi, b.error.nodes
                    ));
                    for m in &d.metrics {
                        if let Some(e) = m.by_depth.get(k) {
                            s.push_str(&format!(
                                " {} ({}, {}) |",
                                pct_abs(e.error.median_abs),
                                pct_abs(e.error.p90_abs),
                                pct(e.error.median_signed)
                            ));
                        }
                    }
                    s.push('\n');
                }
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::{build_triangles, BuildConfig};
    use crate::scene::{self, LoadOptions};

    fn room_tree(h: Heuristic) -> Bvh {
        let sc = scene::load("room", None, LoadOptions::default()).unwrap();
        let cfg = BuildConfig {
            heuristic: h,
            ..BuildConfig::default()
        };
        build_triangles(&sc.triangles, &cfg).unwrap()
    }

    /// The traversal counts exactly the boxes a ray crosses: against testing every node's box on
    /// its own, per ray.
    #[test]
    fn traversal_counts_every_crossed_box() {
        let bvh = room_tree(Heuristic::Sah);
        for kind in DISTRIBUTIONS {
            let rays = distribution_rays(kind, &bvh.scene, 300, 11);
            let counts = count_visits(&bvh, &rays);
            let mut brute = vec![0u64; bvh.nodes.len()];
            for r in &rays {
                let ray = SlabRay::new(r);
                for (i, nd) in bvh.nodes.iter().enumerate() {
                    brute[i] += u64::from(ray.crosses(&nd.bounds));
                }
            }
            assert_eq!(counts, brute, "{kind}");
            assert!(counts.iter().skip(1).any(|&c| c > 0 && c < 300));
        }
    }

    #[test]
    fn slab_test_half_line() {
        let b = Aabb::new(glam::Vec3::ZERO, glam::Vec3::ONE);
        let at = |o: [f32; 3], d: [f32; 3]| {
            SlabRay::new(&Ray::new(o.into(), d.into(), 0.0, f32::INFINITY)).crosses(&b)
        };
        assert!(
            at([0.5, 0.5, 0.5], [0.0, 0.0, 1.0]),
            "inside, zero components"
        );
        assert!(at([-1.0, 0.5, 0.5], [1.0, 0.0, 0.0]), "in front");
        assert!(!at([2.0, 0.5, 0.5], [1.0, 0.0, 0.0]), "behind the origin");
        assert!(!at([-1.0, 2.0, 0.5], [1.0, 0.0, 0.0]), "parallel outside");
        assert!(at([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]), "diagonal");
        assert!(!at([-1.0, 0.0, 3.0], [1.0, 1.0, 0.0]), "passes beside");
    }

    /// Interior rays: the root is met by every ray, children never more often than parents, and
    /// every well-populated node's frequency agrees with the exact metric within 5 sigma.
    #[test]
    fn interior_frequencies_match_exact_metric() {
        let bvh = room_tree(Heuristic::Siroh);
        let n = 40_000;
        let rays = distribution_rays(VisitRays::Interior, &bvh.scene, n, 3);
        let counts = count_visits(&bvh, &rays);
        assert_eq!(counts[0], n as u64);
        let freq = frequencies(VisitRays::Interior, &counts, n);
        assert_eq!(freq[0], 1.0);
        for (i, nd) in bvh.nodes.iter().enumerate() {
            if let NodeKind::Inner { left, right } = nd.kind {
                assert!(counts[left as usize] <= counts[i]);
                assert!(counts[right as usize] <= counts[i]);
            }
        }
        let [_, _, exact] = predictions(&bvh);
        let mut checked = 0;
        let mut worst: f64 = 0.0;
        for i in 0..bvh.nodes.len() {
            let p = exact[i];
            if p * n as f64 >= 200.0 {
                let sigma = (p * (1.0 - p) / n as f64).sqrt().max(1e-12);
                let z = (freq[i] - p).abs() / sigma;
                worst = worst.max(z);
                assert!(
                    z < 5.0,
                    "node {i}: f {} vs p_exact {p} ({z:.1} sigma)",
                    freq[i]
                );
                checked += 1;
            }
        }
        assert!(checked >= 50, "only {checked} well-populated nodes");
        assert!(
            worst > 0.0,
            "frequencies identical to predictions: not measured"
        );
    }

    /// Exterior rays are all aimed into the box: the root is met by (almost) every ray. Interior
    /// rays: the exact metric's error is at the noise floor and below SAH's.
    #[test]
    fn exterior_conditioning() {
        let bvh = room_tree(Heuristic::Sah);
        let cfg = VisitConfig {
            rays: 20_000,
            min_hits: 200,
            ..VisitConfig::default()
        };
        let t = measure_tree("room", &bvh, &cfg);
        let ext = &t.distributions[1];
        assert_eq!(ext.distribution, VisitRays::Exterior);
        assert!(ext.root_hits as f64 >= 0.999 * cfg.rays as f64);
        let int = &t.distributions[0];
        assert_eq!(int.root_hits, cfg.rays as u64);
        assert!(int.judged > 0 && ext.judged > 0);
        assert_eq!(int.judged + int.skipped, bvh.nodes.len());
        // Interior rays: the exact metric is the truth (up to noise), SAH is not.
        let med = |d: &DistributionVisits, h: usize| d.metrics[h].error.median_abs;
        assert!(
            med(int, 2) < med(int, 0),
            "exact beats SAH on interior rays"
        );
        assert!(med(int, 2) < 3.0 * int.noise_median.max(0.01));
        for d in &t.distributions {
            for m in &d.metrics {
                assert!(m.pearson_log.is_finite() && m.pearson_log > 0.5);
                assert!(!m.by_depth.is_empty());
            }
        }
        let md = VisitReport::new(cfg, vec![t]).markdown();
        assert!(md.contains("| room | sah | exterior |"));
    }

    /// Isotropic lines: about A(S)/4 / (π R²) of them meet the root (Cauchy's mean projected
    /// area), and every well-populated node's conditional frequency agrees with SAH within 5σ.
    #[test]
    fn isotropic_lines_match_sah() {
        let bvh = room_tree(Heuristic::Sah);
        let n = 60_000;
        let rays = distribution_rays(VisitRays::Isotropic, &bvh.scene, n, 8);
        let counts = count_visits(&bvh, &rays);
        let (_, radius) = rays::bounding_sphere(&bvh.scene);
        let expect =
            bvh.scene.surface_area() / 4.0 / (std::f64::consts::PI * (radius as f64).powi(2));
        let root = counts[0] as f64 / n as f64;
        let sigma = (expect * (1.0 - expect) / n as f64).sqrt();
        assert!(
            (root - expect).abs() < 5.0 * sigma,
            "root {root} vs {expect}"
        );
        let freq = frequencies(VisitRays::Isotropic, &counts, n);
        assert_eq!(freq[0], 1.0);
        let [sah, _, _] = predictions(&bvh);
        let mut checked = 0;
        for i in 1..bvh.nodes.len() {
            let p = sah[i];
            if p * counts[0] as f64 >= 200.0 {
                let sigma = (p * (1.0 - p) / counts[0] as f64).sqrt();
                let z = (freq[i] - p).abs() / sigma;
                assert!(
                    z < 5.0,
                    "node {i}: f {} vs p_sah {p} ({z:.1} sigma)",
                    freq[i]
                );
                checked += 1;
            }
        }
        assert!(checked >= 50, "only {checked} well-populated nodes");
    }

    #[test]
    fn deterministic() {
        let bvh = room_tree(Heuristic::Sah);
        let cfg = VisitConfig {
            rays: 5_000,
            ..VisitConfig::default()
        };
        let mut a = measure_tree("room", &bvh, &cfg);
        let mut b = measure_tree("room", &bvh, &cfg);
        for d in a.distributions.iter_mut().chain(b.distributions.iter_mut()) {
            d.trace_ms = 0.0;
        }
        a.predict_ms = 0.0;
        b.predict_ms = 0.0;
        assert_eq!(a, b);
    }

    #[test]
    fn statistics_helpers() {
        assert_eq!(quantile(&[1.0, 2.0, 3.0, 4.0], 0.5), 2.5);
        assert_eq!(quantile(&[1.0, 2.0, 3.0], 0.9), 2.8);
        assert!((pearson(&[1.0, 2.0, 3.0], &[2.0, 4.0, 6.0]) - 1.0).abs() < 1e-12);
        assert!((pearson(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        let e = ErrorStats::of(&[-0.1, 0.2, 0.05]);
        assert_eq!(e.nodes, 3);
        assert_eq!(e.median_signed, 0.05);
        assert_eq!(e.median_abs, 0.1);
        assert_eq!((e.min, e.max), (-0.1, 0.2));
    }
}
