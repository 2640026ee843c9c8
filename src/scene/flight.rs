//! Pinhole cameras and closed camera flights: keyframes (position, look-at) joined by a centripetal
//! Catmull–Rom spline (Yuksel, Schaefer & Keyser 2011: no cusps or self-intersections within a
//! segment), with each segment's share of the loop proportional to its chord length so that the
//! camera moves at a roughly even speed.

use glam::{DVec3, Vec3};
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
/// (Barry–Goldman pyramidal evaluation), in f64, each interpolation written `a + (b − a)·w`: the
/// pyramid extrapolates (its weights leave [0, 1]), by up to the ratio of neighbouring knot
/// spacings, and `a·(1 − w) + b·w` in f32 lost hundreds of units of a flight thousands of units
/// long next to a repeated keyframe (a spacing of 1e-4 against 60); `a + (b − a)·w` is exact
/// when `a = b` and its error scales with `|b − a|`, not with the coordinates.
fn catmull_rom(p0: Vec3, p1: Vec3, p2: Vec3, p3: Vec3, s: f32) -> Vec3 {
    let (p0, p1, p2, p3) = (p0.as_dvec3(), p1.as_dvec3(), p2.as_dvec3(), p3.as_dvec3());
    // Knot spacing |Δp|^alpha, floored so that repeated keyframes do not divide by zero.
    let knot = |a: DVec3, b: DVec3| a.distance(b).powf(f64::from(ALPHA)).max(1e-4);
    let t0 = 0.0;
    let t1 = t0 + knot(p0, p1);
    let t2 = t1 + knot(p1, p2);
    let t3 = t2 + knot(p2, p3);
    let t = t1 + (t2 - t1) * f64::from(s);
    let lerp = |a: DVec3, b: DVec3, ta: f64, tb: f64| a + (b - a) * ((t - ta) / (tb - ta));
    let a1 = lerp(p0, p1, t0, t1);
    let a2 = lerp(p1, p2, t1, t2);
    let a3 = lerp(p2, p3, t2, t3);
    let b1 = lerp(a1, a2, t0, t2);
    let b2 = lerp(a2, a3, t1, t3);
    lerp(b1, b2, t1, t2).as_vec3()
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

#[cfg(test)]
mod tests {
    use crate::bvh::{build_triangles, BuildConfig};
    use crate::constants::NO_HIT;
    use crate::frame::{self, FrameSpec};
    use crate::geom::Aabb;
    use crate::scene::{flat_axis, load_mesh_scene, LoadOptions};
    use crate::trace::trace_closest_all;

    /// An OBJ of a grid of `n`×`n` quads spanning [0, 10]² on the two axes other than `thin`,
    /// with coordinate `relief·sin(…)` on `thin`.
    fn grid_obj(tag: &str, thin: usize, relief: f32) -> std::path::PathBuf {
        grid_obj_sized(tag, thin, relief, [10.0, 10.0])
    }

    /// [`grid_obj`] spanning `size[0]` on axis `thin + 1` and `size[1]` on `thin + 2`.
    fn grid_obj_sized(tag: &str, thin: usize, relief: f32, size: [f32; 2]) -> std::path::PathBuf {
        let n = 20;
        let mut text = String::new();
        for i in 0..=n {
            for j in 0..=n {
                let (u, v) = (i as f32 * size[0] / n as f32, j as f32 * size[1] / n as f32);
                let mut p = [0.0f32; 3];
                p[(thin + 1) % 3] = u;
                p[(thin + 2) % 3] = v;
                p[thin] = relief * (u * 1.3).sin() * (v * 0.7).cos();
                text += &format!("v {} {} {}\n", p[0], p[1], p[2]);
            }
        }
        for i in 0..n {
            for j in 0..n {
                let a = i * (n + 1) + j + 1;
                text += &format!("f {} {} {} {}\n", a, a + n + 1, a + n + 2, a + 1);
            }
        }
        let dir = std::env::temp_dir().join(format!("siroh-flight-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("{tag}.obj"));
        std::fs::write(&path, text).unwrap();
        path
    }

    /// A flight thousands of units long with a repeated keyframe (a camera that pauses): every
    /// camera stays on the keys' line, at their height, looking 0.35 ahead and 0.6 down (the f32
    /// spline swung the look-at 100 units off and the height by 1 %).
    #[test]
    fn long_flights_with_repeated_keys_stay_on_course() {
        use super::{Flight, Keyframe};
        use glam::Vec3;
        let k = |x: f32| Keyframe {
            position: Vec3::new(x, 0.5, 0.6),
            look_at: Vec3::new(x + 0.35, 0.5, 0.0),
        };
        let f = Flight::new(
            vec![
                k(1000.0),
                k(5000.0),
                k(9000.0),
                k(9000.0),
                k(5000.0),
                k(1000.0),
            ],
            Vec3::Y,
            60.0,
        );
        for i in 0..64 {
            let c = f.at(f64::from(i) / 64.0);
            let d = c.look_at - c.position;
            assert!(
                (c.position.y - 0.5).abs() < 1e-4
                    && (c.position.z - 0.6).abs() < 1e-4
                    && (d.x - 0.35).abs() < 0.01
                    && (d.z + 0.6).abs() < 1e-4,
                "camera {i}: at {:?}, looking {d:?}",
                c.position
            );
            assert!(
                (999.0..=9001.0).contains(&c.position.x),
                "camera {i}: {:?}",
                c.position
            );
        }
    }

    /// A closed room without a manifest is flown inside at any scale the loader accepts: every
    /// camera within its box and every primary ray hitting it, from 1e-7 to 1e9 units across
    /// (below 1e-3 the cameras were placed for a 1e-3 box, outside the room, and every ray missed).
    #[test]
    fn a_room_of_any_size_is_flown_inside() {
        for k in [-7, -5, -3, -1, 0, 3, 6, 9] {
            let s = 10f32.powi(k);
            let (x, y, z) = (10.0 * s, 3.0 * s, 8.0 * s);
            let v = [
                [0.0, 0.0, 0.0],
                [x, 0.0, 0.0],
                [x, y, 0.0],
                [0.0, y, 0.0],
                [0.0, 0.0, z],
                [x, 0.0, z],
                [x, y, z],
                [0.0, y, z],
            ];
            let mut text: String = v
                .iter()
                .map(|p| format!("v {:e} {:e} {:e}\n", p[0], p[1], p[2]))
                .collect();
            for f in [
                [1, 2, 3, 4],
                [5, 8, 7, 6],
                [1, 5, 6, 2],
                [4, 3, 7, 8],
                [1, 4, 8, 5],
                [2, 6, 7, 3],
            ] {
                text += &format!("f {} {} {} {}\n", f[0], f[1], f[2], f[3]);
            }
            let dir = std::env::temp_dir().join(format!("siroh-flight-{}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            let path = dir.join(format!("room-1e{k}.obj"));
            std::fs::write(&path, text).unwrap();
            let scene = load_mesh_scene(&path, LoadOptions::default())
                .unwrap_or_else(|e| panic!("1e{k}: {e}"));
            let b = scene.bounds();
            let tree = build_triangles(&scene.triangles, &BuildConfig::default())
                .unwrap()
                .flatten(&scene.triangles);
            for f in 0..16 {
                let cam = scene.flight.frame(f, 16);
                let p = cam.position;
                assert!(
                    p.cmpge(b.min).all() && p.cmple(b.max).all(),
                    "1e{k} frame {f}: camera at {p:?} outside {b:?}"
                );
                let spec = FrameSpec {
                    frame: f,
                    frames: 16,
                    width: 8,
                    height: 8,
                };
                let rays = frame::primary(&scene, &spec);
                let hits = trace_closest_all(&tree, &rays)
                    .iter()
                    .filter(|r| r.hit.prim_id != NO_HIT)
                    .count();
                assert_eq!(hits, rays.len(), "1e{k} frame {f}");
            }
        }
    }

    /// A flat scene without a manifest — a floor (thin on Y, the up axis), a wall (thin on Z),
    /// a terrain of 0.5 % relief — is seen from outside its plane: every frame of the default
    /// flight hits it with most primary rays (in its plane the flight saw nothing, or half a
    /// frame of horizon), and the light is off the plane. A box that is not flat keeps the
    /// interior flight.
    #[test]
    fn a_flat_scene_is_seen_from_outside_its_plane() {
        for (tag, thin, relief, size) in [
            ("floor", 1, 0.0, [10.0, 10.0]),
            ("wall", 2, 0.0, [10.0, 10.0]),
            ("terrain", 1, 0.05, [10.0, 10.0]),
            // Strips (flown along): a road 10,000 long and 1 wide, either way round, and a
            // rectangle just past the aspect limit.
            ("road", 2, 0.0, [10_000.0, 1.0]),
            ("road-y", 2, 0.0, [1.0, 10_000.0]),
            ("runway", 1, 0.0, [10.0, 45.0]),
            // Thin on two axes: a line of thin quads 1,000 long, 0.5 wide, 0.2 thick.
            ("line", 2, 0.1, [1_000.0, 0.5]),
        ] {
            let scene = load_mesh_scene(
                &grid_obj_sized(tag, thin, relief, size),
                LoadOptions::default(),
            )
            .unwrap_or_else(|e| panic!("{tag}: {e}"));
            let bounds: Aabb = scene.bounds();
            assert_eq!(flat_axis(&bounds), Some(thin), "{tag}");
            assert!(
                scene.light.position[thin] > bounds.max[thin] + 1.0,
                "{tag}: light {:?} in the plane",
                scene.light.position
            );
            let tree = build_triangles(&scene.triangles, &BuildConfig::default())
                .unwrap()
                .flatten(&scene.triangles);
            for f in 0..16 {
                let spec = FrameSpec {
                    frame: f,
                    frames: 16,
                    width: 16,
                    height: 16,
                };
                let rays = frame::primary(&scene, &spec);
                let hits = trace_closest_all(&tree, &rays)
                    .iter()
                    .filter(|r| r.hit.prim_id != NO_HIT)
                    .count();
                assert!(
                    hits * 2 >= rays.len(),
                    "{tag} frame {f}: {hits} of {} primary rays hit",
                    rays.len()
                );
            }
        }
        // The strip's flight covers its length: cameras from −0.4 to +0.4 of it.
        let scene = load_mesh_scene(
            &grid_obj_sized("road", 2, 0.0, [10_000.0, 1.0]),
            LoadOptions::default(),
        )
        .unwrap();
        let xs: Vec<f32> = (0..16)
            .map(|f| scene.flight.frame(f, 16).position.x)
            .collect();
        let (lo, hi) = xs
            .iter()
            .fold((f32::MAX, f32::MIN), |m, &x| (m.0.min(x), m.1.max(x)));
        assert!(
            lo < 1_500.0 && hi > 8_500.0,
            "cameras along x from {lo} to {hi}"
        );
        // Relief of 20 %: not flat, the interior flight and light.
        let scene = load_mesh_scene(&grid_obj("hills", 1, 2.0), LoadOptions::default()).unwrap();
        assert_eq!(flat_axis(&scene.bounds()), None);
        let b = scene.bounds();
        assert!(scene.light.position.y <= b.max.y && scene.light.position.y >= b.min.y);
    }
}
