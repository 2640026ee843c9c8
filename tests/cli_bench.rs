//! `siroh bench` as `make bench` runs it, shortened: under validation, JSON with every SPEC §6 field,
//! finite positive timings, identical ray counts for every tree; bad arguments are one clear line.

mod common;

use std::process::{Command, Output};

fn siroh(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_siroh"))
        .args(args)
        .output()
        .expect("run siroh")
}

#[test]
fn short_bench_writes_every_field() {
    let dir = std::env::temp_dir().join(format!("siroh-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (json, csv, md) = (dir.join("b.json"), dir.join("b.csv"), dir.join("b.md"));
    let out = siroh(&[
        "bench",
        "room",
        "--frames",
        "2",
        "--repeat",
        "2",
        "--build-repeat",
        "2",
        "--size",
        "64x48",
        "--rays",
        "primary,shadow,ao,diffuse,interior,exterior",
        "--validation",
        "--quiet",
        "--json",
        json.to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
        "--md",
        md.to_str().unwrap(),
        "--svg-dir",
        dir.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("| room | 1200 |"), "{stdout}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for f in [
        "name",
        "type",
        "driver",
        "api_version",
        "timestamp_period_ns",
    ] {
        assert!(!v["device"][f].is_null(), "device.{f}");
    }
    assert!(v["config"].is_object());
    let rows = v["results"].as_array().unwrap();
    assert_eq!(rows.len(), 2 * 6, "two trees × six distributions");
    let fields = [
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
        "rays",
        "ray_count",
        "frames",
        "repeats",
        "gpu_ms_median",
        "gpu_ms_min",
        "gpu_ms_max",
        "mrays_per_s",
        "fps",
        "nodes_per_ray",
        "tris_per_ray",
    ];
    for r in rows {
        for f in fields {
            assert!(!r[f].is_null(), "field {f} missing in {r}");
        }
        for f in [
            "gpu_ms_median",
            "gpu_ms_min",
            "gpu_ms_max",
            "mrays_per_s",
            "fps",
            "nodes_per_ray",
            "build_ms",
            "sah_cost",
            "siroh_cost",
            "exact_cost",
        ] {
            let x = r[f].as_f64().unwrap();
            assert!(x.is_finite() && x > 0.0, "{f} = {x} in {r}");
        }
        let (lo, med, hi) = (
            r["gpu_ms_min"].as_f64().unwrap(),
            r["gpu_ms_median"].as_f64().unwrap(),
            r["gpu_ms_max"].as_f64().unwrap(),
        );
        assert!(lo <= med && med <= hi);
        assert_eq!(r["frames"], 2);
        assert_eq!(r["repeats"], 2);
    }
    // The same rays for both trees.
    for kind in ["primary", "shadow", "ao", "diffuse", "interior", "exterior"] {
        let counts: Vec<u64> = rows
            .iter()
            .filter(|r| r["rays"] == kind)
            .map(|r| r["ray_count"].as_u64().unwrap())
            .collect();
        assert_eq!(counts.len(), 2);
        assert_eq!(counts[0], counts[1], "{kind}");
        assert!(counts[0] > 0);
    }
    assert_eq!(
        std::fs::read_to_string(&csv).unwrap().lines().count(),
        1 + 12
    );
    assert!(std::fs::read_to_string(&md).unwrap().contains("Δ FPS"));
    for svg in ["fps.svg", "cost.svg"] {
        assert!(std::fs::read_to_string(dir.join(svg))
            .unwrap()
            .starts_with("<svg"));
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_arguments_are_one_clear_line() {
    common::one_line_error(&siroh(&["bench", "atlantis"]), "atlantis");
    common::one_line_error(
        &siroh(&["bench", "room", "--heuristic", "sah,magic"]),
        "magic",
    );
    common::one_line_error(&siroh(&["bench", "room", "--rays", "primary,xray"]), "xray");
    common::one_line_error(&siroh(&["bench", "room", "--frames", "0"]), "--frames 0");
    common::one_line_error(&siroh(&["bench", "room", "--repeat", "0"]), "--repeat");
}
