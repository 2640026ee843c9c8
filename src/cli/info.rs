//! `siroh info`: Vulkan devices, the one that would be used, its limits, validation availability,
//! and optionally a timed prefix sum on it.

use serde::Serialize;

use super::CliResult;
use crate::gpu::{self, device, instance, DeviceInfo, Gpu, GpuOptions};

/// Arguments of `siroh info`.
#[derive(clap::Args, Debug)]
pub struct InfoArgs {
    /// Device to report as selected: an index (a number is always an index) or a name substring (default: discrete, integrated, CPU).
    #[arg(long)]
    pub device: Option<String>,
    /// Also run the prefix-sum kernel over this many million elements on the selected device, check it
    /// against the CPU and print its GPU time.
    #[arg(long, value_name = "MILLIONS")]
    pub scan: Option<f64>,
    /// Run under the Khronos validation layer (with --scan); fails on any validation message.
    #[arg(long)]
    pub validation: bool,
    /// Write the report as JSON to this file.
    #[arg(long)]
    pub json: Option<std::path::PathBuf>,
}

/// What `siroh info --json` writes.
#[derive(Serialize)]
struct InfoReport {
    devices: Vec<DeviceInfo>,
    /// Index of the device that would be used.
    selected: usize,
    /// The Khronos validation layer is installed.
    validation: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    scan: Option<ScanReport>,
}

#[derive(Serialize)]
struct ScanReport {
    elements: u32,
    repeats: usize,
    gpu_ms_median: f64,
    gpu_ms_min: f64,
    gpu_ms_max: f64,
    gelements_per_s: f64,
    correct: bool,
}

/// Run `siroh info`.
pub fn run(args: &InfoArgs) -> CliResult {
    crate::cli::common::check_outputs(&[("--json", args.json.as_deref())], &[])?;
    if let Some(m) = args.scan {
        check_scan(m)?;
    }
    let entry = instance::load_entry()?;
    let validation = instance::validation_available(&entry);
    drop(entry);
    let inst = gpu::Instance::new(&gpu::InstanceOptions::default())?;
    let devices: Vec<DeviceInfo> = device::enumerate(&inst)?
        .into_iter()
        .map(|(_, i)| i)
        .collect();
    drop(inst);
    let selected = device::select(&devices, args.device.as_deref())?;
    for d in &devices {
        let mark = if d.index == selected { "*" } else { " " };
        println!(
            "{mark} [{}] {} ({}), Vulkan {}, driver {}",
            d.index, d.name, d.device_type, d.api_version, d.driver
        );
        println!(
            "      subgroup {}, timestamp period {} ns ({} valid bits), maxStorageBufferRange {} B, \
             maxComputeWorkGroupInvocations {}, shared memory {} B",
            d.subgroup_size,
            d.timestamp_period_ns,
            d.timestamp_valid_bits,
            d.max_storage_buffer_range,
            d.max_compute_work_group_invocations,
            d.max_compute_shared_memory_size,
        );
        println!(
            "      maxPerStageDescriptorStorageBuffers {}, maxMemoryAllocationSize {} B, \
             maxBufferSize {}, device-local heap {} B, shaderFloat64 {}{}",
            d.max_per_stage_storage_buffers,
            d.max_memory_allocation_size,
            if d.max_buffer_size > 0 {
                format!("{} B", d.max_buffer_size)
            } else {
                "not reported".into()
            },
            d.device_local_heap_bytes,
            // Whether the watertight test's f64 fallback (`--kernel watertight-fp64`) can run.
            if d.shader_float64 {
                "yes (--kernel watertight-fp64 available)"
            } else {
                "no (--kernel watertight-fp64 unavailable)"
            },
            d.unusable
                .as_ref()
                .map(|u| format!(", UNUSABLE: {u}"))
                .unwrap_or_default()
        );
    }
    println!("selected: [{selected}] {}", devices[selected].name);
    println!(
        "validation layer (VK_LAYER_KHRONOS_validation): {}",
        if validation {
            "available"
        } else {
            "not installed"
        }
    );

    let scan = match args.scan {
        Some(m) => Some(run_scan(args, m)?),
        None => None,
    };
    if let Some(path) = &args.json {
        let report = InfoReport {
            devices,
            selected,
            validation,
            scan,
        };
        let text = serde_json::to_string_pretty(&report)?;
        crate::cli::common::write_file(path, &(text + "\n"))?;
    }
    Ok(())
}

/// `--scan M`: a number of millions of elements in (0, 256].
fn check_scan(millions: f64) -> Result<(), String> {
    if !(millions.is_finite() && millions > 0.0 && millions <= 256.0) {
        return Err(format!(
            "--scan {millions}: give a number of millions of elements in (0, 256]"
        ));
    }
    Ok(())
}

fn run_scan(
    args: &InfoArgs,
    millions: f64,
) -> Result<ScanReport, Box<dyn std::error::Error + Send + Sync>> {
    check_scan(millions)?;
    let n = (millions * 1e6).round().max(1.0) as u32;
    let gpu = Gpu::new(&GpuOptions {
        validation: args.validation,
        device: args.device.clone(),
        ..Default::default()
    })?;
    let data: Vec<u32> = (0..n)
        .map(|i| i.wrapping_mul(2_654_435_761) >> 20)
        .collect();
    let expected = gpu::scan::scan_cpu(&data);
    let scan = gpu::scan::Scan::new(&gpu, n)?;
    scan.run(&gpu, &data)?; // warm-up, not timed
    let repeats = 9;
    let mut times = Vec::with_capacity(repeats);
    let mut correct = true;
    for _ in 0..repeats {
        let r = scan.run(&gpu, &data)?;
        correct &= r.output == expected;
        times.push(r.gpu_ns * 1e-6);
    }
    times.sort_by(f64::total_cmp);
    let median = times[repeats / 2];
    let report = ScanReport {
        elements: n,
        repeats,
        gpu_ms_median: median,
        gpu_ms_min: times[0],
        gpu_ms_max: times[repeats - 1],
        gelements_per_s: n as f64 / (median * 1e-3) / 1e9,
        correct,
    };
    println!(
        "prefix sum of {n} u32 on {}: GPU {:.3} ms median (min {:.3}, max {:.3}, {} runs after warm-up), \
         {:.2} Gelem/s, {}",
        gpu.info().name,
        report.gpu_ms_median,
        report.gpu_ms_min,
        report.gpu_ms_max,
        repeats,
        report.gelements_per_s,
        if correct { "every element matches the CPU" } else { "MISMATCH against the CPU" }
    );
    let failures = gpu.log().failures();
    drop(scan);
    drop(gpu);
    if !correct {
        return Err("prefix sum on the GPU differs from the CPU".into());
    }
    if !failures.is_empty() {
        return Err(format!(
            "{} validation message(s), first: {}",
            failures.len(),
            failures[0]
        )
        .into());
    }
    Ok(report)
}
