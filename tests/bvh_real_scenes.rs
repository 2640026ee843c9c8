//! The builders on the real scenes (through `$SIROH_SCENE_DIR`): properties every correct builder
//! keeps, whichever tree it finds (issue 12 part 6). Per scene, for the SAH and SIROH trees with
//! the binned and the sweep split search:
//!
//! - the triangle count of PROVENANCE.md;
//! - `validate()` (every triangle in one leaf, tight boxes, children inside parents);
//! - every leaf within the configured size bounds (`1 ≤ count ≤ max_leaf`), and the statistics'
//!   leaf histogram agreeing with the tree;
//! - determinism: building again gives the identical tree;
//! - each cost under each metric finite and at least the tree-independent lower bound
//!   `C_T + C_I·Σ_triangles p(triangle box)` (every triangle lies in a leaf whose box contains its
//!   box, every metric's p is monotone under box inclusion — the exact one as a probability, SIROH
//!   because a face moving outward adds `A·δ` of volume and takes at most `A·δ/2` from its slab's
//!   `V/A` term — and the root, an inner node, has p = 1);
//! - the tree's cost under its own metric far below the single-leaf cost `N·C_I`;
//! - on the binned trees, the costs [`Bvh::stats`] reports equal a recomputation from the nodes
//!   with the reference functions `p_sah`, `p_siroh` and `p_exact`;
//! - the CPU traversal of the flattened tree equal to the f64 brute force on a sample of rays.
//!
//! Which greedy tree is cheaper under which metric is deliberately not asserted: a better builder
//! may change it without anything being wrong. For the record, measured 2026-12-12
//! (`build_bench --repeat 1 --rays 0 --no-exact sibenik sponza conference`, 32 bins; the files'
//! zero-area triangles included, as here; Sibenik sweep SIROH remeasured at 9e4d2c7):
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
//! (the SIROH tree had the lower `siroh_cost` everywhere except Conference binned, and the SAH
//! tree the lower `sah_cost` only on Conference binned; see docs/RESULTS-bvh.md).

#[path = "bvh_support/obj.rs"]
mod obj;

use obj::{load_obj, scene_path};
use rayon::prelude::*;
use siroh::bvh::{
    build_triangles, p_exact, p_sah, p_siroh, Box3, BuildConfig, Bvh, Heuristic, NodeKind,
    SplitSearch,
};
use siroh::constants::NO_HIT;
use siroh::geom::{Aabb, Ray, Triangle};
use siroh::trace::{brute_closest_f64, trace_closest_all, triangles_of};

const BINNED: SplitSearch = SplitSearch::Binned { bins: 32 };

/// Rays per tree checked against the f64 brute force.
const RAYS: usize = 160;

fn load(scene: &str) -> Vec<Triangle> {
    let path = scene_path(scene).unwrap_or_else(|e| panic!("{e}"));
    load_obj(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// `heuristic`'s visit probability of `node` in `scene` by the reference functions.
fn p_ref(heuristic: Heuristic, node: &Aabb, scene: &Aabb) -> f64 {
    let (n, s) = (Box3::from(node), Box3::from(scene));
    match heuristic {
        Heuristic::Sah => p_sah(&n, &s),
        Heuristic::Siroh => p_siroh(&n, &s),
        Heuristic::Exact => p_exact(&n, &s),
        Heuristic::Rays => unreachable!("only the box metrics (Heuristic::ALL) are checked here"),
    }
}

/// `Σ_inner p·C_T + Σ_leaf p·N·C_I` recomputed from the nodes with [`p_ref`].
fn cost_ref(bvh: &Bvh, heuristic: Heuristic, cfg: &BuildConfig) -> f64 {
    bvh.nodes
        .par_iter()
        .map(|n| {
            let p = p_ref(heuristic, &n.bounds, &bvh.scene);
            match n.kind {
                NodeKind::Inner { .. } => p * cfg.ct,
                NodeKind::Leaf { count, .. } => p * count as f64 * cfg.ci,
            }
        })
        .sum()
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

/// Seeded rays from points inside the scene box in random directions.
fn sample_rays(scene: &Aabb, n: usize) -> Vec<Ray> {
    let mut s = 0x1234_5678_u64;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u64 << 24) as f32
    };
    (0..n)
        .map(|_| {
            let o = scene.min + (scene.max - scene.min) * glam::Vec3::new(next(), next(), next());
            let d = glam::Vec3::new(next() - 0.5, next() - 0.5, next() - 0.5);
            Ray::new(o, d, 0.0, f32::INFINITY)
        })
        .collect()
}

/// Every property of the module docs for one scene.
fn check_scene(scene: &str, triangles: usize) {
    let tris = load(scene);
    assert_eq!(tris.len(), triangles, "{scene}: PROVENANCE.md count");
    let boxes: Vec<Aabb> = tris.iter().map(|t| t.bounds()).collect();
    let scene_box = boxes.iter().fold(Aabb::EMPTY, |u, b| u.union(*b));
    let base = BuildConfig::default();
    let rays = sample_rays(&scene_box, RAYS);

    // Tree-independent lower bounds C_T + C_I·Σ p(triangle box), per metric.
    let lower = Heuristic::ALL.map(|h| {
        base.ct
            + base.ci
                * boxes
                    .par_iter()
                    .map(|b| p_ref(h, b, &scene_box))
                    .sum::<f64>()
    });

    for split in [BINNED, SplitSearch::Sweep] {
        for heuristic in [Heuristic::Sah, Heuristic::Siroh] {
            let what = format!("{scene} {heuristic} {split}");
            let cfg = BuildConfig {
                heuristic,
                split,
                ..base
            };
            let bvh = build_triangles(&tris, &cfg).unwrap_or_else(|e| panic!("{what}: {e}"));
            bvh.validate(&boxes)
                .unwrap_or_else(|e| panic!("{what}: invalid tree: {e}"));
            assert_eq!(bvh.scene, scene_box, "{what}: root box is the scene box");
            assert!(
                matches!(bvh.nodes[0].kind, NodeKind::Inner { .. }),
                "{what}: root is a leaf"
            );

            // Leaf sizes within bounds; the statistics' histogram agrees.
            let mut hist = vec![0usize; cfg.max_leaf as usize + 1];
            for n in &bvh.nodes {
                if let NodeKind::Leaf { count, .. } = n.kind {
                    assert!(
                        (1..=cfg.max_leaf).contains(&count),
                        "{what}: leaf of {count} outside 1..={}",
                        cfg.max_leaf
                    );
                    hist[count as usize] += 1;
                }
            }
            let leaves: usize = hist.iter().sum();
            let in_leaves: usize = hist.iter().enumerate().map(|(k, c)| k * c).sum();
            assert_eq!(in_leaves, tris.len(), "{what}: triangles in leaves");
            assert_eq!(bvh.nodes.len(), 2 * leaves - 1, "{what}: binary tree");

            // Determinism.
            let again = build_triangles(&tris, &cfg).unwrap_or_else(|e| panic!("{what}: {e}"));
            assert!(
                again.nodes == bvh.nodes && again.prim_order == bvh.prim_order,
                "{what}: a second build gives a different tree"
            );

            // Costs: finite, above the lower bound, own metric far below the single leaf.
            let costs = Heuristic::ALL.map(|h| {
                if split == BINNED || h != Heuristic::Exact {
                    bvh.cost(h, &base)
                } else {
                    f64::NAN // the exact pricing of every tree would double this test's time
                }
            });
            for (k, h) in Heuristic::ALL.into_iter().enumerate() {
                if costs[k].is_nan() {
                    continue;
                }
                // p_exact is within 1e-4 of the true (monotone) probability.
                let slack = if h == Heuristic::Exact { 1e-3 } else { 1e-9 };
                assert!(costs[k].is_finite(), "{what}: {h} cost {}", costs[k]);
                assert!(
                    costs[k] >= lower[k] * (1.0 - slack),
                    "{what}: {h} cost {} below the lower bound {}",
                    costs[k],
                    lower[k]
                );
            }
            let own = costs[Heuristic::ALL.iter().position(|&h| h == heuristic).unwrap()];
            let single_leaf = tris.len() as f64 * base.ci;
            assert!(
                own < 1e-2 * single_leaf,
                "{what}: own cost {own} not far below the single-leaf cost {single_leaf}"
            );
            let show = |c: f64| {
                if c.is_nan() {
                    "-".to_string()
                } else {
                    format!("{c:.4}")
                }
            };
            eprintln!(
                "{what}: {} nodes, cost sah {} siroh {} exact {} (lower bounds {:.4} {:.4} {:.4})",
                bvh.nodes.len(),
                show(costs[0]),
                show(costs[1]),
                show(costs[2]),
                lower[0],
                lower[1],
                lower[2]
            );

            // The statistics' costs equal a recomputation with the reference functions.
            if split == BINNED {
                let st = bvh.stats(&base);
                assert_eq!((st.nodes, st.leaves), (bvh.nodes.len(), leaves), "{what}");
                let mut want_hist = hist.clone();
                while want_hist.last() == Some(&0) {
                    want_hist.pop();
                }
                assert_eq!(st.leaf_size_histogram, want_hist, "{what}: histogram");
                let reported = [st.sah_cost, st.siroh_cost, st.exact_cost];
                for (k, h) in Heuristic::ALL.into_iter().enumerate() {
                    let want = cost_ref(&bvh, h, &base);
                    let tol = if h == Heuristic::Siroh { 1e-9 } else { 1e-12 };
                    assert!(
                        rel(reported[k], want) <= tol,
                        "{what}: stats {h} cost {} vs recomputed {want}",
                        reported[k]
                    );
                    assert!(
                        rel(costs[k], want) <= tol,
                        "{what}: Bvh::cost {h} {} vs recomputed {want}",
                        costs[k]
                    );
                }
            }

            // CPU traversal against the f64 brute force.
            let flat = bvh.flatten(&tris);
            let indexed = triangles_of(&flat);
            let res = trace_closest_all(&flat, &rays);
            let brute: Vec<_> = rays
                .par_iter()
                .map(|r| brute_closest_f64(&indexed, r))
                .collect();
            for ((r, ray), bf) in res.iter().zip(&rays).zip(&brute) {
                if bf.prim_id != r.hit.prim_id {
                    assert!(
                        bf.prim_id != NO_HIT && r.hit.prim_id != NO_HIT,
                        "{what}: {ray:?}: {r:?} vs {bf:?}"
                    );
                    assert!(
                        (bf.t - r.hit.t as f64).abs() <= 1e-5 * bf.t,
                        "{what}: {ray:?}: {r:?} vs {bf:?}"
                    );
                }
            }
        }
    }
}

#[test]
fn sibenik_trees_keep_the_builder_properties() {
    check_scene("sibenik", 75_284);
}

#[test]
fn sponza_trees_keep_the_builder_properties() {
    check_scene("sponza", 66_450);
}

#[test]
fn conference_trees_keep_the_builder_properties() {
    check_scene("conference", 331_179);
}
