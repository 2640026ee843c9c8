//! The compressed 8-wide trees (issue 18) on the real scenes (through `$SIROH_SCENE_DIR`) and the
//! forest: per scene, the SAH and SIROH sweep trees collapsed to 8 wide with leaves of ≤ 3 and
//! compressed are valid (every decoded child box contains its subtree's triangles), take at most
//! 0.6× the binary layout's node bytes per triangle, and their CPU traversal
//! ([`siroh::trace::cwbvh`]) finds the binary traversal's hits on every distribution (primary,
//! shadow, AO, diffuse, interior, exterior) of two frames at 48×48: for closest hits the same t
//! bits and primitive on at least 99.5 % of the rays, and on every ray the same primitive or an
//! equal-t tie within `siroh validate`'s relative tolerance (1e-5): the f32 watertight test's t is
//! off the exact t by a few ulps, so where two triangles' t are that close a box whose f32 entry
//! distance rounds past the best t found so far is culled in one visiting order and not in
//! another (ties at most 0.5 % of the rays); for any hits, hit or not.

use siroh::agreement::{compare, DEFAULT_REL_TOL};
use siroh::bvh::{collapse, BuildConfig, Heuristic, SplitSearch};
use siroh::cwbvh::{compressed_config, CwBvh};
use siroh::frame::{self, FrameSpec};
use siroh::rays::RayKind;
use siroh::scene::{self, LoadOptions};
use siroh::trace::cwbvh::trace_cw_all;
use siroh::trace::{trace_any_all, trace_closest_all};

fn check(name: &str) {
    let scene = scene::load(name, None, LoadOptions::default()).unwrap_or_else(|e| panic!("{e}"));
    let bounds = scene.bounds();
    let boxes = scene.boxes();
    for h in [Heuristic::Sah, Heuristic::Siroh] {
        let cfg = BuildConfig {
            heuristic: h,
            split: SplitSearch::Sweep,
            ..BuildConfig::default()
        };
        let bin = siroh::bvh::build(&boxes, &cfg).unwrap();
        let flat = bin.flatten(&scene.triangles);
        let wide = collapse(&bin, 8, &compressed_config(&cfg)).unwrap();
        wide.validate(&boxes).unwrap();
        let cw = CwBvh::new(&wide, &scene.triangles).unwrap();
        cw.validate().unwrap_or_else(|e| panic!("{name} {h}: {e}"));
        let s = cw.stats(1.0, 1.0, false);
        let binary_bytes = (flat.nodes.len() * 64) as f64 / scene.triangles.len() as f64;
        assert!(
            s.node_bytes_per_triangle <= 0.6 * binary_bytes,
            "{name} {h}: {} against {binary_bytes} bytes per triangle",
            s.node_bytes_per_triangle
        );
        let (mut checked, mut ties, mut exact, mut closest) = (0, 0, 0, 0);
        for f in 0..2 {
            let spec = FrameSpec {
                frame: f * 7,
                frames: 16,
                width: 48,
                height: 48,
            };
            let primary = frame::primary(&scene, &spec);
            let hits: Vec<_> = trace_closest_all(&flat, &primary)
                .iter()
                .map(|r| r.hit)
                .collect();
            for kind in RayKind::ALL {
                let rays = frame::generate(kind, &scene, &bounds, &spec, &primary, &hits, 2).rays;
                let any = kind.any_hit();
                let a = if any {
                    trace_any_all(&flat, &rays)
                } else {
                    trace_closest_all(&flat, &rays)
                };
                let b = trace_cw_all(&cw, &rays, any);
                for (i, (x, y)) in a.iter().zip(&b).enumerate() {
                    assert_eq!(y.result.flags, 0, "{name} {h} {kind} ray {i}: overflow");
                    if any {
                        assert_eq!(x.is_hit(), y.result.is_hit(), "{name} {h} {kind} ray {i}");
                    }
                }
                if !any {
                    let ha: Vec<_> = a.iter().map(|r| r.hit).collect();
                    let hb: Vec<_> = b.iter().map(|r| r.result.hit).collect();
                    let g = compare(&ha, &hb, DEFAULT_REL_TOL);
                    assert_eq!(g.mismatches, 0, "{name} {h} {kind}: {g:?}");
                    ties += g.ties;
                    exact += ha
                        .iter()
                        .zip(&hb)
                        .filter(|(p, q)| p.prim_id == q.prim_id && p.t.to_bits() == q.t.to_bits())
                        .count();
                    closest += ha.len();
                }
                checked += rays.len();
            }
        }
        assert!(
            checked > 6 * 2 * 48 * 48 / 2,
            "{name} {h}: only {checked} rays"
        );
        assert!(
            ties * 200 <= checked,
            "{name} {h}: {ties} ties in {checked} rays"
        );
        assert!(
            exact * 1000 >= closest * 995,
            "{name} {h}: only {exact} of {closest} closest hits bit-identical"
        );
    }
}

#[test]
fn sibenik_compressed_trees_find_the_binary_hits() {
    check("sibenik");
}

#[test]
fn sponza_compressed_trees_find_the_binary_hits() {
    check("sponza");
}

#[test]
fn conference_compressed_trees_find_the_binary_hits() {
    check("conference");
}

#[test]
fn forest_compressed_trees_find_the_binary_hits() {
    check("forest");
}
