//! Errors of the Vulkan layer. Each names the operation and, where there is one, the resource.

use ash::vk;

/// Result of the GPU layer.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What went wrong in the Vulkan runtime.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The Vulkan loader library could not be opened.
    #[error("no Vulkan loader: {0} (install libvulkan1 and a driver, e.g. mesa-vulkan-drivers)")]
    Loader(String),
    /// A Vulkan call failed.
    #[error("{op} failed for {resource}: {result}")]
    Vk {
        /// The Vulkan entry point.
        op: &'static str,
        /// What it was called for.
        resource: String,
        /// The driver's result code.
        result: vk::Result,
    },
    /// No device (or none with Vulkan 1.2 and a compute queue).
    #[error("no usable Vulkan device: {0}")]
    NoDevice(String),
    /// `--device` matched nothing.
    #[error("--device {wanted:?} matches no device; available: {available}")]
    DeviceNotFound {
        /// The index or name substring asked for.
        wanted: String,
        /// The devices that exist, as "index: name".
        available: String,
    },
    /// The validation layer was asked for but is not installed.
    #[error("validation requested but VK_LAYER_KHRONOS_validation is not available (install vulkan-validationlayers)")]
    NoValidationLayer,
    /// The compute queue cannot write timestamps.
    #[error("device {device:?}: its compute queue family {family} has no timestamp support (timestampValidBits = 0)")]
    NoTimestamps {
        /// Device name.
        device: String,
        /// Queue family index.
        family: u32,
    },
    /// A memory allocation failed.
    #[error("allocating {size} bytes for {resource}: {source}")]
    Alloc {
        /// Buffer name.
        resource: String,
        /// Bytes requested.
        size: u64,
        /// The allocator's error.
        #[source]
        source: gpu_allocator::AllocationError,
    },
    /// A kernel or variant is not among the embedded SPIR-V modules.
    #[error("no embedded kernel {kernel:?} variant {variant:?}")]
    NoKernel {
        /// Kernel file stem.
        kernel: String,
        /// Variant name.
        variant: String,
    },
    /// A caller asked for something the API cannot do (zero-sized buffer, wrong buffer count, ...).
    #[error("{0}")]
    Invalid(String),
    /// The device ended traversal loops early (lavapipe leaves an invocation's loops after
    /// 65,535 iterations in all): those rays came back as misses with capped counters.
    #[error(
        "{traversals} ray traversals (dispatches of {rays} rays) were cut short by the device (it ended the kernel's loop early: \
         lavapipe stops an invocation's loops after 65,535 iterations in all, e.g. rays crossing thousands \
         of overlapping boxes; a persistent kernel's invocation traces up to {per_invocation} rays there, which share that \
         budget, so a kernel with one invocation per ray, e.g. --kernel quantized or while-while, may trace \
         what a persistent one cannot); their hits and counts would be wrong, so none is reported",
        per_invocation = crate::gpu::trace::PERSISTENT_RAYS_CPU
    )]
    TraversalCutShort {
        /// Traversals (or persistent invocations' remaining rays) cut short, over every
        /// dispatch of the submission.
        traversals: u32,
        /// Rays in one dispatch.
        rays: u32,
    },
    /// A submission did not finish in time.
    #[error("GPU work {what} did not finish within {seconds} s (device lost or hung?)")]
    Timeout {
        /// What was submitted.
        what: String,
        /// The wait limit.
        seconds: u64,
    },
}

/// Shorthand to map an `ash` result into [`Error::Vk`].
pub(crate) trait VkContext<T> {
    fn vk(self, op: &'static str, resource: impl Into<String>) -> Result<T>;
}

impl<T> VkContext<T> for std::result::Result<T, vk::Result> {
    fn vk(self, op: &'static str, resource: impl Into<String>) -> Result<T> {
        self.map_err(|result| Error::Vk {
            op,
            resource: resource.into(),
            result,
        })
    }
}
