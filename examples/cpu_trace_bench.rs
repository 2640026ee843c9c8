//! CPU reference traversal speed on a scene's flight: primary and diffuse rays (and interior),
//! Mrays/s (median, min, max of 5 timed runs after a warm-up, all threads) beside nodes and
//! triangles per ray.
//!
//!     SIROH_SCENE_DIR=../shared/scenes cargo run --release --example cpu_trace_bench -- sibenik

use std::time::Instant;

use siroh::bvh::{build_triangles, BuildConfig, Heuristic, SplitSearch};
use siroh::frame::{self, FrameSpec};
use siroh::layout::GpuHit;
use siroh::rays::RayKind;
use siroh::trace::trace_closest_all;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let name = std::env::args().nth(1).unwrap_or_else(|| "sibenik".into());
    let scene = siroh::scene::load(&name, None, Default::default())?;
    let bounds = scene.bounds();
    println!(
        "{}: {} triangles, {} threads",
        scene.name,
        scene.triangles.len(),
        rayon::current_num_threads()
    );
    for h in [Heuristic::Sah, Heuristic::Siroh] {
        let cfg = BuildConfig {
            heuristic: h,
            split: SplitSearch::Sweep,
            ..Default::default()
        };
        let flat = build_triangles(&scene.triangles, &cfg)?.flatten(&scene.triangles);
        let spec = FrameSpec {
            frame: 0,
            frames: 16,
            width: 512,
            height: 512,
        };
        let primary = frame::primary(&scene, &spec);
        let hits: Vec<GpuHit> = trace_closest_all(&flat, &primary)
            .iter()
            .map(|r| r.hit)
            .collect();
        for kind in [RayKind::Primary, RayKind::Diffuse, RayKind::Interior] {
            let rays = frame::generate(kind, &scene, &bounds, &spec, &primary, &hits, 1).rays;
            let warm = trace_closest_all(&flat, &rays);
            let mut mrays: Vec<f64> = (0..5)
                .map(|_| {
                    let t = Instant::now();
                    std::hint::black_box(trace_closest_all(&flat, &rays));
                    rays.len() as f64 / t.elapsed().as_secs_f64() / 1e6
                })
                .collect();
            mrays.sort_by(f64::total_cmp);
            let n = warm.len().max(1) as f64;
            let nodes = warm.iter().map(|r| r.nodes_visited as f64).sum::<f64>() / n;
            let tris = warm.iter().map(|r| r.tris_tested as f64).sum::<f64>() / n;
            println!(
                "  {:>5} sweep {:<8} {:>7} rays: {:.2} Mrays/s (min {:.2}, max {:.2}), {nodes:.2} nodes/ray, {tris:.2} tris/ray",
                h.name(),
                kind.name(),
                rays.len(),
                mrays[2],
                mrays[0],
                mrays[4]
            );
        }
    }
    Ok(())
}
