//! Ray distributions of SPEC §3, deterministic from a seed and identical for every tree compared.
//!
//! Every generator is a pure function of its inputs: ray `i` of a distribution depends only on the
//! seed, `i` and the inputs for `i`, through the counter-based [`rng`]. The sample dimensions used:
//!
//! | distribution | dims (per ray index)                                   |
//! |---|---|
//! | `interior`   | 0..3 origin (x, y, z in the box), 3..5 direction        |
//! | `exterior`   | 0..2 origin on the sphere, 2..5 target point in the box |
//! | `ao`         | 0..2 hemisphere sample (index = hit · k + j)            |
//! | `diffuse`    | 0..2 hemisphere sample (index = hit)                    |
//!
//! A distribution may also come from a file of rays made elsewhere ([`RayKind::File`], `--rays
//! file:PATH`; [`file`]).
//!
//! `primary` and `shadow` use no random numbers. All directions are unit length; `tmin` is 0 and
//! the ray interval `(tmin, tmax]` (a hit at t = 0 or −0 is not a hit); secondary rays start at
//! [`offset_ray_origin`], just off their surface; `tmax` is `+inf` except for shadow (just short of
//! the light) and AO (`max_dist`) rays.

pub mod file;
pub mod rng;

use std::fmt;
use std::str::FromStr;

use glam::Vec3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::constants::{GAMMA6_BITS, NO_HIT};
use crate::geom::{Aabb, Ray, Triangle};
use crate::layout::{GpuHit, GpuRay};
use crate::scene::{Camera, PointLight};
use rng::random_f32;

/// The ray distributions.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RayKind {
    /// One ray per pixel centre of the pinhole camera.
    Primary,
    /// From primary hits to the point light (any-hit).
    Shadow,
    /// `k` cosine-weighted rays per primary hit, any-hit, bounded by a maximum distance.
    Ao,
    /// One cosine-weighted bounce per primary hit (closest-hit).
    Diffuse,
    /// Origins uniform in the scene box, directions uniform on the sphere (SIROH's assumption).
    Interior,
    /// Origins on the box's bounding sphere, aimed into the box (SAH's assumption).
    Exterior,
    /// Rays read from a file ([`file`]), traced closest-hit, the same set in every frame. Not in
    /// [`RayKind::ALL`]: it is named `file:PATH` in a list ([`RaySelection::parse`]).
    File,
}

impl RayKind {
    /// Every generated kind, in the canonical order.
    pub const ALL: [RayKind; 6] = [
        RayKind::Primary,
        RayKind::Shadow,
        RayKind::Ao,
        RayKind::Diffuse,
        RayKind::Interior,
        RayKind::Exterior,
    ];

    /// Lower-case name as accepted by [`FromStr`].
    pub fn name(self) -> &'static str {
        match self {
            RayKind::Primary => "primary",
            RayKind::Shadow => "shadow",
            RayKind::Ao => "ao",
            RayKind::Diffuse => "diffuse",
            RayKind::Interior => "interior",
            RayKind::Exterior => "exterior",
            RayKind::File => "file",
        }
    }

    /// True for distributions traced any-hit (occlusion) rather than closest-hit.
    pub fn any_hit(self) -> bool {
        matches!(self, RayKind::Shadow | RayKind::Ao)
    }

    /// True for distributions generated from primary hits.
    pub fn secondary(self) -> bool {
        matches!(self, RayKind::Shadow | RayKind::Ao | RayKind::Diffuse)
    }

    /// Parse a comma-separated list of generated kinds such as `primary,shadow`.
    pub fn parse_list(list: &str) -> Result<Vec<RayKind>, UnknownRayKind> {
        list.split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(RayKind::from_str)
            .collect()
    }
}

impl fmt::Display for RayKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A ray distribution name that is not one of [`RayKind::ALL`].
#[derive(Debug, Error, PartialEq)]
#[error("unknown ray distribution `{0}`; valid: primary, shadow, ao, diffuse, interior, exterior (and file:PATH in validate, bench and rays)")]
pub struct UnknownRayKind(pub String);

/// A `--rays` list that may name a ray file: `primary,file:dump.npy`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RaySelection {
    /// The distributions in the order given, [`RayKind::File`] where the file was named.
    pub kinds: Vec<RayKind>,
    /// The ray file, when the list names one (`file:PATH`; PATH without commas).
    pub file: Option<std::path::PathBuf>,
}

/// A `--rays` list that cannot be used.
#[derive(Debug, Error, PartialEq)]
pub enum SelectionError {
    /// A name that is neither a distribution nor `file:PATH`.
    #[error(transparent)]
    Unknown(#[from] UnknownRayKind),
    /// `file:` with no path.
    #[error("--rays `file:` needs a path: file:PATH")]
    NoPath,
    /// More than one file, or a distribution twice.
    #[error("--rays names `{0}` twice (one ray file at most, each distribution once)")]
    Twice(String),
}

impl RaySelection {
    /// Parse a comma-separated list of distributions and at most one `file:PATH` (a PATH with
    /// commas in it is taken whole where it names an existing file).
    pub fn parse(list: &str) -> Result<RaySelection, SelectionError> {
        let mut sel = RaySelection::default();
        let parts: Vec<&str> = list.split(',').collect();
        let mut i = 0;
        while i < parts.len() {
            let entry = parts[i].trim();
            i += 1;
            if entry.is_empty() {
                continue;
            }
            let kind = match entry.strip_prefix("file:") {
                Some(first) => {
                    // A path may hold commas: the longest run of the following entries that,
                    // joined back, names an existing file is part of it.
                    let mut path = first.trim().to_string();
                    for k in (i..parts.len()).rev() {
                        let joined = format!("{first},{}", parts[i..=k].join(","));
                        if std::path::Path::new(joined.trim()).is_file() {
                            path = joined.trim().to_string();
                            i = k + 1;
                            break;
                        }
                    }
                    if path.is_empty() {
                        return Err(SelectionError::NoPath);
                    }
                    if sel.file.is_some() {
                        return Err(SelectionError::Twice("file:".into()));
                    }
                    sel.file = Some(path.into());
                    RayKind::File
                }
                None => entry.parse()?,
            };
            if kind != RayKind::File && sel.kinds.contains(&kind) {
                return Err(SelectionError::Twice(kind.name().into()));
            }
            sel.kinds.push(kind);
        }
        Ok(sel)
    }
}

impl FromStr for RayKind {
    type Err = UnknownRayKind;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        RayKind::ALL
            .into_iter()
            .find(|k| k.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| UnknownRayKind(s.to_string()))
    }
}

impl From<Ray> for GpuRay {
    fn from(r: Ray) -> Self {
        GpuRay {
            origin: r.origin.to_array(),
            tmin: r.tmin,
            dir: r.dir.to_array(),
            tmax: r.tmax,
        }
    }
}

impl From<GpuRay> for Ray {
    fn from(r: GpuRay) -> Self {
        Ray::new(Vec3::from(r.origin), Vec3::from(r.dir), r.tmin, r.tmax)
    }
}

/// Convert rays for upload.
pub fn to_gpu(rays: &[Ray]) -> Vec<GpuRay> {
    rays.iter().map(|&r| r.into()).collect()
}

/// Primary rays of `camera` for a `width × height` image: one per pixel centre, row-major, row 0 at
/// the top (y down). Pixel `(x, y)` is ray `y · width + x`.
pub fn primary(camera: &Camera, width: u32, height: u32) -> Vec<Ray> {
    let (forward, right, up) = camera.basis();
    let tan_half = (camera.vfov_deg.to_radians() * 0.5).tan();
    let aspect = width as f32 / height.max(1) as f32;
    let mut rays = Vec::with_capacity(width as usize * height as usize);
    for y in 0..height {
        for x in 0..width {
            let sx = ((x as f32 + 0.5) / width as f32 * 2.0 - 1.0) * tan_half * aspect;
            let sy = (1.0 - (y as f32 + 0.5) / height as f32 * 2.0) * tan_half;
            let dir = (forward + right * sx + up * sy).normalize();
            rays.push(Ray::new(camera.position, dir, 0.0, f32::INFINITY));
        }
    }
    rays
}

/// Unit direction uniform on the sphere from two uniform numbers (Archimedes: z uniform in [-1, 1]).
pub fn uniform_sphere(u1: f32, u2: f32) -> Vec3 {
    let z = 1.0 - 2.0 * u1;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let phi = std::f32::consts::TAU * u2;
    Vec3::new(r * phi.cos(), r * phi.sin(), z)
}

/// Orthonormal basis `(t, b)` completing unit `n` (Duff et al., "Building an Orthonormal Basis,
/// Revisited", JCGT 2017; branch-free apart from the sign).
pub fn orthonormal_basis(n: Vec3) -> (Vec3, Vec3) {
    let sign = 1.0f32.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (
        Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x),
        Vec3::new(b, sign + n.y * n.y * a, -n.y),
    )
}

/// Cosine-weighted direction about unit `n` (Malley's method: uniform disk, projected up).
pub fn cosine_hemisphere(n: Vec3, u1: f32, u2: f32) -> Vec3 {
    let r = u1.sqrt();
    let phi = std::f32::consts::TAU * u2;
    let (t, b) = orthonormal_basis(n);
    let z = (1.0 - u1).max(0.0).sqrt();
    (t * (r * phi.cos()) + b * (r * phi.sin()) + n * z).normalize()
}

/// Point uniform in `b` from three uniform numbers.
fn point_in_box(b: &Aabb, u: Vec3) -> Vec3 {
    b.min + (b.max - b.min) * u
}

/// `n` rays with origins uniform in `scene_box` and directions uniform on the sphere. An empty box
/// gives no rays.
pub fn interior(scene_box: &Aabb, n: usize, seed: u32) -> Vec<Ray> {
    if scene_box.is_empty() {
        return Vec::new();
    }
    (0..n as u32)
        .map(|i| {
            let u = Vec3::new(
                random_f32(seed, i, 0),
                random_f32(seed, i, 1),
                random_f32(seed, i, 2),
            );
            let origin = point_in_box(scene_box, u);
            let dir = uniform_sphere(random_f32(seed, i, 3), random_f32(seed, i, 4));
            Ray::new(origin, dir, 0.0, f32::INFINITY)
        })
        .collect()
}

/// Centre and radius of the sphere through the corners of `b` (its bounding sphere).
pub fn bounding_sphere(b: &Aabb) -> (Vec3, f32) {
    (b.center(), 0.5 * b.extent().length())
}

/// `n` rays with origins uniform on the bounding sphere of `scene_box`, each aimed at an independent
/// point uniform in the box. This is the chosen reading of "uniformly distributed outside the box":
/// every ray enters the box (a hit is possible), and from any origin the directions cover the box.
/// It is not the isotropic line measure the SAH derivation assumes exactly (which would weight
/// directions by the box's projected area); that difference is documented, not hidden. An empty box
/// gives no rays.
pub fn exterior(scene_box: &Aabb, n: usize, seed: u32) -> Vec<Ray> {
    if scene_box.is_empty() {
        return Vec::new();
    }
    let (centre, radius) = bounding_sphere(scene_box);
    (0..n as u32)
        .map(|i| {
            let origin =
                centre + uniform_sphere(random_f32(seed, i, 0), random_f32(seed, i, 1)) * radius;
            let u = Vec3::new(
                random_f32(seed, i, 2),
                random_f32(seed, i, 3),
                random_f32(seed, i, 4),
            );
            let target = point_in_box(scene_box, u);
            let dir = (target - origin)
                .try_normalize()
                .unwrap_or(-origin.normalize_or(Vec3::Z));
            Ray::new(origin, dir, 0.0, f32::INFINITY)
        })
        .collect()
}

/// Per-component bound on the f32 rounding error of the hit point `a + (b − a)·u + (c − a)·v`
/// (evaluated in that order, as [`HitBuffer::from_hits`] and `glsl/spawn.comp` do) on triangle
/// `[a, b, c]`: `γ(6)·(|a| + |b − a|·|u| + |c − a|·|v|)`.
///
/// Each term passes through at most four roundings (the difference, the product, two sums: `γ(4)`);
/// `γ(6)` leaves room for evaluating the bound itself and the offset in f32. The bound grows with the
/// *vertices'* magnitudes, not the hit point's: on a floor of 300-unit triangles just below `y = 0`
/// the point's error in y is set by the vertices' y, and in x and z by their x and z (up to ±750).
/// Errors in `u, v` themselves move the point within the plane and do not matter.
pub fn hit_point_error(tri: &[Vec3; 3], u: f32, v: f32) -> Vec3 {
    let [a, b, c] = *tri;
    (a.abs() + (b - a).abs() * u.abs() + (c - a).abs() * v.abs()) * f32::from_bits(GAMMA6_BITS)
}

/// The next f32 above `x` (towards +inf); `x` finite (`f32::next_up` needs Rust 1.86).
pub(crate) fn next_up(x: f32) -> f32 {
    if x == 0.0 {
        f32::from_bits(1)
    } else if x > 0.0 {
        f32::from_bits(x.to_bits() + 1)
    } else {
        f32::from_bits(x.to_bits() - 1)
    }
}

/// The next f32 below `x` (towards −inf); `x` finite.
pub(crate) fn next_down(x: f32) -> f32 {
    -next_up(-x)
}

/// The origin of a secondary ray leaving the surface point `p` (f32 error bound `err` per
/// component, [`hit_point_error`]) on the side of unit normal `n`: `p + d·n` with `d = |n|·err`,
/// the largest distance from the plane that the error box of `p` allows, then each component with
/// `n_i ≠ 0` moved one more float along `n_i` (pbrt-v4's `OffsetRayOrigin`). The exact origin then
/// lies strictly on `n`'s side of the triangle's plane, so the exact t of the source
/// triangle and of every coplanar triangle is ≤ 0. The f32 triangle test never reports such a hit:
/// the ray interval is `(tmin, tmax]` and a hit counts only when its t is certified beyond `tmin`
/// ([`crate::trace::RayPrep::intersect`]). Together: no self-intersection on any triangle whatever
/// its size or position, and no offset larger than the point's own error (Wächter & Binder's
/// 256-ULP offset of the point's coordinates, used before, fails on large triangles near a
/// coordinate plane, where the test's error is set by the vertices, not by the point).
pub fn offset_ray_origin(p: Vec3, err: Vec3, n: Vec3) -> Vec3 {
    let d = n.abs().dot(err);
    let mut o = p + n * d;
    for i in 0..3 {
        if n[i] > 0.0 {
            o[i] = next_up(o[i]);
        } else if n[i] < 0.0 {
            o[i] = next_down(o[i]);
        }
    }
    o
}

/// Surface points to spawn secondary rays from, as plain per-hit slices, so that the CPU reference
/// and a GPU readback feed the generators alike. All slices have one entry per hit.
#[derive(Clone, Copy, Debug)]
pub struct SurfaceHits<'a> {
    /// Hit points (world units).
    pub points: &'a [Vec3],
    /// Per-component f32 error bounds of the points ([`hit_point_error`]).
    pub errors: &'a [Vec3],
    /// Geometric normals (any length, either orientation).
    pub normals: &'a [Vec3],
    /// Directions of the rays that made the hits (the normal is turned to face against them).
    pub incoming: &'a [Vec3],
}

/// Owned storage for [`SurfaceHits`], built from primary rays and their closest hits.
#[derive(Clone, Debug, Default)]
pub struct HitBuffer {
    /// Hit points, from the barycentrics on the hit triangle (more exact than `o + t·d`).
    pub points: Vec<Vec3>,
    /// Per-component f32 error bounds of the points ([`hit_point_error`]).
    pub errors: Vec<Vec3>,
    /// Geometric normals of the hit triangles.
    pub normals: Vec<Vec3>,
    /// Directions of the rays that hit.
    pub incoming: Vec<Vec3>,
    /// For each entry, the index of the ray (pixel) it came from.
    pub source: Vec<u32>,
}

impl HitBuffer {
    /// Collect the hits of `rays` (`hits[i]` answers `rays[i]`; misses are skipped) on `triangles`
    /// (indexed by primitive id).
    pub fn from_hits(rays: &[Ray], hits: &[GpuHit], triangles: &[Triangle]) -> HitBuffer {
        let mut out = HitBuffer::default();
        for (i, (ray, hit)) in rays.iter().zip(hits).enumerate() {
            if hit.prim_id == NO_HIT || !hit.t.is_finite() {
                continue;
            }
            let Some(tri) = triangles.get(hit.prim_id as usize) else {
                continue;
            };
            let [a, b, c] = tri.v;
            out.points.push(a + (b - a) * hit.u + (c - a) * hit.v);
            out.errors.push(hit_point_error(&tri.v, hit.u, hit.v));
            out.normals.push(tri.normal());
            out.incoming.push(ray.dir);
            out.source.push(i as u32);
        }
        out
    }

    /// Borrow as slices.
    pub fn as_hits(&self) -> SurfaceHits<'_> {
        SurfaceHits {
            points: &self.points,
            errors: &self.errors,
            normals: &self.normals,
            incoming: &self.incoming,
        }
    }
}

/// Unit normal of hit `i` turned to face against the incoming ray (towards the side it came from).
fn facing_normal(hits: &SurfaceHits<'_>, i: usize) -> Vec3 {
    let n = crate::geom::unit_normal(hits.normals[i])
        .unwrap_or(-hits.incoming[i].normalize_or(Vec3::Z));
    if n.dot(hits.incoming[i]) > 0.0 {
        -n
    } else {
        n
    }
}

/// Fraction of the distance to the light a shadow ray covers (its `tmax`, on a unit direction).
pub const SHADOW_TMAX_FRACTION: f32 = 1.0 - 1e-4;

/// One shadow ray per hit towards `light`: origin offset on the side the primary ray came from,
/// unit direction, `tmax` = [`SHADOW_TMAX_FRACTION`] × distance (just short of the light).
pub fn shadow(hits: &SurfaceHits<'_>, light: &PointLight) -> Vec<Ray> {
    (0..hits.points.len())
        .map(|i| {
            let origin = offset_ray_origin(hits.points[i], hits.errors[i], facing_normal(hits, i));
            let to_light = light.position - origin;
            let dist = to_light.length();
            let dir = to_light.try_normalize().unwrap_or(Vec3::Y);
            Ray::new(origin, dir, 0.0, dist * SHADOW_TMAX_FRACTION)
        })
        .collect()
}

/// Fraction of the scene box diagonal used as the default AO distance.
pub const AO_DISTANCE_FRACTION: f32 = 0.05;

/// Default AO ray length for a scene: [`AO_DISTANCE_FRACTION`] of the scene box diagonal.
pub fn default_ao_distance(scene_box: &Aabb) -> f32 {
    AO_DISTANCE_FRACTION * scene_box.extent().length()
}

/// `k` cosine-weighted rays per hit about the facing normal, `tmax = max_dist`. Ray `h·k + j` is the
/// `j`-th ray of hit `h`.
pub fn ao(hits: &SurfaceHits<'_>, k: u32, max_dist: f32, seed: u32) -> Vec<Ray> {
    let mut rays = Vec::with_capacity(hits.points.len() * k as usize);
    for h in 0..hits.points.len() {
        let n = facing_normal(hits, h);
        let origin = offset_ray_origin(hits.points[h], hits.errors[h], n);
        for j in 0..k {
            let i = (h as u32).wrapping_mul(k).wrapping_add(j);
            let dir = cosine_hemisphere(n, random_f32(seed, i, 0), random_f32(seed, i, 1));
            rays.push(Ray::new(origin, dir, 0.0, max_dist));
        }
    }
    rays
}

/// One cosine-weighted bounce per hit about the facing normal, unbounded (closest-hit).
pub fn diffuse(hits: &SurfaceHits<'_>, seed: u32) -> Vec<Ray> {
    (0..hits.points.len())
        .map(|h| {
            let n = facing_normal(hits, h);
            let origin = offset_ray_origin(hits.points[h], hits.errors[h], n);
            let i = h as u32;
            let dir = cosine_hemisphere(n, random_f32(seed, i, 0), random_f32(seed, i, 1));
            Ray::new(origin, dir, 0.0, f32::INFINITY)
        })
        .collect()
}

#[cfg(test)]
mod tests;
