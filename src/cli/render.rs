//! `siroh render SCENE`: one frame of the scene's flight traced on the GPU — primary rays with
//! counters, shadow rays to the point light, optional ambient occlusion — shaded with Lambert from
//! the light, written as one EXR with named channels and optionally PNG previews (tone-mapped colour
//! and the per-pixel cost as a heat map); or, with `--diff-heuristics A,B`, the signed per-pixel cost
//! difference between two trees. `--width 4|8|8c` traces the tree collapsed to that width instead
//! (the wide kernels; the counter channels then count wide nodes).

use std::path::{Path, PathBuf};

use glam::Vec3;

use super::common::{
    check_frame, check_validation, parse_size, tree_or_file, BoxError, BuiltTree, GpuOpts, TreeArg,
    TreeOpts,
};
use super::width::{WideTree, Width};
use super::CliResult;
use crate::bvh::Heuristic;
use crate::constants::NO_HIT;
use crate::frame::{self, FrameSpec};
use crate::geom::Ray;
use crate::gpu::trace::{DeviceTree, KernelChoice, Query, RayBatch, Tracer, Variant};
use crate::gpu::wide::{DeviceWideTree, WideTracer, WideVariant};
use crate::gpu::Gpu;
use crate::layout::GpuHit;
use crate::rays::{self, RayKind};
use crate::report::colormap::tonemap_srgb8;
use crate::report::exr::{write_exr, Channel};
use crate::report::png::{write_heatmap, write_rgb8, Scale};

/// Diffuse albedo of every surface (the scene has no materials; nothing it does not need).
pub const ALBEDO: f32 = 0.75;
/// Ambient term, as a fraction of the exposure-normalised direct light.
pub const AMBIENT: f32 = 0.06;

/// Arguments of `siroh render`.
#[derive(clap::Args, Debug)]
pub struct RenderArgs {
    /// A mesh file (.obj, .gltf, .glb, .ply), a manifest, or a built-in scene.
    pub scene: String,
    /// Metric of the tree to trace.
    #[arg(long, default_value = "sah")]
    pub heuristic: Heuristic,
    /// Frame of the flight.
    #[arg(long, default_value_t = 0)]
    pub frame: usize,
    /// Frames the flight is divided into.
    #[arg(long, default_value_t = 16)]
    pub frames: usize,
    /// Image size WIDTHxHEIGHT.
    #[arg(long, allow_hyphen_values = true, default_value = "512x512")]
    pub size: String,
    /// Secondary rays shaded with: "shadow" (always) and optionally "ao" (comma-separated).
    #[arg(long, default_value = "shadow")]
    pub rays: String,
    /// AO rays per pixel when "ao" is in --rays (1..=64; traced in batches that fit the device's
    /// storage buffers).
    #[arg(long, default_value_t = frame::DEFAULT_AO_RAYS, value_parser = crate::cli::common::parse_ao_rays)]
    pub ao_rays: u32,
    /// The EXR to write (channels R G B Z N.X N.Y N.Z prim_id nodes_visited tris_tested cost).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// PNG preview (tone-mapped); the cost heat map goes beside it as NAME.cost.png. With
    /// --diff-heuristics: the signed cost-difference heat map.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// A tree built elsewhere (README "Tree files"): checked against the scene's triangles, then
    /// rendered (with --diff-heuristics: in place of the tree of its heuristic).
    #[arg(long = "tree", value_name = "FILE", conflicts_with = "heuristic")]
    pub tree_file: Option<PathBuf>,
    /// Two heuristics A,B: write the per-pixel cost difference B − A of their trees.
    #[arg(long, value_name = "A,B")]
    pub diff_heuristics: Option<String>,
    /// The traversal kernel: watertight (default), watertight-fp64, moller-trumbore,
    /// while-while, speculative, persistent, quantized, quantized-while-while or
    /// quantized-persistent (the cost channel counts what that kernel visits).
    #[arg(long, default_value = "watertight")]
    pub kernel: KernelChoice,
    /// Trace the tree collapsed to this width: 2 (the binary tree, default), 4 or 8 (uncompressed
    /// wide nodes, `glsl/trace_wide.comp`), 8c (compressed 8-wide, `glsl/trace_cwbvh.comp`); the
    /// counter channels then count wide nodes. Wide kernels run the watertight test.
    #[arg(long, default_value = "2")]
    pub width: String,
    #[command(flatten)]
    pub tree: TreeOpts,
    #[command(flatten)]
    pub gpu: GpuOpts,
    /// Write a summary as JSON: the frame, device, kernel, tree, per-ray means of the primary
    /// pass, the shadow (and AO) rays, and the files written.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// Per-ray means of one tree's primary pass (JSON).
#[derive(serde::Serialize)]
struct PassSummary {
    heuristic: Heuristic,
    pixels: usize,
    hit_pixels: usize,
    mean_cost: f64,
    nodes_per_ray: f64,
    tris_per_ray: f64,
}

impl PassSummary {
    fn new(heuristic: Heuristic, p: &Primary) -> Self {
        Self {
            heuristic,
            pixels: p.hits.len(),
            hit_pixels: p.hits.iter().filter(|h| h.prim_id != NO_HIT).count(),
            mean_cost: mean(&p.cost),
            nodes_per_ray: mean(&p.nodes.iter().map(|&x| x as f32).collect::<Vec<_>>()),
            tris_per_ray: mean(&p.tris.iter().map(|&x| x as f32).collect::<Vec<_>>()),
        }
    }
}

/// The primary pass of one tree: hits and per-pixel counters and cost.
struct Primary {
    hits: Vec<GpuHit>,
    nodes: Vec<u32>,
    tris: Vec<u32>,
    cost: Vec<f32>,
}

/// The kernels of a render: the binary tracer, or the wide one for `--width` 4, 8, 8c.
struct Kernels {
    kernel: KernelChoice,
    tracer: Tracer,
    primary: Variant,
    occlusion: Variant,
    wide: Option<(WideTracer, Width)>,
}

impl Kernels {
    fn new(gpu: &Gpu, kernel: KernelChoice, width: Width) -> Result<Self, BoxError> {
        let (primary, occlusion) = (
            kernel.variant(Query::Closest, true),
            kernel.variant(Query::Any, false),
        );
        let tracer = Tracer::with_fp64(gpu, &[primary, occlusion], 2, kernel.fp64())?;
        let wide = if width == Width::Binary {
            None
        } else {
            let variants = [(Query::Closest, true), (Query::Any, false)]
                .map(|(query, counters)| Self::wide_variant(width, query, counters));
            Some((WideTracer::new(gpu, &variants, 2)?, width))
        };
        Ok(Self {
            kernel,
            tracer,
            primary,
            occlusion,
            wide,
        })
    }

    fn wide_variant(width: Width, query: Query, counters: bool) -> WideVariant {
        WideVariant {
            width: width.children(),
            query,
            counters,
            compressed: width.compressed(),
        }
    }
}

/// A tree on the device: binary or wide.
enum RenderTree {
    Binary(DeviceTree),
    Wide(DeviceWideTree),
}

/// Trace `rays` (closest hit with counters, or any hit without) through `tree`.
fn trace(
    gpu: &Gpu,
    kernels: &Kernels,
    tree: &RenderTree,
    rays: &[Ray],
    query: Query,
) -> Result<(Vec<GpuHit>, Vec<[u32; 2]>), BoxError> {
    let mut batch = RayBatch::new(gpu, rays.len() as u32)?;
    batch.upload(gpu, &rays::to_gpu(rays))?;
    let counters = query == Query::Closest;
    let status = match (tree, &kernels.wide) {
        (RenderTree::Binary(t), _) => {
            let variant = if counters {
                kernels.primary
            } else {
                kernels.occlusion
            };
            let set = kernels.tracer.bind(t, &batch)?;
            kernels.tracer.trace(gpu, &set, &batch, variant)?.1
        }
        (RenderTree::Wide(t), Some((wt, w))) => {
            let set = wt.bind(t, &batch)?;
            let v = Kernels::wide_variant(*w, query, counters);
            wt.trace(gpu, &set, &batch, v)?.1
        }
        (RenderTree::Wide(_), None) => return Err("a wide tree without the wide kernels".into()),
    };
    if status.overflowed > 0 {
        return Err(format!(
            "{} rays overflowed the traversal stack (first: ray {})",
            status.overflowed, status.first_overflow
        )
        .into());
    }
    let counters = if counters {
        batch.counters(gpu)?
    } else {
        Vec::new()
    };
    Ok((batch.hits(gpu)?, counters))
}

fn primary_pass(
    gpu: &Gpu,
    kernels: &Kernels,
    built: &BuiltTree,
    scene: &crate::scene::Scene,
    name: &str,
    rays: &[Ray],
) -> Result<(RenderTree, Primary), BoxError> {
    let tree = match &kernels.wide {
        None => {
            let what = format!("scene `{}`, {name} tree", scene.name);
            let (t, _) =
                crate::cli::common::upload_binary(gpu, kernels.kernel, name, &built.flat, &what)?;
            RenderTree::Binary(t)
        }
        Some((_, w)) => {
            let boxes = scene.boxes();
            let what = format!("scene `{}`, {name} tree", scene.name);
            let wt = WideTree::build(&what, &built.tree, &built.cfg, &boxes, &scene.triangles, *w)?;
            RenderTree::Wide(wt.upload(gpu, &format!("{name} {w}-wide"))?)
        }
    };
    let (hits, counters) = trace(gpu, kernels, &tree, rays, Query::Closest)?;
    let (ct, ci) = (built.cfg.ct as f32, built.cfg.ci as f32);
    let nodes: Vec<u32> = counters.iter().map(|c| c[0]).collect();
    let tris: Vec<u32> = counters.iter().map(|c| c[1]).collect();
    let cost = counters
        .iter()
        .map(|c| ct * c[0] as f32 + ci * c[1] as f32)
        .collect();
    Ok((
        tree,
        Primary {
            hits,
            nodes,
            tris,
            cost,
        },
    ))
}

fn mean(v: &[f32]) -> f64 {
    v.iter().map(|&x| x as f64).sum::<f64>() / v.len().max(1) as f64
}

/// Sibling path `stem.SUFFIX.png` of a PNG path.
fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "render".into());
    path.with_file_name(format!("{stem}.{suffix}.png"))
}

/// Run `siroh render`.
pub fn run(args: &RenderArgs) -> CliResult {
    let cost_png = args.png.as_deref().map(|p| sibling(p, "cost"));
    crate::cli::common::check_outputs(
        &[
            ("--out", args.out.as_deref()),
            ("--png", args.png.as_deref()),
            ("--png's cost map", cost_png.as_deref()),
            ("--json", args.json.as_deref()),
        ],
        &[],
    )?;
    crate::cli::common::check_extension("--out", args.out.as_deref(), "exr")?;
    crate::cli::common::check_extension("--png", args.png.as_deref(), "png")?;
    let (width, height) = parse_size(&args.size)?;
    check_frame(args.frame, args.frames)?;
    let kinds = RayKind::parse_list(&args.rays)?;
    if kinds.contains(&RayKind::Ao) {
        crate::cli::common::check_ao_frame(width, height, args.ao_rays)?;
    }
    if let Some(k) = kinds
        .iter()
        .find(|k| !matches!(k, RayKind::Shadow | RayKind::Ao))
    {
        return Err(format!("--rays {k}: render shades with shadow and ao rays only").into());
    }
    let want_ao = kinds.contains(&RayKind::Ao);
    let layout = Width::parse(&args.width)?;
    if layout != Width::Binary && args.kernel != KernelChoice::Watertight {
        return Err(format!(
            "--kernel {} is a binary kernel; --width {layout} traces a wide kernel",
            args.kernel
        )
        .into());
    }
    let diff: Option<(Heuristic, Heuristic)> = match &args.diff_heuristics {
        None => None,
        Some(s) => {
            let parts: Vec<&str> = s.split(',').collect();
            if parts.len() != 2 {
                return Err(format!(
                    "--diff-heuristics {s:?}: give two heuristics, e.g. sah,siroh"
                )
                .into());
            }
            Some((parts[0].trim().parse()?, parts[1].trim().parse()?))
        }
    };
    if args.out.is_none() && args.png.is_none() {
        return Err("nothing to write: give --out FILE.exr and/or --png FILE.png".into());
    }
    let tree_file = TreeArg::read(args.tree_file.as_deref())?;
    if let (Some(t), Some((a, b))) = (&tree_file, diff) {
        if t.file.heuristic != a && t.file.heuristic != b {
            return Err(format!(
                "{}: the tree stands in for {}, which --diff-heuristics {a},{b} does not name",
                t.path.display(),
                t.file.heuristic
            )
            .into());
        }
    }
    let scene = args.tree.load(&args.scene)?;
    let bounds = scene.bounds();
    let gpu = args.gpu.open()?;
    let spec = FrameSpec {
        frame: args.frame,
        frames: args.frames,
        width,
        height,
    };
    let primary = frame::primary(&scene, &spec);
    let kernels = Kernels::new(&gpu, args.kernel, layout)?;
    let first = diff.map(|d| d.0).unwrap_or(
        tree_file
            .as_ref()
            .map_or(args.heuristic, |t| t.file.heuristic),
    );
    if let Some(t) = &tree_file {
        println!("{}", t.describe());
    }
    let built = tree_or_file(&scene, &args.tree.config(first)?, tree_file.as_ref())?;
    let (tree, pass) = primary_pass(&gpu, &kernels, &built, &scene, first.name(), &primary)?;
    let hit_pixels = pass.hits.iter().filter(|h| h.prim_id != NO_HIT).count();
    println!(
        "render {} frame {}/{} {width}x{height} on {}: {} tree{}, {hit_pixels} of {} pixels hit, mean cost {:.2} (nodes {:.2}, tris {:.2} per ray)",
        scene.name,
        args.frame,
        args.frames,
        gpu.info().name,
        first,
        if layout == Width::Binary {
            format!(", kernel {}", args.kernel)
        } else {
            format!(" collapsed to width {layout}")
        },
        primary.len(),
        mean(&pass.cost),
        mean(&pass.nodes.iter().map(|&x| x as f32).collect::<Vec<_>>()),
        mean(&pass.tris.iter().map(|&x| x as f32).collect::<Vec<_>>()),
    );

    let mut passes = vec![PassSummary::new(first, &pass)];
    let mut written: Vec<String> = Vec::new();
    let tree_stats = built.tree.stats_with(&built.cfg, false);

    // The other tree for --diff-heuristics.
    let cost_diff = match diff {
        Some((a, b)) => {
            let other = tree_or_file(&scene, &args.tree.config(b)?, tree_file.as_ref())?;
            let (_, pb) = primary_pass(&gpu, &kernels, &other, &scene, b.name(), &primary)?;
            passes.push(PassSummary::new(b, &pb));
            let d: Vec<f32> = pb.cost.iter().zip(&pass.cost).map(|(y, x)| y - x).collect();
            let (ma, mb) = (mean(&pass.cost), mean(&pb.cost));
            let cheaper = d.iter().filter(|&&x| x < 0.0).count();
            let dearer = d.iter().filter(|&&x| x > 0.0).count();
            println!(
                "cost per primary ray: {a} {ma:.3}, {b} {mb:.3} ({:+.2}%); {b} cheaper on {cheaper} pixels, dearer on {dearer}, equal on {}",
                100.0 * (mb - ma) / ma.max(1e-12),
                d.len() - cheaper - dearer
            );
            if let Some(png) = &args.png {
                write_heatmap(
                    png,
                    width,
                    height,
                    &d,
                    Scale::diverging_for(&d),
                    &format!("COST {}-{}", b.name(), a.name()),
                )?;
                println!(
                    "wrote {} (blue: {b} cheaper, red: {b} dearer)",
                    png.display()
                );
                written.push(png.display().to_string());
            }
            Some(d)
        }
        None => None,
    };

    // Shading: Lambert from the point light with a shadow ray; optional AO for the ambient term.
    let hitbuf = rays::HitBuffer::from_hits(&primary, &pass.hits, &scene.triangles);
    let n = spec.pixels();
    let mut visible = vec![0.0f32; n];
    let shadow_rays = frame::generate(
        RayKind::Shadow,
        &scene,
        &bounds,
        &spec,
        &primary,
        &pass.hits,
        1,
    );
    let mut lit_pixels = 0usize;
    if !shadow_rays.rays.is_empty() {
        let (occ, _) = trace(&gpu, &kernels, &tree, &shadow_rays.rays, Query::Any)?;
        lit_pixels = occ.iter().filter(|h| h.prim_id == NO_HIT).count();
        for (h, &src) in occ.iter().zip(&shadow_rays.source) {
            visible[src as usize] = if h.prim_id == NO_HIT { 1.0 } else { 0.0 };
        }
    }
    let mut ambient = vec![1.0f32; n];
    let mut ao_count = 0usize;
    if want_ao {
        let ao = frame::generate(
            RayKind::Ao,
            &scene,
            &bounds,
            &spec,
            &primary,
            &pass.hits,
            args.ao_rays,
        );
        ao_count = ao.rays.len();
        if !ao.rays.is_empty() {
            // In batches whose ray buffer fits one storage buffer of the device (lavapipe's
            // 128 MiB holds 4.19 M rays: 16 AO rays a pixel at 512×512).
            let per_batch = (gpu.info().max_storage_buffer_range as usize
                / std::mem::size_of::<crate::layout::GpuRay>())
            .max(1);
            let mut occ = Vec::with_capacity(ao.rays.len());
            for chunk in ao.rays.chunks(per_batch) {
                occ.extend(trace(&gpu, &kernels, &tree, chunk, Query::Any)?.0);
            }
            let mut open = vec![0u32; n];
            for (h, &src) in occ.iter().zip(&ao.source) {
                open[src as usize] += (h.prim_id == NO_HIT) as u32;
            }
            for (a, o) in ambient.iter_mut().zip(&open) {
                *a = *o as f32 / args.ao_rays.max(1) as f32;
            }
        }
    }
    let light = &scene.light;
    let mut direct = vec![0.0f32; n];
    let mut normal = vec![Vec3::ZERO; n];
    for (k, &src) in hitbuf.source.iter().enumerate() {
        let i = src as usize;
        let nrm = crate::geom::unit_normal(hitbuf.normals[k]).unwrap_or(Vec3::ZERO);
        let nrm = if nrm.dot(hitbuf.incoming[k]) > 0.0 {
            -nrm
        } else {
            nrm
        };
        normal[i] = nrm;
        let to_light = light.position - hitbuf.points[k];
        let d2 = to_light.length_squared().max(1e-12);
        direct[i] = visible[i] * light.intensity * nrm.dot(to_light / d2.sqrt()).max(0.0) / d2;
    }
    // Exposure: the 90th percentile of lit pixels maps to 1 before tone mapping.
    let lit: Vec<f32> = direct.iter().copied().filter(|&x| x > 0.0).collect();
    let exposure = 1.0 / crate::report::png::quantile(&lit, 0.9).max(1e-30);
    let mut rgb = vec![[0.0f32; 3]; n];
    for i in 0..n {
        if pass.hits[i].prim_id == NO_HIT {
            rgb[i] = [0.02, 0.025, 0.035];
        } else {
            let v = ALBEDO * (direct[i] * exposure + AMBIENT * ambient[i]);
            rgb[i] = [v, v * 0.97, v * 0.92];
        }
    }

    if let Some(out) = &args.out {
        let z: Vec<f32> = pass
            .hits
            .iter()
            .map(|h| {
                if h.prim_id == NO_HIT {
                    f32::INFINITY
                } else {
                    h.t
                }
            })
            .collect();
        let mut channels = vec![
            Channel::f32("R", rgb.iter().map(|c| c[0]).collect()),
            Channel::f32("G", rgb.iter().map(|c| c[1]).collect()),
            Channel::f32("B", rgb.iter().map(|c| c[2]).collect()),
            Channel::f32("Z", z),
            Channel::f32("N.X", normal.iter().map(|v| v.x).collect()),
            Channel::f32("N.Y", normal.iter().map(|v| v.y).collect()),
            Channel::f32("N.Z", normal.iter().map(|v| v.z).collect()),
            Channel::u32("prim_id", pass.hits.iter().map(|h| h.prim_id).collect()),
            Channel::u32("nodes_visited", pass.nodes.clone()),
            Channel::u32("tris_tested", pass.tris.clone()),
            Channel::f32("cost", pass.cost.clone()),
        ];
        if want_ao {
            // NaN where the primary ray missed: no AO ray was traced there (0 would read as
            // fully occluded, and bias an image mean by the background).
            let ao: Vec<f32> = ambient
                .iter()
                .zip(&pass.hits)
                .map(|(&a, h)| if h.prim_id == NO_HIT { f32::NAN } else { a })
                .collect();
            channels.push(Channel::f32("ao", ao));
        }
        if let Some(d) = &cost_diff {
            channels.push(Channel::f32("cost_diff", d.clone()));
        }
        write_exr(out, width, height, channels)?;
        println!("wrote {}", out.display());
        written.push(out.display().to_string());
    }
    if let (Some(png), None) = (&args.png, &cost_diff) {
        let bytes: Vec<u8> = rgb.iter().flat_map(|c| c.map(tonemap_srgb8)).collect();
        write_rgb8(png, width, height, &bytes)?;
        let cost_png = sibling(png, "cost");
        write_heatmap(
            &cost_png,
            width,
            height,
            &pass.cost,
            Scale::sequential_for(&pass.cost),
            "COST",
        )?;
        println!("wrote {} and {}", png.display(), cost_png.display());
        written.push(png.display().to_string());
        written.push(cost_png.display().to_string());
    }
    drop(tree);
    check_validation(&gpu)?;
    if let Some(path) = &args.json {
        #[derive(serde::Serialize)]
        struct Report<'a> {
            scene: &'a str,
            triangles: usize,
            device: &'a crate::gpu::DeviceInfo,
            frame: usize,
            frames: usize,
            width: u32,
            height: u32,
            kernel: KernelChoice,
            layout: Width,
            #[serde(skip_serializing_if = "Option::is_none")]
            tree_file: Option<String>,
            /// The tree traced: its metric and split search, or the file it was read from.
            tree: crate::cli::common::TreeUsed,
            /// Its statistics (`exact_cost` null: render does not price it under the exact
            /// metric, `siroh build` does).
            binary_tree: &'a crate::bvh::TreeStats,
            ct: f64,
            ci: f64,
            primary: &'a [PassSummary],
            shadow_rays: usize,
            lit_pixels: usize,
            ao_rays: usize,
            written: &'a [String],
        }
        let text = serde_json::to_string_pretty(&Report {
            scene: &scene.name,
            triangles: scene.triangles.len(),
            device: gpu.info(),
            frame: args.frame,
            frames: args.frames,
            width,
            height,
            kernel: args.kernel,
            layout,
            tree_file: tree_file.as_ref().map(|t| t.path.display().to_string()),
            tree: crate::cli::common::TreeUsed::new(&built.cfg, tree_file.as_ref()),
            binary_tree: &tree_stats,
            ct: built.cfg.ct,
            ci: built.cfg.ci,
            primary: &passes,
            shadow_rays: shadow_rays.rays.len(),
            lit_pixels,
            ao_rays: ao_count,
            written: &written,
        })?;
        crate::cli::common::write_file(path, &(text + "\n"))?;
    }
    Ok(())
}
