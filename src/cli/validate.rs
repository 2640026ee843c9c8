//! `siroh validate SCENE`: the same rays through the GPU kernels and the CPU reference over the same
//! tree, compared per ray (same primitive, or an equal-t tie), counters compared too, and a subset
//! against the f64 brute force. Non-zero exit on any GPU/CPU mismatch of the watertight kernel.

use std::path::PathBuf;

use rayon::prelude::*;
use serde::Serialize;

use super::common::{
    check_frame, check_validation, parse_size, tree_or_file, GpuOpts, TreeArg, TreeOpts,
};
use super::width::{WideTree, Width};
use super::CliResult;
use crate::agreement::{compare_abs, compare_with_oracle, Agreement, DEFAULT_REL_TOL};
use crate::bvh::Heuristic;
use crate::constants::NO_HIT;
use crate::frame::{self, FrameSpec};
use crate::gpu::trace::{KernelChoice, Query, RayBatch, Tracer};
use crate::gpu::wide::{WideTracer, WideVariant};
use crate::layout::GpuHit;
use crate::rays::{self, RayKind};
use crate::trace::{
    brute_any_f64_checked, brute_closest_f64, trace_all_ref, trace_closest_all, triangles_of,
};

/// Relative t tolerance against the f64 brute force (f32 rounding of t over the whole path).
pub const BRUTE_REL_TOL: f64 = 1e-4;
/// Absolute t tolerance against the brute force, as a fraction of the scene box diagonal: the f32
/// watertight test's t error for rays grazing a nearby surface scales with the coordinates, not with
/// t (seen: Sponza, a diffuse ray hitting the same triangle at t 0.00867 vs 0.00878 in f64).
pub const BRUTE_ABS_TOL_PER_DIAGONAL: f64 = 1e-5;
/// Brute-force disagreements tolerated, as a fraction of the rays compared: f32 and f64 may
/// legitimately disagree on rays that graze a silhouette edge within rounding. More than this is a bug.
pub const BRUTE_MAX_MISMATCH_FRACTION: f64 = 1e-3;

/// On a device whose division does not round like the CPU's ([`crate::gpu::rounding`]): the
/// largest fraction of rays whose counters may differ from the CPU reference's. A counter
/// difference needs a slab or edge comparison whose margin is within the division's error (2.5 ULP,
/// ~3e-7 relative) of 0; a ray makes ~10² such comparisons with margins spread smoothly over the
/// node's scale, so about 10² × 3e-7 ≈ 3e-5 of the rays are expected to differ; 1e-3 leaves a
/// factor 30 for clustered margins (axis-aligned scenes) and flags a real divergence.
pub const COUNTER_MAX_DIFF_FRACTION: f64 = 1e-3;

/// Arguments of `siroh validate`.
#[derive(clap::Args, Debug)]
pub struct ValidateArgs {
    /// A mesh file (.obj, .gltf, .glb, .ply), a manifest, or a built-in scene.
    pub scene: String,
    /// Ray distributions (comma-separated): primary, shadow, ao, diffuse, interior, exterior, and
    /// at most one file:PATH of rays made elsewhere (siroh's ray format or .npy float32 N×8,
    /// traced closest-hit; invalid rays are clean misses, and the GPU must reject as many).
    #[arg(long, default_value = "primary,shadow,ao,diffuse,interior,exterior")]
    pub rays: String,
    /// Trees to check (comma-separated heuristics).
    #[arg(long, default_value = "sah,siroh")]
    pub heuristic: String,
    /// A tree built elsewhere (README "Tree files"): checked against the scene's triangles, then
    /// validated in place of the tree of its heuristic (added to --heuristic when absent).
    #[arg(long = "tree", value_name = "FILE")]
    pub tree_file: Option<PathBuf>,
    /// Image size of the frame whose primary rays are checked (secondaries follow from its hits;
    /// interior/exterior sets have one ray per pixel).
    #[arg(long, allow_hyphen_values = true, default_value = "128x128")]
    pub size: String,
    /// Frame of the flight.
    #[arg(long, default_value_t = 0)]
    pub frame: usize,
    /// Frames the flight is divided into.
    #[arg(long, default_value_t = 16)]
    pub frames: usize,
    /// The traversal kernel checked: watertight, watertight-fp64, moller-trumbore, while-while,
    /// speculative, persistent, quantized, quantized-while-while or quantized-persistent, each
    /// against the CPU reference of its loop (the quantized ones on the decoded boxes). Default: the
    /// watertight test with its double-precision fallback where the device has shaderFloat64 (as
    /// the CPU reference), else without.
    #[arg(long)]
    pub kernel: Option<KernelChoice>,
    /// Check the tree collapsed to this width (4 or 8: `glsl/trace_wide.comp` against the wide
    /// CPU reference, hits and counters; 8c: the compressed 8-wide tree, `glsl/trace_cwbvh.comp`
    /// against its CPU reference) instead of the binary tree (2, the default).
    #[arg(long, default_value = "2")]
    pub width: String,
    /// Rays per distribution also checked against the f64 brute force (evenly spread).
    #[arg(long, default_value_t = 512)]
    pub brute: usize,
    #[command(flatten)]
    pub tree: TreeOpts,
    #[command(flatten)]
    pub gpu: GpuOpts,
    /// Write the report as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// One distribution on one tree.
#[derive(Debug, Serialize)]
pub struct ValidateRow {
    /// Tree heuristic.
    pub heuristic: Heuristic,
    /// Distribution.
    pub rays: RayKind,
    /// GPU against the CPU reference.
    pub gpu_cpu: Agreement,
    /// GPU against the f64 brute force on the subset.
    pub gpu_brute: Agreement,
    /// Rays the GPU flagged invalid / overflowed.
    pub invalid: u32,
    /// Rays whose stack overflowed.
    pub overflowed: u32,
}

/// Occlusion only (any-hit): hit/miss as prim 0 / NO_HIT, t and prim ids being undefined.
fn occlusion(v: &[GpuHit]) -> Vec<GpuHit> {
    v.iter()
        .map(|h| GpuHit {
            t: 0.0,
            prim_id: if h.prim_id == NO_HIT { NO_HIT } else { 0 },
            u: 0.0,
            v: 0.0,
        })
        .collect()
}

fn brute_subset(
    diagonal: f64,
    kind: RayKind,
    tris: &[(u32, crate::geom::Triangle)],
    rays: &[crate::geom::Ray],
    gpu: &[GpuHit],
    n: usize,
) -> Agreement {
    let n = n.min(rays.len());
    if n == 0 {
        return Agreement::default();
    }
    let idx: Vec<usize> = (0..n).map(|k| k * rays.len() / n).collect();
    let (brute, ambiguous): (Vec<GpuHit>, Vec<bool>) = idx
        .par_iter()
        .map(|&i| {
            if kind.any_hit() {
                let any = brute_any_f64_checked(tris, &rays[i]);
                let hit = GpuHit {
                    t: 0.0,
                    prim_id: if any.hit { 0 } else { NO_HIT },
                    u: 0.0,
                    v: 0.0,
                };
                (hit, any.ambiguous)
            } else {
                let b = brute_closest_f64(tris, &rays[i]);
                (b.to_gpu_hit(), b.ambiguous)
            }
        })
        .unzip();
    let mut sub: Vec<GpuHit> = idx.iter().map(|&i| gpu[i]).collect();
    if kind.any_hit() {
        sub = occlusion(&sub);
    }
    let mut a = compare_with_oracle(
        &sub,
        &brute,
        &ambiguous,
        BRUTE_REL_TOL,
        BRUTE_ABS_TOL_PER_DIAGONAL * diagonal,
    );
    for d in &mut a.worst {
        d.ray = idx[d.ray];
    }
    a
}

/// Run `siroh validate`.
pub fn run(args: &ValidateArgs) -> CliResult {
    crate::cli::common::check_outputs(&[("--json", args.json.as_deref())], &[])?;
    let selection = rays::RaySelection::parse(&args.rays)?;
    let kinds = selection.kinds;
    if kinds.is_empty() {
        return Err("--rays: no distribution given".into());
    }
    let file = match &selection.file {
        Some(path) => {
            let f = rays::file::read_rays(path)?;
            rays::file::check_traceable(path, f.rays.len())?;
            Some(f)
        }
        None => None,
    };
    let heuristics: Vec<Heuristic> = args
        .heuristic
        .split(',')
        .map(|h| h.trim().parse())
        .collect::<Result<_, _>>()?;
    crate::cli::common::no_duplicates("--heuristic", &heuristics)?;
    let tree_file = TreeArg::read(args.tree_file.as_deref())?;
    let heuristics = TreeArg::add_heuristic(tree_file.as_ref(), heuristics);
    let (width, height) = parse_size(&args.size)?;
    check_frame(args.frame, args.frames)?;
    let layout = Width::parse(&args.width)?;
    // The wide kernels have one loop and the watertight test, built with or without the f64
    // fallback: `--kernel watertight` (what the bench times) or `watertight-fp64` picks that.
    if layout != Width::Binary
        && args
            .kernel
            .is_some_and(|k| !matches!(k, KernelChoice::Watertight | KernelChoice::WatertightFp64))
    {
        return Err(
            "--kernel names a binary kernel; --width 4, 8 or 8c checks a wide kernel (with --kernel watertight or watertight-fp64 only)".into(),
        );
    }
    let scene = args.tree.load(&args.scene)?;
    let bounds = scene.bounds();
    let diagonal = bounds.extent().as_dvec3().length();
    let gpu = args.gpu.open()?;
    println!(
        "validate {} ({} triangles) on {}; frame {}/{} at {width}x{height}",
        scene.name,
        scene.triangles.len(),
        gpu.info().name,
        args.frame,
        args.frames
    );
    let division = crate::gpu::rounding::probe_division(&gpu)?;
    let exact_counters = division.exact();
    if exact_counters {
        println!(
            "  division: all {} probed 1/b and a/b correctly rounded: counters must match the CPU exactly",
            division.pairs
        );
    } else {
        println!(
            "  division: {} of {} probed 1/b and {} a/b differ from correctly rounded: counters may differ on at most {} of the rays",
            division.reciprocal_differences,
            division.pairs,
            division.quotient_differences,
            COUNTER_MAX_DIFF_FRACTION
        );
    }
    let spec = FrameSpec {
        frame: args.frame,
        frames: args.frames,
        width,
        height,
    };
    let primary = frame::primary(&scene, &spec);
    let (kernel, fp64) = match args.kernel {
        Some(k) => (k, k.fp64()),
        // The double-precision fallback where the device has it, named as such.
        None if gpu.info().shader_float64 => (KernelChoice::WatertightFp64, true),
        None => (KernelChoice::Watertight, false),
    };
    let variants = [
        kernel.variant(Query::Closest, true),
        kernel.variant(Query::Any, true),
    ];
    let tracer = Tracer::with_fp64(&gpu, &variants, 2, fp64)?;
    let traversal = kernel.traversal().reference();
    // The reference computes what the kernel computes: its loop and its triangle test.
    let tri_test = kernel.reference_test(fp64);
    let wide_variants = [Query::Closest, Query::Any].map(|query| WideVariant {
        width: layout.children(),
        query,
        counters: true,
        compressed: layout.compressed(),
    });
    let wtracer = if layout != Width::Binary {
        let t = WideTracer::with_fp64(&gpu, &wide_variants, 2, fp64)?;
        println!(
            "  {layout}-wide trees, kernel {}/{}",
            if layout.compressed() {
                "trace_cwbvh"
            } else {
                "trace_wide"
            },
            t.kernel_name(wide_variants[0])
        );
        Some(t)
    } else {
        println!("  kernel {} ({})", kernel, tracer.kernel_name(variants[0]));
        None
    };
    if let Some(f) = &file {
        println!(
            "  rays from {}: {} rays, {}",
            f.path.display(),
            f.rays.len(),
            f.invalid.describe()
        );
    }
    if let Some(t) = &tree_file {
        println!("  {}", t.describe());
    }
    let mut rows = Vec::new();
    let mut failed = Vec::new();
    // Distributions traced, and those without a ray (no primary hits to spawn from).
    let (mut checked, mut unchecked) = (0usize, Vec::<String>::new());
    let mut trees_used = Vec::new();
    for &h in &heuristics {
        let built = tree_or_file(&scene, &args.tree.config(h)?, tree_file.as_ref())?;
        trees_used.push(crate::cli::common::TreeUsed::new(
            &built.cfg,
            tree_file.as_ref(),
        ));
        // A quantized kernel's CPU reference traverses its decoded boxes (QuantizedBvh::reference).
        let (tree, quantized) = crate::cli::common::upload_binary(
            &gpu,
            kernel,
            h.name(),
            &built.flat,
            &format!("scene `{}`, {h} tree", scene.name),
        )?;
        println!("  {:>5} tree on the device: {}", h.name(), tree.describe());
        let tris = triangles_of(&built.flat);
        let wide = match &wtracer {
            Some(_) => {
                let boxes = scene.boxes();
                let what = format!("scene `{}`, {h} tree", scene.name);
                let wt = WideTree::build(
                    &what,
                    &built.tree,
                    &built.cfg,
                    &boxes,
                    &scene.triangles,
                    layout,
                )?;
                let dev = wt.upload(&gpu, &format!("{h} wide"))?;
                println!(
                    "  {:>5} {layout}-wide tree on the device: {}",
                    h.name(),
                    dev.describe()
                );
                Some((wt, dev))
            }
            None => None,
        };
        // The primary hits of this tree (CPU reference) seed the secondary distributions.
        let primary_hits: Vec<GpuHit> = trace_closest_all(&built.flat, &primary)
            .iter()
            .map(|r| r.hit)
            .collect();
        for &kind in &kinds {
            let generated;
            let ray_set: &[crate::geom::Ray] = match &file {
                Some(f) if kind == RayKind::File => &f.rays,
                _ => {
                    generated = frame::generate(
                        kind,
                        &scene,
                        &bounds,
                        &spec,
                        &primary,
                        &primary_hits,
                        frame::DEFAULT_AO_RAYS,
                    );
                    &generated.rays
                }
            };
            if ray_set.is_empty() {
                println!("  {h:>5} {kind:<8} no rays (no primary hits)");
                unchecked.push(format!("{h} {kind}"));
                continue;
            }
            checked += 1;
            let mut batch = RayBatch::new(&gpu, ray_set.len() as u32)?;
            batch.upload(&gpu, &rays::to_gpu(ray_set))?;
            let pick = usize::from(kind.any_hit());
            // The GPU's hits, counters and status, and the CPU reference's hits and counters.
            let (status, cpu) = match (&wtracer, &wide) {
                (Some(wt), Some((fw, dev))) => {
                    let set = wt.bind(dev, &batch)?;
                    let (_, status) = wt.trace(&gpu, &set, &batch, wide_variants[pick])?;
                    let cpu: Vec<_> = fw
                        .trace_all_with(ray_set, kind.any_hit(), tri_test)
                        .iter()
                        .map(|r| r.result)
                        .collect();
                    (status, cpu)
                }
                _ => {
                    let set = tracer.bind(&tree, &batch)?;
                    let (_, status) = tracer.trace(&gpu, &set, &batch, variants[pick])?;
                    (
                        status,
                        match &quantized {
                            Some(q) => q.reference(ray_set, kind.any_hit(), traversal, tri_test),
                            None => trace_all_ref(
                                &built.flat,
                                ray_set,
                                kind.any_hit(),
                                traversal,
                                tri_test,
                            ),
                        },
                    )
                }
            };
            let gpu_hits = batch.hits(&gpu)?;
            let counters = batch.counters(&gpu)?;
            let cpu_hits: Vec<GpuHit> = cpu.iter().map(|r| r.hit).collect();
            // t within 1e-5·max(|t|, min(diagonal, 1)): the fixed floor of 1 (`compare`) scaled
            // down in scenes smaller than that, where it would make any two hits a tie.
            let floor = DEFAULT_REL_TOL * diagonal.min(1.0);
            let mut gpu_cpu = if kind.any_hit() {
                compare_abs(
                    &occlusion(&gpu_hits),
                    &occlusion(&cpu_hits),
                    DEFAULT_REL_TOL,
                    floor,
                )
            } else {
                compare_abs(&gpu_hits, &cpu_hits, DEFAULT_REL_TOL, floor)
            };
            gpu_cpu.counter_differences = (0..cpu.len())
                .filter(|&i| counters[i] != [cpu[i].nodes_visited, cpu[i].tris_tested])
                .count();
            let gpu_brute = brute_subset(diagonal, kind, &tris, ray_set, &gpu_hits, args.brute);
            println!(
                "  {:>5} {:<8} {:>7} rays: GPU=CPU {} agree, {} ties, {} mismatches, {} counter diffs | vs f64 brute ({} rays): {} agree, {} ties, {} ambiguous, {} mismatches{}",
                h.name(),
                kind.name(),
                ray_set.len(),
                gpu_cpu.agree,
                gpu_cpu.ties,
                gpu_cpu.mismatches,
                gpu_cpu.counter_differences,
                gpu_brute.rays,
                gpu_brute.agree,
                gpu_brute.ties,
                gpu_brute.ambiguous,
                gpu_brute.mismatches,
                if status.overflowed > 0 { format!(" | {} STACK OVERFLOWS", status.overflowed) } else { String::new() }
            );
            for d in gpu_cpu.worst.iter().chain(&gpu_brute.worst).take(4) {
                println!(
                    "        ray {}: ({}, {}) vs ({}, {}), rel dt {:.2e}",
                    d.ray, d.a.0, d.a.1, d.b.0, d.b.1, d.rel_dt
                );
            }
            let counter_limit = if exact_counters {
                0.0
            } else {
                COUNTER_MAX_DIFF_FRACTION * cpu.len() as f64
            };
            if gpu_cpu.counter_differences as f64 > counter_limit {
                failed.push(format!(
                    "{} {}: counters differ on {} of {} rays{}",
                    h.name(),
                    kind.name(),
                    gpu_cpu.counter_differences,
                    cpu.len(),
                    if exact_counters {
                        " (this device divides like the CPU: they must match)"
                    } else {
                        ""
                    }
                ));
            }
            if let Some(f) = file.as_ref().filter(|_| kind == RayKind::File) {
                println!(
                    "        GPU rejected {} rays as invalid, the file has {}",
                    status.invalid, f.invalid.count
                );
                if status.invalid as usize != f.invalid.count {
                    failed.push(format!(
                        "{} file: the GPU rejected {} rays as invalid, the CPU rule {}",
                        h.name(),
                        status.invalid,
                        f.invalid.count
                    ));
                }
            }
            if gpu_cpu.mismatches > 0 || status.overflowed > 0 {
                failed.push(format!(
                    "{} {}: {} GPU/CPU mismatches, {} overflows",
                    h.name(),
                    kind.name(),
                    gpu_cpu.mismatches,
                    status.overflowed
                ));
            }
            if gpu_brute.mismatches as f64
                > BRUTE_MAX_MISMATCH_FRACTION * gpu_brute.rays.max(1) as f64
                && gpu_brute.mismatches > 0
            {
                failed.push(format!(
                    "{} {}: {} of {} rays differ from the f64 brute force",
                    h.name(),
                    kind.name(),
                    gpu_brute.mismatches,
                    gpu_brute.rays
                ));
            }
            rows.push(ValidateRow {
                heuristic: h,
                rays: kind,
                gpu_cpu,
                gpu_brute,
                invalid: status.invalid,
                overflowed: status.overflowed,
            });
        }
    }
    if let Some(path) = &args.json {
        #[derive(Serialize)]
        struct Report<'a> {
            scene: &'a str,
            #[serde(skip_serializing_if = "Option::is_none")]
            ray_file: Option<crate::bench::RayFileInfo>,
            device: &'a crate::gpu::DeviceInfo,
            /// The frame whose rays were checked, and the image size.
            frame: usize,
            frames: usize,
            size: String,
            /// The binary kernel checked and whether it had the f64 fallback.
            kernel: KernelChoice,
            fp64: bool,
            /// Rays per distribution checked against the f64 brute force.
            brute_rays: usize,
            width: u32,
            layout: Width,
            division: crate::gpu::rounding::DivisionProbe,
            exact_counters: bool,
            /// Whether every ray check passed (the validation layer is checked after the JSON is
            /// written: the exit status says both).
            passed: bool,
            /// The trees checked, in `rows`' heuristic order: metric and split search, or the
            /// tree file.
            trees: &'a [crate::cli::common::TreeUsed],
            rows: &'a [ValidateRow],
        }
        let text = serde_json::to_string_pretty(&Report {
            scene: &scene.name,
            ray_file: file
                .as_ref()
                .map(|f| crate::bench::RayFileInfo::new(&f.path, &f.rays)),
            device: gpu.info(),
            frame: args.frame,
            frames: args.frames,
            size: format!("{width}x{height}"),
            kernel,
            fp64,
            brute_rays: args.brute,
            width: layout.children(),
            layout,
            division,
            exact_counters,
            passed: failed.is_empty() && checked > 0,
            trees: &trees_used,
            rows: &rows,
        })?;
        crate::cli::common::write_file(path, &(text + "\n"))?;
    }
    check_validation(&gpu)?;
    if !failed.is_empty() {
        return Err(format!("validation failed: {}", failed.join("; ")).into());
    }
    if checked == 0 {
        return Err(format!(
            "nothing validated: no distribution had a ray ({})",
            unchecked.join(", ")
        )
        .into());
    }
    if unchecked.is_empty() {
        println!("all distributions agree");
    } else {
        println!(
            "all distributions with rays agree; none to check in {} (no primary hits)",
            unchecked.join(", ")
        );
    }
    Ok(())
}
