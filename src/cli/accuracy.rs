//! `siroh accuracy [SCENE ...]`: speed against error for every variant that trades one for the
//! other (triangle test, slab padding, metric, split search), and the cost model's predictions
//! against the measured cost per ray for every distribution. Writes Markdown, JSON and SVG scatter
//! plots (speed on x, error on y, the Pareto front marked) into `--out`.

use std::fmt::Write as _;
use std::path::PathBuf;

use serde::Serialize;

use super::common::{check_validation, write_file as write, GpuOpts, TreeOpts};
use super::CliResult;
use crate::accuracy::approx::{approx_report, ApproxConfig, ApproxReport};
use crate::accuracy::predict::{self, PredictConfig, ScenePredict};
use crate::accuracy::speed_error::{
    graze_studies, intersection_studies, split_label, tree_studies, SpeedError, TreeStudyConfig,
};
use crate::accuracy::visits::{measure_tree, VisitConfig, VisitReport};
use crate::bench::{self, BenchConfig, BenchRow, Quiet};
use crate::bvh::Heuristic;
use crate::bvh::{build_triangles, BuildConfig};
use crate::rays::RayKind;
use crate::report::plot::{scatter, Point};

/// Arguments of `siroh accuracy`.
#[derive(clap::Args, Debug)]
pub struct AccuracyArgs {
    /// Scenes for the tree and cost-model studies (default: room, and sibenik when its mesh is found).
    pub scenes: Vec<String>,
    /// Output directory (accuracy.md, accuracy.json, *.svg).
    #[arg(long, default_value = "out/accuracy")]
    pub out: PathBuf,
    /// Also write the JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Rays from inside each closed mesh for the leak and padding studies.
    #[arg(long, default_value_t = 1 << 20)]
    pub leak_rays: usize,
    /// Rays per placement of the grazed flat boxes (slab-padding stress case).
    #[arg(long, default_value_t = 1 << 16)]
    pub graze_rays: usize,
    /// Of the rays from inside each closed mesh, rays also checked against the f64 brute force.
    #[arg(long, default_value_t = 4096)]
    pub brute: usize,
    /// Interior rays for the metric and split-search studies.
    #[arg(long, default_value_t = 1 << 18)]
    pub interior_rays: usize,
    /// Builds per tree (build time median), except exact-metric trees.
    #[arg(long, default_value_t = 3)]
    pub builds: usize,
    /// Builds per exact-metric tree (one binned exact build of Conference takes ~1.5 min).
    #[arg(long, default_value_t = 1)]
    pub exact_builds: usize,
    /// The metric study (SAH, SIROH, exact trees) uses the sweep on scenes of at most this many
    /// triangles and binned with 32 bins on larger ones, for all three metrics alike.
    #[arg(long, default_value_t = 20_000)]
    pub sweep_limit: usize,
    /// Rays per distribution for the measured visit frequencies (rays that ignore hits).
    #[arg(long, default_value_t = 200_000)]
    pub visit_rays: usize,
    /// Frames of each flight for the cost-model study (256×256 each).
    #[arg(long, default_value_t = 4)]
    pub frames: usize,
    /// Scenes of the "which metric predicts time" section (comma-separated; default: the
    /// built-in room, cornell and the forest tiled to 20k triangles; add real scenes, e.g. sibenik).
    #[arg(long, default_value = "room,cornell,forest:20k")]
    pub predict_scenes: String,
    /// Run only the "which metric predicts time" section.
    #[arg(long)]
    pub predict_only: bool,
    /// Distributions timed in that section (of primary, shadow, diffuse, interior).
    #[arg(long, default_value = "primary,shadow,diffuse,interior")]
    pub predict_rays: String,
    /// Frames of each flight timed in that section.
    #[arg(long, default_value_t = 8)]
    pub predict_frames: usize,
    /// Image size of those frames.
    #[arg(long, allow_hyphen_values = true, default_value = "128x128")]
    pub predict_size: String,
    /// Timed rounds over the frames (after a warm-up).
    #[arg(long, default_value_t = 5)]
    pub predict_rounds: usize,
    /// Exact-metric trees only on scenes of at most this many triangles.
    #[arg(long, default_value_t = 5_000)]
    pub predict_exact_limit: usize,
    /// Optimized trees only on scenes of at most this many triangles.
    #[arg(long, default_value_t = 50_000)]
    pub predict_optimize_limit: usize,
    /// Bootstrap resamples of each correlation's interval.
    #[arg(long, default_value_t = 2000)]
    pub predict_resamples: usize,
    /// The binary kernel that times every tree in that section (any `siroh bench --kernel`
    /// takes: watertight, the default, … quantized-persistent).
    #[arg(long, default_value = "watertight")]
    pub predict_kernel: crate::gpu::trace::KernelChoice,
    /// α of the SAH–EPO blend (1 − α)·SAH/SAH₀ + α·EPO/EPO₀.
    #[arg(long, default_value_t = 0.5)]
    pub epo_alpha: f64,
    #[command(flatten)]
    pub tree: TreeOpts,
    #[command(flatten)]
    pub gpu: GpuOpts,
}

struct PredictLog;
impl crate::accuracy::predict::Log for PredictLog {
    fn line(&self, msg: &str) {
        eprintln!("{msg}");
    }
}

/// The "which metric predicts time" section: its settings checked and its scenes loaded first.
fn predict_setup(
    args: &AccuracyArgs,
) -> Result<(PredictConfig, Vec<crate::scene::Scene>), super::common::BoxError> {
    let (width, height) = super::common::parse_size(&args.predict_size)?;
    let cfg = PredictConfig {
        rays: RayKind::parse_list(&args.predict_rays)?,
        frames: args.predict_frames,
        width,
        height,
        rounds: args.predict_rounds,
        exact_limit: args.predict_exact_limit,
        optimize_limit: args.predict_optimize_limit,
        epo_alpha: args.epo_alpha,
        resamples: args.predict_resamples,
        base: args.tree.config(Heuristic::Sah)?,
        kernel: args.predict_kernel,
        ..PredictConfig::default()
    };
    cfg.check()?;
    let names: Vec<String> = args
        .predict_scenes
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(String::from)
        .collect();
    if names.is_empty() {
        return Err("--predict-scenes names no scene".into());
    }
    let scenes = names
        .iter()
        .map(|n| args.tree.load(n))
        .collect::<Result<Vec<_>, _>>()?;
    Ok((cfg, scenes))
}

/// Run the section; writes predict.md, predict.json and predict_SCENE.svg into `--out`.
fn predict_section(
    args: &AccuracyArgs,
    gpu: &crate::gpu::Gpu,
    device: &str,
    cfg: &PredictConfig,
    scenes: &[crate::scene::Scene],
) -> Result<(String, Vec<ScenePredict>), super::common::BoxError> {
    let mut results = Vec::new();
    for s in scenes {
        results.push(predict::run_scene(gpu, s, cfg, &PredictLog)?);
    }
    let mut md = String::from("\n## Which metric predicts time\n\n");
    md.push_str(&predict::markdown(&results, cfg));
    let mut plots = Vec::new();
    for r in &results {
        let name = format!(
            "predict_{}.svg",
            r.scene
                .chars()
                .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
                .collect::<String>()
        );
        write(
            &args.out.join(&name),
            &predict::scatter_svg(r, cfg.epo_alpha),
        )?;
        plots.push(format!("[{name}]({name})"));
    }
    let _ = writeln!(
        md,
        "\nScatter plots (SAH, SAH–EPO and ray-set cost against time, every distribution): {}",
        plots.join(", ")
    );
    write(
        &args.out.join("predict.md"),
        &format!("# Which metric predicts time\n\nDevice: {device}.\n{md}"),
    )?;
    let json = serde_json::to_string_pretty(&serde_json::json!({
        "device": device,
        "config": cfg,
        "scenes": &results,
    }))? + "\n";
    write(&args.out.join("predict.json"), &json)?;
    Ok((md, results))
}

#[derive(Serialize)]
struct CostModelRow {
    scene: String,
    heuristic: Heuristic,
    rays: RayKind,
    measured_cost: f64,
    sah_cost: f64,
    siroh_cost: f64,
    exact_cost: f64,
    mrays_per_s: f64,
}

#[derive(Serialize)]
struct Report<'a> {
    device: &'a str,
    /// The command line, as run.
    command: String,
    /// The settings the Markdown's "Settings" line names.
    settings: serde_json::Value,
    speed_error: &'a [SpeedError],
    cost_model: &'a [CostModelRow],
    visits: &'a VisitReport,
    approximation: &'a ApproxReport,
    predictors: &'a [ScenePredict],
}

fn extra(p: &SpeedError, k: &str) -> f64 {
    p.extra
        .iter()
        .find(|(n, _)| n == k)
        .map(|(_, v)| *v)
        .unwrap_or(f64::NAN)
}

fn points(
    v: &[&SpeedError],
    x: impl Fn(&SpeedError) -> f64,
    y: impl Fn(&SpeedError) -> f64,
) -> Vec<Point> {
    v.iter()
        .map(|p| Point {
            label: format!("{} ({})", p.variant, p.on),
            x: x(p),
            y: y(p),
        })
        .collect()
}

/// For each scene and distribution: does the metric that predicts the lower cost give the tree
/// with the lower measured cost, and the faster one?
fn cost_model_markdown(rows: &[CostModelRow]) -> String {
    // A figure that does not exist (no rays traced) is "–", as in every other table.
    let num = |x: f64| crate::text::fixed_or_dash(x, 2);
    let mut s = String::new();
    let _ = writeln!(s, "| scene | rays | tree | measured cost/ray | pred. SAH | pred. SIROH | pred. exact | Mrays/s |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} |",
            crate::text::md_cell(&r.scene),
            r.rays,
            r.heuristic,
            num(r.measured_cost),
            num(r.sah_cost),
            num(r.siroh_cost),
            num(r.exact_cost),
            num(r.mrays_per_s)
        );
    }
    let _ = writeln!(s, "\nAgreement of each metric's ranking of the two trees with the measured ranking (per scene and distribution):\n");
    let _ = writeln!(s, "| scene | rays | lower measured cost | faster | SAH predicts | SIROH predicts | exact predicts |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|");
    let mut keys: Vec<(String, RayKind)> = rows.iter().map(|r| (r.scene.clone(), r.rays)).collect();
    keys.dedup();
    for (scene, kind) in keys {
        let pair: Vec<&CostModelRow> = rows
            .iter()
            .filter(|r| r.scene == scene && r.rays == kind)
            .collect();
        if pair.len() != 2 {
            continue;
        }
        // A distribution that traced no rays has no measured ranking to agree with.
        if !pair
            .iter()
            .all(|r| r.measured_cost.is_finite() && r.mrays_per_s.is_finite())
        {
            let _ = writeln!(
                s,
                "| {} | {kind} | – (no rays) | – | – | – | – |",
                crate::text::md_cell(&scene)
            );
            continue;
        }
        let lower = |f: &dyn Fn(&CostModelRow) -> f64| {
            if f(pair[0]) <= f(pair[1]) {
                pair[0].heuristic
            } else {
                pair[1].heuristic
            }
        };
        let measured = lower(&|r| r.measured_cost);
        let faster = if pair[0].mrays_per_s >= pair[1].mrays_per_s {
            pair[0].heuristic
        } else {
            pair[1].heuristic
        };
        let mark = |h: Heuristic| {
            if h == measured {
                format!("{h} ✓")
            } else {
                format!("{h} ✗")
            }
        };
        let _ = writeln!(
            s,
            "| {} | {kind} | {measured} | {faster} | {} | {} | {} |",
            crate::text::md_cell(&scene),
            mark(lower(&|r| r.sah_cost)),
            mark(lower(&|r| r.siroh_cost)),
            mark(lower(&|r| r.exact_cost))
        );
    }
    s
}

fn speed_error_markdown(v: &[SpeedError]) -> String {
    let mut s = String::new();
    let mut study = String::new();
    for p in v {
        if p.study != study {
            study = p.study.clone();
            let _ = writeln!(s, "\n### {study}\n\n| variant | on | split | Mrays/s median (min–max) | {} | more |\n|---|---|---|---|---|---|", p.error_name);
        }
        let more: Vec<String> = p
            .extra
            .iter()
            .map(|(k, x)| {
                format!(
                    "{k} {}",
                    if x.fract() == 0.0 {
                        format!("{x:.0}")
                    } else {
                        format!("{x:.4}")
                    }
                )
            })
            .collect();
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.3} ({:.3}–{:.3}) | {:.4} | {} |",
            crate::text::md_cell(&p.variant),
            crate::text::md_cell(&p.on),
            p.split.as_deref().unwrap_or("—"),
            p.mrays_per_s,
            p.mrays_range.0,
            p.mrays_range.1,
            p.error,
            more.join(", ")
        );
    }
    s
}

/// Run `siroh accuracy`.
pub fn run(args: &AccuracyArgs) -> CliResult {
    crate::cli::common::check_outputs(
        &[("--json", args.json.as_deref())],
        &[("--out", Some(args.out.as_path()))],
    )?;
    if args.leak_rays == 0
        || args.interior_rays == 0
        || args.builds == 0
        || args.exact_builds == 0
        || args.graze_rays == 0
        || args.frames == 0
    {
        return Err(
            "--leak-rays, --graze-rays, --interior-rays, --builds, --exact-builds and --frames must be at least 1"
                .into(),
        );
    }
    let (pcfg, pscenes) = predict_setup(args)?;
    let scenes = if args.predict_only {
        Vec::new()
    } else {
        args.tree
            .load_named_or(&args.scenes, |n| n == "room" || n == "sibenik")?
    };
    let gpu = args.gpu.open()?;
    let device = format!(
        "{} ({}), driver {}",
        gpu.info().name,
        gpu.info().device_type,
        gpu.info().driver
    );
    println!("accuracy on {device}");
    if args.predict_only {
        let (md, results) = predict_section(args, &gpu, &device, &pcfg, &pscenes)?;
        println!("{md}");
        if let Some(p) = &args.json {
            let json = serde_json::to_string_pretty(&serde_json::json!({
                "device": device,
                "config": pcfg,
                "scenes": results,
            }))? + "\n";
            write(p, &json)?;
        }
        check_validation(&gpu)?;
        return Ok(());
    }

    let tcfg = TreeStudyConfig {
        interior_rays: args.interior_rays,
        builds: args.builds,
        exact_builds: args.exact_builds,
        sweep_limit: args.sweep_limit,
    };
    let mut se = intersection_studies(&gpu, args.leak_rays, args.brute)?;
    se.extend(graze_studies(&gpu, args.graze_rays)?);
    for s in &scenes {
        se.extend(tree_studies(&gpu, &s.name, &s.triangles, &tcfg)?);
    }

    let cfg = BenchConfig {
        heuristics: vec![Heuristic::Sah, Heuristic::Siroh],
        rays: RayKind::ALL.to_vec(),
        frames: args.frames,
        repeats: 1,
        build_repeats: 1,
        width: 256,
        height: 256,
        ao_rays: crate::frame::DEFAULT_AO_RAYS,
        // One timed round: the cost model needs the counts and a speed, not a resolved Δ.
        kernel: crate::gpu::trace::KernelChoice::default(),
        seed: crate::frame::DEFAULT_SEED,
        target_ci_pct: f64::INFINITY,
        budget_s: 0.0,
        max_rounds: 1,
        ray_file: None,
        tree_file: None,
        tree_width: Default::default(),
        threads: rayon::current_num_threads(),
    };
    let base = args.tree.config(Heuristic::Sah)?;
    let mut cost = Vec::new();
    for s in &scenes {
        let r = bench::run_scene(&gpu, s, &base, &cfg, None, None, &Quiet)?;
        cost.extend(r.rows.iter().map(|x: &BenchRow| CostModelRow {
            scene: r.scene.clone(),
            heuristic: x.tree.heuristic,
            rays: x.rays,
            measured_cost: x.measured_cost,
            sah_cost: x.tree.sah_cost,
            siroh_cost: x.tree.siroh_cost,
            exact_cost: x.tree.exact_cost,
            mrays_per_s: x.mrays_per_s,
        }));
    }

    // Metric accuracy: measured visit frequencies (rays that ignore hits) against each metric, on
    // the SAH and SIROH trees; and the metrics on random boxes.
    let vcfg = VisitConfig {
        rays: args.visit_rays,
        ..VisitConfig::default()
    };
    let mut trees = Vec::new();
    for s in &scenes {
        for h in [Heuristic::Sah, Heuristic::Siroh] {
            let bvh = build_triangles(
                &s.triangles,
                &BuildConfig {
                    heuristic: h,
                    ..base
                },
            )?;
            trees.push(measure_tree(&s.name, &bvh, &vcfg));
        }
    }
    let visits = VisitReport::new(vcfg, trees);
    let approximation = approx_report(&ApproxConfig::default());

    let study = |name: &str| se.iter().filter(|p| p.study == name).collect::<Vec<_>>();
    let tri = study("triangle test");
    let pad = study("slab padding");
    let graze = study("slab padding, grazed flat boxes");
    let metric = study("metric");
    let split = study("split search");
    let charts = [
        (
            "triangle_test.svg",
            scatter(
                "Triangle test: speed against leaks",
                "Mrays/s",
                "leaks per million rays",
                &points(&tri, |p| p.mrays_per_s, |p| p.error),
                false,
                true,
                true,
            ),
        ),
        (
            "slab_padding.svg",
            scatter(
                "Slab padding: speed against false misses",
                "Mrays/s",
                "false misses per million rays",
                &points(&pad, |p| p.mrays_per_s, |p| p.error),
                false,
                true,
                true,
            ),
        ),
        (
            "slab_padding_graze.svg",
            scatter(
                "Slab padding on grazed flat boxes: speed against false misses",
                "Mrays/s",
                "false misses by box culling",
                &points(&graze, |p| p.mrays_per_s, |p| p.error),
                false,
                true,
                true,
            ),
        ),
        (
            "metric_speed.svg",
            scatter(
                "Metric: interior-ray speed against prediction error",
                "Mrays/s (interior)",
                "relative error of predicted cost",
                &points(&metric, |p| p.mrays_per_s, |p| p.error),
                false,
                false,
                true,
            ),
        ),
        (
            "metric_build.svg",
            scatter(
                "Metric: build speed against prediction error",
                "builds per second",
                "relative error of predicted cost",
                &points(&metric, |p| 1e3 / extra(p, "build_ms"), |p| p.error),
                true,
                false,
                true,
            ),
        ),
        (
            "split_build.svg",
            scatter(
                "Split search: build speed against tree cost",
                "builds per second",
                "SAH cost",
                &points(&split, |p| 1e3 / extra(p, "build_ms"), |p| p.error),
                true,
                false,
                true,
            ),
        ),
        (
            "split_speed.svg",
            scatter(
                "Split search: interior-ray speed against tree cost",
                "Mrays/s (interior)",
                "SAH cost",
                &points(&split, |p| p.mrays_per_s, |p| p.error),
                false,
                false,
                true,
            ),
        ),
        (
            "cost_model.svg",
            scatter(
                "Predicted (SIROH) against measured cost per ray",
                "predicted SIROH cost",
                "measured cost per ray",
                &cost
                    .iter()
                    .map(|r| Point {
                        label: format!("{} {} {}", r.scene, r.heuristic, r.rays),
                        x: r.siroh_cost,
                        y: r.measured_cost,
                    })
                    .collect::<Vec<_>>(),
                false,
                false,
                false,
            ),
        ),
    ];
    let mut md = format!(
        "# Accuracy report\n\nDevice: {device}. Command: `{}` (scenes: {}).\n\n\
         Settings: {} rays from inside each closed mesh ({} of them against the f64 brute force); \
         {} rays per placement of the grazed flat boxes; \
         {} interior rays per tree; {} builds per tree ({} per exact-metric tree); metric study split: \
         sweep up to {} triangles, binned {} above (all three metrics alike, named in each row); \
         split-search study: SAH; cost-model and visit-frequency trees: {}; {} rays per visit \
         distribution; {} frames of 256×256 per cost-model flight.\n\n## Speed against error\n",
        super::report::command_line(),
        if args.scenes.is_empty() {
            // The defaults: catalogue scenes, so each name is what the command line takes.
            scenes.iter().map(|s| s.name.clone()).collect::<Vec<_>>()
        } else {
            args.scenes.clone()
        }
        .join(" "),
        args.leak_rays,
        args.brute,
        args.graze_rays,
        args.interior_rays,
        args.builds,
        args.exact_builds,
        args.sweep_limit,
        crate::bvh::DEFAULT_BINS,
        split_label(base.split),
        args.visit_rays,
        args.frames,
    );
    md.push_str(&speed_error_markdown(&se));
    md.push_str("\n## Metric accuracy: measured visit frequencies against predictions\n\n");
    md.push_str(&visits.markdown());
    md.push_str("\n## Metrics on random boxes\n\n");
    md.push_str(&approximation.markdown());
    md.push_str("\n## Cost model: predicted against measured cost per ray\n\n");
    md.push_str("Measured costs count the work of real (closest- or any-hit) traversal, which stops at hits; \
        the metrics price rays that miss everything. For the rays a metric assumes (SAH: from outside \
        the scene; SIROH and exact: from inside it) that makes its prediction an upper bound; for \
        other rays it need not be one (SIROH's and the exact metric's predictions for primary rays \
        from a camera can lie below the measured cost). The table shows the error.\n\n");
    md.push_str(&cost_model_markdown(&cost));
    md.push_str("\nPlots: ");
    md.push_str(
        &charts
            .iter()
            .map(|(n, _)| format!("[{n}]({n})"))
            .collect::<Vec<_>>()
            .join(", "),
    );
    md.push('\n');
    let (pmd, predictors) = predict_section(args, &gpu, &device, &pcfg, &pscenes)?;
    md.push_str(&pmd);
    println!("{md}");
    for (name, svg) in &charts {
        write(&args.out.join(name), svg)?;
    }
    write(&args.out.join("accuracy.md"), &md)?;
    let json = serde_json::to_string_pretty(&Report {
        device: &device,
        command: super::report::command_line(),
        settings: serde_json::json!({
            "leak_rays": args.leak_rays,
            "brute_rays": args.brute,
            "graze_rays": args.graze_rays,
            "interior_rays": args.interior_rays,
            "builds": args.builds,
            "exact_builds": args.exact_builds,
            "sweep_limit": args.sweep_limit,
            "bins": crate::bvh::DEFAULT_BINS,
            "split": split_label(base.split),
            "visit_rays": args.visit_rays,
            "frames": args.frames,
        }),
        speed_error: &se,
        cost_model: &cost,
        visits: &visits,
        approximation: &approximation,
        predictors: &predictors,
    })? + "\n";
    write(&args.out.join("accuracy.json"), &json)?;
    if let Some(p) = &args.json {
        write(p, &json)?;
    }
    check_validation(&gpu)?;
    Ok(())
}
