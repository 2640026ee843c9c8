//! How the fitted metric `rays` (issue 17) was tuned: for each scene, the SAH and SIROH trees and
//! the fitted metric's trees over a grid of field sizes and prior weights, each measured by the
//! ray-set cost (the scene's own primary, shadow and diffuse rays, counted by the CPU reference on
//! the measuring sample, which is disjoint from the fitting sample).
//!
//!     SIROH_SCENE_DIR=../shared/scenes cargo run --release --example fit_tune -- \
//!         [--split sweep|binned] [--cells N,N,..] [--prior B,B,..] [--frames N] [--size WxH] [--optimize] [--effort full|fast|single] [--lookahead N] SCENE ...
//!
//! `--lookahead N` builds every tree (SAH, SIROH and fitted) with `BuildConfig::lookahead`.
//! Prints one line per tree: build time, the ray-set cost per distribution and its mean, and the
//! mean's ratio to the better of the SAH and SIROH trees (the target: ≤ 0.95).

use std::time::Instant;

use siroh::bvh::{self, BuildConfig, FieldConfig, Heuristic, SplitSearch};
use siroh::fit::{fit, FitConfig};
use siroh::measures::{measure, RaySample, RaySampleConfig, TreeMeasures};

fn list<T: std::str::FromStr>(s: &str) -> Vec<T> {
    s.split(',')
        .map(|x| {
            x.trim()
                .parse()
                .unwrap_or_else(|_| panic!("bad list item {x:?}"))
        })
        .collect()
}

fn line(m: &TreeMeasures) -> String {
    m.ray_set
        .iter()
        .map(|r| format!("{} {:.2}", r.rays, r.cost))
        .collect::<Vec<_>>()
        .join("  ")
}

fn main() {
    let mut split = SplitSearch::Sweep;
    let mut cells = vec![FieldConfig::default().cells];
    let mut priors = vec![FieldConfig::default().prior];
    let mut frames = FitConfig::default().frames;
    let (mut width, mut height) = (FitConfig::default().width, FitConfig::default().height);
    let mut optimize = false;
    let mut effort = bvh::Effort::Full;
    let mut lookahead = 0;
    let mut scenes = Vec::new();
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        match a.as_str() {
            "--split" => split = it.next().expect("--split needs a value").parse().unwrap(),
            "--cells" => cells = list(&it.next().expect("--cells needs a list")),
            "--prior" => priors = list(&it.next().expect("--prior needs a list")),
            "--frames" => frames = it.next().expect("--frames needs N").parse().unwrap(),
            "--optimize" => optimize = true,
            "--effort" => {
                optimize = true;
                effort = match it
                    .next()
                    .expect("--effort needs full, fast or single")
                    .as_str()
                {
                    "full" => bvh::Effort::Full,
                    "fast" => bvh::Effort::Fast,
                    "single" => bvh::Effort::Single,
                    e => panic!("unknown effort {e}"),
                };
            }
            "--lookahead" => lookahead = it.next().expect("--lookahead needs N").parse().unwrap(),
            "--size" => {
                let v = it.next().expect("--size needs WxH");
                let (w, h) = v.split_once('x').expect("--size WxH");
                (width, height) = (w.parse().unwrap(), h.parse().unwrap());
            }
            s if s.starts_with("--") => panic!("unknown option {s}"),
            s => scenes.push(s.to_string()),
        }
    }
    if scenes.is_empty() {
        scenes = vec!["sibenik".into(), "sponza".into()];
    }
    for name in &scenes {
        let scene = siroh::scene::load(name, None, Default::default())
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        let boxes = scene.boxes();
        let base = BuildConfig {
            split,
            optimize,
            optimize_effort: effort,
            lookahead,
            ..BuildConfig::default()
        };
        let mut sample = None;
        let mut best = f64::INFINITY;
        for h in [Heuristic::Sah, Heuristic::Siroh] {
            let c = BuildConfig {
                heuristic: h,
                ..base
            };
            let t0 = Instant::now();
            let t = bvh::build(&boxes, &c).unwrap();
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            let flat = t.flatten(&scene.triangles);
            let s = sample
                .get_or_insert_with(|| RaySample::new(&scene, &flat, RaySampleConfig::default()));
            let m = measure(&flat, s, c.ct, c.ci);
            best = best.min(m.ray_set_cost);
            println!(
                "{name} {h:5} {split}{}: build {ms:8.0} ms  mean {:.3}  {}",
                tag(optimize, effort, lookahead),
                m.ray_set_cost,
                line(&m)
            );
        }
        let sample = sample.expect("two trees");
        for &cells in &cells {
            for &prior in &priors {
                let fc = FitConfig {
                    frames,
                    width,
                    height,
                    field: FieldConfig { cells, prior },
                    ..FitConfig::default()
                };
                let field = fit(&scene, &fc).unwrap().leak();
                let c = BuildConfig {
                    heuristic: Heuristic::Rays,
                    rays: Some(field),
                    ..base
                };
                let t0 = Instant::now();
                let t = bvh::build(&boxes, &c).unwrap();
                let ms = t0.elapsed().as_secs_f64() * 1e3;
                let m = measure(&t.flatten(&scene.triangles), &sample, c.ct, c.ci);
                println!(
                    "{name} rays  {split}{} cells {cells} ({:?}) prior {prior}: build {ms:8.0} ms (fit {:.0} ms)  mean {:.3} ({:.4}× the better of SAH, SIROH)  {}",
                    tag(optimize, effort, lookahead),
                    field.dims(),
                    field.info.ms,
                    m.ray_set_cost,
                    m.ray_set_cost / best,
                    line(&m)
                );
            }
        }
    }
}

/// The tree's variant in the printed lines.
fn tag(optimize: bool, effort: bvh::Effort, lookahead: u32) -> String {
    let mut t = String::new();
    if lookahead > 0 {
        t += &format!(" la{lookahead}");
    }
    if optimize {
        t += match effort {
            bvh::Effort::Full => " opt",
            bvh::Effort::Fast => " opt-fast",
            bvh::Effort::Single => " opt-single",
        };
    }
    t
}
