//! `siroh bench [SCENE ...]`: the paper's table (primary-ray FPS, paired Δ FPS with its 95 %
//! interval, the A/A control, build time, Δ build) and the same comparison per ray distribution,
//! with the counts that make each figure reproducible; JSON (with every raw interval), CSV,
//! Markdown and SVG charts, rewritten atomically after every scene. `siroh bench-report FILE.json`
//! recomputes the tables from such a JSON file alone.

use crate::text::fixed_or_dash as num;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use super::common::{
    check_validation, parse_size, write_file as write, BoxError, GpuOpts, TreeArg, TreeOpts,
};
use super::width::Width;
use super::CliResult;
use crate::bench::{self, BenchConfig, BenchRow, DeltaRow, Progress, SceneResult, Timing};
use crate::bvh::Heuristic;
use crate::gpu::trace::{split_variant_name, KernelChoice, Query};
use crate::rays::RayKind;
use crate::report::plot::{forest, grouped_bars, ForestRow, Series};

/// Arguments of `siroh bench`.
#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Scenes (default: every built-in scene and every bundled scene whose mesh is found).
    pub scenes: Vec<String>,
    /// Heuristics compared, the first being the baseline (and the tree of the A/A control).
    #[arg(long, default_value = "sah,siroh")]
    pub heuristic: String,
    /// A tree built elsewhere (README "Tree files"), for the one scene named: checked against
    /// its triangles, then measured in place of the tree of its heuristic (added to --heuristic
    /// when absent; its rows say split "file").
    #[arg(long = "tree", value_name = "FILE")]
    pub tree_file: Option<PathBuf>,
    /// Ray distributions: primary, shadow, ao, diffuse, interior, exterior, and at most one
    /// file:PATH of rays made elsewhere (siroh's ray format or .npy float32 N×8; traced
    /// closest-hit, the whole file in every frame).
    #[arg(long, default_value = "primary,shadow,diffuse,interior")]
    pub rays: String,
    /// Frames of the flight (evenly spaced over the whole closed flight).
    #[arg(long, default_value_t = 16)]
    pub frames: usize,
    /// Fewest timed rounds over the flight (each round times every frame once, every tree and the
    /// A/A control paired in one command buffer per frame and distribution). One round already
    /// gives an interval (from the variation between frames, which includes the timing noise).
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Rounds stop once every Δ FPS 95 % interval (trees and A/A control) is at most ± this many
    /// per cent wide...
    #[arg(long, default_value_t = 0.5)]
    pub target_ci: f64,
    /// ... or when another round would take a scene's timed rounds past this many seconds.
    #[arg(long, default_value_t = 45.0)]
    pub budget_s: f64,
    /// Most timed rounds per scene.
    #[arg(long, default_value_t = 1000)]
    pub max_rounds: usize,
    /// The traversal kernel timed: watertight (if-if loop), watertight-fp64 (needs shaderFloat64),
    /// moller-trumbore, while-while, speculative, persistent, quantized, quantized-while-while or
    /// quantized-persistent (32-byte quantized nodes, README "Quantized nodes"). The same default
    /// on every device.
    #[arg(long, default_value = "watertight")]
    pub kernel: KernelChoice,
    /// The tree layout timed: 2 (binary trees, default), 4 or 8 (every tree and the control
    /// collapsed to uncompressed wide nodes, `glsl/trace_wide.comp`), 8c (compressed 8-wide,
    /// `glsl/trace_cwbvh.comp`); wide layouts run the watertight test. The rays are the same at
    /// every width (spawned from the first binary tree's hits).
    #[arg(long, default_value = "2")]
    pub width: String,
    /// Base seed of the generated ray sets (interior, exterior, diffuse, AO), the dispatch orders
    /// and the bootstrap.
    #[arg(long, default_value_t = crate::frame::DEFAULT_SEED)]
    pub seed: u32,
    /// Builds per tree for the build-time median.
    #[arg(long, default_value_t = 3)]
    pub build_repeat: usize,
    /// Image size.
    #[arg(long, allow_hyphen_values = true, default_value = "512x512")]
    pub size: String,
    /// AO rays per primary hit (with --rays ao) (1..=64).
    #[arg(long, default_value_t = crate::frame::DEFAULT_AO_RAYS, value_parser = crate::cli::common::parse_ao_rays)]
    pub ao_rays: u32,
    #[command(flatten)]
    pub tree: TreeOpts,
    #[command(flatten)]
    pub gpu: GpuOpts,
    /// Write the results as JSON (SPEC §6: device, config, results; plus every raw interval).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write one CSV row per tree and distribution.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write the tables as Markdown.
    #[arg(long)]
    pub md: Option<PathBuf>,
    /// Write SVG charts (fps.svg, cost.svg, delta.svg: the forest plot) into this directory.
    #[arg(long)]
    pub svg_dir: Option<PathBuf>,
    /// Write one self-contained HTML page (tables, charts, device, command; see `siroh report`).
    #[arg(long)]
    pub html: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Arguments of `siroh bench-report`.
#[derive(clap::Args, Debug)]
pub struct BenchReportArgs {
    /// A JSON file written by `siroh bench --json`.
    #[arg(value_name = "FILE.json")]
    pub input: PathBuf,
    /// Write the recomputed tables as Markdown.
    #[arg(long)]
    pub md: Option<PathBuf>,
    /// Write the recomputed CSV.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write the SVG charts into this directory.
    #[arg(long)]
    pub svg_dir: Option<PathBuf>,
    /// Write the file again with every figure recomputed from its raw intervals, in today's
    /// format (a file written before the current rules for missing figures reads and is written
    /// with `null` where it had zeros); the raw intervals are unchanged.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

struct Bar(ProgressBar);
impl Progress for Bar {
    fn step(&self, msg: &str) {
        self.0.set_message(msg.to_string());
    }
    fn tick(&self) {
        self.0.inc(1);
    }
    fn start(&self, total: u64, msg: &str) {
        self.0.reset();
        self.0.set_length(total);
        self.0.set_message(msg.to_string());
    }
}

/// The device as the JSON names it (SPEC §6).
#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct DeviceJson {
    /// Device name.
    pub name: String,
    /// Device type.
    #[serde(rename = "type")]
    pub device_type: String,
    /// Driver name and version.
    pub driver: String,
    /// Vulkan API version.
    pub api_version: String,
    /// Nanoseconds per timestamp tick.
    pub timestamp_period_ns: f32,
    /// Subgroup size.
    pub subgroup_size: u32,
    /// Whether the device has shaderFloat64.
    #[serde(default)]
    pub shader_float64: bool,
}

impl DeviceJson {
    pub fn describe(&self) -> String {
        format!(
            "{} ({}), driver {}",
            self.name, self.device_type, self.driver
        )
    }
}

/// A scene that did not finish, and why.
#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct FailedScene {
    /// The SCENE argument.
    pub scene: String,
    /// The error, one line.
    pub error: String,
}

/// What `siroh bench --json` writes (and `bench-report` reads).
#[derive(Serialize, Deserialize)]
pub struct BenchJson {
    /// The device.
    pub device: DeviceJson,
    /// What was measured.
    pub config: BenchConfig,
    /// Split search of every tree.
    pub split: String,
    /// Whether every tree was optimized after the top-down build (`--optimize`).
    #[serde(default)]
    pub optimize: bool,
    /// Date of the run (UTC).
    pub date: String,
    /// Every row of every finished scene (SPEC §6 ROW).
    pub results: Vec<BenchRow>,
    /// Every finished scene in full, raw intervals included.
    pub scenes: Vec<SceneResult>,
    /// Scenes that failed.
    #[serde(default)]
    pub failed: Vec<FailedScene>,
    /// The scenes asked for, in order.
    #[serde(default)]
    pub requested: Vec<String>,
    /// Whether every requested scene was attempted (false in files written mid-run).
    #[serde(default)]
    pub complete: bool,
    /// The command line that ran the bench.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command: Option<String>,
}

fn pct(new: f64, base: f64) -> f64 {
    100.0 * (new - base) / base
}

/// The kernel's `// @variant` names for closest and any hit, and their `_split` variants' names
/// with the scenes that ran them (arrays over several storage buffers).
pub(crate) fn kernel_names(k: KernelChoice, w: Width, results: &[SceneResult]) -> String {
    let (file, closest, any) = if w != Width::Binary {
        let file = if w.compressed() {
            "trace_cwbvh/"
        } else {
            "trace_wide/"
        };
        (
            file,
            w.variant(Query::Closest, false).kernel_name(false),
            w.variant(Query::Any, false).kernel_name(false),
        )
    } else {
        (
            "",
            k.variant(Query::Closest, false).kernel_name(k.fp64()),
            k.variant(Query::Any, false).kernel_name(k.fp64()),
        )
    };
    let mut s = format!("`{file}{closest}`/`{file}{any}`");
    let split: Vec<&str> = results
        .iter()
        .filter(|r| r.split_kernels)
        .map(|r| r.scene.as_str())
        .collect();
    if !split.is_empty() {
        let _ = write!(
            s,
            "; `{file}{}`/`{file}{}` (arrays split over several storage buffers) on {}",
            split_variant_name(&closest),
            split_variant_name(&any),
            split.join(", ")
        );
    }
    s
}

/// Per-dispatch GPU ms per frame of slot `e` of `t`: median, min and max over rounds.
fn entry_spread(t: &Timing, e: usize) -> bench::Spread {
    bench::Spread::of(&bench::entry_round_ms(t, e))
}

/// The verdict column: "faster", "slower", "no difference resolved (±x %)", or where there is no
/// 95 % interval (a single paired sample, fewer than [`crate::stats::MIN_INTERVAL_UNITS`]
/// frames) why: [`crate::stats::Delta::short_verdict`], as `siroh kernels` and `siroh wide` say.
fn short_verdict(d: &DeltaRow) -> String {
    d.delta.short_verdict()
}

/// Text in a Markdown table or line, escaped ([`crate::text::md_cell`]: a scene named `p|q`
/// stays one cell).
fn md(s: &str) -> std::borrow::Cow<'_, str> {
    crate::text::md_cell(s)
}

/// "median (min–max)" with `decimals` decimals, "–" where the median is undefined.
fn spread_cell(median: f64, min: f64, max: f64, decimals: usize) -> String {
    if median.is_finite() {
        format!("{median:.decimals$} ({min:.decimals$}–{max:.decimals$})")
    } else {
        "–".into()
    }
}

/// Δ build of `t` against `base`, "+x.x%", or "–" where either has no build time (a tree file).
fn delta_build(t: f64, base: f64) -> String {
    let d = pct(t, base);
    if d.is_finite() {
        format!("{d:+.1}%")
    } else {
        "–".into()
    }
}

/// The A/A warning lines (a control whose interval excludes 0: the run is biased).
pub fn control_warnings(results: &[SceneResult]) -> Vec<String> {
    results
        .iter()
        .flat_map(|r| {
            r.deltas
                .iter()
                .filter(|d| d.control && d.delta.resolved())
                .map(move |d| {
                    format!(
                        "warning: {} {}: the A/A control ({} against {}) gives Δ FPS {}, an interval that excludes 0: this run is biased (order, drift or buffer-placement effects) by about that much",
                        r.scene, d.rays, d.tree, d.baseline, d.delta.cell()
                    )
                })
        })
        .collect()
}

/// The line that says a file was written mid-run (interrupted, or read back from such a JSON):
/// the requested scenes not attempted yet; empty when every one was.
pub fn incomplete_note(f: &BenchJson) -> String {
    let attempted = f.scenes.len() + f.failed.len();
    if f.complete || f.requested.len() <= attempted {
        return String::new();
    }
    let pending = &f.requested[attempted..];
    format!(
        "\n**Incomplete run**: {} of {} requested scene(s) not measured ({}); the JSON says `complete: false`.\n",
        pending.len(),
        f.requested.len(),
        pending.join(", ")
    )
}

/// The paper's table and the per-distribution tables, as Markdown.
pub fn markdown(
    results: &[SceneResult],
    failed: &[FailedScene],
    cfg: &BenchConfig,
    device: &str,
) -> String {
    let mut s = String::new();
    let base = cfg.heuristics[0];
    let _ = writeln!(
        s,
        "Device: {device}. Kernel: {} ({}). {}{}×{} frames, {} frames of each flight, seed {}. Paired design: per frame and distribution every tree and an A/A control (a second copy of the {} tree) in one command buffer, timestamps around each, order position-balanced; rounds until every Δ FPS 95 % interval is within ±{} % or {} s of timed rounds per scene (at least {} round(s)); warm-up until stable; build time median of {}.\n",
        cfg.kernel,
        kernel_names(cfg.kernel, cfg.tree_width, results),
        if cfg.tree_width == Width::Binary {
            String::new()
        } else {
            format!(
                "Every tree collapsed to width {} (`--width`; nodes per ray count wide nodes). ",
                cfg.tree_width
            )
        },
        cfg.width,
        cfg.height,
        cfg.frames,
        cfg.seed,
        base.name(),
        cfg.target_ci_pct,
        cfg.budget_s,
        cfg.repeats,
        cfg.build_repeats
    );
    let all: Vec<_> = results.iter().flat_map(|r| &r.trees).collect();
    let same_build = all.windows(2).all(|w| {
        (
            &w[0].split,
            w[0].lookahead,
            w[0].optimize,
            w[0].optimize_effort,
        ) == (
            &w[1].split,
            w[1].lookahead,
            w[1].optimize,
            w[1].optimize_effort,
        )
    });
    if !same_build {
        let _ = writeln!(
            s,
            "Trees: built differently (a tree read with `--tree`, or per-tree options): each tree's row names its split search.\n"
        );
    } else if let Some(t) = all.first() {
        let _ = writeln!(
            s,
            "Trees: {} split search{}{}.\n",
            t.split,
            if t.lookahead > 0 {
                format!(
                    ", lookahead at the top {} levels (`--lookahead`: each node split as the cheapest under the tree's metric of the proposals' greedy subtrees)",
                    t.lookahead
                )
            } else {
                String::new()
            },
            if t.optimize && t.optimize_effort == Some(crate::bvh::Effort::Fast) {
                ", optimized after the top-down build (`--optimize=fast`: one stage from the metric's own greedy tree, most of the full effort's gain)"
            } else if t.optimize && t.optimize_effort == Some(crate::bvh::Effort::Single) {
                ", optimized after the top-down build (`--optimize=single`: one start from single-primitive leaves, every leaf collapse the optimizer's)"
            } else if t.optimize {
                ", optimized after the top-down build (`--optimize`: each tree the cheapest found under its own metric)"
            } else {
                ", greedy top-down (not optimized)"
            }
        );
    }
    if let Some(f) = &cfg.ray_file {
        let _ = writeln!(
            s,
            "Rays `file`: {} ({} rays, traced closest-hit, the whole file in every frame; {} invalid, traced as clean misses; {} with tmin < 0).\n",
            md(&f.path), f.rays, f.invalid, f.negative_tmin
        );
    }
    if let Some(t) = &cfg.tree_file {
        let h = results
            .iter()
            .flat_map(|r| &r.trees)
            .find(|x| x.split == "file")
            .map_or("?", |x| x.heuristic.name());
        let _ = writeln!(
            s,
            "Tree from {} in place of the {h} tree (its rows: split `file`, no build time).\n",
            md(t)
        );
    }
    let _ = writeln!(
        s,
        "Build times: medians of {} builds per tree on {}; Δ build compares two medians, not paired \
         runs, so it has no interval (`examples/build_bench` times builds paired, with intervals).\n",
        cfg.build_repeats,
        match cfg.threads {
            0 => "an unrecorded number of threads".to_string(),
            1 => "1 thread".to_string(),
            n => format!("{n} threads"),
        }
    );
    let others: Vec<Heuristic> = cfg.heuristics[1..].to_vec();
    let mut head = format!(
        "| Scene | tris | {} FPS (min–max) |",
        base.name().to_uppercase()
    );
    for h in &others {
        let _ = write!(
            head,
            " {} FPS | Δ FPS [95 % CI] | verdict |",
            h.name().to_uppercase()
        );
    }
    let _ = write!(
        head,
        " rounds (stop) | {} build (ms) |",
        base.name().to_uppercase()
    );
    for h in &others {
        let _ = write!(head, " Δ build {} |", h.name());
    }
    let _ = writeln!(s, "{head}");
    let _ = writeln!(s, "|{}", "---|".repeat(head.matches('|').count() - 1));
    let has_primary = |r: &SceneResult| {
        r.rows
            .iter()
            .any(|x| x.tree.heuristic == base && x.rays == RayKind::Primary)
    };
    if !results.is_empty() && !results.iter().any(has_primary) {
        let _ = writeln!(
            s,
            "\n(No row: FPS is of the primary-ray frame, and this run traced no primary rays; the tables per distribution below have the timings.)"
        );
    }
    for r in results {
        let row =
            |h: Heuristic, k: RayKind| r.rows.iter().find(|x| x.tree.heuristic == h && x.rays == k);
        let delta = |name: &str, control: bool| {
            r.deltas.iter().find(|d| {
                d.rays == RayKind::Primary && d.control == control && (control || d.tree == name)
            })
        };
        let Some(p0) = row(base, RayKind::Primary) else {
            continue;
        };
        let _ = write!(
            s,
            "| {} | {} | {} |",
            md(&r.scene),
            p0.tree.triangles,
            spread_cell(p0.fps, 1e3 / p0.gpu_ms_max, 1e3 / p0.gpu_ms_min, 2)
        );
        for &h in &others {
            match (row(h, RayKind::Primary), delta(h.name(), false)) {
                (Some(p), Some(d)) => {
                    let _ = write!(
                        s,
                        " {} | {} | {} |",
                        num(p.fps, 2),
                        d.delta.cell(),
                        short_verdict(d)
                    );
                }
                (Some(p), None) => {
                    let _ = write!(s, " {} | – | – |", num(p.fps, 2));
                }
                _ => s.push_str(" – | – | – |"),
            }
        }
        let _ = write!(
            s,
            " {} ({}) | {} |",
            r.rounds,
            r.stopped,
            num(p0.tree.build_ms, 1)
        );
        for &h in &others {
            match r.trees.iter().find(|t| t.heuristic == h) {
                Some(t) => {
                    let _ = write!(s, " {} |", delta_build(t.build_ms, p0.tree.build_ms));
                }
                None => s.push_str(" – |"),
            }
        }
        s.push('\n');
        // The A/A control row: the baseline against its own copy.
        if let (Some(d), Some(t)) = (
            delta("", true),
            r.timings.iter().find(|t| t.rays == RayKind::Primary),
        ) {
            let sp = entry_spread(t, t.entries.len() - 1);
            let fps = if sp.median > 0.0 {
                1e3 / sp.median
            } else {
                f64::NAN
            };
            let _ = write!(s, "| ↳ {} A/A control | | |", md(&r.scene));
            for (i, _) in others.iter().enumerate() {
                if i == 0 {
                    let _ = write!(
                        s,
                        " {} | {} | {} |",
                        num(fps, 2),
                        d.delta.cell(),
                        short_verdict(d)
                    );
                } else {
                    s.push_str(" | | |");
                }
            }
            if others.is_empty() {
                let _ = write!(
                    s,
                    " {}: {} ({}) |",
                    md(&d.tree),
                    d.delta.cell(),
                    short_verdict(d)
                );
            }
            s.push_str(" | |");
            for _ in &others {
                s.push_str(" |");
            }
            s.push('\n');
        }
    }
    let _ = writeln!(s, "\nΔ FPS = exp(−mean over frames and rounds of ln(t_tree / t_{0})) − 1, paired per frame; 95 % interval: the expanded percentile interval of {1} bootstrap resamples of the frames (each frame's mean over its rounds; rounds resampled too when there is one frame); \"faster\"/\"slower\" only when the interval excludes 0, and no verdict from fewer than {2} frames (with one frame, its rounds), whose interval is not a 95 % interval. FPS (min–max) = 1000 / GPU ms per frame, median (range) over rounds. The A/A row times the {0} tree against a second upload of itself: its interval shows what \"no difference\" looks like on this device.", base.name(), crate::stats::BOOTSTRAP_RESAMPLES, crate::stats::MIN_INTERVAL_UNITS);
    let warnings = control_warnings(results);
    if !warnings.is_empty() {
        s.push('\n');
        for w in &warnings {
            let _ = writeln!(s, "**{}**\n", md(w));
        }
    }
    for f in failed {
        let _ = writeln!(s, "\n**Failed: {}**: {}", md(&f.scene), md(&f.error));
    }
    let _ = writeln!(s, "\nPer distribution (GPU ms per frame: median over rounds of the mean over the flight, min–max over rounds, per dispatch; k = dispatches per timed interval; nodes and triangles per ray from the counting pass; measured cost = C_T·nodes + C_I·tris; predicted costs from each metric, of the tree timed (with `--width`: the wide tree, C_T per wide node)):\n");
    let _ = writeln!(s, "| Scene | rays | tree | k | rays/frame | GPU ms/frame (min–max) | Mrays/s | Δ FPS vs {} [95 % CI] | verdict | nodes/ray | tris/ray | measured cost | pred. SAH | pred. SIROH | pred. exact |", base.name());
    let _ = writeln!(
        s,
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for r in results {
        for &k in &cfg.rays {
            let timing = r.timings.iter().find(|t| t.rays == k);
            let kk = timing.map_or(1, |t| t.k);
            for x in r.rows.iter().filter(|x| x.rays == k) {
                let (delta, verdict) = match r
                    .deltas
                    .iter()
                    .find(|d| d.rays == k && !d.control && d.tree == x.tree.heuristic.name())
                {
                    Some(d) => (d.delta.cell(), short_verdict(d)),
                    None => ("–".into(), "–".into()),
                };
                // The costs of the tree timed: with `--width`, the wide tree's.
                let pred = match &x.tree.wide {
                    Some(w) => (w.sah_cost, w.siroh_cost, w.exact_cost),
                    None => (x.tree.sah_cost, x.tree.siroh_cost, x.tree.exact_cost),
                };
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.2} | {:.2} | {:.2} |",
                    md(&r.scene),
                    k,
                    x.tree.heuristic,
                    kk,
                    x.ray_count / x.frames.max(1) as u64,
                    spread_cell(x.gpu_ms_median, x.gpu_ms_min, x.gpu_ms_max, 2),
                    num(x.mrays_per_s, 2),
                    delta,
                    verdict,
                    num(x.nodes_per_ray, 2),
                    num(x.tris_per_ray, 2),
                    num(x.measured_cost, 2),
                    pred.0,
                    pred.1,
                    pred.2
                );
            }
            if let (Some(t), Some(d)) = (timing, r.deltas.iter().find(|d| d.rays == k && d.control))
            {
                let sp = entry_spread(t, t.entries.len() - 1);
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | | {} | | {} | {} | | | | | | |",
                    md(&r.scene),
                    k,
                    md(&d.tree),
                    t.k,
                    spread_cell(sp.median, sp.min, sp.max, 2),
                    d.delta.cell(),
                    short_verdict(d)
                );
            }
        }
    }
    wide_table(&mut s, results);
    measures_table(&mut s, results);
    let _ = writeln!(
        s,
        "\nRounds per scene: {}.",
        results
            .iter()
            .map(|r| format!(
                "{} {} ({}, {:.0} s timed, warm-up {} passes{})",
                md(&r.scene),
                r.rounds,
                r.stopped,
                r.timed_s,
                r.warmup_passes,
                if r.warmup_stable { "" } else { ", not stable" }
            ))
            .collect::<Vec<_>>()
            .join("; ")
    );
    s
}

/// With `--width`: the wide trees timed beside the binary trees they were collapsed from
/// (nothing for a binary run).
fn wide_table(s: &mut String, results: &[SceneResult]) {
    let rows: Vec<_> = results
        .iter()
        .flat_map(|r| r.trees.iter())
        .filter_map(|t| t.wide.as_ref().map(|w| (t, w)))
        .collect();
    if rows.is_empty() {
        return;
    }
    let _ = writeln!(s, "\nThe trees timed: each binary tree collapsed to the wide layout (costs with C_T per wide node and C_I per triangle, as the kernel traces the layout: for 8c the decoded boxes and the split leaves' extra nodes; the per-distribution table's predicted costs are these):\n");
    let _ = writeln!(s, "| Scene | tree | layout | nodes | leaves | max depth | SAH cost | SIROH cost | exact cost | binary nodes | binary SAH cost | binary SIROH cost |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for (t, w) in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {:.3} | {:.3} | {} | {} | {:.3} | {:.3} |",
            md(&t.scene),
            t.heuristic,
            w.layout,
            w.nodes,
            w.leaves,
            w.max_depth,
            w.sah_cost,
            w.siroh_cost,
            num(w.exact_cost, 3),
            t.nodes,
            t.sah_cost,
            t.siroh_cost
        );
    }
}

/// The EPO and ray-set cost of every tree (nothing when no scene has them: JSON from before).
fn measures_table(s: &mut String, results: &[SceneResult]) {
    use crate::measures::SAMPLE_KINDS;
    let Some(cfg) = results.iter().find_map(|r| r.measures.first()) else {
        return;
    };
    let c = cfg.ray_sample;
    let _ = writeln!(s, "\nTree measures: EPO (end-point overlap, Aila, Karras & Laine 2013: C_T·inner + C_I·leaf-triangle overlap area over the total triangle area) and the ray-set cost (C_T·nodes + C_I·tris per ray, CPU count of a fixed sample: {} frames × {}×{} primary rays, the shadow and diffuse rays from their hits, as many interior rays; mean = primary, shadow, diffuse):\n", c.frames, c.width, c.height);
    let mut head = String::from("| Scene | tree | EPO | EPO inner | EPO leaves |");
    for k in SAMPLE_KINDS {
        let _ = write!(head, " ray-set {k} |");
    }
    head.push_str(" ray-set mean |");
    let _ = writeln!(s, "{head}");
    let _ = writeln!(s, "|{}", "---|".repeat(head.matches('|').count() - 1));
    for r in results {
        for (t, m) in r.trees.iter().zip(&r.measures) {
            let _ = write!(
                s,
                "| {} | {} | {:.4} | {:.4} | {:.4} |",
                md(&r.scene),
                t.heuristic,
                m.epo.epo,
                m.epo.inner,
                m.epo.leaf_tris
            );
            for k in SAMPLE_KINDS {
                match m.cost_of(k) {
                    Some(c) => {
                        let _ = write!(s, " {c:.3} |");
                    }
                    None => s.push_str(" – |"),
                }
            }
            let _ = writeln!(s, " {} |", num(m.ray_set_cost, 3));
        }
    }
}

fn csv(rows: &[&BenchRow]) -> String {
    let mut s = String::from(
        "scene,triangles,heuristic,split,nodes,leaves,max_depth,build_ms,build_ms_min,build_ms_max,sah_cost,siroh_cost,exact_cost,ct,ci,rays,ray_count,frames,repeats,gpu_ms_median,gpu_ms_min,gpu_ms_max,mrays_per_s,fps,nodes_per_ray,tris_per_ray,measured_cost,kernel,delta_fps_pct,delta_ci_lo_pct,delta_ci_hi_pct,width,wide_nodes,wide_leaves,wide_max_depth,wide_sah_cost,wide_siroh_cost,wide_exact_cost\n",
    );
    // Undefined figures (NaN: no rays, no build time; None: no Δ) are empty fields; text fields
    // are quoted where they hold a comma or a quote (RFC 4180).
    let opt = |x: Option<f64>| x.map_or(String::new(), |v| format!("{v:.4}"));
    let f = |x: f64, decimals: usize| {
        if x.is_finite() {
            format!("{x:.decimals$}")
        } else {
            String::new()
        }
    };
    use crate::text::csv_field as q;
    for r in rows {
        let t = &r.tree;
        // The wide tree timed (`--width`); a binary run: width 2 and the rest empty.
        let wide = match &t.wide {
            Some(w) => format!(
                "{},{},{},{},{:.6},{:.6},{}",
                w.layout,
                w.nodes,
                w.leaves,
                w.max_depth,
                w.sah_cost,
                w.siroh_cost,
                f(w.exact_cost, 6)
            ),
            None => "2,,,,,,".into(),
        };
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{:.6},{:.6},{:.6},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{wide}",
            q(&t.scene), t.triangles, t.heuristic, q(&t.split), t.nodes, t.leaves, t.max_depth, f(t.build_ms, 3), f(t.build_ms_min, 3), f(t.build_ms_max, 3),
            t.sah_cost, t.siroh_cost, t.exact_cost, t.ct, t.ci, r.rays, r.ray_count, r.frames, r.repeats, f(r.gpu_ms_median, 4), f(r.gpu_ms_min, 4),
            f(r.gpu_ms_max, 4), f(r.mrays_per_s, 4), f(r.fps, 4), f(r.nodes_per_ray, 4), f(r.tris_per_ray, 4), f(r.measured_cost, 4), r.kernel,
            opt(r.delta_fps_pct), opt(r.delta_ci_lo_pct), opt(r.delta_ci_hi_pct)
        );
    }
    s
}

/// fps.svg, cost.svg and delta.svg (the forest plot of every Δ with its interval).
pub(crate) fn charts(results: &[SceneResult], cfg: &BenchConfig) -> [(&'static str, String); 3] {
    let scenes: Vec<String> = results.iter().map(|r| r.scene.clone()).collect();
    let fps = cfg
        .heuristics
        .iter()
        .map(|&h| {
            let rows: Vec<Option<&BenchRow>> = results
                .iter()
                .map(|r| {
                    r.rows
                        .iter()
                        .find(|x| x.tree.heuristic == h && x.rays == RayKind::Primary)
                })
                .collect();
            Series {
                name: h.name().to_uppercase(),
                values: rows
                    .iter()
                    .map(|r| r.map(|x| x.fps).filter(|x| x.is_finite()))
                    .collect(),
                range: rows
                    .iter()
                    .map(|r| {
                        r.filter(|x| x.fps.is_finite())
                            .map(|x| (1e3 / x.gpu_ms_max, 1e3 / x.gpu_ms_min))
                    })
                    .collect(),
            }
        })
        .collect::<Vec<_>>();
    let groups: Vec<String> = results
        .iter()
        .flat_map(|r| cfg.rays.iter().map(move |k| format!("{} {k}", r.scene)))
        .collect();
    let cost = cfg
        .heuristics
        .iter()
        .map(|&h| Series {
            name: h.name().to_uppercase(),
            values: results
                .iter()
                .flat_map(|r| {
                    cfg.rays.iter().map(move |&k| {
                        r.rows
                            .iter()
                            .find(|x| x.tree.heuristic == h && x.rays == k)
                            .map(|x| x.measured_cost)
                            .filter(|x| x.is_finite())
                    })
                })
                .collect(),
            range: vec![],
        })
        .collect::<Vec<_>>();
    let forest_rows: Vec<ForestRow> = results
        .iter()
        .flat_map(|r| {
            r.deltas.iter().map(move |d| ForestRow {
                label: if d.control {
                    format!("{} {} A/A control", r.scene, d.rays)
                } else {
                    format!("{} {} {} vs {}", r.scene, d.rays, d.tree, d.baseline)
                },
                value: d.delta_fps_pct,
                ci: (
                    d.ci_lo_pct.unwrap_or(f64::NAN),
                    d.ci_hi_pct.unwrap_or(f64::NAN),
                ),
                resolved: d.delta.resolved(),
                control: d.control,
            })
        })
        .collect();
    [
        (
            "fps.svg",
            grouped_bars(
                "Primary-ray FPS by scene (bars: median; lines: min–max over rounds)",
                "frames per second",
                &scenes,
                &fps,
            ),
        ),
        (
            "cost.svg",
            grouped_bars(
                "Measured cost per ray (C_T·nodes + C_I·tris)",
                "cost per ray",
                &groups,
                &cost,
            ),
        ),
        (
            "delta.svg",
            forest(
                &format!(
                    "Paired Δ FPS against {} with 95 % intervals (kernel {}; hollow: A/A control)",
                    cfg.heuristics[0].name(),
                    cfg.kernel
                ),
                "Δ FPS, per cent (positive: faster than the baseline)",
                &forest_rows,
            ),
        ),
    ]
}

/// Write every requested output for the scenes so far (each file atomically).
fn write_outputs(
    json: &BenchJson,
    md: &str,
    args_json: Option<&Path>,
    args_csv: Option<&Path>,
    args_md: Option<&Path>,
    svg_dir: Option<&Path>,
) -> CliResult {
    if let Some(p) = args_json {
        write(p, &(serde_json::to_string_pretty(json)? + "\n"))?;
    }
    if let Some(p) = args_csv {
        let rows: Vec<&BenchRow> = json.scenes.iter().flat_map(|r| r.rows.iter()).collect();
        write(p, &csv(&rows))?;
    }
    if let Some(p) = args_md {
        write(p, md)?;
    }
    if let Some(d) = svg_dir {
        for (name, svg) in charts(&json.scenes, &json.config) {
            write(&d.join(name), &svg)?;
        }
    }
    Ok(())
}

/// Whether `spec` names something `scene::load` can try: a catalogue scene or an existing file.
fn known_scene(spec: &str) -> bool {
    crate::scene::catalog().iter().any(|e| e.name == spec) || Path::new(spec).is_file()
}

/// Run `siroh bench`.
pub fn run(args: &BenchArgs) -> CliResult {
    crate::cli::common::check_outputs(
        &[
            ("--json", args.json.as_deref()),
            ("--csv", args.csv.as_deref()),
            ("--md", args.md.as_deref()),
            ("--html", args.html.as_deref()),
        ],
        &[("--svg-dir", args.svg_dir.as_deref())],
    )?;
    let heuristics: Vec<Heuristic> = args
        .heuristic
        .split(',')
        .map(|h| h.trim().parse())
        .collect::<Result<_, _>>()?;
    crate::cli::common::no_duplicates("--heuristic", &heuristics)?;
    let tree_file = TreeArg::read(args.tree_file.as_deref())?;
    let heuristics = TreeArg::add_heuristic(tree_file.as_ref(), heuristics);
    if let Some(t) = &tree_file {
        if args.scenes.len() != 1 {
            return Err(format!(
                "--tree {}: a tree belongs to one scene; name exactly one (got {})",
                t.path.display(),
                args.scenes.len()
            )
            .into());
        }
        println!("{}", t.describe());
    }
    let selection = crate::rays::RaySelection::parse(&args.rays)?;
    let rays = selection.kinds;
    if heuristics.is_empty() || rays.is_empty() {
        return Err("--heuristic and --rays need at least one entry each".into());
    }
    if args.frames == 0 {
        return Err("--frames 0: give at least one frame".into());
    }
    if args.repeat == 0 || args.build_repeat == 0 {
        return Err("--repeat and --build-repeat must be at least 1".into());
    }
    if args.max_rounds < args.repeat {
        return Err(format!(
            "--max-rounds {} is below --repeat {}",
            args.max_rounds, args.repeat
        )
        .into());
    }
    if !(args.target_ci >= 0.0 && args.target_ci.is_finite()) {
        return Err(format!("--target-ci {}: expected a per cent ≥ 0", args.target_ci).into());
    }
    if !(args.budget_s >= 0.0 && args.budget_s.is_finite()) {
        return Err(format!("--budget-s {}: expected seconds ≥ 0", args.budget_s).into());
    }
    if let Some(w) = few_frames_warning(args.frames, args.max_rounds) {
        eprintln!("{w}");
    }
    let (width, height) = parse_size(&args.size)?;
    if rays.contains(&RayKind::Ao) {
        crate::cli::common::check_ao_frame(width, height, args.ao_rays)?;
    }
    let tree_width = Width::parse(&args.width)?;
    if tree_width != Width::Binary && args.kernel != KernelChoice::Watertight {
        return Err(format!(
            "--kernel {} is a binary kernel; --width {tree_width} times a wide kernel",
            args.kernel
        )
        .into());
    }
    // Every name is checked first, so a typo fails before any work; each scene is loaded when its
    // turn comes, so a mesh that will not load fails that scene only.
    let names: Vec<String> = if args.scenes.is_empty() {
        let dir = crate::scene::scene_dir(args.tree.scene_dir.as_deref());
        crate::scene::catalog()
            .into_iter()
            .filter(|e| e.available(dir.as_deref()))
            .map(|e| e.name)
            .collect()
    } else {
        args.scenes.clone()
    };
    if let Some(bad) = names.iter().find(|n| !known_scene(n)) {
        args.tree.load(bad)?;
    }
    crate::cli::common::no_duplicates("scenes", &names)?;
    let file = match &selection.file {
        Some(path) => {
            let f = crate::rays::file::read_rays(path)?;
            crate::rays::file::check_traceable(path, f.rays.len())?;
            println!(
                "rays from {}: {} rays, {}",
                path.display(),
                f.rays.len(),
                f.invalid.describe()
            );
            Some(f)
        }
        None => None,
    };
    let cfg = BenchConfig {
        heuristics,
        rays,
        frames: args.frames,
        repeats: args.repeat,
        build_repeats: args.build_repeat,
        width,
        height,
        ao_rays: args.ao_rays,
        kernel: args.kernel,
        seed: args.seed,
        target_ci_pct: args.target_ci,
        budget_s: args.budget_s,
        max_rounds: args.max_rounds,
        ray_file: file
            .as_ref()
            .map(|f| bench::RayFileInfo::new(&f.path, &f.rays)),
        tree_file: tree_file.as_ref().map(|t| t.path.display().to_string()),
        tree_width,
        threads: rayon::current_num_threads(),
    };
    let base = args.tree.config(cfg.heuristics[0])?;
    let gpu = args.gpu.open()?;
    let info = gpu.info().clone();
    cfg.kernel.check_device(&info)?;
    println!(
        "bench on {} ({}, driver {}): {} scene(s), trees {}{}, rays {}, kernel {}{}",
        info.name,
        info.device_type,
        info.driver,
        names.len(),
        cfg.heuristics
            .iter()
            .map(|h| h.name())
            .collect::<Vec<_>>()
            .join(", "),
        match (base.optimize, base.lookahead) {
            (true, 0) => format!(" (optimized, {} effort)", base.optimize_effort),
            (false, 0) => String::new(),
            (o, l) => format!(
                " (lookahead {l}{})",
                if o {
                    format!(", optimized, {} effort", base.optimize_effort)
                } else {
                    String::new()
                }
            ),
        },
        cfg.rays
            .iter()
            .map(|k| k.name())
            .collect::<Vec<_>>()
            .join(", "),
        cfg.kernel,
        if cfg.tree_width == Width::Binary {
            String::new()
        } else {
            format!(", trees collapsed to width {}", cfg.tree_width)
        }
    );
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(1)
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}")
            .map_err(|e| e.to_string())?
            .progress_chars("=> "),
    );
    let progress = Bar(bar);
    let device = DeviceJson {
        name: info.name.clone(),
        device_type: info.device_type.clone(),
        driver: info.driver.clone(),
        api_version: info.api_version.clone(),
        timestamp_period_ns: info.timestamp_period_ns,
        subgroup_size: info.subgroup_size,
        shader_float64: info.shader_float64,
    };
    let mut out = BenchJson {
        device,
        config: cfg.clone(),
        split: base.split.to_string(),
        optimize: base.optimize,
        date: today(),
        results: Vec::new(),
        scenes: Vec::new(),
        failed: Vec::new(),
        requested: names.clone(),
        complete: false,
        command: Some(crate::cli::report::command_line()),
    };
    let describe = out.device.describe();
    for (i, name) in names.iter().enumerate() {
        let result = args.tree.load(name).and_then(|s| {
            // Rows are keyed by the scene's name (a mesh's file stem): a second scene of the
            // same name would be read as the first one's.
            if out.scenes.iter().any(|o| o.scene == s.name) {
                return Err(format!(
                    "{name} would be labelled `{}` like an earlier scene in every table: rename the file",
                    s.name
                )
                .into());
            }
            let file_rays = file.as_ref().map(|f| f.rays.as_slice());
            bench::run_scene(
                &gpu,
                &s,
                &base,
                &cfg,
                file_rays,
                tree_file.as_ref(),
                &progress,
            )
        });
        match result {
            Ok(r) => {
                let line = format!(
                    "{}: {:.1} s, {} rounds ({})",
                    r.scene, r.wall_s, r.rounds, r.stopped
                );
                // suspend: printed whether or not the bar is drawn (stderr not a terminal).
                progress.0.suspend(|| eprintln!("{line}"));
                out.results.extend(r.rows.iter().cloned());
                out.scenes.push(r);
            }
            Err(e) => {
                let error = e.to_string().replace('\n', " ");
                progress.0.println(format!(
                    "{name}: failed: {error} (going on with the next scene)"
                ));
                out.failed.push(FailedScene {
                    scene: name.clone(),
                    error,
                });
            }
        }
        out.complete = i + 1 == names.len();
        let md = markdown(&out.scenes, &out.failed, &cfg, &describe) + &incomplete_note(&out);
        write_outputs(
            &out,
            &md,
            args.json.as_deref(),
            args.csv.as_deref(),
            args.md.as_deref(),
            args.svg_dir.as_deref(),
        )?;
        if let Some(p) = &args.html {
            write(p, &crate::cli::report::bench_page(&out, &[])?)?;
        }
    }
    progress.0.finish_and_clear();
    let md = markdown(&out.scenes, &out.failed, &cfg, &describe);
    println!("\n{md}");
    for w in control_warnings(&out.scenes) {
        eprintln!("{w}");
    }
    check_validation(&gpu)?;
    if !out.failed.is_empty() {
        return Err(format!(
            "{} of {} scene(s) failed: {}",
            out.failed.len(),
            names.len(),
            out.failed
                .iter()
                .map(|f| format!("{} ({})", f.scene, f.error))
                .collect::<Vec<_>>()
                .join("; ")
        )
        .into());
    }
    Ok(())
}

/// The warning for a run whose Δ intervals cannot be 95 % intervals: fewer than
/// [`crate::stats::MIN_INTERVAL_UNITS`] frames (more rounds add none, so the rounds go on to the
/// budget), or one frame with fewer rounds than that allowed.
pub(crate) fn few_frames_warning(frames: usize, max_rounds: usize) -> Option<String> {
    let need = crate::stats::MIN_INTERVAL_UNITS;
    if (2..need).contains(&frames) {
        Some(format!(
            "warning: --frames {frames}: too few frames for a 95 % interval (≥ {need} needed): no Δ gets a faster/slower verdict, and no interval meets --target-ci (more rounds add no frame), so the rounds stop after --repeat"
        ))
    } else if frames == 1 && max_rounds < need {
        Some(format!(
            "warning: --frames 1 --max-rounds {max_rounds}: the intervals of one frame resample its rounds, and fewer than {need} are too few for a 95 % interval: no Δ gets a faster/slower verdict"
        ))
    } else {
        None
    }
}

/// Read a `siroh bench --json` file, check what the tables are recomputed from (a heuristic, and
/// every scene's raw intervals: [`bench::check_scenes`]) and recompute every timing figure and Δ
/// from them. A bad file is one error naming it and the first bad field.
pub fn read_bench_json(path: &Path) -> Result<BenchJson, BoxError> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut file: BenchJson = serde_json::from_slice(&bytes)
        .map_err(|e| format!("{}: not a siroh bench JSON file: {e}", path.display()))?;
    if file.config.heuristics.is_empty() {
        return Err(format!("{}: config names no heuristic", path.display()).into());
    }
    if file.scenes.is_empty() && !file.failed.is_empty() {
        return Err(format!(
            "{}: no finished scene to report ({} failed: {})",
            path.display(),
            file.failed.len(),
            file.failed
                .iter()
                .map(|f| f.scene.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        )
        .into());
    }
    bench::check_scenes(&file.scenes).map_err(|e| format!("{}: {e}", path.display()))?;
    for r in &mut file.scenes {
        bench::recompute(r, file.config.seed);
    }
    Ok(file)
}

/// Run `siroh bench-report`: every timing figure and Δ recomputed from the raw intervals of a
/// `siroh bench --json` file, printed as the bench prints them.
pub fn report(args: &BenchReportArgs) -> CliResult {
    crate::cli::common::check_outputs(
        &[
            ("--md", args.md.as_deref()),
            ("--csv", args.csv.as_deref()),
            ("--json", args.json.as_deref()),
        ],
        &[("--svg-dir", args.svg_dir.as_deref())],
    )?;
    let mut file = read_bench_json(&args.input)?;
    file.results = file
        .scenes
        .iter()
        .flat_map(|r| r.rows.iter().cloned())
        .collect();
    let md = markdown(
        &file.scenes,
        &file.failed,
        &file.config,
        &file.device.describe(),
    ) + &incomplete_note(&file);
    println!("{md}");
    let svg = args.svg_dir.as_deref();
    write_outputs(
        &file,
        &md,
        args.json.as_deref(),
        args.csv.as_deref(),
        args.md.as_deref(),
        svg,
    )?;
    Ok(())
}

/// Today's date (UTC) as YYYY-MM-DD, from the system clock.
fn today() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = (secs / 86_400) as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + (m <= 2) as i64;
    format!("{y:04}-{m:02}-{d:02}")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bench JSON of one scene ([`crate::bench::tests::sample_result`]).
    fn sample_file() -> BenchJson {
        BenchJson {
            device: DeviceJson {
                name: "test device".into(),
                device_type: "cpu".into(),
                driver: "test driver".into(),
                api_version: "1.3.0".into(),
                timestamp_period_ns: 1.0,
                subgroup_size: 8,
                shader_float64: false,
            },
            config: BenchConfig {
                heuristics: vec![Heuristic::Sah, Heuristic::Siroh],
                rays: vec![crate::rays::RayKind::Primary],
                frames: 2,
                repeats: 3,
                build_repeats: 1,
                width: 10,
                height: 10,
                ao_rays: 1,
                kernel: KernelChoice::Watertight,
                seed: 1,
                target_ci_pct: 0.5,
                budget_s: 1.0,
                max_rounds: 3,
                ray_file: None,
                tree_file: None,
                tree_width: Width::Binary,
                threads: 1,
            },
            split: "sweep".into(),
            optimize: false,
            date: "2025-01-01".into(),
            results: vec![],
            scenes: vec![crate::bench::tests::sample_result()],
            failed: vec![],
            requested: vec!["s".into()],
            complete: true,
            command: None,
        }
    }

    /// A file written mid-run says which requested scenes it lacks; a finished one says nothing.
    #[test]
    fn an_incomplete_file_names_the_scenes_not_measured() {
        let mut f = sample_file();
        let done = f.scenes.len();
        f.requested = (0..done + 2).map(|i| format!("s{i}")).collect();
        f.complete = false;
        let note = incomplete_note(&f);
        assert!(
            note.contains("**Incomplete run**: 2 of ")
                && note.contains(&format!("(s{done}, s{})", done + 1)),
            "{note}"
        );
        f.complete = true;
        assert_eq!(incomplete_note(&f), "");
        f.complete = false;
        f.requested.truncate(done);
        assert_eq!(incomplete_note(&f), "", "every requested scene attempted");
    }

    /// `bench-report` (and `report --bench`) read a file through [`read_bench_json`]: a good file
    /// is recomputed; a row shorter than `entries`, an impossible interval, `k = 0`, positions
    /// that are no permutation and a file without a finished scene are each one error line
    /// naming the file and the field, never a panic.
    #[test]
    fn bench_report_rejects_impossible_files_in_one_line() {
        let dir = std::env::temp_dir().join(format!("siroh-bench-report-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = serde_json::to_value(sample_file()).unwrap();
        let path = dir.join("b.json");
        let write = |v: &serde_json::Value| std::fs::write(&path, v.to_string()).unwrap();
        write(&good);
        let file = read_bench_json(&path).unwrap();
        assert!((file.scenes[0].rows[0].gpu_ms_median - 1.5).abs() < 1e-12);
        assert_eq!(file.scenes[0].deltas.len(), 2);
        let args = BenchReportArgs {
            input: path.clone(),
            md: Some(dir.join("b.md")),
            csv: None,
            svg_dir: None,
            json: Some(dir.join("again.json")),
        };
        report(&args).unwrap();
        let md = std::fs::read_to_string(dir.join("b.md")).unwrap();
        assert!(md.contains("| s | primary | siroh |"));
        // --json writes the file again, recomputed: it reads back to the same tables, and a
        // second pass writes the same bytes.
        let again = dir.join("again.json");
        let first = std::fs::read_to_string(&again).unwrap();
        let f2 = read_bench_json(&again).unwrap();
        assert_eq!(
            markdown(&f2.scenes, &f2.failed, &f2.config, &f2.device.describe()),
            md
        );
        report(&BenchReportArgs {
            input: again.clone(),
            md: None,
            csv: None,
            svg_dir: None,
            json: Some(dir.join("third.json")),
        })
        .unwrap();
        assert_eq!(
            std::fs::read_to_string(dir.join("third.json")).unwrap(),
            first
        );
        let p = path.display().to_string();
        type Change<'a> = &'a dyn Fn(&mut serde_json::Value);
        let cases: [(Change, String); 6] = [
            (
                &|v| v["scenes"][0]["timings"][0]["gpu_ns"][0][0] = serde_json::json!([2e6]),
                format!("{p}: scenes[0].timings[0].gpu_ns[0][0] has 1 value, entries has 3"),
            ),
            (
                &|v| v["scenes"][0]["timings"][0]["gpu_ns"][0][0] = serde_json::json!([-5, 2e6, 2e6]),
                format!("{p}: scenes[0].timings[0].gpu_ns[0][0][0] = -5 is out of range (a GPU interval in ns: > 0 and at most 1e15)"),
            ),
            (
                &|v| v["scenes"][0]["timings"][0]["k"] = serde_json::json!(0),
                format!("{p}: scenes[0].timings[0].k = 0 is out of range (1..=256)"),
            ),
            (
                &|v| v["scenes"][0]["timings"][0]["position"][1][2] = serde_json::json!([2, 2, 0]),
                format!("{p}: scenes[0].timings[0].position[1][2] = [2, 2, 0] is not a permutation of 0..3 (each entry's place in the command buffer)"),
            ),
            (
                &|v| v["scenes"] = serde_json::json!([]),
                format!("{p}: scenes is empty (no finished scene to report)"),
            ),
            (
                &|v| {
                    v["scenes"] = serde_json::json!([]);
                    v["failed"] = serde_json::json!([{"scene": "a.obj", "error": "x"}]);
                },
                format!("{p}: no finished scene to report (1 failed: a.obj)"),
            ),
        ];
        for (change, expect) in cases {
            let mut v = good.clone();
            change(&mut v);
            write(&v);
            let e = report(&args).unwrap_err().to_string();
            assert_eq!(e, expect);
            assert!(!e.contains('\n'));
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    /// The bench's tables say what `siroh kernels` says of a Δ from one paired sample (one frame,
    /// one round), not "no difference resolved (±0.00 %)".
    #[test]
    fn one_paired_sample_is_named_in_the_tables() {
        let mut file = sample_file();
        let r = &mut file.scenes[0];
        let t = &mut r.timings[0];
        t.rays_per_frame.truncate(1);
        t.gpu_ns = vec![vec![t.gpu_ns[0][0].clone()]];
        t.position = vec![vec![t.position[0][0].clone()]];
        r.rounds = 1;
        for row in &mut r.rows {
            (row.frames, row.ray_count) = (1, 100);
        }
        bench::recompute(r, 1);
        let md = markdown(&file.scenes, &[], &file.config, "test device");
        assert!(!md.contains("±0.00 %"), "{md}");
        // The paper's table (SIROH and the control) and the per-distribution table (both again).
        assert_eq!(
            md.matches("| one paired sample: noise not measured |")
                .count(),
            4,
            "{md}"
        );
    }

    #[test]
    fn today_is_a_date() {
        let t = super::today();
        assert_eq!(t.len(), 10);
        assert!(t.starts_with("20"));
    }

    /// Two frames give no verdict in any table (their "interval" is the range of two frame
    /// means), and the run warns; six frames do get one.
    #[test]
    fn too_few_frames_give_no_verdict_in_the_tables() {
        let file = sample_file();
        let mut r = file.scenes[0].clone();
        bench::recompute(&mut r, 1);
        let md = markdown(&[r], &[], &file.config, "test device");
        assert!(
            !md.contains("| slower |") && !md.contains("| faster |"),
            "{md}"
        );
        assert_eq!(
            md.matches("| too few frames for a 95 % interval (n = 2; ≥ 6 needed) |")
                .count(),
            4,
            "{md}"
        );
        let mut six = crate::bench::tests::sample_with_frames(6);
        bench::recompute(&mut six, 1);
        let md = markdown(&[six], &[], &file.config, "test device");
        assert_eq!(md.matches("| slower |").count(), 2, "{md}");
        assert!(few_frames_warning(2, 1000).unwrap().contains("≥ 6 needed"));
        assert!(few_frames_warning(1, 3).is_some());
        assert!(few_frames_warning(1, 1000).is_none() && few_frames_warning(6, 1).is_none());
    }

    /// A distribution without rays prints "–" for its time, speed and counts (not 0.00), empty
    /// CSV fields; a tree from a file "–" for its build time and Δ build; a scene name with a
    /// comma or a pipe stays one CSV field and one Markdown cell.
    #[test]
    fn undefined_figures_and_odd_names_in_the_tables() {
        let mut file = sample_file();
        let r = &mut file.scenes[0];
        r.scene = "a,b|c".into();
        let mut t = r.timings[0].clone();
        t.rays = RayKind::Shadow;
        t.rays_per_frame = vec![0, 0];
        t.gpu_ns = vec![vec![], vec![]];
        t.position = vec![vec![], vec![]];
        r.timings.push(t);
        let rows: Vec<BenchRow> = r
            .rows
            .iter()
            .map(|x| BenchRow {
                rays: RayKind::Shadow,
                ray_count: 0,
                ..x.clone()
            })
            .collect();
        r.rows.extend(rows);
        for row in &mut r.rows {
            row.tree.scene = "a,b|c".into();
        }
        r.trees[0].split = "file".into();
        r.rows[0].tree.split = "file".into();
        r.rows[2].tree.split = "file".into();
        bench::recompute(r, 1);
        file.config.rays.push(RayKind::Shadow);
        let md = markdown(&file.scenes, &[], &file.config, "test device");
        // The per-distribution rows of the shadow rays: nothing measured.
        let shadow: Vec<&str> = md.lines().filter(|l| l.contains("| shadow |")).collect();
        assert_eq!(shadow.len(), 2, "{md}");
        for l in &shadow {
            assert!(l.contains("| 0 | – | – | – | – | – | – | – |"), "{l}");
            assert!(l.starts_with("| a,b\\|c | shadow |"), "{l}");
        }
        // The paper table: the SAH tree from a file has no build time and no Δ build.
        let paper = md
            .lines()
            .find(|l| l.starts_with("| a,b\\|c | 1 |"))
            .unwrap_or_else(|| panic!("{md}"));
        assert!(paper.ends_with("| 3 (budget) | – | – |"), "{paper}");
        assert!(!paper.contains("-100"), "{paper}");
        let cells = |l: &str| {
            crate::report::html::markdown_to_html(l)
                .matches("<th>")
                .count()
        };
        let head = md
            .lines()
            .find(|l| l.starts_with("| Scene | tris |"))
            .unwrap();
        assert_eq!(cells(paper), cells(head), "{paper}");
        // CSV: as many fields in every row as in the header, the name quoted, undefined empty.
        let rows: Vec<&BenchRow> = file.scenes[0].rows.iter().collect();
        let text = csv(&rows);
        let fields = |l: &str| {
            let (mut n, mut quoted) = (1, false);
            for c in l.chars() {
                match c {
                    '"' => quoted = !quoted,
                    ',' if !quoted => n += 1,
                    _ => {}
                }
            }
            n
        };
        let mut lines = text.lines();
        let header = fields(lines.next().unwrap());
        for l in lines {
            assert_eq!(fields(l), header, "{l}");
            assert!(l.starts_with("\"a,b|c\","), "{l}");
            if l.contains(",shadow,0,") {
                assert!(l.contains(",shadow,0,2,3,,,,,,,,,watertight,"), "{l}");
            }
            if l.contains(",file,") {
                assert!(l.contains(",file,1,1,0,,,,"), "{l}");
            }
        }
    }
}
