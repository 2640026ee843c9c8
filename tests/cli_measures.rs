//! The measures beside the metric costs (issue 17) as a user meets them: `siroh build` prints and
//! writes the EPO and the ray-set cost (the same EPO the library computes, the same counts the CPU
//! reference gives), `--no-measures` leaves them out; `siroh bench` (under the validation layer)
//! adds their table, keeps them in its JSON and `bench-report` reprints it identically;
//! `siroh accuracy --predict-only` (under the validation layer) times every tree and correlates
//! each predictor with the times; its bad input is one error line.

mod common;

use siroh::bvh::{self, BuildConfig, Heuristic, SplitSearch};
use siroh::scene::{self, LoadOptions};

#[path = "support/cli.rs"]
mod cli;
use cli::{ok, siroh};

fn tmp(name: &str) -> std::path::PathBuf {
    cli::tmp_in("cli-measures", name)
}

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn build_prints_and_writes_epo_and_the_ray_set_cost() {
    let j = tmp("build.json");
    let out = ok(&siroh(&[
        "build",
        "cornell",
        "--heuristic",
        "siroh",
        "--split",
        "sweep",
        "--ct",
        "1.5",
        "--json",
        j.to_str().unwrap(),
    ]));
    assert!(out.contains("\nepo "), "{out}");
    assert!(out.contains("ray-set cost"), "{out}");
    let v = json(&j);
    let m = &v["measures"];
    // The EPO of the same tree computed by the library.
    let s = scene::load("cornell", None, LoadOptions::default()).unwrap();
    let boxes = s.boxes();
    let cfg = BuildConfig {
        heuristic: Heuristic::Siroh,
        split: SplitSearch::Sweep,
        ct: 1.5,
        ..BuildConfig::default()
    };
    let tree = bvh::build(&boxes, &cfg).unwrap();
    let e = bvh::epo(&tree, &s.triangles, 1.5, 1.0);
    let got = m["epo"]["epo"].as_f64().unwrap();
    assert!((got - e.epo).abs() <= 1e-12 * e.epo, "{got} vs {}", e.epo);
    assert!(
        e.epo > 0.0,
        "the Cornell box's blocks overlap the walls' boxes"
    );
    // Four distributions of the default sample (4 frames × 32×32), each counted.
    let sets = m["ray_set"].as_array().unwrap();
    let kinds: Vec<&str> = sets.iter().map(|r| r["rays"].as_str().unwrap()).collect();
    assert_eq!(kinds, ["primary", "shadow", "diffuse", "interior"]);
    assert_eq!(sets[0]["ray_count"], 4096);
    assert_eq!(sets[3]["ray_count"], 4096);
    for r in sets {
        let (n, t, c) = (
            r["nodes_per_ray"].as_f64().unwrap(),
            r["tris_per_ray"].as_f64().unwrap(),
            r["cost"].as_f64().unwrap(),
        );
        assert!(n > 0.0 && (c - (1.5 * n + t)).abs() < 1e-9, "{r}");
    }
    let mean = (0..3)
        .map(|i| sets[i]["cost"].as_f64().unwrap())
        .sum::<f64>()
        / 3.0;
    assert!((m["ray_set_cost"].as_f64().unwrap() - mean).abs() < 1e-9);

    // --no-measures: null in the JSON, no lines.
    let out = ok(&siroh(&[
        "build",
        "cornell",
        "--no-measures",
        "--json",
        j.to_str().unwrap(),
    ]));
    assert!(!out.contains("ray-set cost"), "{out}");
    assert!(json(&j)["measures"].is_null());
}

#[test]
fn bench_adds_the_measures_table_and_bench_report_reprints_it() {
    let (j, md, md2) = (tmp("bench.json"), tmp("bench.md"), tmp("again.md"));
    let out = ok(&siroh(&[
        "bench",
        "room",
        "--frames",
        "1",
        "--repeat",
        "1",
        "--max-rounds",
        "1",
        "--budget-s",
        "0",
        "--build-repeat",
        "1",
        "--size",
        "32x24",
        "--rays",
        "primary",
        "--validation",
        "--quiet",
        "--json",
        j.to_str().unwrap(),
        "--md",
        md.to_str().unwrap(),
    ]));
    assert!(out.contains("Tree measures: EPO"), "{out}");
    assert!(out.contains("| room | sah | "), "{out}");
    assert!(out.contains("| room | siroh | "), "{out}");
    let v = json(&j);
    let m = v["scenes"][0]["measures"].as_array().unwrap();
    assert_eq!(m.len(), 2, "one per tree");
    // Both trees counted on the same rays.
    assert_eq!(
        m[0]["ray_set"][1]["ray_count"],
        m[1]["ray_set"][1]["ray_count"]
    );
    assert!(m.iter().all(|x| x["epo"]["epo"].as_f64().unwrap() > 0.0));
    ok(&siroh(&[
        "bench-report",
        j.to_str().unwrap(),
        "--md",
        md2.to_str().unwrap(),
    ]));
    assert_eq!(
        std::fs::read_to_string(&md2).unwrap(),
        std::fs::read_to_string(&md).unwrap()
    );
}

#[test]
fn accuracy_predicts_time_from_every_predictor() {
    let dir = tmp("predict");
    let j = tmp("predict.json");
    let out = ok(&siroh(&[
        "accuracy",
        "--predict-only",
        "--predict-scenes",
        "cornell",
        "--predict-rays",
        "primary,shadow",
        "--predict-frames",
        "2",
        "--predict-size",
        "32x32",
        "--predict-rounds",
        "2",
        "--predict-resamples",
        "200",
        "--predict-kernel",
        "quantized-persistent",
        "--validation",
        "--out",
        dir.to_str().unwrap(),
        "--json",
        j.to_str().unwrap(),
    ]));
    assert!(out.contains("## Which metric predicts time"), "{out}");
    assert!(out.contains("Best predictor per scene"), "{out}");
    let v = json(&j);
    // Every tree timed by the kernel asked for (quantized nodes uploaded for each).
    assert_eq!(
        v["config"]["kernel"], "quantized-persistent",
        "{}",
        v["config"]
    );
    assert!(
        out.contains("kernel quantized-persistent (`--predict-kernel`)"),
        "{out}"
    );
    let sc = &v["scenes"][0];
    assert_eq!(sc["scene"], "cornell");
    let trees = sc["trees"].as_array().unwrap();
    let m = trees.len();
    // 22 builds (SAH, SIROH, exact, the fitted metric × 2 splits × greedy/optimized, and SAH,
    // SIROH and the fitted metric × 2 splits with lookahead), identical trees counted once.
    let builds = m + trees
        .iter()
        .map(|t| t["same_as"].as_array().unwrap().len())
        .sum::<usize>();
    assert_eq!(builds, 22);
    assert!(m >= 4, "{m} distinct trees");
    for t in trees {
        assert!(t["measures"]["epo"]["epo"].as_f64().unwrap() >= 0.0);
        assert!(t["rays_cost"].as_f64().unwrap() > 0.0, "{t}");
    }
    let timings = sc["timings"].as_array().unwrap();
    assert_eq!(timings.len(), 2);
    for t in timings {
        let ns = t["gpu_ns"].as_array().unwrap();
        assert_eq!(ns.len(), 2, "two frames");
        for (f, p) in ns.iter().zip(t["position"].as_array().unwrap()) {
            assert_eq!(f.as_array().unwrap().len(), 2, "two rounds");
            for (r, q) in f.as_array().unwrap().iter().zip(p.as_array().unwrap()) {
                assert_eq!(r.as_array().unwrap().len(), m);
                assert!(r
                    .as_array()
                    .unwrap()
                    .iter()
                    .all(|x| x.as_f64().unwrap() > 0.0));
                let mut q: Vec<u64> = q
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_u64().unwrap())
                    .collect();
                q.sort();
                assert_eq!(q, (0..m as u64).collect::<Vec<_>>());
            }
        }
        assert_eq!(t["rel_time"][0], 1.0, "relative to the first tree");
    }
    // 7 predictors (SAH, SIROH, exact, fitted, EPO, SAH–EPO, ray-set) × 2 distributions.
    let c = sc["correlations"].as_array().unwrap();
    assert_eq!(c.len(), 14);
    assert!(c.iter().any(|x| x["predictor"] == "fitted (rays)"));
    for x in c {
        for (k, lo, hi) in [
            ("pearson", "pearson_lo", "pearson_hi"),
            ("spearman", "spearman_lo", "spearman_hi"),
        ] {
            let (p, l, h) = (
                x[k].as_f64().unwrap(),
                x[lo].as_f64().unwrap(),
                x[hi].as_f64().unwrap(),
            );
            assert!((-1.0..=1.0).contains(&p), "{x}");
            assert!(-1.0 <= l && l <= h && h <= 1.0, "{x}");
        }
        assert_eq!(x["trees"], m as u64);
    }
    assert!(std::fs::read_to_string(dir.join("predict.md"))
        .unwrap()
        .contains("Spearman"));
    assert!(std::fs::read_to_string(dir.join("predict_cornell.svg"))
        .unwrap()
        .starts_with("<svg"));
}

#[test]
fn accuracy_predictor_bad_input_is_one_line() {
    let base = ["accuracy", "--predict-only"];
    let run = |extra: &[&str]| siroh(&[&base[..], extra].concat());
    common::one_line_error(&run(&["--predict-rays", "primary,ao"]), "ray-set");
    common::one_line_error(&run(&["--predict-rays", "xray"]), "xray");
    common::one_line_error(&run(&["--epo-alpha", "2"]), "--epo-alpha");
    common::one_line_error(&run(&["--predict-scenes", "atlantis"]), "atlantis");
    common::one_line_error(&run(&["--predict-size", "0x5"]), "--size");
    common::one_line_error(&run(&["--predict-frames", "0"]), "at least one");
    common::one_line_error(&run(&["--predict-kernel", "warp"]), "warp");
}

/// The fitted metric from the command line: `--heuristic rays` builds, reports its cost and what it
/// was fitted from, the `--fit-*` flags reach the field, and a bad one is one error line.
#[test]
fn build_with_the_fitted_metric_and_its_flags() {
    let j = tmp("rays.json");
    let out = ok(&siroh(&[
        "--fit-cells",
        "4096",
        "--fit-prior",
        "0.2",
        "--fit-frames",
        "3",
        "--fit-size",
        "16x12",
        "build",
        "room",
        "--heuristic",
        "rays",
        "--no-exact",
        "--json",
        j.to_str().unwrap(),
    ]));
    assert!(
        out.contains("fitted metric:") && out.contains("rays "),
        "{out}"
    );
    let v = json(&j);
    assert_eq!(v["heuristic"], "rays");
    assert!(v["rays_cost"].as_f64().unwrap() > 0.0);
    let f = &v["fitted"];
    assert_eq!(f["prior"], 0.2);
    let cells: u64 = f["dims"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d.as_u64().unwrap())
        .product();
    assert!((2000..8200).contains(&cells), "{f}");
    assert!(
        f["sample"]
            .as_str()
            .unwrap()
            .starts_with("3 frames × 16×12"),
        "{f}"
    );
    for bad in [
        ["--fit-cells", "0"],
        ["--fit-prior", "1.5"],
        ["--fit-frames", "0"],
        ["--fit-size", "0x4"],
    ] {
        let o = siroh(&[bad[0], bad[1], "build", "room", "--heuristic", "rays"]);
        assert!(!o.status.success(), "{bad:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(err.trim().lines().count(), 1, "{bad:?}: {err}");
    }
}
