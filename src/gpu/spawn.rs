//! Rays generated on the GPU (`glsl/spawn.comp`): secondary rays from the primary hit buffer —
//! shadow rays to the point light, cosine-weighted diffuse bounces and AO rays, compacted in pixel
//! order by the prefix-sum kernel so they come out in the order, and with the random numbers, of the
//! CPU generators in [`crate::rays`] — and the uniform interior and exterior sets.

use ash::vk;
use gpu_allocator::MemoryLocation;

use super::memory::{chunk_shift, ChunkPlan, Chunked};
use super::scan::Scan;
use super::trace::{workgroups, RayBatch};
use super::{Bindings, Buffer, Error, Gpu, Kernel, Result};
use crate::constants::MAX_CHUNKS;
use crate::geom::Triangle;
use crate::layout::GpuTriangle;
use crate::rays::RayKind;

/// Push constants of `glsl/spawn.comp`.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct SpawnPush {
    light: [f32; 4],
    box_min: [f32; 4],
    box_max: [f32; 4],
    mode: u32,
    kind: u32,
    n: u32,
    k: u32,
    seed: u32,
    max_dist: f32,
    shadow_fraction: f32,
    pad: u32,
}

/// What to spawn.
#[derive(Clone, Copy, Debug)]
pub struct SpawnSpec {
    /// Shadow, diffuse or AO.
    pub kind: RayKind,
    /// Point light (shadow rays).
    pub light: glam::Vec3,
    /// Seed of the distribution (diffuse, AO).
    pub seed: u32,
    /// AO rays per hit.
    pub ao_rays: u32,
    /// AO ray length.
    pub ao_distance: f32,
    /// Scene box (interior and exterior rays).
    pub bounds: crate::geom::Aabb,
    /// Interior/exterior rays to make (their count does not depend on hits).
    pub count: u32,
}

/// The spawn kernel, the scene's triangles in scene order (positions only: what it reads), and the
/// prefix sum that compacts the output, for primary batches of up to `pixels` rays.
pub struct SecondaryRaygen {
    kernel: Kernel,
    scan: Scan,
    /// Split into chunks (and read by the `split` variant) where larger than a descriptor spans.
    scene_triangles: Chunked,
    total: Buffer,
    pixels: u32,
}

/// A [`SecondaryRaygen`] bound to one primary batch and one output batch.
pub struct SpawnBindings(Bindings);

impl SecondaryRaygen {
    /// Upload `triangles` (scene order) and prepare for up to `pixels` primary rays.
    pub fn new(gpu: &Gpu, triangles: &[Triangle], pixels: u32) -> Result<Self> {
        let tris: Vec<GpuTriangle> = triangles
            .iter()
            .enumerate()
            .map(|(i, t)| GpuTriangle::new(t, i as u32))
            .collect();
        if tris.is_empty() {
            return Err(Error::Invalid(
                "spawning secondary rays needs a scene with triangles".into(),
            ));
        }
        let name = "scene triangles (scene order)";
        let limit = gpu.device.chunk_bytes;
        let elem = std::mem::size_of::<GpuTriangle>() as u64;
        let split = tris.len() as u64 * elem > limit;
        let plan = ChunkPlan::new(
            name,
            tris.len() as u64,
            elem,
            (limit, gpu.device.chunk_limit_name()),
            split,
        )?;
        let push = std::mem::size_of::<SpawnPush>() as u32;
        let kernel = if split {
            // Chunks 1.. of the scene triangles at bindings 6.. (glsl/spawn.comp, siroh_split.glsl);
            // specialization constant 1 is their chunk shift (0, the nodes', is unused).
            let spec = [31, chunk_shift(elem, limit)?];
            Kernel::with_spec(&gpu.device, "spawn", "split", 5 + MAX_CHUNKS, push, &spec)?
        } else {
            gpu.kernel("spawn", "base", 6, push)?
        };
        Ok(Self {
            kernel,
            scan: Scan::new(gpu, pixels)?,
            scene_triangles: Chunked::upload(gpu, name, &tris, plan)?,
            total: gpu.buffer(
                "spawn total",
                16,
                vk::BufferUsageFlags::STORAGE_BUFFER,
                MemoryLocation::GpuToCpu,
            )?,
            pixels,
        })
    }

    /// The scene triangles on the device (split into chunks where larger than a descriptor spans).
    pub fn scene_triangles(&self) -> &Chunked {
        &self.scene_triangles
    }

    /// Bind the primary batch (its rays and closest hits) and the output batch.
    pub fn bind(&self, primary: &RayBatch, out: &RayBatch) -> Result<SpawnBindings> {
        let counts = &self.scan.level_buffers()[0];
        let tris = &self.scene_triangles;
        let mut buffers = vec![
            &primary.rays,
            &primary.hits,
            tris.binding(0),
            counts,
            &out.rays,
            &self.total,
        ];
        if tris.is_split() {
            buffers.extend((1..MAX_CHUNKS as usize).map(|k| tris.binding(k)));
        }
        Ok(SpawnBindings(self.kernel.bind(&buffers)?))
    }

    /// Spawn `spec.kind` rays from the last closest-hit trace of `primary` into `out`; returns the
    /// number of rays (also `out.count`).
    pub fn generate(
        &self,
        gpu: &Gpu,
        set: &SpawnBindings,
        primary: &RayBatch,
        out: &mut RayBatch,
        spec: &SpawnSpec,
    ) -> Result<u32> {
        let (kind, k) = match spec.kind {
            RayKind::Shadow => (0, 1),
            RayKind::Diffuse => (1, 1),
            RayKind::Ao => (2, spec.ao_rays.max(1)),
            RayKind::Interior => (3, 1),
            RayKind::Exterior => (4, 1),
            RayKind::Primary => {
                return Err(Error::Invalid(
                    "primary rays come from PrimaryRaygen".into(),
                ))
            }
            RayKind::File => {
                return Err(Error::Invalid("file rays are uploaded, not spawned".into()))
            }
        };
        let n = if kind >= 3 { spec.count } else { primary.count };
        if n == 0 || (kind < 3 && n > self.pixels) {
            return Err(Error::Invalid(format!(
                "{n} primary rays for a spawner of {}",
                self.pixels
            )));
        }
        if n as u64 * k as u64 > out.capacity as u64 {
            return Err(Error::Invalid(format!(
                "up to {} secondary rays for a batch of {}",
                n as u64 * k as u64,
                out.capacity
            )));
        }
        let push = |mode: u32| SpawnPush {
            light: spec.light.extend(0.0).to_array(),
            box_min: spec.bounds.min.extend(0.0).to_array(),
            box_max: spec.bounds.max.extend(0.0).to_array(),
            mode,
            kind,
            n,
            k,
            seed: spec.seed,
            max_dist: spec.ao_distance,
            shadow_fraction: crate::rays::SHADOW_TMAX_FRACTION,
            pad: 0,
        };
        let groups = workgroups(gpu, n);
        gpu.run("spawn rays", |r| {
            if kind < 3 {
                r.dispatch(&self.kernel, &set.0, bytemuck::bytes_of(&push(0)), groups);
                r.barrier();
                self.scan.record(r);
            }
            r.dispatch(&self.kernel, &set.0, bytemuck::bytes_of(&push(1)), groups);
            r.barrier();
            Ok(())
        })?;
        let total = self.total.read::<u32>(1)?[0];
        out.count = total;
        Ok(total)
    }
}
