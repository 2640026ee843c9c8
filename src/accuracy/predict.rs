//! Which metric predicts time (issue 17): across the trees siroh can build for a scene — SAH,
//! SIROH and exact (where its build is quick enough) × sweep and binned × greedy and optimized, the
//! SAH, SIROH and fitted trees built with lookahead, and the peers' trees in builds with the
//! `peers` feature — the correlation of each predictor with
//! the measured GPU time per distribution.
//!
//! Predictors, each a number per tree: its SAH, SIROH and exact cost; its EPO
//! ([`crate::bvh::epo`]); the SAH–EPO blend `(1 − α)·SAH/SAH₀ + α·EPO/EPO₀` (Aila, Karras & Laine
//! 2013 combine the two linearly; here each is taken relative to the first tree's so α weighs
//! relative changes, α fixed by [`PredictConfig::epo_alpha`], not fitted to the times it is
//! judged on); and the ray-set cost of the same distribution ([`crate::measures`]: a fixed
//! sample of 4 frames × 32×32, other rays than the timed ones).
//!
//! Time: per distribution, [`PredictConfig::frames`] frames of the flight at `width × height`, every
//! tree's dispatch in one command buffer between timestamps in a position-balanced order
//! ([`crate::stats::dispatch_order`], as `siroh bench`), [`PredictConfig::rounds`] rounds after a
//! warm-up pass. A tree's time is relative to the first tree's: `exp(mean over frames of the mean
//! over rounds of ln(t / t₀))`, the paired ratio (correlations do not depend on the scale).
//!
//! Correlations over the trees: Pearson's r and Spearman's ρ (Pearson on ranks, ties averaged),
//! each with a 95 % percentile bootstrap interval from [`PredictConfig::resamples`] resamples that
//! draw the trees with replacement and, within each resample, the frames with replacement (so both
//! which trees were built and the timing noise are in the interval). Resamples in which either
//! variable is constant (e.g. one tree drawn every time) are left out.

use std::fmt::Write as _;
use std::time::Instant;

use serde::Serialize;

use crate::bvh::{self, BuildConfig, Bvh, Heuristic, SplitSearch, DEFAULT_BINS};
use crate::frame::{self, FrameSpec};
use crate::geom::Ray;
use crate::gpu::trace::{DeviceTree, KernelChoice, Query, RayBatch, Tracer};
use crate::gpu::Gpu;
use crate::layout::{FlatBvh, GpuHit};
use crate::measures::{self, RaySample, TreeMeasures, SAMPLE_KINDS};
use crate::rays::{self, RayKind};
use crate::scene::Scene;
use crate::stats::SplitMix64;
use crate::trace::trace_closest_all;

/// Result type of the study.
pub type Result<T> = std::result::Result<T, Box<dyn std::error::Error + Send + Sync>>;

/// Settings of the study.
#[derive(Clone, Debug, Serialize)]
pub struct PredictConfig {
    /// Distributions timed (of [`SAMPLE_KINDS`]: the ray-set cost has a sample of each).
    pub rays: Vec<RayKind>,
    /// Frames of each flight timed.
    pub frames: usize,
    /// Image width of the timed frames (interior rays: one per pixel).
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Timed rounds over the frames, after one warm-up pass.
    pub rounds: usize,
    /// Exact-metric trees are built only on scenes of at most this many triangles.
    pub exact_limit: usize,
    /// Optimized trees are built only on scenes of at most this many triangles.
    pub optimize_limit: usize,
    /// α of the SAH–EPO blend.
    pub epo_alpha: f64,
    /// Bootstrap resamples of each interval.
    pub resamples: usize,
    /// Seed of the dispatch orders and the bootstrap.
    pub seed: u64,
    /// Builder settings (C_T, C_I, leaf size) of every tree of ours; C_T and C_I price every tree.
    pub base: BuildConfig,
    /// The binary kernel that times every tree (`--predict-kernel`).
    pub kernel: KernelChoice,
}

impl Default for PredictConfig {
    fn default() -> Self {
        Self {
            rays: SAMPLE_KINDS.to_vec(),
            frames: 8,
            width: 128,
            height: 128,
            rounds: 5,
            exact_limit: 5_000,
            optimize_limit: 50_000,
            epo_alpha: 0.5,
            resamples: 2000,
            seed: 0x17_0003,
            base: BuildConfig::default(),
            kernel: KernelChoice::default(),
        }
    }
}

impl PredictConfig {
    /// Checks the settings, naming the first bad one.
    pub fn check(&self) -> Result<()> {
        if let Some(k) = self.rays.iter().find(|k| !SAMPLE_KINDS.contains(k)) {
            return Err(format!(
                "--predict-rays: `{k}` has no ray-set sample; use primary, shadow, diffuse or interior"
            )
            .into());
        }
        if self.rays.is_empty() || self.frames == 0 || self.rounds == 0 || self.resamples == 0 {
            return Err(
                "the predictor study needs at least one distribution, frame, round and resample"
                    .into(),
            );
        }
        if !(0.0..=1.0).contains(&self.epo_alpha) {
            return Err(format!("--epo-alpha {} must be in [0, 1]", self.epo_alpha).into());
        }
        Ok(())
    }
}

/// One tree of the study: what it is, its metric costs and its measures.
#[derive(Clone, Debug, Serialize)]
pub struct PredictTree {
    /// Name, e.g. "sah sweep", "siroh binned 32 optimized", "obvhs PLOC medium".
    pub name: String,
    /// Build time, ms.
    pub build_ms: f64,
    /// Cost under SAH.
    pub sah_cost: f64,
    /// Cost under SIROH.
    pub siroh_cost: f64,
    /// Cost under the exact interior metric.
    pub exact_cost: f64,
    /// Cost under the metric fitted to the scene's rays (`rays`, [`crate::fit`]).
    pub rays_cost: f64,
    /// EPO and the ray-set cost.
    pub measures: TreeMeasures,
    /// Other builds that gave this very tree (same nodes, same primitive order): counted once.
    pub same_as: Vec<String>,
}

/// The raw intervals of one distribution, and the trees' relative times.
#[derive(Clone, Debug, Serialize)]
pub struct PredictTiming {
    /// Distribution.
    pub rays: RayKind,
    /// Rays of each frame (frames with none are not timed).
    pub rays_per_frame: Vec<u32>,
    /// `gpu_ns[frame][round][tree]`: GPU ns between the timestamp pair around that tree's dispatch.
    pub gpu_ns: Vec<Vec<Vec<f64>>>,
    /// `position[frame][round][tree]`: its place in that command buffer.
    pub position: Vec<Vec<Vec<u8>>>,
    /// Per tree: time relative to the first tree (geometric mean of the paired ratios).
    pub rel_time: Vec<f64>,
    /// Per tree: GPU ms per frame (mean over frames of the median over rounds).
    pub gpu_ms: Vec<f64>,
}

/// One predictor's correlation with the measured time on one scene and distribution.
#[derive(Clone, Debug, Serialize)]
pub struct Correlation {
    /// Scene.
    pub scene: String,
    /// Distribution.
    pub rays: RayKind,
    /// Predictor name.
    pub predictor: String,
    /// Trees correlated.
    pub trees: usize,
    /// Pearson's r.
    pub pearson: f64,
    /// 95 % interval of r, low end.
    pub pearson_lo: f64,
    /// High end.
    pub pearson_hi: f64,
    /// Spearman's ρ.
    pub spearman: f64,
    /// 95 % interval of ρ, low end.
    pub spearman_lo: f64,
    /// High end.
    pub spearman_hi: f64,
    /// Bootstrap resamples used (those with both variables non-constant).
    pub resamples_used: usize,
}

/// The study on one scene.
#[derive(Clone, Debug, Serialize)]
pub struct ScenePredict {
    /// Scene name.
    pub scene: String,
    /// Triangles.
    pub triangles: usize,
    /// The trees, the first the reference of the relative times and of the blend.
    pub trees: Vec<PredictTree>,
    /// Per distribution, the raw intervals and times.
    pub timings: Vec<PredictTiming>,
    /// Per distribution and predictor.
    pub correlations: Vec<Correlation>,
    /// Wall time, s.
    pub wall_s: f64,
}

/// Pearson's r of `x` and `y` (NaN when either is constant or they are shorter than 2).
pub fn pearson(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len().min(y.len());
    if n < 2 {
        return f64::NAN;
    }
    let mx = x[..n].iter().sum::<f64>() / n as f64;
    let my = y[..n].iter().sum::<f64>() / n as f64;
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (dx, dy) = (x[i] - mx, y[i] - my);
        sxy += dx * dy;
        sxx += dx * dx;
        syy += dy * dy;
    }
    if sxx <= 0.0 || syy <= 0.0 {
        return f64::NAN;
    }
    (sxy / (sxx * syy).sqrt()).clamp(-1.0, 1.0)
}

/// Ranks 1..n of `x`, ties given their mean rank.
pub fn ranks(x: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..x.len()).collect();
    idx.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mut r = vec![0.0; x.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && x[idx[j + 1]] == x[idx[i]] {
            j += 1;
        }
        let mean = (i + j) as f64 / 2.0 + 1.0;
        for &k in &idx[i..=j] {
            r[k] = mean;
        }
        i = j + 1;
    }
    r
}

/// Spearman's ρ: Pearson's r of the ranks.
pub fn spearman(x: &[f64], y: &[f64]) -> f64 {
    pearson(&ranks(x), &ranks(y))
}

/// The `q` quantile of sorted `s` (linear interpolation).
fn quantile(s: &[f64], q: f64) -> f64 {
    if s.is_empty() {
        return f64::NAN;
    }
    let x = q.clamp(0.0, 1.0) * (s.len() - 1) as f64;
    let (i, f) = (x.floor() as usize, x - x.floor());
    if i + 1 < s.len() {
        s[i] + f * (s[i + 1] - s[i])
    } else {
        s[i]
    }
}

/// Relative time of each tree from per-frame mean log ratios `frame_logs[frame][tree]`, over the
/// frames `frames` (indices, repeats allowed).
fn rel_times(frame_logs: &[Vec<f64>], frames: &[usize], trees: usize) -> Vec<f64> {
    (0..trees)
        .map(|t| {
            let m = frames.iter().map(|&f| frame_logs[f][t]).sum::<f64>() / frames.len() as f64;
            m.exp()
        })
        .collect()
}

/// Pearson and Spearman of `predictor` against the times, with their bootstrap intervals:
/// (r, lo, hi, ρ, lo, hi, resamples used). `frame_logs[frame][tree]` = mean over rounds of
/// ln(t_tree / t_0) in that frame.
pub fn correlate(
    predictor: &[f64],
    frame_logs: &[Vec<f64>],
    resamples: usize,
    seed: u64,
) -> (f64, f64, f64, f64, f64, f64, usize) {
    let n = predictor.len();
    let nf = frame_logs.len();
    let all: Vec<usize> = (0..nf).collect();
    let y = rel_times(frame_logs, &all, n);
    let (r, rho) = (pearson(predictor, &y), spearman(predictor, &y));
    let mut rng = SplitMix64(seed ^ 0xC0_44E1_A7E5);
    let (mut rs, mut rhos) = (Vec::new(), Vec::new());
    for _ in 0..resamples {
        let trees: Vec<usize> = (0..n).map(|_| rng.below(n)).collect();
        let frames: Vec<usize> = (0..nf).map(|_| rng.below(nf)).collect();
        let yt = rel_times(frame_logs, &frames, n);
        let xs: Vec<f64> = trees.iter().map(|&t| predictor[t]).collect();
        let ys: Vec<f64> = trees.iter().map(|&t| yt[t]).collect();
        let (a, b) = (pearson(&xs, &ys), spearman(&xs, &ys));
        if a.is_finite() && b.is_finite() {
            rs.push(a);
            rhos.push(b);
        }
    }
    rs.sort_by(f64::total_cmp);
    rhos.sort_by(f64::total_cmp);
    (
        r,
        quantile(&rs, 0.025),
        quantile(&rs, 0.975),
        rho,
        quantile(&rhos, 0.025),
        quantile(&rhos, 0.975),
        rs.len(),
    )
}

/// The trees of ours for a scene of `triangles` triangles: (name, config).
pub fn our_configs(triangles: usize, cfg: &PredictConfig) -> Vec<(String, BuildConfig)> {
    let mut out = Vec::new();
    for h in Heuristic::ALL.into_iter().chain([Heuristic::Rays]) {
        if h == Heuristic::Exact && triangles > cfg.exact_limit {
            continue;
        }
        for split in [
            SplitSearch::Sweep,
            SplitSearch::Binned { bins: DEFAULT_BINS },
        ] {
            for optimize in [false, true] {
                if optimize && triangles > cfg.optimize_limit {
                    continue;
                }
                let name = format!(
                    "{h} {}{}",
                    crate::accuracy::speed_error::split_label(split),
                    if optimize { " optimized" } else { "" }
                );
                out.push((
                    name,
                    BuildConfig {
                        heuristic: h,
                        split,
                        optimize,
                        lookahead: 0,
                        ..cfg.base
                    },
                ));
            }
            // The lookahead build's greedy tree (README "Commands"; not for the exact metric).
            if h != Heuristic::Exact {
                out.push((
                    format!(
                        "{h} {} lookahead",
                        crate::accuracy::speed_error::split_label(split)
                    ),
                    BuildConfig {
                        heuristic: h,
                        split,
                        optimize: false,
                        lookahead: LOOKAHEAD_LEVELS,
                        ..cfg.base
                    },
                ));
            }
        }
    }
    out
}

/// Levels of the lookahead trees among the study's trees (every node of ≥ 64 triangles on the
/// bundled scenes).
const LOOKAHEAD_LEVELS: u32 = 40;

/// The peers' trees (obvhs PLOC presets, the bvh crate's binned SAH), converted to ours.
#[cfg(feature = "peers")]
fn peer_trees(scene: &Scene) -> Result<Vec<(String, Bvh)>> {
    use crate::peers::{bvh_crate, obvhs_peer};
    let boxes = scene.boxes();
    let mut out = Vec::new();
    let input = obvhs_peer::input(&boxes);
    for p in obvhs_peer::Preset::ALL {
        let (t, ms) = obvhs_peer::build(&input, p);
        out.push((
            format!("obvhs {p}"),
            obvhs_peer::to_bvh(&t, boxes.len(), ms)?,
        ));
    }
    let mut shapes = bvh_crate::input(&boxes);
    let (t, ms) = bvh_crate::build(&mut shapes, false);
    out.push(("bvh binned SAH".into(), bvh_crate::to_bvh(&t, &shapes, ms)?));
    Ok(out)
}

#[cfg(not(feature = "peers"))]
fn peer_trees(_: &Scene) -> Result<Vec<(String, Bvh)>> {
    Ok(Vec::new())
}

/// The predictor values of every tree on distribution `kind`: (name, one value per tree). The
/// exact cost is left out when a tree has none.
pub fn predictors(trees: &[PredictTree], kind: RayKind, alpha: f64) -> Vec<(String, Vec<f64>)> {
    let col = |f: &dyn Fn(&PredictTree) -> f64| trees.iter().map(f).collect::<Vec<f64>>();
    let sah = col(&|t| t.sah_cost);
    let epo = col(&|t| t.measures.epo.epo);
    let (s0, e0) = (sah[0], epo[0]);
    let blend: Vec<f64> = sah
        .iter()
        .zip(&epo)
        .map(|(s, e)| (1.0 - alpha) * s / s0 + alpha * if e0 > 0.0 { e / e0 } else { *e })
        .collect();
    let mut out = vec![
        ("SAH".to_string(), sah),
        ("SIROH".into(), col(&|t| t.siroh_cost)),
    ];
    let exact = col(&|t| t.exact_cost);
    if exact.iter().all(|x| x.is_finite()) {
        out.push(("exact".into(), exact));
    }
    out.push(("fitted (rays)".into(), col(&|t| t.rays_cost)));
    out.push(("EPO".into(), epo));
    out.push((format!("SAH–EPO (α = {alpha})"), blend));
    out.push((
        "ray-set cost".into(),
        col(&|t| t.measures.cost_of(kind).unwrap_or(f64::NAN)),
    ));
    out
}

/// Progress lines (stderr in the CLI).
pub trait Log {
    /// One line.
    fn line(&self, msg: &str);
}

/// Runs the study on `scene`.
pub fn run_scene(
    gpu: &Gpu,
    scene: &Scene,
    cfg: &PredictConfig,
    log: &dyn Log,
) -> Result<ScenePredict> {
    cfg.check()?;
    let wall = Instant::now();
    let boxes = scene.boxes();
    // ---- Trees.
    let mut built: Vec<(String, Bvh)> = Vec::new();
    // Every tree is priced under the fitted metric too (one field per scene).
    let priced = crate::fit::priced_by_field(scene, &cfg.base)?;
    for (name, c) in our_configs(scene.triangles.len(), cfg) {
        log.line(&format!("{}: building {name}", scene.name));
        let c = BuildConfig {
            rays: priced.rays,
            ..c
        };
        built.push((name, bvh::build(&boxes, &c)?));
    }
    built.extend(peer_trees(scene)?);
    // Identical trees (e.g. SIROH and exact agreeing on a small scene) are kept once: a duplicate
    // would count one tree twice in every correlation.
    let mut flats: Vec<FlatBvh> = Vec::new();
    let mut kept: Vec<(String, Bvh)> = Vec::new();
    let mut same_as: Vec<Vec<String>> = Vec::new();
    for (name, t) in built {
        t.validate(&boxes)
            .map_err(|e| format!("scene `{}`: tree {name} is invalid: {e}", scene.name))?;
        let f = t.flatten(&scene.triangles);
        let same = |g: &FlatBvh| {
            bytemuck::cast_slice::<_, u8>(&g.nodes) == bytemuck::cast_slice::<_, u8>(&f.nodes)
                && bytemuck::cast_slice::<_, u8>(&g.triangles)
                    == bytemuck::cast_slice::<_, u8>(&f.triangles)
        };
        match flats.iter().position(same) {
            Some(i) => same_as[i].push(name),
            None => {
                flats.push(f);
                kept.push((name, t));
                same_as.push(Vec::new());
            }
        }
    }
    let built = kept;
    log.line(&format!(
        "{}: pricing {} trees, EPO and ray-set cost",
        scene.name,
        built.len()
    ));
    let sample = RaySample::new(scene, &flats[0], Default::default());
    let trees: Vec<PredictTree> = built
        .iter()
        .zip(&flats)
        .zip(same_as)
        .map(|(((name, t), f), same_as)| {
            let s = t.stats(&priced);
            PredictTree {
                name: name.clone(),
                build_ms: t.build_ms,
                sah_cost: s.sah_cost,
                siroh_cost: s.siroh_cost,
                exact_cost: s.exact_cost,
                rays_cost: s.cost_under(Heuristic::Rays),
                measures: measures::measure(f, &sample, cfg.base.ct, cfg.base.ci),
                same_as,
            }
        })
        .collect();

    // ---- Time.
    let m = flats.len();
    let kernel = cfg.kernel;
    let variants = [
        kernel.variant(Query::Closest, false),
        kernel.variant(Query::Any, false),
    ];
    let tracer = Tracer::with_fp64(gpu, &variants, 2 * m as u32, kernel.fp64())?;
    let device_trees = built
        .iter()
        .zip(&flats)
        .map(|((name, _), f)| DeviceTree::upload_for(gpu, kernel, name, f).map(|(t, _)| t))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let bounds = scene.bounds();
    let mut timings = Vec::new();
    let mut correlations = Vec::new();
    for (d, &kind) in cfg.rays.iter().enumerate() {
        log.line(&format!("{}: timing {kind} rays", scene.name));
        // The frames' rays, secondaries from the first tree's primary hits (CPU).
        let frames: Vec<Vec<Ray>> = (0..cfg.frames)
            .map(|f| {
                let spec = FrameSpec {
                    frame: f,
                    frames: cfg.frames,
                    width: cfg.width,
                    height: cfg.height,
                };
                let primary = frame::primary(scene, &spec);
                let hits: Vec<GpuHit> = if kind.secondary() {
                    trace_closest_all(&flats[0], &primary)
                        .iter()
                        .map(|r| r.hit)
                        .collect()
                } else {
                    Vec::new()
                };
                frame::generate(kind, scene, &bounds, &spec, &primary, &hits, 1).rays
            })
            .collect();
        let capacity = frames.iter().map(Vec::len).max().unwrap_or(0);
        let timed: Vec<usize> = (0..frames.len())
            .filter(|&f| !frames[f].is_empty())
            .collect();
        if timed.is_empty() {
            log.line(&format!("{}: no {kind} rays; not timed", scene.name));
            continue;
        }
        let mut batch = RayBatch::new(gpu, capacity as u32)?;
        let sets = device_trees
            .iter()
            .map(|t| tracer.bind(t, &batch))
            .collect::<std::result::Result<Vec<_>, _>>()?;
        let variant = variants[usize::from(kind.any_hit())];
        let entries: Vec<_> = sets.iter().map(|s| (s, variant)).collect();
        let identity: Vec<usize> = (0..m).collect();
        let mut gpu_ns = vec![Vec::new(); timed.len()];
        let mut position = vec![Vec::new(); timed.len()];
        for round in 0..=cfg.rounds {
            for (i, &f) in timed.iter().enumerate() {
                batch.upload(gpu, &rays::to_gpu(&frames[f]))?;
                // Round 0 is the warm-up pass.
                let order = if round == 0 {
                    identity.clone()
                } else {
                    crate::stats::dispatch_order(m, cfg.seed ^ d as u64, round - 1, i)
                };
                let (ns, status) =
                    tracer.trace_paired_variants(gpu, &entries, &order, &batch, 1)?;
                if status.overflowed > 0 {
                    return Err(format!("{} rays overflowed the stack", status.overflowed).into());
                }
                if round > 0 {
                    let mut pos = vec![0u8; m];
                    for (p, &e) in order.iter().enumerate() {
                        pos[e] = p as u8;
                    }
                    gpu_ns[i].push(ns);
                    position[i].push(pos);
                }
            }
        }
        let frame_logs: Vec<Vec<f64>> = gpu_ns
            .iter()
            .map(|rounds| {
                (0..m)
                    .map(|t| {
                        rounds.iter().map(|r| (r[t] / r[0]).ln()).sum::<f64>() / rounds.len() as f64
                    })
                    .collect()
            })
            .collect();
        let all: Vec<usize> = (0..timed.len()).collect();
        let rel_time = rel_times(&frame_logs, &all, m);
        let gpu_ms = (0..m)
            .map(|t| {
                gpu_ns
                    .iter()
                    .map(|rounds| {
                        let v: Vec<f64> = rounds.iter().map(|r| r[t]).collect();
                        crate::bench::Spread::of(&v).median * 1e-6
                    })
                    .sum::<f64>()
                    / gpu_ns.len() as f64
            })
            .collect();
        for (p, (name, values)) in predictors(&trees, kind, cfg.epo_alpha)
            .into_iter()
            .enumerate()
        {
            let (r, rlo, rhi, rho, slo, shi, used) = correlate(
                &values,
                &frame_logs,
                cfg.resamples,
                cfg.seed ^ ((d as u64) << 8) ^ p as u64,
            );
            correlations.push(Correlation {
                scene: scene.name.clone(),
                rays: kind,
                predictor: name,
                trees: m,
                pearson: r,
                pearson_lo: rlo,
                pearson_hi: rhi,
                spearman: rho,
                spearman_lo: slo,
                spearman_hi: shi,
                resamples_used: used,
            });
        }
        timings.push(PredictTiming {
            rays: kind,
            rays_per_frame: timed.iter().map(|&f| frames[f].len() as u32).collect(),
            gpu_ns,
            position,
            rel_time,
            gpu_ms,
        });
    }
    Ok(ScenePredict {
        scene: scene.name.clone(),
        triangles: scene.triangles.len(),
        trees,
        timings,
        correlations,
        wall_s: wall.elapsed().as_secs_f64(),
    })
}

fn cell(x: f64, lo: f64, hi: f64) -> String {
    if x.is_finite() {
        format!("{x:.2} [{lo:.2}, {hi:.2}]")
    } else {
        "–".into()
    }
}

/// The section's Markdown: per scene the trees and their times, then every correlation, then
/// the best predictor per scene and distribution (by ρ).
pub fn markdown(results: &[ScenePredict], cfg: &PredictConfig) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Trees: SAH, SIROH, exact (scenes ≤ {} triangles) and the fitted metric `rays` × sweep, binned {} × greedy, optimized (scenes ≤ {} triangles), and the greedy trees with `--lookahead 40` (not exact){}. Time: kernel {} (`--predict-kernel`), {} frames of {}×{} per distribution, every tree in one command buffer per frame, position-balanced order, {} rounds after a warm-up; a tree's time is its geometric-mean paired ratio to the first tree's. Predictors: SAH, SIROH, exact and fitted-metric costs, EPO, SAH–EPO = (1 − α)·SAH/SAH₀ + α·EPO/EPO₀ (α = {}, fixed), ray-set cost of the distribution (4 frames × 32×32, CPU count). Correlation over the trees: Pearson r and Spearman ρ, 95 % bootstrap intervals ({} resamples of trees and frames).\n",
        cfg.exact_limit,
        DEFAULT_BINS,
        cfg.optimize_limit,
        if cfg!(feature = "peers") {
            ", the obvhs PLOC presets and the bvh crate's binned SAH"
        } else {
            " (the peers' trees only in builds with the `peers` feature)"
        },
        cfg.kernel,
        cfg.frames,
        cfg.width,
        cfg.height,
        cfg.rounds,
        cfg.epo_alpha,
        cfg.resamples
    );
    for r in results {
        let _ = writeln!(
            s,
            "\n### {} ({} triangles, {} distinct trees, {:.0} s)\n",
            r.scene,
            r.triangles,
            r.trees.len(),
            r.wall_s
        );
        let mut head = String::from("| tree | SAH | SIROH | exact | fitted | EPO | ray-set mean |");
        for t in &r.timings {
            let _ = write!(head, " {} time (ms) |", t.rays);
        }
        let _ = writeln!(s, "{head}");
        let _ = writeln!(s, "|{}", "---|".repeat(head.matches('|').count() - 1));
        for (i, t) in r.trees.iter().enumerate() {
            let same = if t.same_as.is_empty() {
                String::new()
            } else {
                format!(" (= {})", t.same_as.join(", "))
            };
            let _ = write!(
                s,
                "| {}{} | {:.3} | {:.3} | {:.3} | {:.3} | {:.4} | {:.3} |",
                crate::text::md_cell(&t.name),
                crate::text::md_cell(&same),
                t.sah_cost,
                t.siroh_cost,
                t.exact_cost,
                t.rays_cost,
                t.measures.epo.epo,
                t.measures.ray_set_cost
            );
            for tm in &r.timings {
                let _ = write!(s, " {:.4} ({:.3}) |", tm.rel_time[i], tm.gpu_ms[i]);
            }
            s.push('\n');
        }
        let _ = writeln!(
            s,
            "\nTime = relative to the first tree (its GPU ms per frame in brackets).\n"
        );
        let _ = writeln!(
            s,
            "| rays | predictor | Pearson r [95 % CI] | Spearman ρ [95 % CI] |"
        );
        let _ = writeln!(s, "|---|---|---|---|");
        for c in &r.correlations {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} |",
                c.rays,
                c.predictor,
                cell(c.pearson, c.pearson_lo, c.pearson_hi),
                cell(c.spearman, c.spearman_lo, c.spearman_hi)
            );
        }
    }
    let _ = writeln!(
        s,
        "\n### Best predictor per scene and distribution (highest Spearman ρ)\n"
    );
    let _ = writeln!(
        s,
        "| scene | rays | predictor | ρ [95 % CI] | r [95 % CI] |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|");
    for r in results {
        for t in &r.timings {
            let best = r
                .correlations
                .iter()
                .filter(|c| c.rays == t.rays && c.spearman.is_finite())
                .max_by(|a, b| a.spearman.total_cmp(&b.spearman));
            if let Some(c) = best {
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {} |",
                    crate::text::md_cell(&r.scene),
                    c.rays,
                    c.predictor,
                    cell(c.spearman, c.spearman_lo, c.spearman_hi),
                    cell(c.pearson, c.pearson_lo, c.pearson_hi)
                );
            }
        }
    }
    s
}

/// The scene's scatter plot: for every distribution, each tree's ray-set cost and SAH–EPO blend
/// (both relative to the first tree) against its relative time.
pub fn scatter_svg(r: &ScenePredict, alpha: f64) -> String {
    let mut points = Vec::new();
    for t in &r.timings {
        let preds = predictors(&r.trees, t.rays, alpha);
        for (name, values) in preds
            .iter()
            .filter(|(n, _)| n == "ray-set cost" || n.starts_with("SAH–EPO") || n == "SAH")
        {
            let v0 = values[0];
            for (i, tree) in r.trees.iter().enumerate() {
                points.push(crate::report::plot::Point {
                    label: format!("{} · {} · {}", t.rays, short(name), tree.name),
                    x: values[i] / v0,
                    y: t.rel_time[i],
                });
            }
        }
    }
    crate::report::plot::scatter(
        &format!(
            "{}: predicted against measured time (relative to the first tree)",
            r.scene
        ),
        "predictor / first tree's (SAH, SAH–EPO, ray-set cost)",
        "GPU time / first tree's",
        &points,
        false,
        false,
        false,
    )
}

fn short(name: &str) -> &str {
    if name.starts_with("SAH–EPO") {
        "SAH–EPO"
    } else {
        name
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn correlations_of_known_samples() {
        let x = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert!((pearson(&x, &[2.0, 4.0, 6.0, 8.0, 10.0]) - 1.0).abs() < 1e-12);
        assert!((pearson(&x, &[5.0, 4.0, 3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        assert!(pearson(&x, &[1.0; 5]).is_nan());
        // Monotone but not linear: ρ = 1, r < 1.
        let y = [1.0, 8.0, 27.0, 64.0, 125.0];
        assert!((spearman(&x, &y) - 1.0).abs() < 1e-12);
        assert!(pearson(&x, &y) < 0.99);
        // Ties get their mean rank.
        assert_eq!(ranks(&[3.0, 1.0, 3.0, 2.0]), vec![3.5, 1.0, 3.5, 2.0]);
        // A hand-computed r: x = 1, 2, 3; y = 1, 3, 2 → r = 0.5.
        assert!((pearson(&[1.0, 2.0, 3.0], &[1.0, 3.0, 2.0]) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn the_bootstrap_interval_covers_the_point_and_narrows_with_agreement() {
        // 8 trees, 6 frames: times exactly proportional to the predictor plus frame noise.
        let pred: Vec<f64> = (0..8).map(|i| 1.0 + 0.1 * i as f64).collect();
        let logs = |noise: f64| -> Vec<Vec<f64>> {
            (0..6)
                .map(|f| {
                    pred.iter()
                        .enumerate()
                        .map(|(t, p)| {
                            let e = noise * (((f * 7 + t * 3) % 5) as f64 - 2.0);
                            (p / pred[0]).ln() + e
                        })
                        .collect()
                })
                .collect()
        };
        let (r, lo, hi, rho, slo, shi, used) = correlate(&pred, &logs(0.0), 500, 1);
        assert!(
            (r - 1.0).abs() < 1e-9 && (rho - 1.0).abs() < 1e-12,
            "{r} {rho}"
        );
        assert!(lo > 0.999 && hi <= 1.0 && slo > 0.999 && shi <= 1.0);
        assert!(used > 450);
        let (r2, lo2, hi2, _, _, _, _) = correlate(&pred, &logs(0.05), 500, 1);
        assert!(lo2 <= r2 && r2 <= hi2 + 1e-12, "{lo2} {r2} {hi2}");
        assert!(hi2 - lo2 > hi - lo, "noise widens the interval");
        // An unrelated predictor: the interval reaches well below 0.9.
        let other: Vec<f64> = (0..8).map(|i| ((i * 5) % 8) as f64).collect();
        let (_, lo3, _, _, slo3, _, _) = correlate(&other, &logs(0.0), 500, 2);
        assert!(lo3 < 0.5 && slo3 < 0.5, "{lo3} {slo3}");
    }

    #[test]
    fn tree_lists_respect_the_limits() {
        let cfg = PredictConfig::default();
        // SAH, SIROH, exact and the fitted metric × sweep, binned × greedy, optimized; and the
        // lookahead trees of SAH, SIROH and the fitted metric × sweep, binned.
        let small = our_configs(1000, &cfg);
        assert_eq!(small.len(), 16 + 6);
        assert!(small
            .iter()
            .all(|(_, c)| c.lookahead == 0 || (c.heuristic != Heuristic::Exact && !c.optimize)));
        let mid = our_configs(20_000, &cfg);
        assert_eq!(mid.len(), 12 + 6);
        assert!(mid.iter().all(|(_, c)| c.heuristic != Heuristic::Exact));
        assert_eq!(
            mid.iter()
                .filter(|(_, c)| c.heuristic == Heuristic::Rays)
                .count(),
            4 + 2
        );
        let big = our_configs(1_000_000, &cfg);
        assert_eq!(big.len(), 6 + 6);
        assert!(big.iter().all(|(_, c)| !c.optimize));
        assert!(PredictConfig {
            rays: vec![RayKind::Ao],
            ..PredictConfig::default()
        }
        .check()
        .is_err());
        assert!(PredictConfig {
            epo_alpha: 1.5,
            ..PredictConfig::default()
        }
        .check()
        .is_err());
    }
}
