//! `siroh build SCENE`: load a scene, build a BVH with the chosen metric and split search, check
//! it, and print load statistics and tree statistics (every tree priced under every metric). With
//! `--json FILE` the same as one JSON object with the SPEC §6 `tree` fields.

use std::path::PathBuf;

use serde::Serialize;

use super::width::{WideTree, Width};
use super::CliResult;
use crate::bvh::{self, BuildConfig, Heuristic, SplitSearch, TreeStats};
use crate::scene::{self, LoadOptions, LoadStats};

/// Arguments of `siroh build`.
#[derive(clap::Args, Debug, Clone)]
pub struct BuildArgs {
    /// A mesh file (.obj, .gltf, .glb, .ply), a manifest name from `scenes/` or a .toml manifest, or a
    /// built-in scene (room, forest, cornell).
    pub scene: String,
    /// Cost metric the builder minimises: sah, siroh, exact or rays (the fitted metric, README "The fitted metric").
    /// Not with --tree (the file records its tree's metric).
    #[arg(long, default_value = "sah", conflicts_with = "tree")]
    pub heuristic: Heuristic,
    /// Split search: sweep (every centroid boundary) or binned.
    #[arg(long, default_value = "binned", conflicts_with = "tree")]
    pub split: SplitSearch,
    /// Bins per axis for the binned split search (2..=256).
    #[arg(long, conflicts_with = "tree")]
    pub bins: Option<u32>,
    /// Traversal cost C_T of an inner node: 0 or in [1e-6, 1e6] (default 1).
    #[arg(long)]
    pub ct: Option<f64>,
    /// Intersection cost C_I of one triangle, in [1e-6, 1e6] (default 1).
    #[arg(long)]
    pub ci: Option<f64>,
    /// Largest leaf: nodes with more triangles are always split.
    #[arg(long)]
    pub max_leaf: Option<u32>,
    /// Optimize the tree after the top-down build, under the same metric: treelet restructuring
    /// (Karras & Aila 2013, optimal by dynamic programming) with leaf collapse, then reinsertion
    /// (Bittner et al. 2013). `--optimize` (= `--optimize=full`): 7-leaf treelets, passes until one
    /// over every node gains < 0.01 %, from two starts with an iterated local search;
    /// `--optimize=fast`: the metric's own start, 5-leaf treelets, 3 passes, reinsertion of the
    /// tenth of the nodes of largest visit probability (on Conference 96–98 % of the full gain in
    /// 3.3–3.9× the binned SAH build's time); `--optimize=single`: one start from single-primitive
    /// leaves (the greedy tree built with C_T = 0), every leaf collapse the optimizer's, passes
    /// until one gains < 0.01 %, no iterated local search (a cost slightly above the full
    /// effort's, less work per interior ray). README "Commands". Prints the cost after each pass.
    #[arg(long, value_name = "EFFORT", num_args = 0..=1, require_equals = true, default_missing_value = "full")]
    pub optimize: Option<bvh::Effort>,
    /// With `--heuristic exact` (either split search): price every plane of every node under the exact
    /// metric, not only where SIROH and the exact metric could rank the best planes differently
    /// (the default, README "The exact metric where it matters"; the report's `exact_pricing`
    /// counts the nodes priced exactly).
    #[arg(long, conflicts_with = "tree")]
    pub exact_everywhere: bool,
    /// Greedy build with lookahead at this many top levels: at each node there the split of the
    /// cheapest, under the tree's metric, of the greedy subtrees of its own proxy and of SAH's
    /// and SIROH's (not for the exact metric; README "Commands").
    #[arg(long, default_value_t = 0, conflicts_with = "tree")]
    pub lookahead: u32,
    /// Do not price the tree under the exact metric (on millions of triangles that takes most of
    /// the time); `exact_cost` is then null.
    #[arg(long)]
    pub no_exact: bool,
    /// Do not compute the end-point overlap and the ray-set cost (`measures` is then null).
    #[arg(long)]
    pub no_measures: bool,
    /// Also collapse the tree to wide trees of these widths (a list of 2, 4, 8, 8c) by Ylitie et
    /// al.'s dynamic programme under the same metric, C_T per wide node, leaves of at most
    /// --max-leaf triangles (8c: 8-wide, leaves of at most 3, laid out as compressed 80-byte
    /// nodes); each is validated, priced under every metric and traced over the ray sample by the
    /// CPU reference (wide nodes, child boxes and triangles per ray).
    #[arg(long, value_delimiter = ',', value_name = "W")]
    pub width: Vec<String>,
    /// Directory holding the real scenes' meshes (default: $SIROH_SCENE_DIR).
    #[arg(long)]
    pub scene_dir: Option<PathBuf>,
    /// Write the statistics as one JSON object to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the tree to this file (README "Tree files"): JSON when the name ends in .json, else
    /// siroh's binary layout.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Read the tree from this file instead of building one (checked against the scene's
    /// triangles, then priced; with --out, converts between the binary layout and JSON).
    #[arg(long, conflicts_with = "optimize")]
    pub tree: Option<PathBuf>,
}

/// The JSON written by `siroh build --json` (SPEC §6 `tree` fields, and more).
#[derive(Clone, Debug, Serialize)]
pub struct BuildReport {
    /// Scene name.
    pub scene: String,
    /// Triangles built over (zero-area ones dropped).
    pub triangles: usize,
    /// Metric the builder minimised.
    pub heuristic: Heuristic,
    /// Split search name ("sweep" or "binned").
    pub split: String,
    /// Bins per axis (binned only).
    pub bins: Option<u32>,
    /// C_T used for building and pricing.
    pub ct: f64,
    /// C_I used for building and pricing.
    pub ci: f64,
    /// Inner nodes plus leaves.
    pub nodes: usize,
    /// Leaves.
    pub leaves: usize,
    /// Deepest node (root = 0).
    pub max_depth: u32,
    /// Build time, milliseconds (the builder alone, optimizer included; not loading, not pricing);
    /// NaN, `null` in JSON, for a tree read from a file (`--tree`: not built here).
    #[serde(with = "crate::measures::nan_as_null")]
    pub build_ms: f64,
    /// Worker threads the build ran on (`--threads`, else every core): `build_ms` depends on it.
    pub threads: usize,
    /// Whether the optimizer ran.
    pub optimize: bool,
    /// How hard it worked ("full" or "fast"; null when it did not run).
    pub optimize_effort: Option<bvh::Effort>,
    /// Top levels built with lookahead (`--lookahead`; 0: none).
    pub lookahead: u32,
    /// What the optimizer did (cost per pass, time), one entry per stage (metric), when it ran.
    pub optimize_report: Vec<bvh::OptimizeReport>,
    /// Tree cost under SAH.
    pub sah_cost: f64,
    /// Tree cost under SIROH.
    pub siroh_cost: f64,
    /// Tree cost under the exact interior metric (None with `--no-exact`).
    pub exact_cost: Option<f64>,
    /// `leaf_size_histogram[k]` = leaves holding `k` triangles.
    pub leaf_size_histogram: Vec<usize>,
    /// Time to price the tree under all three metrics, milliseconds.
    pub stats_ms: f64,
    /// How much exact pricing the build did (`--heuristic exact` without `--exact-everywhere`:
    /// nodes whose planes were priced exactly, exact evaluations); null for
    /// every other build.
    pub exact_pricing: Option<bvh::ExactPricing>,
    /// What loading read and dropped.
    pub load: LoadStats,
    /// What loading skipped besides zero-area triangles, and why triangles may have collapsed, as
    /// the summary line says it ([`LoadStats::notes`]).
    #[serde(skip)]
    pub load_notes: String,
    /// End-point overlap and ray-set cost (`crate::measures`; None with `--no-measures`).
    pub measures: Option<crate::measures::TreeMeasures>,
    /// Tree cost under the fitted metric (heuristic `rays` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rays_cost: Option<f64>,
    /// What the fitted metric was fitted from (heuristic `rays` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fitted: Option<bvh::FieldInfo>,
    /// The wide trees of `--width`, in the order asked.
    pub wide: Vec<WideReport>,
}

/// One wide collapse of the tree: its statistics and its counts over the ray sample.
#[derive(Clone, Debug, Serialize)]
pub struct WideReport {
    /// The layout: "2", "4", "8" or "8c" (compressed).
    pub layout: Width,
    /// Shape, memory and cost of the collapse.
    pub stats: bvh::WideStats,
    /// The compressed layout's shape and memory (8c only).
    pub compressed: Option<crate::cwbvh::CwStats>,
    /// The ray sample's counts per distribution (the sample of `measures`).
    pub ray_set: Vec<WideRaySet>,
}

/// One distribution of the ray sample traced through a wide tree by the CPU reference.
#[derive(Clone, Debug, Serialize)]
pub struct WideRaySet {
    /// Distribution.
    pub rays: crate::rays::RayKind,
    /// Rays traced.
    pub ray_count: usize,
    /// Wide nodes visited per ray.
    pub nodes_per_ray: f64,
    /// Child boxes tested per ray.
    pub boxes_per_ray: f64,
    /// Triangles tested per ray.
    pub tris_per_ray: f64,
}

impl BuildReport {
    fn new(
        name: &str,
        triangles: usize,
        cfg: &BuildConfig,
        stats: TreeStats,
        stats_ms: f64,
        load: LoadStats,
        optimize_report: Vec<bvh::OptimizeReport>,
    ) -> Self {
        Self {
            scene: name.to_string(),
            triangles,
            heuristic: cfg.heuristic,
            split: cfg.split.name().to_string(),
            bins: match cfg.split {
                SplitSearch::Binned { bins } => Some(bins),
                SplitSearch::Sweep => None,
            },
            ct: cfg.ct,
            ci: cfg.ci,
            nodes: stats.nodes,
            leaves: stats.leaves,
            max_depth: stats.max_depth,
            build_ms: stats.build_ms,
            threads: rayon::current_num_threads(),
            optimize: cfg.optimize,
            optimize_effort: cfg.optimize.then_some(cfg.optimize_effort),
            lookahead: cfg.lookahead,
            optimize_report,
            sah_cost: stats.sah_cost,
            siroh_cost: stats.siroh_cost,
            exact_cost: (!stats.exact_cost.is_nan()).then_some(stats.exact_cost),
            leaf_size_histogram: stats.leaf_size_histogram,
            stats_ms,
            exact_pricing: None,
            load,
            load_notes: String::new(),
            measures: None,
            rays_cost: stats.rays_cost,
            fitted: cfg.rays.map(|f| f.info.clone()),
            wide: Vec::new(),
        }
    }
}

/// The builder configuration the arguments ask for (defaults from [`BuildConfig::default`]).
pub fn config(args: &BuildArgs) -> Result<BuildConfig, bvh::BvhError> {
    let defaults = BuildConfig::default();
    let split = match (args.split, args.bins) {
        (SplitSearch::Binned { .. }, Some(bins)) => SplitSearch::Binned { bins },
        (split, _) => split,
    };
    let cfg = BuildConfig {
        heuristic: args.heuristic,
        split,
        ct: args.ct.unwrap_or(defaults.ct),
        ci: args.ci.unwrap_or(defaults.ci),
        max_leaf: args.max_leaf.unwrap_or(defaults.max_leaf),
        optimize: args.optimize.is_some(),
        optimize_effort: args.optimize.unwrap_or_default(),
        exact_everywhere: args.exact_everywhere,
        lookahead: args.lookahead,
        ..defaults
    };
    cfg.check()?;
    Ok(cfg)
}

/// Load, build, validate and report; the report is also returned for callers (tests, the bench).
pub fn build_report(
    args: &BuildArgs,
) -> Result<BuildReport, Box<dyn std::error::Error + Send + Sync>> {
    if args.bins.is_some() && args.split == SplitSearch::Sweep {
        return Err("--bins applies to --split binned only".into());
    }
    if args.exact_everywhere && args.heuristic != Heuristic::Exact {
        return Err(format!(
            "--exact-everywhere applies to --heuristic exact only (here {})",
            args.heuristic.name()
        )
        .into());
    }
    if args.tree.is_some() && args.max_leaf.is_some() && args.width.is_empty() {
        return Err(
            "--max-leaf shapes a build (and --width's collapse); with --tree and no --width it has no effect"
                .into(),
        );
    }
    let cfg = config(args)?;
    let scene = scene::load(
        &args.scene,
        args.scene_dir.as_deref(),
        LoadOptions::default(),
    )?;
    let boxes_of = |s: &scene::Scene| -> Vec<crate::geom::Aabb> {
        s.triangles.iter().map(|t| t.bounds()).collect()
    };
    let (tree, cfg, split, boxes) = match &args.tree {
        Some(path) => {
            let boxes = boxes_of(&scene);
            let file = super::common::read_tree_file(&scene.name, &boxes, path)?;
            // A fitted tree is priced under its metric too: the field is a function of the scene
            // (seeded), so the one it was built with.
            let cfg = crate::fit::with_field(
                &scene,
                &BuildConfig {
                    heuristic: file.heuristic,
                    ..cfg
                },
            )?;
            (file.bvh, cfg, "file".to_string(), boxes)
        }
        None => {
            // Without the optimizer the builder reads the triangles directly (no arrays of boxes
            // and centroids beside its own records: less memory at the peak); the boxes for the
            // checks are made after.
            let cfg = crate::fit::with_field(&scene, &cfg)?;
            let tree = if cfg.optimize {
                let boxes = scene.boxes();
                super::common::build_bvh(&scene.name, &boxes, &cfg)?
            } else {
                bvh::build_triangles(&scene.triangles, &cfg)
                    .map_err(|e| format!("scene `{}`: {e}", scene.name))?
            };
            let boxes = boxes_of(&scene);
            tree.validate(&boxes)
                .map_err(|e| format!("scene `{}`: the built tree is invalid: {e}", scene.name))?;
            (tree, cfg, cfg.split.name().to_string(), boxes)
        }
    };
    if let Some(out) = &args.out {
        bvh::treefile::write(out, &tree, cfg.heuristic)?;
    }
    let start = std::time::Instant::now();
    let stats = tree.stats_with(&cfg, !args.no_exact);
    let stats_ms = start.elapsed().as_secs_f64() * 1e3;
    let mut report = BuildReport::new(
        &scene.name,
        scene.triangles.len(),
        &cfg,
        stats,
        stats_ms,
        scene.stats,
        tree.optimize.clone(),
    );
    report.exact_pricing = tree.exact_pricing;
    report.load_notes = scene.stats.notes(&scene.bounds());
    if args.tree.is_some() {
        report.split = split;
        report.bins = None;
        report.build_ms = f64::NAN;
    }
    let widths = Width::parse_list(&args.width)?;
    if !args.no_measures || !widths.is_empty() {
        // The tree's own primary hits spawn the sample's secondaries.
        let flat = tree.flatten(&scene.triangles);
        let sample = crate::measures::RaySample::new(&scene, &flat, Default::default());
        if !args.no_measures {
            report.measures = Some(crate::measures::measure(&flat, &sample, cfg.ct, cfg.ci));
        }
        for &w in &widths {
            let what = format!("scene `{}`", scene.name);
            let wt = if w == Width::Binary {
                // The binary tree re-optimized with leaf collapse, traced uncompressed.
                let wide = bvh::collapse(&tree, 2, &cfg)?;
                wide.validate(&boxes)
                    .map_err(|e| format!("{what}: the 2-wide tree is invalid: {e}"))?;
                let fw = crate::trace::wide::FlatWide::new(&wide, &scene.triangles);
                WideTree::Plain(wide, fw)
            } else {
                WideTree::build(&what, &tree, &cfg, &boxes, &scene.triangles, w)?
            };
            let ray_set = sample
                .sets
                .iter()
                .map(|(kind, rays)| {
                    let res = wt.trace_all(rays, kind.any_hit());
                    // NaN (`null` in JSON) for a set without rays.
                    let mean = |f: &dyn Fn(&crate::trace::wide::WideTrace) -> u32| {
                        crate::measures::mean_or_nan(res.iter().map(|r| f64::from(f(r))))
                    };
                    WideRaySet {
                        rays: *kind,
                        ray_count: rays.len(),
                        nodes_per_ray: mean(&|r| r.result.nodes_visited),
                        boxes_per_ray: mean(&|r| r.boxes_tested),
                        tris_per_ray: mean(&|r| r.result.tris_tested),
                    }
                })
                .collect();
            report.wide.push(WideReport {
                layout: w,
                stats: wt.wide().stats(!args.no_exact),
                compressed: wt.compressed_stats(!args.no_exact),
                ray_set,
            });
        }
    }
    Ok(report)
}

/// Human-readable summary of a report.
pub fn summary(r: &BuildReport) -> String {
    let bins = r.bins.map(|b| format!(" ({b} bins)")).unwrap_or_default();
    let hist: Vec<String> = r
        .leaf_size_histogram
        .iter()
        .enumerate()
        .filter(|(_, &n)| n > 0)
        .map(|(k, n)| format!("{k}:{n}"))
        .collect();
    format!(
        "scene {}: {} triangles ({} read, {} zero-area dropped, {} objects{}), loaded in {:.1} ms\n\
         tree: {} {}{bins}{}, ct {} ci {}: {} nodes, {} leaves, max depth {}, {}\n\
         cost: sah {:.4}  siroh {:.4}  exact {}{}  (priced in {:.1} ms)\n\
         leaf sizes (size:count): {}{}{}",
        r.scene,
        r.triangles,
        r.load.triangles_read,
        r.load.zero_area_dropped,
        r.load.objects,
        r.load_notes,
        r.load.load_ms,
        r.heuristic,
        r.split,
        {
            let o = match r.optimize_effort {
                Some(bvh::Effort::Fast) => " optimized (fast)",
                Some(bvh::Effort::Single) => " optimized (single)",
                Some(bvh::Effort::Full) => " optimized",
                None => "",
            };
            match r.lookahead {
                0 => o.to_string(),
                l => format!(" lookahead {l}{o}"),
            }
        },
        crate::text::compact(r.ct),
        crate::text::compact(r.ci),
        r.nodes,
        r.leaves,
        r.max_depth,
        if r.build_ms.is_finite() {
            format!("built in {:.1} ms", r.build_ms)
        } else {
            "read from a tree file (not built here)".to_string()
        },
        r.sah_cost,
        r.siroh_cost,
        r.exact_cost
            .map_or("(not priced)".to_string(), |c| format!("{c:.4}")),
        r.rays_cost
            .map_or(String::new(), |c| format!("  rays {c:.4}")),
        r.stats_ms,
        hist.join(" "),
        r.exact_pricing.map_or(String::new(), |e| format!(
            "\nexact metric where it matters: {} of {} nodes priced exactly ({} evaluations)",
            e.nodes, r.nodes, e.evaluations
        )),
        r.fitted.as_ref().map_or(String::new(), |f| format!(
            "\nfitted metric: {}×{}×{} cells, {} segments, prior {}, fitted in {:.0} ms from {}",
            f.dims[0], f.dims[1], f.dims[2], f.segments, f.prior, f.ms, f.sample
        ))
    )
}

/// One wide tree: shape, memory, costs, and its counts per distribution.
pub fn wide_summary(w: &WideReport) -> String {
    let s = &w.stats;
    let per: Vec<String> = w
        .ray_set
        .iter()
        .map(|r| {
            if r.ray_count == 0 {
                format!("{} n/a (0 rays)", r.rays)
            } else {
                format!(
                    "{} {:.1} nodes {:.1} boxes {:.1} tris",
                    r.rays, r.nodes_per_ray, r.boxes_per_ray, r.tris_per_ray
                )
            }
        })
        .collect();
    let compressed = w.compressed.as_ref().map_or(String::new(), |c| {
        format!(
            "\n  compressed: {} nodes of 80 bytes ({:.2} children each), {} leaves of ≤ 3 ({} split), \
             max depth {}, {:.1} node bytes/tri ({:.1} with triangles), decoded/exact child box \
             area {:.3}, cost as traced (decoded boxes, split leaves' nodes) sah {:.4} siroh {:.4} exact {}",
            c.nodes,
            c.mean_children,
            c.leaves,
            c.split_leaves,
            c.max_depth,
            c.node_bytes_per_triangle,
            c.total_bytes_per_triangle,
            c.quantized_area_ratio,
            c.sah_cost,
            c.siroh_cost,
            crate::text::fixed_or_dash(c.exact_cost, 4)
        )
    });
    format!(
        "{}-wide: {} nodes ({:.2} children each), {} leaves, max depth {}, {:.1} node bytes/tri, \
         collapsed in {:.1} ms; cost sah {:.4} siroh {:.4} exact {}{compressed}\n  per ray (CPU count): {}",
        w.layout,
        s.nodes,
        s.mean_children,
        s.leaves,
        s.max_depth,
        s.node_bytes_per_triangle,
        s.collapse_ms,
        s.sah_cost,
        s.siroh_cost,
        if s.exact_cost.is_nan() {
            "(not priced)".to_string()
        } else {
            format!("{:.4}", s.exact_cost)
        },
        per.join(", ")
    )
}

/// Run `siroh build`.
pub fn run(args: &BuildArgs) -> CliResult {
    crate::cli::common::check_outputs(
        &[
            ("--json", args.json.as_deref()),
            ("--out", args.out.as_deref()),
        ],
        &[],
    )?;
    let report = build_report(args)?;
    println!("{}", summary(&report));
    if let Some(m) = &report.measures {
        println!("{}", m.summary());
    }
    for w in &report.wide {
        println!("{}", wide_summary(w));
    }
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report)?;
        crate::cli::common::write_file(path, &(text + "\n"))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Wrap {
        #[command(flatten)]
        args: BuildArgs,
    }

    fn parse(argv: &[&str]) -> Result<BuildArgs, clap::Error> {
        Wrap::try_parse_from(std::iter::once("build").chain(argv.iter().copied())).map(|w| w.args)
    }

    #[test]
    fn builds_every_builtin_with_every_metric_and_split() {
        for scene in ["room", "cornell"] {
            for h in ["sah", "siroh", "exact", "rays"] {
                for split in ["sweep", "binned"] {
                    let args = parse(&[scene, "--heuristic", h, "--split", split]).unwrap();
                    let r = build_report(&args).unwrap();
                    assert_eq!(r.heuristic.name(), h);
                    assert_eq!(r.split, split);
                    assert_eq!(
                        r.triangles,
                        r.leaf_size_histogram
                            .iter()
                            .enumerate()
                            .map(|(k, n)| k * n)
                            .sum::<usize>()
                    );
                    assert!(
                        r.sah_cost > 0.0
                            && r.siroh_cost > 0.0
                            && r.exact_cost.is_some_and(|c| c > 0.0)
                    );
                    assert!(r.nodes == 2 * r.leaves - 1);
                    // The fitted metric reports its cost and what it was fitted from.
                    assert_eq!(r.rays_cost.is_some(), h == "rays");
                    assert_eq!(r.fitted.is_some(), h == "rays");
                    if let Some(f) = &r.fitted {
                        assert!(r.rays_cost.unwrap() > 0.0 && f.segments > 0);
                        assert!(summary(&r).contains("fitted metric:"));
                    }
                }
            }
        }
    }

    /// `--width 2,4,8`: every wide tree reported, costs falling with the width, its ray-sample
    /// counts on every distribution, in the JSON too; a bad width is one clear error.
    #[test]
    fn width_reports_every_wide_tree() {
        let dir = std::env::temp_dir().join(format!("siroh-cli-wide-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let json = dir.join("wide.json");
        let args = parse(&[
            "room",
            "--heuristic",
            "siroh",
            "--width",
            "2,4,8",
            "--no-measures",
            "--json",
            json.to_str().unwrap(),
        ])
        .unwrap();
        let r = build_report(&args).unwrap();
        assert_eq!(r.wide.len(), 3);
        assert!(r.wide.iter().all(|w| w.compressed.is_none()));
        assert!(r.measures.is_none());
        let mut prev = f64::INFINITY;
        for (w, want) in r.wide.iter().zip([2, 4, 8]) {
            assert_eq!(w.stats.width, want);
            assert!(w.stats.siroh_cost <= prev * (1.0 + 1e-12));
            assert!(w.stats.siroh_cost <= r.siroh_cost * (1.0 + 1e-12));
            prev = w.stats.siroh_cost;
            assert!(w.stats.exact_cost > 0.0);
            assert_eq!(w.ray_set.len(), crate::measures::SAMPLE_KINDS.len());
            for set in &w.ray_set {
                assert!(set.ray_count > 0 && set.nodes_per_ray >= 1.0, "{set:?}");
                assert!(set.boxes_per_ray <= f64::from(want) * set.nodes_per_ray + 1e-9);
            }
            assert!(wide_summary(w).starts_with(&format!("{want}-wide: ")));
        }
        run(&args).unwrap();
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(v["wide"].as_array().unwrap().len(), 3);
        assert_eq!(v["wide"][2]["stats"]["width"], 8);
        let bad = parse(&["room", "--width", "3"]).unwrap();
        let e = build_report(&bad).unwrap_err().to_string();
        assert!(e.contains("--width 3"), "{e}");
        // 8c: the compressed layout's stats beside the collapse's, leaves of ≤ 3, 80-byte nodes.
        let cw = parse(&["room", "--width", "8,8c", "--no-measures", "--no-exact"]).unwrap();
        let r = build_report(&cw).unwrap();
        assert_eq!(r.wide.len(), 2);
        assert_eq!(r.wide[1].layout, Width::Cw8);
        let c = r.wide[1].compressed.as_ref().unwrap();
        assert!(c.node_bytes_per_triangle < r.wide[0].stats.node_bytes_per_triangle);
        assert_eq!(
            c.node_bytes_per_triangle,
            80.0 * c.nodes as f64 / r.triangles as f64
        );
        assert!(c.quantized_area_ratio >= 1.0);
        // The collapse runs over the refined tree, so it chooses every leaf: none is split.
        assert_eq!(c.split_leaves, 0);
        for set in &r.wide[1].ray_set {
            assert!(set.nodes_per_ray >= 1.0 && set.boxes_per_ray <= 8.0 * set.nodes_per_ray);
        }
        assert!(wide_summary(&r.wide[1]).starts_with("8c-wide: "));
        assert!(wide_summary(&r.wide[1]).contains("compressed: "));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn json_has_the_spec_fields() {
        let dir = std::env::temp_dir().join(format!("siroh-cli-build-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let json = dir.join("tree.json");
        let args = parse(&[
            "room",
            "--heuristic",
            "siroh",
            "--bins",
            "16",
            "--ct",
            "2",
            "--ci",
            "1.5",
            "--json",
            json.to_str().unwrap(),
        ])
        .unwrap();
        run(&args).unwrap();
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        for key in [
            "scene",
            "triangles",
            "heuristic",
            "split",
            "nodes",
            "leaves",
            "max_depth",
            "build_ms",
            "sah_cost",
            "siroh_cost",
            "exact_cost",
        ] {
            assert!(v.get(key).is_some(), "missing {key}");
        }
        assert_eq!(v["scene"], "room");
        assert_eq!(v["heuristic"], "siroh");
        assert_eq!(v["split"], "binned");
        assert_eq!(v["bins"], 16);
        assert_eq!(v["ct"], 2.0);
        assert_eq!(v["triangles"], crate::scene::procedural::ROOM_TRIANGLES);
    }

    /// C_T and C_I are checked against [`bvh::COST_RANGE`] (C_T may also be 0) in one line naming
    /// the value and the range, and printed compactly: 1e300 once overflowed every cost to inf or
    /// printed 300 digits, 1e-320 320 characters.
    #[test]
    fn costs_out_of_range_are_one_line_and_printed_compactly() {
        for (flag, value, msg) in [
            (
                "--ct",
                "1e300",
                "build config: ct = 1e300 (C_T is 0 or in [1e-6, 1e6]) is out of range",
            ),
            (
                "--ct",
                "1e-320",
                "build config: ct = 1e-320 (C_T is 0 or in [1e-6, 1e6]) is out of range",
            ),
            (
                "--ct",
                "-1",
                "build config: ct = -1 (C_T is 0 or in [1e-6, 1e6]) is out of range",
            ),
            (
                "--ci",
                "1e308",
                "build config: ci = 1e308 (C_I is in [1e-6, 1e6]) is out of range",
            ),
            (
                "--ci",
                "1e-300",
                "build config: ci = 1e-300 (C_I is in [1e-6, 1e6]) is out of range",
            ),
            (
                "--ci",
                "0",
                "build config: ci = 0 (C_I is in [1e-6, 1e6]) is out of range",
            ),
            (
                "--ci",
                "nan",
                "build config: ci = NaN (C_I is in [1e-6, 1e6]) is out of range",
            ),
        ] {
            let arg = format!("{flag}={value}");
            let args = parse(&["cornell", "--no-measures", &arg]).unwrap();
            let e = build_report(&args).unwrap_err().to_string();
            assert_eq!(e, msg);
        }
        let args = parse(&[
            "cornell",
            "--no-measures",
            "--no-exact",
            "--ct",
            "1e-6",
            "--ci",
            "1e6",
        ])
        .unwrap();
        let r = build_report(&args).unwrap();
        let s = summary(&r);
        assert!(s.contains(", ct 1e-6 ci 1e6: "), "{s}");
        assert!(r.sah_cost.is_finite() && r.sah_cost > 0.0);
        let zero = parse(&["cornell", "--no-measures", "--no-exact", "--ct", "0"]).unwrap();
        assert!(summary(&build_report(&zero).unwrap()).contains(", ct 0 ci 1: "));
    }

    #[test]
    fn bad_arguments_are_one_line_errors() {
        assert!(parse(&["room", "--heuristic", "median"]).is_err());
        assert!(parse(&["room", "--split", "radix"]).is_err());
        let bins = parse(&["room", "--split", "sweep", "--bins", "8"]).unwrap();
        assert!(build_report(&bins)
            .unwrap_err()
            .to_string()
            .contains("--bins"));
        let bad_bins = parse(&["room", "--bins", "1"]).unwrap();
        assert!(build_report(&bad_bins)
            .unwrap_err()
            .to_string()
            .contains("bins"));
        let unknown = parse(&["nowhere"]).unwrap();
        let msg = build_report(&unknown).unwrap_err().to_string();
        assert!(
            msg.contains("unknown scene `nowhere`") && !msg.contains('\n'),
            "{msg}"
        );
    }
}
