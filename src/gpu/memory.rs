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
        let info = vk::BufferCreateInfo::default()
            .size(size)
            .usage(usage)
            .sharing_mode(vk::SharingMode::EXCLUSIVE);
        let raw = device.raw();
        // SAFETY: valid create info; the buffer is destroyed in Drop or on the error path below.
        let buffer = unsafe { raw.create_buffer(&info, None) }.vk("vkCreateBuffer", name)?;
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
        if let Some(a) = self.allocation.take() {
            if let Err(e) = self.device.allocator().free(a) {
                self.device.instance.log.push(super::validation::Message {
                    severity: "error",
                    id: "siroh-allocator-free".into(),
                    text: format!("freeing buffer {:?}: {e}", self.name),
                });
            }
        }
    }
}
