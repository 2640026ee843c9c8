//! The Vulkan runtime on `ash`: instance with optional validation ([`instance`], [`validation`]),
//! device choice ([`device`]), buffers through `gpu-allocator` ([`memory`]), compute pipelines
//! ([`pipeline`]), timestamps ([`timing`]) and command submission ([`Gpu::run`]).
//!
//! Ownership: every object holds an `Arc<Device>`, the device an `Arc<Instance>`, so destruction
//! runs in reverse creation order whatever order the owners drop in.

pub mod device;
pub mod error;
pub mod instance;
pub mod memory;
pub mod pipeline;
pub mod rounding;
pub mod scan;
pub mod spawn;
pub mod timing;
pub mod trace;
pub mod validation;
pub mod wide;

use std::sync::Arc;
use std::time::Duration;

use ash::vk;
use gpu_allocator::MemoryLocation;

pub use device::{Device, DeviceInfo};
pub use error::{Error, Result};
pub use instance::{Instance, InstanceOptions};
pub use memory::Buffer;
pub use pipeline::{Bindings, Kernel};
pub use timing::Timestamps;
pub use validation::{Message, MessageLog};

use error::VkContext;

/// How to open the GPU.
#[derive(Clone, Debug, Default)]
pub struct GpuOptions {
    /// Khronos validation layer with synchronization validation.
    pub validation: bool,
    /// GPU-assisted validation as well (slow; implies `validation`).
    pub gpu_assisted: bool,
    /// `--device`: an index (a number is always one) or a name substring.
    pub device: Option<String>,
    /// Test only: split arrays larger than this many bytes (instead of the device's
    /// `maxStorageBufferRange`) so that small scenes exercise the split kernels. `None`: the
    /// environment variable `SIROH_MAX_CHUNK_BYTES` if set, else the device's limit.
    pub max_chunk_bytes: Option<u64>,
}

/// Limit for one submission to finish.
const SUBMIT_TIMEOUT: Duration = Duration::from_secs(900);

/// An open device with one command buffer and a fence for synchronous submissions.
pub struct Gpu {
    /// The device (and through it the instance).
    pub device: Arc<Device>,
    pool: vk::CommandPool,
    cmd: vk::CommandBuffer,
    fence: vk::Fence,
}

impl Gpu {
    /// Open the device `opts` asks for.
    pub fn new(opts: &GpuOptions) -> Result<Self> {
        let instance = Instance::new(&InstanceOptions {
            validation: opts.validation,
            gpu_assisted: opts.gpu_assisted,
        })?;
        let mut devices = device::enumerate(&instance)?;
        let infos: Vec<DeviceInfo> = devices.iter().map(|(_, i)| i.clone()).collect();
        let chosen = device::select(&infos, opts.device.as_deref())?;
        let (physical, info) = devices.swap_remove(chosen);
        let range = info.max_storage_buffer_range as u64;
        let asked = match opts.max_chunk_bytes {
            Some(b) => Some(b),
            None => match std::env::var("SIROH_MAX_CHUNK_BYTES") {
                Ok(v) => Some(v.trim().parse::<u64>().map_err(|_| {
                    Error::Invalid(format!("SIROH_MAX_CHUNK_BYTES={v:?} is not a byte count"))
                })?),
                Err(_) => None,
            },
        };
        if let Some(b) = asked {
            if b < 256 {
                return Err(Error::Invalid(format!(
                    "a chunk limit of {b} bytes is below the 256 bytes of one element of every array"
                )));
            }
        }
        let chunk_bytes = asked.map_or(range, |b| b.min(range));
        let device = Device::new(instance, physical, info, chunk_bytes)?;
        let raw = device.raw();
        // SAFETY (this block): valid create infos; each handle is destroyed in Drop (or below on error).
        let pool = unsafe {
            raw.create_command_pool(
                &vk::CommandPoolCreateInfo::default()
                    .queue_family_index(device.queue_family)
                    .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER),
                None,
            )
        }
        .vk("vkCreateCommandPool", "siroh")?;
        let mut gpu = Self {
            device: device.clone(),
            pool,
            cmd: vk::CommandBuffer::null(),
            fence: vk::Fence::null(),
        };
        gpu.cmd = unsafe {
            raw.allocate_command_buffers(
                &vk::CommandBufferAllocateInfo::default()
                    .command_pool(pool)
                    .level(vk::CommandBufferLevel::PRIMARY)
                    .command_buffer_count(1),
            )
        }
        .vk("vkAllocateCommandBuffers", "siroh")?[0];
        gpu.fence = unsafe { raw.create_fence(&vk::FenceCreateInfo::default(), None) }
            .vk("vkCreateFence", "siroh")?;
        Ok(gpu)
    }

    /// The chosen device's description.
    pub fn info(&self) -> &DeviceInfo {
        &self.device.info
    }

    /// The validation message log (shared; outlives this `Gpu` if cloned).
    pub fn log(&self) -> Arc<MessageLog> {
        self.device.instance.log().clone()
    }

    /// Whether the validation layer is on.
    pub fn validation(&self) -> bool {
        self.device.instance.validation
    }

    /// A buffer in `location`.
    pub fn buffer(
        &self,
        name: &str,
        size: u64,
        usage: vk::BufferUsageFlags,
        location: MemoryLocation,
    ) -> Result<Buffer> {
        Buffer::new(&self.device, name, size, usage, location)
    }

    /// A device-local storage buffer filled with `data` through a staging buffer.
    pub fn upload<T: bytemuck::Pod>(
        &self,
        name: &str,
        data: &[T],
        usage: vk::BufferUsageFlags,
    ) -> Result<Buffer> {
        let bytes = std::mem::size_of_val(data) as u64;
        let dst = self.buffer(
            name,
            bytes,
            usage | vk::BufferUsageFlags::TRANSFER_DST,
            MemoryLocation::GpuOnly,
        )?;
        let mut staging = self.buffer(
            &format!("{name} (staging)"),
            bytes,
            vk::BufferUsageFlags::TRANSFER_SRC,
            MemoryLocation::CpuToGpu,
        )?;
        staging.write(data)?;
        self.run(&format!("upload {name}"), |r| {
            r.copy(&staging, &dst, bytes);
            Ok(())
        })?;
        Ok(dst)
    }

    /// Read `count` elements of a device-local buffer back through a staging buffer.
    pub fn download<T: bytemuck::Pod>(&self, src: &Buffer, count: usize) -> Result<Vec<T>> {
        let bytes = (count * std::mem::size_of::<T>()) as u64;
        if bytes > src.size {
            return Err(Error::Invalid(format!(
                "buffer {:?}: reading {bytes} bytes of {}",
                src.name, src.size
            )));
        }
        let staging = self.buffer(
            &format!("{} (readback)", src.name),
            bytes.max(1),
            vk::BufferUsageFlags::TRANSFER_DST,
            MemoryLocation::GpuToCpu,
        )?;
        self.run(&format!("download {}", src.name), |r| {
            r.copy(src, &staging, bytes);
            Ok(())
        })?;
        staging.read(count)
    }

    /// A compute kernel (see [`Kernel::new`]).
    pub fn kernel(
        &self,
        kernel: &str,
        variant: &str,
        buffers: u32,
        push_bytes: u32,
    ) -> Result<Kernel> {
        Kernel::new(&self.device, kernel, variant, buffers, push_bytes)
    }

    /// A timestamp pool of `count` queries.
    pub fn timestamps(&self, count: u32) -> Result<Timestamps> {
        Timestamps::new(&self.device, count)
    }

    /// Record commands with `record`, submit them, and wait until they finished.
    pub fn run(&self, what: &str, record: impl FnOnce(&mut Recorder) -> Result<()>) -> Result<()> {
        let raw = self.device.raw();
        // SAFETY: the previous submission of `cmd` completed (we waited on the fence), so it may be
        // reset and re-recorded.
        unsafe {
            raw.reset_command_buffer(self.cmd, vk::CommandBufferResetFlags::empty())
                .vk("vkResetCommandBuffer", what)?;
            raw.begin_command_buffer(
                self.cmd,
                &vk::CommandBufferBeginInfo::default()
                    .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
            )
            .vk("vkBeginCommandBuffer", what)?;
        }
        let mut rec = Recorder {
            device: raw,
            cmd: self.cmd,
        };
        let recorded = record(&mut rec);
        // Make every device write of this submission visible to host reads after the fence wait
        // (readbacks, host-visible status words): fences alone do not (Vulkan spec, "Host access").
        rec.host_barrier();
        // SAFETY: recording started above; ending it is required even when the closure failed.
        let ended = unsafe { raw.end_command_buffer(self.cmd) }.vk("vkEndCommandBuffer", what);
        recorded?;
        ended?;
        let cmds = [self.cmd];
        let submit = [vk::SubmitInfo::default().command_buffers(&cmds)];
        {
            let queue = self.device.queue.lock().unwrap_or_else(|e| e.into_inner());
            // SAFETY: the command buffer is fully recorded; the fence is unsignalled (reset after
            // each wait); access to the queue is serialised by the mutex.
            unsafe { raw.queue_submit(*queue, &submit, self.fence) }.vk("vkQueueSubmit", what)?;
        }
        // SAFETY: waiting on and resetting our own fence.
        let waited =
            unsafe { raw.wait_for_fences(&[self.fence], true, SUBMIT_TIMEOUT.as_nanos() as u64) };
        match waited {
            Ok(()) => {}
            Err(vk::Result::TIMEOUT) => {
                return Err(Error::Timeout {
                    what: what.into(),
                    seconds: SUBMIT_TIMEOUT.as_secs(),
                });
            }
            Err(result) => {
                return Err(Error::Vk {
                    op: "vkWaitForFences",
                    resource: what.into(),
                    result,
                })
            }
        }
        // SAFETY: the fence is signalled and no longer in use.
        unsafe { raw.reset_fences(&[self.fence]) }.vk("vkResetFences", what)?;
        Ok(())
    }
}

impl Drop for Gpu {
    fn drop(&mut self) {
        let raw = self.device.raw();
        // SAFETY: wait until the queue is idle, then destroy what this struct made; the device
        // itself goes when its last Arc does.
        unsafe {
            let _ = raw.device_wait_idle();
            raw.destroy_fence(self.fence, None);
            raw.destroy_command_pool(self.pool, None);
        }
    }
}

/// Records commands into the command buffer of one [`Gpu::run`].
pub struct Recorder<'a> {
    device: &'a ash::Device,
    cmd: vk::CommandBuffer,
}

impl Recorder<'_> {
    /// Dispatch `kernel` with `bindings`, `push` constants and `groups` workgroups.
    pub fn dispatch(
        &mut self,
        kernel: &Kernel,
        bindings: &Bindings,
        push: &[u8],
        groups: [u32; 3],
    ) {
        // SAFETY: the pipeline, layout and set are live; `push` fits the layout's range (checked by
        // the caller's kernel definition; the validation layer reports any mismatch).
        unsafe {
            self.device.cmd_bind_pipeline(
                self.cmd,
                vk::PipelineBindPoint::COMPUTE,
                kernel.pipeline,
            );
            self.device.cmd_bind_descriptor_sets(
                self.cmd,
                vk::PipelineBindPoint::COMPUTE,
                kernel.layout,
                0,
                &[bindings.set],
                &[],
            );
            if !push.is_empty() {
                self.device.cmd_push_constants(
                    self.cmd,
                    kernel.layout,
                    vk::ShaderStageFlags::COMPUTE,
                    0,
                    push,
                );
            }
            self.device
                .cmd_dispatch(self.cmd, groups[0], groups[1], groups[2]);
        }
    }

    /// Make every earlier compute-shader and transfer write visible to later compute shaders and
    /// transfers (a global memory barrier).
    pub fn barrier(&mut self) {
        let stages = vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER;
        let mb = [vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE)
            .dst_access_mask(
                vk::AccessFlags::SHADER_READ
                    | vk::AccessFlags::SHADER_WRITE
                    | vk::AccessFlags::TRANSFER_READ
                    | vk::AccessFlags::TRANSFER_WRITE,
            )];
        // SAFETY: a plain global barrier inside a recording command buffer.
        unsafe {
            self.device.cmd_pipeline_barrier(
                self.cmd,
                stages,
                stages,
                vk::DependencyFlags::empty(),
                &mb,
                &[],
                &[],
            )
        };
    }

    /// Make compute-shader and transfer writes available to host reads.
    pub fn host_barrier(&mut self) {
        let mb = [vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE)
            .dst_access_mask(vk::AccessFlags::HOST_READ)];
        // SAFETY: a plain global barrier inside a recording command buffer.
        unsafe {
            self.device.cmd_pipeline_barrier(
                self.cmd,
                vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
                vk::PipelineStageFlags::HOST,
                vk::DependencyFlags::empty(),
                &mb,
                &[],
                &[],
            )
        };
    }

    /// Copy `bytes` from the start of `src` to the start of `dst`.
    pub fn copy(&mut self, src: &Buffer, dst: &Buffer, bytes: u64) {
        if bytes == 0 {
            return;
        }
        // SAFETY: both buffers are live with transfer usage; the region is within both (callers
        // check sizes; the validation layer reports otherwise).
        unsafe {
            self.device.cmd_copy_buffer(
                self.cmd,
                src.buffer,
                dst.buffer,
                &[vk::BufferCopy::default().size(bytes)],
            )
        };
    }

    /// Fill all of `dst` with the 32-bit word `value`.
    pub fn fill(&mut self, dst: &Buffer, value: u32) {
        // SAFETY: `dst` is live with TRANSFER_DST usage; WHOLE_SIZE rounds down to a multiple of 4.
        unsafe {
            self.device
                .cmd_fill_buffer(self.cmd, dst.buffer, 0, vk::WHOLE_SIZE, value)
        };
    }

    /// Fill `bytes` bytes of `dst` from byte `offset` (both multiples of 4) with the word `value`.
    pub fn fill_range(&mut self, dst: &Buffer, offset: u64, bytes: u64, value: u32) {
        // SAFETY: `dst` is live with TRANSFER_DST usage; the range is checked by the validation layer.
        unsafe {
            self.device
                .cmd_fill_buffer(self.cmd, dst.buffer, offset, bytes, value)
        };
    }

    /// Reset every query of `ts` (needed before writing them in this submission).
    pub fn reset_timestamps(&mut self, ts: &Timestamps) {
        // SAFETY: the pool is live; queries 0..count exist.
        unsafe {
            self.device
                .cmd_reset_query_pool(self.cmd, ts.pool, 0, ts.count)
        };
    }

    /// Write timestamp `index` of `ts` once all earlier commands have finished.
    pub fn timestamp(&mut self, ts: &Timestamps, index: u32) {
        // SAFETY: the pool is live and `index` < count (the validation layer checks).
        unsafe {
            self.device.cmd_write_timestamp(
                self.cmd,
                vk::PipelineStageFlags::BOTTOM_OF_PIPE,
                ts.pool,
                index,
            )
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gpu_allocator::vulkan::{AllocationCreateDesc, AllocationScheme};

    /// An allocation never freed is reported as an error when the device is destroyed.
    #[test]
    fn allocator_leak_is_reported() {
        let gpu = Gpu::new(&GpuOptions {
            validation: true,
            ..Default::default()
        })
        .expect("gpu");
        let log = gpu.log();
        let requirements = vk::MemoryRequirements {
            size: 1024,
            alignment: 256,
            memory_type_bits: !0,
        };
        let leaked = gpu
            .device
            .allocator()
            .allocate(&AllocationCreateDesc {
                name: "deliberately leaked",
                requirements,
                location: MemoryLocation::GpuOnly,
                linear: true,
                allocation_scheme: AllocationScheme::GpuAllocatorManaged,
            })
            .expect("allocate");
        std::mem::forget(leaked);
        drop(gpu);
        let failures = log.failures();
        assert!(
            failures
                .iter()
                .any(|m| m.id == "siroh-allocator-leak" && m.text.contains("deliberately leaked")),
            "{failures:?}"
        );
    }
}
