//! Tree files as a user meets them (no GPU needed): `siroh build --out` writes the tree it built
//! (binary or JSON) and `--tree` reads back the identical nodes and primitive order; bad files and
//! trees of another scene are one clear line; a tree written from Python (scripts/tree_from_obj.py)
//! is accepted.

mod common;

use std::path::PathBuf;
use std::process::Command;

use siroh::bvh::{self, treefile, BuildConfig, Heuristic, SplitSearch};
use siroh::scene::{self, LoadOptions};

#[path = "support/cli.rs"]
mod cli;
use cli::{ok, siroh};

fn tmp(name: &str) -> PathBuf {
    cli::tmp_in("cli-trees", name)
}

/// The cost line and the shape line of `siroh build`'s summary, minus the build time.
fn costs(out: &str) -> String {
    out.lines()
        .filter(|l| l.starts_with("cost:") || l.starts_with("leaf sizes"))
        .map(|l| l.split("(priced").next().unwrap().to_string())
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn build_out_then_tree_reads_back_the_identical_tree() {
    let scene = scene::load("room", None, LoadOptions::default()).unwrap();
    let boxes = scene.boxes();
    for (h, name) in [
        (Heuristic::Siroh, "room.bin"),
        (Heuristic::Sah, "room.json"),
    ] {
        let path = tmp(name);
        let p = path.to_str().unwrap();
        let built = ok(&siroh(&[
            "build",
            "room",
            "--heuristic",
            h.name(),
            "--split",
            "sweep",
            "--out",
            p,
        ]));
        let cfg = BuildConfig {
            heuristic: h,
            split: SplitSearch::Sweep,
            ..BuildConfig::default()
        };
        let want = bvh::build(&boxes, &cfg).unwrap();
        let got = treefile::read(&path).unwrap();
        assert_eq!(got.heuristic, h);
        assert_eq!(got.bvh.nodes, want.nodes, "{name}");
        assert_eq!(got.bvh.prim_order, want.prim_order, "{name}");
        let read = ok(&siroh(&["build", "room", "--tree", p]));
        assert!(read.contains(&format!("tree: {h} file")), "{read}");
        // Not built here: no build time, in the text or the JSON.
        assert!(
            read.contains("read from a tree file (not built here)"),
            "{read}"
        );
        assert!(!read.contains("built in"), "{read}");
        let json = tmp(&format!("{name}.report.json"));
        ok(&siroh(&[
            "build",
            "room",
            "--tree",
            p,
            "--no-measures",
            "--json",
            json.to_str().unwrap(),
        ]));
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert!(v["build_ms"].is_null(), "{v}");
        assert_eq!(v["split"], "file");
        assert_eq!(costs(&read), costs(&built), "{name}");
        // --tree with --out converts; the content is unchanged.
        let other = tmp(&format!(
            "{name}.converted{}",
            if name.ends_with("json") {
                ".bin"
            } else {
                ".json"
            }
        ));
        ok(&siroh(&[
            "build",
            "room",
            "--tree",
            p,
            "--out",
            other.to_str().unwrap(),
        ]));
        assert_eq!(treefile::read(&other).unwrap().bvh.nodes, want.nodes);
    }
}

/// A fitted (`rays`) tree read back is priced under its own metric, with the same cost (the
/// field is a function of the scene); build options a tree file makes meaningless are refused,
/// not silently ignored (`--max-leaf` only with `--width`, whose collapse it shapes).
#[test]
fn a_fitted_tree_reads_back_with_its_cost_and_ignored_options_are_refused() {
    let path = tmp("room_rays.bin");
    let p = path.to_str().unwrap();
    let built = ok(&siroh(&[
        "build",
        "room",
        "--heuristic",
        "rays",
        "--no-measures",
        "--out",
        p,
    ]));
    let json = tmp("room_rays.report.json");
    let read = ok(&siroh(&[
        "build",
        "room",
        "--tree",
        p,
        "--no-measures",
        "--json",
        json.to_str().unwrap(),
    ]));
    assert!(costs(&built).contains(" rays "), "{built}");
    assert_eq!(costs(&read), costs(&built));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(v["rays_cost"].as_f64().is_some_and(|c| c > 0.0), "{v}");
    assert!(v["fitted"].is_object(), "{v}");
    for extra in [
        &["--heuristic", "siroh"][..],
        &["--split", "sweep"],
        &["--bins", "8"],
        &["--exact-everywhere"],
    ] {
        let mut args = vec!["build", "room", "--tree", p];
        args.extend_from_slice(extra);
        let out = siroh(&args);
        assert!(!out.status.success(), "{extra:?} accepted with --tree");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("cannot be used with"), "{extra:?}: {err}");
    }
    let out = siroh(&["build", "room", "--tree", p, "--max-leaf", "2"]);
    common::one_line_error(&out, "--max-leaf");
    ok(&siroh(&[
        "build",
        "room",
        "--tree",
        p,
        "--max-leaf",
        "2",
        "--width",
        "4",
        "--no-measures",
    ]));
}

#[test]
fn bad_tree_files_are_one_clear_line() {
    let good = tmp("good.bin");
    ok(&siroh(&["build", "room", "--out", good.to_str().unwrap()]));
    let bytes = std::fs::read(&good).unwrap();
    let write = |name: &str, b: &[u8]| {
        let p = tmp(name);
        std::fs::write(&p, b).unwrap();
        p
    };
    let mut magic = bytes.clone();
    magic[..8].copy_from_slice(b"NOTATREE");
    let mut loose = bytes.clone();
    // Node 1's box grown: no longer tight (and sticking out of the root).
    let at = 32 + 32;
    let x = f32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) - 1.0;
    loose[at..at + 4].copy_from_slice(&x.to_le_bytes());
    let cases: Vec<(PathBuf, &str)> = vec![
        (
            write("short.bin", &bytes[..bytes.len() - 3]),
            "does not match the header's",
        ),
        (write("magic.bin", &magic), "magic \"NOTATREE\""),
        (write("empty.bin", b""), "empty file"),
        (
            write("bad.json", b"{\"format\":\"siroh-bvh\"}"),
            "JSON: missing field",
        ),
        (write("loose.bin", &loose), "node 0: child 1 box sticks out"),
        (tmp("missing.bin"), "missing.bin"),
    ];
    for (path, want) in &cases {
        let out = siroh(&["build", "room", "--tree", path.to_str().unwrap()]);
        common::one_line_error(&out, want);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains(path.file_name().unwrap().to_str().unwrap()),
            "{stderr}"
        );
    }
    // A tree of another scene: the primitive count, then the boxes.
    let out = siroh(&["build", "cornell", "--tree", good.to_str().unwrap()]);
    common::one_line_error(
        &out,
        "not a tree of scene `cornell`: the tree has 1200 primitives, the scene 30 triangles",
    );
    let room = scene::load("room", None, LoadOptions::default()).unwrap();
    // Same count, other triangles: room with every triangle moved.
    let moved = tmp("moved.obj");
    let mut obj = String::new();
    for t in &room.triangles {
        for v in t.v {
            obj += &format!("v {} {} {}\n", v.x + 0.5, v.y, v.z);
        }
    }
    for i in 0..room.triangles.len() {
        obj += &format!("f {} {} {}\n", 3 * i + 1, 3 * i + 2, 3 * i + 3);
    }
    std::fs::write(&moved, obj).unwrap();
    let out = siroh(&[
        "build",
        moved.to_str().unwrap(),
        "--tree",
        good.to_str().unwrap(),
    ]);
    common::one_line_error(&out, "not a tree of scene `moved`");
    assert!(String::from_utf8_lossy(&out.stderr).contains("not tight"));
}

#[test]
fn a_tree_written_from_python_is_accepted() {
    if Command::new("python3").arg("--version").output().is_err() {
        eprintln!("SKIPPED: python3 not found, scripts/tree_from_obj.py not run");
        return;
    }
    // A jittered grid of triangles as a one-object OBJ.
    let mut rng = common::Lcg(11);
    let mut obj = String::new();
    let n = 500;
    for i in 0..n {
        let c = glam::Vec3::new((i % 10) as f32, (i / 10 % 10) as f32, (i / 100) as f32);
        for _ in 0..3 {
            let v = c + rng.v();
            obj += &format!("v {} {} {}\n", v.x, v.y, v.z);
        }
    }
    for i in 0..n {
        obj += &format!("f {} {} {}\n", 3 * i + 1, 3 * i + 2, 3 * i + 3);
    }
    let mesh = tmp("grid.obj");
    std::fs::write(&mesh, obj).unwrap();
    let tree = tmp("python.bin");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/tree_from_obj.py");
    let py = Command::new("python3")
        .args([
            script,
            mesh.to_str().unwrap(),
            tree.to_str().unwrap(),
            "siroh",
        ])
        .output()
        .unwrap();
    assert!(
        py.status.success(),
        "{}",
        String::from_utf8_lossy(&py.stderr)
    );
    let out = ok(&siroh(&[
        "build",
        mesh.to_str().unwrap(),
        "--tree",
        tree.to_str().unwrap(),
    ]));
    assert!(
        out.contains("tree: siroh file") && out.contains(&format!("{n} triangles")),
        "{out}"
    );
}

#[test]
fn build_with_lookahead_writes_the_library_tree_and_rejects_the_exact_metric() {
    // `siroh build --lookahead` builds what `BuildConfig::lookahead` builds, says so in the
    // summary and the JSON; with a metric it does not apply to it is one clear error line.
    let scene = scene::load("room", None, LoadOptions::default()).unwrap();
    let boxes = scene.boxes();
    let (path, json) = (tmp("lookahead.bin"), tmp("lookahead.json"));
    let out = ok(&siroh(&[
        "build",
        "room",
        "--heuristic",
        "siroh",
        "--split",
        "sweep",
        "--lookahead",
        "6",
        "--no-measures",
        "--out",
        path.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]));
    assert!(out.contains("tree: siroh sweep lookahead 6,"), "{out}");
    let cfg = BuildConfig {
        heuristic: Heuristic::Siroh,
        split: SplitSearch::Sweep,
        lookahead: 6,
        ..BuildConfig::default()
    };
    let want = bvh::build(&boxes, &cfg).unwrap();
    let got = treefile::read(&path).unwrap();
    assert_eq!(got.bvh.nodes, want.nodes);
    assert_eq!(got.bvh.prim_order, want.prim_order);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(report["lookahead"], 6, "{report}");
    let out = siroh(&["build", "room", "--heuristic", "exact", "--lookahead", "2"]);
    common::one_line_error(&out, "lookahead = 2 (sah, siroh and rays only, not exact)");
}

#[test]
fn build_with_optimize_fast_writes_the_library_tree_and_names_the_effort() {
    // `--optimize=fast` builds what `BuildConfig { optimize_effort: Fast }` builds and says so;
    // `--optimize SCENE` still takes SCENE as the scene (the effort needs `=`); a bad effort is
    // one clear error line.
    let scene = scene::load("room", None, LoadOptions::default()).unwrap();
    let boxes = scene.boxes();
    let (path, json) = (tmp("fast.bin"), tmp("fast.json"));
    let out = ok(&siroh(&[
        "build",
        "room",
        "--optimize=fast",
        "--no-measures",
        "--out",
        path.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]));
    assert!(
        out.contains("tree: sah binned (32 bins) optimized (fast),"),
        "{out}"
    );
    let cfg = BuildConfig {
        optimize: true,
        optimize_effort: bvh::Effort::Fast,
        ..BuildConfig::default()
    };
    let want = bvh::build(&boxes, &cfg).unwrap();
    let got = treefile::read(&path).unwrap();
    assert_eq!(got.bvh.nodes, want.nodes);
    assert_eq!(got.bvh.prim_order, want.prim_order);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(report["optimize_effort"], "fast", "{report}");
    assert_eq!(
        report["optimize_report"][0]["config"]["reinsert_fraction"],
        0.1
    );
    let out = ok(&siroh(&[
        "build",
        "--optimize",
        "room",
        "--no-measures",
        "--no-exact",
    ]));
    assert!(
        out.contains("tree: sah binned (32 bins) optimized,"),
        "{out}"
    );
    // `--optimize=single` likewise: the library's single-start tree, named in the summary.
    let single = tmp("single.bin");
    let out = ok(&siroh(&[
        "build",
        "room",
        "--optimize=single",
        "--no-measures",
        "--no-exact",
        "--out",
        single.to_str().unwrap(),
    ]));
    assert!(
        out.contains("tree: sah binned (32 bins) optimized (single),"),
        "{out}"
    );
    let want = bvh::build(
        &boxes,
        &BuildConfig {
            optimize: true,
            optimize_effort: bvh::Effort::Single,
            ..BuildConfig::default()
        },
    )
    .unwrap();
    assert_eq!(treefile::read(&single).unwrap().bvh.nodes, want.nodes);
    let out = siroh(&["build", "room", "--optimize=slow"]);
    common::one_line_error(
        &out,
        "unknown optimizer effort `slow` (full, fast or single)",
    );
}
