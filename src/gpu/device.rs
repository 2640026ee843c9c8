//! Physical-device description and choice, and the logical device that owns the compute queue and
//! the memory allocator.

use std::mem::ManuallyDrop;
use std::sync::{Arc, Mutex, MutexGuard};

use ash::{ext, vk};
use gpu_allocator::vulkan::{Allocator, AllocatorCreateDesc};
use serde::Serialize;

use super::error::{Error, Result, VkContext};
use super::instance::Instance;
use super::validation::Message;

/// What `siroh info` reports about one physical device.
#[derive(Clone, Debug, Serialize)]
pub struct DeviceInfo {
    /// Position in `vkEnumeratePhysicalDevices` (what `--device INDEX` takes).
    pub index: usize,
    /// Device name.
    pub name: String,
    /// "discrete", "integrated", "virtual", "cpu" or "other".
    #[serde(rename = "type")]
    pub device_type: String,
    /// Driver name and info, e.g. "llvmpipe: Mesa 22.3.6 (LLVM 15.0.6)".
    pub driver: String,
    /// Raw driver version word.
    pub driver_version: u32,
    /// Supported Vulkan version, "major.minor.patch".
    pub api_version: String,
    /// PCI vendor id.
    pub vendor_id: u32,
    /// Subgroup (warp/wave) size.
    pub subgroup_size: u32,
    /// Nanoseconds per timestamp tick.
    pub timestamp_period_ns: f32,
    /// Valid bits of timestamps on the chosen compute queue family (0: no timestamps).
    pub timestamp_valid_bits: u32,
    /// Largest storage-buffer binding, bytes.
    pub max_storage_buffer_range: u32,
    /// Storage buffers one shader stage may bind (`maxPerStageDescriptorStorageBuffers`).
    pub max_per_stage_storage_buffers: u32,
    /// Largest single memory allocation, bytes (`maxMemoryAllocationSize`, Vulkan 1.1).
    pub max_memory_allocation_size: u64,
    /// Largest buffer, bytes (`maxBufferSize`, Vulkan 1.3; 0 where the device does not say).
    pub max_buffer_size: u64,
    /// Size of the largest device-local memory heap, bytes.
    pub device_local_heap_bytes: u64,
    /// Most invocations in one compute workgroup.
    pub max_compute_work_group_invocations: u32,
    /// Largest workgroup count per dimension.
    pub max_compute_work_group_count: [u32; 3],
    /// Workgroup shared memory, bytes.
    pub max_compute_shared_memory_size: u32,
    /// Push-constant bytes.
    pub max_push_constants_size: u32,
    /// The device supports 64-bit floats in shaders (enabled when present: the watertight test's
    /// double-precision fallback uses it).
    pub shader_float64: bool,
    /// Queue family used for compute (None: the device has no compute queue).
    pub compute_queue_family: Option<u32>,
    /// Why the device cannot be used, if it cannot (Vulkan < 1.2, no compute queue).
    pub unusable: Option<String>,
}

fn type_name(t: vk::PhysicalDeviceType) -> &'static str {
    match t {
        vk::PhysicalDeviceType::DISCRETE_GPU => "discrete",
        vk::PhysicalDeviceType::INTEGRATED_GPU => "integrated",
        vk::PhysicalDeviceType::VIRTUAL_GPU => "virtual",
        vk::PhysicalDeviceType::CPU => "cpu",
        _ => "other",
    }
}

fn cstr(bytes: &[std::ffi::c_char]) -> String {
    // Vulkan fixed-size strings are NUL-terminated; fall back to the whole array.
    let b: Vec<u8> = bytes
        .iter()
        .take_while(|&&c| c != 0)
        .map(|&c| c as u8)
        .collect();
    String::from_utf8_lossy(&b).into_owned()
}

/// Describe every physical device of `instance`.
pub fn enumerate(instance: &Instance) -> Result<Vec<(vk::PhysicalDevice, DeviceInfo)>> {
    let inst = &instance.instance;
    // SAFETY: plain queries on a live instance.
    let devices = unsafe { inst.enumerate_physical_devices() }
        .vk("vkEnumeratePhysicalDevices", "instance")?;
    let mut out = Vec::new();
    for (index, &pd) in devices.iter().enumerate() {
        // SAFETY: plain query.
        // The maintenance-4 properties (maxBufferSize) are a Vulkan 1.3 structure, and the
        // instance asks for 1.2: newer validation layers accept them in the chain only through
        // the device extension VK_KHR_maintenance4 (physical-device-level functionality of a
        // supported extension needs no enabling), so they are chained where the device lists it.
        let api13 = {
            let v = unsafe { inst.get_physical_device_properties(pd) }.api_version;
            let v13 = vk::api_version_major(v) > 1 || vk::api_version_minor(v) >= 3;
            // SAFETY: plain query.
            let exts =
                unsafe { inst.enumerate_device_extension_properties(pd) }.unwrap_or_default();
            v13 && exts.iter().any(|e| {
                e.extension_name_as_c_str()
                    .is_ok_and(|n| n == ash::khr::maintenance4::NAME)
            })
        };
        let mut subgroup = vk::PhysicalDeviceSubgroupProperties::default();
        let mut driver = vk::PhysicalDeviceDriverProperties::default();
        let mut maint3 = vk::PhysicalDeviceMaintenance3Properties::default();
        let mut maint4 = vk::PhysicalDeviceMaintenance4Properties::default();
        let mut props2 = vk::PhysicalDeviceProperties2::default()
            .push_next(&mut subgroup)
            .push_next(&mut driver)
            .push_next(&mut maint3);
        if api13 {
            props2 = props2.push_next(&mut maint4);
        }
        // SAFETY: the chain points at locals; the device supports 1.1 queries (instance is 1.2),
        // and the maintenance-4 properties are chained only where the device has the extension.
        unsafe { inst.get_physical_device_properties2(pd, &mut props2) };
        let p = props2.properties;
        // SAFETY: plain query.
        let memory = unsafe { inst.get_physical_device_memory_properties(pd) };
        let device_local_heap_bytes = memory.memory_heaps[..memory.memory_heap_count as usize]
            .iter()
            .filter(|h| h.flags.contains(vk::MemoryHeapFlags::DEVICE_LOCAL))
            .map(|h| h.size)
            .max()
            .unwrap_or(0);
        // SAFETY: plain query.
        let families = unsafe { inst.get_physical_device_queue_family_properties(pd) };
        // Prefer a compute-only family (dedicated async compute), else any with compute.
        let compute = families
            .iter()
            .position(|f| {
                f.queue_flags.contains(vk::QueueFlags::COMPUTE)
                    && !f.queue_flags.contains(vk::QueueFlags::GRAPHICS)
            })
            .or_else(|| {
                families
                    .iter()
                    .position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE))
            });
        let api = p.api_version;
        let unusable = if vk::api_version_major(api) == 1 && vk::api_version_minor(api) < 2 {
            Some("Vulkan 1.2 is required".to_string())
        } else if compute.is_none() {
            Some("no compute queue".to_string())
        } else {
            None
        };
        // SAFETY: plain query.
        let features = unsafe { inst.get_physical_device_features(pd) };
        let driver_name = cstr(&driver.driver_name);
        let driver_info = cstr(&driver.driver_info);
        out.push((
            pd,
            DeviceInfo {
                index,
                name: cstr(&p.device_name),
                device_type: type_name(p.device_type).to_string(),
                driver: if driver_info.is_empty() {
                    driver_name
                } else {
                    format!("{driver_name}: {driver_info}")
                },
                driver_version: p.driver_version,
                api_version: format!(
                    "{}.{}.{}",
                    vk::api_version_major(api),
                    vk::api_version_minor(api),
                    vk::api_version_patch(api)
                ),
                vendor_id: p.vendor_id,
                subgroup_size: subgroup.subgroup_size,
                timestamp_period_ns: p.limits.timestamp_period,
                timestamp_valid_bits: compute
                    .map(|i| families[i].timestamp_valid_bits)
                    .unwrap_or(0),
                max_storage_buffer_range: p.limits.max_storage_buffer_range,
                max_per_stage_storage_buffers: p.limits.max_per_stage_descriptor_storage_buffers,
                max_memory_allocation_size: maint3.max_memory_allocation_size,
                max_buffer_size: if api13 { maint4.max_buffer_size } else { 0 },
                device_local_heap_bytes,
                max_compute_work_group_invocations: p.limits.max_compute_work_group_invocations,
                max_compute_work_group_count: p.limits.max_compute_work_group_count,
                max_compute_shared_memory_size: p.limits.max_compute_shared_memory_size,
                max_push_constants_size: p.limits.max_push_constants_size,
                shader_float64: features.shader_float64 == vk::TRUE,
                compute_queue_family: compute.map(|i| i as u32),
                unusable,
            },
        ));
    }
    Ok(out)
}

/// Choose a device: `wanted` is an index (a number is always one) or a case-insensitive name
/// substring; without it, the
/// first usable discrete GPU, then integrated, virtual, CPU (lavapipe), other.
pub fn select(devices: &[DeviceInfo], wanted: Option<&str>) -> Result<usize> {
    let available = || {
        devices
            .iter()
            .map(|d| {
                format!(
                    "{}: {}{}",
                    d.index,
                    d.name,
                    d.unusable
                        .as_ref()
                        .map(|u| format!(" ({u})"))
                        .unwrap_or_default()
                )
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    if devices.is_empty() {
        return Err(Error::NoDevice("the Vulkan loader reports no physical device (install mesa-vulkan-drivers for lavapipe)".into()));
    }
    let chosen = match wanted {
        Some(w) => {
            let lower = w.trim().to_lowercase();
            // A number is an index and nothing else: "1" on a one-device machine must not fall
            // back to the names ("1" is in "LLVM 15.0.6") and time another device.
            let found = match lower.parse::<usize>() {
                Ok(i) => devices.iter().position(|d| d.index == i),
                // An empty name matches nothing (not every device).
                Err(_) => devices
                    .iter()
                    .position(|d| !lower.is_empty() && d.name.to_lowercase().contains(&lower)),
            };
            found.ok_or_else(|| Error::DeviceNotFound {
                wanted: w.to_string(),
                available: available(),
            })?
        }
        None => {
            let rank = |t: &str| match t {
                "discrete" => 0,
                "integrated" => 1,
                "virtual" => 2,
                "cpu" => 3,
                _ => 4,
            };
            devices
                .iter()
                .enumerate()
                .filter(|(_, d)| d.unusable.is_none())
                .min_by_key(|(i, d)| (rank(&d.device_type), *i))
                .map(|(i, _)| i)
                .ok_or_else(|| Error::NoDevice(format!("none is usable: {}", available())))?
        }
    };
    if let Some(why) = &devices[chosen].unusable {
        return Err(Error::NoDevice(format!(
            "device {} ({}) cannot be used: {why}",
            chosen, devices[chosen].name
        )));
    }
    Ok(chosen)
}

/// The logical device, its compute queue and the allocator. Shared (`Arc`) by everything made from
/// it, so it is destroyed last: wait idle, report leaks, drop the allocator, destroy the device; the
/// instance it holds goes after that.
pub struct Device {
    pub(crate) instance: Arc<Instance>,
    pub(crate) physical: vk::PhysicalDevice,
    /// The chosen device's description.
    pub info: DeviceInfo,
    pub(crate) device: ash::Device,
    pub(crate) queue: Mutex<vk::Queue>,
    pub(crate) queue_family: u32,
    /// Bytes one descriptor of a split array spans: `maxStorageBufferRange`, or less where
    /// [`super::GpuOptions::max_chunk_bytes`] (or `$SIROH_MAX_CHUNK_BYTES`) asks, to test the split
    /// kernels on small scenes.
    pub chunk_bytes: u64,
    /// Bytes of the device-local buffers alive now (checked against the device-local heap).
    pub(crate) device_local_in_use: std::sync::atomic::AtomicU64,
    allocator: ManuallyDrop<Mutex<Allocator>>,
    debug_utils: Option<ext::debug_utils::Device>,
}

impl Device {
    /// Create the logical device for physical device `physical`, described by `info`.
    pub fn new(
        instance: Arc<Instance>,
        physical: vk::PhysicalDevice,
        info: DeviceInfo,
        chunk_bytes: u64,
    ) -> Result<Arc<Self>> {
        let family = info
            .compute_queue_family
            .ok_or_else(|| Error::NoDevice(format!("{} has no compute queue", info.name)))?;
        let priorities = [1.0f32];
        let queues = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(family)
            .queue_priorities(&priorities)];
        // SAFETY: plain query.
        let supported = unsafe { instance.instance.get_physical_device_features(physical) };
        // GPU-assisted validation instruments shaders with stores; it wants these if they exist.
        let features = vk::PhysicalDeviceFeatures::default()
            .shader_int64(supported.shader_int64 == vk::TRUE)
            .shader_float64(info.shader_float64 && supported.shader_float64 == vk::TRUE)
            .fragment_stores_and_atomics(supported.fragment_stores_and_atomics == vk::TRUE)
            .vertex_pipeline_stores_and_atomics(
                supported.vertex_pipeline_stores_and_atomics == vk::TRUE,
            );
        let info_ci = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queues)
            .enabled_features(&features);
        // SAFETY: the create info points at locals that outlive the call.
        let device = unsafe { instance.instance.create_device(physical, &info_ci, None) }
            .vk("vkCreateDevice", info.name.clone())?;
        // SAFETY: family/index 0 were requested above.
        let queue = unsafe { device.get_device_queue(family, 0) };
        let allocator = Allocator::new(&AllocatorCreateDesc {
            instance: instance.instance.clone(),
            device: device.clone(),
            physical_device: physical,
            debug_settings: Default::default(),
            buffer_device_address: false,
            allocation_sizes: Default::default(),
        });
        let allocator = match allocator {
            Ok(a) => a,
            Err(source) => {
                // SAFETY: nothing was created from the device yet.
                unsafe { device.destroy_device(None) };
                return Err(Error::Alloc {
                    resource: "allocator".into(),
                    size: 0,
                    source,
                });
            }
        };
        let debug_utils = instance
            .has_debug_utils()
            .then(|| ext::debug_utils::Device::new(&instance.instance, &device));
        Ok(Arc::new(Self {
            instance,
            physical,
            info,
            device,
            queue: Mutex::new(queue),
            queue_family: family,
            chunk_bytes,
            device_local_in_use: std::sync::atomic::AtomicU64::new(0),
            allocator: ManuallyDrop::new(Mutex::new(allocator)),
            debug_utils,
        }))
    }

    /// The raw `ash` device (for callers that need Vulkan calls the wrappers do not offer).
    pub fn raw(&self) -> &ash::Device {
        &self.device
    }

    pub(crate) fn allocator(&self) -> MutexGuard<'_, Allocator> {
        // A panic while holding the lock leaves the allocator usable; take it anyway.
        self.allocator.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Give `handle` a name that validation messages and tools show.
    pub(crate) fn set_name<H: vk::Handle>(&self, handle: H, name: &str) {
        let Some(du) = &self.debug_utils else { return };
        let Ok(name) = std::ffi::CString::new(name) else {
            return;
        };
        let info = vk::DebugUtilsObjectNameInfoEXT::default()
            .object_handle(handle)
            .object_name(name.as_c_str());
        // SAFETY: `handle` is a live object of this device; naming has no other effect.
        let _ = unsafe { du.set_debug_utils_object_name(&info) };
    }

    /// What limits a descriptor's span here, for errors: the device's `maxStorageBufferRange`,
    /// or the test chunk limit where one is set below it.
    pub fn chunk_limit_name(&self) -> &'static str {
        if self.chunk_bytes < self.info.max_storage_buffer_range as u64 {
            "the test chunk limit (SIROH_MAX_CHUNK_BYTES)"
        } else {
            "the device's maxStorageBufferRange"
        }
    }

    /// The physical device handle.
    pub fn physical(&self) -> vk::PhysicalDevice {
        self.physical
    }
}

impl Drop for Device {
    fn drop(&mut self) {
        // SAFETY: every object made from this device holds an Arc to it, so none is alive now.
        unsafe {
            let _ = self.device.device_wait_idle();
        }
        let report = self.allocator().generate_report();
        for a in &report.allocations {
            self.instance.log.push(Message {
                severity: "error",
                id: "siroh-allocator-leak".into(),
                text: format!(
                    "allocation {:?} of {} bytes was never freed",
                    a.name, a.size
                ),
                general: false,
            });
        }
        // SAFETY: dropped exactly once, here, before the device it allocates from.
        unsafe {
            ManuallyDrop::drop(&mut self.allocator);
            self.device.destroy_device(None);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dev(index: usize, name: &str, t: &str, unusable: Option<&str>) -> DeviceInfo {
        DeviceInfo {
            index,
            name: name.into(),
            device_type: t.into(),
            driver: String::new(),
            driver_version: 0,
            api_version: "1.3.0".into(),
            vendor_id: 0,
            subgroup_size: 32,
            timestamp_period_ns: 1.0,
            timestamp_valid_bits: 64,
            max_storage_buffer_range: 1 << 27,
            max_per_stage_storage_buffers: 32,
            max_memory_allocation_size: 1 << 31,
            max_buffer_size: u32::MAX as u64,
            device_local_heap_bytes: 1 << 34,
            max_compute_work_group_invocations: 1024,
            max_compute_work_group_count: [65535; 3],
            max_compute_shared_memory_size: 32768,
            max_push_constants_size: 128,
            shader_float64: true,
            compute_queue_family: Some(0),
            unusable: unusable.map(String::from),
        }
    }

    #[test]
    fn default_prefers_discrete_then_integrated_then_cpu() {
        let devs = vec![
            dev(0, "llvmpipe", "cpu", None),
            dev(1, "Intel UHD", "integrated", None),
            dev(2, "RTX", "discrete", None),
        ];
        assert_eq!(select(&devs, None).unwrap(), 2);
        assert_eq!(select(&devs[..2], None).unwrap(), 1);
        assert_eq!(select(&devs[..1], None).unwrap(), 0);
        let devs = vec![
            dev(0, "old", "discrete", Some("Vulkan 1.2 is required")),
            dev(1, "llvmpipe", "cpu", None),
        ];
        assert_eq!(select(&devs, None).unwrap(), 1);
    }

    #[test]
    fn explicit_choice_by_index_or_name() {
        let devs = vec![
            dev(0, "llvmpipe (LLVM 15)", "cpu", None),
            dev(1, "NVIDIA H100", "discrete", None),
        ];
        assert_eq!(select(&devs, Some("0")).unwrap(), 0);
        assert_eq!(select(&devs, Some("h100")).unwrap(), 1);
        assert_eq!(select(&devs, Some("LLVMPIPE")).unwrap(), 0);
        let e = select(&devs, Some("radeon")).unwrap_err().to_string();
        assert!(
            e.contains("radeon") && e.contains("0: llvmpipe") && e.contains("1: NVIDIA H100"),
            "{e}"
        );
        let e = select(&devs, Some("7")).unwrap_err().to_string();
        assert!(e.contains("matches no device"), "{e}");
        // A number is an index only, even where the digits are in a device's name.
        for w in ["15", "2", " 1 "] {
            let r = select(&devs, Some(w));
            if w.trim() == "1" {
                assert_eq!(r.unwrap(), 1);
            } else {
                assert!(
                    r.unwrap_err().to_string().contains("matches no device"),
                    "{w}"
                );
            }
        }
        assert!(select(&[], None).is_err());
        let bad = vec![dev(0, "old", "discrete", Some("no compute queue"))];
        assert!(select(&bad, Some("0"))
            .unwrap_err()
            .to_string()
            .contains("no compute queue"));
    }
}
