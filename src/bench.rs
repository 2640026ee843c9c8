//! The paper's experiment (SPEC §1, §3, §6) with a paired design that resolves ~1 % differences
//! (issue 13): for each scene, build one tree per heuristic with the same split search (build time =
//! median of several builds) and upload a second copy of the baseline tree into its own buffers,
//! the A/A control. Per frame and distribution, every tree's dispatch and the control's are recorded
//! in one command buffer with a timestamp pair around each (k back-to-back dispatches per pair
//! where one dispatch is shorter than [`MIN_TIMED_INTERVAL_NS`]), in an order from a seeded
//! position-balancing design ([`stats::dispatch_order`]). Rounds over the whole flight repeat until
//! every Δ's 95 % interval is narrower than the target or the time budget runs out; the warm-up
//! runs until the dispatch time is stable. Every interval's GPU ns is kept (tree × distribution ×
//! frame × round × position), so every figure can be recomputed from the JSON ([`recompute`]).
//! An untimed counting pass gives nodes visited and triangles tested per ray, the
//! device-independent figures that make the result reproducible.
//!
//! Rays are identical for every tree and made on the GPU where they are traced (no upload): primary
//! rays of the frame's camera; shadow, AO and diffuse rays spawned from the first tree's primary hits;
//! interior and exterior sets seeded by `--seed` and the frame. A frame's rays are remade (the same
//! rays: the generation is deterministic) each time a round comes back to it, so only one frame's
//! rays are resident. Rays from a file ([`RayKind::File`]) are uploaded once, before the warm-up,
//! and traced whole in every frame. Nothing is allocated, uploaded or created inside the timed
//! rounds.
//!
//! With a tree width other than 2 ([`BenchConfig::tree_width`], `--width 4|8|8c`) every tree and
//! the control are collapsed to that width and timed and counted through the wide kernel
//! (`glsl/trace_wide.comp` or `glsl/trace_cwbvh.comp`, the watertight test); the rays are still
//! made from the first binary tree's primary hits, so they are the same rays at every width.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::bvh::{BuildConfig, Heuristic};
use crate::cli::common::{build_tree, BoxError, BuiltTree, TreeArg};
use crate::cli::width::{WideTree, Width};
use crate::frame::{self, FrameSpec};
use crate::geom::Ray;
use crate::gpu::spawn::{SecondaryRaygen, SpawnBindings, SpawnSpec};
use crate::gpu::trace::{
    KernelChoice, PrimaryRaygen, Query, RayBatch, RaygenBindings, TraceBindings, Tracer, Variant,
};
use crate::gpu::wide::{trace_paired_mixed, DeviceWideTree, Dispatch, WideBindings, WideTracer};
use crate::gpu::{Gpu, Timestamps};
use crate::rays::file::InvalidRays;
use crate::rays::{self, RayKind};
use crate::scene::Scene;
use crate::stats::{self, Delta};

/// A timed interval shorter than this (one dispatch of the baseline tree on frame 0, measured at
/// the end of the warm-up) is stretched to k back-to-back dispatches of the same frame between one
/// timestamp pair, k = ceil(this / dispatch time): well above timestamp resolution and the gaps
/// between dispatches on a fast device. 1 ms.
pub const MIN_TIMED_INTERVAL_NS: f64 = 1.0e6;
/// Most dispatches per timestamp pair.
pub const MAX_K: u32 = 256;
/// The warm-up stops when the last [`WARMUP_WINDOW`] warm-up passes (every tree, every
/// distribution, frame 0) agree within this relative spread...
pub const WARMUP_TOLERANCE: f64 = 0.05;
/// ... over this many passes ...
pub const WARMUP_WINDOW: usize = 3;
/// ... or after this many passes (reported as not stable).
pub const WARMUP_MAX: usize = 6;

/// What to measure.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BenchConfig {
    /// Heuristics compared (the first is the baseline of every Δ, and the A/A control is a second
    /// copy of its tree).
    pub heuristics: Vec<Heuristic>,
    /// Ray distributions.
    pub rays: Vec<RayKind>,
    /// Frames of the flight traced.
    pub frames: usize,
    /// Fewest timed rounds over the flight (each round times every frame once).
    pub repeats: usize,
    /// Builds per tree for the build-time median.
    pub build_repeats: usize,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// AO rays per primary hit.
    pub ao_rays: u32,
    /// The traversal kernel timed (the same on every device unless asked).
    #[serde(default)]
    pub kernel: KernelChoice,
    /// Base seed of the generated ray sets, the dispatch orders and the bootstrap.
    #[serde(default = "default_seed")]
    pub seed: u32,
    /// Rounds stop once every Δ's 95 % interval has a half-width at most this (Δ FPS, per cent)...
    #[serde(default)]
    pub target_ci_pct: f64,
    /// ... or when another round would take the scene's timed rounds past this many seconds.
    #[serde(default)]
    pub budget_s: f64,
    /// Most timed rounds per scene.
    #[serde(default = "default_max_rounds")]
    pub max_rounds: usize,
    /// The ray file of [`RayKind::File`] in `rays`, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ray_file: Option<RayFileInfo>,
    /// The `--tree` file measured in place of the tree of its heuristic (whose rows then say
    /// split "file"), as named on the command line.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tree_file: Option<String>,
    /// The layout timed: "2" (binary trees, the default), "4", "8" (every tree collapsed to
    /// uncompressed wide nodes) or "8c" (compressed 8-wide); `--width`.
    #[serde(default)]
    pub tree_width: Width,
    /// Worker threads of the CPU work, the builds timed for Δ build among it (`--threads`, else
    /// every core); 0 in files written before it was recorded.
    #[serde(default)]
    pub threads: usize,
}

/// A ray file traced as a distribution: where it came from and what it held.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RayFileInfo {
    /// The file as named on the command line.
    pub path: String,
    /// Rays in it (every one traced, in every frame).
    pub rays: usize,
    /// Rays the kernels reject (traced as clean misses).
    pub invalid: usize,
    /// Valid rays with `tmin < 0`.
    #[serde(default)]
    pub negative_tmin: usize,
}

impl RayFileInfo {
    /// Describe `rays`, read from `path`.
    pub fn new(path: &std::path::Path, rays: &[Ray]) -> RayFileInfo {
        let invalid = InvalidRays::of(rays);
        RayFileInfo {
            path: path.display().to_string(),
            rays: rays.len(),
            invalid: invalid.count,
            negative_tmin: invalid.negative_tmin,
        }
    }
}

fn default_seed() -> u32 {
    frame::DEFAULT_SEED
}

fn default_max_rounds() -> usize {
    1000
}

/// Median, min and max of samples.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Spread {
    /// Median.
    pub median: f64,
    /// Smallest.
    pub min: f64,
    /// Largest.
    pub max: f64,
}

impl Spread {
    /// Of `v` (empty: zeros).
    pub fn of(v: &[f64]) -> Self {
        if v.is_empty() {
            return Self::default();
        }
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        let n = s.len();
        let median = if n % 2 == 1 {
            s[n / 2]
        } else {
            0.5 * (s[n / 2 - 1] + s[n / 2])
        };
        Self {
            median,
            min: s[0],
            max: s[n - 1],
        }
    }
}

/// One tree on one scene: SPEC §6 tree fields.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TreeRow {
    /// Scene name.
    pub scene: String,
    /// Triangles.
    pub triangles: usize,
    /// Heuristic.
    pub heuristic: Heuristic,
    /// Split search.
    pub split: String,
    /// Whether the tree was optimized after the top-down build (`--optimize`).
    #[serde(default)]
    pub optimize: bool,
    /// How hard ("full" or "fast"), `null` when the tree was not optimized (as `siroh build`
    /// writes it). Files written before said "full" for every tree, and before the fast effort
    /// had no such field (full); [`recompute`] reads "full" of a tree not optimized as `null`.
    #[serde(default)]
    pub optimize_effort: Option<crate::bvh::Effort>,
    /// Top levels built with lookahead (`--lookahead`; 0: none).
    #[serde(default)]
    pub lookahead: u32,
    /// Inner nodes plus leaves.
    pub nodes: usize,
    /// Leaves.
    pub leaves: usize,
    /// Deepest node.
    pub max_depth: u32,
    /// Median build time over `build_repeats` builds, ms (NaN, `null` in JSON, for a tree read
    /// from a file: split "file", not built here).
    #[serde(with = "crate::measures::nan_as_null")]
    pub build_ms: f64,
    /// Fastest build, ms (NaN for a tree from a file).
    #[serde(with = "crate::measures::nan_as_null")]
    pub build_ms_min: f64,
    /// Slowest build, ms (NaN for a tree from a file).
    #[serde(with = "crate::measures::nan_as_null")]
    pub build_ms_max: f64,
    /// Predicted cost under SAH.
    pub sah_cost: f64,
    /// Predicted cost under SIROH.
    pub siroh_cost: f64,
    /// Predicted cost under the exact interior metric.
    pub exact_cost: f64,
    /// Predicted cost under the fitted metric (trees built with `rays` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rays_cost: Option<f64>,
    /// C_T.
    pub ct: f64,
    /// C_I.
    pub ci: f64,
    /// With `--width 4|8|8c`: the wide tree collapsed from this one, which is what was timed and
    /// counted (the fields above describe the binary tree it was collapsed from). Absent for
    /// binary runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wide: Option<WideTreeRow>,
}

/// The wide tree a `--width` run timed: its shape and its costs as the kernel traces it
/// ([`WideTree::cost`]: for `8c` the decoded boxes and the split leaves' extra nodes), C_T per wide
/// node and C_I per triangle, so that they compare with the rows' measured costs (which count wide
/// nodes).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct WideTreeRow {
    /// The layout: "4", "8" or "8c".
    pub layout: Width,
    /// Wide nodes (compressed nodes for `8c`, the split leaves' extra nodes included).
    pub nodes: usize,
    /// Leaves.
    pub leaves: usize,
    /// Depth of the deepest leaf (root = 0).
    pub max_depth: u32,
    /// Cost under SAH of the layout traced.
    pub sah_cost: f64,
    /// Cost under SIROH.
    pub siroh_cost: f64,
    /// Cost under the exact interior metric (`null` where the binary tree's was not priced).
    #[serde(with = "crate::measures::nan_as_null")]
    pub exact_cost: f64,
}

impl WideTreeRow {
    /// The row of `w`, its exact cost priced only when `exact`.
    pub fn of(w: &WideTree, ct: f64, ci: f64, exact: bool) -> Self {
        let (nodes, leaves, max_depth) = match w.compressed_stats(false) {
            Some(c) => (c.nodes, c.leaves, c.max_depth),
            None => {
                let s = w.wide().stats(false);
                (s.nodes, s.leaves, s.max_depth)
            }
        };
        Self {
            layout: w.width(),
            nodes,
            leaves,
            max_depth,
            sah_cost: w.cost(Heuristic::Sah, ct, ci),
            siroh_cost: w.cost(Heuristic::Siroh, ct, ci),
            exact_cost: if exact {
                w.cost(Heuristic::Exact, ct, ci)
            } else {
                f64::NAN
            },
        }
    }
}

/// One tree, one distribution: SPEC §6 ROW fields. The timing fields are recomputed from the raw
/// intervals of [`Timing`] by [`recompute`]. A distribution that traced no ray (`ray_count` 0: a
/// flat scene's shadow rays when every primary ray missed) has no time, speed or count per ray:
/// those fields are NaN, `null` in JSON.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BenchRow {
    /// The tree.
    #[serde(flatten)]
    pub tree: TreeRow,
    /// Distribution.
    pub rays: RayKind,
    /// Rays traced per round over the whole flight.
    pub ray_count: u64,
    /// Frames.
    pub frames: usize,
    /// Timed rounds.
    pub repeats: usize,
    /// The kernel timed.
    pub kernel: KernelChoice,
    /// Median over rounds of the mean GPU time per frame, ms (per dispatch: an interval of k
    /// dispatches counts 1/k of its time).
    #[serde(with = "crate::measures::nan_as_null")]
    pub gpu_ms_median: f64,
    /// Fastest round's mean GPU time per frame, ms.
    #[serde(with = "crate::measures::nan_as_null")]
    pub gpu_ms_min: f64,
    /// Slowest round's mean GPU time per frame, ms.
    #[serde(with = "crate::measures::nan_as_null")]
    pub gpu_ms_max: f64,
    /// Rays per second at the median, millions.
    #[serde(with = "crate::measures::nan_as_null")]
    pub mrays_per_s: f64,
    /// Frames per second of this distribution's frame at the median (for `primary`: the SPEC's
    /// frames per second of the primary-ray frame).
    #[serde(with = "crate::measures::nan_as_null")]
    pub fps: f64,
    /// Inner nodes visited per ray (counting pass).
    #[serde(with = "crate::measures::nan_as_null")]
    pub nodes_per_ray: f64,
    /// Triangles tested per ray (counting pass).
    #[serde(with = "crate::measures::nan_as_null")]
    pub tris_per_ray: f64,
    /// C_T·nodes_per_ray + C_I·tris_per_ray.
    #[serde(with = "crate::measures::nan_as_null")]
    pub measured_cost: f64,
    /// Rays that overflowed the stack in any pass (must be 0).
    pub overflowed: u64,
    /// Δ FPS against the baseline tree, per cent (paired; `None` for the baseline itself).
    pub delta_fps_pct: Option<f64>,
    /// Low end of Δ FPS's 95 % interval, per cent.
    pub delta_ci_lo_pct: Option<f64>,
    /// High end.
    pub delta_ci_hi_pct: Option<f64>,
}

/// The raw GPU intervals of one distribution on one scene.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Timing {
    /// Distribution.
    pub rays: RayKind,
    /// What each dispatch slot traced: the trees in `heuristics` order, then the A/A control
    /// (a second upload of the baseline tree).
    pub entries: Vec<String>,
    /// Back-to-back dispatches of the same frame between one timestamp pair.
    pub k: u32,
    /// The baseline's single-dispatch GPU ns on frame 0 at the end of the warm-up, from which `k`
    /// was chosen.
    pub k_probe_ns: f64,
    /// Rays of each frame (0: nothing traced, no samples).
    pub rays_per_frame: Vec<u32>,
    /// `gpu_ns[frame][round][entry]`: GPU ns between the timestamp pair around that entry's `k`
    /// dispatches (multiply by the device's timestamp period already applied).
    pub gpu_ns: Vec<Vec<Vec<f64>>>,
    /// `position[frame][round][entry]`: the entry's place in that command buffer (0 = first).
    pub position: Vec<Vec<Vec<u8>>>,
}

impl Timing {
    /// ln(time of `entry` / time of entry 0) per frame and round.
    pub fn log_ratios(&self, entry: usize) -> Vec<Vec<f64>> {
        self.gpu_ns
            .iter()
            .map(|f| f.iter().map(|r| (r[entry] / r[0]).ln()).collect())
            .collect()
    }
}

/// Longest timed interval a bench JSON may hold, ns (10^15 ns, 11.6 days: no command buffer is
/// timed that long; past it the figures recomputed from the file are meaningless).
pub const MAX_INTERVAL_NS: f64 = 1e15;

impl Timing {
    /// Checks the raw intervals against the format `siroh bench` writes, given the scene's timed
    /// `rounds`: at least two entries (the trees, then the A/A control), `1 <= k <=` [`MAX_K`], one
    /// `rays_per_frame`, `gpu_ns` and `position` list per frame; a frame without rays has no
    /// samples and one with rays one per round; each sample one value per entry, every value
    /// finite, positive and at most [`MAX_INTERVAL_NS`], each `position` a permutation of the
    /// entries' places. The error names the first bad field under `at` (e.g.
    /// `scenes[0].timings[1]`).
    pub fn check(&self, at: &str, rounds: usize) -> Result<(), String> {
        let m = self.entries.len();
        if m < 2 {
            return Err(format!(
                "{at}.entries has {m} name(s); a timing has at least 2 (the trees, then the A/A control)"
            ));
        }
        if !(1..=MAX_K).contains(&self.k) {
            return Err(format!("{at}.k = {} is out of range (1..={MAX_K})", self.k));
        }
        if !(self.k_probe_ns.is_finite() && self.k_probe_ns >= 0.0) {
            return Err(format!(
                "{at}.k_probe_ns = {} is not a finite non-negative time",
                self.k_probe_ns
            ));
        }
        let frames = self.rays_per_frame.len();
        for (name, len) in [
            ("gpu_ns", self.gpu_ns.len()),
            ("position", self.position.len()),
        ] {
            if len != frames {
                return Err(format!(
                    "{at}.{name} has {len} frame(s), rays_per_frame has {frames}"
                ));
            }
        }
        let plural = |n: usize, one: &str| {
            if n == 1 {
                format!("1 {one}")
            } else {
                format!("{n} {one}s")
            }
        };
        for (f, ((&rays, ns), pos)) in self
            .rays_per_frame
            .iter()
            .zip(&self.gpu_ns)
            .zip(&self.position)
            .enumerate()
        {
            if rays == 0 && !ns.is_empty() {
                return Err(format!(
                    "{at}.rays_per_frame[{f}] is 0 but gpu_ns[{f}] has {} (a frame without rays is not timed)",
                    plural(ns.len(), "round")
                ));
            }
            if rays > 0 && ns.len() != rounds {
                return Err(format!(
                    "{at}.gpu_ns[{f}] has {}, the scene has {} (rounds)",
                    plural(ns.len(), "round"),
                    plural(rounds, "round")
                ));
            }
            if pos.len() != ns.len() {
                return Err(format!(
                    "{at}.position[{f}] has {}, gpu_ns[{f}] has {}",
                    plural(pos.len(), "round"),
                    ns.len()
                ));
            }
            for (j, (sample, place)) in ns.iter().zip(pos).enumerate() {
                if sample.len() != m {
                    return Err(format!(
                        "{at}.gpu_ns[{f}][{j}] has {}, entries has {m}",
                        plural(sample.len(), "value")
                    ));
                }
                if let Some(e) = sample
                    .iter()
                    .position(|&x| !(x.is_finite() && x > 0.0 && x <= MAX_INTERVAL_NS))
                {
                    return Err(format!(
                        "{at}.gpu_ns[{f}][{j}][{e}] = {} is out of range (a GPU interval in ns: > 0 and at most {MAX_INTERVAL_NS:e})",
                        crate::text::compact(sample[e])
                    ));
                }
                let mut seen = vec![false; m];
                let permutation = place.len() == m
                    && place.iter().all(|&p| {
                        (p as usize) < m && !std::mem::replace(&mut seen[p as usize], true)
                    });
                if !permutation {
                    return Err(format!(
                        "{at}.position[{f}][{j}] = {place:?} is not a permutation of 0..{m} (each entry's place in the command buffer)"
                    ));
                }
            }
        }
        Ok(())
    }
}

impl SceneResult {
    /// Checks what [`recompute`] reads: at least one timed round, every timing
    /// ([`Timing::check`]), one timing per distribution, and every row backed by a timing of its
    /// distribution that names its tree, with that timing's frames and ray count. The error names
    /// the first bad field under `at` (e.g. `scenes[0]`).
    pub fn check(&self, at: &str) -> Result<(), String> {
        if self.rounds == 0 {
            return Err(format!(
                "{at}.rounds is 0 (a finished scene has at least one timed round)"
            ));
        }
        if self.timings.is_empty() {
            return Err(format!("{at}.timings is empty (one per ray distribution)"));
        }
        for (d, t) in self.timings.iter().enumerate() {
            t.check(&format!("{at}.timings[{d}]"), self.rounds)?;
            if let Some(e) = self.timings[..d].iter().position(|x| x.rays == t.rays) {
                return Err(format!(
                    "{at}.timings[{d}] times {} again (timings[{e}] did)",
                    t.rays
                ));
            }
        }
        for (i, row) in self.rows.iter().enumerate() {
            let name = row.tree.heuristic.name();
            let Some(t) = self.timings.iter().find(|t| t.rays == row.rays) else {
                return Err(format!(
                    "{at}.rows[{i}] ({name}, {}) has no timing of its distribution",
                    row.rays
                ));
            };
            if !t.entries[..t.entries.len() - 1].iter().any(|x| x == name) {
                return Err(format!(
                    "{at}.rows[{i}] ({name}, {}): its timing's entries {:?} do not name the tree",
                    row.rays, t.entries
                ));
            }
            if row.frames != t.rays_per_frame.len() {
                return Err(format!(
                    "{at}.rows[{i}].frames = {}, its timing has {} frame(s)",
                    row.frames,
                    t.rays_per_frame.len()
                ));
            }
            let rays: u64 = t.rays_per_frame.iter().map(|&x| x as u64).sum();
            if row.ray_count != rays {
                return Err(format!(
                    "{at}.rows[{i}].ray_count = {}, its timing's rays_per_frame sum to {rays}",
                    row.ray_count
                ));
            }
        }
        Ok(())
    }
}

/// Checks the scenes of a bench JSON file before [`recompute`]: at least one, each
/// [`SceneResult::check`]. The error names the first bad field (e.g.
/// `scenes[0].timings[0].gpu_ns[0][0] has 1 value, entries has 3`).
pub fn check_scenes(scenes: &[SceneResult]) -> Result<(), String> {
    if scenes.is_empty() {
        return Err("scenes is empty (no finished scene to report)".into());
    }
    for (i, r) in scenes.iter().enumerate() {
        r.check(&format!("scenes[{i}]"))?;
    }
    Ok(())
}

/// One paired difference: a tree (or the A/A control) against the baseline, one distribution.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DeltaRow {
    /// Distribution.
    pub rays: RayKind,
    /// The entry compared (a heuristic's name, or the control's label).
    pub tree: String,
    /// The baseline entry.
    pub baseline: String,
    /// Whether this is the A/A control (the baseline tree against its own copy).
    pub control: bool,
    /// Back-to-back dispatches per timed interval.
    pub k: u32,
    /// The statistic (log space).
    #[serde(flatten)]
    pub delta: Delta,
    /// Δ FPS, per cent.
    pub delta_fps_pct: f64,
    /// 95 % interval of Δ FPS, per cent (`null` for a single paired sample, which has none).
    pub ci_lo_pct: Option<f64>,
    /// High end.
    pub ci_hi_pct: Option<f64>,
    /// Half-width of the interval, per cent (`null` for a single paired sample).
    pub half_width_pct: Option<f64>,
    /// "faster (…)", "slower (…)", "no difference resolved (±x %)", or why there is no 95 %
    /// interval: "one paired sample: noise not measured", "too few frames for a 95 % interval
    /// (n = 3; ≥ 6 needed)" ([`stats::MIN_INTERVAL_UNITS`]).
    pub verdict: String,
}

/// Everything measured on one scene.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SceneResult {
    /// Scene name.
    pub scene: String,
    /// Trees, in `heuristics` order.
    pub trees: Vec<TreeRow>,
    /// Rows, tree-major within each distribution.
    pub rows: Vec<BenchRow>,
    /// Every paired difference, distribution-major, the A/A control last in each distribution.
    pub deltas: Vec<DeltaRow>,
    /// The raw intervals, one per distribution.
    pub timings: Vec<Timing>,
    /// The kernel timed.
    pub kernel: KernelChoice,
    /// Timed rounds over the flight.
    pub rounds: usize,
    /// Why the rounds stopped: "target" (every interval within `target_ci_pct`), "budget" (another
    /// round would pass `budget_s`), "max-rounds", or "too-few-frames" (2 to 5 frames: no number
    /// of rounds gives a 95 % interval, so the fewest rounds, `--repeat`, are run).
    pub stopped: String,
    /// Seconds spent in the timed rounds (ray generation and paired dispatches; the counting pass
    /// of the first round excluded).
    pub timed_s: f64,
    /// Warm-up passes run.
    pub warmup_passes: usize,
    /// Whether the warm-up ended stable (otherwise it hit [`WARMUP_MAX`]).
    pub warmup_stable: bool,
    /// Wall time of the scene's bench, s.
    pub wall_s: f64,
    /// EPO and ray-set cost of each tree, in `trees` order ([`crate::measures`]); empty in JSON
    /// written before they were measured.
    #[serde(default)]
    pub measures: Vec<crate::measures::TreeMeasures>,
    /// Whether the timed trees' arrays exceeded one storage buffer, so the `_split` variants of
    /// the kernels ran (false in JSON written before they existed).
    #[serde(default)]
    pub split_kernels: bool,
}

/// Progress reporting (a bar on stderr in the CLI; nothing in tests).
pub trait Progress {
    /// Set the message of the current step.
    fn step(&self, msg: &str);
    /// Advance by one unit of `total` (set by `start`).
    fn tick(&self);
    /// Start a phase of `total` units.
    fn start(&self, total: u64, msg: &str);
}

/// No progress output.
pub struct Quiet;
impl Progress for Quiet {
    fn step(&self, _: &str) {}
    fn tick(&self) {}
    fn start(&self, _: u64, _: &str) {}
}

/// The tree's row; `builds` are its build times, ms (none for a tree read from a file: NaN).
fn tree_row(scene: &Scene, b: &BuiltTree, builds: &[f64]) -> TreeRow {
    let s = if builds.is_empty() {
        Spread {
            median: f64::NAN,
            min: f64::NAN,
            max: f64::NAN,
        }
    } else {
        Spread::of(builds)
    };
    TreeRow {
        scene: scene.name.clone(),
        triangles: scene.triangles.len(),
        heuristic: b.cfg.heuristic,
        split: b.cfg.split.to_string(),
        optimize: b.cfg.optimize,
        optimize_effort: b.cfg.optimize.then_some(b.cfg.optimize_effort),
        lookahead: b.cfg.lookahead,
        nodes: b.stats.nodes,
        leaves: b.stats.leaves,
        max_depth: b.stats.max_depth,
        build_ms: s.median,
        build_ms_min: s.min,
        build_ms_max: s.max,
        sah_cost: b.stats.sah_cost,
        siroh_cost: b.stats.siroh_cost,
        exact_cost: b.stats.exact_cost,
        rays_cost: b.stats.rays_cost,
        ct: b.cfg.ct,
        ci: b.cfg.ci,
        wide: None,
    }
}

/// Per (tree, distribution) counting-pass accumulators.
#[derive(Default, Clone)]
struct Counts {
    rays: u64,
    nodes: u64,
    tris: u64,
    overflowed: u64,
}

/// What makes one frame's rays: the primary raygen, the first tree's closest-hit pass that the
/// secondaries spawn from, and the spawner.
struct FrameMaker<'a> {
    scene: &'a Scene,
    cfg: &'a BenchConfig,
    raygen: &'a PrimaryRaygen,
    raygen_set: &'a RaygenBindings,
    tracer: &'a Tracer,
    primary_set: &'a TraceBindings,
    spawner: &'a SecondaryRaygen,
    spawn_sets: &'a [SpawnBindings],
}

impl FrameMaker<'_> {
    /// Make frame `f`'s rays of every distribution (deterministic: the same rays each time).
    fn make(
        &self,
        gpu: &Gpu,
        f: usize,
        primary: &mut RayBatch,
        batches: &mut [RayBatch],
    ) -> Result<(), BoxError> {
        let cfg = self.cfg;
        let camera = self.scene.camera(f, cfg.frames);
        self.raygen.generate(
            gpu,
            self.raygen_set,
            primary,
            &camera,
            cfg.width,
            cfg.height,
        )?;
        let closest = cfg.kernel.variant(Query::Closest, false);
        self.tracer.trace(gpu, self.primary_set, primary, closest)?;
        let bounds = self.scene.bounds();
        for (d, &kind) in cfg.rays.iter().enumerate() {
            // Primary rays were made above; file rays were uploaded once.
            if kind != RayKind::Primary && kind != RayKind::File {
                let spec = SpawnSpec {
                    kind,
                    light: self.scene.light.position,
                    seed: frame::seed_with(cfg.seed, kind, f),
                    ao_rays: cfg.ao_rays,
                    ao_distance: rays::default_ao_distance(&bounds),
                    bounds,
                    count: primary.count,
                };
                self.spawner
                    .generate(gpu, &self.spawn_sets[d], primary, &mut batches[d], &spec)?;
            }
        }
        Ok(())
    }
}

/// The timed (no counters) variant of distribution `kind`.
fn timed_variant(kernel: KernelChoice, kind: RayKind) -> Variant {
    kernel.variant(query_of(kind), false)
}

/// The seed of distribution `d`'s dispatch orders.
fn order_seed(seed: u32, d: usize) -> u64 {
    (seed as u64) << 8 ^ d as u64
}

/// The wide trees of a `--width 4|8|8c` run: the kernels, a timestamp pool for the paired
/// submission, every tree and the control collapsed and uploaded, bound to every batch.
struct WideRun {
    tracer: WideTracer,
    timestamps: Timestamps,
    width: Width,
    /// Kept alive for the bindings.
    trees: Vec<DeviceWideTree>,
    primary_sets: Vec<WideBindings>,
    sets: Vec<Vec<WideBindings>>,
}

/// One paired submission of every entry over `batch` in `order`, `k` dispatches per interval:
/// binary trees through `tracer`, or (with `wide`) wide trees through the wide kernel.
#[allow(clippy::too_many_arguments)]
fn paired(
    gpu: &Gpu,
    tracer: &Tracer,
    binary: &[TraceBindings],
    wide: Option<(&WideRun, &[WideBindings])>,
    order: &[usize],
    batch: &RayBatch,
    kernel: KernelChoice,
    kind: RayKind,
    k: u32,
) -> Result<(Vec<f64>, crate::gpu::trace::TraceStatus), BoxError> {
    Ok(match wide {
        None => {
            let refs: Vec<&TraceBindings> = binary.iter().collect();
            tracer.trace_paired(gpu, &refs, order, batch, timed_variant(kernel, kind), k)?
        }
        Some((w, sets)) => {
            let v = w.width.variant(query_of(kind), false);
            let entries: Vec<Dispatch> = sets
                .iter()
                .map(|s| Dispatch::Wide(&w.tracer, s, v))
                .collect();
            trace_paired_mixed(gpu, &w.timestamps, &entries, order, batch, k)?
        }
    })
}

/// The query of distribution `kind`.
fn query_of(kind: RayKind) -> Query {
    if kind.any_hit() {
        Query::Any
    } else {
        Query::Closest
    }
}

/// Run the bench on one scene with builder settings `base` (its heuristic is replaced by each of
/// `cfg.heuristics`). `file_rays` are the rays of [`RayKind::File`] when `cfg.rays` names it;
/// `tree_file` is measured in place of the tree of its heuristic (read once, no build time).
#[allow(clippy::too_many_arguments)]
pub fn run_scene(
    gpu: &Gpu,
    scene: &Scene,
    base: &BuildConfig,
    cfg: &BenchConfig,
    file_rays: Option<&[Ray]>,
    tree_file: Option<&TreeArg>,
    progress: &dyn Progress,
) -> Result<SceneResult, BoxError> {
    if cfg.heuristics.is_empty()
        || cfg.rays.is_empty()
        || cfg.frames == 0
        || cfg.repeats == 0
        || cfg.build_repeats == 0
        || cfg.max_rounds < cfg.repeats
    {
        return Err(
            "bench needs at least one heuristic, ray distribution, frame, repeat and build, and max rounds ≥ repeats".into(),
        );
    }
    let file_rays = match (cfg.rays.contains(&RayKind::File), file_rays) {
        (false, _) => &[][..],
        (true, Some(r)) if !r.is_empty() && r.len() < u32::MAX as usize => r,
        (true, Some(r)) => {
            return Err(format!(
                "the ray file holds {} rays: 1 to 2^32 − 2 are traced",
                r.len()
            )
            .into())
        }
        (true, None) => return Err("--rays names a ray file, but no rays were read".into()),
    };
    // Before building anything: the triangle arrays alone (48 B each, in every tree, the A/A copy
    // and the spawn kernel's scene-order copy, all on the device at once) must fit the
    // device-local heap; the nodes and ray batches come on top (each buffer is checked again).
    let heap = gpu.info().device_local_heap_bytes;
    let copies = cfg.heuristics.len() as u64 + 2;
    let tri_bytes = std::mem::size_of::<crate::layout::GpuTriangle>() as u64;
    let least = copies * scene.triangles.len() as u64 * tri_bytes;
    if heap > 0 && least > heap {
        return Err(format!(
            "scene `{}`: {} triangles need at least {least} bytes of device-local memory ({copies} \
             copies of {tri_bytes} B per triangle: {} trees, the A/A control and the spawn kernel's; \
             nodes not counted), more than the device-local heap ({heap} bytes)",
            scene.name,
            scene.triangles.len(),
            cfg.heuristics.len()
        )
        .into());
    }
    let wall = Instant::now();
    // Build every tree `build_repeats` times (median), keep the last.
    let mut built = Vec::new();
    let mut tree_rows = Vec::new();
    for &h in &cfg.heuristics {
        if let Some(t) = tree_file.filter(|t| t.file.heuristic == h) {
            let b = t.built(
                scene,
                &BuildConfig {
                    heuristic: h,
                    ..*base
                },
            )?;
            // Not built here: no build time.
            let mut row = tree_row(scene, &b, &[]);
            row.split = "file".into();
            tree_rows.push(row);
            built.push(b);
            continue;
        }
        progress.start(
            cfg.build_repeats as u64,
            &format!("{}: building {h} tree", scene.name),
        );
        let c = BuildConfig {
            heuristic: h,
            ..*base
        };
        let mut times = Vec::new();
        let mut last = None;
        for _ in 0..cfg.build_repeats {
            let b = build_tree(scene, &c)?;
            times.push(b.stats.build_ms);
            last = Some(b);
            progress.tick();
        }
        let b = last.ok_or("no build")?;
        tree_rows.push(tree_row(scene, &b, &times));
        built.push(b);
    }
    let nt = built.len();
    // EPO and the ray-set cost (CPU), on one ray sample spawned from the first tree's hits.
    progress.step(&format!("{}: EPO and ray-set cost", scene.name));
    let sample = crate::measures::RaySample::new(scene, &built[0].flat, Default::default());
    let measures = built
        .iter()
        .map(|b| crate::measures::measure(&b.flat, &sample, b.cfg.ct, b.cfg.ci))
        .collect();
    let baseline = cfg.heuristics[0].name();
    // With a quantized kernel, each tree also as quantized nodes (crate::qbvh).
    let upload = |name: &str, b: &crate::cli::common::BuiltTree| {
        let what = format!("{} {name}", scene.name);
        crate::cli::common::upload_binary(gpu, cfg.kernel, name, &b.flat, &what).map(|t| t.0)
    };
    let mut device_trees = built
        .iter()
        .map(|b| upload(b.cfg.heuristic.name(), b))
        .collect::<Result<Vec<_>, _>>()?;
    // The A/A control: the baseline tree again, in buffers of its own.
    let control_label = format!("{baseline} (A/A copy)");
    device_trees.push(upload(&control_label, &built[0])?);
    let m = device_trees.len();
    let mut entries: Vec<String> = cfg.heuristics.iter().map(|h| h.name().into()).collect();
    entries.push(control_label);

    let spec0 = FrameSpec {
        frame: 0,
        frames: cfg.frames,
        width: cfg.width,
        height: cfg.height,
    };
    let pixels = spec0.pixels() as u32;
    let capacity = |k: RayKind| match k {
        RayKind::Ao => pixels * cfg.ao_rays.max(1),
        RayKind::File => file_rays.len() as u32,
        _ => pixels,
    };
    let variants: Vec<Variant> = [false, true]
        .iter()
        .flat_map(|&c| {
            [
                cfg.kernel.variant(Query::Closest, c),
                cfg.kernel.variant(Query::Any, c),
            ]
        })
        .collect();
    let tracer = Tracer::with_fp64(gpu, &variants, 2 * m as u32, cfg.kernel.fp64())?;
    // One batch for the primary pass and one per distribution, bound to every tree, made once.
    let raygen = PrimaryRaygen::new(gpu)?;
    let mut primary_batch = RayBatch::new(gpu, pixels)?;
    let raygen_set = raygen.bind(&primary_batch)?;
    let primary_sets: Vec<TraceBindings> = device_trees
        .iter()
        .map(|t| tracer.bind(t, &primary_batch))
        .collect::<Result<_, _>>()?;
    let mut batches: Vec<RayBatch> = cfg
        .rays
        .iter()
        .map(|&k| RayBatch::new(gpu, capacity(k)))
        .collect::<Result<_, _>>()?;
    let sets: Vec<Vec<TraceBindings>> = batches
        .iter()
        .map(|b| {
            device_trees
                .iter()
                .map(|t| tracer.bind(t, b))
                .collect::<Result<Vec<_>, _>>()
        })
        .collect::<Result<_, _>>()?;
    for (d, &kind) in cfg.rays.iter().enumerate() {
        if kind == RayKind::File {
            batches[d].upload(gpu, &rays::to_gpu(file_rays))?;
        }
    }
    let wide = if cfg.tree_width == Width::Binary {
        None
    } else {
        if cfg.kernel != KernelChoice::Watertight {
            return Err(format!(
                "--kernel {} is a binary kernel; --width {} times a wide kernel",
                cfg.kernel, cfg.tree_width
            )
            .into());
        }
        progress.step(&format!(
            "{}: collapsing the trees to width {}",
            scene.name, cfg.tree_width
        ));
        let boxes = scene.boxes();
        let mut trees = Vec::new();
        for (i, b) in built.iter().enumerate() {
            let what = format!("scene `{}`, {} tree", scene.name, b.cfg.heuristic);
            let wt = WideTree::build(
                &what,
                &b.tree,
                &b.cfg,
                &boxes,
                &scene.triangles,
                cfg.tree_width,
            )?;
            tree_rows[i].wide = Some(WideTreeRow::of(
                &wt,
                b.cfg.ct,
                b.cfg.ci,
                b.stats.exact_cost.is_finite(),
            ));
            trees.push(wt.upload(gpu, &entries[i])?);
            if i == 0 {
                // The control: the baseline's wide tree again, in buffers of its own.
                trees.push(wt.upload(gpu, &entries[nt])?);
            }
        }
        // Entry order: the trees, then the control.
        let control = trees.remove(1);
        trees.push(control);
        let variants: Vec<_> = [Query::Closest, Query::Any]
            .into_iter()
            .flat_map(|q| [false, true].map(|c| cfg.tree_width.variant(q, c)))
            .collect();
        let tracer = WideTracer::with_fp64(gpu, &variants, 2, false)?;
        let primary_sets = trees
            .iter()
            .map(|t| tracer.bind(t, &primary_batch))
            .collect::<Result<_, _>>()?;
        let sets = batches
            .iter()
            .map(|b| trees.iter().map(|t| tracer.bind(t, b)).collect())
            .collect::<Result<_, _>>()?;
        Some(WideRun {
            timestamps: gpu.timestamps(2 * m as u32)?,
            tracer,
            width: cfg.tree_width,
            trees,
            primary_sets,
            sets,
        })
    };
    // Whether the timed trees' arrays are split over several storage buffers (the `_split`
    // kernel variants run).
    let split_kernels = match &wide {
        Some(w) => w.trees.iter().any(|t| t.is_split()),
        None => device_trees.iter().any(|t| t.is_split()),
    };
    // The wide bindings of distribution `d`.
    let wide_of = |d: usize, primary: bool| {
        wide.as_ref().map(|w| {
            let s: &[WideBindings] = if primary { &w.primary_sets } else { &w.sets[d] };
            (w, s)
        })
    };
    let spawner = SecondaryRaygen::new(gpu, &scene.triangles, pixels)?;
    let spawn_sets: Vec<SpawnBindings> = batches
        .iter()
        .map(|b| spawner.bind(&primary_batch, b))
        .collect::<Result<_, _>>()?;
    let maker = FrameMaker {
        scene,
        cfg,
        raygen: &raygen,
        raygen_set: &raygen_set,
        tracer: &tracer,
        primary_set: &primary_sets[0],
        spawner: &spawner,
        spawn_sets: &spawn_sets,
    };
    // Which batch and bindings distribution `d` traces.
    let pick = |d: usize| cfg.rays[d] == RayKind::Primary;

    // Warm-up on frame 0 until a pass over every tree and distribution takes a stable time.
    progress.start(
        WARMUP_MAX as u64,
        &format!("{}: warming up until stable", scene.name),
    );
    maker.make(gpu, 0, &mut primary_batch, &mut batches)?;
    let identity: Vec<usize> = (0..m).collect();
    let mut passes = Vec::new();
    let mut probe_ns = vec![0.0; cfg.rays.len()];
    let mut warmup_stable = false;
    while passes.len() < WARMUP_MAX {
        let mut total = 0.0;
        for (d, &kind) in cfg.rays.iter().enumerate() {
            let (batch, row) = if pick(d) {
                (&primary_batch, &primary_sets)
            } else {
                (&batches[d], &sets[d])
            };
            if batch.count == 0 {
                continue;
            }
            let (ns, _) = paired(
                gpu,
                &tracer,
                row,
                wide_of(d, pick(d)),
                &identity,
                batch,
                cfg.kernel,
                kind,
                1,
            )?;
            total += ns.iter().sum::<f64>();
            probe_ns[d] = ns[0];
        }
        passes.push(total);
        progress.tick();
        if stats::is_stable(&passes, WARMUP_WINDOW, WARMUP_TOLERANCE) {
            warmup_stable = true;
            break;
        }
    }
    let ks: Vec<u32> = probe_ns
        .iter()
        .map(|&ns| {
            if ns > 0.0 {
                ((MIN_TIMED_INTERVAL_NS / ns).ceil() as u32).clamp(1, MAX_K)
            } else {
                1
            }
        })
        .collect();

    let mut timings: Vec<Timing> = cfg
        .rays
        .iter()
        .enumerate()
        .map(|(d, &kind)| Timing {
            rays: kind,
            entries: entries.clone(),
            k: ks[d],
            k_probe_ns: probe_ns[d],
            rays_per_frame: vec![0; cfg.frames],
            gpu_ns: vec![Vec::new(); cfg.frames],
            position: vec![Vec::new(); cfg.frames],
        })
        .collect();
    let mut counts = vec![vec![Counts::default(); cfg.rays.len()]; nt];
    let timed = Instant::now();
    // The counting pass runs in the first round; its time is not charged to the budget.
    let mut counting_s = 0.0;
    let mut rounds = 0;
    let stopped;
    let steps = cfg.frames as u64 * cfg.rays.len() as u64;
    let mut widest = f64::NAN;
    loop {
        progress.start(
            steps,
            &format!(
                "{}: round {} (widest Δ CI ±{widest:.2} %)",
                scene.name,
                rounds + 1
            ),
        );
        for f in 0..cfg.frames {
            maker.make(gpu, f, &mut primary_batch, &mut batches)?;
            for (d, &kind) in cfg.rays.iter().enumerate() {
                progress.step(&format!(
                    "{} round {} frame {}/{}: {kind}",
                    scene.name,
                    rounds + 1,
                    f + 1,
                    cfg.frames
                ));
                let (batch, row) = if pick(d) {
                    (&primary_batch, &primary_sets)
                } else {
                    (&batches[d], &sets[d])
                };
                timings[d].rays_per_frame[f] = batch.count;
                if batch.count == 0 {
                    progress.tick();
                    continue;
                }
                let variant = timed_variant(cfg.kernel, kind);
                let order = stats::dispatch_order(m, order_seed(cfg.seed, d), rounds, f);
                let wide_sets = wide_of(d, pick(d));
                let (ns, status) = paired(
                    gpu, &tracer, row, wide_sets, &order, batch, cfg.kernel, kind, ks[d],
                )?;
                if status.overflowed > 0 {
                    return Err(format!(
                        "{}: {} rays overflowed the traversal stack (timed {kind} pass, frame {f})",
                        scene.name, status.overflowed
                    )
                    .into());
                }
                let mut position = vec![0u8; m];
                for (p, &e) in order.iter().enumerate() {
                    position[e] = p as u8;
                }
                timings[d].gpu_ns[f].push(ns);
                timings[d].position[f].push(position);
                if rounds == 0 {
                    let counting_start = Instant::now();
                    // Counting pass (never timed), the trees only: the control is the same tree.
                    let counting = Variant {
                        counters: true,
                        ..variant
                    };
                    for t in 0..nt {
                        let (_, status) = match wide_sets {
                            None => tracer.trace(gpu, &row[t], batch, counting)?,
                            Some((w, sets)) => w.tracer.trace(
                                gpu,
                                &sets[t],
                                batch,
                                w.width.variant(query_of(kind), true),
                            )?,
                        };
                        let c = batch.counters(gpu)?;
                        let a = &mut counts[t][d];
                        a.rays += c.len() as u64;
                        a.nodes += c.iter().map(|x| x[0] as u64).sum::<u64>();
                        a.tris += c.iter().map(|x| x[1] as u64).sum::<u64>();
                        a.overflowed += status.overflowed as u64;
                    }
                    counting_s += counting_start.elapsed().as_secs_f64();
                }
                progress.tick();
            }
        }
        rounds += 1;
        let elapsed = timed.elapsed().as_secs_f64() - counting_s;
        if let Some(r) = (0..nt)
            .flat_map(|t| (0..cfg.rays.len()).map(move |d| (t, d)))
            .find(|&(t, d)| counts[t][d].overflowed > 0)
        {
            return Err(format!(
                "{}: {} rays overflowed the traversal stack ({} tree, {})",
                scene.name, counts[r.0][r.1].overflowed, cfg.heuristics[r.0], cfg.rays[r.1]
            )
            .into());
        }
        if rounds < cfg.repeats {
            continue;
        }
        widest = widest_half_width(&all_deltas(&timings, cfg.seed));
        if widest <= cfg.target_ci_pct {
            stopped = "target";
            break;
        }
        if (2..stats::MIN_INTERVAL_UNITS).contains(&cfg.frames) {
            // No number of rounds makes an interval over 2 to 5 frames a 95 % one: stop at the
            // fewest rounds asked for rather than spend the budget.
            stopped = "too-few-frames";
            break;
        }
        if rounds >= cfg.max_rounds {
            stopped = "max-rounds";
            break;
        }
        if elapsed + elapsed / rounds as f64 > cfg.budget_s {
            stopped = "budget";
            break;
        }
    }
    let timed_s = timed.elapsed().as_secs_f64() - counting_s;

    let mut rows = Vec::new();
    for (d, &kind) in cfg.rays.iter().enumerate() {
        for t in 0..nt {
            let a = &counts[t][d];
            // No ray traced: no count per ray (NaN, null in JSON).
            let n = a.rays as f64;
            let (nodes, tris) = if a.rays == 0 {
                (f64::NAN, f64::NAN)
            } else {
                (a.nodes as f64 / n, a.tris as f64 / n)
            };
            rows.push(BenchRow {
                tree: tree_rows[t].clone(),
                rays: kind,
                ray_count: a.rays,
                frames: cfg.frames,
                repeats: rounds,
                kernel: cfg.kernel,
                // Set by `recompute` from the raw intervals.
                gpu_ms_median: f64::NAN,
                gpu_ms_min: f64::NAN,
                gpu_ms_max: f64::NAN,
                mrays_per_s: f64::NAN,
                fps: f64::NAN,
                nodes_per_ray: nodes,
                tris_per_ray: tris,
                measured_cost: built[t].cfg.ct * nodes + built[t].cfg.ci * tris,
                overflowed: a.overflowed,
                delta_fps_pct: None,
                delta_ci_lo_pct: None,
                delta_ci_hi_pct: None,
            });
        }
    }
    let mut result = SceneResult {
        scene: scene.name.clone(),
        trees: tree_rows,
        rows,
        deltas: Vec::new(),
        timings,
        kernel: cfg.kernel,
        rounds,
        stopped: stopped.into(),
        timed_s,
        warmup_passes: passes.len(),
        warmup_stable,
        wall_s: 0.0,
        measures,
        split_kernels,
    };
    recompute(&mut result, cfg.seed);
    result.wall_s = wall.elapsed().as_secs_f64();
    Ok(result)
}

/// Every paired difference of `timings`: each entry after the first against the first, per
/// distribution; the last entry of each is the A/A control.
pub fn all_deltas(timings: &[Timing], seed: u32) -> Vec<DeltaRow> {
    let mut out = Vec::new();
    for (d, t) in timings.iter().enumerate() {
        for e in 1..t.entries.len() {
            let boot_seed = (seed as u64) << 16 ^ (d as u64) << 8 ^ e as u64;
            let Some(delta) =
                stats::paired_delta(&t.log_ratios(e), stats::BOOTSTRAP_RESAMPLES, boot_seed)
            else {
                continue;
            };
            let ci = delta.ci_pct();
            out.push(DeltaRow {
                rays: t.rays,
                tree: t.entries[e].clone(),
                baseline: t.entries[0].clone(),
                control: e + 1 == t.entries.len(),
                k: t.k,
                delta,
                delta_fps_pct: delta.fps_pct(),
                ci_lo_pct: ci.map(|c| c.0),
                ci_hi_pct: ci.map(|c| c.1),
                half_width_pct: ci.map(|_| delta.half_width_pct()),
                verdict: delta.verdict(),
            });
        }
    }
    out
}

/// The widest half-width of `deltas`' Δ FPS intervals, per cent, as the rounds' stopping rule
/// compares it with the target: a Δ from a single paired sample has no measured noise (its
/// interval's zero width means nothing), and one from fewer than [`stats::MIN_INTERVAL_UNITS`]
/// frames (or rounds of one frame) is not a 95 % interval, so each counts as infinitely wide and
/// never meets a target (with 2 to 5 frames more rounds add no frame: the rounds then stop after
/// `--repeat`, "too-few-frames").
pub fn widest_half_width(deltas: &[DeltaRow]) -> f64 {
    deltas
        .iter()
        .map(|x| match x.half_width_pct {
            Some(w) if x.delta.valid_interval() => w,
            _ => f64::INFINITY,
        })
        .fold(0.0, f64::max)
}

/// Per-dispatch GPU ms per frame of slot `e` of `t`, one value per round: the sum over frames of
/// the slot's interval / k, divided by the number of frames.
pub fn entry_round_ms(t: &Timing, e: usize) -> Vec<f64> {
    let frames = t.gpu_ns.len().max(1) as f64;
    let rounds = t.gpu_ns.iter().map(Vec::len).max().unwrap_or(0);
    (0..rounds)
        .map(|j| {
            t.gpu_ns
                .iter()
                .filter_map(|f| f.get(j))
                .map(|x| x[e] / t.k.max(1) as f64)
                .sum::<f64>()
                * 1e-6
                / frames
        })
        .collect()
}

/// What files of older versions wrote differently, as this version writes it: a tree read from a
/// file (split "file") has no build time (0 before), a tree not optimized no `optimize_effort`
/// ("full" before), an optimized one without the field (before the fast effort) the full effort;
/// and (in [`recompute`]) a distribution without rays no counts per ray (0 before).
fn normalize(t: &mut TreeRow) {
    if t.split == "file" {
        (t.build_ms, t.build_ms_min, t.build_ms_max) = (f64::NAN, f64::NAN, f64::NAN);
    }
    if !t.optimize {
        t.optimize_effort = None;
    } else if t.optimize_effort.is_none() {
        t.optimize_effort = Some(crate::bvh::Effort::Full);
    }
}

/// Recompute every timing figure of `r` from its raw intervals alone: each row's GPU ms per frame
/// (median, min, max over rounds of the mean over the flight), Mrays/s and FPS, and every paired
/// Δ with its interval (bootstrap seeded by `seed`); a row without rays gets NaN (`null`) for
/// every figure per ray or per frame. What the bench does at the end of a scene and what `siroh
/// bench-report` does with a JSON file (older files' conventions read as this version's).
pub fn recompute(r: &mut SceneResult, seed: u32) {
    r.deltas = all_deltas(&r.timings, seed);
    r.trees.iter_mut().for_each(normalize);
    for row in &mut r.rows {
        normalize(&mut row.tree);
        if row.ray_count == 0 {
            row.nodes_per_ray = f64::NAN;
            row.tris_per_ray = f64::NAN;
            row.measured_cost = f64::NAN;
        }
        let Some(t) = r.timings.iter().find(|t| t.rays == row.rays) else {
            continue;
        };
        let Some(e) = t
            .entries
            .iter()
            .position(|x| x == row.tree.heuristic.name())
        else {
            continue;
        };
        let s = Spread::of(&entry_round_ms(t, e));
        let rays_per_frame = row.ray_count as f64 / row.frames.max(1) as f64;
        // Nothing traced (or timed): no time, no speed.
        let timed = row.ray_count > 0 && s.median > 0.0;
        let or_nan = |x: f64| if timed { x } else { f64::NAN };
        row.gpu_ms_median = or_nan(s.median);
        row.gpu_ms_min = or_nan(s.min);
        row.gpu_ms_max = or_nan(s.max);
        row.mrays_per_s = or_nan(rays_per_frame / (s.median * 1e-3) / 1e6);
        // SPEC §6: frames per second of the primary-ray frame; other distributions have none.
        row.fps = if row.rays == RayKind::Primary {
            or_nan(1e3 / s.median)
        } else {
            f64::NAN
        };
        let d = r
            .deltas
            .iter()
            .find(|x| x.rays == row.rays && x.tree == row.tree.heuristic.name() && !x.control);
        row.delta_fps_pct = d.map(|x| x.delta_fps_pct);
        row.delta_ci_lo_pct = d.and_then(|x| x.ci_lo_pct);
        row.delta_ci_hi_pct = d.and_then(|x| x.ci_hi_pct);
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    #[test]
    fn spread_of_samples() {
        assert_eq!(
            Spread::of(&[3.0, 1.0, 2.0]),
            Spread {
                median: 2.0,
                min: 1.0,
                max: 3.0
            }
        );
        assert_eq!(Spread::of(&[4.0, 1.0, 2.0, 3.0]).median, 2.5);
        assert_eq!(Spread::of(&[]), Spread::default());
    }

    fn tree(h: Heuristic) -> TreeRow {
        TreeRow {
            scene: "s".into(),
            triangles: 1,
            heuristic: h,
            split: "sweep".into(),
            optimize: false,
            optimize_effort: None,
            lookahead: 0,
            nodes: 1,
            leaves: 1,
            max_depth: 0,
            build_ms: 0.0,
            build_ms_min: 0.0,
            build_ms_max: 0.0,
            sah_cost: 0.0,
            siroh_cost: 0.0,
            exact_cost: 0.0,
            rays_cost: None,
            ct: 1.0,
            ci: 1.0,
            wide: None,
        }
    }

    fn row(h: Heuristic) -> BenchRow {
        BenchRow {
            tree: tree(h),
            rays: RayKind::Primary,
            ray_count: 200,
            frames: 2,
            repeats: 3,
            kernel: KernelChoice::Watertight,
            gpu_ms_median: 0.0,
            gpu_ms_min: 0.0,
            gpu_ms_max: 0.0,
            mrays_per_s: 0.0,
            fps: 0.0,
            nodes_per_ray: 0.0,
            tris_per_ray: 0.0,
            measured_cost: 0.0,
            overflowed: 0,
            delta_fps_pct: None,
            delta_ci_lo_pct: None,
            delta_ci_hi_pct: None,
        }
    }

    /// A scene of two trees (SAH, SIROH) and the A/A control, one distribution of 2 frames × 3
    /// rounds with k = 2: SIROH 10 % slower on every sample, the control as fast as SAH.
    pub(crate) fn sample_result() -> SceneResult {
        sample_with_frames(2)
    }

    /// [`sample_result`] with `frames` frames (frame f's SAH interval (f + 1) · 2 ms), 100 rays
    /// each.
    pub(crate) fn sample_with_frames(frames: usize) -> SceneResult {
        let ns = |sah: f64, f: f64| vec![sah * f, sah * f * 1.1, sah * f];
        let timing = Timing {
            rays: RayKind::Primary,
            entries: vec!["sah".into(), "siroh".into(), "sah (A/A copy)".into()],
            k: 2,
            k_probe_ns: 1.0,
            rays_per_frame: vec![100; frames],
            gpu_ns: (0..frames)
                .map(|f| {
                    let sah = 2e6 * (f + 1) as f64;
                    vec![ns(sah, 1.0), ns(sah, 1.1), ns(sah, 0.9)]
                })
                .collect(),
            position: vec![vec![vec![0, 1, 2]; 3]; frames],
        };
        let row = |h| BenchRow {
            frames,
            ray_count: 100 * frames as u64,
            ..row(h)
        };
        SceneResult {
            scene: "s".into(),
            trees: vec![tree(Heuristic::Sah), tree(Heuristic::Siroh)],
            rows: vec![row(Heuristic::Sah), row(Heuristic::Siroh)],
            deltas: vec![],
            timings: vec![timing],
            kernel: KernelChoice::Watertight,
            rounds: 3,
            stopped: "budget".into(),
            timed_s: 1.0,
            warmup_passes: 3,
            warmup_stable: true,
            wall_s: 1.0,
            measures: vec![],
            split_kernels: false,
        }
    }

    /// From raw intervals: per-dispatch ms (k = 2 halves each interval), the median over rounds,
    /// and a SIROH tree 10 % slower on every sample has Δ FPS = 1/1.1 − 1: over 2 frames too few
    /// for a verdict, over 6 "slower".
    #[test]
    fn recompute_from_raw_intervals() {
        let mut r = sample_result();
        recompute(&mut r, 1);
        // SAH per frame per dispatch: (1 + 2) ms / 2 frames × {1, 1.1, 0.9}.
        assert!((r.rows[0].gpu_ms_median - 1.5).abs() < 1e-12);
        assert!((r.rows[0].gpu_ms_max - 1.65).abs() < 1e-12);
        assert!((r.rows[0].fps - 1e3 / 1.5).abs() < 1e-9);
        assert!((r.rows[0].mrays_per_s - 100.0 / 1.5e-3 / 1e6).abs() < 1e-9);
        assert_eq!(r.deltas.len(), 2);
        let siroh = &r.deltas[0];
        assert!(!siroh.control && siroh.tree == "siroh");
        assert!((siroh.delta_fps_pct - 100.0 * (1.0 / 1.1 - 1.0)).abs() < 1e-9);
        assert_eq!(
            siroh.verdict,
            "too few frames for a 95 % interval (n = 2; ≥ 6 needed)"
        );
        assert_eq!(r.rows[1].delta_fps_pct, Some(siroh.delta_fps_pct));
        assert_eq!(r.rows[0].delta_fps_pct, None);
        let control = &r.deltas[1];
        assert!(control.control && control.delta_fps_pct.abs() < 1e-12);
        assert!(control.verdict.starts_with("too few frames"));
        let mut six = sample_with_frames(6);
        recompute(&mut six, 1);
        assert!(
            six.deltas[0].verdict.starts_with("slower"),
            "{}",
            six.deltas[0].verdict
        );
        assert!(six.deltas[1].verdict.starts_with("no difference resolved"));
        // The JSON round trip gives the same figures.
        let back: SceneResult = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        let mut again = back.clone();
        recompute(&mut again, 1);
        assert_eq!(again.deltas[0].delta, r.deltas[0].delta);
        assert_eq!(again.rows[0].gpu_ms_median, r.rows[0].gpu_ms_median);
        // The header names the kernels that ran: the `_split` variants where a scene's arrays
        // were split over several storage buffers, with that scene's name.
        use crate::cli::width::Width;
        let names = |rs: &[SceneResult]| {
            crate::cli::bench::kernel_names(KernelChoice::Watertight, Width::Binary, rs)
        };
        assert_eq!(names(std::slice::from_ref(&r)), "`base`/`any`");
        let mut big = r.clone();
        (big.scene, big.split_kernels) = ("forest:16M".into(), true);
        let both = names(&[r.clone(), big.clone()]);
        assert!(
            both.starts_with("`base`/`any`; `split`/`any_split`"),
            "{both}"
        );
        assert!(both.ends_with(" on forest:16M"), "{both}");
        let wide = crate::cli::bench::kernel_names(KernelChoice::Watertight, Width::Cw8, &[big]);
        assert!(wide.contains("`trace_cwbvh/cw8_split`"), "{wide}");
    }

    /// A file `siroh bench` could have written passes; each impossible field is one error naming
    /// it and its value, before anything is recomputed (no panic, no inf or negative figures).
    #[test]
    fn check_names_the_first_bad_field() {
        let good = sample_result();
        assert_eq!(check_scenes(std::slice::from_ref(&good)), Ok(()));
        assert_eq!(
            check_scenes(&[]).unwrap_err(),
            "scenes is empty (no finished scene to report)"
        );
        let bad = |f: &dyn Fn(&mut SceneResult)| {
            let mut r = good.clone();
            f(&mut r);
            let e = check_scenes(&[good.clone(), r]).unwrap_err();
            // Whatever was wrong, the figures are never recomputed from it.
            assert!(e.starts_with("scenes[1]."), "{e}");
            e
        };
        fn t(r: &mut SceneResult) -> &mut Timing {
            &mut r.timings[0]
        }
        assert_eq!(
            bad(&|r| t(r).gpu_ns[0][1] = vec![2e6]),
            "scenes[1].timings[0].gpu_ns[0][1] has 1 value, entries has 3"
        );
        assert_eq!(
            bad(&|r| t(r).gpu_ns[1][2].push(1.0)),
            "scenes[1].timings[0].gpu_ns[1][2] has 4 values, entries has 3"
        );
        for (x, shown) in [
            (0.0, "0"),
            (-5.0, "-5"),
            (1e308, "1e308"),
            (f64::NAN, "NaN"),
        ] {
            assert_eq!(
                bad(&|r| t(r).gpu_ns[1][0][2] = x),
                format!("scenes[1].timings[0].gpu_ns[1][0][2] = {shown} is out of range (a GPU interval in ns: > 0 and at most 1e15)")
            );
        }
        assert_eq!(
            bad(&|r| t(r).k = 0),
            "scenes[1].timings[0].k = 0 is out of range (1..=256)"
        );
        assert_eq!(
            bad(&|r| t(r).position[0][0] = vec![5, 9, 9]),
            "scenes[1].timings[0].position[0][0] = [5, 9, 9] is not a permutation of 0..3 (each entry's place in the command buffer)"
        );
        assert!(
            bad(&|r| t(r).position[1][1] = vec![0, 0, 1]).contains("position[1][1] = [0, 0, 1]")
        );
        assert!(bad(&|r| t(r).position[1][1] = vec![0, 1]).contains("not a permutation of 0..3"));
        assert_eq!(
            bad(&|r| {
                t(r).position[1].pop();
            }),
            "scenes[1].timings[0].position[1] has 2 rounds, gpu_ns[1] has 3"
        );
        assert_eq!(
            bad(&|r| t(r).entries.clear()),
            "scenes[1].timings[0].entries has 0 name(s); a timing has at least 2 (the trees, then the A/A control)"
        );
        assert_eq!(
            bad(&|r| t(r).gpu_ns.clear()),
            "scenes[1].timings[0].gpu_ns has 0 frame(s), rays_per_frame has 2"
        );
        assert_eq!(
            bad(&|r| t(r).gpu_ns[1].clear()),
            "scenes[1].timings[0].gpu_ns[1] has 0 rounds, the scene has 3 rounds (rounds)"
        );
        assert_eq!(
            bad(&|r| t(r).rays_per_frame[0] = 0),
            "scenes[1].timings[0].rays_per_frame[0] is 0 but gpu_ns[0] has 3 rounds (a frame without rays is not timed)"
        );
        assert_eq!(
            bad(&|r| r.rows[1].ray_count = 7),
            "scenes[1].rows[1].ray_count = 7, its timing's rays_per_frame sum to 200"
        );
        assert_eq!(
            bad(&|r| r.rows[0].frames = 1),
            "scenes[1].rows[0].frames = 1, its timing has 2 frame(s)"
        );
        assert_eq!(
            bad(&|r| r.rows[1].rays = RayKind::Shadow),
            "scenes[1].rows[1] (siroh, shadow) has no timing of its distribution"
        );
        assert!(bad(&|r| t(r).entries[1] = "exact".into()).contains("do not name the tree"));
        assert_eq!(
            bad(&|r| r.rounds = 0),
            "scenes[1].rounds is 0 (a finished scene has at least one timed round)"
        );
        assert!(bad(&|r| r.timings.clear()).contains("timings is empty"));
        // A frame without rays and without samples (shadow rays of a frame whose primary rays
        // all missed) is what the bench writes: accepted, and recomputed from the other frame.
        let mut r = good.clone();
        t(&mut r).rays_per_frame[0] = 0;
        t(&mut r).gpu_ns[0].clear();
        t(&mut r).position[0].clear();
        for row in &mut r.rows {
            row.ray_count = 100;
        }
        assert_eq!(check_scenes(std::slice::from_ref(&r)), Ok(()));
        recompute(&mut r, 1);
        assert!(r
            .rows
            .iter()
            .all(|x| x.gpu_ms_median.is_finite() && x.gpu_ms_median > 0.0));
    }

    /// One frame of one round gives each Δ a single paired sample: its zero-width interval does
    /// not meet the target (the rounds go on), and its verdict says the noise was not measured.
    #[test]
    fn a_single_paired_sample_is_not_a_measured_interval() {
        let mut r = sample_result();
        let t = &mut r.timings[0];
        t.rays_per_frame.truncate(1);
        t.gpu_ns = vec![vec![t.gpu_ns[0][0].clone()]];
        t.position = vec![vec![t.position[0][0].clone()]];
        let one = all_deltas(&r.timings, 1);
        // No interval: null bounds and half-width in JSON, not a zero-width interval.
        assert!(one.iter().all(|d| d.delta.samples == 1
            && d.half_width_pct.is_none()
            && d.ci_lo_pct.is_none()
            && d.ci_hi_pct.is_none()));
        let v = serde_json::to_value(&one[0]).unwrap();
        for f in [
            "ci_lo_pct",
            "ci_hi_pct",
            "half_width_pct",
            "log_lo",
            "log_hi",
        ] {
            assert!(v[f].is_null(), "{f}: {v}");
        }
        assert!(
            v["delta_fps_pct"].is_f64() && v["log_ratio"].is_f64(),
            "{v}"
        );
        assert_eq!(widest_half_width(&one), f64::INFINITY);
        assert!(one
            .iter()
            .all(|d| d.verdict == "one paired sample: noise not measured"));
        recompute(&mut r, 1);
        assert_eq!(
            (r.rows[1].delta_ci_lo_pct, r.rows[1].delta_ci_hi_pct),
            (None, None)
        );
        assert!(r.rows[1].delta_fps_pct.is_some());
        // Two frames of three rounds: an interval, but not a 95 % one: it does not meet the
        // target either (more rounds add no frame).
        let two = all_deltas(&sample_result().timings, 1);
        assert!(two
            .iter()
            .all(|d| d.delta.samples == 6 && d.ci_lo_pct.is_some()));
        assert_eq!(widest_half_width(&two), f64::INFINITY);
        // Six frames of the same ratios: a measured (zero) width, which meets any target.
        let many = all_deltas(&sample_with_frames(6).timings, 1);
        assert!(many.iter().all(|d| d.delta.frames == 6));
        assert!(widest_half_width(&many) < 1e-9);
        assert_eq!(widest_half_width(&[]), 0.0);
    }

    /// A distribution that traced no ray (every primary ray of a flat scene missed, so no shadow
    /// ray was spawned) has no time, speed or count per ray: NaN, `null` in JSON; files that
    /// wrote zeros read the same way.
    #[test]
    fn a_distribution_without_rays_has_no_figures() {
        let mut r = sample_result();
        let mut t = r.timings[0].clone();
        t.rays = RayKind::Shadow;
        t.rays_per_frame = vec![0, 0];
        t.gpu_ns = vec![vec![], vec![]];
        t.position = vec![vec![], vec![]];
        r.timings.push(t);
        for h in [Heuristic::Sah, Heuristic::Siroh] {
            r.rows.push(BenchRow {
                rays: RayKind::Shadow,
                ray_count: 0,
                ..row(h)
            });
        }
        assert_eq!(check_scenes(std::slice::from_ref(&r)), Ok(()));
        recompute(&mut r, 1);
        let empty: Vec<&BenchRow> = r.rows.iter().filter(|x| x.ray_count == 0).collect();
        assert_eq!(empty.len(), 2);
        for x in &empty {
            let v = serde_json::to_value(x).unwrap();
            for f in [
                "gpu_ms_median",
                "gpu_ms_min",
                "gpu_ms_max",
                "mrays_per_s",
                "fps",
                "nodes_per_ray",
                "tris_per_ray",
                "measured_cost",
            ] {
                assert!(v[f].is_null(), "{f}: {v}");
            }
            assert_eq!(v["ray_count"], 0);
            let back: BenchRow = serde_json::from_value(v).unwrap();
            assert!(back.fps.is_nan() && back.nodes_per_ray.is_nan());
        }
        // No Δ for it, and the rows with rays keep their figures.
        assert!(r.deltas.iter().all(|d| d.rays == RayKind::Primary));
        assert!(r.rows[0].fps.is_finite() && r.rows[0].fps > 0.0);
    }

    /// A tree read from a file (split "file") has no build time, and a tree not optimized no
    /// optimize effort: `null` in JSON. Files written before (0 ms, "full") read the same way.
    #[test]
    fn tree_file_rows_have_no_build_time_and_no_effort() {
        let mut t = tree(Heuristic::Sah);
        (t.split, t.build_ms, t.build_ms_min, t.build_ms_max) = ("file".into(), 0.0, 0.0, 0.0);
        t.optimize_effort = Some(crate::bvh::Effort::Full);
        let mut r = sample_result();
        r.trees[0] = t.clone();
        r.rows[0].tree = t;
        recompute(&mut r, 1);
        for t in [&r.trees[0], &r.rows[0].tree] {
            let v = serde_json::to_value(t).unwrap();
            for f in [
                "build_ms",
                "build_ms_min",
                "build_ms_max",
                "optimize_effort",
            ] {
                assert!(v[f].is_null(), "{f}: {v}");
            }
            let back: TreeRow = serde_json::from_value(v).unwrap();
            assert!(back.build_ms.is_nan() && back.optimize_effort.is_none());
        }
        // Built trees keep theirs; an optimized tree keeps its effort; a file without the field
        // (before the fast effort) still reads.
        assert_eq!(r.trees[1].build_ms, 0.0);
        let mut v = serde_json::to_value(&r.trees[1]).unwrap();
        v["optimize"] = true.into();
        v["optimize_effort"] = "fast".into();
        let t: TreeRow = serde_json::from_value(v.clone()).unwrap();
        assert_eq!(t.optimize_effort, Some(crate::bvh::Effort::Fast));
        v.as_object_mut().unwrap().remove("optimize_effort");
        let mut t: TreeRow = serde_json::from_value(v).unwrap();
        normalize(&mut t);
        assert_eq!(t.optimize_effort, Some(crate::bvh::Effort::Full));
    }
}
