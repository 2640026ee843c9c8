//! The measurements of `siroh compare` on one scene: every builder interleaved in one process for
//! the build times, every binary tree priced by our metrics and traced by our CPU traversal for the
//! counts, and the all-cores speed of our CPU traversal, Embree and our Vulkan kernel on the same
//! rays, interleaved round by round.
//!
//! Rays: for every frame of the flight, the 512×512 (or `size`) primary rays, one diffuse bounce
//! per primary hit (spawned on the CPU from the reference tree's hits, the generator of
//! [`crate::frame::generate`]), and one interior ray per pixel; the frames' rays are concatenated
//! into one set per distribution. The reference tree is ours, SAH with the full sweep.

use std::time::Instant;

use serde::Serialize;

use super::embree::{self, Device};
use super::{bvh_crate, embree_builder, obvhs_peer, with_threads};
use crate::agreement::{compare, compare_abs, Agreement, DEFAULT_REL_TOL};
use crate::bench::Spread;
use crate::bvh::{self, BuildConfig, Bvh, Effort, Heuristic, SplitSearch, DEFAULT_BINS};
use crate::cli::width::{WideTree, Width};
use crate::constants::FLAG_STACK_OVERFLOW;
use crate::frame::{self, FrameSpec};
use crate::geom::{Aabb, Ray};
use crate::gpu::trace::{DeviceTree, KernelChoice, Query, RayBatch, Tracer};
use crate::gpu::wide::{DeviceWideTree, WideTracer};
use crate::gpu::Gpu;
use crate::layout::{FlatBvh, GpuHit};
use crate::rays::{self, RayKind};
use crate::scene::Scene;
use crate::trace::{trace_closest_all, TraceResult};

/// Relative t tolerance for Embree against our traversal: the two use different ray/triangle tests
/// (Embree's is not Woop's watertight one), so t agrees to f32 rounding of two different formulas.
pub const EMBREE_REL_TOL: f64 = 1e-4;
/// Absolute t tolerance for Embree, as a fraction of the scene box diagonal (grazing hits, as
/// `siroh validate` allows against the f64 brute force).
pub const EMBREE_ABS_TOL_PER_DIAGONAL: f64 = 1e-5;

/// What to measure.
#[derive(Clone, Debug, Serialize)]
pub struct CompareConfig {
    /// Distributions (closest hit): any of primary, diffuse, interior, exterior.
    pub rays: Vec<RayKind>,
    /// Frames of the flight whose rays are traced.
    pub frames: usize,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Timed rounds of the speed runs (variants interleaved, order alternating).
    pub repeats: usize,
    /// Rounds of the build-time runs (builders interleaved, order alternating).
    pub build_repeats: usize,
    /// Rayon threads of "all threads" (the global pool).
    pub threads: usize,
    /// Wide layouts (`--width 4,8,8c`) of our sweep SAH and SIROH trees also counted by their CPU
    /// references (rows `ours sweep SAH 8c-wide` etc. in the quality table; wide nodes per ray)
    /// and, with a Vulkan device, timed by the wide kernels beside the binary one (speed rows
    /// `ours Vulkan sweep SAH 8c-wide` etc.).
    #[serde(default)]
    pub widths: Vec<Width>,
    /// The binary Vulkan kernel timed (`--kernel`; the wide rows run their own kernels).
    #[serde(default)]
    pub kernel: KernelChoice,
}

/// One builder's build times (and, for binary trees built on one thread, the tree's quality).
#[derive(Clone, Debug, Serialize)]
pub struct BuildRow {
    /// "ours", "obvhs", "bvh" or "embree".
    pub family: &'static str,
    /// The builder, e.g. "binned SAH" or "PLOC medium".
    pub builder: String,
    /// Whether the builder is top-down.
    pub top_down: bool,
    /// Threads used (1 or `CompareConfig::threads`).
    pub threads: usize,
    /// Build wall time over the rounds, ms.
    pub build_ms: Spread,
    /// Every round's time, ms.
    pub samples_ms: Vec<f64>,
}

/// A binary tree converted to ours (or ours): shape, validity and cost under our metrics.
#[derive(Clone, Debug, Serialize)]
pub struct TreeRow {
    /// Tree name, e.g. "ours sweep SIROH", "obvhs PLOC medium", "bvh binned SAH".
    pub tree: String,
    /// Inner nodes plus leaves.
    pub nodes: usize,
    /// Leaves.
    pub leaves: usize,
    /// Deepest node (root = 0).
    pub max_depth: u32,
    /// Largest leaf.
    pub max_leaf: usize,
    /// Cost under SAH (C_T = C_I = 1).
    pub sah_cost: f64,
    /// Cost under SIROH.
    pub siroh_cost: f64,
    /// Cost under the exact interior metric.
    pub exact_cost: f64,
    /// `Bvh::validate`: "ok", or the first invariant broken.
    pub validate: String,
    /// EPO and ray-set cost (C_T = C_I = 1; [`crate::measures`], one ray sample per scene spawned
    /// from the reference tree's hits); None for an invalid tree.
    pub measures: Option<crate::measures::TreeMeasures>,
}

/// One tree on one distribution, counted by our CPU traversal.
#[derive(Clone, Debug, Serialize)]
pub struct QualityRow {
    /// Tree name.
    pub tree: String,
    /// Distribution.
    pub rays: RayKind,
    /// Rays traced.
    pub ray_count: usize,
    /// Inner nodes visited per ray.
    pub nodes_per_ray: f64,
    /// Triangles tested per ray.
    pub tris_per_ray: f64,
    /// nodes_per_ray + tris_per_ray (C_T = C_I = 1).
    pub measured_cost: f64,
    /// Rays whose traversal overflowed the stack.
    pub overflowed: usize,
    /// Hits compared with the reference tree's (same test, so only ties may differ).
    pub vs_reference: Agreement,
}

/// One traversal on one distribution, all cores.
#[derive(Clone, Debug, Serialize)]
pub struct SpeedRow {
    /// Distribution.
    pub rays: RayKind,
    /// Rays per round.
    pub ray_count: usize,
    /// e.g. "ours CPU sweep SAH", "Embree rtcIntersect1", "ours Vulkan sweep SAH".
    pub variant: String,
    /// "cpu" (wall clock) or the Vulkan device's name (timestamps).
    pub timer: String,
    /// Time per round, ms.
    pub ms: Spread,
    /// Rays per second at the median, millions.
    pub mrays_per_s: f64,
    /// Every round's time, ms, in round order (the rounds interleave the variants).
    pub samples_ms: Vec<f64>,
    /// Paired against Embree's `rtcIntersect1` round by round: the bench's Δ (mean log time
    /// ratio with its 95 % bootstrap interval; `fps_pct` is this variant's speed difference).
    pub vs_embree1: Option<crate::stats::Delta>,
    /// Hits compared with our CPU traversal of the reference tree.
    pub vs_reference: Agreement,
}

/// Everything measured on one scene.
#[derive(Clone, Debug, Serialize)]
pub struct SceneCompare {
    /// Scene name.
    pub scene: String,
    /// Triangles.
    pub triangles: usize,
    /// Build times.
    pub builds: Vec<BuildRow>,
    /// Trees priced by our metrics.
    pub trees: Vec<TreeRow>,
    /// Counts per tree and distribution.
    pub quality: Vec<QualityRow>,
    /// Speeds per variant and distribution.
    pub speed: Vec<SpeedRow>,
    /// Embree's device properties.
    pub embree: embree::Properties,
    /// /proc/loadavg (1, 5, 15 min) when the scene started and when it ended.
    pub load_average: [String; 2],
    /// Wall time of the scene's comparison, s.
    pub wall_s: f64,
}

/// The 1-, 5- and 15-minute load averages from /proc/loadavg ("unknown" elsewhere).
pub fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

/// Our builder settings for `heuristic` and `split`, optimized with `optimize`'s effort when
/// given, else defaults (C_T = C_I = 1, leaves ≤ 8).
pub fn our_config(
    heuristic: Heuristic,
    split: SplitSearch,
    optimize: Option<Effort>,
) -> BuildConfig {
    BuildConfig {
        heuristic,
        split,
        optimize: optimize.is_some(),
        optimize_effort: optimize.unwrap_or_default(),
        ..BuildConfig::default()
    }
}

/// Our builders in the comparison: metric, split search, optimizer effort (none: greedy), name.
const OURS: [(Heuristic, SplitSearch, Option<Effort>, &str); 12] = [
    (
        Heuristic::Sah,
        SplitSearch::Binned { bins: DEFAULT_BINS },
        None,
        "binned SAH",
    ),
    (
        Heuristic::Siroh,
        SplitSearch::Binned { bins: DEFAULT_BINS },
        None,
        "binned SIROH",
    ),
    (Heuristic::Sah, SplitSearch::Sweep, None, "sweep SAH"),
    (Heuristic::Siroh, SplitSearch::Sweep, None, "sweep SIROH"),
    (
        Heuristic::Sah,
        SplitSearch::Sweep,
        Some(Effort::Full),
        "sweep SAH optimized",
    ),
    (
        Heuristic::Siroh,
        SplitSearch::Sweep,
        Some(Effort::Full),
        "sweep SIROH optimized",
    ),
    (
        Heuristic::Sah,
        SplitSearch::Sweep,
        Some(Effort::Fast),
        "sweep SAH optimized (fast)",
    ),
    (
        Heuristic::Siroh,
        SplitSearch::Sweep,
        Some(Effort::Fast),
        "sweep SIROH optimized (fast)",
    ),
    (
        Heuristic::Sah,
        SplitSearch::Sweep,
        Some(Effort::Single),
        "sweep SAH optimized (single)",
    ),
    (
        Heuristic::Siroh,
        SplitSearch::Sweep,
        Some(Effort::Single),
        "sweep SIROH optimized (single)",
    ),
    (
        Heuristic::Rays,
        SplitSearch::Binned { bins: DEFAULT_BINS },
        None,
        "binned rays (fitted)",
    ),
    (
        Heuristic::Rays,
        SplitSearch::Sweep,
        None,
        "sweep rays (fitted)",
    ),
];

enum Builder {
    /// One of [`OURS`], on one thread or on all.
    Ours(usize, bool),
    Obvhs(obvhs_peer::Preset, bool),
    BvhCrate(bool),
    Embree(bool),
    /// Embree's builder API with our cost model (binary, converted).
    EmbreeApi(bool),
}

impl Builder {
    fn row(&self, threads: usize) -> (&'static str, String, bool, usize) {
        let t = |all: bool| if all { threads } else { 1 };
        match self {
            Builder::Ours(i, all) => ("ours", OURS[*i].3.to_string(), true, t(*all)),
            Builder::Obvhs(p, all) => ("obvhs", format!("PLOC {p}"), false, t(*all)),
            Builder::BvhCrate(all) => ("bvh", "binned SAH".into(), true, t(*all)),
            Builder::Embree(all) => ("embree", "BVH (medium quality)".into(), true, t(*all)),
            Builder::EmbreeApi(all) => (
                "embree",
                "builder binned SAH (binary, our costs)".into(),
                true,
                t(*all),
            ),
        }
    }
}

/// Name of a converted or own tree.
fn tree_name(family: &str, builder: &str) -> String {
    format!("{family} {builder}")
}

/// Our node count etc. of `tree`, after `validate`.
fn tree_row(name: &str, tree: &Bvh, boxes: &[Aabb]) -> TreeRow {
    let cfg = BuildConfig::default();
    let s = tree.stats(&cfg);
    TreeRow {
        tree: name.to_string(),
        nodes: s.nodes,
        leaves: s.leaves,
        max_depth: s.max_depth,
        max_leaf: s.leaf_size_histogram.len().saturating_sub(1),
        sah_cost: s.sah_cost,
        siroh_cost: s.siroh_cost,
        exact_cost: s.exact_cost,
        validate: match tree.validate(boxes) {
            Ok(()) => "ok".into(),
            Err(e) => e,
        },
        measures: None,
    }
}

/// The rays of `kinds` over `frames` frames, concatenated per distribution; secondaries spawned
/// from the closest hits in `reference`.
pub fn make_rays(
    scene: &Scene,
    reference: &FlatBvh,
    kinds: &[RayKind],
    frames: usize,
    width: u32,
    height: u32,
) -> Vec<(RayKind, Vec<Ray>)> {
    let bounds = scene.bounds();
    let mut out: Vec<(RayKind, Vec<Ray>)> = kinds.iter().map(|&k| (k, Vec::new())).collect();
    for f in 0..frames {
        let spec = FrameSpec {
            frame: f,
            frames,
            width,
            height,
        };
        let primary = frame::primary(scene, &spec);
        let hits: Vec<GpuHit> = trace_closest_all(reference, &primary)
            .iter()
            .map(|r| r.hit)
            .collect();
        for (k, set) in out.iter_mut() {
            let fr = frame::generate(*k, scene, &bounds, &spec, &primary, &hits, 1);
            set.extend(fr.rays);
        }
    }
    out
}

/// Progress messages (stderr in the CLI).
pub trait Log {
    /// One line of progress.
    fn line(&self, msg: &str);
}

/// Measures `scene` (see the module docs). `gpu`: our Vulkan kernel's device, or none to skip it.
pub fn run_scene(
    scene: &Scene,
    cfg: &CompareConfig,
    gpu: Option<&Gpu>,
    log: &dyn Log,
) -> Result<SceneCompare, String> {
    if cfg.rays.is_empty() || cfg.frames == 0 || cfg.repeats == 0 || cfg.build_repeats == 0 {
        return Err("compare needs at least one distribution, frame, repeat and build".into());
    }
    if let Some(k) = cfg.rays.iter().find(|k| k.any_hit()) {
        return Err(format!(
            "compare traces closest hits only; `{k}` is an any-hit distribution"
        ));
    }
    let wall = Instant::now();
    let load_start = load_average();
    let boxes = scene.boxes();
    let n = boxes.len();
    let diagonal = scene.bounds().extent().as_dvec3().length();

    // ---- Builds, interleaved. The fitted metric's field is fitted once, before the timed builds.
    let field = crate::fit::fitted(scene, &crate::fit::process_config())?;
    let dev1 = Device::new(Some(1))?;
    let dev_all = Device::new(None)?;
    let o_input = obvhs_peer::input(&boxes);
    let mut b_input = bvh_crate::input(&boxes);
    let e_input = embree_builder::input(&boxes);
    // Ours on one thread and on all (the optimizer itself is one thread: its trees on one only).
    let mut builders: Vec<Builder> = Vec::new();
    for (i, o) in OURS.iter().enumerate() {
        builders.push(Builder::Ours(i, false));
        if o.2.is_none() {
            builders.push(Builder::Ours(i, true));
        }
    }
    for p in obvhs_peer::Preset::ALL {
        builders.push(Builder::Obvhs(p, false));
        builders.push(Builder::Obvhs(p, true));
    }
    builders.extend([
        Builder::BvhCrate(false),
        Builder::BvhCrate(true),
        Builder::Embree(false),
        Builder::Embree(true),
        Builder::EmbreeApi(false),
        Builder::EmbreeApi(true),
    ]);
    let mut samples = vec![Vec::new(); builders.len()];
    // The last tree of each one-thread binary builder (the one priced and traced).
    let mut trees: Vec<Option<(String, Bvh)>> = (0..builders.len()).map(|_| None).collect();
    let mut embree_scene = None;
    for r in 0..cfg.build_repeats {
        log.line(&format!(
            "{}: build round {}/{}",
            scene.name,
            r + 1,
            cfg.build_repeats
        ));
        for j in 0..builders.len() {
            let i = if r % 2 == 0 {
                j
            } else {
                builders.len() - 1 - j
            };
            let (family, name, _, _) = builders[i].row(cfg.threads);
            let keep = r + 1 == cfg.build_repeats;
            let ms = match &builders[i] {
                Builder::Ours(k, all) => {
                    let c = BuildConfig {
                        rays: Some(field),
                        ..our_config(OURS[*k].0, OURS[*k].1, OURS[*k].2)
                    };
                    let (t, ms) = with_threads((!all).then_some(1), || {
                        let t0 = Instant::now();
                        bvh::build(&boxes, &c).map(|t| (t, t0.elapsed().as_secs_f64() * 1e3))
                    })?
                    .map_err(|e| e.to_string())?;
                    if keep && !all {
                        trees[i] = Some((tree_name(family, &name), t));
                    }
                    ms
                }
                Builder::Obvhs(p, all) => {
                    let (t, ms) =
                        with_threads((!all).then_some(1), || obvhs_peer::build(&o_input, *p))?;
                    if keep && !all {
                        let b = obvhs_peer::to_bvh(&t, n, ms)?;
                        trees[i] = Some((tree_name(family, &name), b));
                    }
                    ms
                }
                Builder::BvhCrate(all) => {
                    let (t, ms) = bvh_crate::build(&mut b_input, *all);
                    if keep && !all {
                        let b = bvh_crate::to_bvh(&t, &b_input, ms)?;
                        trees[i] = Some((tree_name(family, &name), b));
                    }
                    ms
                }
                Builder::EmbreeApi(all) => {
                    let b = embree_builder::build(
                        if *all { &dev_all } else { &dev1 },
                        &e_input,
                        &BuildConfig::default(),
                        embree_builder::Quality::Medium,
                    )?;
                    if keep && !all {
                        trees[i] = Some((tree_name(family, &name), b.to_bvh()?));
                    }
                    b.build_ms
                }
                Builder::Embree(all) => {
                    let s = embree::Scene::build(
                        if *all { &dev_all } else { &dev1 },
                        &scene.triangles,
                    )?;
                    let ms = s.commit_ms;
                    if keep && *all {
                        embree_scene = Some(s);
                    }
                    ms
                }
            };
            samples[i].push(ms);
        }
    }
    let builds: Vec<BuildRow> = builders
        .iter()
        .zip(&samples)
        .map(|(b, s)| {
            let (family, builder, top_down, threads) = b.row(cfg.threads);
            BuildRow {
                family,
                builder,
                top_down,
                threads,
                build_ms: Spread::of(s),
                samples_ms: s.clone(),
            }
        })
        .collect();
    let embree_scene = embree_scene.ok_or("no Embree scene was kept")?;

    // ---- Trees: validate, price, flatten.
    log.line(&format!("{}: pricing and flattening the trees", scene.name));
    let trees: Vec<(String, Bvh)> = trees.into_iter().flatten().collect();
    let mut tree_rows = Vec::new();
    let mut flats = Vec::new();
    for (name, t) in &trees {
        let row = tree_row(name, t, &boxes);
        if row.validate == "ok" {
            flats.push((name.clone(), t.flatten(&scene.triangles)));
        }
        tree_rows.push(row);
    }
    let ref_name = tree_name("ours", OURS[2].3);
    let siroh_name = tree_name("ours", OURS[3].3);
    let flat_of = |name: &str| {
        flats
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, f)| f)
            .ok_or(format!("tree {name} is missing or invalid"))
    };
    let reference = flat_of(&ref_name)?;
    let siroh = flat_of(&siroh_name)?;
    log.line(&format!("{}: EPO and ray-set cost", scene.name));
    let sample = crate::measures::RaySample::new(scene, reference, Default::default());
    for row in tree_rows.iter_mut() {
        if let Some((_, f)) = flats.iter().find(|(n, _)| *n == row.tree) {
            row.measures = Some(crate::measures::measure(f, &sample, 1.0, 1.0));
        }
    }

    // ---- Rays.
    log.line(&format!("{}: making rays", scene.name));
    let sets = make_rays(
        scene, reference, &cfg.rays, cfg.frames, cfg.width, cfg.height,
    );

    // ---- Wide layouts of our sweep SAH and SIROH trees (`widths`), each collapsed under its
    // own metric.
    let mut wides = Vec::new();
    for &w in cfg.widths.iter().filter(|&&w| w != Width::Binary) {
        for o in [&OURS[2], &OURS[3]] {
            let name = tree_name("ours", o.3);
            let t = &trees
                .iter()
                .find(|(n, _)| *n == name)
                .ok_or(format!("tree {name} is missing"))?
                .1;
            let bc = BuildConfig {
                heuristic: o.0,
                split: o.1,
                ..BuildConfig::default()
            };
            let what = format!("scene `{}`, {name}", scene.name);
            let wt = WideTree::build(&what, t, &bc, &boxes, &scene.triangles, w)
                .map_err(|e| e.to_string())?;
            wides.push((format!("{name} {w}-wide"), wt));
        }
    }

    // ---- Counts: every valid tree, our CPU traversal.
    let mut quality = Vec::new();
    let mut ref_hits = Vec::new();
    for (kind, rays) in &sets {
        log.line(&format!(
            "{}: counting {} {kind} rays in {} trees",
            scene.name,
            rays.len(),
            flats.len()
        ));
        let reference_hits: Vec<GpuHit> = trace_closest_all(reference, rays)
            .iter()
            .map(|r| r.hit)
            .collect();
        // One row from a tree's per-ray results (binary or wide: the same counters).
        let row = |tree: &str, res: &[&TraceResult]| {
            let m = rays.len().max(1) as f64;
            let nodes = res.iter().map(|r| r.nodes_visited as u64).sum::<u64>() as f64 / m;
            let tris = res.iter().map(|r| r.tris_tested as u64).sum::<u64>() as f64 / m;
            let hits: Vec<GpuHit> = res.iter().map(|r| r.hit).collect();
            QualityRow {
                tree: tree.to_string(),
                rays: *kind,
                ray_count: rays.len(),
                nodes_per_ray: nodes,
                tris_per_ray: tris,
                measured_cost: nodes + tris,
                overflowed: res
                    .iter()
                    .filter(|r| r.flags & FLAG_STACK_OVERFLOW != 0)
                    .count(),
                vs_reference: compare(&hits, &reference_hits, DEFAULT_REL_TOL),
            }
        };
        for (name, flat) in &flats {
            let res = trace_closest_all(flat, rays);
            quality.push(row(name, &res.iter().collect::<Vec<_>>()));
        }
        for (name, wt) in &wides {
            let res = wt.trace_all(rays, false);
            quality.push(row(
                name,
                &res.iter().map(|r| &r.result).collect::<Vec<_>>(),
            ));
        }
        ref_hits.push(reference_hits);
    }

    // ---- Speed, all cores, interleaved.
    let mut speed = Vec::new();
    // `--kernel` (default: the f32 watertight if-if kernel on every device, what `siroh bench`
    // times), closest hit, no counters.
    let variant = cfg.kernel.variant(Query::Closest, false);
    let tracer = match gpu {
        Some(g) => Some(
            Tracer::with_fp64(g, &[variant], 2, cfg.kernel.fp64()).map_err(|e| e.to_string())?,
        ),
        None => None,
    };
    let device_trees = match gpu {
        Some(g) => [(&ref_name, reference), (&siroh_name, siroh)]
            .into_iter()
            .map(|(name, flat)| {
                DeviceTree::upload_for(g, cfg.kernel, name, flat)
                    .map(|(t, _)| t)
                    .map_err(|e| e.to_string())
            })
            .collect::<Result<Vec<_>, String>>()?,
        None => Vec::new(),
    };
    // The wide kernels (closest hit, no counters; f32 as the binary tracer's) and every wide
    // tree on the device.
    let wide_tracer = match gpu {
        Some(g) if !wides.is_empty() => {
            let mut variants = Vec::new();
            for (_, wt) in &wides {
                let v = wt.width().variant(Query::Closest, false);
                if !variants.contains(&v) {
                    variants.push(v);
                }
            }
            Some(WideTracer::with_fp64(g, &variants, 2, false).map_err(|e| e.to_string())?)
        }
        _ => None,
    };
    let device_wides: Vec<DeviceWideTree> = match gpu {
        Some(g) => wides
            .iter()
            .map(|(name, wt)| wt.upload(g, name).map_err(|e| e.to_string()))
            .collect::<Result<_, _>>()?,
        None => Vec::new(),
    };
    let timer_gpu = gpu.map(|g| g.info().name.clone()).unwrap_or_default();
    for ((kind, rays), reference_hits) in sets.iter().zip(&ref_hits) {
        if rays.is_empty() {
            continue;
        }
        log.line(&format!(
            "{}: timing {} {kind} rays, {} rounds",
            scene.name,
            rays.len(),
            cfg.repeats
        ));
        let coherent = *kind == RayKind::Primary;
        let mut batch = None;
        let mut sets_gpu = Vec::new();
        let mut wide_sets = Vec::new();
        if let (Some(g), Some(t)) = (gpu, &tracer) {
            let cap = u32::try_from(rays.len()).map_err(|_| "too many rays for one batch")?;
            let mut b = RayBatch::new(g, cap).map_err(|e| e.to_string())?;
            b.upload(g, &rays::to_gpu(rays))
                .map_err(|e| e.to_string())?;
            for dt in &device_trees {
                sets_gpu.push(t.bind(dt, &b).map_err(|e| e.to_string())?);
            }
            if let Some(wtr) = &wide_tracer {
                for dw in &device_wides {
                    wide_sets.push(wtr.bind(dw, &b).map_err(|e| e.to_string())?);
                }
            }
            batch = Some(b);
        }
        // Variants: 0 ours CPU SAH, 1 ours CPU SIROH, 2 Embree 1, 3 Embree 8, 4.. ours Vulkan
        // (the binary trees, then the wide ones).
        let mut names = vec![
            (format!("ours CPU {}", OURS[2].3), "cpu".to_string()),
            (format!("ours CPU {}", OURS[3].3), "cpu".to_string()),
            ("Embree rtcIntersect1".to_string(), "cpu".to_string()),
            (
                format!(
                    "Embree rtcIntersect8 ({})",
                    if coherent { "coherent" } else { "incoherent" }
                ),
                "cpu".to_string(),
            ),
        ];
        for (name, _) in [(&ref_name, ()), (&siroh_name, ())] {
            if gpu.is_some() {
                names.push((
                    format!("ours Vulkan {}", name.trim_start_matches("ours ")),
                    timer_gpu.clone(),
                ));
            }
        }
        let first_wide = names.len();
        if gpu.is_some() {
            for (name, _) in &wides {
                names.push((
                    format!("ours Vulkan {}", name.trim_start_matches("ours ")),
                    timer_gpu.clone(),
                ));
            }
        }
        let nv = names.len();
        let mut times = vec![Vec::new(); nv];
        let mut last_hits: Vec<Vec<GpuHit>> = vec![Vec::new(); nv];
        let mut run = |v: usize, record: bool| -> Result<(), String> {
            let (ms, hits) = match v {
                0 | 1 => {
                    let flat = if v == 0 { reference } else { siroh };
                    let t0 = Instant::now();
                    let res = trace_closest_all(flat, rays);
                    let ms = t0.elapsed().as_secs_f64() * 1e3;
                    (ms, res.iter().map(|r| r.hit).collect())
                }
                2 => {
                    let t0 = Instant::now();
                    let h = embree::intersect1_all(&embree_scene, rays);
                    (t0.elapsed().as_secs_f64() * 1e3, h)
                }
                3 => {
                    let t0 = Instant::now();
                    let h = embree::intersect8_all(&embree_scene, rays, coherent);
                    (t0.elapsed().as_secs_f64() * 1e3, h)
                }
                _ => {
                    let (g, t, b) = (
                        gpu.ok_or("no GPU")?,
                        tracer.as_ref().ok_or("no tracer")?,
                        batch.as_ref().ok_or("no batch")?,
                    );
                    let (ns, status) = if v < first_wide {
                        t.trace(g, &sets_gpu[v - 4], b, variant)
                    } else {
                        let w = v - first_wide;
                        let variant = wides[w].1.width().variant(Query::Closest, false);
                        wide_tracer.as_ref().ok_or("no wide tracer")?.trace(
                            g,
                            &wide_sets[w],
                            b,
                            variant,
                        )
                    }
                    .map_err(|e| e.to_string())?;
                    if status.overflowed > 0 {
                        return Err(format!(
                            "{}: {} rays overflowed",
                            names[v].0, status.overflowed
                        ));
                    }
                    let h = if record {
                        b.hits(g).map_err(|e| e.to_string())?
                    } else {
                        Vec::new()
                    };
                    (ns * 1e-6, h)
                }
            };
            if record {
                times[v].push(ms);
                if !hits.is_empty() {
                    last_hits[v] = hits;
                }
            }
            Ok(())
        };
        for v in 0..nv {
            run(v, false)?; // warm-up, not recorded
        }
        for r in 0..cfg.repeats {
            for j in 0..nv {
                let v = if r % 2 == 0 { j } else { nv - 1 - j };
                run(v, true)?;
            }
        }
        for v in 0..nv {
            let s = Spread::of(&times[v]);
            let vs = if (2..=3).contains(&v) {
                compare_abs(
                    &last_hits[v],
                    reference_hits,
                    EMBREE_REL_TOL,
                    EMBREE_ABS_TOL_PER_DIAGONAL * diagonal,
                )
            } else {
                compare(&last_hits[v], reference_hits, DEFAULT_REL_TOL)
            };
            speed.push(SpeedRow {
                rays: *kind,
                ray_count: rays.len(),
                variant: names[v].0.clone(),
                timer: names[v].1.clone(),
                ms: s,
                mrays_per_s: if s.median > 0.0 {
                    rays.len() as f64 / (s.median * 1e-3) / 1e6
                } else {
                    0.0
                },
                samples_ms: times[v].clone(),
                vs_embree1: if v == 2 {
                    None
                } else {
                    let lr: Vec<f64> = times[v]
                        .iter()
                        .zip(&times[2])
                        .map(|(a, b)| (a / b).ln())
                        .collect();
                    crate::stats::paired_delta(&[lr], 4000, 7)
                },
                vs_reference: vs,
            });
        }
    }
    drop(embree_scene);
    let embree = dev_all.properties();
    Ok(SceneCompare {
        scene: scene.name.clone(),
        triangles: n,
        builds,
        trees: tree_rows,
        quality,
        speed,
        embree,
        load_average: [load_start, load_average()],
        wall_s: wall.elapsed().as_secs_f64(),
    })
}
