//! The Vulkan runtime end to end on the default device (lavapipe on a machine without a GPU), under
//! the validation layer.

mod common;

use ash::vk;
use gpu_allocator::MemoryLocation;
use siroh::gpu::scan::{scan_cpu, Scan, BLOCK};
use siroh::gpu::Gpu;

const POISON: u32 = 0xDEAD_BEEF;

fn input(n: u32) -> Vec<u32> {
    (0..n)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 7) ^ 0x5bd1e995)
        .collect()
}

fn poisoned_scan(gpu: &Gpu, n: u32) -> siroh::gpu::scan::ScanRun {
    let scan = Scan::new(gpu, n).expect("prepare scan");
    gpu.run("poison", |r| {
        for b in scan.level_buffers() {
            r.fill(b, POISON);
        }
        Ok(())
    })
    .expect("poison");
    let data = input(n);
    let run = scan.run(gpu, &data).expect("scan");
    let expected = scan_cpu(&data);
    assert_eq!(run.output.len(), expected.len());
    if let Some(i) = (0..expected.len()).find(|&i| run.output[i] != expected[i]) {
        panic!(
            "n = {n}: element {i} is {:#x}, expected {:#x}",
            run.output[i], expected[i]
        );
    }
    run
}

#[test]
fn prefix_sum_matches_cpu_on_every_element_of_millions() {
    common::validated(|gpu| {
        let n = 3_000_017;
        let run = poisoned_scan(gpu, n);
        // Plausible: positive, and not slower than 1 µs per element nor faster than 1 ps per element.
        assert!(
            run.gpu_ns > n as f64 * 1e-3,
            "GPU time {} ns is implausibly small",
            run.gpu_ns
        );
        assert!(
            run.gpu_ns < n as f64 * 1e3,
            "GPU time {} ns is implausibly large",
            run.gpu_ns
        );
    });
}

#[test]
fn prefix_sum_at_block_boundaries() {
    common::validated(|gpu| {
        for n in [
            1,
            2,
            BLOCK - 1,
            BLOCK,
            BLOCK + 1,
            BLOCK * BLOCK,
            BLOCK * BLOCK + 1,
        ] {
            poisoned_scan(gpu, n);
        }
    });
}

#[test]
fn prefix_sum_under_gpu_assisted_validation() {
    common::validated_with(common::options(true), |gpu| {
        poisoned_scan(gpu, 70_001);
    });
}

#[test]
fn planted_api_error_is_caught() {
    let gpu = Gpu::new(&common::options(false)).expect("gpu");
    let log = gpu.log();
    assert!(log.failures().is_empty());
    // VUID-VkBufferCreateInfo-usage-requiredbitmask: usage must not be 0. Harmless to the driver.
    let info = vk::BufferCreateInfo::default()
        .size(256)
        .usage(vk::BufferUsageFlags::empty());
    // SAFETY: a deliberately invalid create info; the buffer (if any) is destroyed at once.
    unsafe {
        if let Ok(b) = gpu.device.raw().create_buffer(&info, None) {
            gpu.device.raw().destroy_buffer(b, None);
        }
    }
    let failures = log.failures();
    assert!(
        failures
            .iter()
            .any(|m| m.severity == "error" && m.id.contains("VkBufferCreateInfo-usage")),
        "the planted error was not reported: {failures:?}"
    );
}

#[test]
fn planted_synchronization_hazard_is_caught() {
    let gpu = Gpu::new(&common::options(false)).expect("gpu");
    let log = gpu.log();
    let scan = Scan::new(&gpu, 1000).expect("scan");
    let levels = scan.level_buffers();
    let out = gpu
        .buffer(
            "hazard readback",
            levels[0].size,
            vk::BufferUsageFlags::TRANSFER_DST,
            MemoryLocation::GpuToCpu,
        )
        .expect("buffer");
    // A fill (transfer write) followed by a copy reading the same buffer with no barrier between:
    // a read-after-write hazard that only synchronization validation reports.
    gpu.run("planted hazard", |r| {
        r.fill(&levels[0], 7);
        r.copy(&levels[0], &out, levels[0].size);
        Ok(())
    })
    .expect("submit");
    let failures = log.failures();
    assert!(
        failures.iter().any(|m| m.id.contains("SYNC-HAZARD")),
        "the planted hazard was not reported: {failures:?}"
    );
}

#[test]
fn bad_requests_are_errors_not_panics() {
    common::validated(|gpu| {
        let e = gpu
            .buffer(
                "empty",
                0,
                vk::BufferUsageFlags::STORAGE_BUFFER,
                MemoryLocation::GpuOnly,
            )
            .err()
            .expect("zero-size buffer must fail");
        assert!(e.to_string().contains("size 0"), "{e}");
        let e = gpu
            .kernel("no-such-kernel", "base", 1, 0)
            .err()
            .expect("unknown kernel must fail");
        assert!(e.to_string().contains("no-such-kernel"), "{e}");
        let e = Scan::new(gpu, 0).err().expect("empty scan must fail");
        assert!(e.to_string().contains("0 elements"), "{e}");
        let opts = siroh::gpu::GpuOptions {
            device: Some("no such device name".into()),
            ..Default::default()
        };
        let e = Gpu::new(&opts).err().expect("unknown device must fail");
        assert!(e.to_string().contains("matches no device"), "{e}");
        // Past the device-local heap (or the largest allocation): one error naming size and limit,
        // before any memory is taken; the heap's count is back where it was after the refusal.
        let info = gpu.info().clone();
        let huge = info
            .device_local_heap_bytes
            .max(info.max_memory_allocation_size)
            + 16;
        let e = gpu
            .buffer(
                "huge",
                huge,
                vk::BufferUsageFlags::TRANSFER_DST,
                MemoryLocation::GpuOnly,
            )
            .err()
            .expect("a buffer past the heap must fail");
        let e = e.to_string();
        assert!(e.contains(&format!("{huge} bytes")), "{e}");
        assert!(
            e.contains(&format!(
                "device-local heap ({} bytes)",
                info.device_local_heap_bytes
            )) || e.contains("maxMemoryAllocationSize"),
            "{e}"
        );
        let small = gpu
            .buffer(
                "small",
                info.device_local_heap_bytes.min(1 << 20),
                vk::BufferUsageFlags::TRANSFER_DST,
                MemoryLocation::GpuOnly,
            )
            .expect("a small buffer still fits");
        drop(small);
        // A chunk limit below any element is refused when the device is opened.
        let opts = siroh::gpu::GpuOptions {
            max_chunk_bytes: Some(16),
            ..Default::default()
        };
        let e = Gpu::new(&opts)
            .err()
            .expect("a 16-byte chunk limit must fail");
        assert!(e.to_string().contains("16 bytes"), "{e}");
    });
}

#[test]
fn timestamps_measure_elapsed_work() {
    common::validated(|gpu| {
        let ts = gpu.timestamps(4).expect("timestamps");
        let big = Scan::new(gpu, 2_000_000).expect("scan");
        let data = input(2_000_000);
        let run = big.run(gpu, &data).expect("run");
        assert!(run.gpu_ns > 0.0);
        // Two empty intervals cost far less than the scan.
        gpu.run("empty intervals", |r| {
            r.reset_timestamps(&ts);
            r.timestamp(&ts, 0);
            r.timestamp(&ts, 1);
            Ok(())
        })
        .expect("submit");
        let empty = ts.intervals_ns([0]).expect("read")[0];
        assert!(
            empty >= 0.0 && empty < run.gpu_ns,
            "empty interval {empty} ns vs scan {} ns",
            run.gpu_ns
        );
        assert!(
            ts.elapsed_ns(u64::MAX - 1, 1) > 0.0,
            "wrap-around of the valid bits"
        );
    });
}
