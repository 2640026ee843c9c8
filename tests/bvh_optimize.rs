//! The optimizer's property (issue 16 part 2): on every procedural scene and on Sibenik, each
//! metric's optimized tree (`BuildConfig::optimize`, from the sweep build) has the lowest cost
//! under that metric among every tree siroh builds — the greedy sweep and binned trees of every
//! metric, the lookahead trees of SAH and SIROH, the single-start optimized trees of every metric
//! (`--optimize=single`) and the optimized trees of the other metrics (a tie counts as lowest). Every tree also passes `validate()`, the
//! optimized ones are deterministic, and each optimized tree's cost under its own metric is at
//! most its greedy starting tree's.
//!
//! The exact metric takes part on the small scenes (room, cornell, the floor room of issue 12):
//! its greedy builds and its optimization price boxes by solid-angle integrals, hundreds of times
//! SIROH's cost, which on the forest (174k triangles) and Sibenik (75k) would take minutes in
//! `make test`. There the property is checked for SAH and SIROH.

use rayon::prelude::*;
use siroh::bvh::{build, BuildConfig, Bvh, Effort, Heuristic, SplitSearch, DEFAULT_BINS};
use siroh::geom::{Aabb, Triangle};
use siroh::scene::{self, LoadOptions};

struct Tree {
    name: String,
    cfg: BuildConfig,
    bvh: Bvh,
}

fn trees_of(tris: &[Triangle], metrics: &[Heuristic]) -> (Vec<Aabb>, Vec<Tree>) {
    let boxes: Vec<Aabb> = tris.iter().map(Triangle::bounds).collect();
    let mut cfgs = Vec::new();
    for &h in metrics {
        for (split, optimize) in [
            (SplitSearch::Sweep, false),
            (SplitSearch::Binned { bins: DEFAULT_BINS }, false),
            (SplitSearch::Sweep, true),
        ] {
            cfgs.push(BuildConfig {
                heuristic: h,
                split,
                optimize,
                ..BuildConfig::default()
            });
        }
        // The single-start optimized tree (`--optimize=single`: every leaf the optimizer's).
        cfgs.push(BuildConfig {
            heuristic: h,
            split: SplitSearch::Sweep,
            optimize: true,
            optimize_effort: Effort::Single,
            ..BuildConfig::default()
        });
        // The lookahead build's trees (not for the exact metric).
        if h != Heuristic::Exact {
            cfgs.push(BuildConfig {
                heuristic: h,
                split: SplitSearch::Sweep,
                lookahead: 40,
                ..BuildConfig::default()
            });
        }
    }
    let trees = cfgs
        .par_iter()
        .map(|cfg| {
            let bvh = build(&boxes, cfg).unwrap_or_else(|e| panic!("{cfg:?}: {e}"));
            let name = format!(
                "{} {}{}{}",
                cfg.heuristic,
                cfg.split,
                if cfg.lookahead > 0 { " lookahead" } else { "" },
                match (cfg.optimize, cfg.optimize_effort) {
                    (false, _) => "",
                    (true, Effort::Single) => " optimized (single)",
                    (true, _) => " optimized",
                }
            );
            Tree {
                name,
                cfg: *cfg,
                bvh,
            }
        })
        .collect();
    (boxes, trees)
}

fn check(scene: &str, tris: &[Triangle], metrics: &[Heuristic]) {
    let (boxes, trees) = trees_of(tris, metrics);
    for t in &trees {
        t.bvh
            .validate(&boxes)
            .unwrap_or_else(|e| panic!("{scene}: {}: {e}", t.name));
    }
    let base = BuildConfig::default();
    let mut report = String::new();
    for &h in metrics {
        let costs: Vec<(String, f64)> = trees
            .iter()
            .map(|t| (t.name.clone(), t.bvh.cost(h, &base)))
            .collect();
        let ours = trees
            .iter()
            .position(|t| {
                t.cfg.heuristic == h && t.cfg.optimize && t.cfg.optimize_effort == Effort::Full
            })
            .expect("an optimized tree per metric");
        let own = costs[ours].1;
        for (name, c) in &costs {
            report.push_str(&format!("{scene} under {h}: {name} {c:.6}\n"));
        }
        for (i, (name, c)) in costs.iter().enumerate() {
            assert!(
                i == ours || own <= *c,
                "{scene}: under {h} the optimized {h} tree costs {own:.6}, {name} {c:.6}\n{report}"
            );
        }
        // Never above its greedy sweep start (for the exact metric: the SIROH sweep tree).
        let start = if h == Heuristic::Exact {
            Heuristic::Siroh
        } else {
            h
        };
        let greedy = trees
            .iter()
            .position(|t| {
                t.cfg.heuristic == start
                    && t.cfg.split == SplitSearch::Sweep
                    && !t.cfg.optimize
                    && t.cfg.lookahead == 0
            })
            .expect("a greedy sweep tree");
        assert!(own <= costs[greedy].1, "{scene}: {h}: rose over its start");
        // The reports' last cost is the tree's cost.
        let rep = trees[ours].bvh.optimize.last().expect("a report");
        let last = rep.passes.last().map_or(rep.initial_cost, |p| p.cost);
        assert!(
            (last - own).abs() <= 1e-9 * own,
            "{scene}: {h}: reported {last} for a tree of cost {own}"
        );
    }
    eprint!("{report}");
    // Deterministic: the optimized trees again, identical.
    let (_, again) = trees_of(tris, metrics);
    for (a, b) in trees.iter().zip(&again).filter(|(a, _)| a.cfg.optimize) {
        assert_eq!(
            a.bvh.nodes, b.bvh.nodes,
            "{scene}: {} not deterministic",
            a.name
        );
        assert_eq!(a.bvh.prim_order, b.bvh.prim_order, "{scene}: {}", a.name);
    }
}

fn builtin(name: &str) -> Vec<Triangle> {
    scene::procedural::build(name, LoadOptions::default())
        .expect("a built-in scene")
        .triangles
}

#[test]
fn optimized_trees_are_cheapest_on_the_small_procedural_scenes() {
    let all = [Heuristic::Sah, Heuristic::Siroh, Heuristic::Exact];
    check("room", &builtin("room"), &all);
    check("cornell", &builtin("cornell"), &all);
    let floor = scene::procedural::floor_room(&scene::procedural::FloorRoom::default());
    check("floor room", &floor.triangles, &all);
}

#[test]
fn optimized_trees_are_cheapest_on_the_forest() {
    check(
        "forest",
        &builtin("forest"),
        &[Heuristic::Sah, Heuristic::Siroh],
    );
}

#[test]
fn optimized_trees_are_cheapest_on_sibenik() {
    let s = scene::load("sibenik", None, LoadOptions::default())
        .unwrap_or_else(|e| panic!("sibenik (set SIROH_SCENE_DIR): {e}"));
    check("sibenik", &s.triangles, &[Heuristic::Sah, Heuristic::Siroh]);
}

/// `--optimize=fast` (`Effort::Fast`): a valid tree, the same for the same input, from the
/// metric's own greedy tree by one stage of `OptimizeConfig::fast` (the exact metric: under
/// SIROH, then under the exact metric), never dearer under its metric than that greedy tree, and
/// within 10 % of the full effort's cost on the small scenes.
#[test]
fn fast_optimized_trees_are_valid_deterministic_and_cheaper_than_greedy() {
    use siroh::bvh::{Effort, OptimizeConfig};
    for (scene, tris, metrics) in [
        (
            "room",
            builtin("room"),
            vec![Heuristic::Sah, Heuristic::Siroh, Heuristic::Exact],
        ),
        (
            "cornell",
            builtin("cornell"),
            vec![Heuristic::Sah, Heuristic::Siroh, Heuristic::Exact],
        ),
        (
            "forest",
            builtin("forest"),
            vec![Heuristic::Sah, Heuristic::Siroh],
        ),
    ] {
        let boxes: Vec<Aabb> = tris.iter().map(Triangle::bounds).collect();
        for h in metrics {
            let greedy_cfg = BuildConfig {
                heuristic: h,
                split: SplitSearch::Binned { bins: DEFAULT_BINS },
                ..BuildConfig::default()
            };
            let fast_cfg = BuildConfig {
                optimize: true,
                optimize_effort: Effort::Fast,
                ..greedy_cfg
            };
            let full_cfg = BuildConfig {
                optimize_effort: Effort::Full,
                ..fast_cfg
            };
            let start_cfg = BuildConfig {
                heuristic: if h == Heuristic::Exact {
                    Heuristic::Siroh
                } else {
                    h
                },
                ..greedy_cfg
            };
            let greedy = build(&boxes, &start_cfg).unwrap();
            let fast = build(&boxes, &fast_cfg).unwrap();
            let again = build(&boxes, &fast_cfg).unwrap();
            // The full effort on the small scenes only (on the forest it takes ~10 s a metric).
            let full = (scene != "forest").then(|| build(&boxes, &full_cfg).unwrap());
            fast.validate(&boxes)
                .unwrap_or_else(|e| panic!("{scene} {h:?}: {e}"));
            assert_eq!(fast.nodes, again.nodes, "{scene} {h:?}: not deterministic");
            assert_eq!(fast.prim_order, again.prim_order, "{scene} {h:?}");
            assert_eq!(fast.config, fast_cfg, "{scene} {h:?}");
            let stages = if h == Heuristic::Exact { 2 } else { 1 };
            assert_eq!(fast.optimize.len(), stages, "{scene} {h:?}");
            for st in &fast.optimize {
                assert_eq!(st.config, Some(OptimizeConfig::fast()), "{scene} {h:?}");
                assert!(st.passes.len() <= 3, "{scene} {h:?}");
            }
            let cost = |b: &Bvh| b.cost(h, &greedy_cfg);
            let (g, f) = (cost(&greedy), cost(&fast));
            assert!(
                f < g,
                "{scene} {h:?}: fast {f} not below its greedy start {g}"
            );
            if let Some(full) = &full {
                let u = cost(full);
                assert!(
                    f <= u * 1.10,
                    "{scene} {h:?}: fast {f} more than 10 % above the full effort's {u}"
                );
            }
        }
    }
}
