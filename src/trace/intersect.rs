//! Per-ray precomputation, the conservative slab test (Ize 2013) and the watertight ray/triangle
//! test (Woop, Benthin & Wald 2013), in f32 as the GPU runs them.

use glam::Vec3;

use crate::geom::Ray;
use crate::layout::GpuTriangle;

/// `γ(n) = nε / (1 − nε)` with ε = 2⁻²⁴, the f32 unit roundoff (pbrt-v3 §3.9).
const fn gamma(n: f32) -> f32 {
    let e = f32::EPSILON * 0.5;
    n * e / (1.0 - n * e)
}

/// Factor applied to each axis's far slab distance, `1 + 2·γ(3)` (Ize 2013 via pbrt-v3), so that
/// rounding in the slab test never culls a box the ray actually meets.
pub const SLAB_PAD: f32 = 1.0 + 2.0 * gamma(3.0);

/// Everything about a ray that the slab and triangle tests reuse.
#[derive(Clone, Copy, Debug)]
pub struct RayPrep {
    /// Origin.
    pub origin: Vec3,
    /// `1 / dir` per component (`1/±0 = ±inf`).
    pub inv_dir: Vec3,
    /// Sign bit of each direction component (1 for negative, including −0).
    pub neg: [bool; 3],
    /// Watertight test: the dominant axis `kz` and the two others `kx`, `ky` (swapped when
    /// `dir[kz] < 0` to keep the winding).
    pub k: [usize; 3],
    /// Watertight test shear constants `(Sx, Sy, Sz)`.
    pub shear: Vec3,
}

/// The axis permutation `[kx, ky, kz]` of the watertight test (Woop et al. 2013) for direction
/// `d`: `kz` the axis of the largest |d| (the first of equals), `kx, ky` the next two, swapped when
/// `d[kz] < 0` to keep the winding. The f64 reference calls it with the same f32 direction.
pub(crate) fn watertight_axes(d: Vec3) -> [usize; 3] {
    let a = d.abs();
    let kz = if a.x >= a.y && a.x >= a.z {
        0
    } else if a.y >= a.z {
        1
    } else {
        2
    };
    let mut kx = (kz + 1) % 3;
    let mut ky = (kx + 1) % 3;
    if d[kz] < 0.0 {
        std::mem::swap(&mut kx, &mut ky);
    }
    [kx, ky, kz]
}

impl RayPrep {
    /// Precomputes a (valid) ray.
    pub fn new(ray: &Ray) -> Self {
        let d = ray.dir;
        let inv_dir = Vec3::ONE / d;
        let neg = [
            d.x.is_sign_negative(),
            d.y.is_sign_negative(),
            d.z.is_sign_negative(),
        ];
        let [kx, ky, kz] = watertight_axes(d);
        let shear = Vec3::new(d[kx] / d[kz], d[ky] / d[kz], 1.0 / d[kz]);
        Self {
            origin: ray.origin,
            inv_dir,
            neg,
            k: [kx, ky, kz],
            shear,
        }
    }

    /// Conservative slab test of box `[lo, hi]` against `[tmin, tmax]`: `(hit, entry t)`.
    #[inline]
    pub fn slab(&self, lo: &[f32; 3], hi: &[f32; 3], tmin: f32, tmax: f32) -> (bool, f32) {
        self.slab_padded(lo, hi, tmin, tmax, SLAB_PAD)
    }

    /// [`RayPrep::slab`] with the far-plane factor `pad` instead of [`SLAB_PAD`] (the accuracy
    /// study's slab-padding variants).
    #[inline]
    pub fn slab_padded(
        &self,
        lo: &[f32; 3],
        hi: &[f32; 3],
        tmin: f32,
        tmax: f32,
        pad: f32,
    ) -> (bool, f32) {
        let mut t_near = tmin;
        let mut t_far = tmax;
        for ax in 0..3 {
            let (near_plane, far_plane) = if self.neg[ax] {
                (hi[ax], lo[ax])
            } else {
                (lo[ax], hi[ax])
            };
            let t0 = (near_plane - self.origin[ax]) * self.inv_dir[ax];
            let t1 = (far_plane - self.origin[ax]) * self.inv_dir[ax] * pad;
            // Compare-and-select: a NaN t never replaces the running bound.
            if t0 > t_near {
                t_near = t0;
            }
            if t1 < t_far {
                t_far = t1;
            }
        }
        (t_near <= t_far, t_near)
    }

    /// Watertight intersection with `tri` for t in `[tmin, tmax]`: `Some((t, u, v))`, `u`/`v` the
    /// weights of v1/v2.
    #[inline]
    pub fn intersect(&self, tri: &GpuTriangle, tmin: f32, tmax: f32) -> Option<(f32, f32, f32)> {
        let [kx, ky, kz] = self.k;
        let (sx, sy, sz) = (self.shear.x, self.shear.y, self.shear.z);
        let a = Vec3::from(tri.v0) - self.origin;
        let b = Vec3::from(tri.v1) - self.origin;
        let c = Vec3::from(tri.v2) - self.origin;
        let (ax, ay) = (a[kx] - sx * a[kz], a[ky] - sy * a[kz]);
        let (bx, by) = (b[kx] - sx * b[kz], b[ky] - sy * b[kz]);
        let (cx, cy) = (c[kx] - sx * c[kz], c[ky] - sy * c[kz]);
        let mut u = cx * by - cy * bx;
        let mut v = ax * cy - ay * cx;
        let mut w = bx * ay - by * ax;
        if u == 0.0 || v == 0.0 || w == 0.0 {
            // Woop et al. §4: recompute the edge functions in double precision.
            let (ax, ay, bx, by, cx, cy) = (
                ax as f64, ay as f64, bx as f64, by as f64, cx as f64, cy as f64,
            );
            u = (cx * by - cy * bx) as f32;
            v = (ax * cy - ay * cx) as f32;
            w = (bx * ay - by * ax) as f32;
        }
        if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + v + w;
        if det == 0.0 {
            return None;
        }
        let (az, bz, cz) = (sz * a[kz], sz * b[kz], sz * c[kz]);
        let t_scaled = u * az + v * bz + w * cz;
        let rcp = 1.0 / det;
        let t = t_scaled * rcp;
        if t >= tmin && t <= tmax {
            Some((t, v * rcp, w * rcp))
        } else {
            None
        }
    }
}
