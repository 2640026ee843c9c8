//! Standard output that fails (no GPU needed): a reader that went away (`siroh build … | head`)
//! ends the command quietly after its work, its files written; a full device (`> /dev/full`) is
//! one error line and exit 1, the files written too. Never a panic (`src/out.rs`).

use std::path::Path;
use std::process::{Command, Stdio};

#[allow(dead_code)]
#[path = "support/cli.rs"]
mod cli;

fn build_cmd(json: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_siroh"));
    c.args(["build", "room", "--threads", "1", "--no-measures", "--json"])
        .arg(json);
    c
}

#[test]
fn a_closed_pipe_ends_quietly_with_the_files_written() {
    let json = cli::tmp_in("cli-output", "pipe.json");
    let _ = std::fs::remove_file(&json);
    let mut child = build_cmd(&json)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The reader goes away before the first line is written (loading and building come first).
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "exit {:?}: {err}", out.status.code());
    assert!(!err.contains("panicked"), "{err}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(v["sah_cost"].as_f64().unwrap() > 0.0, "{v}");
}

#[test]
fn a_full_stdout_is_one_error_line_with_the_files_written() {
    let Ok(full) = std::fs::OpenOptions::new().write(true).open("/dev/full") else {
        eprintln!("no /dev/full here: skipped");
        return;
    };
    let json = cli::tmp_in("cli-output", "full.json");
    let _ = std::fs::remove_file(&json);
    let out = build_cmd(&json).stdout(full).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(
        lines[0].starts_with("error: writing to standard output: "),
        "{err}"
    );
    assert!(std::fs::read_to_string(&json).unwrap().contains("sah_cost"));
}

/// Outputs a command cannot write, or two outputs naming one file, are refused before the work
/// starts (a default `accuracy` or `bench` run is minutes of work, lost when the write failed at
/// its end), in one line naming the flag and the path, exit 1, nothing written. Before: `build
/// room --json /proc/x.json` built and priced the tree first; `render --out F --png F` and `bench
/// --json F --csv F` exited 0 with the last writer's file.
#[test]
fn unwritable_and_clashing_outputs_fail_before_the_work() {
    let dir = cli::tmp_in("cli-output", "clash");
    std::fs::create_dir_all(&dir).unwrap();
    let f = |name: &str| dir.join(name).to_str().unwrap().to_string();
    let (exr, json, tree) = (f("same.exr"), f("t.json"), f("a-dir"));
    std::fs::create_dir_all(&tree).unwrap();
    let a_file = f("plain");
    std::fs::write(&a_file, "x").unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![
                "build".into(),
                "room".into(),
                "--json".into(),
                "/proc/x.json".into(),
            ],
            "--json /proc/x.json: cannot write in /proc",
        ),
        (
            vec![
                "render".into(),
                "room".into(),
                "--out".into(),
                exr.clone(),
                "--png".into(),
                exr.clone(),
            ],
            "--out and --png name the same file",
        ),
        (
            vec![
                "render".into(),
                "room".into(),
                "--png".into(),
                f("c.png"),
                "--out".into(),
                f("c.cost.png"),
            ],
            "--out and --png's cost map name the same file",
        ),
        (
            vec![
                "build".into(),
                "room".into(),
                "--out".into(),
                json.clone(),
                "--json".into(),
                format!("{}/../clash/t.json", dir.display()),
            ],
            "--json and --out name the same file",
        ),
        (
            vec![
                "bench".into(),
                "room".into(),
                "--json".into(),
                json.clone(),
                "--csv".into(),
                json.clone(),
            ],
            "--json and --csv name the same file",
        ),
        (
            vec![
                "validate".into(),
                "room".into(),
                "--json".into(),
                tree.clone(),
            ],
            "is a directory, not a file",
        ),
        (
            vec![
                "accuracy".into(),
                "room".into(),
                "--out".into(),
                a_file.clone(),
            ],
            "exists and is not a directory",
        ),
        (
            vec![
                "kernels".into(),
                "room".into(),
                "--md".into(),
                format!("{a_file}/x.md"),
            ],
            "is not a directory",
        ),
        // A scene named twice (its rows would be repeated under one name).
        (
            vec!["bench".into(), "room".into(), "room".into()],
            "scenes: room is named twice",
        ),
        // An image named for another format (a viewer would open it as that format).
        (
            vec![
                "render".into(),
                "room".into(),
                "--png".into(),
                f("preview.jpg"),
            ],
            "preview.jpg: the file is written as PNG; give it a name ending in .png",
        ),
        (
            vec![
                "render".into(),
                "room".into(),
                "--out".into(),
                f("image.png"),
            ],
            "image.png: the file is written as EXR; give it a name ending in .exr",
        ),
        (
            vec!["info".into(), "--scan".into(), "0".into()],
            "--scan 0: give a number of millions",
        ),
        // Options that would do nothing, and ranges named (not only "out of range").
        (
            vec!["build".into(), "room".into(), "--exact-everywhere".into()],
            "--exact-everywhere applies to --heuristic exact only",
        ),
        (
            vec![
                "build".into(),
                "room".into(),
                "--lookahead".into(),
                "56".into(),
            ],
            "lookahead = 56 (below the depth cap max_depth = 56) is out of range",
        ),
        (
            vec!["build".into(), "forest:0.5".into()],
            "is not a whole number of triangles",
        ),
    ];
    for (args, expect) in cases {
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        let t0 = std::time::Instant::now();
        let out = cli::siroh(&argv);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{argv:?}: {err}");
        let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
        assert_eq!(lines.len(), 1, "{argv:?}: {err}");
        assert!(
            lines[0].starts_with("error: ") && lines[0].contains(expect),
            "{argv:?}: {err}"
        );
        assert!(
            out.stdout.is_empty(),
            "{argv:?}: work was done first: {}",
            String::from_utf8_lossy(&out.stdout)
        );
        assert!(t0.elapsed().as_secs_f64() < 20.0, "{argv:?}");
    }
    assert!(!Path::new(&exr).exists() && !Path::new(&json).exists());
}
