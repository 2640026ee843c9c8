//! Running the `siroh` binary from the integration tests: the runner, the success check and a
//! per-process temporary folder, in one place.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs the `siroh` binary with `args`. `SIROH_SCENE_DIR` defaults to `../shared/scenes` beside
/// the checkout when the environment does not set it.
pub fn siroh(args: &[&str]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_siroh"));
    c.args(args);
    if std::env::var_os("SIROH_SCENE_DIR").is_none() {
        let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/scenes");
        c.env("SIROH_SCENE_DIR", d);
    }
    c.output().expect("run siroh")
}

/// The run's stdout, after asserting that it succeeded (else both streams in the failure).
pub fn ok(out: &Output) -> String {
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// `name` in a temporary folder of this process for the test file `tag` (created).
pub fn tmp_in(tag: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("siroh-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}
