//! Host side of the traversal kernels (`glsl/trace.comp`): the tree uploaded once, a prepared ray
//! batch whose buffers and descriptor sets are made once, and timed or counting dispatches.

use ash::vk;
use gpu_allocator::MemoryLocation;

use std::sync::{Arc, OnceLock};

use super::memory::{chunk_shift, ChunkPlan, Chunked};
use super::{Bindings, Buffer, Device, Error, Gpu, Kernel, Result, Timestamps};
use crate::constants::{MAX_CHUNKS, WORKGROUP_SIZE};
use crate::layout::{FlatBvh, GpuHit, GpuNode, GpuRay, GpuTriangle};

/// Which query a kernel answers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Query {
    /// Nearest hit with t, primitive id and barycentrics.
    Closest,
    /// Any hit in (tmin, tmax] (occlusion); stops at the first.
    Any,
}

/// Ray/triangle test of a kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TriangleTest {
    /// Woop, Benthin & Wald 2013 (the default): in f32, or with its double-precision fallback
    /// where the tracer is built with it ([`Tracer::with_fp64`]).
    Watertight,
    /// The watertight test with its double-precision fallback whatever the tracer's choice (needs
    /// `shaderFloat64`): so that one tracer times the f32 test and the fallback paired (the
    /// accuracy study). If-if loop only.
    WatertightFp64,
    /// Moller & Trumbore 1997 (for the speed-against-leaks comparison only).
    MollerTrumbore,
}

/// How a kernel's traversal loop is organised (`glsl/trace.comp`); the CPU reference for each is
/// [`crate::trace::Traversal`] ([`Loop::reference`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Loop {
    /// One inner node or one leaf per pass of a single loop (Aila & Laine's "if-if").
    #[default]
    IfIf,
    /// An inner-node loop until a leaf is reached, then a leaf loop ("while-while").
    WhileWhile,
    /// While-while with the first leaf postponed until a second is found (speculative traversal).
    Speculative,
    /// While-while in a fixed grid of [`PERSISTENT_GROUPS`] workgroups whose invocations loop over
    /// the rays `i, i + grid, i + 2·grid, …` (persistent threads with a static schedule; the
    /// dynamic fetch through an atomic counter lost rays on lavapipe, see `glsl/trace.comp`).
    Persistent,
}

impl Loop {
    /// The CPU traversal with the same node visits and triangle tests per ray.
    pub fn reference(self) -> crate::trace::Traversal {
        match self {
            Loop::Speculative => crate::trace::Traversal::Speculative,
            _ => crate::trace::Traversal::Ordered,
        }
    }

    /// The variant-name part (`glsl/trace.comp` `@variant` lines), `None` for if-if.
    fn tag(self) -> Option<&'static str> {
        match self {
            Loop::IfIf => None,
            Loop::WhileWhile => Some("ww"),
            Loop::Speculative => Some("spec"),
            Loop::Persistent => Some("pers"),
        }
    }
}

/// Workgroups of a persistent-threads dispatch on a GPU (at most one per `WORKGROUP_SIZE` rays):
/// what an H100 holds resident at once (132 SMs × 32 groups of 64 invocations).
pub const PERSISTENT_GROUPS: u32 = 4224;
/// The same on a CPU device (lavapipe): a few groups per core of a large machine, or more where
/// an invocation would otherwise trace over [`PERSISTENT_RAYS_CPU`] rays.
pub const PERSISTENT_GROUPS_CPU: u32 = 64;
/// Most rays one persistent invocation traces on a CPU device: lavapipe ends an invocation's
/// loops once their iterations together reach 65,535 (`glsl/trace.comp`, CUT), and a persistent
/// invocation's rays share that budget (at 506 rays each, a 1920×1080 frame of Sponza was cut
/// short). Every published lavapipe figure of these kernels was measured at 256×256 (`siroh
/// kernels`' default: 16 rays per invocation on [`PERSISTENT_GROUPS_CPU`] groups), which this keeps;
/// at 512×512, 16 rays per invocation (256 groups) against 64 (64 groups) timed the same
/// (docs/RESULTS.md, "Persistent threads on lavapipe").
pub const PERSISTENT_RAYS_CPU: u32 = 16;

/// One compiled variant of the traversal kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Variant {
    /// Closest or any hit.
    pub query: Query,
    /// Record nodes visited / triangles tested per ray (never used for timing).
    pub counters: bool,
    /// Triangle test.
    pub test: TriangleTest,
    /// Slab padding in ULPs of 1.0 instead of the default `1 + 2γ(3)` (= 3 ULPs); only for the
    /// speed-against-false-misses study (closest hit, watertight, no counters: the `pad0`, `pad1`,
    /// `pad2` variants in f32 as the default kernel of every timing run, `pad0_fp64` ... in a
    /// tracer built with the double-precision fallback, so that only the padding differs).
    pub pad_ulps: Option<u32>,
    /// The traversal loop. Loops other than if-if exist for the f32 watertight test only.
    pub traversal: Loop,
    /// Read the tree's quantized 32-byte nodes ([`crate::qbvh`]) instead of the 64-byte ones
    /// (f32 watertight test, if-if, while-while or persistent loop; the tree must be uploaded
    /// with them, [`DeviceTree::upload_quantized`]).
    pub quantized: bool,
}

impl Variant {
    /// The closest-hit watertight variant, with or without counters.
    pub fn closest(counters: bool) -> Self {
        Self {
            query: Query::Closest,
            counters,
            test: TriangleTest::Watertight,
            pad_ulps: None,
            traversal: Loop::IfIf,
            quantized: false,
        }
    }

    /// The any-hit watertight variant, with or without counters.
    pub fn any(counters: bool) -> Self {
        Self {
            query: Query::Any,
            counters,
            test: TriangleTest::Watertight,
            pad_ulps: None,
            traversal: Loop::IfIf,
            quantized: false,
        }
    }

    /// The `// @variant` name in `glsl/trace.comp`; `fp64` selects the watertight test with its
    /// double-precision fallback (devices with `shaderFloat64`).
    pub fn kernel_name(&self, fp64: bool) -> String {
        let fp64 = fp64 || self.test == TriangleTest::WatertightFp64;
        if let Some(u) = self.pad_ulps {
            return if fp64 {
                format!("pad{u}_fp64")
            } else {
                format!("pad{u}")
            };
        }
        let mut parts = Vec::new();
        if self.query == Query::Any {
            parts.push("any");
        }
        if self.quantized {
            parts.push("q");
        }
        if let Some(tag) = self.traversal.tag() {
            // f32 watertight only: the other loops have no fp64 or Möller–Trumbore build.
            parts.push(tag);
            if self.counters {
                parts.push("counters");
            }
            return parts.join("_");
        }
        match self.test {
            // The quantized if-if loop has the f32 watertight test only.
            _ if self.quantized => {}
            TriangleTest::Watertight | TriangleTest::WatertightFp64 if fp64 => parts.push("fp64"),
            TriangleTest::Watertight | TriangleTest::WatertightFp64 => {}
            TriangleTest::MollerTrumbore => parts.push("mt"),
        }
        if self.counters {
            parts.push("counters");
        }
        if parts.is_empty() {
            "base".into()
        } else {
            parts.join("_")
        }
    }
}

/// The triangle test a timing run names (`--kernel`): the same default on every device, so two
/// devices' figures time the same code unless asked otherwise.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum KernelChoice {
    /// Woop, Benthin & Wald 2013 in f32 (kernel `base`, `any`): the default everywhere.
    #[default]
    Watertight,
    /// The watertight test with its double-precision fallback for edge values that round to 0
    /// (kernel `fp64`, `any_fp64`); needs `shaderFloat64`.
    WatertightFp64,
    /// Möller & Trumbore 1997 (kernel `mt`, `any_mt`), for the speed-against-leaks comparison.
    MollerTrumbore,
    /// The f32 watertight test in Aila & Laine's while-while loop (kernel `ww`, `any_ww`).
    WhileWhile,
    /// While-while with speculative traversal (kernel `spec`, `any_spec`).
    Speculative,
    /// While-while in persistent threads fetching rays through an atomic (kernel `pers`,
    /// `any_pers`).
    Persistent,
    /// If-if over quantized 32-byte nodes ([`crate::qbvh`], kernel `q`, `any_q`).
    Quantized,
    /// While-while over quantized nodes (kernel `q_ww`, `any_q_ww`).
    QuantizedWhileWhile,
    /// Persistent threads over quantized nodes (kernel `q_pers`, `any_q_pers`).
    QuantizedPersistent,
}

impl KernelChoice {
    /// Every choice, in `--kernel` order.
    pub const ALL: [KernelChoice; 9] = [
        KernelChoice::Watertight,
        KernelChoice::WatertightFp64,
        KernelChoice::MollerTrumbore,
        KernelChoice::WhileWhile,
        KernelChoice::Speculative,
        KernelChoice::Persistent,
        KernelChoice::Quantized,
        KernelChoice::QuantizedWhileWhile,
        KernelChoice::QuantizedPersistent,
    ];

    /// The `--kernel` name.
    pub fn name(self) -> &'static str {
        match self {
            KernelChoice::Watertight => "watertight",
            KernelChoice::WatertightFp64 => "watertight-fp64",
            KernelChoice::MollerTrumbore => "moller-trumbore",
            KernelChoice::WhileWhile => "while-while",
            KernelChoice::Speculative => "speculative",
            KernelChoice::Persistent => "persistent",
            KernelChoice::Quantized => "quantized",
            KernelChoice::QuantizedWhileWhile => "quantized-while-while",
            KernelChoice::QuantizedPersistent => "quantized-persistent",
        }
    }

    /// The traversal loop.
    pub fn traversal(self) -> Loop {
        match self {
            KernelChoice::WhileWhile | KernelChoice::QuantizedWhileWhile => Loop::WhileWhile,
            KernelChoice::Speculative => Loop::Speculative,
            KernelChoice::Persistent | KernelChoice::QuantizedPersistent => Loop::Persistent,
            _ => Loop::IfIf,
        }
    }

    /// Whether the kernel reads the quantized nodes ([`crate::qbvh`]): its CPU reference is the
    /// tree with the decoded boxes.
    pub fn quantized(self) -> bool {
        matches!(
            self,
            KernelChoice::Quantized
                | KernelChoice::QuantizedWhileWhile
                | KernelChoice::QuantizedPersistent
        )
    }

    /// The CPU reference's triangle test for this kernel built with (`fp64`) or without the
    /// watertight test's double-precision fallback.
    pub fn reference_test(self, fp64: bool) -> crate::trace::TriTest {
        match (self.test(), fp64) {
            (TriangleTest::MollerTrumbore, _) => crate::trace::TriTest::MollerTrumbore,
            (TriangleTest::WatertightFp64, _) | (TriangleTest::Watertight, true) => {
                crate::trace::TriTest::WatertightFp64
            }
            (TriangleTest::Watertight, false) => crate::trace::TriTest::Watertight,
        }
    }

    /// Whether the device `info` describes can run this kernel: one error line where it cannot
    /// (`--kernel watertight-fp64` needs shaderFloat64), checked before any work.
    pub fn check_device(self, info: &super::device::DeviceInfo) -> std::result::Result<(), String> {
        if self.fp64() && !info.shader_float64 {
            return Err(format!(
                "--kernel {} needs shaderFloat64, which {} lacks",
                self.name(),
                info.name
            ));
        }
        Ok(())
    }

    /// The triangle test.
    pub fn test(self) -> TriangleTest {
        match self {
            KernelChoice::MollerTrumbore => TriangleTest::MollerTrumbore,
            _ => TriangleTest::Watertight,
        }
    }

    /// Whether the double-precision fallback is compiled in.
    pub fn fp64(self) -> bool {
        self == KernelChoice::WatertightFp64
    }

    /// The timed (no counters) variant for `query`.
    pub fn variant(self, query: Query, counters: bool) -> Variant {
        Variant {
            query,
            counters,
            test: self.test(),
            pad_ulps: None,
            traversal: self.traversal(),
            quantized: self.quantized(),
        }
    }
}

impl std::fmt::Display for KernelChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for KernelChoice {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == s.trim())
            .ok_or_else(|| {
                format!(
                    "--kernel {s:?}: expected one of {}",
                    Self::ALL.map(|k| k.name()).join(", ")
                )
            })
    }
}

/// Storage buffers of the trace kernel: nodes, triangles, rays, hits, counters, status.
const TRACE_BUFFERS: u32 = 6;
/// Storage buffers of a `_split` traversal kernel: the plain kernel's six (nodes and triangles as
/// their chunk 0), then chunks 1.. of the nodes and chunks 1.. of the triangles (`glsl/split.glsl`).
pub(super) const SPLIT_TRACE_BUFFERS: u32 = TRACE_BUFFERS + 2 * (MAX_CHUNKS - 1);

/// The `_split` variant of kernel variant `name` (`base` → `split`).
pub(crate) fn split_variant_name(name: &str) -> String {
    if name == "base" {
        "split".into()
    } else {
        format!("{name}_split")
    }
}

/// A tree's node and triangle arrays uploaded, both unsplit (the plain kernels) when each fits
/// one descriptor, else both split at the device's chunk size (the `_split` kernels read both
/// arrays by chunk); `what` names the node array in messages ("nodes", "wide nodes", …);
/// `split` splits them whatever their size (another array of the tree needs the split kernels).
/// Errors (an empty array, too many chunks) before any upload.
pub(super) fn upload_tree_arrays<N: bytemuck::Pod>(
    gpu: &Gpu,
    name: &str,
    what: &str,
    nodes: &[N],
    triangles: &[GpuTriangle],
    split: bool,
) -> Result<(Chunked, Chunked)> {
    if nodes.is_empty() || triangles.is_empty() {
        return Err(Error::Invalid(format!(
            "tree {name:?} is empty: nothing to upload"
        )));
    }
    let limit = (gpu.device.chunk_bytes, gpu.device.chunk_limit_name());
    let (node_bytes, tri_bytes) = (
        std::mem::size_of::<N>() as u64,
        std::mem::size_of::<GpuTriangle>() as u64,
    );
    let (n, t) = (nodes.len() as u64, triangles.len() as u64);
    let split = split || n * node_bytes > limit.0 || t * tri_bytes > limit.0;
    let np = ChunkPlan::new(&format!("{name} nodes"), n, node_bytes, limit, split)?;
    let tp = ChunkPlan::new(&format!("{name} triangles"), t, tri_bytes, limit, split)?;
    Ok((
        Chunked::upload(gpu, &format!("{name} {what}"), nodes, np)?,
        Chunked::upload(gpu, &format!("{name} triangles"), triangles, tp)?,
    ))
}

/// The specialization constants of a `_split` traversal kernel whose nodes are `node_bytes` each:
/// the chunk shifts of its nodes and triangles on `device`.
pub(super) fn split_spec(device: &Device, node_bytes: u64) -> Result<[u32; 2]> {
    Ok([
        chunk_shift(node_bytes, device.chunk_bytes)?,
        chunk_shift(
            std::mem::size_of::<GpuTriangle>() as u64,
            device.chunk_bytes,
        )?,
    ])
}
/// Words of the status buffer: overflowed rays, first overflowed ray, invalid rays, traversals cut
/// short by the device (`glsl/trace.comp`, FINISH).
pub(super) const STATUS_WORDS: usize = 4;

/// A flattened tree on the device.
pub struct DeviceTree {
    /// `GpuNode`s (split into chunks where larger than a descriptor can span).
    pub nodes: Chunked,
    /// The quantized nodes ([`crate::qbvh`]) for the quantized kernels, where uploaded
    /// ([`DeviceTree::upload_quantized`]; split where the other arrays are).
    pub qnodes: Option<Chunked>,
    /// `GpuTriangle`s in leaf order (split with the nodes).
    pub triangles: Chunked,
    /// Node count.
    pub node_count: u32,
    /// Triangle count.
    pub triangle_count: u32,
}

impl DeviceTree {
    /// Upload `tree` (once per tree). Only positions and primitive ids travel: what the kernels read.
    pub fn upload(gpu: &Gpu, name: &str, tree: &FlatBvh) -> Result<Self> {
        Self::upload_quantized(gpu, name, tree, None)
    }

    /// `tree` on the device for the binary kernel `kernel`: with its quantized nodes
    /// ([`crate::qbvh`]) where that kernel reads them, which are returned too (their decoded tree
    /// is the kernel's CPU reference).
    pub fn upload_for(
        gpu: &Gpu,
        kernel: KernelChoice,
        name: &str,
        tree: &FlatBvh,
    ) -> Result<(Self, Option<crate::qbvh::QuantizedBvh>)> {
        let quantized = if kernel.quantized() {
            Some(
                crate::qbvh::quantize(tree)
                    .map_err(|e| Error::Invalid(format!("{name}: quantized nodes: {e}")))?,
            )
        } else {
            None
        };
        let dev = Self::upload_quantized(gpu, name, tree, quantized.as_ref())?;
        Ok((dev, quantized))
    }

    /// [`DeviceTree::upload`] with the quantized nodes of `tree` ([`crate::qbvh::quantize`]) for
    /// the quantized kernels; `quantized` is `None` for a tree they will not trace. All three
    /// arrays are split into chunks where any of them exceeds a descriptor.
    pub fn upload_quantized(
        gpu: &Gpu,
        name: &str,
        tree: &FlatBvh,
        quantized: Option<&crate::qbvh::QuantizedBvh>,
    ) -> Result<Self> {
        let limit = (gpu.device.chunk_bytes, gpu.device.chunk_limit_name());
        let slot_bytes = std::mem::size_of::<crate::qbvh::GpuQSlot>() as u64;
        let slots_too_large =
            quantized.is_some_and(|q| q.slots.len() as u64 * slot_bytes > limit.0);
        let (nodes, triangles) = upload_tree_arrays(
            gpu,
            name,
            "nodes",
            &tree.nodes,
            &tree.triangles,
            slots_too_large,
        )?;
        let split = nodes.is_split() || triangles.is_split();
        let qnodes = quantized
            .map(|q| {
                let what = format!("{name} quantized nodes");
                let plan = ChunkPlan::new(&what, q.slots.len() as u64, slot_bytes, limit, split)?;
                Chunked::upload(gpu, &what, &q.slots, plan)
            })
            .transpose()?;
        Ok(Self {
            nodes,
            qnodes,
            triangles,
            node_count: tree.nodes.len() as u32,
            triangle_count: tree.triangles.len() as u32,
        })
    }
}

impl DeviceTree {
    /// Whether the tree's arrays are split into chunks (traced by the `_split` kernels).
    pub fn is_split(&self) -> bool {
        self.nodes.is_split() || self.triangles.is_split()
    }

    /// Its device buffers: "nodes … , triangles …" (with chunks where split).
    pub fn describe(&self) -> String {
        let d = super::memory::describe_tree(&self.nodes, &self.triangles);
        match &self.qnodes {
            Some(q) => format!("{d}, quantized nodes {}", q.describe()),
            None => d,
        }
    }
}

/// What one dispatch reported beyond the hits.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TraceStatus {
    /// Rays whose traversal stack overflowed (their results are not trusted).
    pub overflowed: u32,
    /// Lowest index of an overflowed ray (`u32::MAX` if none).
    pub first_overflow: u32,
    /// Rays rejected as invalid (NaN/Inf, zero direction, tmin > tmax): clean misses.
    pub invalid: u32,
}

/// A batch of up to `capacity` rays with its device buffers, made once and reused for every frame
/// and every tree: nothing is allocated, uploaded or created inside a timed loop.
pub struct RayBatch {
    /// Rays (device-local).
    pub rays: Buffer,
    rays_staging: Buffer,
    /// Hits (device-local).
    pub hits: Buffer,
    /// Per-ray (nodes, tris) counters (device-local).
    pub counters: Buffer,
    pub(super) status: Buffer,
    pub(super) status_host: Buffer,
    /// Capacity in rays.
    pub capacity: u32,
    /// Rays currently uploaded.
    pub count: u32,
}

impl RayBatch {
    /// A traversal kernel's descriptor set over a tree's `nodes` and `triangles` and this batch's
    /// rays, hits, counters and status (the binding order of `glsl/trace.comp` and
    /// `glsl/trace_wide.comp`).
    /// With `split` (a `_split` kernel), chunks 1.. of the nodes and of the triangles follow
    /// (bindings past an array's last chunk get its chunk 0, never read).
    pub(super) fn bind(
        &self,
        kernel: &Kernel,
        nodes: &Chunked,
        triangles: &Chunked,
        split: bool,
    ) -> Result<Bindings> {
        if !split && (nodes.is_split() || triangles.is_split()) {
            return Err(Error::Invalid(format!(
                "kernel {} reads one chunk per array; the tree has {} node and {} triangle chunks",
                kernel.name, nodes.plan.chunks, triangles.plan.chunks
            )));
        }
        let mut buffers = vec![
            nodes.binding(0),
            triangles.binding(0),
            &self.rays,
            &self.hits,
            &self.counters,
            &self.status,
        ];
        if split {
            for array in [nodes, triangles] {
                buffers.extend((1..MAX_CHUNKS as usize).map(|k| array.binding(k)));
            }
        }
        kernel.bind(&buffers)
    }

    /// Buffers for up to `capacity` (> 0) rays.
    pub fn new(gpu: &Gpu, capacity: u32) -> Result<Self> {
        if capacity == 0 {
            return Err(Error::Invalid("ray batch of 0 rays".into()));
        }
        let n = capacity as u64;
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER
            | vk::BufferUsageFlags::TRANSFER_SRC
            | vk::BufferUsageFlags::TRANSFER_DST;
        let ray_bytes = n * std::mem::size_of::<GpuRay>() as u64;
        Ok(Self {
            rays: gpu.buffer("rays", ray_bytes, storage, MemoryLocation::GpuOnly)?,
            rays_staging: gpu.buffer(
                "rays (staging)",
                ray_bytes,
                vk::BufferUsageFlags::TRANSFER_SRC,
                MemoryLocation::CpuToGpu,
            )?,
            hits: gpu.buffer(
                "hits",
                n * std::mem::size_of::<GpuHit>() as u64,
                storage,
                MemoryLocation::GpuOnly,
            )?,
            counters: gpu.buffer("counters", n * 8, storage, MemoryLocation::GpuOnly)?,
            status: gpu.buffer(
                "trace status",
                (STATUS_WORDS * 4) as u64,
                storage,
                MemoryLocation::GpuOnly,
            )?,
            status_host: gpu.buffer(
                "trace status (readback)",
                (STATUS_WORDS * 4) as u64,
                vk::BufferUsageFlags::TRANSFER_DST,
                MemoryLocation::GpuToCpu,
            )?,
            capacity,
            count: 0,
        })
    }

    /// Upload `rays` (at most `capacity`).
    pub fn upload(&mut self, gpu: &Gpu, rays: &[GpuRay]) -> Result<()> {
        if rays.len() > self.capacity as usize {
            return Err(Error::Invalid(format!(
                "{} rays exceed the batch capacity {}",
                rays.len(),
                self.capacity
            )));
        }
        self.rays_staging.write(rays)?;
        let bytes = std::mem::size_of_val(rays) as u64;
        gpu.run("upload rays", |r| {
            r.copy(&self.rays_staging, &self.rays, bytes);
            Ok(())
        })?;
        self.count = rays.len() as u32;
        Ok(())
    }

    /// Read back the rays (e.g. those generated on the GPU).
    pub fn rays(&self, gpu: &Gpu) -> Result<Vec<GpuRay>> {
        gpu.download(&self.rays, self.count as usize)
    }

    /// Read back the hits of the last dispatch.
    pub fn hits(&self, gpu: &Gpu) -> Result<Vec<GpuHit>> {
        gpu.download(&self.hits, self.count as usize)
    }

    /// Read back the per-ray `[nodes visited, triangles tested]` of the last counting dispatch.
    pub fn counters(&self, gpu: &Gpu) -> Result<Vec<[u32; 2]>> {
        gpu.download(&self.counters, self.count as usize)
    }

    /// Read the status words of the last dispatch: an error where the device cut traversals
    /// short ([`Error::TraversalCutShort`]), whose results are wrong.
    pub fn status(&self) -> Result<TraceStatus> {
        let w: Vec<u32> = self.status_host.read(STATUS_WORDS)?;
        if w[3] > 0 {
            return Err(Error::TraversalCutShort {
                traversals: w[3],
                rays: self.count,
            });
        }
        Ok(TraceStatus {
            overflowed: w[0],
            first_overflow: w[1],
            invalid: w[2],
        })
    }
}

/// Push constants of `glsl/raygen.comp`.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct RaygenPush {
    origin: [f32; 4],
    forward: [f32; 4],
    /// xyz right, w tan(vfov/2)·aspect.
    right: [f32; 4],
    /// xyz up, w tan(vfov/2).
    up: [f32; 4],
    width: u32,
    height: u32,
}

/// Primary-ray generation on the GPU (`glsl/raygen.comp`, the port of [`crate::rays::primary`]),
/// writing straight into a [`RayBatch`].
pub struct PrimaryRaygen {
    kernel: Kernel,
}

/// A [`PrimaryRaygen`] bound to one batch.
pub struct RaygenBindings(Bindings);

impl PrimaryRaygen {
    /// Build the pipeline.
    pub fn new(gpu: &Gpu) -> Result<Self> {
        Ok(Self {
            kernel: gpu.kernel(
                "raygen",
                "base",
                1,
                std::mem::size_of::<RaygenPush>() as u32,
            )?,
        })
    }

    /// Bind the rays buffer of `batch`.
    pub fn bind(&self, batch: &RayBatch) -> Result<RaygenBindings> {
        Ok(RaygenBindings(self.kernel.bind(&[&batch.rays])?))
    }

    /// Write the `width × height` primary rays of `camera` into `batch` (its count becomes the pixel
    /// count). No upload: the rays are made where they are traced.
    pub fn generate(
        &self,
        gpu: &Gpu,
        set: &RaygenBindings,
        batch: &mut RayBatch,
        camera: &crate::scene::Camera,
        width: u32,
        height: u32,
    ) -> Result<()> {
        let n = width as u64 * height as u64;
        if n == 0 || n > batch.capacity as u64 {
            return Err(Error::Invalid(format!(
                "{width}x{height} primary rays for a batch of {}",
                batch.capacity
            )));
        }
        let (forward, right, up) = camera.basis();
        let tan_half = (camera.vfov_deg.to_radians() * 0.5).tan();
        let aspect = width as f32 / height as f32;
        let push = RaygenPush {
            origin: camera.position.extend(0.0).to_array(),
            forward: forward.extend(0.0).to_array(),
            right: right.extend(tan_half * aspect).to_array(),
            up: up.extend(tan_half).to_array(),
            width,
            height,
        };
        let groups = workgroups(gpu, n as u32);
        gpu.run("primary raygen", |r| {
            r.dispatch(&self.kernel, &set.0, bytemuck::bytes_of(&push), groups);
            r.barrier();
            Ok(())
        })?;
        batch.count = n as u32;
        Ok(())
    }
}

/// The traversal kernels, created once; bindings per (tree, batch) pair. The `_split` variants
/// (for trees whose arrays are split into chunks) are made when the first such tree is bound.
pub struct Tracer {
    device: Arc<Device>,
    kernels: Vec<(Variant, Kernel)>,
    split: OnceLock<Vec<(Variant, Kernel)>>,
    timestamps: Timestamps,
    fp64: bool,
}

/// Descriptor sets binding one tree and one batch to every kernel variant.
pub struct TraceBindings {
    sets: Vec<(Variant, Bindings)>,
    /// The sets bind the `_split` kernels.
    split: bool,
}

/// `kernels`' `_split` variants, made once into `cell` by `make` when first asked for.
pub(super) fn split_kernels<V: Copy>(
    cell: &OnceLock<Vec<(V, Kernel)>>,
    make: impl FnOnce() -> Result<Vec<(V, Kernel)>>,
) -> Result<&[(V, Kernel)]> {
    if let Some(k) = cell.get() {
        return Ok(k);
    }
    let made = make()?;
    Ok(cell.get_or_init(|| made))
}

/// The kernel of `variant` among `kernels` and its descriptor set among `sets`.
pub(super) fn find_bound<'a, V: PartialEq + std::fmt::Debug>(
    kernels: &'a [(V, Kernel)],
    sets: &'a [(V, Bindings)],
    variant: V,
) -> Result<(&'a Kernel, &'a Bindings)> {
    let kernel = kernels
        .iter()
        .find(|(v, _)| *v == variant)
        .map(|(_, k)| k)
        .ok_or_else(|| Error::Invalid(format!("trace variant {variant:?} was not prepared")))?;
    let set = sets
        .iter()
        .find(|(v, _)| *v == variant)
        .map(|(_, b)| b)
        .ok_or_else(|| Error::Invalid(format!("trace variant {variant:?} is not bound")))?;
    Ok((kernel, set))
}

/// The pipelines of `variants` of the traversal kernel file `file` (named by `name`), with the
/// watertight test's double-precision fallback when `fp64` (refused on a device without
/// `shaderFloat64`).
pub(super) fn trace_kernels<V: Copy>(
    gpu: &Gpu,
    file: &str,
    variants: &[V],
    fp64: bool,
    name: impl Fn(&V) -> String,
) -> Result<Vec<(V, Kernel)>> {
    trace_kernels_on(&gpu.device, file, variants, fp64, name, None)
}

/// [`trace_kernels`] on `device`; with `split` the `_split` variants, specialized with those
/// chunk shifts (nodes, triangles).
pub(super) fn trace_kernels_on<V: Copy>(
    device: &Arc<Device>,
    file: &str,
    variants: &[V],
    fp64: bool,
    name: impl Fn(&V) -> String,
    split: Option<[u32; 2]>,
) -> Result<Vec<(V, Kernel)>> {
    if fp64 && !device.info.shader_float64 {
        return Err(Error::Invalid(format!(
            "the watertight-fp64 {file} kernel needs shaderFloat64, which {} lacks",
            device.info.name
        )));
    }
    variants
        .iter()
        .map(|v| {
            let k = match split {
                None => Kernel::new(device, file, &name(v), TRACE_BUFFERS, 4)?,
                Some(spec) => Kernel::with_spec(
                    device,
                    file,
                    &split_variant_name(&name(v)),
                    SPLIT_TRACE_BUFFERS,
                    4,
                    &spec,
                )?,
            };
            Ok((*v, k))
        })
        .collect()
}

/// Workgroup counts for `n` invocations, in two dimensions past the per-dimension limit.
/// Push constants and grid of a dispatch of `variant` over `n` rays: persistent threads get a
/// fixed grid ([`PERSISTENT_GROUPS`], [`PERSISTENT_GROUPS_CPU`] on a CPU device), the others one
/// invocation per ray.
pub(super) fn trace_dispatch(gpu: &Gpu, variant: Variant, n: u32) -> ([u8; 4], [u32; 3]) {
    let groups = if variant.traversal == Loop::Persistent {
        let info = gpu.info();
        [
            persistent_groups(
                n,
                info.device_type == "cpu",
                info.max_compute_work_group_count[0],
            ),
            1,
            1,
        ]
    } else {
        workgroups(gpu, n)
    };
    (n.to_ne_bytes(), groups)
}

/// Workgroups of a persistent dispatch over `n` rays: at most one per `WORKGROUP_SIZE` rays, at
/// most [`PERSISTENT_GROUPS`] on a GPU; on a CPU device ([`PERSISTENT_GROUPS_CPU`], or as many as
/// keep an invocation at [`PERSISTENT_RAYS_CPU`] rays or fewer); never more than `max_x`.
pub(super) fn persistent_groups(n: u32, cpu: bool, max_x: u32) -> u32 {
    let cap = if cpu {
        PERSISTENT_GROUPS_CPU.max(n.div_ceil(WORKGROUP_SIZE * PERSISTENT_RAYS_CPU))
    } else {
        PERSISTENT_GROUPS
    };
    n.div_ceil(WORKGROUP_SIZE).clamp(1, cap.min(max_x.max(1)))
}

pub fn workgroups(gpu: &Gpu, n: u32) -> [u32; 3] {
    let groups = n.div_ceil(WORKGROUP_SIZE).max(1);
    let max_x = gpu.info().max_compute_work_group_count[0].max(1);
    if groups <= max_x {
        [groups, 1, 1]
    } else {
        [max_x, groups.div_ceil(max_x), 1]
    }
}

impl Tracer {
    /// Build the pipelines of `variants` (and a timestamp pool of `timestamps` queries), watertight
    /// variants with the double-precision fallback where the device has `shaderFloat64`.
    pub fn new(gpu: &Gpu, variants: &[Variant], timestamps: u32) -> Result<Self> {
        Self::with_fp64(gpu, variants, timestamps, gpu.info().shader_float64)
    }

    /// As [`Tracer::new`], with the fallback chosen by the caller (`fp64` on a device without
    /// `shaderFloat64` is refused): what a timing run uses, so the kernel does not depend on the
    /// device.
    pub fn with_fp64(gpu: &Gpu, variants: &[Variant], timestamps: u32, fp64: bool) -> Result<Self> {
        for v in variants {
            if v.test == TriangleTest::WatertightFp64 {
                if !gpu.info().shader_float64 {
                    return Err(Error::Invalid(format!(
                        "the watertight-fp64 trace kernel needs shaderFloat64, which {} lacks",
                        gpu.info().name
                    )));
                }
                if v.traversal != Loop::IfIf {
                    return Err(Error::Invalid(format!(
                        "the {:?} loop has no watertight-fp64 build",
                        v.traversal
                    )));
                }
            }
        }
        for v in variants {
            if v.quantized
                && (v.test != TriangleTest::Watertight
                    || v.pad_ulps.is_some()
                    || v.traversal == Loop::Speculative)
            {
                return Err(Error::Invalid(format!(
                    "the quantized kernels have the f32 watertight test in the if-if, while-while and persistent loops only, not {v:?}"
                )));
            }
        }
        let kernels = trace_kernels(gpu, "trace", variants, fp64, |v| v.kernel_name(fp64))?;
        Ok(Self {
            device: gpu.device.clone(),
            kernels,
            split: OnceLock::new(),
            timestamps: gpu.timestamps(timestamps.max(2))?,
            fp64,
        })
    }

    /// The `_split` pipelines of every prepared variant (made on first use).
    fn split_kernels(&self) -> Result<&[(Variant, Kernel)]> {
        split_kernels(&self.split, || {
            let fp64 = self.fp64;
            // The node chunks' shift is per element size: 64-byte nodes or 32-byte quantized slots.
            let mut made = Vec::new();
            for quantized in [false, true] {
                let variants: Vec<Variant> = self
                    .kernels
                    .iter()
                    .map(|(v, _)| *v)
                    .filter(|v| v.quantized == quantized)
                    .collect();
                if variants.is_empty() {
                    continue;
                }
                let bytes = if quantized {
                    std::mem::size_of::<crate::qbvh::GpuQSlot>()
                } else {
                    std::mem::size_of::<GpuNode>()
                };
                let spec = split_spec(&self.device, bytes as u64)?;
                made.extend(trace_kernels_on(
                    &self.device,
                    "trace",
                    &variants,
                    fp64,
                    |v| v.kernel_name(fp64),
                    Some(spec),
                )?);
            }
            Ok(made)
        })
    }

    /// The `// @variant` name `variant` runs as in this tracer.
    pub fn kernel_name(&self, variant: Variant) -> String {
        variant.kernel_name(self.fp64)
    }

    /// The kernel of `variant` and its descriptor set in `bindings`.
    pub(super) fn bound<'a>(
        &'a self,
        bindings: &'a TraceBindings,
        variant: Variant,
    ) -> Result<(&'a Kernel, &'a Bindings)> {
        let kernels = if bindings.split {
            self.split_kernels()?
        } else {
            &self.kernels
        };
        if variant.quantized && !bindings.sets.iter().any(|(v, _)| *v == variant) {
            return Err(Error::Invalid(format!(
                "kernel {} reads quantized nodes, which the tree was uploaded without (DeviceTree::upload_quantized)",
                self.kernel_name(variant)
            )));
        }
        find_bound(kernels, &bindings.sets, variant)
    }

    /// Bind `tree` and `batch` to every prepared variant (the `_split` variants when the tree's
    /// arrays are split into chunks).
    pub fn bind(&self, tree: &DeviceTree, batch: &RayBatch) -> Result<TraceBindings> {
        let split = tree.nodes.is_split() || tree.triangles.is_split();
        let kernels = if split {
            self.split_kernels()?
        } else {
            &self.kernels
        };
        // The quantized variants only where the tree has its quantized nodes.
        let sets = kernels
            .iter()
            .filter_map(|(v, k)| {
                let nodes = if v.quantized {
                    tree.qnodes.as_ref()?
                } else {
                    &tree.nodes
                };
                Some(
                    batch
                        .bind(k, nodes, &tree.triangles, split)
                        .map(|b| (*v, b)),
                )
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(TraceBindings { sets, split })
    }

    /// Trace the batch's rays once with `variant`; returns the GPU time of the dispatch (ns) and the
    /// status words. Results stay on the device (read them with [`RayBatch::hits`]).
    pub fn trace(
        &self,
        gpu: &Gpu,
        bindings: &TraceBindings,
        batch: &RayBatch,
        variant: Variant,
    ) -> Result<(f64, TraceStatus)> {
        let times = self.trace_repeated(gpu, bindings, batch, variant, 1)?;
        Ok((times.0[0], times.1))
    }

    /// Trace the batch `repeats` times in one submission, a timestamp pair around each dispatch.
    /// Returns each dispatch's GPU time in ns, and the status of the last one.
    pub fn trace_repeated(
        &self,
        gpu: &Gpu,
        bindings: &TraceBindings,
        batch: &RayBatch,
        variant: Variant,
        repeats: u32,
    ) -> Result<(Vec<f64>, TraceStatus)> {
        let (kernel, set) = self.bound(bindings, variant)?;
        let (push, groups) = trace_dispatch(gpu, variant, batch.count);
        let what = format!("trace {variant:?}");
        let d = Repeated {
            kernel,
            set,
            push,
            groups,
        };
        d.record(gpu, &self.timestamps, batch, repeats, &what)
    }
}

/// One kernel dispatch over a batch, recorded `repeats` times back to back by [`Repeated::record`].
pub(super) struct Repeated<'a> {
    pub(super) kernel: &'a Kernel,
    pub(super) set: &'a Bindings,
    pub(super) push: [u8; 4],
    pub(super) groups: [u32; 3],
}

impl Repeated<'_> {
    /// The dispatch `repeats` times in one submission, a timestamp pair of `timestamps` around each
    /// and the status words reset before each; every dispatch's GPU ns and the last one's status.
    pub(super) fn record(
        &self,
        gpu: &Gpu,
        timestamps: &Timestamps,
        batch: &RayBatch,
        repeats: u32,
        what: &str,
    ) -> Result<(Vec<f64>, TraceStatus)> {
        if batch.count == 0 {
            return Err(Error::Invalid("tracing an empty ray batch".into()));
        }
        if repeats == 0 || 2 * repeats > timestamps.count {
            return Err(Error::Invalid(format!(
                "{repeats} repeats need {} timestamps, pool has {}",
                2 * repeats,
                timestamps.count
            )));
        }
        gpu.run(what, |r| {
            r.reset_timestamps(timestamps);
            for k in 0..repeats {
                // Disjoint ranges (no write-after-write hazard): status[1] starts high for atomicMin.
                r.fill_range(&batch.status, 0, 4, 0);
                r.fill_range(&batch.status, 4, 4, u32::MAX);
                r.fill_range(&batch.status, 8, 8, 0);
                r.barrier();
                r.timestamp(timestamps, 2 * k);
                r.dispatch(self.kernel, self.set, &self.push, self.groups);
                r.timestamp(timestamps, 2 * k + 1);
                r.barrier();
            }
            r.copy(&batch.status, &batch.status_host, (STATUS_WORDS * 4) as u64);
            Ok(())
        })?;
        let times = timestamps.intervals_ns((0..repeats).map(|k| 2 * k))?;
        Ok((times, batch.status()?))
    }
}

impl Tracer {
    /// Trace `batch` through every tree of `sets` in one command buffer, in the order `order`
    /// (`order[position]` = index into `sets`), each tree's `k` back-to-back dispatches between one
    /// timestamp pair: the paired design of `siroh bench`. Returns the GPU ns of each tree's interval
    /// (indexed like `sets`, covering all `k` dispatches) and the status words summed over every
    /// dispatch of the submission.
    pub fn trace_paired(
        &self,
        gpu: &Gpu,
        sets: &[&TraceBindings],
        order: &[usize],
        batch: &RayBatch,
        variant: Variant,
        k: u32,
    ) -> Result<(Vec<f64>, TraceStatus)> {
        let entries: Vec<(&TraceBindings, Variant)> = sets.iter().map(|&s| (s, variant)).collect();
        self.trace_paired_variants(gpu, &entries, order, batch, k)
    }

    /// As [`Tracer::trace_paired`], each entry a (bindings, kernel variant) pair: variants of one
    /// kernel compared on the same rays and tree (e.g. the triangle tests of `siroh accuracy`).
    pub fn trace_paired_variants(
        &self,
        gpu: &Gpu,
        entries: &[(&TraceBindings, Variant)],
        order: &[usize],
        batch: &RayBatch,
        k: u32,
    ) -> Result<(Vec<f64>, TraceStatus)> {
        let dispatches: Vec<super::wide::Dispatch> = entries
            .iter()
            .map(|&(b, v)| super::wide::Dispatch::Binary(self, b, v))
            .collect();
        super::wide::trace_paired_mixed(gpu, &self.timestamps, &dispatches, order, batch, k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The persistent grid: on a CPU device no invocation traces more than
    /// `PERSISTENT_RAYS_CPU` rays (a 1920×1080 frame was cut short at 506 each), the grid of the
    /// published lavapipe figures (256×256 frames: 64 groups) is unchanged, a GPU's grid stays
    /// fixed, and the per-dimension limit holds.
    #[test]
    fn persistent_grid_bounds_the_rays_per_invocation_on_a_cpu() {
        let per_invocation = |n: u32, g: u32| n.div_ceil(g * crate::constants::WORKGROUP_SIZE);
        for n in [1u32, 63, 64, 65_536, 262_144, 1920 * 1080, 16 << 20] {
            let g = persistent_groups(n, true, 65_535);
            assert!(
                per_invocation(n, g) <= PERSISTENT_RAYS_CPU,
                "{n} rays: {g} groups"
            );
            assert!(
                g <= n.div_ceil(crate::constants::WORKGROUP_SIZE).max(1),
                "{n}"
            );
        }
        assert_eq!(persistent_groups(256 * 256, true, 65_535), 64);
        assert_eq!(persistent_groups(512 * 512, true, 65_535), 256);
        assert_eq!(persistent_groups(1920 * 1080, true, 65_535), 2025);
        assert_eq!(
            persistent_groups(1920 * 1080, false, 65_535),
            PERSISTENT_GROUPS
        );
        assert_eq!(persistent_groups(100, false, 65_535), 2);
        assert_eq!(persistent_groups(u32::MAX, true, 65_535), 65_535);
        assert_eq!(persistent_groups(0, true, 65_535), 1);
    }

    #[test]
    fn kernel_choices_parse_and_name_their_variants() {
        for k in KernelChoice::ALL {
            assert_eq!(k.name().parse::<KernelChoice>(), Ok(k));
            assert_eq!(
                serde_json::to_string(&k).unwrap(),
                format!("\"{}\"", k.name())
            );
        }
        assert_eq!(KernelChoice::default(), KernelChoice::Watertight);
        let name = |k: KernelChoice, q| k.variant(q, false).kernel_name(k.fp64());
        assert_eq!(name(KernelChoice::Watertight, Query::Closest), "base");
        assert_eq!(name(KernelChoice::WatertightFp64, Query::Any), "any_fp64");
        assert_eq!(name(KernelChoice::MollerTrumbore, Query::Closest), "mt");
        assert!("fast"
            .parse::<KernelChoice>()
            .unwrap_err()
            .contains("watertight-fp64"));
    }

    #[test]
    fn every_variant_is_embedded() {
        for query in [Query::Closest, Query::Any] {
            for test in [
                TriangleTest::Watertight,
                TriangleTest::WatertightFp64,
                TriangleTest::MollerTrumbore,
            ] {
                for counters in [false, true] {
                    for fp64 in [false, true] {
                        let name = Variant {
                            query,
                            counters,
                            test,
                            pad_ulps: None,
                            traversal: Loop::IfIf,
                            quantized: false,
                        }
                        .kernel_name(fp64);
                        assert!(
                            crate::shaders::spirv("trace", &name).is_some(),
                            "trace/{name} missing"
                        );
                    }
                }
            }
        }
        assert_eq!(Variant::closest(false).kernel_name(false), "base");
        assert_eq!(Variant::any(true).kernel_name(true), "any_fp64_counters");
        for traversal in [Loop::WhileWhile, Loop::Speculative, Loop::Persistent] {
            for query in [Query::Closest, Query::Any] {
                for counters in [false, true] {
                    let v = Variant {
                        query,
                        counters,
                        traversal,
                        ..Variant::closest(false)
                    };
                    for fp64 in [false, true] {
                        let name = v.kernel_name(fp64);
                        assert!(
                            crate::shaders::spirv("trace", &name).is_some(),
                            "trace/{name} missing"
                        );
                    }
                }
            }
        }
        for k in [
            KernelChoice::Quantized,
            KernelChoice::QuantizedWhileWhile,
            KernelChoice::QuantizedPersistent,
        ] {
            for query in [Query::Closest, Query::Any] {
                for counters in [false, true] {
                    let v = k.variant(query, counters);
                    assert!(v.quantized);
                    for fp64 in [false, true] {
                        let name = v.kernel_name(fp64);
                        assert!(name.split('_').any(|p| p == "q"), "{name}");
                        assert!(
                            crate::shaders::spirv("trace", &name).is_some(),
                            "trace/{name} missing"
                        );
                        assert!(
                            crate::shaders::spirv("trace", &split_variant_name(&name)).is_some(),
                            "trace/{name} split missing"
                        );
                    }
                }
            }
        }
        assert_eq!(
            KernelChoice::QuantizedPersistent
                .variant(Query::Any, true)
                .kernel_name(false),
            "any_q_pers_counters"
        );
        for u in 0..3 {
            let v = Variant {
                pad_ulps: Some(u),
                ..Variant::closest(false)
            };
            for fp64 in [false, true] {
                assert!(
                    crate::shaders::spirv("trace", &v.kernel_name(fp64)).is_some(),
                    "pad{u} fp64 {fp64}"
                );
            }
        }
    }
}
