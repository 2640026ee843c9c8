//! Buffers, every one allocated through `gpu-allocator`.

use std::sync::Arc;

use ash::vk;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme};
use gpu_allocator::MemoryLocation;

use super::device::Device;
use super::error::{Error, Result, VkContext};

/// A `VkBuffer` with its memory. Frees both (memory back to the allocator, by value) on drop.
pub struct Buffer {
    device: Arc<Device>,
    pub(crate) buffer: vk::Buffer,
    allocation: Option<Allocation>,
    /// Size in bytes.
    pub size: u64,
    /// Name (shown in validation messages and errors).
    pub name: String,
    /// Where the memory lives.
    pub location: MemoryLocation,
}

impl Buffer {
    /// A buffer of `size` bytes (> 0) with `usage`, in `location`.
    pub fn new(
        device: &Arc<Device>,
        name: &str,
        size: u64,
        usage: vk::BufferUsageFlags,
        location: MemoryLocation,
    ) -> Result<Self> {
        if size == 0 {
            return Err(Error::Invalid(format!(
                "buffer {name:?}: size 0 (Vulkan buffers must hold at least one byte)"
            )));
        }
        let limit = device.info.max_storage_buffer_range as u64;
        if usage.contains(vk::BufferUsageFlags::STORAGE_BUFFER) && size > limit {
            return Err(Error::Invalid(format!(
                "buffer {name:?}: {size} bytes exceeds the device's maxStorageBufferRange ({limit})"
            )));
        }
        // Device-local buffers are counted against the device-local heap: past it, one clear error
        // (what the allocator or the driver would do past the heap differs by device; lavapipe
        // would take host memory until the process is killed).
        let info = &device.info;
        let counted = location == MemoryLocation::GpuOnly && info.device_local_heap_bytes > 0;
        if counted {
            use std::sync::atomic::Ordering;
            let heap = info.device_local_heap_bytes;
            let before = device.device_local_in_use.fetch_add(size, Ordering::SeqCst);
            if before + size > heap {
                device.device_local_in_use.fetch_sub(size, Ordering::SeqCst);
                let with = if before > 0 {
                    format!(" (with the {before} bytes of device-local buffers already allocated)")
                } else {
                    String::new()
                };
                return Err(Error::Invalid(format!(
                    "buffer {name:?}: {size} bytes{with} exceed the device-local heap ({heap} bytes)"
                )));
            }
        }
        let uncount = || {
            if counted {
                device
                    .device_local_in_use
                    .fetch_sub(size, std::sync::atomic::Ordering::SeqCst);
            }
        };
        if info.max_memory_allocation_size > 0 && size > info.max_memory_allocation_size {
            uncount();
            return Err(Error::Invalid(format!(
                "buffer {name:?}: {size} bytes exceeds the device's maxMemoryAllocationSize ({})",
                info.max_memory_allocation_size
            )));
        }
        if info.max_buffer_size > 0 && size > info.max_buffer_size {
            uncount();
            return Err(Error::Invalid(format!(
                "buffer {name:?}: {size} bytes exceeds the device's maxBufferSize ({})",
                info.max_buffer_size
            )));
        }
        let create = vk::BufferCreateInfo::default()
            .size(size)
            .usage(usage)
            .sharing_mode(vk::SharingMode::EXCLUSIVE);
        let raw = device.raw();
        // SAFETY: valid create info; the buffer is destroyed in Drop or on the error path below.
        let buffer = match unsafe { raw.create_buffer(&create, None) }.vk("vkCreateBuffer", name) {
            Ok(b) => b,
            Err(e) => {
                uncount();
                return Err(e);
            }
        };
        // SAFETY: `buffer` is a live buffer of `raw`.
        let requirements = unsafe { raw.get_buffer_memory_requirements(buffer) };
        let allocation = device.allocator().allocate(&AllocationCreateDesc {
            name,
            requirements,
            location,
            linear: true,
            allocation_scheme: AllocationScheme::GpuAllocatorManaged,
        });
        let allocation = match allocation {
            Ok(a) => a,
            Err(source) => {
                // SAFETY: the buffer has no memory bound and is not in use.
                unsafe { raw.destroy_buffer(buffer, None) };
                uncount();
                return Err(Error::Alloc {
                    resource: name.to_string(),
                    size,
                    source,
                });
            }
        };
        // SAFETY: the allocation satisfies `requirements` and is bound once.
        let bound =
            unsafe { raw.bind_buffer_memory(buffer, allocation.memory(), allocation.offset()) };
        let this = Self {
            device: device.clone(),
            buffer,
            allocation: Some(allocation),
            size,
            name: name.to_string(),
            location,
        };
        bound.vk("vkBindBufferMemory", name)?;
        device.set_name(buffer, name);
        Ok(this)
    }

    /// The raw handle.
    pub fn handle(&self) -> vk::Buffer {
        self.buffer
    }

    fn mapped(&self) -> Result<&[u8]> {
        self.allocation
            .as_ref()
            .and_then(|a| a.mapped_slice())
            .ok_or_else(|| Error::Invalid(format!("buffer {:?} is not host-visible", self.name)))
    }

    /// Copy `data` into a host-visible buffer at byte 0.
    pub fn write<T: bytemuck::Pod>(&mut self, data: &[T]) -> Result<()> {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        let name = self.name.clone();
        let dst = self
            .allocation
            .as_mut()
            .and_then(|a| a.mapped_slice_mut())
            .ok_or_else(|| Error::Invalid(format!("buffer {name:?} is not host-visible")))?;
        if bytes.len() > dst.len() {
            return Err(Error::Invalid(format!(
                "buffer {name:?}: writing {} bytes into {}",
                bytes.len(),
                dst.len()
            )));
        }
        dst[..bytes.len()].copy_from_slice(bytes);
        Ok(())
    }

    /// Read `count` elements from a host-visible buffer (after the GPU work that wrote it finished).
    pub fn read<T: bytemuck::Pod>(&self, count: usize) -> Result<Vec<T>> {
        let src = self.mapped()?;
        let bytes = count * std::mem::size_of::<T>();
        if bytes > src.len() {
            return Err(Error::Invalid(format!(
                "buffer {:?}: reading {bytes} bytes from {}",
                self.name,
                src.len()
            )));
        }
        // Copy through a Vec<T> so that alignment is the element type's, whatever the mapping's.
        let mut out = vec![T::zeroed(); count];
        bytemuck::cast_slice_mut::<T, u8>(&mut out).copy_from_slice(&src[..bytes]);
        Ok(out)
    }
}

impl Drop for Buffer {
    fn drop(&mut self) {
        let raw = self.device.raw();
        // SAFETY: the owner waits for GPU work using the buffer before dropping it (every submission
        // waits on its fence); the buffer is destroyed before its memory is returned.
        unsafe { raw.destroy_buffer(self.buffer, None) };
        if self.location == MemoryLocation::GpuOnly && self.device.info.device_local_heap_bytes > 0
        {
            self.device
                .device_local_in_use
                .fetch_sub(self.size, std::sync::atomic::Ordering::SeqCst);
        }
        if let Some(a) = self.allocation.take() {
            if let Err(e) = self.device.allocator().free(a) {
                self.device.instance.log.push(super::validation::Message {
                    severity: "error",
                    id: "siroh-allocator-free".into(),
                    text: format!("freeing buffer {:?}: {e}", self.name),
                    general: false,
                });
            }
        }
    }
}

/// How an array of `len` elements of `elem_bytes` is laid out on a device whose descriptors span at
/// most `limit` bytes: one chunk (the array as one buffer and one descriptor, today's layout), or
/// chunks of `1 << shift` elements (the largest power of two that fits `limit`), each its own
/// buffer and binding, read by the `_split` kernel variants (`glsl/split.glsl`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChunkPlan {
    /// Elements per chunk is `1 << shift` (the split kernels' specialization constant).
    pub shift: u32,
    /// Chunks (1: unsplit).
    pub chunks: u32,
}

/// The chunk size of a `_split` kernel's array of `elem_bytes` elements under `limit`: the largest
/// `shift` with `(1 << shift) · elem_bytes ≤ limit`.
pub fn chunk_shift(elem_bytes: u64, limit: u64) -> Result<u32> {
    if elem_bytes == 0 || limit < elem_bytes {
        return Err(Error::Invalid(format!(
            "a chunk limit of {limit} bytes holds no element of {elem_bytes} bytes"
        )));
    }
    Ok((limit / elem_bytes).ilog2().min(31))
}

impl ChunkPlan {
    /// The plan of `name`: one chunk when `split` is false (the array must then fit `limit`), else
    /// chunks of [`chunk_shift`] elements, at most [`crate::constants::MAX_CHUNKS`]. Exceeding either
    /// is one error naming the array, its size and the limit (`limit_name`, e.g. "the device's
    /// maxStorageBufferRange").
    pub fn new(
        name: &str,
        len: u64,
        elem_bytes: u64,
        (limit, limit_name): (u64, &str),
        split: bool,
    ) -> Result<Self> {
        let bytes = len * elem_bytes;
        if !split {
            if bytes > limit {
                return Err(Error::Invalid(format!(
                    "buffer {name:?}: {bytes} bytes exceeds {limit_name} ({limit})"
                )));
            }
            return Ok(Self {
                shift: 31,
                chunks: 1,
            });
        }
        let shift = chunk_shift(elem_bytes, limit)?;
        let per = 1u64 << shift;
        let chunks = len.div_ceil(per).max(1);
        let max = crate::constants::MAX_CHUNKS as u64;
        if chunks > max {
            return Err(Error::Invalid(format!(
                "buffer {name:?}: {bytes} bytes need {chunks} chunks of {} bytes ({limit_name} is \
                 {limit}); the kernels bind at most {max} chunks per array",
                per * elem_bytes
            )));
        }
        Ok(Self {
            shift,
            chunks: chunks as u32,
        })
    }
}

/// An array on the device as [`ChunkPlan::chunks`] buffers of `1 << shift` elements each (the last
/// shorter): the layout the `_split` kernels read. One chunk is exactly the unsplit buffer.
pub struct Chunked {
    /// The chunks, in order (at least one).
    pub chunks: Vec<Buffer>,
    /// The layout.
    pub plan: ChunkPlan,
    /// Elements.
    pub len: u64,
    /// Bytes over all chunks.
    pub bytes: u64,
}

impl Chunked {
    /// Upload `data` as `plan` says (device-local storage buffers named `name`, `name [k]` for chunk
    /// k > 0), one chunk at a time through a staging buffer of that chunk's size.
    pub fn upload<T: bytemuck::Pod>(
        gpu: &super::Gpu,
        name: &str,
        data: &[T],
        plan: ChunkPlan,
    ) -> Result<Self> {
        let per = if plan.chunks == 1 {
            data.len().max(1)
        } else {
            1usize << plan.shift
        };
        let pieces: Vec<&[T]> = if plan.chunks == 1 {
            vec![data]
        } else {
            data.chunks(per).collect()
        };
        if pieces.len() != plan.chunks as usize {
            return Err(Error::Invalid(format!(
                "buffer {name:?}: {} elements make {} chunks of {per}, the plan says {}",
                data.len(),
                pieces.len(),
                plan.chunks
            )));
        }
        let usage = vk::BufferUsageFlags::STORAGE_BUFFER;
        let chunks = pieces
            .iter()
            .enumerate()
            .map(|(k, piece)| {
                let n = if k == 0 {
                    name.to_string()
                } else {
                    format!("{name} [{k}]")
                };
                gpu.upload(&n, piece, usage)
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            chunks,
            plan,
            len: data.len() as u64,
            bytes: std::mem::size_of_val(data) as u64,
        })
    }

    /// Chunk `k`'s buffer for binding `k` of the split kernels: chunks past the last are bound to
    /// chunk 0 (never read: the kernel reads chunk `i >> shift` only for elements that exist, but
    /// every binding of the layout needs a valid descriptor).
    pub fn binding(&self, k: usize) -> &Buffer {
        self.chunks.get(k).unwrap_or(&self.chunks[0])
    }

    /// Whether the array is bound as more than one chunk.
    pub fn is_split(&self) -> bool {
        self.plan.chunks > 1
    }

    /// "N bytes" or "N bytes in K chunks of 2^s elements".
    pub fn describe(&self) -> String {
        if self.is_split() {
            format!(
                "{} bytes in {} chunks of 2^{} elements",
                self.bytes, self.plan.chunks, self.plan.shift
            )
        } else {
            format!("{} bytes", self.bytes)
        }
    }
}

/// A tree's device arrays described for reports: "nodes …, triangles …", with the chunks where
/// split and " (split kernels)" when either is.
pub fn describe_tree(nodes: &Chunked, triangles: &Chunked) -> String {
    let split = nodes.is_split() || triangles.is_split();
    format!(
        "nodes {}, triangles {}{}",
        nodes.describe(),
        triangles.describe(),
        if split { " (split kernels)" } else { "" }
    )
}

#[cfg(test)]
mod chunk_tests {
    use super::*;

    #[test]
    fn chunk_plans() {
        // lavapipe's 128 MiB: 2^21 triangles of 48 bytes (96 MiB), 2^21 binary nodes of 64.
        let lim = 1u64 << 27;
        const R: &str = "the device's maxStorageBufferRange";
        assert_eq!(chunk_shift(48, lim).unwrap(), 21);
        assert_eq!(chunk_shift(64, lim).unwrap(), 21);
        assert_eq!(chunk_shift(32, lim).unwrap(), 22);
        assert_eq!(chunk_shift(80, lim).unwrap(), 20);
        assert!(chunk_shift(48, 47).is_err());
        // Unsplit: one chunk while it fits, a clear error past the limit.
        assert_eq!(
            ChunkPlan::new("t", 1000, 48, (lim, R), false).unwrap(),
            ChunkPlan {
                shift: 31,
                chunks: 1
            }
        );
        let e = ChunkPlan::new("sah triangles", 3_000_000, 48, (lim, R), false)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("144000000 bytes") && e.contains("134217728"),
            "{e}"
        );
        // Split: 4 M triangles in 2 chunks of 2^21, 16 M in 8; 2^21 exactly in one.
        let p = ChunkPlan::new("t", 4_000_000, 48, (lim, R), true).unwrap();
        assert_eq!((p.shift, p.chunks), (21, 2));
        assert_eq!(
            ChunkPlan::new("t", 16_000_000, 48, (lim, R), true)
                .unwrap()
                .chunks,
            8
        );
        assert_eq!(
            ChunkPlan::new("t", 1 << 21, 48, (lim, R), true)
                .unwrap()
                .chunks,
            1
        );
        // Past MAX_CHUNKS chunks: one error naming the size, the chunks and the limit.
        let n = (crate::constants::MAX_CHUNKS as u64) << 21;
        assert!(ChunkPlan::new("t", n, 48, (lim, R), true).is_ok());
        let e = ChunkPlan::new("big triangles", n + 1, 48, (lim, R), true)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("big triangles")
                && e.contains(&format!("{} bytes", (n + 1) * 48))
                && e.contains("13 chunks")
                && e.contains("134217728"),
            "{e}"
        );
    }
}
