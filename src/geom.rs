//! Geometry shared by the scene loader, the BVH builder, the ray generators and the CPU reference:
//! axis-aligned boxes, triangles and rays, in `f32` as the GPU sees them.

use glam::Vec3;
use serde::{Deserialize, Serialize};

/// An axis-aligned bounding box. The empty box has `min = +inf`, `max = -inf`, so that growing it by
/// any point gives that point and a slab test against it always misses.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    /// Lower corner (inclusive).
    pub min: Vec3,
    /// Upper corner (inclusive).
    pub max: Vec3,
}

impl Default for Aabb {
    fn default() -> Self {
        Self::EMPTY
    }
}

impl Aabb {
    /// The box that contains nothing.
    pub const EMPTY: Aabb = Aabb {
        min: Vec3::splat(f32::INFINITY),
        max: Vec3::splat(f32::NEG_INFINITY),
    };

    /// A box from two corners (not reordered).
    pub fn new(min: Vec3, max: Vec3) -> Self {
        Self { min, max }
    }

    /// The smallest box holding every point.
    pub fn from_points(points: &[Vec3]) -> Self {
        points.iter().fold(Self::EMPTY, |b, &p| b.grow(p))
    }

    /// True when the box holds no point (any `min > max`, or a NaN corner).
    pub fn is_empty(&self) -> bool {
        !(self.min.x <= self.max.x && self.min.y <= self.max.y && self.min.z <= self.max.z)
    }

    /// The box grown to hold `p`.
    #[must_use]
    pub fn grow(self, p: Vec3) -> Self {
        Self {
            min: self.min.min(p),
            max: self.max.max(p),
        }
    }

    /// The smallest box holding both.
    #[must_use]
    pub fn union(self, o: Aabb) -> Self {
        Self {
            min: self.min.min(o.min),
            max: self.max.max(o.max),
        }
    }

    /// True when `o` lies inside `self` (boundaries included).
    pub fn contains_box(&self, o: &Aabb) -> bool {
        o.is_empty() || (self.min.cmple(o.min).all() && o.max.cmple(self.max).all())
    }

    /// Edge lengths, zero for the empty box.
    pub fn extent(&self) -> Vec3 {
        if self.is_empty() {
            Vec3::ZERO
        } else {
            self.max - self.min
        }
    }

    /// Centre point.
    pub fn center(&self) -> Vec3 {
        (self.min + self.max) * 0.5
    }

    /// Surface area in f64 (0 for the empty box).
    pub fn surface_area(&self) -> f64 {
        let e = self.extent().as_dvec3();
        2.0 * (e.x * e.y + e.y * e.z + e.z * e.x)
    }

    /// Volume in f64 (0 for the empty box).
    pub fn volume(&self) -> f64 {
        let e = self.extent().as_dvec3();
        e.x * e.y * e.z
    }

    /// Index of the longest axis (0 = x, 1 = y, 2 = z).
    pub fn longest_axis(&self) -> usize {
        let e = self.extent();
        if e.x >= e.y && e.x >= e.z {
            0
        } else if e.y >= e.z {
            1
        } else {
            2
        }
    }
}

/// A triangle by its three vertices.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Triangle {
    /// Vertices in the file's winding order.
    pub v: [Vec3; 3],
}

impl Triangle {
    /// A triangle from three vertices.
    pub fn new(a: Vec3, b: Vec3, c: Vec3) -> Self {
        Self { v: [a, b, c] }
    }

    /// Bounding box.
    pub fn bounds(&self) -> Aabb {
        Aabb::from_points(&self.v)
    }

    /// The point every builder sorts and bins the triangle by: the centre of its bounding box,
    /// `(min + max) / 2`, as Embree's builders use (`center2`), not the mean of the vertices. On
    /// scenes with large triangles among small ones the two differ a lot, and box centres give
    /// greedy SAH trees 3.7–16.5 % cheaper under SAH (Conference binned 44.07 → 36.78;
    /// docs/RESULTS.md "Box centres"; the greedy SIROH tree on Conference is the one that got
    /// dearer). The builders compute it from the box (their records hold only the box); this is
    /// the same value, and NaN for a non-finite vertex (the box alone would hide a NaN vertex:
    /// min/max skip NaN). Not finite when the sum overflows (coordinates near ±f32::MAX), which
    /// the builders reject as a bad primitive. Inside the box otherwise (rounding is monotone).
    pub fn center(&self) -> Vec3 {
        if !self.v.iter().all(|p| p.is_finite()) {
            return Vec3::NAN;
        }
        self.bounds().center()
    }

    /// Area, computed in f64 so that needles and tiny triangles are not rounded to zero.
    pub fn area(&self) -> f64 {
        let a = self.v[0].as_dvec3();
        let e1 = self.v[1].as_dvec3() - a;
        let e2 = self.v[2].as_dvec3() - a;
        0.5 * e1.cross(e2).length()
    }

    /// Unnormalised geometric normal `(v1 - v0) × (v2 - v0)`.
    pub fn normal(&self) -> Vec3 {
        (self.v[1] - self.v[0]).cross(self.v[2] - self.v[0])
    }

    /// Unit geometric normal ([`unit_normal`] of [`Triangle::normal`]), zero when it has none.
    pub fn unit_normal(&self) -> Vec3 {
        unit_normal(self.normal()).unwrap_or(Vec3::ZERO)
    }
}

/// `n` scaled to unit length, also where its squared length overflows f32 (a triangle's normal
/// with edges above ~4e9: the length is inf, and `n / |n|` was 0) or underflows (edges below
/// ~1e-10); `None` for a zero or non-finite `n`. Equal to `n.normalize()` wherever that is finite
/// and non-zero (the same bits), so ordinary normals are unchanged; `glsl/spawn.comp` does the same.
pub fn unit_normal(n: Vec3) -> Option<Vec3> {
    n.try_normalize().or_else(|| {
        let m = n.abs().max_element();
        (m > 0.0 && m.is_finite())
            .then(|| (n / m).try_normalize())
            .flatten()
    })
}

/// A ray segment `origin + t·dir`, `t` in `(tmin, tmax]` (a hit at `t = tmin` does not count). `dir` need not be normalised.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ray {
    /// Origin.
    pub origin: Vec3,
    /// Direction (any length; zero components allowed).
    pub dir: Vec3,
    /// Smallest accepted hit distance, in units of `|dir|`.
    pub tmin: f32,
    /// Largest accepted hit distance, in units of `|dir|`.
    pub tmax: f32,
}

impl Ray {
    /// A ray over `(tmin, tmax]`.
    pub fn new(origin: Vec3, dir: Vec3, tmin: f32, tmax: f32) -> Self {
        Self {
            origin,
            dir,
            tmin,
            tmax,
        }
    }
}

#[cfg(test)]
mod tests {
    /// A unit normal exists wherever the triangle has area in f32, however large or small: edges
    /// of 1e10 (|n|² overflows) and 1e-12 (|n|² underflows) give the same unit normal as edges of
    /// 1, and ordinary normals are `normalize`'s to the bit.
    #[test]
    fn unit_normals_survive_overflow_and_underflow() {
        use super::{unit_normal, Triangle};
        use glam::Vec3;
        let base = Triangle::new(
            Vec3::ZERO,
            Vec3::new(3.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, -2.0),
        );
        let want = base.normal().normalize();
        assert_eq!(base.unit_normal(), want);
        for s in [1e10f32, 3e10, 1e-12, 1e-18] {
            let t = Triangle::new(base.v[0] * s, base.v[1] * s, base.v[2] * s);
            let n = t.unit_normal();
            assert!((n - want).length() < 1e-6, "scale {s}: {n:?}");
        }
        assert_eq!(unit_normal(Vec3::ZERO), None);
        assert_eq!(unit_normal(Vec3::new(f32::INFINITY, 0.0, 0.0)), None);
        assert_eq!(unit_normal(Vec3::new(f32::NAN, 1.0, 0.0)), None);
    }

    use super::*;

    /// The builders' split point of a triangle is its box centre: inside the box, not finite when
    /// the coordinates' sum overflows (the builders reject it), inside the box for denormal
    /// coordinates, NaN for a non-finite vertex (so the builders' input check rejects it; the
    /// box alone would hide it).
    #[test]
    fn triangle_center_is_the_box_centre_and_safe() {
        let t = Triangle::new(
            Vec3::ZERO,
            Vec3::new(4.0, 0.0, 0.0),
            Vec3::new(0.0, 2.0, 6.0),
        );
        assert_eq!(t.center(), Vec3::new(2.0, 1.0, 3.0));
        let big = f32::MAX;
        let t = Triangle::new(
            Vec3::splat(big),
            Vec3::splat(big * 0.75),
            Vec3::splat(big * 0.5),
        );
        assert!(!t.center().is_finite());
        let b = Triangle::new(Vec3::splat(-1e38), Vec3::splat(3e38), Vec3::ZERO);
        let c = b.center();
        assert!(c.is_finite() && c.cmpge(b.bounds().min).all() && c.cmple(b.bounds().max).all());
        let d = f32::from_bits(1); // the smallest denormal
        let t = Triangle::new(Vec3::splat(d), Vec3::splat(d), Vec3::splat(d));
        assert_eq!(t.center(), Vec3::splat(d));
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let t = Triangle::new(Vec3::ZERO, Vec3::new(1.0, bad, 0.0), Vec3::Z);
            assert!(t.center().is_nan(), "{bad}");
        }
    }
}
