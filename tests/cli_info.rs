//! `siroh info` as a user runs it.

mod common;

use std::process::Command;

fn siroh() -> Command {
    Command::new(env!("CARGO_BIN_EXE_siroh"))
}

#[test]
fn info_json_lists_devices_with_every_field() {
    let dir = std::env::temp_dir().join(format!("siroh-info-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("info.json");
    let out = siroh()
        .args(["info", "--scan", "1", "--validation", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("selected:") && stdout.contains("every element matches the CPU"),
        "{stdout}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["validation"], true);
    let devices = v["devices"].as_array().unwrap();
    assert!(!devices.is_empty());
    let sel = v["selected"].as_u64().unwrap() as usize;
    assert!(sel < devices.len());
    for d in devices {
        for f in [
            "name",
            "type",
            "driver",
            "api_version",
            "subgroup_size",
            "timestamp_period_ns",
            "max_storage_buffer_range",
            "max_compute_work_group_invocations",
            "max_compute_shared_memory_size",
            "max_per_stage_storage_buffers",
            "max_memory_allocation_size",
            "max_buffer_size",
            "device_local_heap_bytes",
        ] {
            assert!(!d[f].is_null(), "device field {f} missing in {d}");
        }
    }
    let scan = &v["scan"];
    assert_eq!(scan["correct"], true);
    assert!(scan["gpu_ms_median"].as_f64().unwrap() > 0.0);
    assert!(scan["gpu_ms_min"].as_f64().unwrap() <= scan["gpu_ms_max"].as_f64().unwrap());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn no_loader_is_one_clear_line() {
    let out = siroh()
        .arg("info")
        .env("SIROH_VULKAN_LIBRARY", "/nonexistent/libvulkan.so.1")
        .output()
        .unwrap();
    common::one_line_error(&out, "no Vulkan loader");
}

#[test]
fn no_driver_is_one_clear_line() {
    let out = siroh()
        .arg("info")
        .env("VK_ICD_FILENAMES", "/nonexistent/icd.json")
        .env("VK_DRIVER_FILES", "/nonexistent/icd.json")
        .output()
        .unwrap();
    common::one_line_error(&out, "no usable Vulkan device");
}

#[test]
fn unknown_device_is_one_clear_line() {
    let out = siroh()
        .args(["info", "--device", "no-such-gpu"])
        .output()
        .unwrap();
    common::one_line_error(&out, "no-such-gpu");
}

#[test]
fn argument_errors_are_one_line() {
    common::one_line_error(
        &siroh()
            .args([
                "render",
                "room",
                "--heuristic",
                "bogus",
                "--png",
                "/tmp/x.png",
            ])
            .output()
            .unwrap(),
        "bogus",
    );
    common::one_line_error(
        &siroh().args(["info", "--no-such-flag"]).output().unwrap(),
        "--no-such-flag",
    );
    common::one_line_error(
        &siroh().args(["frobnicate"]).output().unwrap(),
        "frobnicate",
    );
    assert!(siroh().arg("--help").output().unwrap().status.success());
}
