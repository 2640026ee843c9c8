//! The lookahead build (`BuildConfig::lookahead`, `--lookahead`): at each node of the top levels
//! the cheapest, under the metric, of the proposals' greedy subtrees (the metric's own, SAH's,
//! SIROH's) gives the split. Checked on the procedural scenes with both split searches: the tree
//! is valid, never dearer under its metric than any proposal's greedy tree (nor than with fewer
//! lookahead levels; the fitted metric's too), the same for
//! one thread and two, and the cheaper greedy tree where no node is big enough to look ahead; a
//! metric it does not apply to is one clear configuration error.

use siroh::bvh::{build, BuildConfig, Bvh, BvhError, Heuristic, SplitSearch, DEFAULT_BINS};
use siroh::geom::{Aabb, Triangle};
use siroh::scene::{self, LoadOptions};

fn builtin(name: &str) -> Vec<Triangle> {
    scene::load(name, None, LoadOptions::default())
        .unwrap_or_else(|e| panic!("{name}: {e}"))
        .triangles
}

fn tree(boxes: &[Aabb], heuristic: Heuristic, split: SplitSearch, lookahead: u32) -> Bvh {
    let cfg = BuildConfig {
        heuristic,
        split,
        lookahead,
        ..BuildConfig::default()
    };
    let t = build(boxes, &cfg).unwrap_or_else(|e| panic!("{cfg:?}: {e}"));
    t.validate(boxes)
        .unwrap_or_else(|e| panic!("{heuristic} {split} lookahead {lookahead}: {e}"));
    t
}

/// Relative slack for comparing costs summed over different node orders.
const SUM_SLACK: f64 = 1e-12;

fn check(scene: &str, tris: &[Triangle]) {
    let boxes: Vec<Aabb> = tris.iter().map(Triangle::bounds).collect();
    let base = BuildConfig::default();
    for split in [
        SplitSearch::Sweep,
        SplitSearch::Binned { bins: DEFAULT_BINS },
    ] {
        let greedy = [Heuristic::Sah, Heuristic::Siroh].map(|h| tree(&boxes, h, split, 0));
        for h in [Heuristic::Sah, Heuristic::Siroh] {
            let bound = greedy
                .iter()
                .map(|g| g.cost(h, &base))
                .fold(f64::INFINITY, f64::min);
            let mut last = f64::INFINITY;
            for levels in [1, 4, 40] {
                let c = tree(&boxes, h, split, levels).cost(h, &base);
                eprintln!(
                    "{scene} {split} {h}: lookahead {levels} {c:.6} (greedy best {bound:.6})"
                );
                assert!(
                    c <= bound * (1.0 + SUM_SLACK),
                    "{scene} {split} {h}: lookahead {levels} costs {c}, a greedy tree {bound}"
                );
                assert!(
                    c <= last * (1.0 + SUM_SLACK),
                    "{scene} {split} {h}: lookahead {levels} costs {c}, fewer levels {last}"
                );
                last = c;
            }
        }
    }
}

#[test]
fn lookahead_never_costs_more_than_either_greedy_tree() {
    check("room", &builtin("room"));
    check("cornell", &builtin("cornell"));
    let floor = scene::procedural::floor_room(&scene::procedural::FloorRoom::default());
    check("floor room", &floor.triangles);
    check("forest:20k", &builtin("forest:20k"));
}

#[test]
fn lookahead_under_the_fitted_metric_never_costs_more_than_any_greedy_tree() {
    // The fitted metric `rays` takes three proposals: its own, SAH's and SIROH's.
    let scene = scene::load("room", None, LoadOptions::default()).unwrap();
    let boxes: Vec<Aabb> = scene.triangles.iter().map(Triangle::bounds).collect();
    let field = siroh::fit::fit(&scene, &siroh::fit::FitConfig::default())
        .unwrap()
        .leak();
    let cfg = |heuristic, lookahead| BuildConfig {
        heuristic,
        lookahead,
        rays: Some(field),
        ..BuildConfig::default()
    };
    let bound = [Heuristic::Sah, Heuristic::Siroh, Heuristic::Rays]
        .map(|h| {
            build(&boxes, &cfg(h, 0))
                .unwrap()
                .cost(Heuristic::Rays, &cfg(h, 0))
        })
        .into_iter()
        .fold(f64::INFINITY, f64::min);
    let t = build(&boxes, &cfg(Heuristic::Rays, 40)).unwrap();
    t.validate(&boxes).unwrap();
    let c = t.cost(Heuristic::Rays, &cfg(Heuristic::Rays, 40));
    eprintln!("room rays: lookahead 40 {c:.6}, greedy best {bound:.6}");
    assert!(c <= bound * (1.0 + SUM_SLACK), "{c} against {bound}");
}

#[test]
fn lookahead_is_the_same_tree_for_any_thread_count() {
    let boxes: Vec<Aabb> = builtin("forest:20k").iter().map(Triangle::bounds).collect();
    for split in [
        SplitSearch::Sweep,
        SplitSearch::Binned { bins: DEFAULT_BINS },
    ] {
        let on = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("a pool")
                .install(|| tree(&boxes, Heuristic::Siroh, split, 40))
        };
        let (one, two) = (on(1), on(2));
        assert_eq!(one.nodes, two.nodes, "{split}");
        assert_eq!(one.prim_order, two.prim_order, "{split}");
    }
}

#[test]
fn lookahead_on_a_scene_too_small_to_look_ahead_is_the_cheaper_greedy_tree() {
    // The Cornell box has fewer triangles than the smallest node that looks ahead.
    let boxes: Vec<Aabb> = builtin("cornell").iter().map(Triangle::bounds).collect();
    assert!(boxes.len() < 64, "{} triangles", boxes.len());
    let base = BuildConfig::default();
    let greedy = [Heuristic::Sah, Heuristic::Siroh].map(|h| tree(&boxes, h, SplitSearch::Sweep, 0));
    for h in [Heuristic::Sah, Heuristic::Siroh] {
        let l = tree(&boxes, h, SplitSearch::Sweep, 8);
        // The metric's own on a tie.
        let own = usize::from(h == Heuristic::Siroh);
        let cheaper = if greedy[1 - own].cost(h, &base) < greedy[own].cost(h, &base) {
            &greedy[1 - own]
        } else {
            &greedy[own]
        };
        assert_eq!(l.nodes, cheaper.nodes, "{h}");
        assert_eq!(l.prim_order, cheaper.prim_order, "{h}");
    }
}

#[test]
fn lookahead_with_a_metric_it_does_not_apply_to_is_a_config_error() {
    let boxes: Vec<Aabb> = builtin("room").iter().map(Triangle::bounds).collect();
    for (heuristic, lookahead) in [(Heuristic::Exact, 2), (Heuristic::Sah, 1000)] {
        let cfg = BuildConfig {
            heuristic,
            lookahead,
            ..BuildConfig::default()
        };
        match build(&boxes, &cfg) {
            Err(BvhError::InvalidConfig { field, value }) => {
                assert_eq!(field, "lookahead", "{value}")
            }
            other => panic!("{heuristic} lookahead {lookahead}: {other:?}"),
        }
    }
}
