//! Fitting the metric `rays` ([`crate::bvh::rayfield`], issue 17) to a scene: a sample of the
//! scene's own rays — primary rays along its camera flight, shadow rays to its light and diffuse
//! rays from the primary hits — traced on the CPU to their closest hits in a quick tree (binned
//! SAH), each ray's segment from its origin to its hit (or to where it leaves the scene box) added
//! to the field. Each distribution has total weight 1, so primary, shadow and diffuse rays count
//! equally, as in the ray-set cost ([`crate::measures`]) the fitted tree is judged by.
//!
//! The fitting sample is disjoint from the ray-set cost's measuring sample: its cameras sit at the
//! odd frames of `2·frames` (positions (2k + 1)/(2·frames) along the flight, never the measuring
//! sample's k/4), at another image size, and its diffuse directions come from another base seed.

use std::collections::HashMap;
use std::sync::Mutex;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::bvh::{self, BuildConfig, FieldConfig, Heuristic, RayField, Segment, SplitSearch};
use crate::frame;
use crate::geom::Ray;
use crate::layout::GpuHit;
use crate::rays::{self, HitBuffer, RayKind};
use crate::scene::Scene;
use crate::trace::{trace_closest_all, TraceResult};

/// Base seed of the fitting sample's diffuse directions (not [`frame::DEFAULT_SEED`]).
pub const FIT_SEED: u32 = 0x0F17_5EED;

/// The fitting sample's size and the field's grid.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitConfig {
    /// Camera positions along the flight.
    pub frames: usize,
    /// Primary rays per frame: image width …
    pub width: u32,
    /// … and height.
    pub height: u32,
    /// Base seed of the diffuse directions.
    pub seed: u32,
    /// Grid and prior.
    pub field: FieldConfig,
}

impl FitConfig {
    /// Checks the sample size and the field's values, naming the bad one.
    pub fn check(&self) -> Result<(), String> {
        if self.frames == 0 || self.width == 0 || self.height == 0 {
            return Err(format!(
                "fitted metric: the sample of {} frames of {}x{} rays is empty",
                self.frames, self.width, self.height
            ));
        }
        self.field.check()
    }
}

impl Default for FitConfig {
    /// 8 frames of 64 × 48 (24,576 primary rays, as many shadow and diffuse rays at most).
    fn default() -> Self {
        Self {
            frames: 8,
            width: 64,
            height: 48,
            seed: FIT_SEED,
            field: FieldConfig::default(),
        }
    }
}

/// The segment of `ray` up to its closest hit `r`, or up to beyond the scene box `far` units
/// away when it hits nothing (the field clips it to the box).
fn segment(ray: &Ray, r: &TraceResult, far: f64, w: f64) -> Segment {
    let o = ray.origin.as_dvec3();
    let d = ray.dir.as_dvec3();
    let len = d.length();
    let t_end = if r.hit.t.is_finite() {
        f64::from(r.hit.t).min(f64::from(ray.tmax))
    } else if ray.tmax.is_finite() {
        f64::from(ray.tmax)
    } else if len > 0.0 {
        far / len
    } else {
        0.0
    };
    let t0 = f64::from(ray.tmin).clamp(0.0, t_end);
    Segment {
        a: o + d * t0,
        b: o + d * t_end,
        w,
    }
}

/// The fitted field of `scene` (module docs). Errors when the scene's box is not finite or the
/// configuration is out of range (one line).
pub fn fit(scene: &Scene, cfg: &FitConfig) -> Result<RayField, String> {
    let start = Instant::now();
    cfg.check()?;
    let boxes = scene.boxes();
    let quick = BuildConfig {
        heuristic: Heuristic::Sah,
        split: SplitSearch::Binned {
            bins: bvh::DEFAULT_BINS,
        },
        ..BuildConfig::default()
    };
    let tree = bvh::build(&boxes, &quick)
        .map_err(|e| format!("fitted metric: scene `{}`: {e}", scene.name))?;
    let flat = tree.flatten(&scene.triangles);
    let bounds = scene.bounds();
    let sbox = bvh::Box3::from(bounds);
    let far = 2.0 * sbox.extent().length()
        + scene
            .flight
            .keys
            .iter()
            .map(|k| (k.position.as_dvec3() - 0.5 * (sbox.lo + sbox.hi)).length())
            .fold(0.0, f64::max);
    // Per distribution, the rays and their results (weights set once all are counted).
    let mut sets: [(RayKind, Vec<(Ray, TraceResult)>); 3] = [
        (RayKind::Primary, Vec::new()),
        (RayKind::Shadow, Vec::new()),
        (RayKind::Diffuse, Vec::new()),
    ];
    for f in 0..cfg.frames {
        let camera = scene.camera(2 * f + 1, 2 * cfg.frames);
        let primary = rays::primary(&camera, cfg.width, cfg.height);
        let res = trace_closest_all(&flat, &primary);
        let hits: Vec<GpuHit> = res.iter().map(|r| r.hit).collect();
        let h = HitBuffer::from_hits(&primary, &hits, &scene.triangles);
        let shadow = rays::shadow(&h.as_hits(), &scene.light);
        let diffuse = rays::diffuse(
            &h.as_hits(),
            frame::seed_with(cfg.seed, RayKind::Diffuse, f),
        );
        sets[0].1.extend(primary.into_iter().zip(res));
        for (k, rs) in [(1, shadow), (2, diffuse)] {
            let res = trace_closest_all(&flat, &rs);
            sets[k].1.extend(rs.into_iter().zip(res));
        }
    }
    let mut segs = Vec::new();
    let mut counts = Vec::new();
    for (kind, set) in &sets {
        counts.push(format!("{} {kind}", set.len()));
        let w = 1.0 / set.len().max(1) as f64;
        segs.extend(set.iter().map(|(ray, r)| segment(ray, r, far, w)));
    }
    let mut field = RayField::new(&sbox, &segs, &cfg.field)?;
    field.info.sample = format!(
        "{} frames × {}×{} at the odd frames of {} (seed {:#x}): {} rays, closest hits in a binned SAH tree",
        cfg.frames,
        cfg.width,
        cfg.height,
        2 * cfg.frames,
        cfg.seed,
        counts.join(", ")
    );
    field.info.ms = start.elapsed().as_secs_f64() * 1e3;
    Ok(field)
}

/// The configuration commands fit with ([`process_config`]): the default unless the command line
/// set another (`--fit-cells`, `--fit-prior`, `--fit-frames`, `--fit-size`).
static PROCESS_CONFIG: Mutex<Option<FitConfig>> = Mutex::new(None);

/// Set the configuration every later fit of this process uses, after checking it (one line
/// naming the bad value).
pub fn set_process_config(cfg: FitConfig) -> Result<(), String> {
    cfg.check()?;
    *PROCESS_CONFIG
        .lock()
        .map_err(|_| "fitted metric: configuration lock poisoned".to_string())? = Some(cfg);
    Ok(())
}

/// The configuration fits use in this process ([`set_process_config`], else the default).
pub fn process_config() -> FitConfig {
    PROCESS_CONFIG
        .lock()
        .ok()
        .and_then(|c| *c)
        .unwrap_or_default()
}

/// Fields fitted in this process, by scene name, triangle count, scene box and configuration.
type FieldKey = (String, usize, [u64; 6], String);
static FITTED: Mutex<Option<HashMap<FieldKey, &'static RayField>>> = Mutex::new(None);

/// The field of `scene` under `cfg`, fitted once per process ([`RayField::leak`]) and reused.
pub fn fitted(scene: &Scene, cfg: &FitConfig) -> Result<&'static RayField, String> {
    let b = scene.bounds();
    let bits =
        [b.min.x, b.min.y, b.min.z, b.max.x, b.max.y, b.max.z].map(|x| u64::from(x.to_bits()));
    let key = (
        scene.name.clone(),
        scene.triangles.len(),
        bits,
        format!("{cfg:?}"),
    );
    if let Some(f) = FITTED
        .lock()
        .map_err(|_| "fitted metric: cache poisoned".to_string())?
        .get_or_insert_with(HashMap::new)
        .get(&key)
    {
        return Ok(f);
    }
    let f = fit(scene, cfg)?.leak();
    FITTED
        .lock()
        .map_err(|_| "fitted metric: cache poisoned".to_string())?
        .get_or_insert_with(HashMap::new)
        .insert(key, f);
    Ok(f)
}

/// `cfg` with the fitted field of `scene` when its heuristic is [`Heuristic::Rays`] and it has
/// none yet (fitted with [`process_config`]); otherwise `cfg` as it is.
pub fn with_field(scene: &Scene, cfg: &BuildConfig) -> Result<BuildConfig, String> {
    if cfg.heuristic != Heuristic::Rays || cfg.rays.is_some() {
        return Ok(*cfg);
    }
    Ok(BuildConfig {
        rays: Some(fitted(scene, &process_config())?),
        ..*cfg
    })
}

/// `cfg` with the fitted field of `scene` attached whatever its heuristic, so that its tree's
/// statistics include the cost under the fitted metric.
pub fn priced_by_field(scene: &Scene, cfg: &BuildConfig) -> Result<BuildConfig, String> {
    Ok(BuildConfig {
        rays: Some(match cfg.rays {
            Some(f) => f,
            None => fitted(scene, &process_config())?,
        }),
        ..*cfg
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measures::{measure, RaySample, RaySampleConfig};

    /// The fit is deterministic, its sample is what the docs say, and the fitted tree is a valid
    /// tree whose cost under the fitted metric is no higher than the SAH and SIROH trees'.
    #[test]
    fn the_fitted_metric_builds_valid_trees_it_prefers() {
        let scene = crate::scene::load("room", None, Default::default()).unwrap();
        let cfg = FitConfig {
            frames: 3,
            width: 24,
            height: 16,
            ..FitConfig::default()
        };
        let a = fit(&scene, &cfg).unwrap();
        let b = fit(&scene, &cfg).unwrap();
        assert_eq!(a.info.segments, b.info.segments);
        assert!(a.info.segments > 3 * 24 * 16, "{}", a.info.sample);
        assert!((a.info.weight - 3.0).abs() < 1e-9 || a.info.weight <= 3.0);
        let field = a.leak();
        let boxes = scene.boxes();
        let mut trees = Vec::new();
        for h in [Heuristic::Sah, Heuristic::Siroh, Heuristic::Rays] {
            let c = BuildConfig {
                heuristic: h,
                split: SplitSearch::Sweep,
                rays: Some(field),
                ..BuildConfig::default()
            };
            let t = bvh::build(&boxes, &c).unwrap();
            t.validate(&boxes).unwrap();
            let cost = t.cost(Heuristic::Rays, &c);
            assert!(cost.is_finite() && cost > 0.0);
            assert_eq!(t.stats(&c).rays_cost, Some(cost));
            trees.push((h, cost, t));
        }
        let rays = trees[2].1;
        assert!(
            rays <= trees[0].1 * 1.001 && rays <= trees[1].1 * 1.001,
            "{:?}",
            trees.iter().map(|t| (t.0, t.1)).collect::<Vec<_>>()
        );
        // The fitted tree is measured on the separate ray sample without error.
        let sample = RaySample::new(
            &scene,
            &trees[0].2.flatten(&scene.triangles),
            RaySampleConfig::default(),
        );
        let m = measure(&trees[2].2.flatten(&scene.triangles), &sample, 1.0, 1.0);
        assert!(m.ray_set_cost.is_finite());
        // Without a field the fitted metric is refused, with one line.
        let none = BuildConfig {
            heuristic: Heuristic::Rays,
            ..BuildConfig::default()
        };
        let e = bvh::build(&boxes, &none).unwrap_err().to_string();
        assert!(e.contains("rays"), "{e}");
        // An empty sample is an error.
        assert!(fit(&scene, &FitConfig { frames: 0, ..cfg }).is_err());
    }

    /// A flat scene (a floor, a wall: zero thickness, so the field's grid is thickened): the
    /// fitted tree's cost under the field alone predicts the ray-set cost counted on the separate
    /// sample within 15 %. Shadow and diffuse rays leave the plane and cost only the root's test;
    /// the field charged every box under their origins before, 3× the measured cost.
    #[test]
    fn a_flat_scene_fitted_cost_predicts_its_ray_set_cost() {
        let dir = std::env::temp_dir().join(format!("siroh-fit-flat-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (tag, thin) in [("floor", 1usize), ("wall", 2)] {
            let n = 24;
            let mut text = String::new();
            for i in 0..=n {
                for j in 0..=n {
                    // In-plane jitter: triangles of unequal sizes.
                    let jit = |k: usize| ((k * 7919 % 97) as f32 / 97.0 - 0.5) * 0.3;
                    let u = i as f32 + if i % n == 0 { 0.0 } else { jit(i * 31 + j) };
                    let v = j as f32 + if j % n == 0 { 0.0 } else { jit(j * 17 + i) };
                    let mut p = [0.0f32; 3];
                    p[(thin + 1) % 3] = u;
                    p[(thin + 2) % 3] = v;
                    text += &format!("v {} {} {}\n", p[0], p[1], p[2]);
                }
            }
            for i in 0..n {
                for j in 0..n {
                    let a = i * (n + 1) + j + 1;
                    text += &format!("f {} {} {} {}\n", a, a + n + 1, a + n + 2, a + 1);
                }
            }
            let path = dir.join(format!("{tag}.obj"));
            std::fs::write(&path, text).unwrap();
            let scene = crate::scene::load_mesh_scene(&path, Default::default()).unwrap();
            let mut fc = FitConfig::default();
            fc.field.prior = 0.0;
            let field = fitted(&scene, &fc).unwrap();
            let boxes = scene.boxes();
            let c = BuildConfig {
                heuristic: Heuristic::Rays,
                rays: Some(field),
                ..BuildConfig::default()
            };
            let t = bvh::build(&boxes, &c).unwrap();
            t.validate(&boxes).unwrap();
            let predicted = t.cost(Heuristic::Rays, &c);
            let flat = t.flatten(&scene.triangles);
            let sample = RaySample::new(&scene, &flat, RaySampleConfig::default());
            let m = measure(&flat, &sample, 1.0, 1.0);
            let measured = m.ray_set_cost;
            assert!(
                (predicted / measured - 1.0).abs() < 0.15,
                "{tag}: fitted cost {predicted}, measured ray-set cost {measured}"
            );
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    /// A floor whose relief is just under the minimum scene thickness (its grid thickened, boxes
    /// spanning the thin axis) and the same floor just over it (not thickened): the fitted trees
    /// cost the same under their fields, within 1 % — the field has no jump at the threshold, as
    /// SIROH and the exact metric have none (`interior_metrics_are_continuous_across_the_minimum_thickness`).
    #[test]
    fn the_fitted_cost_is_continuous_across_the_minimum_thickness() {
        let dir = std::env::temp_dir().join(format!("siroh-fit-thin-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let n = 24;
        let t = n as f64 * crate::bvh::MIN_SCENE_THICKNESS_REL;
        let mut cost = Vec::new();
        for (tag, relief) in [("under", 0.9 * t), ("over", 1.1 * t)] {
            let mut text = String::new();
            for i in 0..=n {
                for j in 0..=n {
                    // Every other vertex raised: relief of `relief` over the whole floor.
                    let y = if (i + j) % 2 == 0 { relief as f32 } else { 0.0 };
                    text += &format!("v {i} {y:e} {j}\n");
                }
            }
            for i in 0..n {
                for j in 0..n {
                    let a = i * (n + 1) + j + 1;
                    text += &format!(
                        "f {} {} {}\nf {} {} {}\n",
                        a,
                        a + n + 1,
                        a + n + 2,
                        a,
                        a + n + 2,
                        a + 1
                    );
                }
            }
            let path = dir.join(format!("{tag}.obj"));
            std::fs::write(&path, text).unwrap();
            let scene = crate::scene::load_mesh_scene(&path, Default::default()).unwrap();
            let b = bvh::Box3::from(scene.bounds());
            let widened = b.thickened().extent().y > b.extent().y;
            assert_eq!(widened, tag == "under", "{tag}: thickness {}", b.extent().y);
            let field = fitted(&scene, &FitConfig::default()).unwrap();
            let boxes = scene.boxes();
            let c = BuildConfig {
                heuristic: Heuristic::Rays,
                rays: Some(field),
                ..BuildConfig::default()
            };
            let tree = bvh::build(&boxes, &c).unwrap();
            tree.validate(&boxes).unwrap();
            cost.push(tree.cost(Heuristic::Rays, &c));
        }
        std::fs::remove_dir_all(&dir).ok();
        assert!(
            (cost[0] / cost[1] - 1.0).abs() < 0.01,
            "fitted cost {} just under the minimum thickness, {} just over",
            cost[0],
            cost[1]
        );
    }

    /// The issue-16 property for the fitted metric: its optimized tree is the cheapest under it
    /// among the greedy sweep and binned trees of SAH, SIROH and itself and the optimized SAH and
    /// SIROH trees, on a room and on the Cornell box.
    #[test]
    fn the_optimized_fitted_tree_is_the_cheapest_under_its_metric() {
        for name in ["room", "cornell"] {
            let scene = crate::scene::load(name, None, Default::default()).unwrap();
            let field = fitted(&scene, &FitConfig::default()).unwrap();
            let boxes = scene.boxes();
            let cfg = |h, split, optimize| BuildConfig {
                heuristic: h,
                split,
                optimize,
                rays: Some(field),
                ..BuildConfig::default()
            };
            let ours = bvh::build(&boxes, &cfg(Heuristic::Rays, SplitSearch::Sweep, true)).unwrap();
            ours.validate(&boxes).unwrap();
            let price = cfg(Heuristic::Rays, SplitSearch::Sweep, false);
            let best = ours.cost(Heuristic::Rays, &price);
            for h in [Heuristic::Sah, Heuristic::Siroh, Heuristic::Rays] {
                for split in [SplitSearch::Sweep, SplitSearch::Binned { bins: 16 }] {
                    for optimize in [false, h != Heuristic::Rays] {
                        let t = bvh::build(&boxes, &cfg(h, split, optimize)).unwrap();
                        let c = t.cost(Heuristic::Rays, &price);
                        assert!(
                            best <= c * (1.0 + 1e-12),
                            "{name}: optimized rays {best} > {h} {split} optimize={optimize} {c}"
                        );
                    }
                }
            }
        }
    }
}
