//! A hierarchical inclusive prefix sum (wrapping `u32` addition) on the GPU: the small kernel that
//! does real work, used to prove the runtime end to end and to time a device (`siroh info --scan`).

use ash::vk;

use super::{Buffer, Gpu, Kernel, Result};

/// Elements one workgroup scans (`WORKGROUP_SIZE` invocations × 4 elements, as in `glsl/scan.comp`).
pub const BLOCK: u32 = crate::constants::WORKGROUP_SIZE * 4;

/// Push constants of `glsl/scan.comp`.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct ScanPush {
    /// Elements at this level.
    n: u32,
    /// 0: scan blocks and write block totals; 1: add the scanned totals of earlier blocks.
    mode: u32,
}

/// The inclusive prefix sum of `data` computed on the CPU (the reference).
pub fn scan_cpu(data: &[u32]) -> Vec<u32> {
    let mut acc = 0u32;
    data.iter()
        .map(|&x| {
            acc = acc.wrapping_add(x);
            acc
        })
        .collect()
}

/// Scan results: the output and the GPU time of the scan dispatches alone.
pub struct ScanRun {
    /// Inclusive prefix sums.
    pub output: Vec<u32>,
    /// GPU nanoseconds from before the first dispatch to after the last (timestamps).
    pub gpu_ns: f64,
}

/// A prepared scan of `n` elements: kernel, level buffers and bindings made once, so that repeated
/// runs time only the dispatches.
pub struct Scan {
    kernel: Kernel,
    /// Level buffers: `levels[0]` holds the data, `levels[i+1]` the block totals of level i.
    levels: Vec<Buffer>,
    sizes: Vec<u32>,
    bindings: Vec<super::Bindings>,
    timestamps: super::Timestamps,
}

impl Scan {
    /// Prepare a scan of `n` (> 0) elements.
    pub fn new(gpu: &Gpu, n: u32) -> Result<Self> {
        let max_groups = gpu.info().max_compute_work_group_count[0];
        if n == 0 || n.div_ceil(BLOCK) > max_groups {
            return Err(super::Error::Invalid(format!(
                "prefix sum of {n} elements: need 1..={} on this device ({max_groups} workgroups of {BLOCK})",
                max_groups as u64 * BLOCK as u64
            )));
        }
        let kernel = gpu.kernel("scan", "base", 2, std::mem::size_of::<ScanPush>() as u32)?;
        let usage = vk::BufferUsageFlags::STORAGE_BUFFER
            | vk::BufferUsageFlags::TRANSFER_SRC
            | vk::BufferUsageFlags::TRANSFER_DST;
        let mut sizes = vec![n];
        while *sizes.last().unwrap_or(&1) > BLOCK {
            let last = *sizes.last().unwrap_or(&1);
            sizes.push(last.div_ceil(BLOCK));
        }
        // The top level scans in one block and writes its single total to a final 1-element buffer.
        sizes.push(1);
        let mut levels = Vec::new();
        for (i, &s) in sizes.iter().enumerate() {
            levels.push(gpu.buffer(
                &format!("scan level {i}"),
                s as u64 * 4,
                usage,
                gpu_allocator::MemoryLocation::GpuOnly,
            )?);
        }
        let bindings = (0..levels.len() - 1)
            .map(|i| kernel.bind(&[&levels[i], &levels[i + 1]]))
            .collect::<Result<Vec<_>>>()?;
        let timestamps = gpu.timestamps(2)?;
        Ok(Self {
            kernel,
            levels,
            sizes,
            bindings,
            timestamps,
        })
    }

    /// Scan `data` (length `n`): upload, dispatch every level between two timestamps, read back.
    pub fn run(&self, gpu: &Gpu, data: &[u32]) -> Result<ScanRun> {
        if data.len() != self.sizes[0] as usize {
            return Err(super::Error::Invalid(format!(
                "scan prepared for {} elements, got {}",
                self.sizes[0],
                data.len()
            )));
        }
        let staging = gpu.upload("scan input", data, vk::BufferUsageFlags::TRANSFER_SRC)?;
        let bytes = self.levels[0].size;
        gpu.run("prefix sum", |r| {
            r.copy(&staging, &self.levels[0], bytes);
            r.reset_timestamps(&self.timestamps);
            r.barrier();
            r.timestamp(&self.timestamps, 0);
            self.record(r);
            r.timestamp(&self.timestamps, 1);
            Ok(())
        })?;
        let output = gpu.download(&self.levels[0], data.len())?;
        let gpu_ns = self.timestamps.intervals_ns([0])?[0];
        Ok(ScanRun { output, gpu_ns })
    }

    /// Record the scan of the data already in level 0 (every level's dispatch, with barriers) into
    /// `r`: for callers whose data is written on the device.
    pub fn record(&self, r: &mut super::Recorder) {
        let push = |n: u32, mode: u32| bytemuck::bytes_of(&ScanPush { n, mode }).to_vec();
        let depth = self.levels.len() - 1;
        for i in 0..depth {
            let n = self.sizes[i];
            r.dispatch(
                &self.kernel,
                &self.bindings[i],
                &push(n, 0),
                [n.div_ceil(BLOCK), 1, 1],
            );
            r.barrier();
        }
        for i in (0..depth.saturating_sub(1)).rev() {
            let n = self.sizes[i];
            r.dispatch(
                &self.kernel,
                &self.bindings[i],
                &push(n, 1),
                [n.div_ceil(BLOCK), 1, 1],
            );
            r.barrier();
        }
    }

    /// Every level buffer (level 0 is the data), e.g. to poison them before a run in tests.
    pub fn level_buffers(&self) -> &[Buffer] {
        &self.levels
    }
}
