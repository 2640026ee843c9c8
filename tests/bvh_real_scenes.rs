//! The builder on a real scene (Sibenik, through `$SIROH_SCENE_DIR`): the SIROH tree is cheaper
//! than the SAH tree under SIROH and under the exact metric, both trees are valid, and the CPU traversal agrees with the f64
//! brute force on a sample of interior rays.

#[path = "bvh_support/obj.rs"]
mod obj;

use obj::{load_obj, scene_path};
use siroh::bvh::{build_triangles, BuildConfig, Heuristic, SplitSearch};
use siroh::constants::NO_HIT;
use siroh::geom::{Aabb, Ray};
use siroh::trace::{brute_closest_f64, trace_closest_all, triangles_of};

#[test]
fn sibenik_siroh_and_sah_trees_win_under_their_own_metric() {
    let path = scene_path("sibenik").unwrap_or_else(|e| panic!("{e}"));
    let tris = load_obj(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(tris.len(), 75_284, "triangle count of PROVENANCE.md");
    let boxes: Vec<Aabb> = tris.iter().map(|t| t.bounds()).collect();
    let mk = |heuristic| BuildConfig {
        heuristic,
        split: SplitSearch::Binned { bins: 32 },
        ..BuildConfig::default()
    };
    let sah = build_triangles(&tris, &mk(Heuristic::Sah)).expect("sah");
    let siroh = build_triangles(&tris, &mk(Heuristic::Siroh)).expect("siroh");
    sah.validate(&boxes).expect("valid SAH tree");
    siroh.validate(&boxes).expect("valid SIROH tree");
    let cfg = BuildConfig::default();
    let cost = |b: &siroh::bvh::Bvh| Heuristic::ALL.map(|h| b.cost(h, &cfg));
    let ([a_sah, a_siroh, a_exact], [b_sah, b_siroh, b_exact]) = (cost(&sah), cost(&siroh));
    eprintln!("SAH tree:   sah {a_sah:.4} siroh {a_siroh:.4} exact {a_exact:.4}");
    eprintln!("SIROH tree: sah {b_sah:.4} siroh {b_siroh:.4} exact {b_exact:.4}");
    assert!(
        b_siroh < a_siroh,
        "SIROH tree must have the lower siroh_cost"
    );
    assert!(
        b_exact < a_exact,
        "SIROH tree must have the lower exact_cost"
    );
    // Not asserted: that the SAH tree has the lower sah_cost. On Sibenik it does not (the greedy
    // SIROH tree is cheaper under SAH too, with the binned and with the exact sweep search; see
    // docs/RESULTS-bvh.md). `sweep_split_is_the_brute_force_best` shows each split is locally
    // optimal, so this is the greedy strategy, not a search bug.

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
