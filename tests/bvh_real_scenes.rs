//! The builders on the real scenes (through `$SIROH_SCENE_DIR`): triangle counts, valid trees,
//! which tree is cheaper under which metric, and on Sibenik the CPU traversal against the f64
//! brute force on a sample of interior rays.
//!
//! Issue 3 asks that "the SIROH tree has a lower `siroh_cost` than the SAH tree, and the SAH tree a
//! lower `sah_cost`". Both trees are greedy top-down builds, and that is not true in every case:
//! each comparison below is asserted where it holds and, where it does not, recorded with the
//! measured costs (deterministic: the builder is, and these tests assert the direction found).
//! Measured 2026-12-12 (`build_bench --repeat 1 --rays 0 --no-exact sibenik sponza conference`,
//! 32 bins; the files' zero-area triangles included, as here; Sibenik sweep SIROH remeasured at
//! 9e4d2c7, whose one-division slab term moved a few equal-cost ties: it was 47.8675 / 34.3071):
//!
//! | scene | split | SAH tree sah / siroh | SIROH tree sah / siroh |
//! |---|---|---|---|
//! | Sibenik | binned | 48.9750 / 35.3364 | 48.6888 / 34.8927 |
//! | Sibenik | sweep | 48.5506 / 35.0000 | 47.8684 / 34.3077 |
//! | Sponza | binned | 74.8585 / 54.5732 | 72.2810 / 52.1227 |
//! | Sponza | sweep | 72.9128 / 53.0312 | 72.0892 / 52.1918 |
//! | Conference | binned | 44.0709 / 30.6738 | 44.6613 / 30.7369 |
//! | Conference | sweep | 38.9205 / 27.8564 | 38.3772 / 27.2013 |
//!
//! So the SIROH tree has the lower `siroh_cost` everywhere except Conference binned, and the SAH
//! tree the lower `sah_cost` only on Conference binned: elsewhere the SIROH tree is cheaper under
//! SAH too. `sweep_split_is_the_brute_force_best` (src/bvh/tests.rs) shows each sweep split is
//! the locally best one, so this is the greedy strategy, not a search bug; on Conference the
//! 32-bin search cannot separate large triangles from small ones sharing their bins (see
//! docs/RESULTS-bvh.md).

#[path = "bvh_support/obj.rs"]
mod obj;

use obj::{load_obj, scene_path};
use siroh::bvh::{build_triangles, BuildConfig, Bvh, Heuristic, SplitSearch};
use siroh::constants::NO_HIT;
use siroh::geom::{Aabb, Ray, Triangle};
use siroh::trace::{brute_closest_f64, trace_closest_all, triangles_of};

/// Which tree wins under which metric, per scene and split search (see the module docs).
struct Expect {
    scene: &'static str,
    triangles: usize,
    split: SplitSearch,
    /// The SIROH tree has the lower `siroh_cost`.
    siroh_tree_wins_siroh: bool,
    /// The SAH tree has the lower `sah_cost`.
    sah_tree_wins_sah: bool,
}

const BINNED: SplitSearch = SplitSearch::Binned { bins: 32 };

const EXPECT: &[Expect] = &[
    Expect {
        scene: "sibenik",
        triangles: 75_284,
        split: BINNED,
        siroh_tree_wins_siroh: true,
        sah_tree_wins_sah: false,
    },
    Expect {
        scene: "sibenik",
        triangles: 75_284,
        split: SplitSearch::Sweep,
        siroh_tree_wins_siroh: true,
        sah_tree_wins_sah: false,
    },
    Expect {
        scene: "sponza",
        triangles: 66_450,
        split: BINNED,
        siroh_tree_wins_siroh: true,
        sah_tree_wins_sah: false,
    },
    Expect {
        scene: "sponza",
        triangles: 66_450,
        split: SplitSearch::Sweep,
        siroh_tree_wins_siroh: true,
        sah_tree_wins_sah: false,
    },
    Expect {
        scene: "conference",
        triangles: 331_179,
        split: BINNED,
        siroh_tree_wins_siroh: false,
        sah_tree_wins_sah: true,
    },
    Expect {
        scene: "conference",
        triangles: 331_179,
        split: SplitSearch::Sweep,
        siroh_tree_wins_siroh: true,
        sah_tree_wins_sah: false,
    },
];

fn load(scene: &str) -> Vec<Triangle> {
    let path = scene_path(scene).unwrap_or_else(|e| panic!("{e}"));
    load_obj(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn build(tris: &[Triangle], heuristic: Heuristic, split: SplitSearch) -> Bvh {
    let cfg = BuildConfig {
        heuristic,
        split,
        ..BuildConfig::default()
    };
    let b = build_triangles(tris, &cfg).unwrap_or_else(|e| panic!("{heuristic} {split}: {e}"));
    let boxes: Vec<Aabb> = tris.iter().map(|t| t.bounds()).collect();
    b.validate(&boxes)
        .unwrap_or_else(|e| panic!("{heuristic} {split}: invalid tree: {e}"));
    b
}

#[test]
fn real_scenes_which_tree_wins_under_which_metric() {
    let cfg = BuildConfig::default();
    let mut loaded: Option<(&str, Vec<Triangle>)> = None;
    for e in EXPECT {
        if loaded.as_ref().map(|(s, _)| *s) != Some(e.scene) {
            loaded = Some((e.scene, load(e.scene)));
        }
        let tris = &loaded.as_ref().expect("loaded above").1;
        assert_eq!(tris.len(), e.triangles, "{}: PROVENANCE.md count", e.scene);
        let sah = build(tris, Heuristic::Sah, e.split);
        let siroh = build(tris, Heuristic::Siroh, e.split);
        let (a_sah, a_siroh) = (
            sah.cost(Heuristic::Sah, &cfg),
            sah.cost(Heuristic::Siroh, &cfg),
        );
        let (b_sah, b_siroh) = (
            siroh.cost(Heuristic::Sah, &cfg),
            siroh.cost(Heuristic::Siroh, &cfg),
        );
        let what = format!(
            "{} {}: SAH tree sah {a_sah:.4} siroh {a_siroh:.4}, SIROH tree sah {b_sah:.4} \
             siroh {b_siroh:.4}",
            e.scene, e.split
        );
        eprintln!("{what}");
        assert_eq!(b_siroh < a_siroh, e.siroh_tree_wins_siroh, "{what}");
        assert_eq!(a_sah < b_sah, e.sah_tree_wins_sah, "{what}");
    }
}

#[test]
fn sibenik_siroh_tree_wins_under_exact_and_traces_like_brute_force() {
    let tris = load("sibenik");
    let sah = build(&tris, Heuristic::Sah, BINNED);
    let siroh = build(&tris, Heuristic::Siroh, BINNED);
    let cfg = BuildConfig::default();
    let (a_exact, b_exact) = (
        sah.cost(Heuristic::Exact, &cfg),
        siroh.cost(Heuristic::Exact, &cfg),
    );
    eprintln!("exact_cost: SAH tree {a_exact:.4}, SIROH tree {b_exact:.4}");
    assert!(
        b_exact < a_exact,
        "SIROH tree must have the lower exact_cost: {b_exact} vs {a_exact}"
    );

    // CPU traversal against the f64 brute force on a few interior rays.
    let flat = siroh.flatten(&tris);
    let indexed = triangles_of(&flat);
    let b = siroh.scene;
    let mut s = 0x1234_5678_u64;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u64 << 24) as f32
    };
    let rays: Vec<Ray> = (0..200)
        .map(|_| {
            let o = b.min + (b.max - b.min) * glam::Vec3::new(next(), next(), next());
            let d = glam::Vec3::new(next() - 0.5, next() - 0.5, next() - 0.5);
            Ray::new(o, d, 0.0, f32::INFINITY)
        })
        .collect();
    let res = trace_closest_all(&flat, &rays);
    for (r, ray) in res.iter().zip(&rays) {
        let bf = brute_closest_f64(&indexed, ray);
        if bf.prim_id != r.hit.prim_id {
            assert!(
                bf.prim_id != NO_HIT && r.hit.prim_id != NO_HIT,
                "{ray:?}: {r:?} vs {bf:?}"
            );
            assert!(
                (bf.t - r.hit.t as f64).abs() <= 1e-5 * bf.t,
                "{ray:?}: {r:?} vs {bf:?}"
            );
        }
    }
}
