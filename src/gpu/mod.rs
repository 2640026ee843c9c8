//! Vulkan runtime on `ash`.
