//! Speed against error (SPEC §5): each point is a variant with its GPU speed and its error, measured
//! on the same scenes and rays in one process.
//!
//! - Ray/triangle test: watertight (Woop et al. 2013) against Moller–Trumbore — Mrays/s against
//!   leaks (misses per million rays from inside closed jittered meshes, at the origin and far from
//!   it) and mismatches against the f64 brute force.
//! - Slab padding 0, 1, 2 ULPs and the default 1 + 2γ(3) (3 ULPs): Mrays/s against false misses
//!   (misses per million rays from inside the same closed meshes, where every ray must hit).
//! - Slab padding on grazed flat boxes ([`super::graze`]): the same paddings against false misses
//!   (rays the f64 brute force hits and the traversal misses) on rays aimed at the edges of flat
//!   boxes and thin slabs, GPU kernel and CPU reference.
//! - Metric (SAH, SIROH, exact): build time and interior-ray Mrays/s against the error of the tree's
//!   predicted cost relative to the measured interior-ray cost. All three metrics use the same split
//!   search on a scene: the sweep up to [`TreeStudyConfig::sweep_limit`] triangles, binned with
//!   [`DEFAULT_BINS`] bins above it (the exact metric's sweep takes minutes on Conference); each
//!   row names its split.
//! - Split search (binned 4, 8, 16, 32 bins, sweep): build time against tree cost and Mrays/s.

use glam::Vec3;
use serde::Serialize;

use super::graze::{self, FalseMisses, References};
use super::meshes::jittered_sphere;
use crate::agreement::compare;
use crate::bench::Spread;
use crate::bvh::{build_triangles, BuildConfig, Heuristic, SplitSearch, DEFAULT_BINS};
use crate::constants::NO_HIT;
use crate::geom::{Aabb, Ray, Triangle};
use crate::gpu::trace::{DeviceTree, RayBatch, TraceBindings, Tracer, TriangleTest, Variant};
use crate::gpu::Gpu;
use crate::layout::{FlatBvh, GpuHit};
use crate::rays::{self, rng::random_f32};
use crate::trace::{brute_closest_f64, triangles_of, TriTest};

/// Result type of the studies.
pub type Result<T> = std::result::Result<T, Box<dyn std::error::Error + Send + Sync>>;

/// One variant's speed and error.
#[derive(Clone, Debug, Serialize)]
pub struct SpeedError {
    /// Study ("triangle test", "slab padding", "metric", "split search").
    pub study: String,
    /// Variant name.
    pub variant: String,
    /// Where it was measured (mesh or scene).
    pub on: String,
    /// Split search of the tree ("sweep", "binned 32"); `None` for the intersection studies.
    pub split: Option<String>,
    /// GPU Mrays/s, median of the timed runs.
    pub mrays_per_s: f64,
    /// GPU Mrays/s min and max over the timed runs.
    pub mrays_range: (f64, f64),
    /// Name of the error measure.
    pub error_name: String,
    /// The error.
    pub error: f64,
    /// Further figures (brute-force mismatches, build ms, tree cost, ...), by name.
    pub extra: Vec<(String, f64)>,
}

/// Timed runs per variant (after one warm-up).
pub const TIMED_RUNS: u32 = 5;

/// Trace `batch` on `set` with `v`: one warm-up, then [`TIMED_RUNS`] timed dispatches in one
/// submission; returns Mrays/s (median, min, max) and the hits.
pub fn timed(
    gpu: &Gpu,
    tracer: &Tracer,
    set: &TraceBindings,
    batch: &RayBatch,
    v: Variant,
) -> Result<(Spread, Vec<GpuHit>)> {
    tracer.trace(gpu, set, batch, v)?;
    let (ns, status) = tracer.trace_repeated(gpu, set, batch, v, TIMED_RUNS)?;
    if status.overflowed > 0 {
        return Err(format!("{} rays overflowed the stack", status.overflowed).into());
    }
    let mrays: Vec<f64> = ns
        .iter()
        .map(|&t| batch.count as f64 / (t * 1e-9) / 1e6)
        .collect();
    Ok((Spread::of(&mrays), batch.hits(gpu)?))
}

/// A paired Δ against the first entry, per cent: (Δ, low, high of its 95 % interval).
pub type PairedDelta = (f64, f64, f64);

/// Paired rounds of [`paired_speeds`].
pub const PAIRED_ROUNDS: usize = 7;

/// Mrays/s of each entry and its paired Δ against `entries[0]`, with the statistics of
/// `siroh bench` ([`crate::stats`]): one warm-up, then [`PAIRED_ROUNDS`] rounds, every entry in
/// one command buffer per round in a seeded position-balanced order. Per entry: Mrays/s (median,
/// min, max over rounds) and, from the second on, Δ Mrays/s = exp(−mean ln(t / t₀)) − 1 over
/// rounds with its 95 % expanded-percentile bootstrap interval over rounds, per cent
/// (Δ, low, high).
pub fn paired_speeds(
    gpu: &Gpu,
    tracer: &Tracer,
    entries: &[(&TraceBindings, Variant)],
    batch: &RayBatch,
    seed: u64,
) -> Result<Vec<(Spread, Option<PairedDelta>)>> {
    let m = entries.len();
    let identity: Vec<usize> = (0..m).collect();
    tracer.trace_paired_variants(gpu, entries, &identity, batch, 1)?;
    let mut ns = Vec::new();
    for round in 0..PAIRED_ROUNDS {
        let order = crate::stats::dispatch_order(m, seed, round, 0);
        let (t, status) = tracer.trace_paired_variants(gpu, entries, &order, batch, 1)?;
        if status.overflowed > 0 {
            return Err(format!("{} rays overflowed the stack", status.overflowed).into());
        }
        ns.push(t);
    }
    Ok((0..m)
        .map(|e| {
            let mrays: Vec<f64> = ns
                .iter()
                .map(|t| batch.count as f64 / (t[e] * 1e-9) / 1e6)
                .collect();
            let units: Vec<Vec<f64>> = ns.iter().map(|t| vec![(t[e] / t[0]).ln()]).collect();
            let delta = (e > 0)
                .then(|| {
                    crate::stats::paired_delta(
                        &units,
                        crate::stats::BOOTSTRAP_RESAMPLES,
                        seed ^ e as u64,
                    )
                })
                .flatten()
                .map(|d| {
                    let (lo, hi) = d.fps_ci_pct();
                    (d.fps_pct(), lo, hi)
                });
            (Spread::of(&mrays), delta)
        })
        .collect())
}

/// A closed jittered sphere of radius `radius` at `center`, and `n` rays from inside it (origins
/// uniform in the inner third of the radius, directions uniform): every one must hit.
pub fn sphere_case(center: Vec3, radius: f32, n: usize, seed: u32) -> (Vec<Triangle>, Vec<Ray>) {
    let tris = jittered_sphere(4, 0.25, seed, center, radius);
    let rays = (0..n as u32)
        .map(|i| {
            let d = rays::uniform_sphere(random_f32(seed, i, 0), random_f32(seed, i, 1));
            let r = radius / 3.0 * random_f32(seed, i, 2).cbrt();
            let o =
                center + rays::uniform_sphere(random_f32(seed, i, 3), random_f32(seed, i, 4)) * r;
            Ray::new(o, d, 0.0, f32::INFINITY)
        })
        .collect();
    (tris, rays)
}

/// The meshes of the leak studies: the same sphere at the origin, at ~(1.5e5, 1e3, −2e5) and at ~1e7.
pub fn leak_cases() -> Vec<(String, Vec3, f32)> {
    vec![
        ("sphere at origin".into(), Vec3::ZERO, 10.0),
        (
            "sphere at (1.5e5, 1e3, -2e5)".into(),
            Vec3::new(1.5e5, 1e3, -2e5),
            10.0,
        ),
        (
            "sphere at (1e7, 1e7, 1e7), r 1e3".into(),
            Vec3::splat(1e7),
            1e3,
        ),
    ]
}

fn flat(tris: &[Triangle]) -> Result<FlatBvh> {
    Ok(build_triangles(tris, &BuildConfig::default())?.flatten(tris))
}

fn misses_per_million(hits: &[GpuHit]) -> f64 {
    hits.iter().filter(|h| h.prim_id == NO_HIT).count() as f64 * 1e6 / hits.len().max(1) as f64
}

/// Triangle-test and slab-padding studies on the closed spheres, `n` rays each (≥ 10^6 for the
/// leak rate to mean "per million"), `brute` of them also against the f64 brute force.
pub fn intersection_studies(gpu: &Gpu, n: usize, brute: usize) -> Result<Vec<SpeedError>> {
    let wt = Variant::closest(false);
    let mt = Variant {
        test: TriangleTest::MollerTrumbore,
        ..wt
    };
    let pads: Vec<(String, Variant)> = (0..3)
        .map(|u| {
            (
                format!("pad {u} ULP"),
                Variant {
                    pad_ulps: Some(u),
                    ..wt
                },
            )
        })
        .chain(std::iter::once((
            "pad 1+2γ(3) = 3 ULP (default)".to_string(),
            wt,
        )))
        .collect();
    // The watertight test's double-precision fallback, where the device has it, beside the f32
    // test that `siroh bench` times on every device (the default kernel here too).
    let wt64 = gpu.info().shader_float64.then_some(Variant {
        test: TriangleTest::WatertightFp64,
        ..wt
    });
    let tests: Vec<(&str, Variant)> = std::iter::once(("watertight", wt))
        .chain(wt64.map(|v| ("watertight + f64 fallback", v)))
        .chain(std::iter::once(("Moller-Trumbore", mt)))
        .collect();
    let mut variants: Vec<Variant> = tests.iter().map(|t| t.1).collect();
    variants.extend(pads.iter().map(|p| p.1).filter(|v| *v != wt));
    let tracer = Tracer::with_fp64(
        gpu,
        &variants,
        2 * TIMED_RUNS.max(variants.len() as u32),
        false,
    )?;
    let mut out = Vec::new();
    for (k, (name, center, radius)) in leak_cases().into_iter().enumerate() {
        let (tris, rays) = sphere_case(center, radius, n, 1000 + k as u32);
        let flat = flat(&tris)?;
        let tree = DeviceTree::upload(gpu, &name, &flat)?;
        let mut batch = RayBatch::new(gpu, rays.len() as u32)?;
        batch.upload(gpu, &rays::to_gpu(&rays))?;
        let set = tracer.bind(&tree, &batch)?;
        let tri_list = triangles_of(&flat);
        let step = (rays.len() / brute.max(1)).max(1);
        let subset: Vec<usize> = (0..rays.len()).step_by(step).take(brute).collect();
        let reference: Vec<GpuHit> = subset
            .iter()
            .map(|&i| {
                let b = brute_closest_f64(&tri_list, &rays[i]);
                GpuHit {
                    t: b.t as f32,
                    prim_id: b.prim_id,
                    u: 0.0,
                    v: 0.0,
                }
            })
            .collect();
        // Every variant timed paired against the default kernel (entry 0), then each traced once
        // more, untimed, for its hits.
        let entries: Vec<(&TraceBindings, Variant)> = variants.iter().map(|v| (&set, *v)).collect();
        let speeds = paired_speeds(gpu, &tracer, &entries, &batch, 0x7417 + k as u64)?;
        type Measured = (Spread, Option<PairedDelta>, Vec<GpuHit>);
        let result = |v: Variant| -> Result<Measured> {
            let e = entries.iter().position(|x| x.1 == v).unwrap_or(0);
            let (_, status) = tracer.trace(gpu, &set, &batch, v)?;
            if status.overflowed > 0 {
                return Err(format!("{} rays overflowed the stack", status.overflowed).into());
            }
            Ok((speeds[e].0, speeds[e].1, batch.hits(gpu)?))
        };
        let delta_extra = |d: Option<PairedDelta>| match d {
            Some((x, lo, hi)) => vec![
                ("paired_delta_mrays_pct".to_string(), x),
                ("paired_ci_lo_pct".to_string(), lo),
                ("paired_ci_hi_pct".to_string(), hi),
            ],
            None => Vec::new(),
        };
        for &(label, v) in &tests {
            let (speed, delta, hits) = result(v)?;
            let sub: Vec<GpuHit> = subset.iter().map(|&i| hits[i]).collect();
            let a = compare(&sub, &reference, 1e-4);
            out.push(SpeedError {
                study: "triangle test".into(),
                variant: label.into(),
                on: name.clone(),
                split: None,
                mrays_per_s: speed.median,
                mrays_range: (speed.min, speed.max),
                error_name: "leaks per million rays from inside".into(),
                error: misses_per_million(&hits),
                extra: [
                    ("rays".to_string(), rays.len() as f64),
                    ("brute_rays".into(), a.rays as f64),
                    ("brute_mismatches".into(), a.mismatches as f64),
                ]
                .into_iter()
                .chain(delta_extra(delta))
                .collect(),
            });
        }
        for (label, v) in &pads {
            let (speed, delta, hits) = result(*v)?;
            out.push(SpeedError {
                study: "slab padding".into(),
                variant: label.clone(),
                on: name.clone(),
                split: None,
                mrays_per_s: speed.median,
                mrays_range: (speed.min, speed.max),
                error_name: "false misses per million rays from inside".into(),
                error: misses_per_million(&hits),
                extra: std::iter::once(("rays".to_string(), rays.len() as f64))
                    .chain(delta_extra(delta))
                    .collect(),
            });
        }
    }
    Ok(out)
}

/// The slab-padding study on the grazed flat boxes ([`graze`]), `n` rays per placement: per padding
/// the GPU kernel's speed and its false misses by box culling (rays the f64 brute force and the
/// box-free f32 watertight test both hit, and the traversal misses), with all its misses against
/// the f64 brute force (which include the f32 triangle test's own rim decisions, the same for every
/// padding), the CPU reference's counts and the per-ray hit/miss disagreements between the two.
pub fn graze_studies(gpu: &Gpu, n: usize) -> Result<Vec<SpeedError>> {
    let pads = graze::paddings();
    let variants: Vec<Variant> = pads
        .iter()
        .map(|p| Variant {
            pad_ulps: p.1,
            ..Variant::closest(false)
        })
        .collect();
    let tracer = Tracer::with_fp64(gpu, &variants, 2 * TIMED_RUNS, false)?;
    let mut out = Vec::new();
    for (k, (name, center, size)) in graze::placements().into_iter().enumerate() {
        let case = graze::graze_case(&name, center, size, n, 2000 + k as u32);
        let flat = flat(&case.triangles)?;
        let refs = References::new(&flat, &case.rays, TriTest::Watertight);
        let tree = DeviceTree::upload(gpu, &name, &flat)?;
        let mut batch = RayBatch::new(gpu, case.rays.len() as u32)?;
        batch.upload(gpu, &rays::to_gpu(&case.rays))?;
        let set = tracer.bind(&tree, &batch)?;
        for ((label, _, factor), v) in pads.iter().zip(&variants) {
            let (speed, hits) = timed(gpu, &tracer, &set, &batch, *v)?;
            let gpu_hit: Vec<bool> = hits.iter().map(|h| h.prim_id != NO_HIT).collect();
            let cpu_hit: Vec<bool> = case
                .rays
                .iter()
                .map(|r| graze::reach(&flat, r, *factor, TriTest::Watertight).prim_id != NO_HIT)
                .collect();
            let g = FalseMisses::count(&gpu_hit, &refs);
            let c = FalseMisses::count(&cpu_hit, &refs);
            let disagree = gpu_hit.iter().zip(&cpu_hit).filter(|(a, b)| a != b).count();
            out.push(SpeedError {
                study: "slab padding, grazed flat boxes".into(),
                variant: label.clone(),
                on: name.clone(),
                split: None,
                mrays_per_s: speed.median,
                mrays_range: (speed.min, speed.max),
                error_name:
                    "false misses by box culling (f64 hits, box-free f32 test hits, GPU misses)"
                        .into(),
                error: g.vs_f64_culled as f64,
                extra: vec![
                    ("rays".into(), g.rays as f64),
                    ("f64_hits".into(), g.f64_hits as f64),
                    ("gpu_misses_vs_f64".into(), g.vs_f64 as f64),
                    ("gpu_vs_no_boxes".into(), g.vs_no_boxes as f64),
                    ("cpu_misses_vs_f64".into(), c.vs_f64 as f64),
                    ("cpu_box_culled".into(), c.vs_f64_culled as f64),
                    ("cpu_vs_no_boxes".into(), c.vs_no_boxes as f64),
                    ("gpu_cpu_disagreements".into(), disagree as f64),
                ],
            });
        }
    }
    Ok(out)
}

/// Settings of [`tree_studies`].
#[derive(Clone, Copy, Debug)]
pub struct TreeStudyConfig {
    /// Interior rays traced through every tree.
    pub interior_rays: usize,
    /// Builds per tree (build time median), except exact-metric trees.
    pub builds: usize,
    /// Builds per exact-metric tree (a binned exact build of Conference takes ~1.5 min here).
    pub exact_builds: usize,
    /// Largest scene (triangles) whose metric study uses the sweep; larger ones use binned
    /// [`DEFAULT_BINS`] for all three metrics.
    pub sweep_limit: usize,
}

impl Default for TreeStudyConfig {
    fn default() -> Self {
        Self {
            interior_rays: 1 << 18,
            builds: 3,
            exact_builds: 1,
            sweep_limit: 20_000,
        }
    }
}

impl TreeStudyConfig {
    /// The split search of the metric study on a scene of `triangles` triangles.
    pub fn metric_split(&self, triangles: usize) -> SplitSearch {
        if triangles <= self.sweep_limit {
            SplitSearch::Sweep
        } else {
            SplitSearch::Binned { bins: DEFAULT_BINS }
        }
    }
}

/// "sweep" or "binned N".
pub fn split_label(s: SplitSearch) -> String {
    match s {
        SplitSearch::Sweep => "sweep".into(),
        SplitSearch::Binned { bins } => format!("binned {bins}"),
    }
}

/// Metric and split-search studies on one scene's triangles.
pub fn tree_studies(
    gpu: &Gpu,
    scene: &str,
    tris: &[Triangle],
    cfg: &TreeStudyConfig,
) -> Result<Vec<SpeedError>> {
    let bounds = tris.iter().fold(Aabb::EMPTY, |b, t| b.union(t.bounds()));
    let rays = rays::interior(&bounds, cfg.interior_rays, 0x1A7E_0001);
    let v = Variant::closest(false);
    let counting = Variant::closest(true);
    let tracer = Tracer::with_fp64(gpu, &[v, counting], 2 * TIMED_RUNS, false)?;
    let mut batch = RayBatch::new(gpu, rays.len() as u32)?;
    batch.upload(gpu, &rays::to_gpu(&rays))?;
    let mut out = Vec::new();
    let metric_split = cfg.metric_split(tris.len());
    let mut configs: Vec<(String, String, BuildConfig)> =
        [Heuristic::Sah, Heuristic::Siroh, Heuristic::Exact]
            .iter()
            .map(|&h| {
                (
                    "metric".to_string(),
                    format!("{} ({})", h.name(), split_label(metric_split)),
                    BuildConfig {
                        heuristic: h,
                        split: metric_split,
                        ..Default::default()
                    },
                )
            })
            .collect();
    for bins in [4, 8, 16, 32] {
        configs.push((
            "split search".into(),
            format!("binned {bins}"),
            BuildConfig {
                split: SplitSearch::Binned { bins },
                ..Default::default()
            },
        ));
    }
    configs.push((
        "split search".into(),
        "sweep".into(),
        BuildConfig {
            split: SplitSearch::Sweep,
            ..Default::default()
        },
    ));
    for (study, label, bcfg) in configs {
        let builds = if bcfg.heuristic == Heuristic::Exact {
            cfg.exact_builds
        } else {
            cfg.builds
        }
        .max(1);
        let mut times = Vec::new();
        let mut bvh = None;
        for _ in 0..builds {
            let b = build_triangles(tris, &bcfg)?;
            times.push(b.build_ms);
            bvh = Some(b);
        }
        let bvh = bvh.ok_or("no build")?;
        let stats = bvh.stats(&bcfg);
        let flat = bvh.flatten(tris);
        let tree = DeviceTree::upload(gpu, &label, &flat)?;
        let set = tracer.bind(&tree, &batch)?;
        let (speed, _) = timed(gpu, &tracer, &set, &batch, v)?;
        tracer.trace(gpu, &set, &batch, counting)?;
        let c = batch.counters(gpu)?;
        let measured = c
            .iter()
            .map(|x| bcfg.ct * x[0] as f64 + bcfg.ci * x[1] as f64)
            .sum::<f64>()
            / c.len().max(1) as f64;
        let predicted = stats.cost_under(bcfg.heuristic);
        let build = Spread::of(&times);
        let (error_name, error) = if study == "metric" {
            (
                "relative error of the predicted interior-ray cost".to_string(),
                (predicted - measured).abs() / measured,
            )
        } else {
            ("SAH cost of the tree".to_string(), stats.sah_cost)
        };
        out.push(SpeedError {
            study,
            variant: label,
            on: scene.to_string(),
            split: Some(split_label(bcfg.split)),
            mrays_per_s: speed.median,
            mrays_range: (speed.min, speed.max),
            error_name,
            error,
            extra: vec![
                ("builds".into(), builds as f64),
                ("build_ms".into(), build.median),
                ("interior_rays".into(), rays.len() as f64),
                ("predicted_cost".into(), predicted),
                ("measured_interior_cost".into(), measured),
                ("sah_cost".into(), stats.sah_cost),
                ("siroh_cost".into(), stats.siroh_cost),
                ("exact_cost".into(), stats.exact_cost),
            ],
        });
    }
    Ok(out)
}
