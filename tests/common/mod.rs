//! Shared GPU test harness: every GPU test opens its device with the Khronos validation layer
//! (synchronization validation on) and fails if the debug messenger saw any error or warning,
//! including messages emitted while the device and instance are destroyed and allocator leaks.
#![allow(dead_code)]

use siroh::gpu::{Gpu, GpuOptions};

/// The device tests run on: `$SIROH_DEVICE` (index or name substring), else the default choice.
pub fn options(gpu_assisted: bool) -> GpuOptions {
    GpuOptions {
        validation: true,
        gpu_assisted,
        device: std::env::var("SIROH_DEVICE").ok(),
    }
}

/// Run `f` on a validated GPU, drop it, then assert that no validation message was recorded.
pub fn validated<R>(f: impl FnOnce(&Gpu) -> R) -> R {
    validated_with(options(false), f)
}

/// As [`validated`], with explicit options.
pub fn validated_with<R>(opts: GpuOptions, f: impl FnOnce(&Gpu) -> R) -> R {
    let gpu = Gpu::new(&opts).unwrap_or_else(|e| panic!("opening the GPU with validation: {e}"));
    assert!(gpu.validation(), "validation layer not active");
    let log = gpu.log();
    let r = f(&gpu);
    drop(gpu);
    let failures = log.failures();
    assert!(
        failures.is_empty(),
        "{} validation message(s):\n{}",
        failures.len(),
        failures
            .iter()
            .map(|m| m.to_string())
            .collect::<Vec<_>>()
            .join("\n")
    );
    r
}

/// Assert that a command failed with exactly one non-empty stderr line containing `expect`.
pub fn one_line_error(out: &std::process::Output, expect: &str) {
    assert!(!out.status.success(), "the command succeeded");
    let stderr = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<_> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected one error line, got:\n{stderr}");
    assert!(
        lines[0].starts_with("error: ") && lines[0].contains(expect),
        "{stderr}"
    );
}
