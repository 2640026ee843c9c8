//! Builder and metric tests.

use std::path::PathBuf;

use glam::{DVec3, Vec3};

use super::testutil::{random_triangles, Rng};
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
    for (node, want, note) in EXTRA_CASES {
        let n = b(node.0, node.1);
        let got = p_exact(&n, &unit);
        let e = rel(got, *want);
        assert!(e <= 1e-4, "{note}: got {got} want {want} (rel {e:.2e})");
    }
}

include!("../../tests/data/exact_extra.rs");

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
