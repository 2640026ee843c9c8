//! `siroh wide [SCENE ...]` (issue 18): binary and wide trees of every heuristic timed on the same
//! rays, interleaved in one command buffer per frame and round (the bench's paired design:
//! position-balanced orders, Δ = mean log time ratio over frames with a bootstrap 95 % CI): each
//! width against the same tree's binary kernel, and SIROH against SAH at each width. Width 2 is the
//! binary tree and kernel (`glsl/trace.comp`, if-if, f32 watertight); 4 and 8 are the tree collapsed
//! by [`crate::bvh::collapse`] under its own metric, traced by `glsl/trace_wide.comp`; 8c the tree
//! collapsed to 8 wide with leaves of ≤ 3 and laid out as compressed nodes ([`crate::cwbvh`]),
//! traced by `glsl/trace_cwbvh.comp` (f32 watertight everywhere, so only the layout and loop
//! differ). Counts per ray come from each kernel's counting variant on the same rays (untimed).

use crate::text::fixed_or_dash as num;
use serde::Serialize;

use super::common::{build_bvh, BoxError, GpuOpts, PairedOpts, TreeOpts};
use super::width::{WideTree, Width};
use super::CliResult;
use crate::bvh::Heuristic;
use crate::gpu::trace::{DeviceTree, Query, TraceBindings, Tracer, Variant};
use crate::gpu::wide::{
    trace_paired_mixed, DeviceWideTree, Dispatch, WideBindings, WideTracer, WideVariant,
};
use crate::rays::RayKind;
use crate::stats;

/// Arguments of `siroh wide`.
#[derive(clap::Args, Debug)]
pub struct WideArgs {
    /// Scenes (default: sibenik and conference where their meshes are found, else the built-ins).
    pub scenes: Vec<String>,
    /// Widths (2 = the binary tree and kernel; 4, 8 = collapsed wide trees; 8c = the compressed
    /// 8-wide tree).
    #[arg(long, value_delimiter = ',', default_value = "2,4,8,8c")]
    pub width: Vec<String>,
    #[command(flatten)]
    pub paired: PairedOpts,
    #[command(flatten)]
    pub tree: TreeOpts,
    #[command(flatten)]
    pub gpu: GpuOpts,
}

/// A paired difference as the table shows it.
#[derive(Clone, Debug, Serialize)]
pub struct DeltaCell {
    /// Δ speed in per cent (positive: faster).
    pub pct: f64,
    /// Its 95 % interval (`null` for a single paired sample, which has none).
    pub ci_pct: Option<(f64, f64)>,
    /// "faster …", "slower …", "no difference resolved (±x %)", or why there is no 95 %
    /// interval ("one paired sample: noise not measured", "too few frames for a 95 % interval
    /// (n = 3; ≥ 6 needed)").
    pub verdict: String,
    /// The verdict as the tables print it beside the interval ("faster", "slower", …).
    #[serde(skip)]
    pub short_verdict: String,
}

impl DeltaCell {
    fn of(d: &stats::Delta) -> Self {
        Self {
            pct: d.fps_pct(),
            ci_pct: d.ci_pct(),
            verdict: d.verdict(),
            short_verdict: d.short_verdict(),
        }
    }

    /// "+1.23 % [+0.80, +1.66] faster", "+1.23 % [–] one paired sample: noise not measured", or
    /// "–" where there is no such Δ.
    fn cell(this: &Option<Self>) -> String {
        match this {
            Some(d) => match d.ci_pct {
                Some((lo, hi)) => {
                    format!("{:+.2} % [{lo:+.2}, {hi:+.2}] {}", d.pct, d.short_verdict)
                }
                None => format!("{:+.2} % [–] {}", d.pct, d.short_verdict),
            },
            None => "–".into(),
        }
    }
}

/// One tree at one width on one distribution.
#[derive(Debug, Serialize)]
pub struct WideRow {
    /// Scene.
    pub scene: String,
    /// Tree heuristic.
    pub heuristic: Heuristic,
    /// Width (2: binary).
    pub width: u32,
    /// The compressed 8-wide layout ("8c").
    pub compressed: bool,
    /// Distribution.
    pub rays: RayKind,
    /// Rays over all frames.
    pub ray_count: u64,
    /// Median GPU ms per frame. A distribution that traced no ray (`ray_count` 0) has no time,
    /// speed, counts per ray or Δ: NaN, `null` in JSON, "–" in the tables.
    #[serde(with = "crate::measures::nan_as_null")]
    pub gpu_ms_median: f64,
    /// Rays per second at the median, millions.
    #[serde(with = "crate::measures::nan_as_null")]
    pub mrays_per_s: f64,
    /// Nodes (wide nodes at width 4, 8) visited per ray, from the kernel's counting variant.
    #[serde(with = "crate::measures::nan_as_null")]
    pub nodes_per_ray: f64,
    /// Triangles tested per ray.
    #[serde(with = "crate::measures::nan_as_null")]
    pub tris_per_ray: f64,
    /// Node bytes per triangle (64-byte binary nodes; 32 bytes per wide child slot; 80-byte
    /// compressed nodes).
    pub node_bytes_per_triangle: f64,
    /// The tree's cost under its own metric at this width.
    pub cost: f64,
    /// Against the same tree at width 2 (None for width 2 itself).
    pub vs_binary: Option<DeltaCell>,
    /// Against the first heuristic's tree at the same width (None for that tree).
    pub vs_first_tree: Option<DeltaCell>,
    /// GPU ns of every interval: [frame][round].
    pub gpu_ns: Vec<Vec<f64>>,
}

/// One tree at one width, ready on the device.
struct Entry {
    heuristic: Heuristic,
    width: Width,
    binary: Option<DeviceTree>,
    wide: Option<DeviceWideTree>,
    bytes_per_tri: f64,
    cost: f64,
}

/// Run `siroh wide`.
pub fn run(args: &WideArgs) -> CliResult {
    crate::cli::common::check_outputs(
        &[
            ("--json", args.paired.json.as_deref()),
            ("--md", args.paired.md.as_deref()),
        ],
        &[],
    )?;
    let widths = Width::parse_list(&args.width)?;
    if let Some(w) = args.paired.few_units_warning() {
        eprintln!("{w}");
    }
    if widths.is_empty() {
        return Err("--width: name at least one width".into());
    }
    let (kinds, heuristics, (width, height)) = args.paired.parse()?;
    let scenes = args
        .tree
        .load_named_or(&args.scenes, |n| n == "sibenik" || n == "conference")?;
    let gpu = args.gpu.open()?;
    println!(
        "wide on {} ({}): widths {} × trees {}, {} frames × {} rounds at {width}x{height}",
        gpu.info().name,
        gpu.info().driver,
        args.width.join(","),
        args.paired.heuristic,
        args.paired.frames,
        args.paired.rounds
    );
    let mut rows = Vec::new();
    for scene in &scenes {
        let boxes = scene.boxes();
        let mut entries: Vec<Entry> = Vec::new();
        // The first tree's binary layout: its primary hits spawn every distribution's rays.
        let mut reference = None;
        for &h in &heuristics {
            let cfg = args.tree.config(h)?;
            let cfg = crate::fit::with_field(scene, &cfg)?;
            let tree = build_bvh(&scene.name, &boxes, &cfg)?;
            tree.validate(&boxes)
                .map_err(|e| format!("scene `{}`: the {h} tree is invalid: {e}", scene.name))?;
            let flat = tree.flatten(&scene.triangles);
            for &w in &widths {
                let tris = scene.triangles.len().max(1) as f64;
                let e = if w == Width::Binary {
                    Entry {
                        heuristic: h,
                        width: w,
                        binary: Some(DeviceTree::upload(&gpu, h.name(), &flat)?),
                        wide: None,
                        bytes_per_tri: flat.nodes.len() as f64 * 64.0 / tris,
                        cost: tree.cost(h, &cfg),
                    }
                } else {
                    let what = format!("scene `{}`, {h} tree", scene.name);
                    let wt = WideTree::build(&what, &tree, &cfg, &boxes, &scene.triangles, w)?;
                    Entry {
                        heuristic: h,
                        width: w,
                        binary: None,
                        wide: Some(wt.upload(&gpu, &format!("{h} {w}-wide"))?),
                        bytes_per_tri: wt.node_bytes_per_triangle(),
                        cost: wt.cost(h, cfg.ct, cfg.ci),
                    }
                };
                entries.push(e);
            }
            if reference.is_none() {
                reference = Some(flat);
            }
        }
        let reference = reference.ok_or("no tree")?;
        let flight = args.paired.flight(scene, &reference, (width, height));
        let m = entries.len();
        for &kind in &kinds {
            let q = if kind.any_hit() {
                Query::Any
            } else {
                Query::Closest
            };
            let bvar = |counters| match q {
                Query::Any => Variant::any(counters),
                Query::Closest => Variant::closest(counters),
            };
            let wvar = |w: Width, counters| WideVariant {
                width: w.children(),
                query: q,
                counters,
                compressed: w.compressed(),
            };
            let tracer = Tracer::with_fp64(&gpu, &[bvar(false), bvar(true)], 2, false)?;
            let wide_variants: Vec<WideVariant> = [Width::W4, Width::W8, Width::Cw8]
                .into_iter()
                .filter(|w| widths.contains(w))
                .flat_map(|w| [wvar(w, false), wvar(w, true)])
                .collect();
            let wtracer = WideTracer::with_fp64(&gpu, &wide_variants, 2, false)?;
            let timestamps = gpu.timestamps(2 * m as u32)?;
            let mut ns = vec![vec![Vec::new(); args.paired.frames]; m];
            let mut counts = vec![(0u64, 0u64); m];
            let mut ray_count = 0u64;
            for (f, frame) in flight.iter().enumerate() {
                let Some((batch, n)) = frame.batch(&gpu, scene, kind)? else {
                    continue;
                };
                ray_count += n as u64;
                enum Bound {
                    B(TraceBindings),
                    W(WideBindings),
                }
                let bound: Vec<Bound> = entries
                    .iter()
                    .map(|e| -> Result<Bound, BoxError> {
                        Ok(match (&e.binary, &e.wide) {
                            (Some(t), _) => Bound::B(tracer.bind(t, &batch)?),
                            (_, Some(t)) => Bound::W(wtracer.bind(t, &batch)?),
                            _ => return Err("an entry without a tree".into()),
                        })
                    })
                    .collect::<Result<_, _>>()?;
                let dispatch = |counters: bool| -> Vec<Dispatch> {
                    bound
                        .iter()
                        .zip(&entries)
                        .map(|(b, e)| match b {
                            Bound::B(s) => Dispatch::Binary(&tracer, s, bvar(counters)),
                            Bound::W(s) => Dispatch::Wide(&wtracer, s, wvar(e.width, counters)),
                        })
                        .collect()
                };
                // Counts (untimed), one entry at a time.
                let counting = dispatch(true);
                for (e, d) in counting.iter().enumerate() {
                    let (_, status) = trace_paired_mixed(
                        &gpu,
                        &timestamps,
                        std::slice::from_ref(d),
                        &[0],
                        &batch,
                        1,
                    )?;
                    if status.overflowed > 0 {
                        return Err(format!(
                            "{}: {} rays overflowed the stack",
                            scene.name, status.overflowed
                        )
                        .into());
                    }
                    let c = batch.counters(&gpu)?;
                    counts[e].0 += c.iter().map(|x| u64::from(x[0])).sum::<u64>();
                    counts[e].1 += c.iter().map(|x| u64::from(x[1])).sum::<u64>();
                }
                let timed = dispatch(false);
                let identity: Vec<usize> = (0..m).collect();
                trace_paired_mixed(&gpu, &timestamps, &timed, &identity, &batch, 1)?;
                for round in 0..args.paired.rounds {
                    let order =
                        stats::dispatch_order(m, args.paired.seed as u64 ^ kind as u64, round, f);
                    let (t, status) =
                        trace_paired_mixed(&gpu, &timestamps, &timed, &order, &batch, 1)?;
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
            let delta = |a: usize, b: usize| {
                let units: Vec<Vec<f64>> = (0..args.paired.frames)
                    .filter(|&f| !ns[b][f].is_empty())
                    .map(|f| {
                        ns[a][f]
                            .iter()
                            .zip(&ns[b][f])
                            .map(|(x, y)| (x / y).ln())
                            .collect()
                    })
                    .collect();
                stats::paired_delta(
                    &units,
                    stats::BOOTSTRAP_RESAMPLES,
                    args.paired.seed as u64 ^ (a * 64 + b) as u64,
                )
                .map(|d| DeltaCell::of(&d))
            };
            for (i, e) in entries.iter().enumerate() {
                let binary = entries
                    .iter()
                    .position(|x| x.heuristic == e.heuristic && x.width == Width::Binary);
                let first = entries
                    .iter()
                    .position(|x| x.heuristic == heuristics[0] && x.width == e.width);
                let mut per_frame: Vec<f64> = ns[i]
                    .iter()
                    .filter(|v| !v.is_empty())
                    .map(|v| {
                        let mut v = v.clone();
                        median(&mut v)
                    })
                    .collect();
                let frames_used = per_frame.len().max(1) as f64;
                let med_ms = median(&mut per_frame) * 1e-6;
                let n = ray_count.max(1) as f64;
                // Nothing traced: no time, speed or count per ray.
                let or_nan = |x: f64| if ray_count > 0 { x } else { f64::NAN };
                rows.push(WideRow {
                    scene: scene.name.clone(),
                    heuristic: e.heuristic,
                    width: e.width.children(),
                    compressed: e.width.compressed(),
                    rays: kind,
                    ray_count,
                    gpu_ms_median: or_nan(med_ms),
                    mrays_per_s: or_nan(if med_ms > 0.0 {
                        ray_count as f64 / frames_used / (med_ms * 1e3)
                    } else {
                        f64::NAN
                    }),
                    nodes_per_ray: or_nan(counts[i].0 as f64 / n),
                    tris_per_ray: or_nan(counts[i].1 as f64 / n),
                    node_bytes_per_triangle: e.bytes_per_tri,
                    cost: e.cost,
                    vs_binary: binary.filter(|&b| b != i).and_then(|b| delta(i, b)),
                    vs_first_tree: first.filter(|&b| b != i).and_then(|b| delta(i, b)),
                    gpu_ns: ns[i].clone(),
                });
                let r = rows.last().ok_or("no row")?;
                println!(
                    "  {:<12} {:>5} w{:<2} {:<8} {:>8} ms {:>8} Mrays/s  nodes {:>6} tris {:>6}  {:>5.1} B/tri  vs binary {}  vs {} {}",
                    r.scene, r.heuristic.name(), e.width.to_string(), kind.name(), num(r.gpu_ms_median, 3), num(r.mrays_per_s, 2),
                    num(r.nodes_per_ray, 2), num(r.tris_per_ray, 2), r.node_bytes_per_triangle,
                    DeltaCell::cell(&r.vs_binary), heuristics[0], DeltaCell::cell(&r.vs_first_tree)
                );
            }
        }
    }
    args.paired.write_json(gpu.info(), &rows)?;
    if let Some(path) = &args.paired.md {
        let mut md = format!(
            "Binary and wide trees on {} ({}), {} frames × {} rounds at {}, seed {}; every tree and width of a scene and distribution in one command buffer per frame and round; Δ = speed (positive: faster) with its 95 % CI, against the same tree's binary kernel and against the {} tree at the same width.\n\n| scene | tree | width | rays | ms/frame | Mrays/s | nodes/ray | tris/ray | node B/tri | cost | vs binary | vs {} |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
            gpu.info().name, gpu.info().driver, args.paired.frames, args.paired.rounds, args.paired.size, args.paired.seed, heuristics[0], heuristics[0]
        );
        for r in &rows {
            md += &format!(
                "| {} | {} | {} | {} | {} | {} | {} | {} | {:.1} | {:.3} | {} | {} |\n",
                crate::text::md_cell(&r.scene),
                r.heuristic.name(),
                if r.compressed {
                    "8c".to_string()
                } else {
                    r.width.to_string()
                },
                r.rays.name(),
                num(r.gpu_ms_median, 3),
                num(r.mrays_per_s, 2),
                num(r.nodes_per_ray, 2),
                num(r.tris_per_ray, 2),
                r.node_bytes_per_triangle,
                r.cost,
                crate::text::md_cell(&DeltaCell::cell(&r.vs_binary)),
                crate::text::md_cell(&DeltaCell::cell(&r.vs_first_tree))
            );
        }
        super::common::write_file(path, &md)?;
    }
    super::common::check_validation(&gpu)?;
    Ok(())
}

/// Median of `v` (sorted in place), the accuracy module's interpolating quantile at 0.5.
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    crate::accuracy::visits::quantile(v, 0.5)
}
