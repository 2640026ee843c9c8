//! Per-ray precomputation, the conservative slab test (Ize 2013) and the watertight ray/triangle
//! test (Woop, Benthin & Wald 2013), in f32 as the GPU runs them.

use glam::Vec3;

use crate::constants::{GAMMA2_BITS, GAMMA3_BITS, GAMMA5_BITS};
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
    /// Direction (the Möller–Trumbore test's).
    pub dir: Vec3,
}

/// The ray/triangle test of a CPU traversal, one per kernel build (`glsl/intersect.glsl`), so
/// that the reference matches a kernel's hits and counters ray for ray.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum TriTest {
    /// The watertight test with Woop et al.'s double-precision fallback for an edge function
    /// that rounds to 0 (kernels built with `WATERTIGHT_FP64`).
    #[default]
    WatertightFp64,
    /// The watertight test in f32 only: an edge function of exactly 0 accepts the hit on both
    /// sides of the edge (still watertight; the kernels built without `WATERTIGHT_FP64`).
    Watertight,
    /// Möller & Trumbore 1997 in f32, every product and sum in `hit_moller_trumbore`'s order.
    MollerTrumbore,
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
            dir: d,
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
            // Padded away from the interval's inside, which is up for a negative t too (a box
            // behind the origin, reached by a ray with tmin < 0): × (2 − pad) there. Multiplying
            // a negative t by pad shrank every flat box behind the origin to nothing. For rays
            // with tmin ≥ 0 nothing changes (a negative far t misses either way).
            let t1 = (far_plane - self.origin[ax]) * self.inv_dir[ax];
            let t1 = t1 * if t1 > 0.0 { pad } else { 2.0 - pad };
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

    /// Watertight intersection with `tri` for t in the ray interval `(tmin, tmax]`: `Some((t, u, v))`,
    /// `u`/`v` the weights of v1/v2. A hit is reported only when its exact t is certified to lie
    /// beyond `tmin` despite the f32 rounding of the test ([`t_beyond_tmin_certified`]): `t = tmin`,
    /// `t = −0` with `tmin = 0`, and hits within the test's error bound of `tmin` are misses.
    #[inline]
    pub fn intersect(&self, tri: &GpuTriangle, tmin: f32, tmax: f32) -> Option<(f32, f32, f32)> {
        self.watertight(tri, tmin, tmax, true)
    }

    /// The intersection of `tri` under `test`, for t in `(tmin, tmax]`: `Some((t, u, v))`.
    #[inline]
    pub fn intersect_with(
        &self,
        test: TriTest,
        tri: &GpuTriangle,
        tmin: f32,
        tmax: f32,
    ) -> Option<(f32, f32, f32)> {
        match test {
            TriTest::WatertightFp64 => self.watertight(tri, tmin, tmax, true),
            TriTest::Watertight => self.watertight(tri, tmin, tmax, false),
            TriTest::MollerTrumbore => self.moller_trumbore(tri, tmin, tmax),
        }
    }

    /// Möller & Trumbore (1997) as `glsl/intersect.glsl` computes it (`precise`: no fused
    /// multiply-adds, cross and dot products summed in the written order): no certification of
    /// t beyond `tmin`, and edges may leak (it is measured against the watertight test only).
    #[inline]
    pub fn moller_trumbore(
        &self,
        tri: &GpuTriangle,
        tmin: f32,
        tmax: f32,
    ) -> Option<(f32, f32, f32)> {
        let (v0, v1, v2) = (Vec3::from(tri.v0), Vec3::from(tri.v1), Vec3::from(tri.v2));
        let e1 = v1 - v0;
        let e2 = v2 - v0;
        let pv = cross(self.dir, e2);
        let det = dot(e1, pv);
        if det == 0.0 {
            return None;
        }
        let inv = 1.0 / det;
        let s = self.origin - v0;
        let u = dot(s, pv) * inv;
        // Written as the kernel's comparisons (a NaN passes both, as on the GPU), not as a range.
        #[allow(clippy::manual_range_contains)]
        if u < 0.0 || u > 1.0 {
            return None;
        }
        let q = cross(s, e1);
        let v = dot(self.dir, q) * inv;
        if v < 0.0 || u + v > 1.0 {
            return None;
        }
        let t = dot(e2, q) * inv;
        if !(t > tmin && t <= tmax) {
            return None;
        }
        Some((t, u, v))
    }

    /// The watertight test, with the f64 fallback when `fp64`.
    #[inline]
    fn watertight(
        &self,
        tri: &GpuTriangle,
        tmin: f32,
        tmax: f32,
        fp64: bool,
    ) -> Option<(f32, f32, f32)> {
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
        if fp64 && (u == 0.0 || v == 0.0 || w == 0.0) {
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
        let t_ws = t_scaled * rcp;
        let (t, plane) = plane_t(tri, [a, b, c], self.dir, t_ws);
        if !(t > tmin && t <= tmax) {
            return None;
        }
        let sheared = Sheared {
            x: [ax, bx, cx],
            y: [ay, by, cy],
            z: [az, bz, cz],
            max_kz: a[kz].abs().max(b[kz].abs()).max(c[kz].abs()),
            shear: [sx, sy],
            e: [u, v, w],
            rcp,
        };
        if !t_beyond_tmin_certified(&sheared, t_ws, tmin)
            && !plane_beyond(&plane, self.dir, t, tmin)
        {
            return None;
        }
        Some((t, v * rcp, w * rcp))
    }
}

/// `a × b` with every product and difference in the written order, no fused multiply-add: as
/// `glsl/intersect.glsl`'s `cross_precise`.
#[inline]
fn cross(a: Vec3, b: Vec3) -> Vec3 {
    Vec3::new(
        a.y * b.z - a.z * b.y,
        a.z * b.x - a.x * b.z,
        a.x * b.y - a.y * b.x,
    )
}

/// `a · b` summed left to right, no fused multiply-add: as `glsl/intersect.glsl`'s `dot_precise`.
#[inline]
fn dot(a: Vec3, b: Vec3) -> f32 {
    a.x * b.x + a.y * b.y + a.z * b.z
}

/// The hit distance of a ray crossing `tri`, from its plane, as `glsl/intersect.glsl`'s
/// `plane_t` computes it (every product and sum in the written order, no fused multiply-add):
/// `t = n·(P − o) / n·d` with P the vertex opposite the longest edge and n the cross product of
/// P's two edges (the two shortest, the triangle's best-conditioned normal). The watertight test's
/// own `t = (U·az + V·bz + W·cz) / det` errs by about `u·|v − o|² / (2·area)` of the sheared
/// triangle, which for a needle seen from afar is large (a 10000 × 1 strip seen from 5000 away:
/// 1.5 units at t = 5556, 2.7e-4 relative); the plane's errs by about `u` relative to the origin's
/// distance from the plane. `a, b, c` are the vertices minus the origin; `t_ws`, the watertight
/// t, is kept where the plane's is not finite (a normal that underflows).
#[inline]
fn plane_t(tri: &GpuTriangle, [a, b, c]: [Vec3; 3], dir: Vec3, t_ws: f32) -> (f32, Plane) {
    let (v0, v1, v2) = (Vec3::from(tri.v0), Vec3::from(tri.v1), Vec3::from(tri.v2));
    let e0 = v1 - v0;
    let e1 = v2 - v1;
    let e2 = v0 - v2;
    let (l0, l1, l2) = (dot(e0, e0), dot(e1, e1), dot(e2, e2));
    let (p, q, pivot) = if l0 >= l1 && l0 >= l2 {
        (e1, e2, c)
    } else if l1 >= l2 {
        (e2, e0, a)
    } else {
        (e0, e1, b)
    };
    let n = cross(p, q);
    let num = dot(n, pivot);
    let den = dot(n, dir);
    let t = num / den;
    let finite = t.abs() <= f32::MAX;
    let plane = Plane {
        p,
        q,
        n,
        pivot,
        den,
        finite,
    };
    (if finite { t } else { t_ws }, plane)
}

/// What [`plane_t`] computed on the way to its t, for [`plane_beyond`].
struct Plane {
    /// The pivot's two edges, their cross product, the pivot minus the origin.
    p: Vec3,
    q: Vec3,
    n: Vec3,
    pivot: Vec3,
    /// `n·d`.
    den: f32,
    /// Whether the plane's t was finite (else [`plane_t`] returned the watertight t).
    finite: bool,
}

/// Condition (c) of the tmin certification, for the t `t` that [`plane_t`] returned with `pl`:
/// the plane's t beyond tmin by twice a rigorous bound of its error. `|δn_i| ≤ γ(5)·m_i` (m the
/// cross product of |p| and |q|: the edges' and the products' roundings), `|δnum| ≤ γ(5)·(m +
/// |n|)·|P|`, `|δden| ≤ γ(5)·(m + |n|)·|d|`; the exact t lies within `(δnum + |t|·δden)/(|den| −
/// δden) + γ(2)·|t|` of t, taken twice for the bound's own roundings. The kernels evaluate it only
/// where Woop's certification fails (`glsl/intersect.glsl`'s `plane_beyond`, the same bits).
#[inline]
fn plane_beyond(pl: &Plane, dir: Vec3, t: f32, tmin: f32) -> bool {
    let g2 = f32::from_bits(GAMMA2_BITS);
    let g5 = f32::from_bits(GAMMA5_BITS);
    let (pa, qa) = (pl.p.abs(), pl.q.abs());
    let m = Vec3::new(
        pa.y * qa.z + pa.z * qa.y,
        pa.z * qa.x + pa.x * qa.z,
        pa.x * qa.y + pa.y * qa.x,
    );
    let na = pl.n.abs() + m;
    let dnum = g5 * dot(na, pl.pivot.abs());
    let dden = g5 * dot(na, dir.abs());
    let slack = pl.den.abs() - dden;
    let dt = 2.0 * ((dnum + t.abs() * dden) / slack + g2 * t.abs());
    let floor_t = t - dt;
    pl.finite && slack > 0.0 && floor_t > tmin
}

/// The watertight test's intermediate values for one ray and triangle: the vertices relative to the
/// origin in the sheared frame (`z` already scaled by `Sz`, so a point on the ray has `z = t`), the
/// largest `|(v_i − o)[kz]|` before scaling, the shear constants, the edge functions `U, V, W`
/// and `1 / (U + V + W)`.
pub(crate) struct Sheared<T> {
    pub x: [T; 3],
    pub y: [T; 3],
    pub z: [T; 3],
    pub max_kz: T,
    pub shear: [T; 2],
    pub e: [T; 3],
    pub rcp: T,
}

fn max3(v: [f32; 3]) -> f32 {
    v[0].abs().max(v[1].abs()).max(v[2].abs())
}

fn min3(v: [f32; 3]) -> f32 {
    v[0].min(v[1]).min(v[2])
}

/// True when the exact t of an accepted hit (computed `t`, already `> tmin`) is certainly `> tmin`,
/// despite the f32 rounding of the watertight test. The error bounds (after pbrt-v3 §3.9.6 and
/// pbrt-v4 §6.8.7, with the shear term of x and y bounded by `|Sx|·max|(v_i − o)[kz]|` instead of
/// `max|z|`, which stays tight for grazing rays): `δz = γ(3)·max|z|`,
/// `δx = γ(5)(max|x| + |Sx|·max|v − o|_kz)`, `δy` alike, `δe = 2(γ(2)·max|x|·max|y| + δy·max|x| +
/// δx·max|y|)` for the edge functions, `δt = 3(γ(3)·max|e|·max|z| + 2·δe·max|z| + δz·max|e|)·|1/det|`
/// for t (pbrt's bound with the denominator's error added: `|t| ≤ max|z|` for an accepted hit).
/// Either of two sufficient conditions:
///
/// (a) the exact ray certainly crosses the triangle's interior (`min|e| > δe`: the exact edge
///     functions have the computed signs) and every vertex lies beyond `tmin` along the ray
///     (`min z > tmin + δz`): the exact t is then a convex combination of the exact `z_i`;
/// (b) `t > tmin + δt`.
///
/// (a) decides almost every hit, grazing ones included, without (b)'s pessimism; (b) decides hits on
/// triangles that reach back to the origin — the surface a secondary ray was spawned from and its
/// coplanar neighbours, whose exact t is ≤ 0 (the origin is on or off the plane,
/// [`crate::rays::offset_ray_origin`]) while the computed t may be a small positive number
/// (measured: up to 2e-5 on a 300-unit floor triangle) — and hits within rounding of an edge.
/// The shear constants are taken as exact: the test answers for a direction within ~2⁻²⁴ of the
/// given one. The same arithmetic in the same order runs in `glsl/intersect.glsl` (`t_certified`).
#[inline]
pub(crate) fn t_beyond_tmin_certified(s: &Sheared<f32>, t: f32, tmin: f32) -> bool {
    let g2 = f32::from_bits(GAMMA2_BITS);
    let g3 = f32::from_bits(GAMMA3_BITS);
    let g5 = f32::from_bits(GAMMA5_BITS);
    let max_x = max3(s.x);
    let max_y = max3(s.y);
    let max_z = max3(s.z);
    let dz = g3 * max_z;
    let dx = g5 * (max_x + s.shear[0].abs() * s.max_kz);
    let dy = g5 * (max_y + s.shear[1].abs() * s.max_kz);
    let de = 2.0 * (g2 * max_x * max_y + dy * max_x + dx * max_y);
    let min_e = s.e[0].abs().min(s.e[1].abs()).min(s.e[2].abs());
    if min_e > de && min3(s.z) > tmin + dz {
        return true;
    }
    let max_e = max3(s.e);
    let dt = 3.0 * (g3 * max_e * max_z + 2.0 * de * max_z + dz * max_e) * s.rcp.abs();
    t > tmin + dt
}
