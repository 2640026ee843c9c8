//! Built-in procedural scenes, deterministic and needing no files:
//! - `room`: a furnished room of 1,200 triangles (stand-in for the paper's "Scene 6"),
//! - `forest`: a field of trees, grass and rocks of 174,511 triangles with the camera flying
//!   between the trees inside the scene box (stand-in for the Utah "Fairy Forest"),
//! - `cornell`: the Cornell box with its two blocks, from the Cornell Program of Computer Graphics'
//!   measured data, in metres.
//!
//! Randomness comes from [`crate::rays::rng::Stream`] with fixed seeds, so every build is identical.

use std::f32::consts::TAU;

use glam::{Vec2, Vec3};

use super::{Flight, Keyframe, LoadOptions, LoadStats, PointLight, Scene, SceneSource};
use crate::geom::Triangle;
use crate::rays::rng::Stream;

/// Names of the built-in scenes.
pub const BUILTINS: &[&str] = &["room", "forest", "cornell"];

/// Triangle count of `room`.
pub const ROOM_TRIANGLES: usize = 1_200;
/// Triangle count of `forest`.
pub const FOREST_TRIANGLES: usize = 174_511;
/// Triangle count of `cornell`.
pub const CORNELL_TRIANGLES: usize = 30;

/// Largest `forest:N` (triangles): about 4 GB of triangles and tree on the host.
pub const MAX_SIZED_TRIANGLES: u64 = 100_000_000;

/// `forest:N` (N triangles, suffix `k` or `M` allowed: `forest:16M`): the forest tiled on a grid
/// of 40 m tiles (as square as the count allows, row by row), the last tile cut at N triangles, so
/// any size exists; the camera flight and the light are the first tile's. `None` when `name` is
/// not of that form; an error naming the value for a bad or too large N.
pub fn build_sized(name: &str, opts: LoadOptions) -> Option<Result<Scene, String>> {
    let n = name.strip_prefix("forest:")?;
    Some(parse_count(n).and_then(|n| {
        if n == 0 || n > MAX_SIZED_TRIANGLES {
            return Err(format!(
                "{n} triangles: give 1 to {MAX_SIZED_TRIANGLES} (e.g. forest:4M)"
            ));
        }
        let start = std::time::Instant::now();
        let mut s = build("forest", opts).expect("the forest is built in");
        let (tile_tris, tile_ids, tile_normals) =
            (s.triangles.clone(), s.object_ids.clone(), s.normals.clone());
        let objects = s.stats.objects as u32;
        let n = n as usize;
        let tiles = n.div_ceil(tile_tris.len());
        let cols = (tiles as f64).sqrt().ceil() as usize;
        s.triangles.clear();
        s.object_ids.clear();
        if let Some(v) = s.normals.as_mut() {
            v.clear();
        }
        for t in 0..tiles {
            let off = Vec3::new(40.0 * (t % cols) as f32, 0.0, 40.0 * (t / cols) as f32);
            let take = (n - s.triangles.len()).min(tile_tris.len());
            s.triangles.extend(
                tile_tris[..take]
                    .iter()
                    .map(|tr| Triangle::new(tr.v[0] + off, tr.v[1] + off, tr.v[2] + off)),
            );
            s.object_ids
                .extend(tile_ids.iter().take(take).map(|o| o + t as u32 * objects));
            if let (Some(v), Some(tn)) = (s.normals.as_mut(), tile_normals.as_ref()) {
                v.extend_from_slice(&tn[..take]);
            }
        }
        // Objects that contribute a triangle: every object of each full tile, those of the cut
        // one's first triangles (forest:1 has one object, not the tile's).
        let distinct = |take: usize| {
            let mut ids: Vec<u32> = tile_ids.iter().take(take).collect();
            ids.sort_unstable();
            ids.dedup();
            ids.len()
        };
        let last = n - (tiles - 1) * tile_tris.len();
        s.name = name.to_string();
        s.stats = LoadStats {
            triangles_read: s.triangles.len(),
            zero_area_dropped: 0,
            objects: (tiles - 1) * distinct(tile_tris.len()) + distinct(last),
            load_ms: start.elapsed().as_secs_f64() * 1e3,
            ..s.stats
        };
        Ok(s)
    }))
}

/// `N`, `Nk` or `NM` (decimal) as a count.
fn parse_count(s: &str) -> Result<u64, String> {
    let t = s.trim();
    let (digits, mul) = match t.as_bytes().last() {
        Some(b'k' | b'K') => (&t[..t.len() - 1], 1_000u64),
        Some(b'M' | b'm') => (&t[..t.len() - 1], 1_000_000u64),
        _ => (t, 1),
    };
    let bad = || format!("{s:?} is not a triangle count (e.g. 1000000, 500k, 4M)");
    let v: f64 = digits.parse().map_err(|_| bad())?;
    if !(v.is_finite() && v > 0.0) {
        return Err(bad());
    }
    let x = v * mul as f64;
    let n = x.round();
    if n > u64::MAX as f64 / 2.0 {
        return Err(bad());
    }
    // Whole up to the rounding of the decimal (0.1M is 100000.00000000001 in f64).
    if (x - n).abs() > 1e-9 * n.max(1.0) {
        return Err(format!(
            "{s:?} is not a whole number of triangles (e.g. 1000000, 500k, 1.5M)"
        ));
    }
    Ok(n as u64)
}

/// Build the built-in scene `name`, or `None` if there is no such built-in.
pub fn build(name: &str, opts: LoadOptions) -> Option<Scene> {
    let start = std::time::Instant::now();
    let (mesh, light, flight) = match name {
        "room" => room(),
        "forest" => forest(),
        "cornell" => cornell(),
        _ => return None,
    };
    let normals = opts.normals.then(|| {
        mesh.triangles
            .iter()
            .map(|t| [t.unit_normal(); 3])
            .collect()
    });
    let read = mesh.triangles.len() + mesh.dropped;
    Some(Scene {
        name: name.to_string(),
        source: SceneSource::Builtin,
        triangles: mesh.triangles,
        object_ids: mesh.object_ids,
        normals,
        light,
        up: flight.up,
        flight,
        stats: LoadStats {
            triangles_read: read,
            zero_area_dropped: mesh.dropped,
            objects: mesh.next_object as usize,
            load_ms: start.elapsed().as_secs_f64() * 1e3,
            ..LoadStats::default()
        },
    })
}

/// Triangle soup with one object id per part.
#[derive(Default)]
struct Mesh {
    triangles: Vec<Triangle>,
    object_ids: super::ObjectIds,
    next_object: u32,
    dropped: usize,
}

impl Mesh {
    /// Start a new object; following triangles get its id.
    fn object(&mut self) -> &mut Self {
        self.next_object += 1;
        self
    }

    fn tri(&mut self, a: Vec3, b: Vec3, c: Vec3) {
        let t = Triangle::new(a, b, c);
        if t.area() == 0.0 {
            self.dropped += 1;
            return;
        }
        self.triangles.push(t);
        self.object_ids.push(self.next_object.saturating_sub(1));
    }

    /// Quad `a b c d` (in order around its boundary) as two triangles.
    fn quad(&mut self, a: Vec3, b: Vec3, c: Vec3, d: Vec3) {
        self.tri(a, b, c);
        self.tri(a, c, d);
    }

    /// A planar grid of `nu × nv` quads over the parallelogram `origin + s·u + t·v`.
    fn grid(&mut self, origin: Vec3, u: Vec3, v: Vec3, nu: u32, nv: u32) {
        let p = |i: u32, j: u32| origin + u * (i as f32 / nu as f32) + v * (j as f32 / nv as f32);
        for j in 0..nv {
            for i in 0..nu {
                self.quad(p(i, j), p(i + 1, j), p(i + 1, j + 1), p(i, j + 1));
            }
        }
    }

    /// Closed axis-aligned box (12 triangles).
    fn cuboid(&mut self, min: Vec3, max: Vec3) {
        let c = |x: bool, y: bool, z: bool| {
            Vec3::new(
                if x { max.x } else { min.x },
                if y { max.y } else { min.y },
                if z { max.z } else { min.z },
            )
        };
        let (f, t) = (false, true);
        self.quad(c(f, f, f), c(f, t, f), c(t, t, f), c(t, f, f)); // -z
        self.quad(c(f, f, t), c(t, f, t), c(t, t, t), c(f, t, t)); // +z
        self.quad(c(f, f, f), c(f, f, t), c(f, t, t), c(f, t, f)); // -x
        self.quad(c(t, f, f), c(t, t, f), c(t, t, t), c(t, f, t)); // +x
        self.quad(c(f, f, f), c(t, f, f), c(t, f, t), c(f, f, t)); // -y
        self.quad(c(f, t, f), c(f, t, t), c(t, t, t), c(t, t, f)); // +y
    }

    /// Box given by its centre-bottom, size, standing on the floor with a 1 mm gap (so that its
    /// bottom face is not coplanar with the floor).
    fn block(&mut self, x: f32, z: f32, y0: f32, size: Vec3) {
        let min = Vec3::new(x - size.x / 2.0, y0 + 0.001, z - size.z / 2.0);
        self.cuboid(min, min + size);
    }

    /// Open cylinder (side only) of `sides × rings` quads, axis +y from `base`, radius tapering
    /// linearly from `r0` to `r1`.
    fn cylinder(&mut self, base: Vec3, height: f32, r0: f32, r1: f32, sides: u32, rings: u32) {
        let p = |i: u32, j: u32| {
            let a = i as f32 / sides as f32 * TAU;
            let s = j as f32 / rings as f32;
            let r = r0 + (r1 - r0) * s;
            base + Vec3::new(r * a.cos(), height * s, r * a.sin())
        };
        for j in 0..rings {
            for i in 0..sides {
                self.quad(p(i, j), p(i, j + 1), p(i + 1, j + 1), p(i + 1, j));
            }
        }
    }

    /// Cone with a closed base (2·sides triangles), apex `height` above `base`.
    fn cone(&mut self, base: Vec3, height: f32, radius: f32, sides: u32, twist: f32) {
        let apex = base + Vec3::Y * height;
        let p = |i: u32| {
            let a = (i as f32 + twist) / sides as f32 * TAU;
            base + Vec3::new(radius * a.cos(), 0.0, radius * a.sin())
        };
        for i in 0..sides {
            self.tri(p(i), apex, p(i + 1));
            self.tri(p(i + 1), base, p(i));
        }
    }

    /// A jittered octahedron subdivided once (32 triangles): a rock.
    fn rock(&mut self, centre: Vec3, radius: f32, rng: &mut Stream) {
        let axes = [Vec3::X, Vec3::Z, Vec3::NEG_X, Vec3::NEG_Z];
        let mut jitter: Vec<(Vec3, f32)> = Vec::new();
        let mut displaced = |d: Vec3, rng: &mut Stream| -> Vec3 {
            let d = d.normalize();
            if let Some((_, s)) = jitter.iter().find(|(k, _)| k.distance(d) < 1e-5) {
                return centre + d * radius * *s;
            }
            let s = rng.range(0.75, 1.15);
            jitter.push((d, s));
            centre + d * radius * s * Vec3::new(1.0, 0.6, 1.0)
        };
        for (k, &a) in axes.iter().enumerate() {
            let b = axes[(k + 1) % 4];
            for pole in [Vec3::Y, Vec3::NEG_Y * 0.3] {
                let (m_ab, m_ap, m_bp) = ((a + b) * 0.5, (a + pole) * 0.5, (b + pole) * 0.5);
                let faces = [
                    [a, m_ab, m_ap],
                    [m_ab, b, m_bp],
                    [m_ap, m_bp, pole],
                    [m_ab, m_bp, m_ap],
                ];
                for f in faces {
                    let v = [
                        displaced(f[0], rng),
                        displaced(f[1], rng),
                        displaced(f[2], rng),
                    ];
                    self.tri(v[0], v[1], v[2]);
                }
            }
        }
    }
}

/// The furnished room: 6 × 3 × 5 m, with a table and six chairs, a bookshelf with books, a sofa, a
/// cabinet, a floor lamp, a rug, a window frame and a ceiling lamp.
fn room() -> (Mesh, PointLight, Flight) {
    let mut m = Mesh::default();
    let (w, h, d) = (6.0f32, 3.0f32, 5.0f32);
    // Shell: subdivided so that the walls are not just two huge triangles.
    m.object().grid(Vec3::ZERO, Vec3::Z * d, Vec3::X * w, 5, 6); // floor
    m.object().grid(Vec3::Y * h, Vec3::X * w, Vec3::Z * d, 6, 5); // ceiling
    m.object().grid(Vec3::ZERO, Vec3::X * w, Vec3::Y * h, 6, 3); // back wall z = 0
    m.object().grid(Vec3::Z * d, Vec3::Y * h, Vec3::X * w, 3, 6); // front wall z = d
    m.object().grid(Vec3::ZERO, Vec3::Y * h, Vec3::Z * d, 3, 5); // left wall x = 0
    m.object().grid(Vec3::X * w, Vec3::Z * d, Vec3::Y * h, 5, 3); // right wall x = w
                                                                  // Table at the centre.
    let (tx, tz) = (3.0, 2.5);
    m.object().block(tx, tz, 0.72, Vec3::new(1.8, 0.05, 0.9));
    for (sx, sz) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
        m.block(
            tx + sx * 0.8,
            tz + sz * 0.35,
            0.0,
            Vec3::new(0.06, 0.72, 0.06),
        );
    }
    // Six chairs around it, backs away from the table.
    let chairs = [
        (-0.5, -1.0),
        (0.5, -1.0),
        (-0.5, 1.0),
        (0.5, 1.0),
        (-1.0, 0.0),
        (1.0, 0.0),
    ];
    for (cx, cz) in chairs {
        let (x, z) = (tx + cx * (if cz == 0.0 { 1.3 } else { 1.0 }), tz + cz * 0.8);
        m.object().block(x, z, 0.45, Vec3::new(0.45, 0.04, 0.45));
        for (lx, lz) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            m.block(x + lx * 0.2, z + lz * 0.2, 0.0, Vec3::new(0.04, 0.45, 0.04));
        }
        // Back rest on the side away from the table.
        let (bx, bz, size) = if cz == 0.0 {
            (x + cx * 0.21, z, Vec3::new(0.03, 0.5, 0.45))
        } else {
            (x, z + cz * 0.21, Vec3::new(0.45, 0.5, 0.03))
        };
        m.block(bx, bz, 0.49, size);
    }
    // Bookshelf against the back wall: sides, back, five boards, books.
    let (sx0, sx1, sd) = (0.6f32, 2.6f32, 0.35f32);
    m.object()
        .cuboid(Vec3::new(sx0, 0.001, 0.01), Vec3::new(sx0 + 0.03, 2.2, sd));
    m.cuboid(Vec3::new(sx1 - 0.03, 0.001, 0.01), Vec3::new(sx1, 2.2, sd));
    m.cuboid(
        Vec3::new(sx0 + 0.03, 0.001, 0.01),
        Vec3::new(sx1 - 0.03, 2.2, 0.03),
    );
    let mut rng = Stream::new(0x5CE6E);
    for k in 0..5 {
        let y = 0.05 + k as f32 * 0.5;
        m.cuboid(
            Vec3::new(sx0 + 0.03, y, 0.03),
            Vec3::new(sx1 - 0.03, y + 0.03, sd),
        );
        if k == 4 {
            break;
        }
        // Books on this board, left to right, some missing.
        let mut x = sx0 + 0.06;
        while x < sx1 - 0.12 {
            let thick = rng.range(0.03, 0.07);
            if rng.next_f32() < 0.8 {
                let tall = rng.range(0.22, 0.40);
                m.cuboid(
                    Vec3::new(x, y + 0.031, 0.05),
                    Vec3::new(x + thick, y + 0.031 + tall, sd - rng.range(0.0, 0.06)),
                );
            }
            x += thick + 0.005;
            if m.triangles.len() > 860 {
                break;
            }
        }
    }
    // Sofa against the right wall.
    m.object()
        .cuboid(Vec3::new(5.0, 0.001, 1.3), Vec3::new(5.8, 0.42, 3.7));
    m.cuboid(Vec3::new(5.6, 0.42, 1.3), Vec3::new(5.8, 0.9, 3.7));
    m.cuboid(Vec3::new(5.0, 0.42, 1.3), Vec3::new(5.6, 0.62, 1.5));
    m.cuboid(Vec3::new(5.0, 0.42, 3.5), Vec3::new(5.6, 0.62, 3.7));
    // Cabinet in the front-left corner.
    m.object()
        .cuboid(Vec3::new(0.01, 0.001, 4.2), Vec3::new(0.6, 1.1, 4.99));
    // Rug under the table (a thin slab, 2 mm above the floor).
    m.object()
        .cuboid(Vec3::new(1.4, 0.001, 1.3), Vec3::new(4.6, 0.003, 3.7));
    // Floor lamp: stand, pole and a tapered shade.
    m.object()
        .cylinder(Vec3::new(5.4, 0.0, 0.6), 0.03, 0.2, 0.2, 12, 1);
    m.cylinder(Vec3::new(5.4, 0.03, 0.6), 1.5, 0.02, 0.02, 8, 1);
    m.cylinder(Vec3::new(5.4, 1.4, 0.6), 0.3, 0.25, 0.12, 12, 2);
    // Window frame on the left wall.
    m.object()
        .cuboid(Vec3::new(0.01, 1.0, 1.5), Vec3::new(0.06, 1.06, 3.5));
    m.cuboid(Vec3::new(0.01, 2.2, 1.5), Vec3::new(0.06, 2.26, 3.5));
    m.cuboid(Vec3::new(0.01, 1.06, 1.5), Vec3::new(0.06, 2.2, 1.56));
    m.cuboid(Vec3::new(0.01, 1.06, 3.44), Vec3::new(0.06, 2.2, 3.5));
    m.cuboid(Vec3::new(0.01, 1.06, 2.47), Vec3::new(0.06, 2.2, 2.53));
    // Ceiling lamp above the table.
    m.object().cone(Vec3::new(tx, 2.6, tz), 0.35, 0.3, 16, 0.0);
    m.cylinder(Vec3::new(tx, 2.95, tz), 0.049, 0.01, 0.01, 6, 1);

    let light = PointLight {
        position: Vec3::new(tx, 2.5, tz),
        intensity: 1.0,
    };
    let keys = [
        ([1.0, 1.6, 1.0], [3.0, 0.8, 2.5]),
        ([3.0, 1.8, 0.9], [1.6, 1.2, 0.2]),
        ([5.0, 1.6, 1.0], [3.0, 0.8, 2.5]),
        ([5.0, 1.7, 4.0], [5.3, 0.7, 2.5]),
        ([3.0, 2.0, 4.3], [3.0, 0.7, 2.5]),
        ([1.0, 1.6, 4.0], [0.2, 1.6, 2.5]),
    ];
    (m, light, flight(&keys, 65.0))
}

fn flight(keys: &[([f32; 3], [f32; 3])], vfov_deg: f32) -> Flight {
    let keys = keys
        .iter()
        .map(|(p, l)| Keyframe {
            position: Vec3::from(*p),
            look_at: Vec3::from(*l),
        })
        .collect();
    Flight::new(keys, Vec3::Y, vfov_deg)
}

/// Forest ground height at `(x, z)`: gentle hills, ±0.35 m.
fn ground_height(x: f32, z: f32) -> f32 {
    0.2 * (0.21 * x).sin() * (0.17 * z).cos() + 0.15 * (0.09 * x + 0.13 * z).sin()
}

/// The forest's camera path (closed), as a function of the loop parameter in [0, 1).
fn forest_path(u: f32) -> Vec2 {
    let a = u * TAU;
    Vec2::new(
        12.0 * a.cos() + 2.0 * (2.0 * a).sin(),
        9.0 * a.sin() + 1.5 * (3.0 * a).cos(),
    )
}

/// The forest: 40 × 40 m of hilly ground, trees (tapered trunk and three stacked cones) kept clear of
/// the camera path, rocks, and grass blades everywhere.
fn forest() -> (Mesh, PointLight, Flight) {
    let mut m = Mesh::default();
    let half = 20.0f32;
    let n = 80u32;
    // Ground: a height field grid.
    m.object();
    let g = |i: u32, j: u32| {
        let x = -half + 2.0 * half * i as f32 / n as f32;
        let z = -half + 2.0 * half * j as f32 / n as f32;
        Vec3::new(x, ground_height(x, z), z)
    };
    for j in 0..n {
        for i in 0..n {
            m.quad(g(i, j), g(i, j + 1), g(i + 1, j + 1), g(i + 1, j));
        }
    }
    let path: Vec<Vec2> = (0..256).map(|k| forest_path(k as f32 / 256.0)).collect();
    let clearance = |p: Vec2| {
        path.iter()
            .map(|q| q.distance(p))
            .fold(f32::INFINITY, f32::min)
    };

    // Trees: rejection-sampled positions, 3.2 m clear of the path, 1.8 m apart.
    let mut rng = Stream::new(0xF0_2E57);
    let mut trees: Vec<Vec2> = Vec::new();
    let mut attempts = 0;
    while trees.len() < 260 && attempts < 100_000 {
        attempts += 1;
        let p = Vec2::new(
            rng.range(-half + 0.5, half - 0.5),
            rng.range(-half + 0.5, half - 0.5),
        );
        if clearance(p) < 3.2 || trees.iter().any(|q| q.distance(p) < 1.8) {
            continue;
        }
        trees.push(p);
    }
    for p in &trees {
        let base = Vec3::new(p.x, ground_height(p.x, p.y) - 0.05, p.y);
        let trunk_h = rng.range(2.0, 4.0);
        let r = rng.range(0.12, 0.25);
        m.object().cylinder(base, trunk_h + 0.5, r, r * 0.6, 8, 4);
        let crown = rng.range(1.4, 2.2);
        let twist = rng.next_f32();
        for k in 0..3 {
            let y = base.y + trunk_h * (0.55 + 0.22 * k as f32);
            let radius = crown * (1.0 - 0.25 * k as f32);
            m.cone(
                Vec3::new(base.x, y, base.z),
                radius * 1.6,
                radius,
                12,
                twist + k as f32 * 0.5,
            );
        }
    }
    // Rocks.
    for _ in 0..60 {
        let (x, z) = (
            rng.range(-half + 1.0, half - 1.0),
            rng.range(-half + 1.0, half - 1.0),
        );
        let radius = rng.range(0.2, 0.7);
        m.object()
            .rock(Vec3::new(x, ground_height(x, z), z), radius, &mut rng);
    }
    // Grass: blades of a quad and a tip (3 triangles), leaning randomly, 25–60 cm tall.
    m.object();
    let target = FOREST_TRIANGLES;
    while m.triangles.len() + 3 <= target {
        let (x, z) = (rng.range(-half, half), rng.range(-half, half));
        let y = ground_height(x, z) - 0.02;
        let a = rng.next_f32() * TAU;
        let (side, lean) = (
            Vec3::new(a.cos(), 0.0, a.sin()) * 0.015,
            Vec3::new(-a.sin(), 0.0, a.cos()),
        );
        let tall = rng.range(0.25, 0.6);
        let bend = lean * rng.range(0.0, 0.25) * tall;
        let root = Vec3::new(x, y, z);
        let mid = root + Vec3::Y * (tall * 0.6) + bend * 0.4;
        let tip = root + Vec3::Y * tall + bend;
        m.quad(root - side, root + side, mid + side * 0.7, mid - side * 0.7);
        m.tri(mid - side * 0.7, mid + side * 0.7, tip);
    }
    let light = PointLight {
        position: Vec3::new(6.0, 30.0, 4.0),
        intensity: 1.0,
    };
    // Keyframes along the cleared path, eye 1.7–2.5 m above the ground, looking ahead and slightly in.
    let keys: Vec<Keyframe> = (0..12)
        .map(|k| {
            let u = k as f32 / 12.0;
            let p = forest_path(u);
            let ahead = forest_path(u + 0.04);
            let eye_h = 1.7 + 0.8 * (u * 2.0 * TAU).sin().abs();
            Keyframe {
                position: Vec3::new(p.x, ground_height(p.x, p.y) + eye_h, p.y),
                look_at: Vec3::new(ahead.x, ground_height(ahead.x, ahead.y) + 1.5, ahead.y),
            }
        })
        .collect();
    (m, light, Flight::new(keys, Vec3::Y, 60.0))
}

/// The Cornell box (Cornell University Program of Computer Graphics' measured geometry, mm → m),
/// without the area light's quad (the scene's light is a point just below it).
fn cornell() -> (Mesh, PointLight, Flight) {
    let mut m = Mesh::default();
    let p = |x: f32, y: f32, z: f32| Vec3::new(x, y, z) * 0.001;
    let quads: [[Vec3; 4]; 5] = [
        [
            p(552.8, 0.0, 0.0),
            p(0.0, 0.0, 0.0),
            p(0.0, 0.0, 559.2),
            p(549.6, 0.0, 559.2),
        ], // floor
        [
            p(556.0, 548.8, 0.0),
            p(556.0, 548.8, 559.2),
            p(0.0, 548.8, 559.2),
            p(0.0, 548.8, 0.0),
        ], // ceiling
        [
            p(549.6, 0.0, 559.2),
            p(0.0, 0.0, 559.2),
            p(0.0, 548.8, 559.2),
            p(556.0, 548.8, 559.2),
        ], // back
        [
            p(0.0, 0.0, 559.2),
            p(0.0, 0.0, 0.0),
            p(0.0, 548.8, 0.0),
            p(0.0, 548.8, 559.2),
        ], // right (green)
        [
            p(552.8, 0.0, 0.0),
            p(549.6, 0.0, 559.2),
            p(556.0, 548.8, 559.2),
            p(556.0, 548.8, 0.0),
        ], // left (red)
    ];
    for q in quads {
        m.object().quad(q[0], q[1], q[2], q[3]);
    }
    let short_block = [
        [
            p(130.0, 165.0, 65.0),
            p(82.0, 165.0, 225.0),
            p(240.0, 165.0, 272.0),
            p(290.0, 165.0, 114.0),
        ],
        [
            p(290.0, 0.0, 114.0),
            p(290.0, 165.0, 114.0),
            p(240.0, 165.0, 272.0),
            p(240.0, 0.0, 272.0),
        ],
        [
            p(130.0, 0.0, 65.0),
            p(130.0, 165.0, 65.0),
            p(290.0, 165.0, 114.0),
            p(290.0, 0.0, 114.0),
        ],
        [
            p(82.0, 0.0, 225.0),
            p(82.0, 165.0, 225.0),
            p(130.0, 165.0, 65.0),
            p(130.0, 0.0, 65.0),
        ],
        [
            p(240.0, 0.0, 272.0),
            p(240.0, 165.0, 272.0),
            p(82.0, 165.0, 225.0),
            p(82.0, 0.0, 225.0),
        ],
    ];
    let tall_block = [
        [
            p(423.0, 330.0, 247.0),
            p(265.0, 330.0, 296.0),
            p(314.0, 330.0, 456.0),
            p(472.0, 330.0, 406.0),
        ],
        [
            p(423.0, 0.0, 247.0),
            p(423.0, 330.0, 247.0),
            p(472.0, 330.0, 406.0),
            p(472.0, 0.0, 406.0),
        ],
        [
            p(472.0, 0.0, 406.0),
            p(472.0, 330.0, 406.0),
            p(314.0, 330.0, 456.0),
            p(314.0, 0.0, 456.0),
        ],
        [
            p(314.0, 0.0, 456.0),
            p(314.0, 330.0, 456.0),
            p(265.0, 330.0, 296.0),
            p(265.0, 0.0, 296.0),
        ],
        [
            p(265.0, 0.0, 296.0),
            p(265.0, 330.0, 296.0),
            p(423.0, 330.0, 247.0),
            p(423.0, 0.0, 247.0),
        ],
    ];
    for block in [short_block, tall_block] {
        m.object();
        for q in block {
            m.quad(q[0], q[1], q[2], q[3]);
        }
    }
    let light = PointLight {
        position: p(278.0, 540.0, 279.5),
        intensity: 1.0,
    };
    // Inside the box, above the blocks (the tall one is 0.33 m high), circling and looking down.
    let keys = [
        ([0.278, 0.42, 0.02], [0.278, 0.20, 0.45]),
        ([0.50, 0.44, 0.10], [0.25, 0.15, 0.35]),
        ([0.45, 0.46, 0.50], [0.20, 0.10, 0.15]),
        ([0.08, 0.44, 0.45], [0.35, 0.15, 0.25]),
        ([0.06, 0.42, 0.10], [0.30, 0.15, 0.35]),
    ];
    (m, light, flight(&keys, 60.0))
}

/// A room whose floor and one wall are large triangles lying near a coordinate plane — the failure
/// class of secondary rays re-hitting their own surface (issue 12): a floor of strips of two
/// triangles each at `y ≈ floor_y` (irregular vertex coordinates, each vertex lowered by up to
/// `uneven`), a wall of large triangles at `x ≈ wall_x` just above it, a far wall and a ceiling,
/// and small boxes resting on the floor (their bottoms sunk slightly into it, so they share leaves
/// with the floor triangles). Everything is placed in `[0, extent]` horizontally, then translated by
/// `offset`. Deterministic from `seed`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FloorRoom {
    /// Horizontal size of the floor (world units); strips are `extent / 12 … extent / 5` wide.
    pub extent: f32,
    /// Height of the floor plane before `offset` (e.g. −0.0602 or 0).
    pub floor_y: f32,
    /// Largest amount a floor vertex is lowered below `floor_y` (0: an exactly flat floor).
    pub uneven: f32,
    /// x of the wall plane before `offset` (e.g. 0.0417: just off the coordinate plane).
    pub wall_x: f32,
    /// Small boxes resting on the floor.
    pub boxes: u32,
    /// Translation of the whole room.
    pub offset: Vec3,
    /// Random seed.
    pub seed: u32,
}

impl Default for FloorRoom {
    /// The room of issue 12: a 750-unit floor just below y = 0 (y = −0.0602 − [0, 0.002]), a wall
    /// at x = 0.0417, 60 boxes, at the origin.
    fn default() -> Self {
        FloorRoom {
            extent: 750.0,
            floor_y: -0.0602,
            uneven: 0.002,
            wall_x: 0.0417,
            boxes: 60,
            offset: Vec3::ZERO,
            seed: 12,
        }
    }
}

/// Which part of a [`FloorRoom`] a triangle belongs to (its object id).
pub mod floor_room_part {
    /// The floor strips.
    pub const FLOOR: u32 = 0;
    /// The wall near the coordinate plane x = 0.
    pub const WALL: u32 = 1;
    /// The far wall and the ceiling.
    pub const SHELL: u32 = 2;
    /// Boxes resting on the floor (ids 3, 4, …).
    pub const FIRST_BOX: u32 = 3;
}

/// Build the [`FloorRoom`] as a scene (object ids: [`floor_room_part`]), with a light under the
/// ceiling and a flight through the room looking down at the floor.
pub fn floor_room(spec: &FloorRoom) -> Scene {
    let start = std::time::Instant::now();
    let mut rng = Stream::new(spec.seed);
    let mut m = Mesh::default();
    let e = spec.extent;
    let height = 0.25 * e;
    let o = spec.offset;
    let depth_z = |rng: &mut Stream| e * (0.97 + 0.03 * rng.next_f32());
    // Floor: strips along z between irregular x boundaries, from before the wall to the far side.
    let mut xs = vec![spec.wall_x - e * (0.02 + 0.03 * rng.next_f32())];
    while *xs.last().unwrap_or(&0.0) < e {
        let w = e * (1.0 / 12.0 + (1.0 / 5.0 - 1.0 / 12.0) * rng.next_f32());
        xs.push(xs.last().copied().unwrap_or(0.0) + w);
    }
    let z0 = -e * 0.013 * (1.0 + rng.next_f32());
    let y = |rng: &mut Stream| spec.floor_y - spec.uneven * rng.next_f32();
    let mut near: Vec<Vec3> = Vec::new();
    let mut far: Vec<Vec3> = Vec::new();
    for &x in &xs {
        near.push(Vec3::new(x, y(&mut rng), z0));
        far.push(Vec3::new(x, y(&mut rng), z0 + depth_z(&mut rng)));
    }
    m.object(); // FLOOR
    for k in 0..xs.len() - 1 {
        let (a, b, c, d) = (near[k], near[k + 1], far[k + 1], far[k]);
        // Alternate the diagonal, as exporters do.
        if k % 2 == 0 {
            m.quad(a + o, d + o, c + o, b + o);
        } else {
            m.tri(a + o, d + o, b + o);
            m.tri(b + o, d + o, c + o);
        }
    }
    // The wall at x ≈ wall_x: six large triangles from 1/1000 of the extent above the floor to 2 %
    // below the ceiling, so that its corners do not lie on another surface (a ray spawned at a
    // point shared by two surfaces may go either way: see `trace::brute`'s ambiguous rays).
    let base = spec.floor_y - spec.uneven - 0.01;
    let (wall_lo, wall_hi) = (spec.floor_y + 1e-3 * e, 0.98 * height);
    let zs = [z0, z0 + 0.31 * e, z0 + e * 0.67, z0 + e];
    m.object(); // WALL
                // Panels share their edge vertices (jittered once per edge), so the wall is watertight.
    let edges: Vec<[Vec3; 2]> = zs
        .iter()
        .map(|&z| {
            let mut jitter = || spec.wall_x + 1e-3 * (rng.next_f32() - 0.5);
            [
                Vec3::new(jitter(), wall_lo, z),
                Vec3::new(jitter(), wall_hi, z),
            ]
        })
        .collect();
    for k in 0..edges.len() - 1 {
        let ([p0, p3], [p1, p2]) = (edges[k], edges[k + 1]);
        m.quad(p0 + o, p1 + o, p2 + o, p3 + o);
    }
    // Far wall (z = z0 + e) and ceiling: a closed-ish room so most rays end on something.
    m.object(); // SHELL
    let x_end = *xs.last().unwrap_or(&e);
    let zf = z0 + e * 1.001;
    m.quad(
        Vec3::new(xs[0], base, zf) + o,
        Vec3::new(x_end, base, zf) + o,
        Vec3::new(x_end, height, zf) + o,
        Vec3::new(xs[0], height, zf) + o,
    );
    m.quad(
        Vec3::new(xs[0], height, z0) + o,
        Vec3::new(xs[0], height, zf) + o,
        Vec3::new(x_end, height, zf) + o,
        Vec3::new(x_end, height, z0) + o,
    );
    // Boxes resting on the floor, sunk by up to `uneven` + 1/1000 of their height.
    for _ in 0..spec.boxes {
        let size = Vec3::new(
            e * (0.004 + 0.02 * rng.next_f32()),
            e * (0.004 + 0.03 * rng.next_f32()),
            e * (0.004 + 0.02 * rng.next_f32()),
        );
        let x = spec.wall_x + e * (0.05 + 0.85 * rng.next_f32());
        let z = z0 + e * (0.05 + 0.85 * rng.next_f32());
        let y0 = spec.floor_y - spec.uneven - 0.001 * size.y;
        m.object();
        let min = Vec3::new(x, y0, z);
        m.cuboid(min + o, min + size + o);
    }
    let c = Vec3::new(0.5 * e, 0.0, 0.5 * e) + o;
    let light = PointLight {
        position: c + Vec3::new(0.1 * e, 0.8 * height, 0.05 * e),
        intensity: 1.0,
    };
    let keys = (0..6)
        .map(|i| {
            let phi = i as f32 / 6.0 * TAU;
            let eye = c + Vec3::new(0.3 * e * phi.cos(), 0.4 * height, 0.3 * e * phi.sin());
            Keyframe {
                position: eye,
                look_at: c + Vec3::new(-0.1 * e * phi.cos(), 0.0, -0.1 * e * phi.sin()),
            }
        })
        .collect();
    let read = m.triangles.len() + m.dropped;
    Scene {
        name: format!("floor-room-{}", spec.extent),
        source: SceneSource::Builtin,
        triangles: m.triangles,
        object_ids: m.object_ids,
        normals: None,
        light,
        up: Vec3::Y,
        flight: Flight::new(keys, Vec3::Y, 60.0),
        stats: LoadStats {
            triangles_read: read,
            zero_area_dropped: m.dropped,
            objects: m.next_object as usize,
            load_ms: start.elapsed().as_secs_f64() * 1e3,
            ..LoadStats::default()
        },
    }
}
