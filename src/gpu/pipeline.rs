//! Compute pipelines from the embedded SPIR-V, their descriptor-set layouts, and descriptor sets.

use std::sync::Arc;

use ash::vk;

use super::device::Device;
use super::error::{Error, Result, VkContext};
use super::memory::Buffer;

/// A compute kernel: shader module, one descriptor set of `buffers` storage buffers (bindings
/// `0..buffers`), `push_bytes` of push constants, and the pipeline.
pub struct Kernel {
    device: Arc<Device>,
    /// "kernel/variant".
    pub name: String,
    pub(crate) set_layout: vk::DescriptorSetLayout,
    pub(crate) layout: vk::PipelineLayout,
    pub(crate) pipeline: vk::Pipeline,
    /// Storage buffers the kernel binds.
    pub buffers: u32,
    /// Push-constant bytes.
    pub push_bytes: u32,
}

impl Kernel {
    /// Build `kernel` (a `glsl/*.comp` stem) in `variant` (`"base"` or a `// @variant` name).
    pub fn new(
        device: &Arc<Device>,
        kernel: &str,
        variant: &str,
        buffers: u32,
        push_bytes: u32,
    ) -> Result<Self> {
        Self::with_spec(device, kernel, variant, buffers, push_bytes, &[])
    }

    /// As [`Kernel::new`], with specialization constant `i` (`layout(constant_id = i)`) set to
    /// `spec[i]` (the `_split` variants' chunk shifts). A kernel binding more storage buffers than
    /// the device allows per stage is one error naming both.
    pub fn with_spec(
        device: &Arc<Device>,
        kernel: &str,
        variant: &str,
        buffers: u32,
        push_bytes: u32,
        spec: &[u32],
    ) -> Result<Self> {
        let name = format!("{kernel}/{variant}");
        let allowed = device.info.max_per_stage_storage_buffers;
        if allowed > 0 && buffers > allowed {
            return Err(Error::Invalid(format!(
                "kernel {name} binds {buffers} storage buffers; the device's \
                 maxPerStageDescriptorStorageBuffers is {allowed}"
            )));
        }
        let bytes = crate::shaders::spirv(kernel, variant).ok_or_else(|| Error::NoKernel {
            kernel: kernel.into(),
            variant: variant.into(),
        })?;
        let words = ash::util::read_spv(&mut std::io::Cursor::new(bytes))
            .map_err(|e| Error::Invalid(format!("kernel {name}: SPIR-V unreadable: {e}")))?;
        if push_bytes > device.info.max_push_constants_size {
            return Err(Error::Invalid(format!(
                "kernel {name}: {push_bytes} push-constant bytes exceed the device limit {}",
                device.info.max_push_constants_size
            )));
        }
        let raw = device.raw();
        let mut this = Self {
            device: device.clone(),
            name: name.clone(),
            set_layout: vk::DescriptorSetLayout::null(),
            layout: vk::PipelineLayout::null(),
            pipeline: vk::Pipeline::null(),
            buffers,
            push_bytes,
        };
        let bindings: Vec<_> = (0..buffers)
            .map(|b| {
                vk::DescriptorSetLayoutBinding::default()
                    .binding(b)
                    .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                    .descriptor_count(1)
                    .stage_flags(vk::ShaderStageFlags::COMPUTE)
            })
            .collect();
        // SAFETY (this and the calls below): valid create infos pointing at locals; every handle
        // made is stored in `this`, whose Drop destroys it, also when a later step fails.
        this.set_layout = unsafe {
            raw.create_descriptor_set_layout(
                &vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings),
                None,
            )
        }
        .vk("vkCreateDescriptorSetLayout", &name)?;
        let ranges = [vk::PushConstantRange::default()
            .stage_flags(vk::ShaderStageFlags::COMPUTE)
            .size(push_bytes)];
        let set_layouts = [this.set_layout];
        let mut layout_info = vk::PipelineLayoutCreateInfo::default().set_layouts(&set_layouts);
        if push_bytes > 0 {
            layout_info = layout_info.push_constant_ranges(&ranges);
        }
        this.layout = unsafe { raw.create_pipeline_layout(&layout_info, None) }
            .vk("vkCreatePipelineLayout", &name)?;
        let module = unsafe {
            raw.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&words), None)
        }
        .vk("vkCreateShaderModule", &name)?;
        let entries: Vec<vk::SpecializationMapEntry> = (0..spec.len() as u32)
            .map(|i| {
                vk::SpecializationMapEntry::default()
                    .constant_id(i)
                    .offset(4 * i)
                    .size(4)
            })
            .collect();
        let data: &[u8] = bytemuck::cast_slice(spec);
        let spec_info = vk::SpecializationInfo::default()
            .map_entries(&entries)
            .data(data);
        let mut stage = vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::COMPUTE)
            .module(module)
            .name(c"main");
        if !spec.is_empty() {
            stage = stage.specialization_info(&spec_info);
        }
        let info = [vk::ComputePipelineCreateInfo::default()
            .stage(stage)
            .layout(this.layout)];
        let created =
            unsafe { raw.create_compute_pipelines(vk::PipelineCache::null(), &info, None) };
        // SAFETY: the module is only needed during pipeline creation.
        unsafe { raw.destroy_shader_module(module, None) };
        this.pipeline = created
            .map_err(|(_, r)| r)
            .vk("vkCreateComputePipelines", &name)?[0];
        device.set_name(this.pipeline, &name);
        Ok(this)
    }

    /// Bind `buffers` (in binding order) into a new descriptor set for this kernel.
    pub fn bind(&self, buffers: &[&Buffer]) -> Result<Bindings> {
        if buffers.len() != self.buffers as usize {
            return Err(Error::Invalid(format!(
                "kernel {} takes {} buffers, {} given",
                self.name,
                self.buffers,
                buffers.len()
            )));
        }
        let raw = self.device.raw();
        let sizes = [vk::DescriptorPoolSize::default()
            .ty(vk::DescriptorType::STORAGE_BUFFER)
            .descriptor_count(self.buffers.max(1))];
        // SAFETY: valid create info; the pool is owned by the returned Bindings.
        let pool = unsafe {
            raw.create_descriptor_pool(
                &vk::DescriptorPoolCreateInfo::default()
                    .max_sets(1)
                    .pool_sizes(&sizes),
                None,
            )
        }
        .vk("vkCreateDescriptorPool", &self.name)?;
        let mut bindings = Bindings {
            device: self.device.clone(),
            pool,
            set: vk::DescriptorSet::null(),
        };
        let layouts = [self.set_layout];
        // SAFETY: the pool has room for one set of this layout.
        let set = unsafe {
            raw.allocate_descriptor_sets(
                &vk::DescriptorSetAllocateInfo::default()
                    .descriptor_pool(pool)
                    .set_layouts(&layouts),
            )
        }
        .vk("vkAllocateDescriptorSets", &self.name)?[0];
        let infos: Vec<[vk::DescriptorBufferInfo; 1]> = buffers
            .iter()
            .map(|b| {
                [vk::DescriptorBufferInfo::default()
                    .buffer(b.buffer)
                    .offset(0)
                    .range(vk::WHOLE_SIZE)]
            })
            .collect();
        let writes: Vec<_> = infos
            .iter()
            .enumerate()
            .map(|(i, info)| {
                vk::WriteDescriptorSet::default()
                    .dst_set(set)
                    .dst_binding(i as u32)
                    .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                    .buffer_info(info)
            })
            .collect();
        // SAFETY: every write targets a binding of the set's layout with a live buffer.
        unsafe { raw.update_descriptor_sets(&writes, &[]) };
        bindings.set = set;
        Ok(bindings)
    }
}

impl Drop for Kernel {
    fn drop(&mut self) {
        let raw = self.device.raw();
        // SAFETY: no submission using the pipeline is pending (submissions wait on their fences);
        // null handles (a failed construction) are ignored by Vulkan.
        unsafe {
            raw.destroy_pipeline(self.pipeline, None);
            raw.destroy_pipeline_layout(self.layout, None);
            raw.destroy_descriptor_set_layout(self.set_layout, None);
        }
    }
}

/// A descriptor set (and the pool it came from) binding buffers to a [`Kernel`].
pub struct Bindings {
    device: Arc<Device>,
    pool: vk::DescriptorPool,
    pub(crate) set: vk::DescriptorSet,
}

impl Drop for Bindings {
    fn drop(&mut self) {
        // SAFETY: no pending submission uses the set; destroying the pool frees it.
        unsafe { self.device.raw().destroy_descriptor_pool(self.pool, None) };
    }
}
