//! `siroh compare [SCENE ...]`: our builders, traversal and Vulkan kernel side by side with the
//! `obvhs` and `bvh` crates and Embree 3 (issue 7). Only in builds with the `peers` feature; without
//! it the subcommand says so in one line.

#[cfg(feature = "peers")]
pub use with_peers::*;
#[cfg(not(feature = "peers"))]
pub use without_peers::*;

#[cfg(not(feature = "peers"))]
mod without_peers {
    use crate::cli::CliResult;

    /// Arguments of `siroh compare` (ignored: this build has no peers).
    #[derive(clap::Args, Debug)]
    pub struct CompareArgs {
        /// Everything after `compare`.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
        pub rest: Vec<String>,
    }

    /// Fails with one line.
    pub fn run(_: &CompareArgs) -> CliResult {
        Err("siroh compare: built without the peers feature (rebuild with `cargo build --release --features peers`; needs libembree-dev)".into())
    }
}

#[cfg(feature = "peers")]
mod with_peers {
    use std::fmt::Write as _;
    use std::path::PathBuf;

    use serde::Serialize;

    use crate::cli::common::{check_validation, parse_size, write_file, GpuOpts};
    use crate::cli::CliResult;
    use crate::peers::compare::{self, load_average, CompareConfig, Log, SceneCompare};
    use crate::rays::RayKind;
    use crate::scene::{self, LoadOptions};

    /// Arguments of `siroh compare`.
    #[derive(clap::Args, Debug)]
    pub struct CompareArgs {
        /// Scenes (default: sponza sibenik conference forest).
        pub scenes: Vec<String>,
        /// Closest-hit ray distributions.
        #[arg(long, default_value = "primary,diffuse,interior")]
        pub rays: String,
        /// Frames of each flight whose rays are traced (evenly spaced).
        #[arg(long, default_value_t = 4)]
        pub frames: usize,
        /// Image size of the primary rays (interior rays: one per pixel).
        #[arg(long, allow_hyphen_values = true, default_value = "512x512")]
        pub size: String,
        /// Timed rounds of the traversal runs, variants interleaved.
        #[arg(long, default_value_t = 5)]
        pub repeat: usize,
        /// Rounds of the build runs, builders interleaved.
        #[arg(long, default_value_t = 5)]
        pub build_repeat: usize,
        /// Skip our Vulkan kernel (CPU comparisons only).
        #[arg(long)]
        pub no_gpu: bool,
        /// Our binary Vulkan kernel timed: watertight (if-if loop, default), watertight-fp64
        /// (needs shaderFloat64), moller-trumbore, while-while, speculative, persistent,
        /// quantized, quantized-while-while or quantized-persistent (as `siroh bench --kernel`).
        #[arg(long, default_value = "watertight")]
        pub kernel: crate::gpu::trace::KernelChoice,
        /// Also count the wide layouts of our sweep SAH and SIROH trees (4, 8, 8c: a list) by
        /// their CPU references: rows `ours sweep SAH 8c-wide` etc. in the counts table (nodes per
        /// ray count wide nodes); with a Vulkan device also time them by the wide kernels (speed
        /// rows `ours Vulkan sweep SAH 8c-wide` etc.).
        #[arg(long, value_delimiter = ',', value_name = "W")]
        pub width: Vec<String>,
        /// Directory holding the real scenes' meshes (default: $SIROH_SCENE_DIR).
        #[arg(long)]
        pub scene_dir: Option<PathBuf>,
        #[command(flatten)]
        pub gpu: GpuOpts,
        /// Write the tables as Markdown.
        #[arg(long)]
        pub md: Option<PathBuf>,
        /// Write everything measured as JSON.
        #[arg(long)]
        pub json: Option<PathBuf>,
        /// No progress lines.
        #[arg(long)]
        pub quiet: bool,
    }

    struct Stderr(bool);
    impl Log for Stderr {
        fn line(&self, msg: &str) {
            if !self.0 {
                eprintln!("{msg}");
            }
        }
    }

    #[derive(Serialize)]
    struct Json<'a> {
        date_unix_s: u64,
        load_average: String,
        device: Option<String>,
        config: &'a CompareConfig,
        scenes: &'a [SceneCompare],
    }

    fn ratio(a: f64, b: f64) -> String {
        if b > 0.0 && a.is_finite() && b.is_finite() {
            format!("{:.2}", a / b)
        } else {
            "–".into()
        }
    }

    /// The tables and the target verdicts, as Markdown.
    pub fn markdown(results: &[SceneCompare], cfg: &CompareConfig, device: Option<&str>) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "Rays: {} frames of {}×{} per scene ({}); {} interleaved timing rounds, {} interleaved build rounds; all cores = {} threads. GPU: {}{}.\n",
            cfg.frames,
            cfg.width,
            cfg.height,
            cfg.rays.iter().map(|k| k.name()).collect::<Vec<_>>().join(", "),
            cfg.repeats,
            cfg.build_repeats,
            cfg.threads,
            device.unwrap_or("not run"),
            if device.is_some() {
                format!(", binary kernel {} (`--kernel`)", cfg.kernel)
            } else {
                String::new()
            }
        );
        for r in results {
            let e = &r.embree;
            let _ = writeln!(
                s,
                "{}: {} triangles, {:.0} s wall, load average (1/5/15 min) {} at start, {} at end; Embree {} (native packets: 4 {}, 8 {}, 16 {}; backface culling {}).",
                r.scene, r.triangles, r.wall_s, r.load_average[0], r.load_average[1], e.version,
                e.native_ray4, e.native_ray8, e.native_ray16, e.backface_culling
            );
        }
        s.push('\n');
        let _ = writeln!(
            s,
            "### Build time (wall clock, from per-triangle boxes; median, min–max over rounds)\n"
        );
        let _ = writeln!(
            s,
            "Ratio = ours binned SAH on as many threads / this builder: < 1 means ours is faster. Ours builds subtrees and large nodes in parallel (the same tree on any thread count); the optimizer runs on one thread.\n"
        );
        let _ = writeln!(
            s,
            "| Scene | tris | builder | top-down | threads | build ms (min–max) | ours/this |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|");
        for r in results {
            // Ours binned SAH on the row's threads (one thread for a row of another count).
            let ours = |threads: usize| {
                let t = |th: usize| {
                    r.builds
                        .iter()
                        .find(|b| {
                            b.family == "ours" && b.builder == "binned SAH" && b.threads == th
                        })
                        .map(|b| b.build_ms.median)
                };
                t(threads).or_else(|| t(1)).unwrap_or(f64::NAN)
            };
            for b in &r.builds {
                let _ = writeln!(
                    s,
                    "| {} | {} | {} {} | {} | {} | {:.1} ({:.1}–{:.1}) | {} |",
                    crate::text::md_cell(&r.scene),
                    r.triangles,
                    b.family,
                    b.builder,
                    if b.top_down { "yes" } else { "no (bottom-up)" },
                    b.threads,
                    b.build_ms.median,
                    b.build_ms.min,
                    b.build_ms.max,
                    ratio(ours(b.threads), b.build_ms.median)
                );
            }
        }
        let _ = writeln!(s, "\n### Tree quality under our metrics (C_T = C_I = 1; peers' trees converted to our layout, boxes copied, checked by our validate())\n");
        let _ = writeln!(s, "EPO: end-point overlap (Aila, Karras & Laine 2013); ray-set cost: nodes + tris per ray of a fixed sample of the scene's primary, shadow and diffuse rays (4 frames × 32×32), counted by our CPU traversal (README \"Commands\", `siroh build`).\n");
        let _ = writeln!(s, "| Scene | tree | nodes | leaves | max depth | max leaf | SAH cost | SIROH cost | exact cost | EPO | ray-set cost | validate |");
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|");
        for r in results {
            for t in &r.trees {
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {} | {} | {} |",
                    crate::text::md_cell(&r.scene),
                    t.tree,
                    t.nodes,
                    t.leaves,
                    t.max_depth,
                    t.max_leaf,
                    t.sah_cost,
                    t.siroh_cost,
                    t.exact_cost,
                    t.measures
                        .as_ref()
                        .map_or("–".into(), |m| format!("{:.3}", m.epo.epo)),
                    t.measures
                        .as_ref()
                        .map_or("–".into(), |m| format!("{:.2}", m.ray_set_cost)),
                    t.validate
                );
            }
        }
        let _ = writeln!(
            s,
            "\n### Measured cost per ray (our CPU traversal over each tree, same rays)\n"
        );
        let _ = writeln!(s, "Measured cost = nodes/ray + tris/ray. Ratio = ours (sweep SIROH for interior, sweep SAH otherwise) / this tree: < 1 means ours is cheaper. Hits: rays whose hit differs from the reference tree's (ties at equal t excluded).\n");
        let _ = writeln!(s, "| Scene | rays | ray count | tree | nodes/ray | tris/ray | measured cost | ours/this | overflowed | hits differing |");
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|");
        for r in results {
            for &k in &cfg.rays {
                let base_tree = if k == RayKind::Interior {
                    "ours sweep SIROH"
                } else {
                    "ours sweep SAH"
                };
                let base = r
                    .quality
                    .iter()
                    .find(|q| q.rays == k && q.tree == base_tree)
                    .map(|q| q.measured_cost)
                    .unwrap_or(f64::NAN);
                for q in r.quality.iter().filter(|q| q.rays == k) {
                    let _ = writeln!(
                        s,
                        "| {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {} | {} | {} |",
                        crate::text::md_cell(&r.scene),
                        k,
                        q.ray_count,
                        q.tree,
                        q.nodes_per_ray,
                        q.tris_per_ray,
                        q.measured_cost,
                        ratio(base, q.measured_cost),
                        q.overflowed,
                        q.vs_reference.mismatches
                    );
                }
            }
        }
        let _ = writeln!(
            s,
            "\n### Traversal speed, all cores (median, min–max over rounds)\n"
        );
        let _ = writeln!(s, "CPU variants timed by wall clock around the whole set; Vulkan by GPU timestamps around the dispatch. Ratio = this / Embree's faster call: > 1 means faster than Embree. Agreement: per ray against our CPU traversal of the reference tree (same prim, or equal t: Embree within {:.0e} relative or {:.0e}×diagonal).\n", compare::EMBREE_REL_TOL, compare::EMBREE_ABS_TOL_PER_DIAGONAL);
        let _ = writeln!(s, "Δ vs rtcIntersect1: this variant's speed difference against Embree's `rtcIntersect1`, paired round by round (the rounds interleave the variants), with its 95 % bootstrap interval (the bench's statistics, rounds as the resampled unit).\n");
        let _ = writeln!(s, "| Scene | rays | ray count | variant | ms (min–max) | Mrays/s | this/Embree | Δ vs rtcIntersect1 | agree | ties | mismatches |");
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|");
        for r in results {
            for &k in &cfg.rays {
                let embree = r
                    .speed
                    .iter()
                    .filter(|x| x.rays == k && x.variant.starts_with("Embree"))
                    .map(|x| x.mrays_per_s)
                    .fold(f64::NAN, f64::max);
                for x in r.speed.iter().filter(|x| x.rays == k) {
                    let a = &x.vs_reference;
                    let _ = writeln!(
                        s,
                        "| {} | {} | {} | {} | {:.1} ({:.1}–{:.1}) | {:.2} | {} | {} | {:.4}% | {} | {} |",
                        crate::text::md_cell(&r.scene),
                        k,
                        x.ray_count,
                        x.variant,
                        x.ms.median,
                        x.ms.min,
                        x.ms.max,
                        x.mrays_per_s,
                        ratio(x.mrays_per_s, embree),
                        x.vs_embree1.map_or("–".to_string(), |d| d.cell()),
                        100.0 * a.agree as f64 / a.rays.max(1) as f64,
                        a.ties,
                        a.mismatches
                    );
                }
            }
        }
        let _ = writeln!(s, "\n### Targets of issue 7, per scene\n");
        let _ = writeln!(s, "| Scene | binned SAH 1-thread build vs fastest top-down peer (1 thread) | SAH cost vs bvh crate | SIROH interior cost vs best peer tree | Vulkan primary / Embree | CPU primary / Embree |");
        let _ = writeln!(s, "|---|---|---|---|---|---|");
        for r in results {
            let b = |fam: &str, name: &str, th: usize| {
                r.builds
                    .iter()
                    .find(|b| b.family == fam && b.builder == name && b.threads == th)
                    .map(|b| b.build_ms.median)
            };
            let ours_ms = b("ours", "binned SAH", 1).unwrap_or(f64::NAN);
            let peers_td: Vec<(String, f64)> = r
                .builds
                .iter()
                .filter(|x| x.family != "ours" && x.top_down && x.threads == 1)
                .map(|x| (format!("{} {}", x.family, x.builder), x.build_ms.median))
                .collect();
            let fastest = peers_td
                .iter()
                .min_by(|a, c| a.1.total_cmp(&c.1))
                .cloned()
                .unwrap_or(("none".into(), f64::NAN));
            let verdict = |met: bool| if met { "met" } else { "not met" };
            let t1 = format!(
                "{}: {:.1} ms vs {:.1} ms ({}), ratio {}",
                verdict(ours_ms <= fastest.1),
                ours_ms,
                fastest.1,
                fastest.0,
                ratio(ours_ms, fastest.1)
            );
            let cost = |tree: &str| r.trees.iter().find(|t| t.tree == tree).map(|t| t.sah_cost);
            let t1b = match (cost("ours binned SAH"), cost("bvh binned SAH")) {
                (Some(a), Some(c)) => format!("{}: {:.2} vs {:.2}", verdict(a <= c), a, c),
                _ => "–".into(),
            };
            let interior = |pred: &dyn Fn(&str) -> bool| {
                r.quality
                    .iter()
                    .filter(|q| q.rays == RayKind::Interior && pred(&q.tree))
                    .map(|q| (q.tree.clone(), q.measured_cost))
                    .min_by(|a, c| a.1.total_cmp(&c.1))
            };
            let t2 = match (
                interior(&|t| t.starts_with("ours") && t.contains("SIROH")),
                interior(&|t| !t.starts_with("ours")),
            ) {
                (Some(o), Some(p)) => format!(
                    "{}: {:.2} ({}) vs {:.2} ({}), ratio {}",
                    verdict(o.1 < p.1),
                    o.1,
                    o.0,
                    p.1,
                    p.0,
                    ratio(o.1, p.1)
                ),
                _ => "–".into(),
            };
            let sp = |pred: &dyn Fn(&str) -> bool| {
                r.speed
                    .iter()
                    .filter(|x| x.rays == RayKind::Primary && pred(&x.variant))
                    .map(|x| x.mrays_per_s)
                    .fold(f64::NAN, f64::max)
            };
            let emb = sp(&|v| v.starts_with("Embree"));
            // Issue 7's target is about the binary kernel (the wide rows of `--width` aside).
            let gpu = sp(&|v| v.starts_with("ours Vulkan") && !v.ends_with("-wide"));
            let cpu = sp(&|v| v.starts_with("ours CPU"));
            let t3 = if gpu.is_nan() {
                "not run".into()
            } else {
                format!(
                    "{}: {:.2} vs {:.2} Mrays/s, ratio {} (target ≥ 0.5)",
                    verdict(gpu >= 0.5 * emb),
                    gpu,
                    emb,
                    ratio(gpu, emb)
                )
            };
            let t4 = format!(
                "{:.2} vs {:.2} Mrays/s, ratio {}",
                cpu,
                emb,
                ratio(cpu, emb)
            );
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} |",
                crate::text::md_cell(&r.scene),
                t1,
                t1b,
                t2,
                t3,
                t4
            );
        }
        let _ = writeln!(s, "\n### Targets of issue 15 (build speed), per scene\n");
        let _ = writeln!(s, "Paired over the interleaved build rounds: geometric mean of the per-round time ratio with its 95 % bootstrap interval (the bench's statistics, rounds as the resampled unit).\n");
        let _ = writeln!(s, "| Scene | binned SAH 1 thread / Embree 1 thread (target ≤ 1.0) | … / Embree's builder API, 1 thread (the same kind of tree) | binned SAH speed-up, all threads vs 1 (target ≥ 1.7 on 2) | binned SIROH / binned SAH, 1 thread (target ≤ 1.10) |");
        let _ = writeln!(s, "|---|---|---|---|---|");
        for r in results {
            let samples = |fam: &str, name: &str, th: usize| {
                r.builds
                    .iter()
                    .find(|b| b.family == fam && b.builder == name && b.threads == th)
                    .map(|b| b.samples_ms.as_slice())
            };
            let all = r.builds.iter().map(|b| b.threads).max().unwrap_or(1);
            let cell = |num: Option<&[f64]>, den: Option<&[f64]>, target: f64, below: bool| {
                let (Some(a), Some(b)) = (num, den) else {
                    return "–".to_string();
                };
                let lr: Vec<f64> = a.iter().zip(b).map(|(x, y)| (x / y).ln()).collect();
                match crate::stats::paired_delta(&[lr], 4000, 15) {
                    Some(d) => {
                        let (m, lo, hi) = (d.log_ratio.exp(), d.log_lo.exp(), d.log_hi.exp());
                        let met = if below { hi <= target } else { lo >= target };
                        let unresolved = if below { lo <= target } else { hi >= target };
                        let verdict = if met {
                            "met"
                        } else if unresolved {
                            "not resolved"
                        } else {
                            "not met"
                        };
                        format!("{verdict}: {m:.3} [{lo:.3}, {hi:.3}]")
                    }
                    None => "–".to_string(),
                }
            };
            let ours1 = samples("ours", "binned SAH", 1);
            let t1 = cell(
                ours1,
                samples("embree", "BVH (medium quality)", 1),
                1.0,
                true,
            );
            let t1api = cell(
                ours1,
                samples("embree", "builder binned SAH (binary, our costs)", 1),
                1.0,
                true,
            );
            // Speed-up = one-thread time / all-threads time.
            let t2 = if all > 1 {
                format!(
                    "{} threads, {}",
                    all,
                    cell(ours1, samples("ours", "binned SAH", all), 1.7, false)
                )
            } else {
                "one thread only".to_string()
            };
            let t3 = cell(samples("ours", "binned SIROH", 1), ours1, 1.10, true);
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} |",
                crate::text::md_cell(&r.scene),
                t1,
                t1api,
                t2,
                t3
            );
        }
        s
    }

    /// Run `siroh compare`.
    pub fn run(args: &CompareArgs) -> CliResult {
        crate::cli::common::check_outputs(
            &[
                ("--md", args.md.as_deref()),
                ("--json", args.json.as_deref()),
            ],
            &[],
        )?;
        let rays = RayKind::parse_list(&args.rays)?;
        if rays.is_empty() {
            return Err("--rays needs at least one distribution".into());
        }
        if args.frames == 0 || args.repeat == 0 || args.build_repeat == 0 {
            return Err("--frames, --repeat and --build-repeat must be at least 1".into());
        }
        let (width, height) = parse_size(&args.size)?;
        let names: Vec<String> = if args.scenes.is_empty() {
            ["sponza", "sibenik", "conference", "forest"]
                .map(String::from)
                .to_vec()
        } else {
            args.scenes.clone()
        };
        // Load every scene first, so a bad name fails before any work.
        let scenes = names
            .iter()
            .map(|n| scene::load(n, args.scene_dir.as_deref(), LoadOptions::default()))
            .collect::<Result<Vec<_>, _>>()?;
        crate::cli::common::no_duplicates("scenes", &names)?;
        let cfg = CompareConfig {
            rays,
            frames: args.frames,
            width,
            height,
            repeats: args.repeat,
            build_repeats: args.build_repeat,
            threads: rayon::current_num_threads(),
            widths: crate::cli::width::Width::parse_list(&args.width)?,
            kernel: args.kernel,
        };
        if let Some(k) = cfg.rays.iter().find(|k| k.any_hit()) {
            return Err(format!("--rays {k}: compare traces closest hits only (primary, diffuse, interior, exterior)").into());
        }
        if args.no_gpu && cfg.kernel != crate::gpu::trace::KernelChoice::Watertight {
            return Err(format!(
                "--kernel {} with --no-gpu: no Vulkan kernel is timed",
                cfg.kernel
            )
            .into());
        }
        if cfg!(debug_assertions) && !args.quiet {
            eprintln!("warning: a build with debug assertions (validation after every build): timings are not representative; use --release");
        }
        let gpu = if args.no_gpu {
            None
        } else {
            Some(args.gpu.open()?)
        };
        if let Some(g) = &gpu {
            cfg.kernel.check_device(g.info())?;
        }
        let device = gpu
            .as_ref()
            .map(|g| format!("{} ({})", g.info().name, g.info().driver));
        let log = Stderr(args.quiet);
        let mut results = Vec::new();
        for s in &scenes {
            results.push(compare::run_scene(s, &cfg, gpu.as_ref(), &log)?);
        }
        if let Some(g) = &gpu {
            check_validation(g)?;
        }
        let md = markdown(&results, &cfg, device.as_deref());
        println!("{md}");
        if let Some(p) = &args.md {
            write_file(p, &md)?;
        }
        if let Some(p) = &args.json {
            let j = Json {
                date_unix_s: std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map(|d| d.as_secs())
                    .unwrap_or(0),
                load_average: load_average(),
                device,
                config: &cfg,
                scenes: &results,
            };
            write_file(p, &serde_json::to_string_pretty(&j)?)?;
        }
        Ok(())
    }
}
