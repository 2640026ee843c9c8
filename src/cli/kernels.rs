//! `siroh kernels [SCENE ...]`: every traversal kernel (`--kernel` choices) timed against the
//! default if-if watertight kernel on the same rays and tree, interleaved in one command buffer per
//! frame (the bench's paired design: position-balanced orders, Δ = mean log time ratio over frames
//! with a bootstrap 95 % CI), per scene, tree (SAH, SIROH) and distribution; with Mrays/s and the
//! nodes and triangles per ray each kernel's loop visits (speculative traversal visits more).

use crate::text::fixed_or_dash as num;
use serde::Serialize;

use super::common::{build_tree, upload_binary, GpuOpts, PairedOpts, TreeOpts};
use super::CliResult;
use crate::bvh::Heuristic;
use crate::gpu::trace::{KernelChoice, Query, TraceBindings, Tracer, Variant};
use crate::rays::RayKind;
use crate::stats;

/// Arguments of `siroh kernels`.
#[derive(clap::Args, Debug)]
pub struct KernelsArgs {
    /// Scenes (default: sibenik and conference where their meshes are found, else the built-ins).
    pub scenes: Vec<String>,
    /// Kernels timed against the first (comma-separated `--kernel` names).
    #[arg(
        long,
        default_value = "watertight,while-while,speculative,persistent,quantized,quantized-persistent"
    )]
    pub kernels: String,
    #[command(flatten)]
    pub paired: PairedOpts,
    #[command(flatten)]
    pub tree: TreeOpts,
    #[command(flatten)]
    pub gpu: GpuOpts,
}

/// One kernel on one tree and distribution.
#[derive(Debug, Serialize)]
pub struct KernelRow {
    /// Scene.
    pub scene: String,
    /// Tree heuristic.
    pub heuristic: Heuristic,
    /// Distribution.
    pub rays: RayKind,
    /// Kernel (`--kernel` name).
    pub kernel: KernelChoice,
    /// Rays per frame, summed over frames.
    pub ray_count: u64,
    /// Median GPU ms per frame. A distribution that traced no ray (`ray_count` 0: shadow rays
    /// when every primary ray missed) has no time, speed, counts per ray or Δ: NaN, `null` in
    /// JSON, "–" in the tables, verdict "no rays traced".
    #[serde(with = "crate::measures::nan_as_null")]
    pub gpu_ms_median: f64,
    /// Rays per second at the median, millions.
    #[serde(with = "crate::measures::nan_as_null")]
    pub mrays_per_s: f64,
    /// Nodes visited and triangles tested per ray by this kernel's loop.
    #[serde(with = "crate::measures::nan_as_null")]
    pub nodes_per_ray: f64,
    /// Triangles tested per ray.
    #[serde(with = "crate::measures::nan_as_null")]
    pub tris_per_ray: f64,
    /// Speed against the first kernel: Δ % (positive = faster) and its 95 % CI (0 for the
    /// baseline).
    #[serde(with = "crate::measures::nan_as_null")]
    pub delta_pct: f64,
    /// Lower and upper CI bounds of `delta_pct` (`null` for the baseline and for a single paired
    /// sample, which have no interval).
    pub delta_ci_pct: Option<(f64, f64)>,
    /// The verdict ("faster", "slower", "no difference resolved (±x %)", "baseline", or why there
    /// is no 95 % interval: "one paired sample: noise not measured", "too few frames for a 95 %
    /// interval (n = 3; ≥ 6 needed)").
    pub verdict: String,
    /// GPU ns of every interval: [frame][round].
    pub gpu_ns: Vec<Vec<f64>>,
}

/// Run `siroh kernels`.
pub fn run(args: &KernelsArgs) -> CliResult {
    crate::cli::common::check_outputs(
        &[
            ("--json", args.paired.json.as_deref()),
            ("--md", args.paired.md.as_deref()),
        ],
        &[],
    )?;
    let kernels: Vec<KernelChoice> = args
        .kernels
        .split(',')
        .map(|k| k.trim().parse::<KernelChoice>())
        .collect::<Result<_, _>>()?;
    if kernels.len() < 2 {
        return Err("--kernels: name at least two kernels (the first is the baseline)".into());
    }
    let (kinds, heuristics, (width, height)) = args.paired.parse()?;
    let scenes = args
        .tree
        .load_named_or(&args.scenes, |n| n == "sibenik" || n == "conference")?;
    let gpu = args.gpu.open()?;
    if kernels.contains(&KernelChoice::WatertightFp64) {
        // One command buffer holds every kernel, built without the fallback: time
        // watertight-fp64 with `siroh bench --kernel watertight-fp64` instead.
        return Err("--kernels: watertight-fp64 cannot be paired with the f32 kernels here; use siroh bench --kernel watertight-fp64".into());
    }
    println!(
        "kernels on {} ({}): {} against {}, {} frames × {} rounds at {width}x{height}",
        gpu.info().name,
        gpu.info().driver,
        kernels[1..]
            .iter()
            .map(|k| k.name())
            .collect::<Vec<_>>()
            .join(", "),
        kernels[0],
        args.paired.frames,
        args.paired.rounds
    );
    if let Some(w) = args.paired.few_units_warning() {
        eprintln!("{w}");
    }
    let mut rows = Vec::new();
    for scene in &scenes {
        for &h in &heuristics {
            let built = build_tree(scene, &args.tree.config(h)?)?;
            // With the quantized nodes where any kernel timed reads them.
            let reads = kernels
                .iter()
                .copied()
                .find(|k| k.quantized())
                .unwrap_or(kernels[0]);
            let what = format!("{} {}", scene.name, h.name());
            let (tree, _) = upload_binary(&gpu, reads, h.name(), &built.flat, &what)?;
            // Each frame's primary rays and their hits on this tree (CPU reference), once for
            // every distribution spawned from them.
            let flight = args.paired.flight(scene, &built.flat, (width, height));
            for &kind in &kinds {
                let q = if kind.any_hit() {
                    Query::Any
                } else {
                    Query::Closest
                };
                let variants: Vec<Variant> = kernels.iter().map(|k| k.variant(q, false)).collect();
                let counting: Vec<Variant> = kernels.iter().map(|k| k.variant(q, true)).collect();
                let all: Vec<Variant> = variants.iter().chain(&counting).copied().collect();
                let tracer = Tracer::with_fp64(&gpu, &all, 2 * kernels.len() as u32, false)?;
                let m = kernels.len();
                let mut ns = vec![vec![Vec::new(); args.paired.frames]; m];
                let mut counts = vec![(0u64, 0u64); m];
                let mut ray_count = 0u64;
                for (f, frame) in flight.iter().enumerate() {
                    let Some((batch, n)) = frame.batch(&gpu, scene, kind)? else {
                        continue;
                    };
                    ray_count += n as u64;
                    let set: TraceBindings = tracer.bind(&tree, &batch)?;
                    // Counters of each kernel's loop (untimed).
                    for (e, &v) in counting.iter().enumerate() {
                        tracer.trace(&gpu, &set, &batch, v)?;
                        let c = batch.counters(&gpu)?;
                        counts[e].0 += c.iter().map(|x| x[0] as u64).sum::<u64>();
                        counts[e].1 += c.iter().map(|x| x[1] as u64).sum::<u64>();
                    }
                    // Every kernel's dispatch in one command buffer between timestamps, in an order
                    // that rotates over rounds and frames (position-balanced); one warm-up pass.
                    let entries: Vec<(&TraceBindings, Variant)> =
                        variants.iter().map(|&v| (&set, v)).collect();
                    let identity: Vec<usize> = (0..m).collect();
                    tracer.trace_paired_variants(&gpu, &entries, &identity, &batch, 1)?;
                    for round in 0..args.paired.rounds {
                        let order = stats::dispatch_order(
                            m,
                            args.paired.seed as u64 ^ kind as u64,
                            round,
                            f,
                        );
                        let (t, status) =
                            tracer.trace_paired_variants(&gpu, &entries, &order, &batch, 1)?;
                        if status.overflowed > 0 {
                            return Err(format!(
                                "{}: {} rays overflowed the stack",
                                scene.name, status.overflowed
                            )
                            .into());
                        }
                        for (row, &t_e) in ns.iter_mut().zip(&t) {
                            row[f].push(t_e);
                        }
                    }
                }
                for e in 0..m {
                    let frames_ns: Vec<Vec<f64>> =
                        ns[e].iter().filter(|v| !v.is_empty()).cloned().collect();
                    let mut per_frame: Vec<f64> =
                        frames_ns.into_iter().map(|mut v| median(&mut v)).collect();
                    let frames_used = per_frame.len().max(1) as f64;
                    let med_ms = median(&mut per_frame) * 1e-6;
                    let rays_per_frame = ray_count as f64 / frames_used;
                    let units: Vec<Vec<f64>> = (0..args.paired.frames)
                        .filter(|&f| !ns[0][f].is_empty())
                        .map(|f| {
                            ns[e][f]
                                .iter()
                                .zip(&ns[0][f])
                                .map(|(a, b)| (a / b).ln())
                                .collect()
                        })
                        .collect();
                    let d = if e == 0 {
                        None
                    } else {
                        stats::paired_delta(
                            &units,
                            stats::BOOTSTRAP_RESAMPLES,
                            args.paired.seed as u64 ^ e as u64,
                        )
                    };
                    let (delta_pct, delta_ci_pct, verdict) = match &d {
                        _ if ray_count == 0 => (f64::NAN, None, NO_RAYS.to_string()),
                        Some(d) => (d.fps_pct(), d.ci_pct(), d.verdict()),
                        None => (0.0, None, "baseline".to_string()),
                    };
                    // Nothing traced: no time, speed or count per ray.
                    let or_nan = |x: f64| if ray_count > 0 { x } else { f64::NAN };
                    let n = ray_count.max(1) as f64;
                    rows.push(KernelRow {
                        scene: scene.name.clone(),
                        heuristic: h,
                        rays: kind,
                        kernel: kernels[e],
                        ray_count,
                        gpu_ms_median: or_nan(med_ms),
                        mrays_per_s: or_nan(if med_ms > 0.0 {
                            rays_per_frame / (med_ms * 1e3)
                        } else {
                            f64::NAN
                        }),
                        nodes_per_ray: or_nan(counts[e].0 as f64 / n),
                        tris_per_ray: or_nan(counts[e].1 as f64 / n),
                        delta_pct,
                        delta_ci_pct,
                        verdict,
                        gpu_ns: ns[e].clone(),
                    });
                    let r = rows.last().ok_or("no row")?;
                    println!(
                        "  {:<12} {:>5} {:<8} {:<16} {:>8} ms {:>8} Mrays/s  nodes {:>6} tris {:>6}  Δ {} {}",
                        r.scene, h.name(), kind.name(), r.kernel.name(), num(r.gpu_ms_median, 3), num(r.mrays_per_s, 2),
                        num(r.nodes_per_ray, 2), num(r.tris_per_ray, 2), delta_cell(r), r.verdict
                    );
                }
            }
        }
    }
    args.paired.write_json(gpu.info(), &rows)?;
    if let Some(path) = &args.paired.md {
        let mut md = format!(
            "Kernels on {} ({}), {} frames × {} rounds at {}, seed {}; Δ = speed against `{}` (positive: faster), 95 % CI.\n\n| scene | tree | rays | kernel | ms/frame | Mrays/s | nodes/ray | tris/ray | Δ | verdict |\n|---|---|---|---|---|---|---|---|---|---|\n",
            gpu.info().name, gpu.info().driver, args.paired.frames, args.paired.rounds, args.paired.size, args.paired.seed, kernels[0]
        );
        for r in &rows {
            md += &format!(
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                crate::text::md_cell(&r.scene),
                r.heuristic.name(),
                r.rays.name(),
                r.kernel.name(),
                num(r.gpu_ms_median, 3),
                num(r.mrays_per_s, 2),
                num(r.nodes_per_ray, 2),
                num(r.tris_per_ray, 2),
                delta_cell(r),
                crate::text::md_cell(&r.verdict)
            );
        }
        super::common::write_file(path, &md)?;
    }
    super::common::check_validation(&gpu)?;
    Ok(())
}

/// "+1.23 % [+0.80, +1.66]"; "+1.23 % [–]" without an interval (a single paired sample); "–"
/// for the baseline.
fn delta_cell(r: &KernelRow) -> String {
    match (r.verdict.as_str(), r.delta_ci_pct) {
        ("baseline", _) | (NO_RAYS, _) => "–".into(),
        (_, Some((lo, hi))) => format!("{:+.2} % [{lo:+.2}, {hi:+.2}]", r.delta_pct),
        (_, None) => format!("{:+.2} % [–]", r.delta_pct),
    }
}

/// The verdict of a distribution that traced no ray.
pub(crate) const NO_RAYS: &str = "no rays traced";

/// Median of `v` (sorted in place), the accuracy module's interpolating quantile at 0.5.
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    crate::accuracy::visits::quantile(v, 0.5)
}
