//! The f64 brute-force reference: every triangle against every ray, the watertight test of Woop et
//! al. 2013 evaluated entirely in f64 (inputs are the f32 scene and ray, converted exactly; t from
//! the plane equation, accurate for origins next to the plane), over
//! the same ray interval `(tmin, tmax]` as the f32 tests.
//!
//! The f32 test reports a hit only when its t is certified beyond `tmin`
//! ([`super::intersect::t_beyond_tmin_certified`]), so it may miss an exact hit that lies within
//! its error bound of `tmin` — a surface touching the ray's origin. And its edge functions carry
//! rounding errors, so a ray through a triangle's edge (within their bound, e.g. a floor's outer
//! edge at 1e7 from the origin, where the bound is a few hundredths of a unit) may be a hit in f32
//! and a miss in f64, or the reverse. Such rays are flagged `ambiguous` here when that triangle is
//! at or before the f64 answer: the f32 answer may differ from the f64 one there without either
//! being wrong. Likewise its t: an exact hit within its error bound of `tmax` may fall on either
//! side of `tmax` in f32 (a visibility ray whose `tmax` is the f32 distance to a surface point).

use glam::DVec3;

use crate::constants::NO_HIT;
use crate::geom::{Ray, Triangle};

/// A brute-force hit in f64 (`prim_id == NO_HIT` and `t = +inf` for a miss).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BruteHit {
    /// Hit distance.
    pub t: f64,
    /// Primitive id, or `NO_HIT`.
    pub prim_id: u32,
    /// Weight of v1.
    pub u: f64,
    /// Weight of v2.
    pub v: f64,
    /// Some triangle has an exact hit within the f32 test's error band past `tmin` (see the module
    /// docs): an f32 traversal may legitimately miss it, or report the next hit instead.
    pub ambiguous: bool,
}

impl BruteHit {
    /// The hit rounded to the GPU's f32 record, to compare with a traversal's hits.
    pub fn to_gpu_hit(self) -> crate::layout::GpuHit {
        crate::layout::GpuHit {
            t: self.t as f32,
            prim_id: self.prim_id,
            u: self.u as f32,
            v: self.v as f32,
        }
    }

    const MISS: BruteHit = BruteHit {
        t: f64::INFINITY,
        prim_id: NO_HIT,
        u: 0.0,
        v: 0.0,
        ambiguous: false,
    };
}

/// An any-hit answer of the f64 brute force.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BruteAny {
    /// Some triangle is hit with t in `(tmin, tmax]`.
    pub hit: bool,
    /// Every such hit lies within the f32 test's error band past `tmin` (see the module docs): an
    /// f32 traversal may report a miss.
    pub ambiguous: bool,
}

struct Prep64 {
    o: DVec3,
    d: DVec3,
    k: [usize; 3],
    s: DVec3,
    tmin: f64,
    tmax: f64,
}

fn prep(ray: &Ray) -> Option<Prep64> {
    if !super::ray_is_valid(ray) {
        return None;
    }
    let d = ray.dir.as_dvec3();
    let [kx, ky, kz] = super::intersect::watertight_axes(ray.dir);
    Some(Prep64 {
        o: ray.origin.as_dvec3(),
        d,
        k: [kx, ky, kz],
        s: DVec3::new(d[kx] / d[kz], d[ky] / d[kz], 1.0 / d[kz]),
        tmin: ray.tmin as f64,
        tmax: ray.tmax as f64,
    })
}

/// The bound `δe` on the f32 test's edge functions' rounding errors (see
/// [`super::intersect::t_beyond_tmin_certified`]), evaluated on the f64 values (the f32 values
/// are within one bound of them).
fn f32_edge_bound(s: &super::intersect::Sheared<f64>) -> f64 {
    use crate::constants::{GAMMA2_BITS, GAMMA5_BITS};
    let g = |bits: u32| f32::from_bits(bits) as f64;
    let max_abs = |v: [f64; 3]| v[0].abs().max(v[1].abs()).max(v[2].abs());
    let (max_x, max_y) = (max_abs(s.x), max_abs(s.y));
    let dx = g(GAMMA5_BITS) * (max_x + s.shear[0].abs() * s.max_kz);
    let dy = g(GAMMA5_BITS) * (max_y + s.shear[1].abs() * s.max_kz);
    2.0 * (g(GAMMA2_BITS) * max_x * max_y + dy * max_x + dx * max_y)
}

/// The width past `tmin` within which the f32 test may reject this exact hit: 0 when condition (a)
/// of [`super::intersect::t_beyond_tmin_certified`] holds with a margin of two bounds, else twice
/// its bound (b); the f32 bounds evaluated on the f64 values (the f32 values are within one bound).
fn f32_rejection_band(s: &super::intersect::Sheared<f64>, tmin: f64, de: f64) -> f64 {
    use crate::constants::GAMMA3_BITS;
    let g = |bits: u32| f32::from_bits(bits) as f64;
    let max_abs = |v: [f64; 3]| v[0].abs().max(v[1].abs()).max(v[2].abs());
    let max_z = max_abs(s.z);
    let dz = g(GAMMA3_BITS) * max_z;
    let min_e = s.e[0].abs().min(s.e[1].abs()).min(s.e[2].abs());
    if min_e > 2.0 * de && s.z[0].min(s.z[1]).min(s.z[2]) > tmin + 2.0 * dz {
        return 0.0;
    }
    2.0 * f32_t_bound(s, de)
}

/// The bound `δt` on the f32 test's t (bound (b) of
/// [`super::intersect::t_beyond_tmin_certified`]), evaluated on the f64 values; `s.rcp` set.
fn f32_t_bound(s: &super::intersect::Sheared<f64>, de: f64) -> f64 {
    use crate::constants::GAMMA3_BITS;
    let g = |bits: u32| f32::from_bits(bits) as f64;
    let max_abs = |v: [f64; 3]| v[0].abs().max(v[1].abs()).max(v[2].abs());
    let max_z = max_abs(s.z);
    let dz = g(GAMMA3_BITS) * max_z;
    let max_e = max_abs(s.e);
    3.0 * (g(GAMMA3_BITS) * max_e * max_z + 2.0 * de * max_z + dz * max_e) * s.rcp.abs()
}

/// A bound on the error of the f32 test's t, which comes from the triangle's plane
/// ([`super::intersect`]'s `plane_t`: `n·(P − o) / n·d`, P the vertex opposite the longest edge,
/// n the cross product of its two edges), to first order and evaluated on the f64 values: the
/// edges and `P − o` are rounded once, each product and sum once, so `|δn_i| ≤ γ(3)·m_i` (m the
/// cross product of the edges' magnitudes), `|δ(n·P)| ≤ γ(4)·|n|·|P| + γ(3)·m·|P|`, `|δ(n·d)| ≤
/// γ(3)·(|n| + m)·|d|` (component-wise magnitudes), and the quotient adds one rounding. Infinite
/// where the plane is parallel to the ray.
fn f32_plane_t_bound(tri: &Triangle, o: DVec3, d: DVec3) -> f64 {
    let gamma = |n: f64| {
        let u = f64::powi(2.0, -24);
        n * u / (1.0 - n * u)
    };
    let v = tri.v.map(|x| x.as_dvec3());
    let (e0, e1, e2) = (v[1] - v[0], v[2] - v[1], v[0] - v[2]);
    let (l0, l1, l2) = (
        e0.length_squared(),
        e1.length_squared(),
        e2.length_squared(),
    );
    let (p, q, pivot) = if l0 >= l1 && l0 >= l2 {
        (e1, e2, v[2])
    } else if l1 >= l2 {
        (e2, e0, v[0])
    } else {
        (e0, e1, v[1])
    };
    let n = p.cross(q);
    let (pa, qa) = (p.abs(), q.abs());
    let m = DVec3::new(
        pa.y * qa.z + pa.z * qa.y,
        pa.z * qa.x + pa.x * qa.z,
        pa.x * qa.y + pa.y * qa.x,
    );
    let rel = pivot - o;
    let (num, den) = (n.dot(rel), n.dot(d));
    if den == 0.0 {
        return f64::INFINITY;
    }
    let t = num / den;
    let dnum = gamma(4.0) * n.abs().dot(rel.abs()) + gamma(3.0) * m.dot(rel.abs());
    let dden = gamma(3.0) * (n.abs() + m).dot(d.abs());
    1.01 * ((dnum + t.abs() * dden) / den.abs() + gamma(1.0) * t.abs())
}

/// One triangle against the ray in f64.
struct Hit64 {
    /// Distance (from the triangle's plane: also for a near miss).
    t: f64,
    /// Weights of v1 and v2 (of a hit).
    u: f64,
    v: f64,
    /// An exact hit (else a near miss).
    hit: bool,
    /// The f32 test may decide otherwise: a hit in its rejection band past `tmin` or within its
    /// edge functions' error bound of an edge, or a miss within that bound of every edge it is
    /// outside.
    ambiguous: bool,
}

/// The triangle hit exactly with t in `(tmin, tmax]`, or missed within the f32 test's edge error
/// bound (a near miss, `hit: false`); `None` otherwise.
fn hit64(p: &Prep64, tri: &Triangle) -> Option<Hit64> {
    let [kx, ky, kz] = p.k;
    let a = tri.v[0].as_dvec3() - p.o;
    let b = tri.v[1].as_dvec3() - p.o;
    let c = tri.v[2].as_dvec3() - p.o;
    let (ax, ay) = (a[kx] - p.s.x * a[kz], a[ky] - p.s.y * a[kz]);
    let (bx, by) = (b[kx] - p.s.x * b[kz], b[ky] - p.s.y * b[kz]);
    let (cx, cy) = (c[kx] - p.s.x * c[kz], c[ky] - p.s.y * c[kz]);
    let u = cx * by - cy * bx;
    let v = ax * cy - ay * cx;
    let w = bx * ay - by * ax;
    let (az, bz, cz) = (p.s.z * a[kz], p.s.z * b[kz], p.s.z * c[kz]);
    let mut sheared = super::intersect::Sheared {
        x: [ax, bx, cx],
        y: [ay, by, cy],
        z: [az, bz, cz],
        max_kz: a[kz].abs().max(b[kz].abs()).max(c[kz].abs()),
        shear: [p.s.x, p.s.y],
        e: [u, v, w],
        rcp: 0.0,
    };
    let e = [u, v, w];
    let outside = (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0);
    // t from the plane equation, t = (v0 − o)·n / (d·n): its error is relative to the origin's
    // distance from the plane (exact for an axis-aligned plane), where the watertight sum
    // Σ e_i·z_i errs by ~1e-16 of the scene — which matters for an origin spawned 1 ULP off a floor.
    let plane_t = || {
        let n = (tri.v[1].as_dvec3() - tri.v[0].as_dvec3())
            .cross(tri.v[2].as_dvec3() - tri.v[0].as_dvec3());
        let dn = p.d.dot(n);
        // An origin exactly at a vertex lies on the plane: t = 0 exactly (the rounded plane
        // equation gave ~1e-17, which a ray leaving that vertex took for a hit past tmin = 0).
        let at_vertex = a == DVec3::ZERO || b == DVec3::ZERO || c == DVec3::ZERO;
        (dn != 0.0).then(|| if at_vertex { 0.0 } else { a.dot(n) / dn })
    };
    let det = u + v + w;
    if det != 0.0 {
        sheared.rcp = 1.0 / det;
    }
    if outside {
        // A near miss: every edge function of one sign within twice the bound of zero, so the
        // f32 test may see them all of the other sign (or zero) and hit.
        let de = f32_edge_bound(&sheared);
        let de2 = 2.0 * de;
        if !(e.iter().all(|&x| x >= -de2) || e.iter().all(|&x| x <= de2)) {
            return None;
        }
        let t = plane_t()?;
        let past_tmax = 2.0 * f32_plane_t_bound(tri, p.o, p.d);
        return (t > p.tmin && t <= p.tmax + past_tmax).then_some(Hit64 {
            t,
            u: 0.0,
            v: 0.0,
            hit: false,
            ambiguous: true,
        });
    }
    if det == 0.0 {
        return None;
    }
    let t = plane_t().unwrap_or((u * az + v * bz + w * cz) / det);
    if t.is_nan() || t <= p.tmin {
        return None;
    }
    let de = f32_edge_bound(&sheared);
    // The f32 t (the plane's) may lie on the other side of tmax than the exact one: a hit just past tmax the
    // f32 test may accept (kept as ambiguous, not a hit), one just before it the f32 test may
    // reject (a hit, ambiguous).
    let near_tmax = 2.0 * f32_plane_t_bound(tri, p.o, p.d);
    if t > p.tmax {
        return (t <= p.tmax + near_tmax).then_some(Hit64 {
            t,
            u: 0.0,
            v: 0.0,
            hit: false,
            ambiguous: true,
        });
    }
    // Rejected past tmin by the rounding of the plane's t, or by the certification: where
    // neither its conditions (a)/(b) (their band) nor (c) hold — (c), the plane's t beyond tmin
    // by twice its error bound, holds past a few plane bounds (6 taken).
    let band = f32_rejection_band(&sheared, p.tmin, de)
        .min(3.0 * near_tmax)
        .max(near_tmax);
    let min_e = u.abs().min(v.abs()).min(w.abs());
    Some(Hit64 {
        t,
        u: v / det,
        v: w / det,
        hit: true,
        ambiguous: t <= p.tmin + band || min_e <= 2.0 * de || t > p.tmax - near_tmax,
    })
}

/// Closest hit over all `(prim_id, triangle)` pairs, ties at equal t to the lowest prim id;
/// `ambiguous` when a hit or near miss the f32 test may decide otherwise lies at or before it.
pub fn brute_closest_f64(tris: &[(u32, Triangle)], ray: &Ray) -> BruteHit {
    let Some(p) = prep(ray) else {
        return BruteHit::MISS;
    };
    let mut best = BruteHit::MISS;
    // The least t of a triangle the f32 test may decide otherwise (None: there is none; a miss
    // with none is not ambiguous, though both ts are infinite).
    let mut ambiguous_t: Option<f64> = None;
    for &(id, ref tri) in tris {
        if let Some(h) = hit64(&p, tri) {
            if h.ambiguous {
                ambiguous_t = Some(ambiguous_t.map_or(h.t, |a| a.min(h.t)));
            }
            if h.hit && (h.t < best.t || (h.t == best.t && id < best.prim_id)) {
                best = BruteHit {
                    t: h.t,
                    prim_id: id,
                    u: h.u,
                    v: h.v,
                    ambiguous: false,
                };
            }
        }
    }
    best.ambiguous = ambiguous_t.is_some_and(|a| a <= best.t);
    best
}

/// Any hit with t in `(tmin, tmax]`; `ambiguous` when the f32 test may answer otherwise: every
/// such hit is one it may reject, or there is none but a near miss it may accept.
pub fn brute_any_f64_checked(tris: &[(u32, Triangle)], ray: &Ray) -> BruteAny {
    let mut out = BruteAny {
        hit: false,
        ambiguous: false,
    };
    let Some(p) = prep(ray) else {
        return out;
    };
    for (_, tri) in tris {
        if let Some(h) = hit64(&p, tri) {
            if h.hit && !h.ambiguous {
                return BruteAny {
                    hit: true,
                    ambiguous: false,
                };
            }
            out.hit |= h.hit;
            out.ambiguous = true;
        }
    }
    out
}

/// True when some triangle is hit with t in `(tmin, tmax]`.
pub fn brute_any_f64(tris: &[(u32, Triangle)], ray: &Ray) -> bool {
    brute_any_f64_checked(tris, ray).hit
}
