//! `siroh rays SCENE --rays D --out PATH`: write one frame's rays of a generated distribution (the
//! rays `siroh validate` traces for that frame and size) to a ray file ([`crate::rays::file`]):
//! `.npy` for NumPy, anything else siroh's binary format. `--rays file:IN` converts a ray file.
//! Secondary distributions spawn from the primary hits of the `--heuristic` tree (CPU reference),
//! which every tree agrees on up to ties.

use std::path::PathBuf;

use serde::Serialize;

use super::common::{build_tree, check_frame, parse_size, TreeOpts};
use super::CliResult;
use crate::bvh::Heuristic;
use crate::frame::{self, FrameSpec};
use crate::layout::GpuHit;
use crate::rays::file::{read_rays, write_rays, InvalidRays, RayFileFormat};
use crate::rays::{RayKind, RaySelection};
use crate::trace::trace_closest_all;

/// Arguments of `siroh rays`.
#[derive(clap::Args, Debug)]
pub struct RaysArgs {
    /// A mesh file (.obj, .gltf, .glb, .ply), a manifest, or a built-in scene.
    pub scene: String,
    /// The distribution written: primary, shadow, ao, diffuse, interior or exterior (or file:PATH
    /// to convert a ray file).
    #[arg(long)]
    pub rays: String,
    /// The ray file written: `.npy` (float32 N×8) or anything else for siroh's binary format.
    #[arg(long)]
    pub out: PathBuf,
    /// Image size of the frame (interior and exterior sets have one ray per pixel).
    #[arg(long, allow_hyphen_values = true, default_value = "512x512")]
    pub size: String,
    /// Frame of the flight.
    #[arg(long, default_value_t = 0)]
    pub frame: usize,
    /// Frames the flight is divided into.
    #[arg(long, default_value_t = 16)]
    pub frames: usize,
    /// The tree whose primary hits the secondary distributions spawn from.
    #[arg(long, default_value = "sah")]
    pub heuristic: Heuristic,
    /// AO rays per primary hit (with --rays ao) (1..=64).
    #[arg(long, default_value_t = frame::DEFAULT_AO_RAYS, value_parser = crate::cli::common::parse_ao_rays)]
    pub ao_rays: u32,
    /// Base seed of the generated sets (interior, exterior, diffuse, AO), as `siroh bench --seed`.
    #[arg(long, default_value_t = frame::DEFAULT_SEED)]
    pub seed: u32,
    #[command(flatten)]
    pub tree: TreeOpts,
    /// Write a summary as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// What `siroh rays --json` writes.
#[derive(Debug, Serialize)]
pub struct RaysReport {
    /// Scene name.
    pub scene: String,
    /// The distribution ("file" for a conversion).
    pub rays: RayKind,
    /// The file written.
    pub out: String,
    /// "binary" or "npy".
    pub format: &'static str,
    /// Rays written.
    pub ray_count: usize,
    /// Rays the kernels reject.
    pub invalid: InvalidRays,
    /// The frame, frames, image size and base seed the rays were made with (null for a
    /// conversion), and the tree the secondaries spawn from (null for the others).
    pub frame: Option<usize>,
    pub frames: Option<usize>,
    pub size: Option<String>,
    pub seed: Option<u32>,
    pub spawned_from: Option<Heuristic>,
    /// That tree's split search and optimizer ("sweep" / "binned N"; null for the others).
    pub spawned_split: Option<String>,
    pub spawned_optimize: Option<crate::bvh::Effort>,
    /// AO rays per primary hit (`ao` only).
    pub ao_rays: Option<u32>,
}

/// Run `siroh rays`.
pub fn run(args: &RaysArgs) -> CliResult {
    crate::cli::common::check_outputs(
        &[
            ("--out", Some(args.out.as_path())),
            ("--json", args.json.as_deref()),
        ],
        &[],
    )?;
    let selection = RaySelection::parse(&args.rays)?;
    let [kind] = selection.kinds[..] else {
        return Err(format!(
            "--rays {:?}: name exactly one distribution (or one file:PATH)",
            args.rays
        )
        .into());
    };
    let (width, height) = parse_size(&args.size)?;
    if kind == RayKind::Ao {
        crate::cli::common::check_ao_frame(width, height, args.ao_rays)?;
    }
    check_frame(args.frame, args.frames)?;
    // The tree options are checked even where no tree is built (primary, interior, exterior
    // rays): a bad value is an error, not ignored.
    let cfg = args.tree.config(args.heuristic)?;
    let scene = args.tree.load(&args.scene)?;
    let rays = match &selection.file {
        Some(path) => read_rays(path)?.rays,
        None => {
            let spec = FrameSpec {
                frame: args.frame,
                frames: args.frames,
                width,
                height,
            };
            let primary = frame::primary(&scene, &spec);
            let primary_hits: Vec<GpuHit> = if kind.secondary() {
                let built = build_tree(&scene, &cfg)?;
                trace_closest_all(&built.flat, &primary)
                    .iter()
                    .map(|r| r.hit)
                    .collect()
            } else {
                Vec::new()
            };
            frame::generate_seeded(
                args.seed,
                kind,
                &scene,
                &scene.bounds(),
                &spec,
                &primary,
                &primary_hits,
                args.ao_rays,
            )
            .rays
        }
    };
    let format = write_rays(&args.out, &rays)?;
    let invalid = InvalidRays::of(&rays);
    let format = match format {
        RayFileFormat::Binary => "binary",
        RayFileFormat::Npy => "npy",
    };
    let what = match &selection.file {
        Some(path) => format!("rays of {}", path.display()),
        None => format!(
            "{kind} rays (frame {}/{} at {width}x{height})",
            args.frame, args.frames
        ),
    };
    println!(
        "rays {}: {} {what} written to {} ({format}); {}",
        scene.name,
        rays.len(),
        args.out.display(),
        invalid.describe()
    );
    if rays.is_empty() {
        eprintln!(
            "warning: {}: 0 rays written (nothing to spawn them from in this frame); validate and bench trace 1 to 2^32 − 2 rays from a file",
            args.out.display()
        );
    }
    let made = selection.file.is_none();
    if let Some(path) = &args.json {
        let report = RaysReport {
            scene: scene.name.clone(),
            rays: kind,
            out: args.out.display().to_string(),
            format,
            ray_count: rays.len(),
            invalid,
            frame: made.then_some(args.frame),
            frames: made.then_some(args.frames),
            size: made.then(|| format!("{width}x{height}")),
            seed: made.then_some(args.seed),
            spawned_from: (made && kind.secondary()).then_some(args.heuristic),
            spawned_split: (made && kind.secondary())
                .then(|| crate::accuracy::speed_error::split_label(cfg.split)),
            spawned_optimize: (made && kind.secondary() && cfg.optimize)
                .then_some(cfg.optimize_effort),
            ao_rays: (made && kind == RayKind::Ao).then_some(args.ao_rays),
        };
        let text = serde_json::to_string_pretty(&report)?;
        crate::cli::common::write_file(path, &(text + "\n"))?;
    }
    Ok(())
}
