//! Host side of the wide-tree kernels (issue 18): `glsl/trace_wide.comp` (uncompressed 4- and
//! 8-wide nodes) and `glsl/trace_cwbvh.comp` (compressed 8-wide nodes, [`crate::cwbvh`]): a wide
//! tree uploaded once, traced over a [`RayBatch`] with the binary kernel's buffers (rays, hits,
//! counters, status), closest or any hit, with or without counters.

use std::sync::{Arc, OnceLock};

use super::memory::Chunked;
use super::trace::{
    find_bound, split_kernels, split_spec, trace_dispatch, trace_kernels, trace_kernels_on,
    upload_tree_arrays, workgroups, Query, RayBatch, Repeated, TraceBindings, TraceStatus, Tracer,
    Variant, STATUS_WORDS,
};
use super::{Bindings, Device, Error, Gpu, Kernel, Result, Timestamps};
use crate::cwbvh::CwBvh;
use crate::layout::{GpuCwNode, GpuWideSlot};
use crate::trace::wide::FlatWide;

/// A wide tree on the device.
pub struct DeviceWideTree {
    /// Nodes: `width` [`crate::layout::GpuWideSlot`]s each, or [`crate::layout::GpuCwNode`]s
    /// (split into chunks, of slots or of compressed nodes, where larger than a descriptor spans).
    pub nodes: Chunked,
    /// Triangles in leaf order (split with the nodes).
    pub triangles: Chunked,
    /// Children per node.
    pub width: u32,
    /// Compressed 8-wide nodes (`glsl/trace_cwbvh.comp`).
    pub compressed: bool,
}

impl DeviceWideTree {
    /// Upload `tree` (once per tree).
    pub fn upload(gpu: &Gpu, name: &str, tree: &FlatWide) -> Result<Self> {
        if !matches!(tree.width, 4 | 8) {
            return Err(Error::Invalid(format!(
                "wide tree {name:?}: the kernel traces widths 4 and 8, not {}",
                tree.width
            )));
        }
        let (nodes, triangles) = upload_tree_arrays(
            gpu,
            name,
            "wide nodes",
            &tree.gpu_slots(),
            &tree.triangles,
            false,
        )?;
        Ok(Self {
            nodes,
            triangles,
            width: tree.width,
            compressed: false,
        })
    }

    /// Upload a compressed 8-wide tree (once per tree).
    pub fn upload_compressed(gpu: &Gpu, name: &str, tree: &CwBvh) -> Result<Self> {
        let (nodes, triangles) =
            upload_tree_arrays(gpu, name, "cw nodes", &tree.nodes, &tree.triangles, false)?;
        Ok(Self {
            nodes,
            triangles,
            width: 8,
            compressed: true,
        })
    }
}

impl DeviceWideTree {
    /// Whether the tree's arrays are split into chunks (traced by the `_split` kernels).
    pub fn is_split(&self) -> bool {
        self.nodes.is_split() || self.triangles.is_split()
    }

    /// Its device buffers: "nodes … , triangles …" (with chunks where split).
    pub fn describe(&self) -> String {
        super::memory::describe_tree(&self.nodes, &self.triangles)
    }
}

/// One compiled variant of the wide kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct WideVariant {
    /// 4 or 8.
    pub width: u32,
    /// Closest or any hit.
    pub query: Query,
    /// Record wide nodes visited / triangles tested per ray.
    pub counters: bool,
    /// The compressed 8-wide kernel (`glsl/trace_cwbvh.comp`; width 8).
    pub compressed: bool,
}

impl WideVariant {
    /// The `// @variant` name in `glsl/trace_wide.comp` (`glsl/trace_cwbvh.comp` when compressed).
    pub fn kernel_name(&self, fp64: bool) -> String {
        let mut s = if self.compressed {
            "cw8".to_string()
        } else {
            format!("w{}", self.width)
        };
        if self.query == Query::Any {
            s += "_any";
        }
        if fp64 {
            s += "_fp64";
        }
        if self.counters {
            s += "_counters";
        }
        s
    }
}

/// The wide kernels, created once; bindings per (tree, batch) pair.
pub struct WideTracer {
    device: Arc<Device>,
    kernels: Vec<(WideVariant, Kernel)>,
    /// The `_split` variants of `kernels`, made when the first split tree is bound.
    split: OnceLock<Vec<(WideVariant, Kernel)>>,
    timestamps: Timestamps,
    fp64: bool,
}

/// Descriptor sets binding one wide tree and one batch to every prepared variant of its width.
pub struct WideBindings {
    sets: Vec<(WideVariant, Bindings)>,
    /// The sets bind the `_split` kernels.
    split: bool,
}

impl WideTracer {
    /// The pipelines of `variants` (the watertight test's double-precision fallback where the
    /// device has `shaderFloat64`, as [`super::trace::Tracer::new`]), and `timestamps` queries.
    pub fn new(gpu: &Gpu, variants: &[WideVariant], timestamps: u32) -> Result<Self> {
        Self::with_fp64(gpu, variants, timestamps, gpu.info().shader_float64)
    }

    /// As [`WideTracer::new`], the fallback chosen by the caller (refused on a device without
    /// `shaderFloat64`): a timing run pairs these with the binary f32 kernel.
    pub fn with_fp64(
        gpu: &Gpu,
        variants: &[WideVariant],
        timestamps: u32,
        fp64: bool,
    ) -> Result<Self> {
        if let Some(v) = variants.iter().find(|v| {
            if v.compressed {
                v.width != 8
            } else {
                !matches!(v.width, 4 | 8)
            }
        }) {
            return Err(Error::Invalid(format!("no wide kernel for {v:?}")));
        }
        let (cw, plain): (Vec<WideVariant>, Vec<WideVariant>) =
            variants.iter().partition(|v| v.compressed);
        let mut kernels = trace_kernels(gpu, "trace_wide", &plain, fp64, |v| v.kernel_name(fp64))?;
        kernels.extend(trace_kernels(gpu, "trace_cwbvh", &cw, fp64, |v| {
            v.kernel_name(fp64)
        })?);
        Ok(Self {
            device: gpu.device.clone(),
            kernels,
            split: OnceLock::new(),
            timestamps: gpu.timestamps(timestamps.max(2))?,
            fp64,
        })
    }

    /// The `_split` pipelines of every prepared variant (made on first use), specialized with the
    /// chunk shifts of their node layout (32-byte slots, 80-byte compressed nodes).
    fn split_kernels(&self) -> Result<&[(WideVariant, Kernel)]> {
        split_kernels(&self.split, || {
            let fp64 = self.fp64;
            let mut out = Vec::new();
            for (compressed, file, bytes) in [
                (false, "trace_wide", std::mem::size_of::<GpuWideSlot>()),
                (true, "trace_cwbvh", std::mem::size_of::<GpuCwNode>()),
            ] {
                let variants: Vec<WideVariant> = self
                    .kernels
                    .iter()
                    .map(|(v, _)| *v)
                    .filter(|v| v.compressed == compressed)
                    .collect();
                if variants.is_empty() {
                    continue;
                }
                let spec = split_spec(&self.device, bytes as u64)?;
                out.extend(trace_kernels_on(
                    &self.device,
                    file,
                    &variants,
                    fp64,
                    |v| v.kernel_name(fp64),
                    Some(spec),
                )?);
            }
            Ok(out)
        })
    }

    /// The `// @variant` name `variant` runs as in this tracer.
    pub fn kernel_name(&self, variant: WideVariant) -> String {
        variant.kernel_name(self.fp64)
    }

    /// Bind `tree` and `batch` to every prepared variant of the tree's width and layout.
    /// (The `_split` variants when the tree's arrays are split into chunks.)
    pub fn bind(&self, tree: &DeviceWideTree, batch: &RayBatch) -> Result<WideBindings> {
        let split = tree.nodes.is_split() || tree.triangles.is_split();
        let kernels = if split {
            self.split_kernels()?
        } else {
            &self.kernels
        };
        let sets = kernels
            .iter()
            .filter(|(v, _)| v.width == tree.width && v.compressed == tree.compressed)
            .map(|(v, k)| Ok((*v, batch.bind(k, &tree.nodes, &tree.triangles, split)?)))
            .collect::<Result<Vec<_>>>()?;
        Ok(WideBindings { sets, split })
    }

    /// Trace the batch `repeats` times in one submission, a timestamp pair around each dispatch;
    /// each dispatch's GPU ns and the status of the last. Results stay on the device.
    pub fn trace_repeated(
        &self,
        gpu: &Gpu,
        bindings: &WideBindings,
        batch: &RayBatch,
        variant: WideVariant,
        repeats: u32,
    ) -> Result<(Vec<f64>, TraceStatus)> {
        let (kernel, set) = self.bound(bindings, variant)?;
        let d = Repeated {
            kernel,
            set,
            push: batch.count.to_ne_bytes(),
            groups: workgroups(gpu, batch.count),
        };
        d.record(
            gpu,
            &self.timestamps,
            batch,
            repeats,
            &format!("trace wide {variant:?}"),
        )
    }

    /// The kernel of `variant` and its descriptor set in `bindings`.
    fn bound<'a>(
        &'a self,
        bindings: &'a WideBindings,
        variant: WideVariant,
    ) -> Result<(&'a Kernel, &'a Bindings)> {
        let kernels = if bindings.split {
            self.split_kernels()?
        } else {
            &self.kernels
        };
        find_bound(kernels, &bindings.sets, variant)
    }

    /// [`WideTracer::trace_repeated`] once.
    pub fn trace(
        &self,
        gpu: &Gpu,
        bindings: &WideBindings,
        batch: &RayBatch,
        variant: WideVariant,
    ) -> Result<(f64, TraceStatus)> {
        let (t, s) = self.trace_repeated(gpu, bindings, batch, variant, 1)?;
        Ok((t[0], s))
    }
}

/// One dispatch of a paired submission: a binary tree through a binary kernel, or a wide tree
/// through a wide kernel, over the same ray batch.
pub enum Dispatch<'a> {
    /// The binary kernel `Variant` over a tree bound in `TraceBindings`.
    Binary(&'a Tracer, &'a TraceBindings, Variant),
    /// The wide kernel `WideVariant` over a tree bound in `WideBindings`.
    Wide(&'a WideTracer, &'a WideBindings, WideVariant),
}

/// Every entry of `entries` over `batch` in one command buffer, in the order `order`
/// (`order[position]` = index into `entries`), each entry's `k` back-to-back dispatches between one
/// timestamp pair of `timestamps` (at least 2 per entry): the bench's paired design, across binary
/// and wide trees. Returns each entry's GPU ns (indexed like `entries`, covering its `k`
/// dispatches) and the status words summed over every dispatch of the submission.
pub fn trace_paired_mixed(
    gpu: &Gpu,
    timestamps: &Timestamps,
    entries: &[Dispatch],
    order: &[usize],
    batch: &RayBatch,
    k: u32,
) -> Result<(Vec<f64>, TraceStatus)> {
    let m = entries.len();
    if batch.count == 0 {
        return Err(Error::Invalid("tracing an empty ray batch".into()));
    }
    let mut sorted = order.to_vec();
    sorted.sort_unstable();
    if m == 0 || sorted != (0..m).collect::<Vec<_>>() {
        return Err(Error::Invalid(format!(
            "dispatch order {order:?} is not a permutation of {m} entries"
        )));
    }
    if k == 0 || 2 * m as u32 > timestamps.count {
        return Err(Error::Invalid(format!(
            "{m} entries × k = {k} need k ≥ 1 and {} timestamps, pool has {}",
            2 * m,
            timestamps.count
        )));
    }
    let bound = entries
        .iter()
        .map(|e| match e {
            Dispatch::Binary(t, b, v) => {
                let (k, s) = t.bound(b, *v)?;
                let (push, groups) = trace_dispatch(gpu, *v, batch.count);
                Ok((k, s, push, groups))
            }
            Dispatch::Wide(t, b, v) => {
                let (k, s) = t.bound(b, *v)?;
                Ok((
                    k,
                    s,
                    batch.count.to_ne_bytes(),
                    workgroups(gpu, batch.count),
                ))
            }
        })
        .collect::<Result<Vec<_>>>()?;
    gpu.run("paired trace", |r| {
        r.reset_timestamps(timestamps);
        // Disjoint ranges (no write-after-write hazard): status[1] starts high for atomicMin.
        r.fill_range(&batch.status, 0, 4, 0);
        r.fill_range(&batch.status, 4, 4, u32::MAX);
        r.fill_range(&batch.status, 8, 8, 0);
        r.barrier();
        for (pos, &t) in order.iter().enumerate() {
            let (kernel, set, push, groups) = &bound[t];
            r.timestamp(timestamps, 2 * pos as u32);
            for i in 0..k {
                if i > 0 {
                    // Every dispatch writes the batch's hits and status: ordered, not overlapped.
                    r.barrier();
                }
                r.dispatch(kernel, set, push, *groups);
            }
            r.timestamp(timestamps, 2 * pos as u32 + 1);
            r.barrier();
        }
        r.copy(&batch.status, &batch.status_host, (STATUS_WORDS * 4) as u64);
        Ok(())
    })?;
    let by_position = timestamps.intervals_ns((0..m as u32).map(|p| 2 * p))?;
    let mut ns = vec![0.0; m];
    for (pos, &t) in order.iter().enumerate() {
        ns[t] = by_position[pos];
    }
    Ok((ns, batch.status()?))
}
