//! The paper's experiment (SPEC §1, §3, §6): for each scene, build one tree per heuristic with the
//! same split search (build time = median of several builds), trace every frame of the flight for
//! every ray distribution with GPU timestamps around each dispatch, trees interleaved in alternating
//! order each round, after a warm-up; then an untimed counting pass gives nodes visited and
//! triangles tested per ray, the device-independent figures that make the result reproducible.
//!
//! Rays are identical for every tree and made on the GPU where they are traced (no upload): primary
//! rays of the frame's camera; shadow, AO and diffuse rays spawned from the first tree's primary hits;
//! interior and exterior sets seeded by the frame. Nothing is allocated, uploaded or created inside
//! the timed rounds: every batch and descriptor set exists before the loop, and a frame's rays are
//! made before its rounds.

use std::time::Instant;

use serde::Serialize;

use crate::bvh::{BuildConfig, Heuristic};
use crate::cli::common::{build_tree, BoxError, BuiltTree};
use crate::frame::{self, FrameSpec};
use crate::gpu::spawn::{SecondaryRaygen, SpawnBindings, SpawnSpec};
use crate::gpu::trace::{DeviceTree, PrimaryRaygen, RayBatch, TraceBindings, Tracer, Variant};
use crate::gpu::Gpu;
use crate::rays::{self, RayKind};
use crate::scene::Scene;

/// What to measure.
#[derive(Clone, Debug, Serialize)]
pub struct BenchConfig {
    /// Heuristics compared (the first is the baseline of every Δ).
    pub heuristics: Vec<Heuristic>,
    /// Ray distributions.
    pub rays: Vec<RayKind>,
    /// Frames of the flight traced.
    pub frames: usize,
    /// Timed rounds per frame (trees interleaved within each round).
    pub repeats: usize,
    /// Builds per tree for the build-time median.
    pub build_repeats: usize,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// AO rays per primary hit.
    pub ao_rays: u32,
}

/// Median, min and max of samples.
#[derive(Clone, Copy, Debug, Default, Serialize, PartialEq)]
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
#[derive(Clone, Debug, Serialize)]
pub struct TreeRow {
    /// Scene name.
    pub scene: String,
    /// Triangles.
    pub triangles: usize,
    /// Heuristic.
    pub heuristic: Heuristic,
    /// Split search.
    pub split: String,
    /// Inner nodes plus leaves.
    pub nodes: usize,
    /// Leaves.
    pub leaves: usize,
    /// Deepest node.
    pub max_depth: u32,
    /// Median build time over `build_repeats` builds, ms.
    pub build_ms: f64,
    /// Fastest build, ms.
    pub build_ms_min: f64,
    /// Slowest build, ms.
    pub build_ms_max: f64,
    /// Predicted cost under SAH.
    pub sah_cost: f64,
    /// Predicted cost under SIROH.
    pub siroh_cost: f64,
    /// Predicted cost under the exact interior metric.
    pub exact_cost: f64,
    /// C_T.
    pub ct: f64,
    /// C_I.
    pub ci: f64,
}

/// One tree, one distribution: SPEC §6 ROW fields.
#[derive(Clone, Debug, Serialize)]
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
    /// Rounds.
    pub repeats: usize,
    /// Median over rounds of the mean GPU time per frame, ms.
    pub gpu_ms_median: f64,
    /// Fastest round's mean GPU time per frame, ms.
    pub gpu_ms_min: f64,
    /// Slowest round's mean GPU time per frame, ms.
    pub gpu_ms_max: f64,
    /// Rays per second at the median, millions.
    pub mrays_per_s: f64,
    /// Frames per second of this distribution's frame at the median (for `primary`: the SPEC's
    /// frames per second of the primary-ray frame).
    pub fps: f64,
    /// Inner nodes visited per ray (counting pass).
    pub nodes_per_ray: f64,
    /// Triangles tested per ray (counting pass).
    pub tris_per_ray: f64,
    /// C_T·nodes_per_ray + C_I·tris_per_ray.
    pub measured_cost: f64,
    /// Rays that overflowed the stack in any pass (must be 0).
    pub overflowed: u64,
}

/// Everything measured on one scene.
#[derive(Clone, Debug, Serialize)]
pub struct SceneResult {
    /// Scene name.
    pub scene: String,
    /// Trees, in `heuristics` order.
    pub trees: Vec<TreeRow>,
    /// Rows, tree-major within each distribution.
    pub rows: Vec<BenchRow>,
    /// Wall time of the scene's bench, s.
    pub wall_s: f64,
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

fn tree_row(scene: &Scene, b: &BuiltTree, builds: &[f64]) -> TreeRow {
    let s = Spread::of(builds);
    TreeRow {
        scene: scene.name.clone(),
        triangles: scene.triangles.len(),
        heuristic: b.cfg.heuristic,
        split: b.cfg.split.to_string(),
        nodes: b.stats.nodes,
        leaves: b.stats.leaves,
        max_depth: b.stats.max_depth,
        build_ms: s.median,
        build_ms_min: s.min,
        build_ms_max: s.max,
        sah_cost: b.stats.sah_cost,
        siroh_cost: b.stats.siroh_cost,
        exact_cost: b.stats.exact_cost,
        ct: b.cfg.ct,
        ci: b.cfg.ci,
    }
}

/// Per (tree, distribution) accumulators.
#[derive(Default, Clone)]
struct Acc {
    /// Per round: sum over frames of GPU ns.
    round_ns: Vec<f64>,
    rays: u64,
    nodes: u64,
    tris: u64,
    overflowed: u64,
}

/// Run the bench on one scene with builder settings `base` (its heuristic is replaced by each of
/// `cfg.heuristics`).
pub fn run_scene(
    gpu: &Gpu,
    scene: &Scene,
    base: &BuildConfig,
    cfg: &BenchConfig,
    progress: &dyn Progress,
) -> Result<SceneResult, BoxError> {
    if cfg.heuristics.is_empty()
        || cfg.rays.is_empty()
        || cfg.frames == 0
        || cfg.repeats == 0
        || cfg.build_repeats == 0
    {
        return Err(
            "bench needs at least one heuristic, ray distribution, frame, repeat and build".into(),
        );
    }
    let wall = Instant::now();
    let bounds = scene.bounds();
    // Build every tree `build_repeats` times (median), keep the last.
    let mut built = Vec::new();
    let mut trees = Vec::new();
    for &h in &cfg.heuristics {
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
        trees.push(tree_row(scene, &b, &times));
        built.push(b);
    }
    let device_trees = built
        .iter()
        .map(|b| DeviceTree::upload(gpu, b.cfg.heuristic.name(), &b.flat))
        .collect::<Result<Vec<_>, _>>()?;

    let spec0 = FrameSpec {
        frame: 0,
        frames: cfg.frames,
        width: cfg.width,
        height: cfg.height,
    };
    let pixels = spec0.pixels() as u32;
    let capacity = |k: RayKind| {
        if k == RayKind::Ao {
            pixels * cfg.ao_rays.max(1)
        } else {
            pixels
        }
    };
    let variants: Vec<Variant> = [false, true]
        .iter()
        .flat_map(|&c| [Variant::closest(c), Variant::any(c)])
        .collect();
    let tracer = Tracer::new(gpu, &variants, 2)?;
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
    let spawner = SecondaryRaygen::new(gpu, &scene.triangles, pixels)?;
    let spawn_sets: Vec<SpawnBindings> = batches
        .iter()
        .map(|b| spawner.bind(&primary_batch, b))
        .collect::<Result<_, _>>()?;
    let nt = built.len();
    let mut acc = vec![vec![Acc::default(); cfg.rays.len()]; nt];
    for a in acc.iter_mut().flatten() {
        a.round_ns = vec![0.0; cfg.repeats];
    }

    let steps = cfg.frames as u64 * cfg.rays.len() as u64;
    progress.start(
        steps,
        &format!("{}: tracing {} frames", scene.name, cfg.frames),
    );
    let mut warmed = false;
    for f in 0..cfg.frames {
        // Every ray is made on the GPU where it is traced: the primary rays, then — from their
        // closest hits in the first tree — the secondaries, and the frame's uniform sets, all
        // before any timing, so every tree traces the same rays.
        let camera = scene.camera(f, cfg.frames);
        raygen.generate(
            gpu,
            &raygen_set,
            &mut primary_batch,
            &camera,
            cfg.width,
            cfg.height,
        )?;
        tracer.trace(
            gpu,
            &primary_sets[0],
            &primary_batch,
            Variant::closest(false),
        )?;
        for (d, &kind) in cfg.rays.iter().enumerate() {
            if kind != RayKind::Primary {
                let spec = SpawnSpec {
                    kind,
                    light: scene.light.position,
                    seed: frame::seed(kind, f),
                    ao_rays: cfg.ao_rays,
                    ao_distance: rays::default_ao_distance(&bounds),
                    bounds,
                    count: pixels,
                };
                spawner.generate(gpu, &spawn_sets[d], &primary_batch, &mut batches[d], &spec)?;
            }
        }
        for (d, &kind) in cfg.rays.iter().enumerate() {
            progress.step(&format!(
                "{} frame {}/{}: {kind}",
                scene.name,
                f + 1,
                cfg.frames
            ));
            let (batch, set_row) = if kind == RayKind::Primary {
                (&primary_batch, &primary_sets)
            } else {
                (&batches[d], &sets[d])
            };
            if batch.count == 0 {
                progress.tick();
                continue;
            }
            let timed = if kind.any_hit() {
                Variant::any(false)
            } else {
                Variant::closest(false)
            };
            let counting = Variant {
                counters: true,
                ..timed
            };
            if !warmed {
                for set in set_row {
                    tracer.trace(gpu, set, batch, timed)?; // warm-up, not recorded
                }
            }
            // Interleaved rounds, alternating the tree order (A B, B A, ...) so drift and order
            // effects hit every tree alike.
            for r in 0..cfg.repeats {
                for j in 0..nt {
                    let t = if r % 2 == 0 { j } else { nt - 1 - j };
                    let (ns, status) = tracer.trace(gpu, &set_row[t], batch, timed)?;
                    acc[t][d].round_ns[r] += ns;
                    acc[t][d].overflowed += status.overflowed as u64;
                }
            }
            // Counting pass (never timed).
            for t in 0..nt {
                let (_, status) = tracer.trace(gpu, &set_row[t], batch, counting)?;
                let c = batch.counters(gpu)?;
                let a = &mut acc[t][d];
                a.rays += c.len() as u64;
                a.nodes += c.iter().map(|x| x[0] as u64).sum::<u64>();
                a.tris += c.iter().map(|x| x[1] as u64).sum::<u64>();
                a.overflowed += status.overflowed as u64;
            }
            progress.tick();
        }
        warmed = true;
    }

    let mut rows = Vec::new();
    for (d, &kind) in cfg.rays.iter().enumerate() {
        for t in 0..nt {
            let a = &acc[t][d];
            let per_frame_ms: Vec<f64> = a
                .round_ns
                .iter()
                .map(|ns| ns * 1e-6 / cfg.frames as f64)
                .collect();
            let s = Spread::of(&per_frame_ms);
            let rays_per_frame = a.rays as f64 / cfg.frames as f64;
            let n = a.rays.max(1) as f64;
            let (nodes, tris) = (a.nodes as f64 / n, a.tris as f64 / n);
            rows.push(BenchRow {
                tree: trees[t].clone(),
                rays: kind,
                ray_count: a.rays,
                frames: cfg.frames,
                repeats: cfg.repeats,
                gpu_ms_median: s.median,
                gpu_ms_min: s.min,
                gpu_ms_max: s.max,
                mrays_per_s: if s.median > 0.0 {
                    rays_per_frame / (s.median * 1e-3) / 1e6
                } else {
                    0.0
                },
                fps: if s.median > 0.0 { 1e3 / s.median } else { 0.0 },
                nodes_per_ray: nodes,
                tris_per_ray: tris,
                measured_cost: built[t].cfg.ct * nodes + built[t].cfg.ci * tris,
                overflowed: a.overflowed,
            });
        }
    }
    if let Some(r) = rows.iter().find(|r| r.overflowed > 0) {
        return Err(format!(
            "{}: {} rays overflowed the traversal stack ({} tree, {})",
            scene.name, r.overflowed, r.tree.heuristic, r.rays
        )
        .into());
    }
    Ok(SceneResult {
        scene: scene.name.clone(),
        trees,
        rows,
        wall_s: wall.elapsed().as_secs_f64(),
    })
}

/// Whether two timings differ by less than their run-to-run spread.
pub fn within_noise(a: &BenchRow, b: &BenchRow) -> bool {
    let spread = (a.gpu_ms_max - a.gpu_ms_min).max(b.gpu_ms_max - b.gpu_ms_min);
    (a.gpu_ms_median - b.gpu_ms_median).abs() <= spread
}

/// The note a difference between two timings carries in the tables: " (within noise)" when it is
/// smaller than their run-to-run spread, nothing when larger, and " (1 round: noise not
/// measured)" when either was timed in a single round, which has no spread to compare with.
pub fn noise_note(a: &BenchRow, b: &BenchRow) -> &'static str {
    if a.repeats < 2 || b.repeats < 2 {
        " (1 round: noise not measured)"
    } else if within_noise(a, b) {
        " (within noise)"
    } else {
        ""
    }
}

#[cfg(test)]
mod tests {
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

    /// A difference is "within noise" when below the larger run-to-run spread, unflagged when
    /// above it, and marked unmeasured when a timing had a single round (no spread at all).
    #[test]
    fn noise_notes() {
        let row = |median: f64, min: f64, max: f64, repeats: usize| BenchRow {
            tree: TreeRow {
                scene: "s".into(),
                triangles: 1,
                heuristic: Heuristic::Sah,
                split: "sweep".into(),
                nodes: 1,
                leaves: 1,
                max_depth: 0,
                build_ms: 0.0,
                build_ms_min: 0.0,
                build_ms_max: 0.0,
                sah_cost: 0.0,
                siroh_cost: 0.0,
                exact_cost: 0.0,
                ct: 1.0,
                ci: 1.0,
            },
            rays: RayKind::Primary,
            ray_count: 1,
            frames: 1,
            repeats,
            gpu_ms_median: median,
            gpu_ms_min: min,
            gpu_ms_max: max,
            mrays_per_s: 1.0,
            fps: 1.0,
            nodes_per_ray: 0.0,
            tris_per_ray: 0.0,
            measured_cost: 0.0,
            overflowed: 0,
        };
        let base = row(10.0, 9.8, 10.3, 3);
        assert_eq!(
            noise_note(&row(10.4, 10.3, 10.5, 3), &base),
            " (within noise)"
        );
        assert_eq!(noise_note(&row(11.0, 10.9, 11.1, 3), &base), "");
        assert_eq!(
            noise_note(&row(11.0, 11.0, 11.0, 1), &base),
            " (1 round: noise not measured)"
        );
        assert_eq!(
            noise_note(&base, &row(10.0, 10.0, 10.0, 1)),
            " (1 round: noise not measured)"
        );
    }
}
