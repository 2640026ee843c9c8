//! Pinhole cameras and closed camera flights: keyframes (position, look-at) joined by a centripetal
//! Catmull–Rom spline (Yuksel, Schaefer & Keyser 2011: no cusps or self-intersections within a
//! segment), with each segment's share of the loop proportional to its chord length so that the
//! camera moves at a roughly even speed.

use glam::Vec3;
use serde::{Deserialize, Serialize};

/// A pinhole camera.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Eye position (world units).
    pub position: Vec3,
    /// Point the camera looks at.
    pub look_at: Vec3,
    /// World up direction (need not be orthogonal to the view direction).
    pub up: Vec3,
    /// Vertical field of view, degrees.
    pub vfov_deg: f32,
}

impl Camera {
    /// Orthonormal camera basis `(forward, right, up)`; right-handed, `up` as close to the world up as
    /// the view direction allows. A degenerate view (look-at on the eye, or looking along `up`) falls
    /// back to a valid basis rather than NaN.
    pub fn basis(&self) -> (Vec3, Vec3, Vec3) {
        let forward = (self.look_at - self.position)
            .try_normalize()
            .unwrap_or(Vec3::NEG_Z);
        let mut right = forward.cross(self.up).try_normalize();
        if right.is_none() {
            right = forward
                .cross(forward.any_orthonormal_vector())
                .try_normalize();
        }
        let right = right.unwrap_or(Vec3::X);
        let up = right.cross(forward);
        (forward, right, up)
    }
}

/// One keyframe of a flight.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Keyframe {
    /// Eye position.
    pub position: Vec3,
    /// Look-at point.
    pub look_at: Vec3,
}

/// A closed camera loop through keyframes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Flight {
    /// Keyframes in flight order; the loop returns from the last to the first.
    pub keys: Vec<Keyframe>,
    /// World up.
    pub up: Vec3,
    /// Vertical field of view, degrees.
    pub vfov_deg: f32,
}

/// Centripetal parameterisation exponent (0.5; 0 would be uniform, 1 chordal).
const ALPHA: f32 = 0.5;

/// Point on the centripetal Catmull–Rom segment from `p1` to `p2` at `s` in [0, 1]
/// (Barry–Goldman pyramidal evaluation).
fn catmull_rom(p0: Vec3, p1: Vec3, p2: Vec3, p3: Vec3, s: f32) -> Vec3 {
    // Knot spacing |Δp|^alpha, floored so that repeated keyframes do not divide by zero.
    let knot = |a: Vec3, b: Vec3| a.distance(b).powf(ALPHA).max(1e-4);
    let t0 = 0.0;
    let t1 = t0 + knot(p0, p1);
    let t2 = t1 + knot(p1, p2);
    let t3 = t2 + knot(p2, p3);
    let t = t1 + (t2 - t1) * s;
    let lerp = |a: Vec3, b: Vec3, ta: f32, tb: f32| {
        a * ((tb - t) / (tb - ta)) + b * ((t - ta) / (tb - ta))
    };
    let a1 = lerp(p0, p1, t0, t1);
    let a2 = lerp(p1, p2, t1, t2);
    let a3 = lerp(p2, p3, t2, t3);
    let b1 = lerp(a1, a2, t0, t2);
    let b2 = lerp(a2, a3, t1, t3);
    lerp(b1, b2, t1, t2)
}

impl Flight {
    /// A flight through `keys` (at least one).
    pub fn new(keys: Vec<Keyframe>, up: Vec3, vfov_deg: f32) -> Self {
        Self { keys, up, vfov_deg }
    }

    /// The camera at loop parameter `u` (any real; taken modulo 1, 0 = first keyframe).
    pub fn at(&self, u: f64) -> Camera {
        let n = self.keys.len();
        let camera = |key: Keyframe| Camera {
            position: key.position,
            look_at: key.look_at,
            up: self.up,
            vfov_deg: self.vfov_deg,
        };
        if n < 2 {
            return camera(self.keys.first().copied().unwrap_or(Keyframe {
                position: Vec3::ZERO,
                look_at: Vec3::NEG_Z,
            }));
        }
        // Segment i runs from key i to key i+1 (mod n); its share of the loop follows its chord length.
        let lengths: Vec<f64> = (0..n)
            .map(|i| {
                let a = self.keys[i].position;
                let b = self.keys[(i + 1) % n].position;
                f64::from(a.distance(b)).max(1e-6)
            })
            .collect();
        let total: f64 = lengths.iter().sum();
        let mut remaining = u.rem_euclid(1.0) * total;
        let mut segment = 0;
        while segment + 1 < n && remaining >= lengths[segment] {
            remaining -= lengths[segment];
            segment += 1;
        }
        let s = (remaining / lengths[segment]).clamp(0.0, 1.0) as f32;
        let key = |k: usize| self.keys[(segment + n + k - 1) % n];
        let (k0, k1, k2, k3) = (key(0), key(1), key(2), key(3));
        Camera {
            position: catmull_rom(k0.position, k1.position, k2.position, k3.position, s),
            look_at: catmull_rom(k0.look_at, k1.look_at, k2.look_at, k3.look_at, s),
            up: self.up,
            vfov_deg: self.vfov_deg,
        }
    }

    /// Frame `k` of `n` evenly spaced over the closed loop; frame `n` is frame 0 again.
    pub fn frame(&self, k: usize, n: usize) -> Camera {
        let n = n.max(1);
        self.at((k % n) as f64 / n as f64)
    }
}
