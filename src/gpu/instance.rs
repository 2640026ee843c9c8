//! The Vulkan instance: loader, optional Khronos validation layer (with synchronization validation,
//! optionally GPU-assisted validation, via `VK_EXT_validation_features`) and the debug messenger.

use std::ffi::{c_char, CStr};
use std::sync::Arc;

use ash::{ext, vk};

use super::error::{Error, Result};
use super::validation::{messenger_info, MessageLog};

/// The Khronos validation layer's name.
pub const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

/// How to create the instance.
#[derive(Clone, Debug, Default)]
pub struct InstanceOptions {
    /// Enable the Khronos validation layer with synchronization validation.
    pub validation: bool,
    /// Also enable GPU-assisted validation (bounds checks inside shaders); implies `validation`.
    pub gpu_assisted: bool,
}

/// Owns the loader, the `VkInstance` and the debug messenger; destroys them in reverse order.
pub struct Instance {
    /// Keeps libvulkan loaded while the instance and everything made from it live.
    _entry: ash::Entry,
    pub(crate) instance: ash::Instance,
    debug: Option<(ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    /// Messages of warning or error severity; outlives the messenger (see `validation::callback`).
    pub(crate) log: Arc<MessageLog>,
    /// Whether the validation layer is active.
    pub validation: bool,
}

/// Load the Vulkan loader library.
/// Load the Vulkan loader library: `$SIROH_VULKAN_LIBRARY` if set (a path), else the system's.
pub fn load_entry() -> Result<ash::Entry> {
    match std::env::var_os("SIROH_VULKAN_LIBRARY") {
        // SAFETY: loading libvulkan runs its initialisers; the loader is designed to be loaded so.
        Some(path) => unsafe { ash::Entry::load_from(&path) }.map_err(|e| {
            Error::Loader(format!(
                "{} (SIROH_VULKAN_LIBRARY): {e}",
                path.to_string_lossy()
            ))
        }),
        // SAFETY: as above.
        None => unsafe { ash::Entry::load() }.map_err(|e| Error::Loader(e.to_string())),
    }
}

/// Whether the Khronos validation layer is installed.
pub fn validation_available(entry: &ash::Entry) -> bool {
    // SAFETY: a plain query with no external state.
    let layers = unsafe { entry.enumerate_instance_layer_properties() }.unwrap_or_default();
    layers
        .iter()
        .any(|l| l.layer_name_as_c_str().is_ok_and(|n| n == VALIDATION_LAYER))
}

fn instance_extension_available(entry: &ash::Entry, layer: Option<&CStr>, name: &CStr) -> bool {
    // SAFETY: a plain query; `layer` is a NUL-terminated name.
    let props = unsafe { entry.enumerate_instance_extension_properties(layer) }.unwrap_or_default();
    props
        .iter()
        .any(|p| p.extension_name_as_c_str().is_ok_and(|n| n == name))
}

impl Instance {
    /// Create the instance (Vulkan 1.2) with what `opts` asks for.
    pub fn new(opts: &InstanceOptions) -> Result<Arc<Self>> {
        let entry = load_entry()?;
        let validation = opts.validation || opts.gpu_assisted;
        if validation && !validation_available(&entry) {
            return Err(Error::NoValidationLayer);
        }
        let debug_utils = instance_extension_available(&entry, None, ext::debug_utils::NAME)
            || (validation
                && instance_extension_available(
                    &entry,
                    Some(VALIDATION_LAYER),
                    ext::debug_utils::NAME,
                ));
        let features_ext = validation
            && instance_extension_available(
                &entry,
                Some(VALIDATION_LAYER),
                ext::validation_features::NAME,
            );

        let mut extensions: Vec<*const c_char> = Vec::new();
        if debug_utils {
            extensions.push(ext::debug_utils::NAME.as_ptr());
        }
        if features_ext {
            extensions.push(ext::validation_features::NAME.as_ptr());
        }
        let layers: Vec<*const c_char> = if validation {
            vec![VALIDATION_LAYER.as_ptr()]
        } else {
            vec![]
        };

        let app = vk::ApplicationInfo::default()
            .application_name(c"siroh")
            .application_version(1)
            .engine_name(c"siroh")
            .api_version(vk::API_VERSION_1_2);
        let mut enabled = vec![vk::ValidationFeatureEnableEXT::SYNCHRONIZATION_VALIDATION];
        if opts.gpu_assisted {
            enabled.push(vk::ValidationFeatureEnableEXT::GPU_ASSISTED);
            enabled.push(vk::ValidationFeatureEnableEXT::GPU_ASSISTED_RESERVE_BINDING_SLOT);
        }
        let mut features =
            vk::ValidationFeaturesEXT::default().enabled_validation_features(&enabled);
        let log = Arc::new(MessageLog::default());
        // Reports problems in vkCreateInstance/vkDestroyInstance themselves.
        let mut creation_messenger = messenger_info(&log);
        let mut info = vk::InstanceCreateInfo::default()
            .application_info(&app)
            .enabled_layer_names(&layers)
            .enabled_extension_names(&extensions);
        if debug_utils {
            info = info.push_next(&mut creation_messenger);
        }
        if features_ext {
            info = info.push_next(&mut features);
        }
        // SAFETY: every pointer in `info` refers to locals that live until the call returns.
        let instance = match unsafe { entry.create_instance(&info, None) } {
            Ok(i) => i,
            Err(vk::Result::ERROR_INCOMPATIBLE_DRIVER) => {
                return Err(Error::NoDevice(
                    "the Vulkan loader found no driver (install mesa-vulkan-drivers for lavapipe, or check VK_ICD_FILENAMES)".into(),
                ))
            }
            Err(result) => return Err(Error::Vk { op: "vkCreateInstance", resource: "siroh".into(), result }),
        };
        let debug = if debug_utils {
            let loader = ext::debug_utils::Instance::new(&entry, &instance);
            // SAFETY: the create info's user data is `log`, which this struct keeps alive longer.
            match unsafe { loader.create_debug_utils_messenger(&messenger_info(&log), None) } {
                Ok(m) => Some((loader, m)),
                Err(result) => {
                    // SAFETY: nothing else was created from the instance yet.
                    unsafe { instance.destroy_instance(None) };
                    return Err(Error::Vk {
                        op: "vkCreateDebugUtilsMessengerEXT",
                        resource: "siroh".into(),
                        result,
                    });
                }
            }
        } else {
            None
        };
        Ok(Arc::new(Self {
            _entry: entry,
            instance,
            debug,
            log,
            validation,
        }))
    }

    /// The log of warning and error messages.
    pub fn log(&self) -> &Arc<MessageLog> {
        &self.log
    }

    /// The debug-utils device loader, when the extension is enabled (for naming objects).
    pub(crate) fn has_debug_utils(&self) -> bool {
        self.debug.is_some()
    }
}

impl Drop for Instance {
    fn drop(&mut self) {
        // SAFETY: every device made from this instance holds an `Arc<Instance>`, so all are gone;
        // the messenger goes first, then the instance (it reports through the creation messenger).
        unsafe {
            if let Some((loader, m)) = self.debug.take() {
                loader.destroy_debug_utils_messenger(m, None);
            }
            self.instance.destroy_instance(None);
        }
    }
}
