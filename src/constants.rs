//! Constants shared by Rust and GLSL. This file is the one source of truth: `build.rs` includes it
//! with `#[path]` and writes every `pub const` of type `u32` below as a `#define` into the generated
//! header `siroh_constants.glsl` that the kernels `#include`. Keep it free of `use` and of types other
//! than `u32` so that the build script can include it unchanged.

/// Invocations per workgroup of every 1-D compute kernel (`local_size_x`).
pub const WORKGROUP_SIZE: u32 = 64;

/// Depth of the fixed per-ray traversal stack (entries). A tree deeper than this overflows; the
/// kernel flags it instead of dropping nodes. Builders cap depth to stay below it.
pub const STACK_DEPTH: u32 = 64;

/// Bit set in a child link of [`GpuNode`](crate::layout::GpuNode) when the child is a leaf; the low
/// 31 bits are then the first triangle of the leaf.
pub const LEAF_BIT: u32 = 0x8000_0000;

/// Primitive id written for a ray that hit nothing.
pub const NO_HIT: u32 = 0xFFFF_FFFF;

/// Bit in a hit record's flags: the ray's traversal overflowed the stack (result not trusted).
pub const FLAG_STACK_OVERFLOW: u32 = 1;

/// Bits of the f32 `1 + 2·γ(3)` (γ(n) = nε/(1 − nε), ε = 2⁻²⁴): the factor by which the slab test
/// pads each far distance (Ize 2013). Shared as bits so Rust and GLSL use the identical float.
pub const SLAB_PAD_BITS: u32 = 0x3F80_0003;

/// Bits of the f32 `γ(2)`, `γ(3)`, `γ(5)`, `γ(6)` (γ(n) = nε/(1 − nε), ε = 2⁻²⁴): the error-bound
/// factors of the watertight test's t certification and of the spawned-ray origin offset
/// (`trace::intersect`, `rays::hit_point_error`). Bits, so Rust and GLSL use the identical floats.
pub const GAMMA2_BITS: u32 = 0x3400_0001;
/// `γ(3)`; see [`GAMMA2_BITS`].
pub const GAMMA3_BITS: u32 = 0x3440_0002;
/// `γ(5)`; see [`GAMMA2_BITS`].
pub const GAMMA5_BITS: u32 = 0x34A0_0003;
/// `γ(6)`; see [`GAMMA2_BITS`].
pub const GAMMA6_BITS: u32 = 0x34C0_0005;

/// Entries of the compressed 8-wide kernel's node-group stack (`glsl/trace_cwbvh.comp`, issue 18):
/// each visited node pushes at most one group (its children not yet taken), so a tree of depth d
/// needs at most d entries; [`crate::cwbvh::CwBvh::new`] refuses deeper trees.
pub const CW_STACK_DEPTH: u32 = 64;

/// Most chunks (descriptors) a split array is bound as (`_split` kernel variants; see
/// `crate::gpu::memory::Chunked`): an array larger than the device's `maxStorageBufferRange` is
/// uploaded as chunks of a power-of-two number of elements, each its own buffer and binding, and the
/// kernels select the chunk with constant-index branches. A split traversal kernel binds
/// `6 + 2·(MAX_CHUNKS − 1)` = 28 storage buffers (lavapipe allows 32 per stage); on lavapipe's
/// 128 MiB range that holds 12 · 2^21 = 25.2 M triangles and as many binary nodes.
pub const MAX_CHUNKS: u32 = 12;
