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
