//! The rays of one frame for every distribution (SPEC §3): primary rays of the flight's camera, the
//! secondaries spawned from the primary hits, and the uniform interior/exterior sets, each from a
//! seed derived from the distribution and the frame so every tree sees identical rays.

use crate::geom::{Aabb, Ray};
use crate::layout::GpuHit;
use crate::rays::{self, HitBuffer, RayKind};
use crate::scene::Scene;

/// AO rays per primary hit (default of `--ao-rays`).
pub const DEFAULT_AO_RAYS: u32 = 4;

/// The base seed of every generated ray set unless `--seed` names another.
pub const DEFAULT_SEED: u32 = 0x5172_0000;

/// The seed of distribution `kind` in frame `frame` (distinct per pair, fixed across runs).
pub fn seed(kind: RayKind, frame: usize) -> u32 {
    seed_with(DEFAULT_SEED, kind, frame)
}

/// The seed of distribution `kind` in frame `frame` derived from the base seed `base`
/// ([`DEFAULT_SEED`] gives [`seed`]).
pub fn seed_with(base: u32, kind: RayKind, frame: usize) -> u32 {
    let k = RayKind::ALL.iter().position(|&x| x == kind).unwrap_or(0) as u32;
    rays::rng::pcg_hash(base ^ (k << 24) ^ frame as u32)
}

/// Image size and flight sampling of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameSpec {
    /// Frame index along the flight.
    pub frame: usize,
    /// Frames the flight is divided into.
    pub frames: usize,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
}

impl FrameSpec {
    /// Pixels per frame.
    pub fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

/// Primary rays of frame `spec` (row-major, y down).
pub fn primary(scene: &Scene, spec: &FrameSpec) -> Vec<Ray> {
    rays::primary(
        &scene.camera(spec.frame, spec.frames),
        spec.width,
        spec.height,
    )
}

/// Rays of one distribution for one frame, with the primary ray each secondary came from.
#[derive(Clone, Debug)]
pub struct FrameRays {
    /// The distribution.
    pub kind: RayKind,
    /// The rays.
    pub rays: Vec<Ray>,
    /// For secondary rays, the index of the primary ray (pixel) each came from; empty otherwise.
    pub source: Vec<u32>,
}

/// Rays of `kind` for frame `spec`. Secondary kinds need the primary rays and their closest hits
/// (`primary_hits`, from either the GPU or the CPU reference: the tree's answer, identical for every
/// tree up to ties). Interior and exterior sets hold one ray per pixel. [`RayKind::File`] gives no
/// rays: the caller reads them.
pub fn generate(
    kind: RayKind,
    scene: &Scene,
    bounds: &Aabb,
    spec: &FrameSpec,
    primary_rays: &[Ray],
    primary_hits: &[GpuHit],
    ao_rays: u32,
) -> FrameRays {
    generate_seeded(
        DEFAULT_SEED,
        kind,
        scene,
        bounds,
        spec,
        primary_rays,
        primary_hits,
        ao_rays,
    )
}

/// [`generate`] with the generated sets (interior, exterior, diffuse, AO) seeded from the base
/// seed `base` ([`seed_with`]), as `siroh bench --seed` seeds them.
#[allow(clippy::too_many_arguments)]
pub fn generate_seeded(
    base: u32,
    kind: RayKind,
    scene: &Scene,
    bounds: &Aabb,
    spec: &FrameSpec,
    primary_rays: &[Ray],
    primary_hits: &[GpuHit],
    ao_rays: u32,
) -> FrameRays {
    let seed = seed_with(base, kind, spec.frame);
    let spawn = || HitBuffer::from_hits(primary_rays, primary_hits, &scene.triangles);
    let (rays, source) = match kind {
        RayKind::Primary => (primary_rays.to_vec(), Vec::new()),
        RayKind::Interior => (rays::interior(bounds, spec.pixels(), seed), Vec::new()),
        RayKind::Exterior => (rays::exterior(bounds, spec.pixels(), seed), Vec::new()),
        RayKind::Shadow => {
            let h = spawn();
            (rays::shadow(&h.as_hits(), &scene.light), h.source)
        }
        RayKind::Diffuse => {
            let h = spawn();
            (rays::diffuse(&h.as_hits(), seed), h.source)
        }
        RayKind::Ao => {
            let h = spawn();
            let k = ao_rays.max(1);
            let r = rays::ao(&h.as_hits(), k, rays::default_ao_distance(bounds), seed);
            let source = h
                .source
                .iter()
                .flat_map(|&s| std::iter::repeat_n(s, k as usize))
                .collect();
            (r, source)
        }
        // File rays are read ([`rays::file::read_rays`]), not generated.
        RayKind::File => (Vec::new(), Vec::new()),
    };
    FrameRays { kind, rays, source }
}
