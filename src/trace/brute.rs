//! The f64 brute-force reference: every triangle against every ray, the watertight test of Woop et
//! al. 2013 evaluated entirely in f64 (inputs are the f32 scene and ray, converted exactly).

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
    };
}

struct Prep64 {
    o: DVec3,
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
        k: [kx, ky, kz],
        s: DVec3::new(d[kx] / d[kz], d[ky] / d[kz], 1.0 / d[kz]),
        tmin: ray.tmin as f64,
        tmax: ray.tmax as f64,
    })
}

fn hit64(p: &Prep64, tri: &Triangle) -> Option<(f64, f64, f64)> {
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
    if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
        return None;
    }
    let det = u + v + w;
    if det == 0.0 {
        return None;
    }
    let t = (u * p.s.z * a[kz] + v * p.s.z * b[kz] + w * p.s.z * c[kz]) / det;
    if t >= p.tmin && t <= p.tmax {
        Some((t, v / det, w / det))
    } else {
        None
    }
}

/// Closest hit over all `(prim_id, triangle)` pairs, ties at equal t to the lowest prim id.
pub fn brute_closest_f64(tris: &[(u32, Triangle)], ray: &Ray) -> BruteHit {
    let Some(p) = prep(ray) else {
        return BruteHit::MISS;
    };
    let mut best = BruteHit::MISS;
    for &(id, ref tri) in tris {
        if let Some((t, u, v)) = hit64(&p, tri) {
            if t < best.t || (t == best.t && id < best.prim_id) {
                best = BruteHit {
                    t,
                    prim_id: id,
                    u,
                    v,
                };
            }
        }
    }
    best
}

/// True when some triangle is hit with t in `[tmin, tmax]`.
pub fn brute_any_f64(tris: &[(u32, Triangle)], ray: &Ray) -> bool {
    match prep(ray) {
        Some(p) => tris.iter().any(|(_, t)| hit64(&p, t).is_some()),
        None => false,
    }
}
