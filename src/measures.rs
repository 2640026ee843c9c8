//! Measures of a tree beside its cost under each metric (issue 17): the end-point overlap
//! ([`crate::bvh::epo`]) and the **ray-set cost**, the work per ray of a fixed, seeded sample of the
//! scene's own rays counted by the CPU reference traversal ([`crate::trace`]).
//!
//! The sample ([`RaySample`]): the primary rays of [`RaySampleConfig::frames`] frames evenly
//! spaced over the scene's flight at [`RaySampleConfig::width`] × [`RaySampleConfig::height`]
//! pixels (pixel centres of the small image: the whole field of view, coarsely), the shadow and
//! diffuse rays spawned from their closest hits, and as many interior rays (uniform in the scene
//! box, SIROH's assumption), each from the seed of its distribution and frame
//! ([`crate::frame::seed`]), exactly as `siroh validate`/`bench` make them at that size. The
//! secondaries spawn from one reference tree's primary hits, so every tree of a scene is measured
//! on the very same rays (the hits of two trees differ only at equal-t ties anyway). Shadow rays
//! are traced any-hit, the others closest-hit, as the kernels trace them.
//!
//! The cost of a distribution is `C_T·nodes + C_I·tris` per ray (the counters of the module docs of
//! [`crate::trace`]); [`TreeMeasures::ray_set_cost`] is its mean over the scene's own rays: primary,
//! shadow and diffuse (interior rays are reported, not averaged in).

use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::bvh::{epo_flat, Epo};
use crate::frame::{self, FrameSpec};
use crate::geom::Ray;
use crate::layout::{FlatBvh, GpuHit};
use crate::rays::RayKind;
use crate::scene::Scene;
use crate::trace::{trace_all_with, trace_closest_all, Traversal};

/// The distributions of the sample, in order.
pub const SAMPLE_KINDS: [RayKind; 4] = [
    RayKind::Primary,
    RayKind::Shadow,
    RayKind::Diffuse,
    RayKind::Interior,
];

/// The distributions averaged into [`TreeMeasures::ray_set_cost`]: the rays the scene casts.
pub const SCENE_KINDS: [RayKind; 3] = [RayKind::Primary, RayKind::Shadow, RayKind::Diffuse];

/// How large the ray sample is: `frames × width × height` primary rays (and as many interior
/// rays; at most as many shadow and diffuse rays, one per primary hit).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RaySampleConfig {
    /// Frames of the flight (evenly spaced, frame k of `frames`).
    pub frames: usize,
    /// Image width of each frame's primary rays.
    pub width: u32,
    /// Image height.
    pub height: u32,
}

impl Default for RaySampleConfig {
    /// 4 frames of 32 × 32: 4096 primary and interior rays, up to 4096 shadow and diffuse rays.
    fn default() -> Self {
        Self {
            frames: 4,
            width: 32,
            height: 32,
        }
    }
}

/// A scene's fixed ray sample, one set per distribution of [`SAMPLE_KINDS`].
#[derive(Clone, Debug)]
pub struct RaySample {
    /// The size asked for.
    pub config: RaySampleConfig,
    /// The rays, per distribution.
    pub sets: Vec<(RayKind, Vec<Ray>)>,
    /// Time to make them (the reference tree's primary traces included), ms.
    pub ms: f64,
}

impl RaySample {
    /// The sample of `scene`, secondaries spawned from the closest primary hits in `reference`.
    pub fn new(scene: &Scene, reference: &FlatBvh, config: RaySampleConfig) -> RaySample {
        let start = Instant::now();
        let bounds = scene.bounds();
        let mut sets: Vec<(RayKind, Vec<Ray>)> =
            SAMPLE_KINDS.iter().map(|&k| (k, Vec::new())).collect();
        for f in 0..config.frames {
            let spec = FrameSpec {
                frame: f,
                frames: config.frames,
                width: config.width,
                height: config.height,
            };
            let primary = frame::primary(scene, &spec);
            let hits: Vec<GpuHit> = trace_closest_all(reference, &primary)
                .iter()
                .map(|r| r.hit)
                .collect();
            for (k, set) in sets.iter_mut() {
                let fr = frame::generate(*k, scene, &bounds, &spec, &primary, &hits, 1);
                set.extend(fr.rays);
            }
        }
        RaySample {
            config,
            sets,
            ms: start.elapsed().as_secs_f64() * 1e3,
        }
    }
}

/// One distribution of the sample counted in one tree.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RaySetCost {
    /// Distribution.
    pub rays: RayKind,
    /// Rays traced.
    pub ray_count: usize,
    /// Inner nodes visited per ray (NaN, `null` in JSON, when the set has no ray: a flat
    /// scene's shadow and diffuse sets can be empty).
    #[serde(with = "nan_as_null")]
    pub nodes_per_ray: f64,
    /// Triangles tested per ray (NaN when the set has no ray).
    #[serde(with = "nan_as_null")]
    pub tris_per_ray: f64,
    /// `C_T·nodes_per_ray + C_I·tris_per_ray` (NaN when the set has no ray).
    #[serde(with = "nan_as_null")]
    pub cost: f64,
}

/// The mean of `values`, NaN when there is none (not the `-0.0` an empty sum of `f64` gives).
pub(crate) fn mean_or_nan(values: impl IntoIterator<Item = f64>) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for v in values {
        sum += v;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        sum / n as f64
    }
}

/// Serde for an `f64` that is NaN when undefined: written as `null`, and `null` read back as NaN
/// (serde_json writes every non-finite float as `null` but cannot read one into an `f64`).
pub(crate) mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        if x.is_finite() {
            s.serialize_f64(*x)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

/// The measures of one tree beside its metric costs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TreeMeasures {
    /// End-point overlap and its parts.
    pub epo: Epo,
    /// The sample's size.
    pub ray_sample: RaySampleConfig,
    /// The ray-set cost per distribution of [`SAMPLE_KINDS`].
    pub ray_set: Vec<RaySetCost>,
    /// Mean of `cost` over the sets of [`SCENE_KINDS`] that have rays (NaN, `null` in JSON, when
    /// none has).
    #[serde(with = "nan_as_null")]
    pub ray_set_cost: f64,
    /// Time to trace the sample in this tree, ms.
    pub ray_set_ms: f64,
}

impl TreeMeasures {
    /// The ray-set cost of distribution `kind`, if the sample holds rays of it.
    pub fn cost_of(&self, kind: RayKind) -> Option<f64> {
        self.ray_set
            .iter()
            .find(|r| r.rays == kind && r.ray_count > 0)
            .map(|r| r.cost)
    }

    /// One line: EPO, then the ray-set cost per distribution.
    pub fn summary(&self) -> String {
        let per: Vec<String> = self
            .ray_set
            .iter()
            .map(|r| {
                if r.ray_count == 0 {
                    format!("{} n/a (0 rays)", r.rays)
                } else {
                    format!(
                        "{} {:.2} ({:.1} nodes + {:.1} tris)",
                        r.rays, r.cost, r.nodes_per_ray, r.tris_per_ray
                    )
                }
            })
            .collect();
        // The distributions the mean is over: those of SCENE_KINDS with rays.
        let over: Vec<String> = self
            .ray_set
            .iter()
            .filter(|r| SCENE_KINDS.contains(&r.rays) && r.ray_count > 0)
            .map(|r| r.rays.to_string())
            .collect();
        let mean = if over.is_empty() {
            "n/a (no primary, shadow or diffuse ray".to_string()
        } else {
            format!("{:.3} (mean of {}", self.ray_set_cost, over.join(", "))
        };
        let c = self.ray_sample;
        format!(
            "epo {:.4} (inner nodes {:.4}, leaves {:.4} per triangle {:.4}; {:.0} ms)\n\
             ray-set cost {}; {} frames × {}×{}, CPU count, {:.0} ms): {}",
            self.epo.epo,
            self.epo.inner,
            self.epo.leaf,
            self.epo.leaf_tris,
            self.epo.ms,
            mean,
            c.frames,
            c.width,
            c.height,
            self.ray_set_ms,
            per.join(", ")
        )
    }
}

/// The measures of the flattened tree `flat` with node costs `ct`, `ci`, over `sample`.
pub fn measure(flat: &FlatBvh, sample: &RaySample, ct: f64, ci: f64) -> TreeMeasures {
    let epo = epo_flat(flat, ct, ci);
    let start = Instant::now();
    let ray_set: Vec<RaySetCost> = sample
        .sets
        .iter()
        .map(|(kind, rays)| {
            let results = trace_all_with(flat, rays, kind.any_hit(), Traversal::Ordered);
            let nodes = mean_or_nan(results.iter().map(|r| r.nodes_visited as f64));
            let tris = mean_or_nan(results.iter().map(|r| r.tris_tested as f64));
            RaySetCost {
                rays: *kind,
                ray_count: rays.len(),
                nodes_per_ray: nodes,
                tris_per_ray: tris,
                cost: ct * nodes + ci * tris,
            }
        })
        .collect();
    let ray_set_cost = mean_or_nan(
        ray_set
            .iter()
            .filter(|r| SCENE_KINDS.contains(&r.rays) && r.ray_count > 0)
            .map(|r| r.cost),
    );
    TreeMeasures {
        epo,
        ray_sample: sample.config,
        ray_set,
        ray_set_cost,
        ray_set_ms: start.elapsed().as_secs_f64() * 1e3,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::{BuildConfig, Heuristic, SplitSearch};
    use crate::trace::{trace_any, trace_closest};

    fn flat(scene: &Scene, heuristic: Heuristic, split: SplitSearch) -> FlatBvh {
        let boxes = scene.boxes();
        let cfg = BuildConfig {
            heuristic,
            split,
            ..BuildConfig::default()
        };
        crate::bvh::build(&boxes, &cfg)
            .unwrap()
            .flatten(&scene.triangles)
    }

    #[test]
    fn the_sample_is_fixed_and_its_counts_are_the_traversals() {
        let scene = crate::scene::load("room", None, Default::default()).unwrap();
        let sah = flat(&scene, Heuristic::Sah, SplitSearch::Sweep);
        let siroh = flat(&scene, Heuristic::Siroh, SplitSearch::Binned { bins: 16 });
        let cfg = RaySampleConfig {
            frames: 2,
            width: 8,
            height: 6,
        };
        let a = RaySample::new(&scene, &sah, cfg);
        let b = RaySample::new(&scene, &sah, cfg);
        for ((ka, ra), (kb, rb)) in a.sets.iter().zip(&b.sets) {
            assert_eq!(ka, kb);
            assert_eq!(ra.len(), rb.len());
            assert!(ra
                .iter()
                .zip(rb)
                .all(|(x, y)| x.origin == y.origin && x.dir == y.dir));
        }
        let n = |k: RayKind| a.sets.iter().find(|(x, _)| *x == k).unwrap().1.len();
        assert_eq!(n(RayKind::Primary), 96);
        assert_eq!(n(RayKind::Interior), 96);
        assert!(n(RayKind::Shadow) > 0 && n(RayKind::Shadow) <= 96);
        for tree in [&sah, &siroh] {
            let m = measure(tree, &a, 1.5, 0.5);
            assert_eq!(m.ray_set.len(), 4);
            // Recount by hand, ray by ray.
            for r in &m.ray_set {
                let rays = &a.sets.iter().find(|(k, _)| *k == r.rays).unwrap().1;
                let (mut nodes, mut tris) = (0u64, 0u64);
                for ray in rays {
                    let t = if r.rays.any_hit() {
                        trace_any(tree, ray)
                    } else {
                        trace_closest(tree, ray)
                    };
                    nodes += t.nodes_visited as u64;
                    tris += t.tris_tested as u64;
                }
                let len = rays.len() as f64;
                assert_eq!(r.ray_count, rays.len());
                assert!((r.nodes_per_ray - nodes as f64 / len).abs() < 1e-12);
                assert!((r.cost - (1.5 * nodes as f64 + 0.5 * tris as f64) / len).abs() < 1e-9);
            }
            let mean = SCENE_KINDS
                .iter()
                .map(|&k| m.cost_of(k).unwrap())
                .sum::<f64>()
                / 3.0;
            assert!((m.ray_set_cost - mean).abs() < 1e-12);
            assert!(m.epo.epo >= 0.0 && m.epo.total_area > 0.0);
            assert!(m.summary().contains("ray-set cost"));
        }
    }

    /// A distribution without rays (a flat scene's shadow and diffuse sets, all primaries
    /// missing) has no per-ray figures: NaN, `null` in JSON (read back as NaN), "n/a (0 rays)" in
    /// the text, left out of the mean and out of `cost_of` — never the `-0.0` an empty sum gives.
    #[test]
    fn an_empty_ray_set_is_null_not_minus_zero() {
        let scene = crate::scene::load("room", None, Default::default()).unwrap();
        let tree = flat(&scene, Heuristic::Sah, SplitSearch::Sweep);
        let cfg = RaySampleConfig {
            frames: 1,
            width: 8,
            height: 6,
        };
        let mut sample = RaySample::new(&scene, &tree, cfg);
        for (k, rays) in sample.sets.iter_mut() {
            if matches!(k, RayKind::Shadow | RayKind::Diffuse) {
                rays.clear();
            }
        }
        let m = measure(&tree, &sample, 1.0, 1.0);
        let shadow = m
            .ray_set
            .iter()
            .find(|r| r.rays == RayKind::Shadow)
            .unwrap();
        assert_eq!(shadow.ray_count, 0);
        assert!(
            shadow.nodes_per_ray.is_nan() && shadow.tris_per_ray.is_nan() && shadow.cost.is_nan()
        );
        assert_eq!(m.cost_of(RayKind::Shadow), None);
        let primary = m.cost_of(RayKind::Primary).unwrap();
        assert!(primary > 0.0);
        assert_eq!(m.ray_set_cost, primary);
        let text = m.summary();
        assert!(!text.contains("-0.0") && !text.contains("NaN"), "{text}");
        assert!(
            text.contains("shadow n/a (0 rays)") && text.contains("(mean of primary;"),
            "{text}"
        );
        let json = serde_json::to_string(&m).unwrap();
        assert!(!json.contains("-0.0"), "{json}");
        let v: serde_json::Value = serde_json::from_str(&json).unwrap();
        let sets = v["ray_set"].as_array().unwrap();
        let sh = sets.iter().find(|r| r["rays"] == "shadow").unwrap();
        assert!(
            sh["cost"].is_null() && sh["nodes_per_ray"].is_null(),
            "{sh}"
        );
        let back: TreeMeasures = serde_json::from_str(&json).unwrap();
        assert!(back
            .ray_set
            .iter()
            .find(|r| r.rays == RayKind::Shadow)
            .unwrap()
            .cost
            .is_nan());
        assert_eq!(back.ray_set_cost, m.ray_set_cost);
        // None of the scene's distributions has a ray: the mean is NaN too, and says so.
        for (k, rays) in sample.sets.iter_mut() {
            if *k == RayKind::Primary {
                rays.clear();
            }
        }
        let m = measure(&tree, &sample, 1.0, 1.0);
        assert!(m.ray_set_cost.is_nan());
        assert!(m.summary().contains("ray-set cost n/a"), "{}", m.summary());
        assert!(serde_json::to_string(&m)
            .unwrap()
            .contains("\"ray_set_cost\":null"));
    }
}
