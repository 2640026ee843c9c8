//! CPU ray-cast preview of a scene's camera flight, for checking flights by eye before the GPU
//! renderer exists: `cargo run --release --example preview -- SCENE [--frames N] [--pick K,K,...]
//! [--size S] [--out DIR] [--scene-dir DIR]`.
//!
//! Writes one PNG per picked frame (Lambert from the point light with hard shadows, plus a little
//! ambient) and a contact sheet `SCENE.png` of all picked frames side by side, and checks the flight:
//! it prints every place where the camera path (sampled densely) passes through geometry.
//! Acceleration is a uniform grid written here (about two cells per triangle, 3-D DDA of Amanatides &
//! Woo 1987), independent of the crate's BVH.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use glam::{IVec3, Vec3};
use rayon::prelude::*;
use siroh::geom::{Aabb, Ray, Triangle};
use siroh::rays;
use siroh::scene::{self, LoadOptions, Scene};

struct Grid {
    bounds: Aabb,
    res: IVec3,
    cell: Vec3,
    start: Vec<u32>,
    items: Vec<u32>,
}

impl Grid {
    fn new(tris: &[Triangle]) -> Grid {
        let b = tris.iter().fold(Aabb::EMPTY, |b, t| b.union(t.bounds()));
        let pad = b.extent().max_element() * 1e-4 + 1e-6;
        let bounds = Aabb::new(b.min - Vec3::splat(pad), b.max + Vec3::splat(pad));
        let e = bounds.extent();
        let k = (2.0 * tris.len() as f32 / (e.x * e.y * e.z)).cbrt();
        let res = (e * k)
            .ceil()
            .as_ivec3()
            .clamp(IVec3::ONE, IVec3::splat(512));
        let cell = e / res.as_vec3();
        let ncells = (res.x * res.y * res.z) as usize;
        let index = |c: IVec3| (c.x + res.x * (c.y + res.y * c.z)) as usize;
        let cell_of = |p: Vec3| {
            ((p - bounds.min) / cell)
                .floor()
                .as_ivec3()
                .clamp(IVec3::ZERO, res - 1)
        };
        let mut counts = vec![0u32; ncells + 1];
        let each = |f: &mut dyn FnMut(usize, u32)| {
            for (i, t) in tris.iter().enumerate() {
                let tb = t.bounds();
                let (lo, hi) = (cell_of(tb.min), cell_of(tb.max));
                for z in lo.z..=hi.z {
                    for y in lo.y..=hi.y {
                        for x in lo.x..=hi.x {
                            f(index(IVec3::new(x, y, z)), i as u32);
                        }
                    }
                }
            }
        };
        each(&mut |c, _| counts[c + 1] += 1);
        for i in 0..ncells {
            counts[i + 1] += counts[i];
        }
        let mut fill = counts.clone();
        let mut items = vec![0u32; counts[ncells] as usize];
        each(&mut |c, i| {
            items[fill[c] as usize] = i;
            fill[c] += 1;
        });
        Grid {
            bounds,
            res,
            cell,
            start: counts,
            items,
        }
    }

    /// Closest hit (t, triangle) along `ray` within [tmin, tmax].
    fn trace(&self, tris: &[Triangle], ray: &Ray) -> Option<(f32, u32)> {
        let inv = ray.dir.recip();
        let t0 = (self.bounds.min - ray.origin) * inv;
        let t1 = (self.bounds.max - ray.origin) * inv;
        let tenter = t0.min(t1).max_element().max(ray.tmin);
        let texit = t0.max(t1).min_element().min(ray.tmax);
        if tenter > texit || tenter.is_nan() || texit.is_nan() {
            return None;
        }
        let p = ray.origin + ray.dir * tenter;
        let mut c = ((p - self.bounds.min) / self.cell)
            .floor()
            .as_ivec3()
            .clamp(IVec3::ZERO, self.res - 1);
        let step = IVec3::new(
            if ray.dir.x >= 0.0 { 1 } else { -1 },
            if ray.dir.y >= 0.0 { 1 } else { -1 },
            if ray.dir.z >= 0.0 { 1 } else { -1 },
        );
        let next_boundary = |c: IVec3| {
            let b = self.bounds.min + (c + step.max(IVec3::ZERO)).as_vec3() * self.cell;
            (b - ray.origin) * inv
        };
        let mut tnext = next_boundary(c);
        let delta = (self.cell * inv).abs();
        let mut best: Option<(f32, u32)> = None;
        loop {
            let idx = (c.x + self.res.x * (c.y + self.res.y * c.z)) as usize;
            let cell_exit = tnext.min_element().min(texit);
            for &i in &self.items[self.start[idx] as usize..self.start[idx + 1] as usize] {
                if let Some((t, _, _)) = intersect(&tris[i as usize], ray) {
                    if best.is_none_or(|(bt, _)| t < bt) {
                        best = Some((t, i));
                    }
                }
            }
            if let Some((t, _)) = best {
                if t <= cell_exit {
                    return best;
                }
            }
            if cell_exit >= texit {
                return best;
            }
            let axis = if tnext.x <= tnext.y && tnext.x <= tnext.z {
                0
            } else if tnext.y <= tnext.z {
                1
            } else {
                2
            };
            c[axis] += step[axis];
            if c[axis] < 0 || c[axis] >= self.res[axis] {
                return best;
            }
            tnext[axis] += delta[axis];
        }
    }
}

/// Möller–Trumbore, both sides, over `(tmin, tmax]`: `(t, u, v)`, `u`/`v` the weights of v1/v2.
fn intersect(tri: &Triangle, ray: &Ray) -> Option<(f32, f32, f32)> {
    let e1 = tri.v[1] - tri.v[0];
    let e2 = tri.v[2] - tri.v[0];
    let p = ray.dir.cross(e2);
    let det = e1.dot(p);
    if det.abs() < 1e-20 {
        return None;
    }
    let inv = 1.0 / det;
    let s = ray.origin - tri.v[0];
    let u = s.dot(p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = s.cross(e1);
    let v = ray.dir.dot(q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = e2.dot(q) * inv;
    (t > ray.tmin && t <= ray.tmax).then_some((t, u, v))
}

fn render(scene: &Scene, grid: &Grid, k: usize, n: usize, size: u32) -> Vec<u8> {
    let cam = scene.camera(k, n);
    let primary = rays::primary(&cam, size, size);
    let tris = &scene.triangles;
    primary
        .par_iter()
        .flat_map_iter(|ray| {
            let rgb = match grid.trace(tris, ray) {
                None => [40u8, 40, 60],
                Some((_, i)) => {
                    let tri = &tris[i as usize];
                    let mut nrm = tri.normal().normalize_or_zero();
                    if nrm.dot(ray.dir) > 0.0 {
                        nrm = -nrm;
                    }
                    // The point from the barycentrics (on the plane up to its error bound).
                    let (u, v) = intersect(tri, ray).map_or((0.0, 0.0), |h| (h.1, h.2));
                    let [a, b, c] = tri.v;
                    let p = a + (b - a) * u + (c - a) * v;
                    let o = rays::offset_ray_origin(p, rays::hit_point_error(&tri.v, u, v), nrm);
                    let to_l = scene.light.position - o;
                    let dist = to_l.length();
                    let l = to_l / dist;
                    let lit = nrm.dot(l).max(0.0);
                    let shadow = Ray::new(o, l, 0.0, dist * rays::SHADOW_TMAX_FRACTION);
                    let vis = if lit > 0.0 && grid.trace(tris, &shadow).is_none() {
                        1.0
                    } else {
                        0.0
                    };
                    // Tint by object id so that parts are told apart.
                    let h = rays::rng::pcg_hash(scene.object_ids.get(i as usize).unwrap_or(0));
                    let tint = Vec3::new(
                        (h & 255) as f32,
                        ((h >> 8) & 255) as f32,
                        ((h >> 16) & 255) as f32,
                    ) / 255.0
                        * 0.4
                        + 0.6;
                    let c = tint * (0.15 + 0.85 * lit * vis);
                    let g = |x: f32| (x.clamp(0.0, 1.0).powf(1.0 / 2.2) * 255.0) as u8;
                    [g(c.x), g(c.y), g(c.z)]
                }
            };
            rgb.into_iter()
        })
        .collect()
}

/// Floor plan: orthographic view straight down from height `cut` (so ceilings above it vanish),
/// with the flight path in red and the keyframes in yellow. Assumes Y up.
fn plan(scene: &Scene, grid: &Grid, cut: f32, size: u32) -> (u32, u32, Vec<u8>) {
    let b = scene.bounds();
    let e = b.extent();
    let (w, h) = (size, ((size as f32) * e.z / e.x).ceil().max(1.0) as u32);
    let px = |p: Vec3| -> (i64, i64) {
        (
            ((p.x - b.min.x) / e.x * w as f32) as i64,
            ((p.z - b.min.z) / e.z * h as f32) as i64,
        )
    };
    let mut img: Vec<u8> = (0..w * h)
        .into_par_iter()
        .flat_map_iter(|i| {
            let (x, y) = (i % w, i / w);
            let o = Vec3::new(
                b.min.x + (x as f32 + 0.5) / w as f32 * e.x,
                cut,
                b.min.z + (y as f32 + 0.5) / h as f32 * e.z,
            );
            let ray = Ray::new(o, Vec3::NEG_Y, 0.0, f32::INFINITY);
            // Geometry crossing the cut plane near this pixel (walls, pillars) is drawn white.
            let reach = 1.5 * e.x / w as f32;
            let wall = [Vec3::X, Vec3::NEG_X, Vec3::Z, Vec3::NEG_Z]
                .iter()
                .any(|&d| {
                    grid.trace(&scene.triangles, &Ray::new(o, d, 0.0, reach))
                        .is_some()
                });
            let v = if wall {
                255
            } else {
                match grid.trace(&scene.triangles, &ray) {
                    None => 0u8,
                    Some((t, _)) => {
                        (200.0 * (1.0 - (t / (cut - b.min.y).max(1e-6)).clamp(0.0, 1.0)) * 0.8
                            + 30.0) as u8
                    }
                }
            };
            [v, v, v].into_iter()
        })
        .collect();
    let mut dot = |p: Vec3, c: [u8; 3], r: i64| {
        let (cx, cy) = px(p);
        for dy in -r..=r {
            for dx in -r..=r {
                let (x, y) = (cx + dx, cy + dy);
                if x >= 0 && y >= 0 && x < w as i64 && y < h as i64 {
                    let i = ((y as u32 * w + x as u32) * 3) as usize;
                    img[i..i + 3].copy_from_slice(&c);
                }
            }
        }
    };
    for i in 0..400 {
        dot(scene.flight.at(i as f64 / 400.0).position, [255, 0, 0], 0);
    }
    for (i, k) in scene.flight.keys.iter().enumerate() {
        dot(k.position, [255, 255, 0], 2);
        dot(k.look_at, [0, 200, 255], 1);
        let _ = i;
    }
    dot(scene.light.position, [0, 255, 0], 3);
    (w, h, img)
}

fn write_png(path: &Path, w: u32, h: u32, rgb: &[u8]) -> Result<(), Box<dyn std::error::Error>> {
    let mut enc = png::Encoder::new(BufWriter::new(File::create(path)?), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()?.write_image_data(rgb)?;
    Ok(())
}

/// Places where the camera path passes through geometry, as (loop parameter, triangle).
fn flight_collisions(scene: &Scene, grid: &Grid) -> Vec<(f64, u32)> {
    let samples = 2000;
    (0..samples)
        .filter_map(|i| {
            let a = scene.flight.at(i as f64 / samples as f64).position;
            let b = scene.flight.at((i + 1) as f64 / samples as f64).position;
            let d = b - a;
            let len = d.length();
            if len == 0.0 {
                return None;
            }
            let ray = Ray::new(a, d / len, 0.0, len);
            grid.trace(&scene.triangles, &ray)
                .map(|(_, t)| (i as f64 / samples as f64, t))
        })
        .collect()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut spec = None;
    let (mut frames, mut size, mut out, mut scene_dir) = (8usize, 256u32, PathBuf::from("."), None);
    let mut pick: Option<Vec<usize>> = None;
    let mut cut: Option<f32> = None;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{a} needs a value"));
        match a.as_str() {
            "--frames" => frames = value()?.parse()?,
            "--size" => size = value()?.parse()?,
            "--out" => out = PathBuf::from(value()?),
            "--scene-dir" => scene_dir = Some(PathBuf::from(value()?)),
            "--plan" => cut = Some(value()?.parse()?),
            "--pick" => {
                pick = Some(
                    value()?
                        .split(',')
                        .map(str::parse)
                        .collect::<Result<_, _>>()?,
                )
            }
            _ => spec = Some(a.clone()),
        }
    }
    let spec =
        spec.ok_or("usage: preview SCENE [--frames N] [--pick K,..] [--size S] [--out DIR]")?;
    let scene = scene::load(&spec, scene_dir.as_deref(), LoadOptions::default())?;
    let b = scene.bounds();
    println!(
        "{}: {} triangles ({} zero-area dropped), box {:?}..{:?}",
        scene.name,
        scene.triangles.len(),
        scene.stats.zero_area_dropped,
        b.min,
        b.max
    );
    let grid = Grid::new(&scene.triangles);
    for (i, k) in scene.flight.keys.iter().enumerate() {
        let inside = b.contains_box(&Aabb::new(k.position, k.position));
        println!(
            "key {i}: {:?} -> {:?}{}",
            k.position,
            k.look_at,
            if inside { "" } else { "  OUTSIDE BOX" }
        );
    }
    let hits = flight_collisions(&scene, &grid);
    for (u, t) in &hits {
        println!(
            "flight passes through triangle {t} (object {}) at u = {u:.4}",
            scene.object_ids.get(*t as usize).unwrap_or(0)
        );
    }
    if hits.is_empty() {
        println!("flight path clear of geometry");
    }
    if let Some(cut) = cut {
        let (w, h, img) = plan(&scene, &grid, cut, size);
        std::fs::create_dir_all(&out)?;
        write_png(&out.join(format!("{}-plan.png", scene.name)), w, h, &img)?;
        return Ok(());
    }
    let picked = pick.unwrap_or_else(|| (0..frames).collect());
    std::fs::create_dir_all(&out)?;
    // Contact sheet: frames in a near-square grid, left to right, top to bottom.
    let cols = (picked.len() as f64).sqrt().ceil() as usize;
    let rows = picked.len().div_ceil(cols.max(1));
    let row = (size * 3) as usize;
    let sheet_w = size as usize * cols;
    let mut sheet = vec![0u8; sheet_w * 3 * size as usize * rows];
    for (j, &k) in picked.iter().enumerate() {
        let img = render(&scene, &grid, k, frames, size);
        write_png(
            &out.join(format!("{}-{k}.png", scene.name)),
            size,
            size,
            &img,
        )?;
        let (cx, cy) = (j % cols, j / cols);
        for y in 0..size as usize {
            let dst = ((cy * size as usize + y) * sheet_w + cx * size as usize) * 3;
            sheet[dst..dst + row].copy_from_slice(&img[y * row..(y + 1) * row]);
        }
    }
    write_png(
        &out.join(format!("{}.png", scene.name)),
        sheet_w as u32,
        size * rows as u32,
        &sheet,
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_matches_brute_force() {
        let name = std::env::var("PREVIEW_TEST_SCENE").unwrap_or_else(|_| "cornell".into());
        let scene = scene::load(&name, None, LoadOptions::default()).unwrap();
        let grid = Grid::new(&scene.triangles);
        let cam = scene.camera(0, 12);
        let mut bad = 0;
        for ray in rays::primary(&cam, 32, 32) {
            let brute = scene
                .triangles
                .iter()
                .enumerate()
                .filter_map(|(i, t)| intersect(t, &ray).map(|h| (h.0, i as u32)))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let g = grid.trace(&scene.triangles, &ray);
            if brute.map(|b| b.1) != g.map(|g| g.1) {
                bad += 1;
                if bad < 5 {
                    println!("{ray:?}: brute {brute:?} grid {g:?}");
                }
            }
        }
        println!("camera {cam:?}");
        let hits = rays::primary(&cam, 32, 32)
            .iter()
            .filter(|r| grid.trace(&scene.triangles, r).is_some())
            .count();
        println!("hits {hits} of 1024");
        assert_eq!(bad, 0);
    }
}
