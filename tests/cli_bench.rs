//! `siroh bench` as `make bench` runs it, shortened: under validation, JSON with every SPEC §6 field
//! and every raw interval (tree × distribution × frame × round × position), finite positive timings,
//! identical ray counts for every tree, the tables recomputed from the JSON alone by
//! `siroh bench-report`; a failing scene is reported and the others kept; bad arguments are one
//! clear line.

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
        "--max-rounds",
        "2",
        "--budget-s",
        "0",
        "--seed",
        "77",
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
    assert!(stdout.contains("| ↳ room A/A control |"), "{stdout}");
    assert!(
        stdout.contains("Kernel: watertight (`base`/`any`)"),
        "{stdout}"
    );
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
    assert_eq!(v["config"]["seed"], 77);
    assert_eq!(v["config"]["kernel"], "watertight");
    assert_eq!(v["complete"], true);
    assert!(v["device"]["timestamp_period_ns"].as_f64().unwrap() > 0.0);
    // The raw intervals: every frame × round × entry, positions a permutation per command buffer.
    let scene = &v["scenes"][0];
    assert_eq!(scene["rounds"], 2);
    let timings = scene["timings"].as_array().unwrap();
    assert_eq!(timings.len(), 6);
    for t in timings {
        assert_eq!(
            t["entries"],
            serde_json::json!(["sah", "siroh", "sah (A/A copy)"])
        );
        assert!(t["k"].as_u64().unwrap() >= 1);
        let (ns, pos) = (
            t["gpu_ns"].as_array().unwrap(),
            t["position"].as_array().unwrap(),
        );
        assert_eq!((ns.len(), pos.len()), (2, 2), "two frames");
        for (f, p) in ns.iter().zip(pos) {
            let (f, p) = (f.as_array().unwrap(), p.as_array().unwrap());
            assert_eq!((f.len(), p.len()), (2, 2), "two rounds");
            for (r, q) in f.iter().zip(p) {
                let r = r.as_array().unwrap();
                assert_eq!(r.len(), 3);
                assert!(r.iter().all(|x| x.as_f64().unwrap() > 0.0), "{r:?}");
                let mut q: Vec<u64> = q
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_u64().unwrap())
                    .collect();
                q.sort();
                assert_eq!(q, vec![0, 1, 2]);
            }
        }
    }
    // One Δ per tree and one A/A control per distribution, each with its interval.
    let deltas = scene["deltas"].as_array().unwrap();
    assert_eq!(deltas.len(), 12);
    for d in deltas {
        let (lo, x, hi) = (
            d["ci_lo_pct"].as_f64().unwrap(),
            d["delta_fps_pct"].as_f64().unwrap(),
            d["ci_hi_pct"].as_f64().unwrap(),
        );
        assert!(lo <= x && x <= hi, "{d}");
    }
    assert_eq!(deltas.iter().filter(|d| d["control"] == true).count(), 6);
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
        // SPEC §6: FPS of the primary-ray frame only; no binary run has a wide tree.
        match r["rays"].as_str().unwrap() {
            "primary" => {
                assert!((r["fps"].as_f64().unwrap() - 1e3 / med).abs() < 1e-6 * (1e3 / med))
            }
            _ => assert!(r["fps"].is_null(), "{r}"),
        }
        assert!(r.get("wide").is_none(), "{r}");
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
    for svg in ["fps.svg", "cost.svg", "delta.svg"] {
        assert!(std::fs::read_to_string(dir.join(svg))
            .unwrap()
            .starts_with("<svg"));
    }
    assert!(std::fs::read_to_string(dir.join("delta.svg"))
        .unwrap()
        .contains("room primary A/A control"));
    // The tables recomputed from the JSON alone are the tables the run printed.
    let md2 = dir.join("again.md");
    let csv2 = dir.join("again.csv");
    let out = siroh(&[
        "bench-report",
        json.to_str().unwrap(),
        "--md",
        md2.to_str().unwrap(),
        "--csv",
        csv2.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        std::fs::read_to_string(&md2).unwrap(),
        std::fs::read_to_string(&md).unwrap()
    );
    assert_eq!(
        std::fs::read_to_string(&csv2).unwrap(),
        std::fs::read_to_string(&csv).unwrap()
    );
    // No temporary file is left beside the outputs.
    for e in std::fs::read_dir(&dir).unwrap() {
        let name = e.unwrap().file_name().into_string().unwrap();
        assert!(!name.contains(".tmp"), "{name}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// A run whose second scene fails (a malformed OBJ) reports it, keeps the first and third scenes
/// in every output, and exits non-zero; the kernel named by --kernel is the one every table names.
#[test]
fn a_failing_scene_is_reported_and_the_others_kept() {
    let dir = std::env::temp_dir().join(format!("siroh-bench-fail-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("broken.obj");
    std::fs::write(&bad, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n").unwrap();
    let (json, md) = (dir.join("b.json"), dir.join("b.md"));
    let out = siroh(&[
        "bench",
        "cornell",
        bad.to_str().unwrap(),
        "room",
        "--frames",
        "1",
        "--repeat",
        "1",
        "--max-rounds",
        "1",
        "--build-repeat",
        "1",
        "--size",
        "32x32",
        "--rays",
        "primary",
        "--kernel",
        "moller-trumbore",
        "--validation",
        "--quiet",
        "--json",
        json.to_str().unwrap(),
        "--md",
        md.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a failed scene must fail the run");
    assert!(
        stderr.contains("1 of 3 scene(s) failed") && stderr.contains("out of range"),
        "{stderr}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let scenes: Vec<&str> = v["scenes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["scene"].as_str().unwrap())
        .collect();
    assert_eq!(scenes, ["cornell", "room"]);
    assert_eq!(v["failed"].as_array().unwrap().len(), 1);
    assert!(v["failed"][0]["error"]
        .as_str()
        .unwrap()
        .contains("broken.obj"));
    assert_eq!(v["results"].as_array().unwrap().len(), 4);
    assert!(v["results"]
        .as_array()
        .unwrap()
        .iter()
        .all(|r| r["kernel"] == "moller-trumbore"));
    let md = std::fs::read_to_string(&md).unwrap();
    assert!(
        md.contains("| cornell | 30 |") && md.contains("| room | 1200 |"),
        "{md}"
    );
    assert!(md.contains("**Failed: "), "{md}");
    assert!(
        md.contains("Kernel: moller-trumbore (`mt`/`any_mt`)"),
        "{md}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// `siroh bench --width 4|8c` times the collapsed trees (and their A/A control) through the
/// wide kernels under validation, on the same rays as the binary trees: the same ray counts, fewer
/// (wide) nodes per ray, positive speeds, the width in the JSON config and the Markdown.
#[test]
fn bench_times_wide_trees() {
    let dir = std::env::temp_dir().join(format!("siroh-bench-wide-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let run = |w: &str| -> (serde_json::Value, String) {
        let (json, md) = (dir.join(format!("w{w}.json")), dir.join(format!("w{w}.md")));
        let out = siroh(&[
            "bench",
            "room",
            "--width",
            w,
            "--frames",
            "2",
            "--max-rounds",
            "1",
            "--budget-s",
            "0",
            "--build-repeat",
            "1",
            "--size",
            "32x32",
            "--rays",
            "primary,shadow,interior",
            "--quiet",
            "--validation",
            "--json",
            json.to_str().unwrap(),
            "--md",
            md.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        (v, std::fs::read_to_string(&md).unwrap())
    };
    let (bin, _) = run("2");
    assert_eq!(bin["config"]["tree_width"], "2");
    for w in ["4", "8c"] {
        let (v, md) = run(w);
        assert_eq!(v["config"]["tree_width"], w);
        assert!(md.contains(&format!("collapsed to width {w}")), "{md}");
        let rows = v["results"].as_array().unwrap();
        let base = bin["results"].as_array().unwrap();
        assert_eq!(rows.len(), base.len());
        for (r, b) in rows.iter().zip(base) {
            assert_eq!((&r["heuristic"], &r["rays"]), (&b["heuristic"], &b["rays"]));
            assert_eq!(r["ray_count"], b["ray_count"], "{r}");
            assert!(r["mrays_per_s"].as_f64().unwrap() > 0.0, "{r}");
            assert!(
                r["nodes_per_ray"].as_f64().unwrap() < b["nodes_per_ray"].as_f64().unwrap(),
                "width {w}: {r}\n{b}"
            );
            assert_eq!(r["overflowed"], 0);
            // The tree fields stay the binary tree's; `wide` describes the tree timed, and the
            // Markdown's predicted costs are its costs.
            assert_eq!((&r["nodes"], &r["sah_cost"]), (&b["nodes"], &b["sah_cost"]));
            let wide = &r["wide"];
            assert_eq!(wide["layout"], w, "{r}");
            assert!(wide["nodes"].as_u64().unwrap() < r["nodes"].as_u64().unwrap() / 2);
            for c in ["sah_cost", "siroh_cost", "exact_cost"] {
                let (x, y) = (wide[c].as_f64().unwrap(), r[c].as_f64().unwrap());
                assert!(x > 0.0 && x < y, "{c}: wide {x} against binary {y}");
            }
            let row = md
                .lines()
                .find(|l| {
                    l.starts_with(&format!(
                        "| room | {} | {} |",
                        r["rays"].as_str().unwrap(),
                        r["heuristic"].as_str().unwrap()
                    ))
                })
                .unwrap();
            assert!(
                row.ends_with(&format!(
                    "| {:.2} | {:.2} | {:.2} |",
                    wide["sah_cost"].as_f64().unwrap(),
                    wide["siroh_cost"].as_f64().unwrap(),
                    wide["exact_cost"].as_f64().unwrap()
                )),
                "{row}"
            );
        }
        assert!(md.contains("The trees timed"), "{md}");
    }
    let _ = std::fs::remove_dir_all(&dir);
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
    common::one_line_error(
        &siroh(&["bench", "room", "--kernel", "fastest"]),
        "moller-trumbore",
    );
    common::one_line_error(&siroh(&["bench", "room", "--target-ci=-1"]), "--target-ci");
    common::one_line_error(&siroh(&["bench", "room", "--width", "6"]), "--width 6");
    common::one_line_error(
        &siroh(&["bench", "room", "--width", "8c", "--kernel", "persistent"]),
        "--width 8c",
    );
    common::one_line_error(
        &siroh(&["bench-report", "/nonexistent/bench.json"]),
        "/nonexistent/bench.json",
    );
}

/// An interrupt (SIGINT, as Ctrl-C sends) mid-run leaves a valid JSON file holding every scene
/// finished before it: the outputs are rewritten atomically after each scene.
#[test]
fn an_interrupt_leaves_valid_files_with_the_finished_scenes() {
    let dir = std::env::temp_dir().join(format!("siroh-bench-int-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("b.json");
    let mut child = Command::new(env!("CARGO_BIN_EXE_siroh"))
        .args([
            "bench",
            "cornell",
            "room",
            "forest:2000",
            "forest:3000",
            "forest:4000",
            "--frames",
            "1",
            "--build-repeat",
            "1",
            "--size",
            "32x32",
            "--rays",
            "primary",
            "--target-ci",
            "0",
            "--budget-s",
            "2",
            "--validation",
            "--quiet",
            "--json",
            json.to_str().unwrap(),
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("run siroh");
    let started = std::time::Instant::now();
    let finished = |v: &serde_json::Value| v["scenes"].as_array().map_or(0, |s| s.len());
    // Wait for the first finished scene.
    loop {
        let parsed = std::fs::read_to_string(&json)
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
        if parsed.as_ref().is_some_and(|v| finished(v) >= 1) {
            break;
        }
        assert!(
            started.elapsed().as_secs() < 120,
            "no scene finished in 2 minutes"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill -INT");
    assert!(status.success());
    let exit = child.wait().unwrap();
    assert!(!exit.success(), "interrupted run must not exit 0");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).expect("valid JSON");
    let n = finished(&v);
    assert!((1..5).contains(&n), "{n} scenes finished");
    assert_eq!(v["complete"], false);
    assert_eq!(v["results"].as_array().unwrap().len(), 2 * n);
    assert_eq!(v["scenes"][0]["scene"], "cornell");
    std::fs::remove_dir_all(&dir).ok();
}

/// Figures that do not exist are not printed as numbers: a distribution that traced no ray (a
/// flat scene whose primary rays all miss spawns no shadow ray) has null time, speed and counts in
/// the JSON, empty CSV fields and "–" in the tables; a tree read from a file has no build time
/// (null, "–", no "Δ build −100 %"); trees not optimized have no optimize effort (null). A scene
/// named with a comma and a pipe stays one CSV field and one Markdown cell, in the bench's files
/// and in those `bench-report` recomputes.
#[test]
fn missing_figures_and_odd_names() {
    let dir = std::env::temp_dir().join(format!("siroh-bench-missing-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scene = dir.join("s,k|y.obj");
    // Two unit triangles at opposite corners of a 10-unit box: every primary ray misses.
    std::fs::write(
        &scene,
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 10 10 10\nv 11 10 10\nv 10 11 10\nf 1 2 3\nf 4 5 6\n",
    )
    .unwrap();
    let tree = dir.join("t.bin");
    let s = scene.to_str().unwrap();
    let out = siroh(&[
        "build",
        s,
        "--heuristic",
        "siroh",
        "--out",
        tree.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (json, csv, md) = (dir.join("b.json"), dir.join("b.csv"), dir.join("b.md"));
    let out = siroh(&[
        "bench",
        s,
        "--tree",
        tree.to_str().unwrap(),
        "--frames",
        "1",
        "--max-rounds",
        "1",
        "--build-repeat",
        "1",
        "--size",
        "4x4",
        "--rays",
        "primary,shadow",
        "--quiet",
        "--json",
        json.to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
        "--md",
        md.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = v["results"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    for r in rows {
        assert_eq!(r["scene"], "s,k|y");
        assert!(r["optimize_effort"].is_null(), "{r}");
        let shadow = r["rays"] == "shadow";
        assert_eq!(r["ray_count"] == 0, shadow, "{r}");
        for f in [
            "gpu_ms_median",
            "gpu_ms_min",
            "gpu_ms_max",
            "mrays_per_s",
            "fps",
            "nodes_per_ray",
            "tris_per_ray",
            "measured_cost",
        ] {
            assert_eq!(r[f].is_null(), shadow, "{f}: {r}");
        }
        let file = r["heuristic"] == "siroh";
        assert_eq!(r["split"] == "file", file, "{r}");
        for f in ["build_ms", "build_ms_min", "build_ms_max"] {
            assert_eq!(r[f].is_null(), file, "{f}: {r}");
        }
    }
    for t in v["scenes"][0]["trees"].as_array().unwrap() {
        assert!(t["optimize_effort"].is_null(), "{t}");
    }
    // Markdown: the scene's cells escaped, every row as many cells as its header, no fabricated
    // zeros for the shadow rays and no Δ build for the tree from the file.
    let text = std::fs::read_to_string(&md).unwrap();
    assert!(
        stdout.contains(&text),
        "the printed tables are the Markdown"
    );
    let cells = |l: &str| {
        let (mut n, mut esc) = (0, false);
        for c in l.chars() {
            match c {
                _ if esc => esc = false,
                '\\' => esc = true,
                '|' => n += 1,
                _ => {}
            }
        }
        n
    };
    let paper = text
        .lines()
        .find(|l| l.starts_with("| s,k\\|y | 2 |"))
        .unwrap_or_else(|| panic!("{text}"));
    let head = text
        .lines()
        .find(|l| l.starts_with("| Scene | tris |"))
        .unwrap();
    assert_eq!(cells(paper), cells(head), "{paper}");
    assert!(
        paper.ends_with(" | – |"),
        "Δ build of the tree file: {paper}"
    );
    assert!(!paper.contains("-100"), "{paper}");
    let shadow: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with("| s,k\\|y | shadow |"))
        .collect();
    assert_eq!(shadow.len(), 2, "{text}");
    for l in shadow {
        assert!(l.contains("| 0 | – | – | – | – | – | – | – |"), "{l}");
    }
    // CSV: as many fields in every row as in the header (RFC 4180 quoting), undefined empty.
    let table = std::fs::read_to_string(&csv).unwrap();
    let fields = |l: &str| {
        let (mut n, mut quoted) = (1, false);
        for c in l.chars() {
            match c {
                '"' => quoted = !quoted,
                ',' if !quoted => n += 1,
                _ => {}
            }
        }
        n
    };
    let mut lines = table.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    for l in lines {
        assert_eq!(fields(l), header.len(), "{l}");
        assert!(l.starts_with("\"s,k|y\","), "{l}");
        // Past the quoted scene, the plain fields split at every comma.
        let rest: Vec<&str> = l["\"s,k|y\",".len()..].split(',').collect();
        let at = |name: &str| rest[col(name) - 1];
        assert_eq!(at("build_ms").is_empty(), at("split") == "file", "{l}");
        assert_eq!(at("fps").is_empty(), at("rays") == "shadow", "{l}");
        assert_eq!(
            at("nodes_per_ray").is_empty(),
            at("rays") == "shadow",
            "{l}"
        );
    }
    // bench-report writes the same files from the JSON alone.
    let (md2, csv2) = (dir.join("again.md"), dir.join("again.csv"));
    let out = siroh(&[
        "bench-report",
        json.to_str().unwrap(),
        "--md",
        md2.to_str().unwrap(),
        "--csv",
        csv2.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(std::fs::read_to_string(&md2).unwrap(), text);
    assert_eq!(std::fs::read_to_string(&csv2).unwrap(), table);
    // kernels and wide: the shadow rows traced nothing, so they have no time, speed, counts or
    // Δ (null, "–"), and the primary rows keep theirs.
    for cmd in ["kernels", "wide"] {
        let (json, md) = (
            dir.join(format!("{cmd}.json")),
            dir.join(format!("{cmd}.md")),
        );
        let mut args = vec![
            cmd,
            s,
            "--frames",
            "1",
            "--rounds",
            "1",
            "--size",
            "4x4",
            "--rays",
            "primary,shadow",
            "--heuristic",
            "sah",
            "--json",
            json.to_str().unwrap(),
            "--md",
            md.to_str().unwrap(),
        ];
        if cmd == "kernels" {
            args.extend(["--kernels", "watertight,while-while"]);
        } else {
            args.extend(["--width", "2,4"]);
        }
        let out = siroh(&args);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{cmd}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let rows = v["rows"].as_array().unwrap();
        assert_eq!(rows.len(), 4, "{cmd}: {v}");
        for r in rows {
            let shadow = r["rays"] == "shadow";
            assert_eq!(r["ray_count"] == 0, shadow, "{cmd}: {r}");
            for f in [
                "gpu_ms_median",
                "mrays_per_s",
                "nodes_per_ray",
                "tris_per_ray",
            ] {
                assert_eq!(r[f].is_null(), shadow, "{cmd} {f}: {r}");
            }
            if cmd == "kernels" && shadow {
                assert_eq!(r["verdict"], "no rays traced", "{r}");
                assert!(
                    r["delta_ci_pct"].is_null() && r["delta_pct"].is_null(),
                    "{r}"
                );
            }
            if cmd == "wide" && shadow {
                assert!(
                    r["vs_binary"].is_null() && r["vs_first_tree"].is_null(),
                    "{r}"
                );
            }
        }
        let md = std::fs::read_to_string(&md).unwrap();
        for table in [md.as_str(), &stdout] {
            let lines: Vec<&str> = table.lines().filter(|l| l.contains("shadow")).collect();
            assert_eq!(lines.len(), 2, "{cmd}: {table}");
            for l in lines {
                assert!(!l.contains("0.00") && l.contains('–'), "{cmd}: {l}");
            }
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Too few frames for a 95 % interval give no verdict, in the text and the JSON of bench,
/// kernels and wide, with a warning; a single paired sample shows no interval ("[–]") and null
/// bounds, and `wide` prints its verdicts.
#[test]
fn few_frames_and_single_samples_give_no_verdict() {
    let dir = std::env::temp_dir().join(format!("siroh-bench-few-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("b.json");
    let common = [
        "--size",
        "16x16",
        "--rays",
        "primary,shadow",
        "--quiet",
        "--json",
        json.to_str().unwrap(),
    ];
    let bench = |frames: &str, rounds: &str| {
        let mut args = vec![
            "bench",
            "cornell",
            "--frames",
            frames,
            "--repeat",
            rounds,
            "--max-rounds",
            rounds,
            "--build-repeat",
            "1",
        ];
        args.extend(common);
        let out = siroh(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        (
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
            v,
        )
    };
    let few = "too few frames for a 95 % interval (n = 3; ≥ 6 needed)";
    let (stdout, stderr, v) = bench("3", "2");
    assert!(
        stderr.contains("warning: --frames 3: too few frames"),
        "{stderr}"
    );
    assert!(
        !stdout.contains("| faster |") && !stdout.contains("| slower |"),
        "{stdout}"
    );
    assert_eq!(stdout.matches(&format!("| {few} |")).count(), 6, "{stdout}");
    let deltas = v["scenes"][0]["deltas"].as_array().unwrap();
    assert_eq!(deltas.len(), 4);
    for d in deltas {
        assert_eq!(d["verdict"], few, "{d}");
        assert!(d["ci_lo_pct"].is_f64() && d["ci_hi_pct"].is_f64(), "{d}");
    }
    // Three frames never give a 95 % interval, however many rounds: the bench stops at the
    // fewest rounds asked for (`--repeat 2`), not at the budget.
    assert_eq!(v["scenes"][0]["stopped"], "too-few-frames");
    assert_eq!(v["scenes"][0]["rounds"], 2);
    let (stdout, _, v) = bench("1", "1");
    assert!(
        stdout.contains(" % [–] | one paired sample: noise not measured |"),
        "{stdout}"
    );
    assert!(
        !stdout.contains(", -") && !stdout.contains(", +"),
        "no interval: {stdout}"
    );
    for d in v["scenes"][0]["deltas"].as_array().unwrap() {
        assert_eq!(d["verdict"], "one paired sample: noise not measured");
        for f in [
            "ci_lo_pct",
            "ci_hi_pct",
            "half_width_pct",
            "log_lo",
            "log_hi",
        ] {
            assert!(d[f].is_null(), "{f}: {d}");
        }
        assert!(d["delta_fps_pct"].is_f64());
    }
    for r in v["results"].as_array().unwrap() {
        assert!(
            r["delta_ci_lo_pct"].is_null() && r["delta_ci_hi_pct"].is_null(),
            "{r}"
        );
    }
    // kernels and wide: one frame of one round, and three frames.
    for (frames, verdict) in [("1", "one paired sample: noise not measured"), ("3", few)] {
        for cmd in ["kernels", "wide"] {
            let mut args = vec![cmd, "cornell", "--frames", frames, "--rounds", "1"];
            if cmd == "kernels" {
                args.extend(["--kernels", "watertight,watertight", "--heuristic", "sah"]);
            } else {
                args.extend(["--width", "2,4", "--heuristic", "sah,siroh"]);
            }
            args.extend(common.iter().filter(|a| **a != "--quiet"));
            let out = siroh(&args);
            let (stdout, stderr) = (
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr),
            );
            assert!(out.status.success(), "{cmd}: {stderr}");
            assert!(stderr.contains("warning: --frames"), "{cmd}: {stderr}");
            assert!(
                !stdout.contains("faster") && !stdout.contains("slower"),
                "{stdout}"
            );
            assert!(stdout.contains(verdict), "{cmd} {frames}: {stdout}");
            if frames == "1" {
                assert!(stdout.contains(" % [–] "), "{cmd}: {stdout}");
            }
            let v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
            let mut n = 0;
            for r in v["rows"].as_array().unwrap() {
                let cells: Vec<(&serde_json::Value, &serde_json::Value)> = if cmd == "kernels" {
                    if r["verdict"] == "baseline" {
                        assert!(r["delta_ci_pct"].is_null(), "{r}");
                        continue;
                    }
                    vec![(&r["verdict"], &r["delta_ci_pct"])]
                } else {
                    ["vs_binary", "vs_first_tree"]
                        .iter()
                        .filter(|k| !r[**k].is_null())
                        .map(|k| (&r[*k]["verdict"], &r[*k]["ci_pct"]))
                        .collect()
                };
                for (verd, ci) in cells {
                    n += 1;
                    assert_eq!(verd, verdict, "{cmd}: {r}");
                    assert_eq!(ci.is_null(), frames == "1", "{cmd}: {r}");
                }
            }
            assert!(n >= 2, "{cmd}: {v}");
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}
