//! Seeded random scenes and rays for the tests (no external RNG crate).

use glam::Vec3;

use crate::geom::{Aabb, Ray, Triangle};

/// SplitMix64: small, seeded, good enough for test geometry.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
    pub fn f32(&mut self) -> f32 {
        self.f64() as f32
    }
    pub fn in_box(&mut self, b: &Aabb) -> Vec3 {
        let e = b.max - b.min;
        b.min + Vec3::new(self.f32(), self.f32(), self.f32()) * e
    }
    /// Uniform direction on the unit sphere.
    pub fn dir(&mut self) -> Vec3 {
        let z = 2.0 * self.f64() - 1.0;
        let phi = 2.0 * std::f64::consts::PI * self.f64();
        let s = (1.0 - z * z).max(0.0).sqrt();
        Vec3::new((s * phi.cos()) as f32, (s * phi.sin()) as f32, z as f32)
    }
}

/// `n` random triangles of size about `size` inside `b`.
pub fn random_triangles(rng: &mut Rng, n: usize, b: &Aabb, size: f32) -> Vec<Triangle> {
    (0..n)
        .map(|_| {
            let c = rng.in_box(b);
            let j = |r: &mut Rng| (Vec3::new(r.f32(), r.f32(), r.f32()) - 0.5) * size;
            Triangle::new(c + j(rng), c + j(rng), c + j(rng))
        })
        .collect()
}

/// Rays with origins uniform in `b` (scaled up by `grow` about its centre) and uniform directions.
pub fn interior_rays(rng: &mut Rng, n: usize, b: &Aabb) -> Vec<Ray> {
    (0..n)
        .map(|_| Ray::new(rng.in_box(b), rng.dir(), 0.0, f32::INFINITY))
        .collect()
}

/// Rays from a sphere around `b` aimed at uniform points inside it.
pub fn exterior_rays(rng: &mut Rng, n: usize, b: &Aabb) -> Vec<Ray> {
    let c = b.center();
    let radius = (b.max - b.min).length() * 0.5 * 1.5 + 1e-3;
    (0..n)
        .map(|_| {
            let o = c + rng.dir() * radius;
            let target = rng.in_box(b);
            Ray::new(o, target - o, 0.0, f32::INFINITY)
        })
        .collect()
}

/// `tris` with every vertex scaled by `s` component-wise (a zero component flattens the scene
/// onto a coordinate plane).
pub fn scaled(tris: Vec<Triangle>, s: Vec3) -> Vec<Triangle> {
    tris.into_iter()
        .map(|t| Triangle::new(t.v[0] * s, t.v[1] * s, t.v[2] * s))
        .collect()
}
