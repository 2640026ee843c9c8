//! Builder and metric tests.

use std::path::PathBuf;

use glam::{DVec3, Vec3};

use super::testutil::{random_triangles, scaled, Rng};
use super::*;
use crate::geom::{Aabb, Triangle};

fn reference_dir() -> PathBuf {
    if let Ok(d) = std::env::var("SIROH_REFERENCE_DIR") {
        return PathBuf::from(d);
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/reference")
}

fn v3(v: &serde_json::Value) -> DVec3 {
    let a: Vec<f64> = v
        .as_array()
        .expect("vector")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect();
    DVec3::new(a[0], a[1], a[2])
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

#[test]
fn metrics_match_reference_vectors() {
    let path = reference_dir().join("metric_vectors.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "reference vectors not found at {} ({e}); set SIROH_REFERENCE_DIR",
            path.display()
        )
    });
    let json: serde_json::Value = serde_json::from_str(&text).expect("valid JSON");
    let cases = json["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 46, "expected the 46 reference cases");
    let mut worst = [0.0f64; 3];
    for c in cases {
        let s = Box3::new(v3(&c["scene_lo"]), v3(&c["scene_hi"]));
        let n = Box3::new(v3(&c["node_lo"]), v3(&c["node_hi"]));
        let note = c["note"].as_str().unwrap_or("");
        let want = ["p_sah", "p_siroh", "p_exact"].map(|k| c[k].as_f64().expect(k));
        let got = [p_sah(&n, &s), p_siroh(&n, &s), p_exact(&n, &s)];
        let tol = [1e-12, 1e-12, 1e-4];
        for k in 0..3 {
            let e = rel(got[k], want[k]);
            worst[k] = worst[k].max(e);
            assert!(
                e <= tol[k],
                "{note}: metric {k} got {} want {} (rel {e:.2e})",
                got[k],
                want[k]
            );
        }
    }
    eprintln!(
        "worst relative error: sah {:.1e} siroh {:.1e} exact {:.1e}",
        worst[0], worst[1], worst[2]
    );
}

/// Tiny nodes touching the scene boundary, thin faces and needles: the reference values were made
/// by `tests/data/exact_extra.py` (the closed form in 60-digit mpmath, independent of this code).
#[test]
fn exact_metric_hard_cases() {
    let unit = Box3::new(DVec3::ZERO, DVec3::ONE);
    let b = |lo: [f64; 3], hi: [f64; 3]| Box3::new(DVec3::from(lo), DVec3::from(hi));
    let mut worst = 0.0f64;
    for (node, want, note) in EXTRA_CASES {
        let n = b(node.0, node.1);
        let got = p_exact(&n, &unit);
        let e = rel(got, *want);
        worst = worst.max(e);
        assert!(e <= 1e-4, "{note}: got {got} want {want} (rel {e:.2e})");
    }
    eprintln!("hard cases: worst relative error of p_exact {worst:.1e}");
}

include!("../../tests/data/exact_extra.rs");

/// Anisotropic (1e3:1 and 1:1e3) and flat scenes: `tests/data/metric_vectors_anisotropic.json`,
/// made by `scripts/metric_vectors_anisotropic.py` (the closed form in 100-digit mpmath,
/// independent of this code; flat scenes widened to the documented minimum thickness there too).
#[test]
fn exact_metric_matches_anisotropic_reference_vectors() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/metric_vectors_anisotropic.json");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    let json: serde_json::Value = serde_json::from_str(&text).expect("valid JSON");
    let cases = json["cases"].as_array().expect("cases");
    assert!(
        cases.len() >= 350,
        "expected the anisotropic reference cases"
    );
    let mut worst = (0.0f64, "");
    let mut failed = Vec::new();
    for c in cases {
        let s = Box3::new(v3(&c["scene_lo"]), v3(&c["scene_hi"]));
        let n = Box3::new(v3(&c["node_lo"]), v3(&c["node_hi"]));
        let note = c["note"].as_str().unwrap_or("");
        let want = c["p_exact"].as_f64().expect("p_exact");
        let got = p_exact(&n, &s);
        let e = rel(got, want);
        if e > worst.0 {
            worst = (e, note);
        }
        if e.is_nan() || e > 1e-4 {
            failed.push(format!("{note}: got {got} want {want} (rel {e:.2e})"));
        }
    }
    eprintln!(
        "anisotropic cases: worst relative error of p_exact {:.1e} ({})",
        worst.0, worst.1
    );
    assert!(
        failed.is_empty(),
        "{} cases over 1e-4:\n{}",
        failed.len(),
        failed.join("\n")
    );
}

#[test]
fn closed_form_and_quadrature_agree_on_moderate_nodes() {
    let mut rng = Rng::new(11);
    let s = Box3::new(DVec3::ZERO, DVec3::new(2.0, 1.0, 1.5));
    for _ in 0..50 {
        let a = DVec3::new(rng.f64() * 2.0, rng.f64(), rng.f64() * 1.5);
        let c = DVec3::new(rng.f64() * 2.0, rng.f64(), rng.f64() * 1.5);
        let n = Box3::new(a.min(c), a.max(c));
        for (ax, slab) in metric::slabs(&n, &s) {
            if slab.volume() <= 0.0 {
                continue;
            }
            let (closed, quad) = exact::slab_integral_both(&n, &slab, ax);
            assert!(
                (closed - quad).abs() <= 1e-5 * closed.abs() + 1e-14,
                "closed {closed} quad {quad}"
            );
        }
    }
}

/// Asserts `got` within 1e-5 of `want` (relative; `what` names the case), keeping the worst
/// difference and the count compared.
fn within_1e5(
    got: f64,
    want: f64,
    worst: &mut f64,
    compared: &mut usize,
    what: impl FnOnce(f64) -> String,
) {
    let e = rel(got, want);
    *worst = worst.max(e);
    *compared += 1;
    assert!(e <= 1e-5, "{}", what(e));
}

/// A node inside the scene box `[0, ext]`: on each axis an edge of 1e-3 … 1 of the scene's, placed
/// where `place(rng, axis, mode, edge, size)` says (`mode` uniform in [0, 1)): `Some(start)`,
/// clamped into the scene, or `None` for the whole axis.
fn node_toward_boundary(
    rng: &mut Rng,
    ext: DVec3,
    place: impl Fn(&mut Rng, usize, f64, f64, f64) -> Option<f64>,
) -> Box3 {
    let (mut lo, mut hi) = (DVec3::ZERO, DVec3::ZERO);
    for k in 0..3 {
        let e = ext[k];
        let size = e * 10f64.powf(-3.0 * rng.f64());
        let mode = rng.f64();
        match place(rng, k, mode, e, size) {
            None => (lo[k], hi[k]) = (0.0, e),
            Some(a) => {
                lo[k] = a.clamp(0.0, e - size);
                hi[k] = (lo[k] + size).min(e);
            }
        }
    }
    Box3::new(lo, hi)
}

/// Random anisotropic scenes (edges 1e-3 … 1e3) and nodes drawn toward the boundary (touching,
/// near, anywhere; sizes 1e-3 … 1 of each edge): wherever the closed form's rounding bound is
/// below 1e-9, the face quadrature agrees with it to 1e-5 (its design accuracy, 10× inside SPEC's
/// 1e-4).
#[test]
fn quadrature_matches_closed_form_on_random_anisotropic_boxes() {
    let mut rng = Rng::new(1212);
    let (mut compared, mut worst) = (0usize, 0.0f64);
    for _ in 0..1500 {
        let ext = DVec3::new(
            10f64.powf(6.0 * rng.f64() - 3.0),
            10f64.powf(6.0 * rng.f64() - 3.0),
            10f64.powf(6.0 * rng.f64() - 3.0),
        );
        let s = Box3::new(DVec3::ZERO, ext);
        let n = node_toward_boundary(&mut rng, ext, |rng, _, mode, e, size| {
            Some(if mode < 0.25 {
                0.0
            } else if mode < 0.5 {
                e - size
            } else if mode < 0.75 {
                size * 10f64.powf(4.0 * rng.f64() - 3.0)
            } else {
                rng.f64() * (e - size)
            })
        });
        for (ax, slab) in metric::slabs(&n, &s) {
            let bound = exact::closed_form_rel_bound(&n, &slab, ax);
            if slab.volume() <= 0.0 || bound.is_nan() || bound > 1e-9 {
                continue;
            }
            let (closed, quad) = exact::slab_integral_both(&n, &slab, ax);
            within_1e5(quad, closed, &mut worst, &mut compared, |e| {
                format!(
                    "scene {ext:?} node {n:?} axis {ax}: closed {closed} quad {quad} (rel {e:.1e})"
                )
            });
        }
    }
    eprintln!("{compared} slabs compared, worst relative difference {worst:.1e}");
    assert!(compared >= 700, "only {compared} slabs compared");
}

/// The split by depth (`exact::face_integrals` step 2: the depth part minus the `h = 0` part)
/// against the whole-irradiance face quadrature, on the scenes it exists for — flat (one edge
/// 1e-6 … 1e-3 of the others), long (one edge 1e2 … 1e4 times the others) and random — with nodes
/// spanning the thin axes, touching the boundary, or anywhere, on the slabs the closed form
/// (step 1) rejects: wherever the split is accepted it agrees to 1e-5 (measured: 5.2e-7 at
/// worst), and it is accepted on 91 of 597 such slabs of flat scenes and 305 of 804 of long ones
/// (its faces must be at least 1e-4 of the slab's lateral extent and the slab at least as deep
/// as the face is wide).
#[test]
fn split_by_depth_matches_the_face_quadrature() {
    let mut rng = Rng::new(4242);
    let (mut compared, mut worst, mut slabs) = (0usize, 0.0f64, 0usize);
    let mut per_kind = [[0usize; 2]; 3];
    for case in 0..900 {
        let kind = case % 3;
        let mut ext = DVec3::splat(1.0);
        let thin = (rng.f64() * 3.0) as usize % 3;
        for k in 0..3 {
            ext[k] = 10f64.powf(2.0 * rng.f64() - 1.0);
        }
        match kind {
            0 => ext[thin] *= 10f64.powf(-3.0 - 3.0 * rng.f64()),
            1 => ext[thin] *= 10f64.powf(2.0 + 2.0 * rng.f64()),
            _ => {}
        }
        let s = Box3::new(DVec3::ZERO, ext);
        let n = node_toward_boundary(&mut rng, ext, |rng, k, mode, e, size| {
            if (kind == 0 && k == thin) || mode < 0.1 {
                None
            } else if mode < 0.35 {
                Some(0.0)
            } else if mode < 0.6 {
                Some(e - size)
            } else {
                Some(rng.f64() * (e - size))
            }
        });
        for (ax, slab) in metric::slabs(&n, &s) {
            if slab.volume() <= 0.0 {
                continue;
            }
            // The slabs the closed form (step 1) leaves to the other steps.
            let bound = exact::closed_form_rel_bound(&n, &slab, ax);
            if bound <= exact::CLOSED_FORM_MAX_REL_ERR {
                continue;
            }
            slabs += 1;
            per_kind[kind][0] += 1;
            let (split, quad) = exact::split_and_quadrature(&n, &slab, ax);
            let Some(v) = split else { continue };
            per_kind[kind][1] += 1;
            within_1e5(v, quad, &mut worst, &mut compared, |e| {
                format!(
                    "scene {ext:?} node {n:?} axis {ax}: split {v} quadrature {quad} (rel {e:.1e})"
                )
            });
        }
    }
    eprintln!("closed form rejected / split accepted, flat, long, other scenes: {per_kind:?}");
    eprintln!(
        "split accepted on {compared} of {slabs} slabs the closed form rejects, worst relative difference {worst:.1e}"
    );
    assert!(
        per_kind[0][1] >= 60 && per_kind[1][1] >= 200,
        "split accepted on too few slabs the closed form rejects: {per_kind:?}"
    );
}

/// Nodes of flat and long scenes (the faces the split by depth exists for: a row of quads in
/// z = 0 at its widened thickness, a row of cubes, a flat grid) against the closed form in 80-digit
/// arithmetic by the independent oracle (`../shared/reference/metrics.py`, `p_exact_closed`,
/// evaluated 2026-12-23 for these boxes): within 1e-6 relative, with and without the expansion.
#[test]
fn exact_metric_on_flat_and_long_scenes_matches_the_oracle() {
    let b = |lo: [f64; 3], hi: [f64; 3]| Box3::new(DVec3::from(lo), DVec3::from(hi));
    let t = 1.25e-3;
    let row = b([0.0, 0.0, -t], [2500.0, 1.0, t]);
    let bar = b([0.0; 3], [1998.9, 1.0, 1.0]);
    let grid = b([0.0, 0.0, -5e-5], [100.0, 100.0, 5e-5]);
    let cases = [
        (row, b([0.0, 0.0, -t], [1.0, 1.0, t]), 0.0004011435672146013),
        (
            row,
            b([1200.0, 0.0, -t], [1201.0, 1.0, t]),
            0.0004022870705415381,
        ),
        (
            row,
            b([600.0, 0.0, -t], [1900.0, 1.0, t]),
            0.5200022869328584,
        ),
        (
            row,
            b([10.0, 0.0, -t], [11.0, 1.0, t]),
            0.0004022792150095272,
        ),
        (
            bar,
            b([1000.0, 0.0, 0.0], [1000.9, 1.0, 1.0]),
            0.0006868986392610629,
        ),
        (
            bar,
            b([1000.0, 0.2, 0.0], [1000.9, 0.7, 1.0]),
            0.0004374671814837668,
        ),
        (
            grid,
            b([40.0, 60.0, -5e-5], [41.0, 61.0, 5e-5]),
            0.0001000916211890626,
        ),
        (
            grid,
            b([0.0, 0.0, -5e-5], [1.0, 100.0, 5e-5]),
            0.010002313686378557,
        ),
    ];
    for (s, n, want) in cases {
        for (how, got) in [
            ("p_exact", metric::p_exact(&n, &s)),
            ("unexpanded", metric::p_exact_unexpanded(&n, &s)),
        ] {
            assert!(
                rel(got, want) <= 1e-6,
                "{how}: scene {s:?} node {n:?}: {got} against the oracle's {want} (rel {:.1e})",
                rel(got, want)
            );
        }
    }
}

#[test]
fn exact_metric_matches_monte_carlo() {
    // Origins uniform in S, directions uniform; a one-sided infinite ray visits N when it meets it
    // at t >= 0 (an origin inside N counts).
    let mut rng = Rng::new(2009);
    let s = Box3::new(DVec3::ZERO, DVec3::new(2.0, 1.0, 1.0));
    let rays = 200_000;
    for case in 0..6 {
        let a = DVec3::new(rng.f64() * 2.0, rng.f64(), rng.f64());
        let c = DVec3::new(rng.f64() * 2.0, rng.f64(), rng.f64());
        let n = Box3::new(a.min(c), a.max(c));
        let mut hits = 0u64;
        for _ in 0..rays {
            let o = s.lo + DVec3::new(rng.f64(), rng.f64(), rng.f64()) * (s.hi - s.lo);
            let z = 2.0 * rng.f64() - 1.0;
            let phi = 2.0 * std::f64::consts::PI * rng.f64();
            let r = (1.0 - z * z).sqrt();
            let d = DVec3::new(r * phi.cos(), r * phi.sin(), z);
            let mut t0 = 0.0f64;
            let mut t1 = f64::INFINITY;
            for k in 0..3 {
                let inv = 1.0 / d[k];
                let (ta, tb) = ((n.lo[k] - o[k]) * inv, (n.hi[k] - o[k]) * inv);
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
            if t0 <= t1 {
                hits += 1;
            }
        }
        let p_mc = hits as f64 / rays as f64;
        let sigma = (p_mc * (1.0 - p_mc) / rays as f64).sqrt();
        let p = p_exact(&n, &s);
        assert!(
            (p - p_mc).abs() <= 4.0 * sigma + 1e-6,
            "case {case}: exact {p} MC {p_mc} ± {sigma}"
        );
    }
}

#[test]
fn degenerate_metric_inputs_are_finite() {
    let unit = Box3::new(DVec3::ZERO, DVec3::ONE);
    let flat = Box3::new(DVec3::ZERO, DVec3::new(1.0, 0.0, 1.0));
    let point = Box3::new(DVec3::splat(3.0), DVec3::splat(3.0));
    let cases = [
        (unit, unit, "node == scene"),
        (flat, flat, "flat scene, node == scene"),
        (
            Box3::new(DVec3::ZERO, DVec3::new(0.5, 0.0, 0.5)),
            flat,
            "flat scene",
        ),
        (point, point, "point scene"),
        (
            Box3::new(DVec3::splat(0.5), DVec3::splat(0.5)),
            unit,
            "point node",
        ),
        (
            Box3::new(DVec3::new(0.2, 0.5, 0.0), DVec3::new(0.2, 0.5, 1.0)),
            unit,
            "segment node",
        ),
        (
            Box3::new(DVec3::new(0.0, 0.0, 0.0), DVec3::new(1.0, 1.0, 0.0)),
            unit,
            "face node on the boundary",
        ),
        (
            Box3::new(DVec3::splat(-1.0), DVec3::splat(2.0)),
            unit,
            "node larger than scene",
        ),
        (
            Box3::new(DVec3::splat(f64::NAN), DVec3::splat(1.0)),
            unit,
            "NaN node",
        ),
        (
            Box3::new(DVec3::ZERO, DVec3::splat(f64::INFINITY)),
            unit,
            "infinite node",
        ),
    ];
    for (n, s, note) in cases {
        for p in [p_sah(&n, &s), p_siroh(&n, &s), p_exact(&n, &s)] {
            assert!(p.is_finite() && (0.0..=1.0).contains(&p), "{note}: {p}");
        }
    }
    assert_eq!(p_exact(&unit, &unit), 1.0);
    assert_eq!(p_siroh(&flat, &flat), 1.0);
    assert_eq!(p_sah(&point, &point), 1.0);
    // A zero-thickness node inside a thick scene is still visited (its faces have area).
    let sheet = Box3::new(DVec3::new(0.2, 0.5, 0.2), DVec3::new(0.8, 0.5, 0.8));
    let (pe, ps) = (p_exact(&sheet, &unit), p_siroh(&sheet, &unit));
    assert!(pe > 0.09 && ps > 0.09, "sheet: exact {pe} siroh {ps}");
}

#[test]
fn names_parse_and_print() {
    for h in Heuristic::ALL {
        assert_eq!(h.to_string().parse::<Heuristic>(), Ok(h));
    }
    assert_eq!("SIROH".parse::<Heuristic>(), Ok(Heuristic::Siroh));
    assert!(matches!(
        "sahh".parse::<Heuristic>(),
        Err(BvhError::UnknownHeuristic(s)) if s == "sahh"
    ));
    assert_eq!("sweep".parse::<SplitSearch>(), Ok(SplitSearch::Sweep));
    assert_eq!(
        "binned".parse::<SplitSearch>(),
        Ok(SplitSearch::Binned { bins: DEFAULT_BINS })
    );
    assert_eq!(SplitSearch::Binned { bins: 8 }.to_string(), "binned");
    assert!("bins".parse::<SplitSearch>().is_err());
}

/// Every metric × split search (binned with the default and with 8 bins).
pub(crate) fn all_configs() -> Vec<BuildConfig> {
    let mut v = Vec::new();
    for heuristic in Heuristic::ALL {
        for split in [
            SplitSearch::Sweep,
            SplitSearch::Binned { bins: DEFAULT_BINS },
            SplitSearch::Binned { bins: 8 },
        ] {
            v.push(BuildConfig {
                heuristic,
                split,
                ..BuildConfig::default()
            });
        }
    }
    v
}

fn boxes_of(tris: &[Triangle]) -> Vec<Aabb> {
    tris.iter().map(Triangle::bounds).collect()
}

/// Named test scenes: random, one triangle, identical copies, flat, far from the origin.
pub(crate) fn test_scenes() -> Vec<(&'static str, Vec<Triangle>)> {
    let mut rng = Rng::new(7);
    let unit = Aabb::new(Vec3::ZERO, Vec3::new(4.0, 2.0, 3.0));
    let random = random_triangles(&mut rng, 600, &unit, 0.3);
    let one = vec![Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y)];
    let same = vec![Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y); 40];
    let flat: Vec<Triangle> = scaled(
        random_triangles(&mut rng, 300, &unit, 0.3),
        Vec3::new(1.0, 1.0, 0.0),
    );
    let far_box = Aabb::new(
        Vec3::splat(1.0e7),
        Vec3::splat(1.0e7) + Vec3::new(4000.0, 2000.0, 3000.0),
    );
    let huge = random_triangles(&mut rng, 300, &far_box, 300.0);
    vec![
        ("random", random),
        ("one triangle", one),
        ("identical", same),
        ("flat", flat),
        ("huge coordinates", huge),
    ]
}

#[test]
fn every_builder_gives_valid_trees_on_every_scene() {
    for (name, tris) in test_scenes() {
        let boxes = boxes_of(&tris);
        for cfg in all_configs() {
            let bvh = build(&boxes, &cfg).unwrap_or_else(|e| panic!("{name}: {e}"));
            bvh.validate(&boxes)
                .unwrap_or_else(|e| panic!("{name} {} {}: {e}", cfg.heuristic, cfg.split));
            let st = bvh.stats(&cfg);
            assert_eq!(st.nodes, 2 * st.leaves - 1, "{name}: binary tree");
            assert!(st.max_depth <= cfg.max_depth);
            assert_eq!(
                st.leaf_size_histogram
                    .iter()
                    .enumerate()
                    .map(|(k, c)| k * c)
                    .sum::<usize>(),
                tris.len()
            );
            assert!(
                st.leaf_size_histogram.len() <= cfg.max_leaf as usize + 1,
                "{name}: leaf too big"
            );
            for c in [st.sah_cost, st.siroh_cost, st.exact_cost] {
                assert!(
                    c.is_finite() && c > 0.0,
                    "{name} {}: cost {c}",
                    cfg.heuristic
                );
            }
            let flat = bvh.flatten(&tris);
            check_flat(&flat, tris.len());
        }
    }
}

/// Every triangle reachable exactly once from node 0; each inner node reached once; child boxes
/// consistent with the leaves below.
pub(crate) fn check_flat(flat: &crate::layout::FlatBvh, n_tris: usize) {
    use crate::layout::Child;
    assert_eq!(flat.triangles.len(), n_tris);
    let mut tri_seen = vec![0u32; n_tris];
    let mut node_seen = vec![0u32; flat.nodes.len()];
    let mut stack = vec![0u32];
    while let Some(i) = stack.pop() {
        node_seen[i as usize] += 1;
        let n = &flat.nodes[i as usize];
        for (child, b) in [(n.left(), n.left_box()), (n.right(), n.right_box())] {
            match child {
                Child::Inner(c) => {
                    let cn = &flat.nodes[c as usize];
                    assert_eq!(b, cn.left_box().union(cn.right_box()), "node {c} box");
                    stack.push(c);
                }
                Child::Leaf { first, count } => {
                    let mut u = Aabb::EMPTY;
                    for k in first..first + count {
                        let t = &flat.triangles[k as usize];
                        tri_seen[t.prim_id as usize] += 1;
                        u = u.union(Aabb::from_points(&[t.v0.into(), t.v1.into(), t.v2.into()]));
                    }
                    assert_eq!(b, u, "leaf box at {first}");
                }
            }
        }
    }
    assert!(
        tri_seen.iter().all(|&c| c == 1),
        "every triangle exactly once"
    );
    assert!(node_seen.iter().all(|&c| c == 1), "every node exactly once");
}

/// The extreme bin counts the configuration accepts (2 and 3, 255 and 256: the bins' compacted
/// index is a byte) give valid trees under SAH and SIROH on every test scene, and split the
/// larger ones.
#[test]
fn extreme_bin_counts_give_valid_trees() {
    for (name, tris) in test_scenes() {
        let boxes = boxes_of(&tris);
        for heuristic in [Heuristic::Sah, Heuristic::Siroh] {
            for bins in [2, 3, 255, 256] {
                let cfg = BuildConfig {
                    heuristic,
                    split: SplitSearch::Binned { bins },
                    ..BuildConfig::default()
                };
                let bvh = build(&boxes, &cfg)
                    .unwrap_or_else(|e| panic!("{name} {heuristic} {bins}: {e}"));
                bvh.validate(&boxes)
                    .unwrap_or_else(|e| panic!("{name} {heuristic} {bins} bins: {e}"));
                if tris.len() >= 300 && name != "identical" {
                    assert!(bvh.nodes.len() > 1, "{name} {heuristic} {bins}: no split");
                }
            }
        }
    }
}

#[test]
fn one_leaf_tree_flattens_to_one_node_with_empty_right() {
    let tris = vec![Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y)];
    let bvh = build_triangles(&tris, &BuildConfig::default()).expect("build");
    let flat = bvh.flatten(&tris);
    assert_eq!(flat.nodes.len(), 1);
    let n = flat.nodes[0];
    assert_eq!(n.left(), crate::layout::Child::Leaf { first: 0, count: 1 });
    assert_eq!(n.right(), crate::layout::Child::Leaf { first: 0, count: 0 });
    assert!(n.right_box().is_empty());
}

#[test]
fn depth_cap_holds_on_pathological_input() {
    // Nested triangles growing by 1.5×: SAH keeps cutting a few of the largest off the top, so
    // with single-primitive leaves the natural tree is ~30 deep for 120 triangles. A cap of 12 must
    // hold (median splits take over near it) and still give single-primitive leaves.
    let tris: Vec<Triangle> = (0..120)
        .map(|i| {
            let x = 1.5f32.powi(i);
            Triangle::new(Vec3::ZERO, Vec3::new(x, 0.0, 0.0), Vec3::new(0.0, x, 0.0))
        })
        .collect();
    let boxes = boxes_of(&tris);
    for mut cfg in all_configs() {
        cfg.max_leaf = 1;
        let natural = build(&boxes, &cfg).expect("build").stats(&cfg);
        cfg.max_depth = 12;
        let bvh = build(&boxes, &cfg).expect("build");
        bvh.validate(&boxes).expect("valid");
        let st = bvh.stats(&cfg);
        let name = format!("{} {}", cfg.heuristic, cfg.split);
        assert!(st.max_depth <= 12, "{name}: depth {}", st.max_depth);
        assert_eq!(
            st.leaf_size_histogram.len(),
            2,
            "{name}: single-primitive leaves"
        );
        if cfg.split == SplitSearch::Sweep {
            assert!(
                natural.max_depth > 20,
                "{name}: input not deep enough ({})",
                natural.max_depth
            );
        }
        assert!(natural.max_depth <= MAX_DEPTH);
    }
    assert_eq!(BuildConfig::default().max_depth, MAX_DEPTH);
}

#[test]
fn depth_cap_with_many_primitives_uses_median_splits() {
    let mut rng = Rng::new(5);
    let tris = random_triangles(&mut rng, 5000, &Aabb::new(Vec3::ZERO, Vec3::ONE), 0.02);
    let boxes = boxes_of(&tris);
    let cfg = BuildConfig {
        max_depth: 10,
        ..BuildConfig::default()
    };
    let bvh = build(&boxes, &cfg).expect("build");
    bvh.validate(&boxes).expect("valid");
    let st = bvh.stats(&cfg);
    assert!(st.max_depth <= 10);
    assert!(st.leaf_size_histogram.len() <= cfg.max_leaf as usize + 1);
}

#[test]
fn identical_centroids_terminate_with_small_leaves() {
    let tris = vec![Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y); 1000];
    let boxes = boxes_of(&tris);
    for cfg in all_configs() {
        let bvh = build(&boxes, &cfg).expect("build");
        bvh.validate(&boxes).expect("valid");
        let st = bvh.stats(&cfg);
        assert!(st.leaf_size_histogram.len() <= cfg.max_leaf as usize + 1);
        assert!(
            st.max_depth <= 10,
            "median splits stay balanced: {}",
            st.max_depth
        );
    }
}

#[test]
fn bad_input_is_a_clear_error() {
    let cfg = BuildConfig::default();
    assert_eq!(build(&[], &cfg).unwrap_err(), BvhError::Empty);
    let b = Aabb::new(Vec3::ZERO, Vec3::ONE);
    let nan = Aabb::new(Vec3::new(f32::NAN, 0.0, 0.0), Vec3::ONE);
    let err = build(&[b, nan], &cfg).unwrap_err();
    assert!(
        matches!(err, BvhError::BadPrimitive { index: 1, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("primitive 1"));
    // A box whose centre (min + max) / 2 overflows is a bad primitive too.
    let huge = Aabb::new(Vec3::splat(3e38), Vec3::splat(f32::MAX));
    let err = build(&[b, huge, b], &cfg).unwrap_err();
    assert!(
        matches!(err, BvhError::BadPrimitive { index: 1, .. }),
        "{err}"
    );
    let bad = BuildConfig { max_leaf: 0, ..cfg };
    assert!(matches!(
        build(&[b], &bad),
        Err(BvhError::InvalidConfig {
            field: "max_leaf",
            ..
        })
    ));
    let bad = BuildConfig {
        split: SplitSearch::Binned { bins: 1 },
        ..cfg
    };
    assert!(matches!(
        bad.check(),
        Err(BvhError::InvalidConfig { field: "bins", .. })
    ));
    let bad = BuildConfig {
        max_depth: 200,
        ..cfg
    };
    assert!(bad.check().is_err());
}

#[test]
fn each_tree_is_cheapest_under_its_own_metric_on_random_scene() {
    // Not guaranteed for greedy builders in general, but robust on this scene: a sanity check that
    // the metric actually steers the split search.
    let mut rng = Rng::new(3);
    let scene = Aabb::new(Vec3::ZERO, Vec3::new(10.0, 1.0, 6.0));
    let tris = random_triangles(&mut rng, 3000, &scene, 0.2);
    let boxes = boxes_of(&tris);
    let mk = |h| BuildConfig {
        heuristic: h,
        split: SplitSearch::Sweep,
        ..BuildConfig::default()
    };
    let sah = build(&boxes, &mk(Heuristic::Sah)).expect("sah");
    let siroh = build(&boxes, &mk(Heuristic::Siroh)).expect("siroh");
    let cfg = BuildConfig::default();
    let (a, b) = (sah.stats(&cfg), siroh.stats(&cfg));
    assert!(
        a.sah_cost < b.sah_cost,
        "SAH tree sah_cost {} vs {}",
        a.sah_cost,
        b.sah_cost
    );
    assert!(
        b.siroh_cost < a.siroh_cost,
        "SIROH tree siroh_cost {} vs {}",
        b.siroh_cost,
        a.siroh_cost
    );
}

#[test]
fn stats_serialise_with_spec_field_names() {
    let tris = test_scenes().swap_remove(0).1;
    let bvh = build_triangles(&tris, &BuildConfig::default()).expect("build");
    let v = serde_json::to_value(bvh.stats(&BuildConfig::default())).expect("json");
    for k in [
        "nodes",
        "leaves",
        "max_depth",
        "leaf_size_histogram",
        "sah_cost",
        "siroh_cost",
        "exact_cost",
        "build_ms",
    ] {
        assert!(v.get(k).is_some(), "missing {k}");
    }
}

#[test]
fn metric_fast_paths_match_the_reference_functions() {
    let mut rng = Rng::new(21);
    let scenes = [
        Aabb::new(Vec3::new(-20.1, -15.3, -8.5), Vec3::new(20.1, 15.3, 8.5)),
        Aabb::new(Vec3::ZERO, Vec3::new(4.0, 0.0, 3.0)),
        Aabb::new(
            Vec3::splat(1.0e7),
            Vec3::splat(1.0e7) + Vec3::new(30.0, 1.0, 7.0),
        ),
    ];
    for s in scenes {
        let (ms, mr) = (
            Metric::new(Heuristic::Sah, &s),
            Metric::new(Heuristic::Siroh, &s),
        );
        let sb = Box3::from(s);
        for _ in 0..2000 {
            let a = rng.in_box(&s);
            let b = rng.in_box(&s);
            let n = Aabb::new(a.min(b), a.max(b));
            let nb = Box3::from(n);
            let (f, r) = (ms.visit_probability(&n), p_sah(&nb, &sb));
            assert!((f - r).abs() <= 1e-12 * r.max(1e-300), "sah {f} vs {r}");
            let (f, r) = (mr.visit_probability(&n), p_siroh(&nb, &sb));
            assert!(
                (f - r).abs() <= 1e-12 * r.max(1e-300),
                "siroh {f} vs {r} for {n:?} in {s:?}"
            );
        }
    }
}

/// The split searches price a prefix or suffix of primitives or bins from prepared boxes joined
/// without divisions ([`metric::SirohBox`]); the result must be what `visit_probability` gives the
/// union box, bit for bit — in a plain, a flat (widened) and a far-off scene, with boxes touching
/// the scene boundary and tiny ones. So must the two-lane [`Metric::siroh_p2`].
#[test]
fn prepared_siroh_unions_equal_visit_probability_exactly() {
    let mut rng = Rng::new(77);
    let scenes = [
        Aabb::new(Vec3::new(-20.1, -15.3, -8.5), Vec3::new(20.1, 15.3, 8.5)),
        Aabb::new(Vec3::ZERO, Vec3::new(4.0, 0.0, 3.0)),
        Aabb::new(
            Vec3::splat(1.0e7),
            Vec3::splat(1.0e7) + Vec3::new(30.0, 1.0, 7.0),
        ),
    ];
    let mut checked = 0;
    for s in scenes {
        let m = Metric::new(Heuristic::Siroh, &s);
        for _ in 0..300 {
            let mut acc = metric::SirohBox::EMPTY;
            let mut acc_box = Aabb::EMPTY;
            for _ in 0..8 {
                let a = rng.in_box(&s);
                let b = match rng.next_u64() % 4 {
                    // Tiny box.
                    0 => a + Vec3::splat(1e-4 * rng.f32()),
                    // Touching the scene's upper corner.
                    1 => s.max,
                    _ => rng.in_box(&s),
                };
                let n = Aabb::new(a.min(b), a.max(b));
                let p = m.siroh_prepare(n.min.into(), n.max.into());
                let p_scalar = m.siroh_prepare_scalar(n.min.into(), n.max.into());
                assert_eq!(p, p_scalar, "prepared {n:?}");
                assert_eq!(
                    m.siroh_p(&p).to_bits(),
                    m.visit_probability(&n).to_bits(),
                    "{n:?} in {s:?}"
                );
                acc = acc.union(p);
                acc_box = acc_box.union(n);
                let (f, r) = (m.siroh_p(&acc), m.visit_probability(&acc_box));
                assert_eq!(f.to_bits(), r.to_bits(), "union {acc_box:?}: {f} vs {r}");
                // The two-lane pricing of a plane's sides gives the same bits.
                let (f2, p2) = m.siroh_p2(&acc, &p);
                assert_eq!(f2.to_bits(), f.to_bits(), "siroh_p2 {acc_box:?}");
                assert_eq!(p2.to_bits(), m.siroh_p(&p).to_bits(), "siroh_p2 {n:?}");
                assert!((0.0..=1.0).contains(&f), "{f}");
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 3 * 300 * 8);
}

/// The sweep's chosen split is the brute-force best (re-sorted, boxes recomputed from scratch) at
/// every inner node of the top levels, for every metric: the search is exact, so any difference
/// between metrics' trees comes from the greedy top-down strategy, not the search.
#[test]
fn sweep_split_is_the_brute_force_best() {
    let mut rng = Rng::new(99);
    let scene = Aabb::new(Vec3::ZERO, Vec3::new(6.0, 2.0, 3.0));
    let tris = random_triangles(&mut rng, 400, &scene, 0.6);
    for h in Heuristic::ALL {
        let cfg = BuildConfig {
            heuristic: h,
            split: SplitSearch::Sweep,
            ..BuildConfig::default()
        };
        let b = build_triangles(&tris, &cfg).expect("build");
        let m = Metric::new(h, &b.scene);
        let prims_under = |k: u32| {
            let mut out = Vec::new();
            let mut s = vec![k];
            while let Some(j) = s.pop() {
                match b.nodes[j as usize].kind {
                    NodeKind::Leaf { first, count } => out
                        .extend_from_slice(&b.prim_order[first as usize..(first + count) as usize]),
                    NodeKind::Inner { left, right } => s.extend([left, right]),
                }
            }
            out
        };
        let mut stack = vec![(0u32, 0)];
        while let Some((i, d)) = stack.pop() {
            let NodeKind::Inner { left, right } = b.nodes[i as usize].kind else {
                continue;
            };
            if d > 3 {
                continue;
            }
            let (l, r) = (&b.nodes[left as usize], &b.nodes[right as usize]);
            let chosen = m.visit_probability(&l.bounds) * prims_under(left).len() as f64
                + m.visit_probability(&r.bounds) * prims_under(right).len() as f64;
            let prims = prims_under(i);
            let mut best = f64::INFINITY;
            for ax in 0..3 {
                let mut p = prims.clone();
                p.sort_by(|&a, &c| {
                    tris[a as usize].center()[ax]
                        .total_cmp(&tris[c as usize].center()[ax])
                        .then(a.cmp(&c))
                });
                let n = p.len();
                for k in 1..n {
                    let lb = p[..k]
                        .iter()
                        .fold(Aabb::EMPTY, |a, &q| a.union(tris[q as usize].bounds()));
                    let rb = p[k..]
                        .iter()
                        .fold(Aabb::EMPTY, |a, &q| a.union(tris[q as usize].bounds()));
                    best = best.min(
                        m.visit_probability(&lb) * k as f64
                            + m.visit_probability(&rb) * (n - k) as f64,
                    );
                }
            }
            assert!(
                chosen <= best * (1.0 + 1e-12),
                "{h} node {i}: chosen {chosen} brute best {best}"
            );
            stack.extend([(left, d + 1), (right, d + 1)]);
        }
    }
}

/// The tree of `cfg` over `tris` built on a rayon pool of `threads` threads.
fn build_on(threads: usize, tris: &[Triangle], cfg: &BuildConfig) -> Bvh {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("rayon pool");
    pool.install(|| build_triangles(tris, cfg)).expect("build")
}

/// Whether every inner node's left child directly follows it and its right child follows the
/// left subtree: the preorder one task building the whole tree gives.
fn is_preorder(t: &Bvh) -> bool {
    // Returns the index after the subtree at `i`, or None.
    fn walk(t: &Bvh, i: u32) -> Option<u32> {
        match t.nodes[i as usize].kind {
            NodeKind::Leaf { .. } => Some(i + 1),
            NodeKind::Inner { left, right } => {
                if left != i + 1 {
                    return None;
                }
                let after_left = walk(t, left)?;
                if right != after_left {
                    return None;
                }
                walk(t, right)
            }
        }
    }
    walk(t, 0) == Some(t.nodes.len() as u32)
}

/// The parallel builder gives the same tree (nodes, layout, primitive order) for any number of
/// threads, in the preorder of one task: every metric and split search on scenes big enough that
/// subtrees are built as separate tasks (both sides ≥ 2048 primitives) and the root is binned on
/// several threads (≥ 65536 primitives), on random, clustered and identical triangles.
#[test]
fn builds_are_the_same_on_any_number_of_threads() {
    let mut rng = Rng::new(41);
    let unit = Aabb::new(Vec3::ZERO, Vec3::new(40.0, 10.0, 25.0));
    let big = random_triangles(&mut rng, 70_000, &unit, 0.4);
    // Clusters: many triangles sharing few centroid positions (ties on every axis).
    let clustered: Vec<Triangle> = (0..20_000)
        .map(|i| {
            let c = Vec3::new((i % 7) as f32, (i % 5) as f32, (i % 3) as f32);
            Triangle::new(c, c + Vec3::X * 0.5, c + Vec3::Y * 0.5)
        })
        .collect();
    let identical = vec![Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y); 9000];
    let small = random_triangles(&mut rng, 9000, &unit, 0.6);
    let mut cases: Vec<(&str, &[Triangle], BuildConfig)> = Vec::new();
    for h in [Heuristic::Sah, Heuristic::Siroh] {
        for split in [
            SplitSearch::Sweep,
            SplitSearch::Binned { bins: DEFAULT_BINS },
        ] {
            let cfg = BuildConfig {
                heuristic: h,
                split,
                ..BuildConfig::default()
            };
            cases.push(("random 70k", &big, cfg));
            cases.push(("clustered", &clustered, cfg));
            cases.push(("identical", &identical, cfg));
        }
    }
    cases.push((
        "random 9k",
        &small,
        BuildConfig {
            heuristic: Heuristic::Exact,
            split: SplitSearch::Binned { bins: 8 },
            ..BuildConfig::default()
        },
    ));
    // The exact metric where it matters, on a tree big enough to fork.
    cases.push((
        "random 70k",
        &big,
        BuildConfig {
            heuristic: Heuristic::Exact,
            ..BuildConfig::default()
        },
    ));
    for (name, tris, cfg) in cases {
        let one = build_on(1, tris, &cfg);
        assert!(is_preorder(&one), "{name} {cfg:?}: not in preorder");
        one.validate(&boxes_of(tris))
            .unwrap_or_else(|e| panic!("{name} {cfg:?}: {e}"));
        for threads in [2, 3] {
            let t = build_on(threads, tris, &cfg);
            assert!(
                t.nodes == one.nodes && t.prim_order == one.prim_order,
                "{name} {cfg:?}: {threads} threads built another tree than one thread"
            );
        }
    }
}

/// Every node's box and kind and the primitive order, as bits (so that even the sign of a zero
/// in a box counts).
fn tree_bits(t: &Bvh) -> (Vec<u32>, Vec<u32>) {
    let mut v = Vec::new();
    for n in &t.nodes {
        v.extend(n.bounds.min.to_array().map(f32::to_bits));
        v.extend(n.bounds.max.to_array().map(f32::to_bits));
        match n.kind {
            NodeKind::Leaf { first, count } => v.extend([0, first, count]),
            NodeKind::Inner { left, right } => v.extend([1, left, right]),
        }
    }
    (v, t.prim_order.clone())
}

/// Scenes where the binned SIROH search's f32 filter could go wrong: random, clustered (ties on
/// every axis), identical triangles, a regular grid (exactly equal plane costs), slivers and
/// axis-aligned flat triangles (zero edges) in a solid scene, huge coordinates (far from the
/// origin), a huge and a tiny scene, a thin (but not flat) scene, nested sizes; and a flat
/// scene, where the filter does not apply.
fn filter_scenes() -> Vec<(&'static str, Vec<Triangle>, bool)> {
    let mut rng = Rng::new(1515);
    let unit = Aabb::new(Vec3::ZERO, Vec3::new(4.0, 2.0, 3.0));
    let random = random_triangles(&mut rng, 3000, &unit, 0.3);
    let clustered: Vec<Triangle> = (0..3000)
        .map(|i| {
            let c = Vec3::new((i % 7) as f32, (i % 5) as f32, (i % 3) as f32);
            Triangle::new(c, c + Vec3::X * 0.5, c + Vec3::Y * 0.5)
        })
        .collect();
    let identical = vec![Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y + Vec3::Z); 500];
    let grid: Vec<Triangle> = (0..16 * 16 * 8)
        .map(|i| {
            let c = Vec3::new((i % 16) as f32, ((i / 16) % 16) as f32, (i / 256) as f32);
            Triangle::new(
                c,
                c + Vec3::new(0.5, 0.0, 0.0),
                c + Vec3::new(0.0, 0.5, 0.5),
            )
        })
        .collect();
    let slivers: Vec<Triangle> = (0..2000)
        .map(|i| {
            let c = rng.in_box(&unit);
            let d = match i % 4 {
                0 => Vec3::new(1e-6, 0.7, 0.0),
                1 => Vec3::new(0.0, 1e-7, 0.9),
                2 => Vec3::new(0.6, 0.0, 0.0),
                _ => Vec3::splat(1e-5),
            };
            Triangle::new(c, c + d, c + d * Vec3::new(1.0, 0.0, 1.0))
        })
        .collect();
    let far_box = Aabb::new(
        Vec3::splat(1.0e7),
        Vec3::splat(1.0e7) + Vec3::new(400.0, 200.0, 300.0),
    );
    let far = random_triangles(&mut rng, 2000, &far_box, 20.0);
    let huge_box = Aabb::new(Vec3::splat(-3.0e8), Vec3::new(3.0e8, 1.0e8, 2.0e8));
    let huge = random_triangles(&mut rng, 2000, &huge_box, 1.0e7);
    let tiny_box = Aabb::new(
        Vec3::splat(1e-3),
        Vec3::splat(1e-3) + Vec3::new(4e-4, 1e-4, 3e-4),
    );
    let tiny = random_triangles(&mut rng, 2000, &tiny_box, 2e-5);
    let thin_box = Aabb::new(Vec3::ZERO, Vec3::new(100.0, 100.0, 1e-3));
    let thin = random_triangles(&mut rng, 2000, &thin_box, 1.0)
        .into_iter()
        .map(|t| {
            let z = |v: Vec3| Vec3::new(v.x, v.y, v.z.clamp(0.0, 1e-3));
            Triangle::new(z(t.v[0]), z(t.v[1]), z(t.v[2]))
        })
        .collect();
    let mut nested = random_triangles(&mut rng, 1500, &unit, 0.3);
    nested.extend(random_triangles(
        &mut rng,
        1500,
        &Aabb::new(Vec3::splat(1.0), Vec3::splat(1.001)),
        1e-5,
    ));
    let flat: Vec<Triangle> = scaled(
        random_triangles(&mut rng, 1000, &unit, 0.3),
        Vec3::new(1.0, 1.0, 0.0),
    );
    vec![
        ("random", random, true),
        ("clustered", clustered, true),
        ("identical", identical, true),
        ("grid", grid, true),
        ("slivers", slivers, true),
        ("huge coordinates", far, true),
        ("huge scene", huge, true),
        ("tiny scene", tiny, true),
        ("thin scene", thin, true),
        ("nested sizes", nested, true),
        ("flat", flat, false),
    ]
}

/// The binned SIROH search through its f32 filter ([`filter`]) builds the tree the all-f64
/// search builds, bit for bit (every node's box, kind and the primitive order), for several bin
/// counts and leaf costs, on every scene of [`filter_scenes`]; and the filter applies where it
/// should (so the comparison is not vacuous). In test builds the filtered search also prices
/// every plane in f64 and asserts the filter's error bound on each.
#[test]
fn filtered_siroh_builds_are_the_f64_builds() {
    for (name, tris, applies) in filter_scenes() {
        let boxes = boxes_of(&tris);
        let scene = boxes.iter().fold(Aabb::EMPTY, |a, b| a.union(*b));
        let m = Metric::new(Heuristic::Siroh, &scene);
        assert_eq!(m.siroh32().is_some(), applies, "{name}: filter applies");
        for bins in [4, 8, DEFAULT_BINS, 256] {
            for (ct, ci) in [(1.0, 1.0), (0.3, 1.7)] {
                let cfg = BuildConfig {
                    heuristic: Heuristic::Siroh,
                    split: SplitSearch::Binned { bins },
                    ct,
                    ci,
                    ..BuildConfig::default()
                };
                let fast = build(&boxes, &cfg).expect("build");
                let f64_only = build_unfiltered(&boxes, &cfg).expect("build");
                assert!(
                    tree_bits(&fast) == tree_bits(&f64_only),
                    "{name}, {bins} bins, ct {ct} ci {ci}: the filtered tree differs"
                );
                fast.validate(&boxes)
                    .unwrap_or_else(|e| panic!("{name}: {e}"));
            }
        }
    }
}

/// The small-node expansion of the exact metric (`exact::pair_expansion`) against the closed form
/// / quadrature it replaces, on random nodes (1e-6 … 0.4 of the scene, cubes, slabs, needles)
/// anywhere in cubic, long, flat-ish and offset scenes: its error never exceeds its bound plus the
/// reference's own error (also cut into sub-faces), and where `p_exact` uses it the result agrees with
/// `p_exact_unexpanded` to the documented budget.
#[test]
fn exact_expansion_is_within_its_bound() {
    let scenes = [
        Box3::new(DVec3::ZERO, DVec3::ONE),
        Box3::new(DVec3::new(-3.0, 0.0, 0.0), DVec3::new(3.0, 1.0, 0.5)),
        Box3::new(DVec3::ZERO, DVec3::new(200.0, 200.0, 20.0)),
        Box3::new(
            DVec3::new(1.5e5, -2.0e5, 7.0e4),
            DVec3::new(1.5e5 + 30.0, -2.0e5 + 8.0, 7.0e4 + 40.0),
        ),
        Box3::new(DVec3::ZERO, DVec3::new(1e3, 1.0, 1e-3)),
    ];
    let mut rng = Rng::new(0x5eed_e4a1);
    let (mut checked, mut used, mut worst_ratio, mut worst_p) = (0usize, 0usize, 0.0f64, 0.0f64);
    for s in &scenes {
        let e = s.extent();
        for i in 0..1500 {
            // Node size: log-uniform 1e-6 … 0.4 of each scene edge, shape from cube to needle.
            let size = 10f64.powf(-6.0 + 5.6 * rng.f64());
            let shape =
                DVec3::new(rng.f64(), rng.f64(), rng.f64()).map(|t| 10f64.powf(-2.0 * t * t));
            let ext = e * size * shape;
            let lo = s.lo + (e - ext) * DVec3::new(rng.f64(), rng.f64(), rng.f64());
            let n = Box3::new(lo, (lo + ext).min(s.hi));
            for ax in 0..3 {
                // The plain expansion, and the one cut into sub-faces for a random budget.
                let budget = 10f64.powf(-8.0 - 8.0 * rng.f64()) * s.volume();
                let Some((v, b)) = (if i % 2 == 0 {
                    exact::pair_expansion(&n, s, ax)
                } else {
                    exact::pair_expansion_within(&n, s, ax, budget)
                }) else {
                    continue;
                };
                let mut reference = 0.0;
                for (k, slab) in metric::slabs(&n, s).into_iter().skip(2 * ax).take(2) {
                    if slab.volume() > 0.0 {
                        reference += exact::slab_integral(&n, &slab, k);
                    }
                }
                let err = (v - reference).abs();
                // The reference is good to ~2e-6 relative (closed form 1e-6, quadrature panels).
                let slack = 1e-5 * reference.abs() + 1e-300;
                assert!(
                    err <= b + slack,
                    "scene {s:?} node {n:?} axis {ax} (case {i}): expansion {v} reference \
                     {reference} error {err:.3e} > bound {b:.3e}"
                );
                if b > 1e3 * slack {
                    worst_ratio = worst_ratio.max(err / b);
                }
                checked += 1;
            }
            let (p, q) = (p_exact(&n, s), p_exact_unexpanded(&n, s));
            let r = rel(p, q);
            worst_p = worst_p.max(r);
            assert!(
                r <= 2e-5,
                "scene {s:?} node {n:?}: p_exact {p} unexpanded {q} (rel {r:.2e})"
            );
            used += usize::from(p != q);
        }
    }
    eprintln!(
        "expansion: {checked} face pairs checked, worst error / bound {worst_ratio:.3} where the \
         bound is large; p_exact differs from the unexpanded value on {used} nodes, worst {worst_p:.1e}"
    );
    assert!(
        checked > 10_000 && used > 1000,
        "too few cases exercised the expansion"
    );
}

/// The exact metric where it matters (`hybrid`, the default for `--heuristic exact`, binned and sweep)
/// against every plane priced exactly (`exact_everywhere`): on rooms with large floor triangles on
/// and near a coordinate plane, boxes and slivers, random soups in cubic and long scenes and the
/// built-in room and Cornell box, its tree's exact cost is within 0.5 % of the all-exact build's,
/// it prices some nodes exactly but far from all, and it is deterministic.
#[test]
fn exact_where_needed_is_within_half_a_percent_of_all_exact() {
    use crate::scene::procedural::{self, FloorRoom};
    let mut scenes: Vec<(String, Vec<Triangle>)> = Vec::new();
    for (k, (floor_y, uneven, wall_x)) in
        [(0.0, 0.0, 0.0417), (-0.0602, 1e-4, 0.0), (3.0, 0.0, 2.5)]
            .into_iter()
            .enumerate()
    {
        let room = procedural::floor_room(&FloorRoom {
            extent: 20.0,
            floor_y,
            uneven,
            wall_x,
            boxes: 60,
            offset: Vec3::new(0.0, 0.0, 1e3 * k as f32),
            seed: 7 + k as u32,
        });
        scenes.push((format!("floor room {k}"), room.triangles.clone()));
    }
    let mut rng = Rng::new(99);
    let cube = Aabb::new(Vec3::ZERO, Vec3::splat(10.0));
    let long = Aabb::new(Vec3::ZERO, Vec3::new(200.0, 4.0, 6.0));
    scenes.push(("soup".into(), random_triangles(&mut rng, 3000, &cube, 0.8)));
    scenes.push((
        "long soup".into(),
        random_triangles(&mut rng, 3000, &long, 1.5),
    ));
    for name in ["room", "cornell"] {
        let sc = procedural::build(name, Default::default()).expect("built-in scene");
        scenes.push((name.into(), sc.triangles.clone()));
    }
    for (name, tris) in &scenes {
        let cfg = BuildConfig {
            heuristic: Heuristic::Exact,
            ..BuildConfig::default()
        };
        let all = BuildConfig {
            exact_everywhere: true,
            ..cfg
        };
        let (hyb, every) = (
            build_triangles(tris, &cfg).unwrap(),
            build_triangles(tris, &all).unwrap(),
        );
        let (c_h, c_a) = (
            hyb.cost(Heuristic::Exact, &cfg),
            every.cost(Heuristic::Exact, &cfg),
        );
        let e = hyb
            .exact_pricing
            .expect("the where-needed build reports its exact pricing");
        eprintln!(
            "{name}: {} triangles, exact cost where needed {c_h:.4}, everywhere {c_a:.4} ({:+.3} %), \
             {} of {} nodes priced exactly ({} evaluations)",
            tris.len(),
            100.0 * (c_h / c_a - 1.0),
            e.nodes,
            hyb.nodes.len(),
            e.evaluations
        );
        assert!(c_h <= 1.005 * c_a, "{name}: {c_h} against all-exact {c_a}");
        // Some nodes priced exactly; on a scene of hundreds of triangles or more, a minority.
        let few = tris.len() < 100 || (e.nodes as usize) < hyb.nodes.len() / 2;
        assert!(
            e.nodes > 0 && few,
            "{name}: {e:?} of {} nodes",
            hyb.nodes.len()
        );
        // The sweep search too, against its own every-plane build (the small scenes: that one
        // is slow), and only the where-needed builds report their exact pricing.
        let sweep = BuildConfig {
            split: SplitSearch::Sweep,
            ..cfg
        };
        if tris.len() <= 1200 {
            let (s_h, s_a) = (
                build_triangles(tris, &sweep).unwrap(),
                build_triangles(
                    tris,
                    &BuildConfig {
                        exact_everywhere: true,
                        ..sweep
                    },
                )
                .unwrap(),
            );
            let (c_h, c_a) = (
                s_h.cost(Heuristic::Exact, &cfg),
                s_a.cost(Heuristic::Exact, &cfg),
            );
            assert!(
                c_h <= 1.005 * c_a,
                "{name} sweep: {c_h} against all-exact {c_a}"
            );
            assert!(
                s_h.exact_pricing.is_some_and(|e| e.nodes > 0),
                "{name} sweep"
            );
            assert!(s_a.exact_pricing.is_none());
        }
        assert!(every.exact_pricing.is_none());
        let again = build_triangles(tris, &cfg).unwrap();
        assert_eq!(
            again.prim_order, hyb.prim_order,
            "{name}: not deterministic"
        );
    }
}

/// `build_triangles` makes the builder's records from the triangles directly (no array of boxes):
/// the same tree as `build` over their boxes, for every metric and split search, and an error
/// naming the first triangle with a non-finite vertex (whose box, min/max skipping the NaN, could
/// not show it; with the optimizer too).
#[test]
fn building_from_triangles_is_building_from_boxes() {
    let mut rng = Rng::new(5);
    let b = Aabb::new(Vec3::ZERO, Vec3::new(30.0, 5.0, 12.0));
    let tris = random_triangles(&mut rng, 5000, &b, 0.7);
    let boxes: Vec<Aabb> = tris.iter().map(Triangle::bounds).collect();
    for h in Heuristic::ALL {
        for split in [SplitSearch::Sweep, SplitSearch::Binned { bins: 16 }] {
            let cfg = BuildConfig {
                heuristic: h,
                split,
                ..BuildConfig::default()
            };
            let (a, t) = (
                build(&boxes, &cfg).unwrap(),
                build_triangles(&tris, &cfg).unwrap(),
            );
            assert_eq!(a.nodes, t.nodes, "{h:?} {split:?}");
            assert_eq!(a.prim_order, t.prim_order, "{h:?} {split:?}");
            assert_eq!(a.scene, t.scene);
        }
    }
    let mut bad = tris.clone();
    bad[1234].v[1].y = f32::NAN;
    bad[2345].v[0].x = f32::INFINITY;
    let cfg = BuildConfig::default();
    for optimize in [false, true] {
        let e = build_triangles(&bad, &BuildConfig { optimize, ..cfg }).unwrap_err();
        assert!(
            matches!(e, BvhError::BadPrimitive { index: 1234, .. }),
            "{e:?}"
        );
    }
    assert_eq!(build_triangles(&[], &cfg).unwrap_err(), BvhError::Empty);
}

/// Centroids that differ only by subnormal amounts along an axis (a node's bin scale k / extent
/// overflows f32 there) in a scene of normal extent: every builder gives a valid tree (the binned
/// search bins such an axis as flat), and so do the binned searches on a scene that is all
/// subnormal (the loader refuses such a scene for tracing, `scene::MIN_EXTENT`, but the builder
/// must not fail on it).
#[test]
fn subnormal_centroid_spreads_build_valid_trees() {
    let tri_at = |x: f32, y: f32| {
        Triangle::new(
            Vec3::new(x, y, 0.0),
            Vec3::new(x, y + 1.0, 0.0),
            Vec3::new(x, y, 1.0),
        )
    };
    let mut mixed: Vec<Triangle> = (0..40).map(|i| tri_at(i as f32 * 1e-42, 0.0)).collect();
    mixed.extend((0..5).map(|i| tri_at(1.0 + i as f32, 3.0)));
    let tiny: Vec<Triangle> = (0..12)
        .map(|i| {
            let x = i as f32 * 1e-41;
            Triangle::new(
                Vec3::new(x, 0.0, 0.0),
                Vec3::new(x + 1e-39, 0.0, 0.0),
                Vec3::new(x, 1e-39, 1e-39),
            )
        })
        .collect();
    // Two triangles (the pair search) 1e-38 apart: their centroid extent is subnormal.
    let pair = vec![
        Triangle::new(
            Vec3::ZERO,
            Vec3::new(1e-38, 0.0, 0.0),
            Vec3::new(0.0, 1e-38, 0.0),
        ),
        Triangle::new(
            Vec3::splat(1e-38),
            Vec3::new(2e-38, 1e-38, 1e-38),
            Vec3::new(1e-38, 2e-38, 1e-38),
        ),
    ];
    let mut mixed_pair = pair.clone();
    mixed_pair.push(tri_at(5.0, 5.0));
    for (name, tris) in [
        ("mixed", &mixed),
        ("subnormal", &tiny),
        ("pair", &pair),
        ("mixed pair", &mixed_pair),
    ] {
        let boxes: Vec<Aabb> = tris.iter().map(|t| t.bounds()).collect();
        for heuristic in [Heuristic::Sah, Heuristic::Siroh] {
            for split in [
                SplitSearch::Sweep,
                SplitSearch::Binned { bins: 4 },
                SplitSearch::Binned { bins: DEFAULT_BINS },
            ] {
                let cfg = BuildConfig {
                    heuristic,
                    split,
                    ..BuildConfig::default()
                };
                let bvh = build_triangles(tris, &cfg)
                    .unwrap_or_else(|e| panic!("{name} {heuristic} {split}: {e}"));
                bvh.validate(&boxes)
                    .unwrap_or_else(|e| panic!("{name} {heuristic} {split}: {e}"));
            }
        }
    }
}

/// A configuration's JSON names an optimizer effort only when the optimizer runs (`null`
/// otherwise, as every report writes it), and reads back the same, `null` or missing as default.
#[test]
fn build_config_json_names_an_effort_only_when_optimizing() {
    let plain = BuildConfig::default();
    let v = serde_json::to_value(plain).unwrap();
    assert!(v["optimize_effort"].is_null(), "{v}");
    assert_eq!(v["optimize"], false);
    assert_eq!(serde_json::from_value::<BuildConfig>(v).unwrap(), plain);
    let fast = BuildConfig {
        optimize: true,
        optimize_effort: Effort::Fast,
        ..plain
    };
    let v = serde_json::to_value(fast).unwrap();
    assert_eq!(v["optimize_effort"], "fast");
    assert_eq!(serde_json::from_value::<BuildConfig>(v).unwrap(), fast);
    let mut v = serde_json::to_value(plain).unwrap();
    v.as_object_mut().unwrap().remove("optimize_effort");
    assert_eq!(serde_json::from_value::<BuildConfig>(v).unwrap(), plain);
}

/// The volume-based metrics are continuous in the scene's thickness across the minimum
/// (`MIN_SCENE_THICKNESS_REL`): a 10 × 10 floor of thickness just under and just over the
/// minimum prices the same nodes within 3 % (every node spanned the widened axis below it, which
/// priced the floor 40 % dearer), an exactly flat floor as before (every node spans), and the
/// SIROH fast path equals `p_siroh` on thin scenes.
#[test]
fn interior_metrics_are_continuous_across_the_minimum_thickness() {
    let t = 10.0 * super::metric::MIN_SCENE_THICKNESS_REL;
    let scene = |th: f64| Box3::new(DVec3::ZERO, DVec3::new(10.0, th, 10.0));
    let nodes = [
        // (lo, hi) with y as a fraction of the thickness.
        (DVec3::new(1.0, 0.0, 2.0), DVec3::new(3.0, 0.0, 5.0)),
        (DVec3::new(4.0, 1.0, 4.0), DVec3::new(4.5, 1.0, 6.0)),
        (DVec3::new(0.0, 0.0, 0.0), DVec3::new(10.0, 1.0, 1.0)),
        (DVec3::new(2.0, 0.25, 2.0), DVec3::new(2.001, 0.5, 2.001)),
    ];
    let at = |th: f64, (lo, hi): (DVec3, DVec3)| {
        let f = DVec3::new(1.0, th, 1.0);
        Box3::new(lo * f, hi * f)
    };
    for n in nodes {
        for p in [p_siroh, p_exact] {
            let (below, above) = (
                p(&at(0.99 * t, n), &scene(0.99 * t)),
                p(&at(1.01 * t, n), &scene(1.01 * t)),
            );
            assert!(
                (below / above - 1.0).abs() < 0.03,
                "node {n:?}: {below} just under the minimum thickness, {above} just over"
            );
        }
        // An exactly flat floor: the node spans the widened scene, the flat box's own price.
        let flat = scene(0.0);
        let node = at(0.0, n);
        let (s, _) = flat.thickened_axes();
        let spanning = Box3::new(
            DVec3::new(node.lo.x, s.lo.y, node.lo.z),
            DVec3::new(node.hi.x, s.hi.y, node.hi.z),
        );
        assert_eq!(p_siroh(&node, &flat), p_siroh(&spanning, &flat));
        // The fast path on thin and flat scenes.
        for th in [0.0, 0.5 * t, 0.99 * t, 1.01 * t] {
            let sc = scene(th);
            let aabb = |b: &Box3| Aabb::new(b.lo.as_vec3(), b.hi.as_vec3());
            let m = Metric::new(Heuristic::Siroh, &aabb(&sc));
            let b = at(th, n);
            let (fast, slow) = (
                m.visit_probability(&aabb(&b)),
                p_siroh(&Box3::from(aabb(&b)), &Box3::from(aabb(&sc))),
            );
            assert!(
                (fast / slow - 1.0).abs() < 1e-9,
                "thickness {th}: fast {fast} slow {slow}"
            );
        }
    }
}

/// The full SIROH optimization kicks a small scene under the exact metric, but not a thin one
/// (a floor: the exact integrals there made one kick pass 19 s on 1,800 triangles); the decision
/// depends on the geometry alone.
#[test]
fn the_exact_kick_skips_thin_scenes() {
    let mut rng = Rng::new(9);
    let cube = random_triangles(&mut rng, 300, &Aabb::new(Vec3::ZERO, Vec3::ONE), 0.1);
    let floor: Vec<Triangle> = cube
        .iter()
        .map(|t| {
            Triangle::new(
                t.v[0] * Vec3::new(1.0, 0.0, 1.0),
                t.v[1] * Vec3::new(1.0, 0.001, 1.0),
                t.v[2] * Vec3::new(1.0, 0.0, 1.0),
            )
        })
        .collect();
    let cfg = BuildConfig {
        heuristic: Heuristic::Siroh,
        optimize: true,
        ..BuildConfig::default()
    };
    let under_exact = |tris: &[Triangle]| {
        let boxes: Vec<Aabb> = tris.iter().map(|t| t.bounds()).collect();
        let mut n = 0;
        build_with_progress(&boxes, &cfg, &mut |p| {
            n += usize::from(p.heuristic == Heuristic::Exact)
        })
        .unwrap();
        n
    };
    assert!(
        under_exact(&cube) > 0,
        "the cube is kicked under the exact metric"
    );
    assert_eq!(under_exact(&floor), 0, "the floor is not");
}
