//! Metric accuracy (issue 6): measured visit frequencies against each metric's prediction on the
//! SAH and SIROH trees of real scenes (interior, exterior and isotropic-line rays), and the metrics
//! on random boxes (exact against Monte Carlo, SIROH and SAH against exact, ns per evaluation).
//!
//!     SIROH_SCENE_DIR=../shared/scenes cargo run --release --example visits -- \
//!         [--rays N] [--min-hits N] [--no-approx] [--no-visits] [--json FILE] [SCENE ...]
//!
//! SCENE is anything `siroh` accepts (default: sibenik sponza conference). Trees are built with the
//! default configuration (binned, 32 bins, C_T = C_I = 1). Markdown goes to stdout.

use std::time::Instant;

use siroh::accuracy::approx::{approx_report, ApproxConfig};
use siroh::accuracy::visits::{measure_tree, VisitConfig, VisitReport};
use siroh::bvh::{build_triangles, BuildConfig, Heuristic};
use siroh::scene::{self, LoadOptions};

type Error = Box<dyn std::error::Error>;

fn main() {
    if let Err(e) = run() {
        eprintln!("visits: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), Error> {
    let mut cfg = VisitConfig::default();
    let (mut approx, mut visits) = (true, true);
    let mut json = None;
    let mut scenes = Vec::new();
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        match a.as_str() {
            "--rays" | "--min-hits" => {
                let v = it.next().ok_or(format!("{a} needs a value"))?;
                let n: usize = v.parse().map_err(|_| format!("{a}: bad number {v:?}"))?;
                if a == "--rays" {
                    cfg.rays = n;
                } else {
                    cfg.min_hits = n as u64;
                }
            }
            "--no-approx" => approx = false,
            "--no-visits" => visits = false,
            "--json" => json = Some(it.next().ok_or("--json needs a file")?),
            _ if a.starts_with("--") => return Err(format!("unknown option {a}").into()),
            _ => scenes.push(a),
        }
    }
    if scenes.is_empty() {
        scenes = ["sibenik", "sponza", "conference"]
            .map(String::from)
            .to_vec();
    }
    let mut out = serde_json::Map::new();
    if approx {
        let t = Instant::now();
        let report = approx_report(&ApproxConfig::default());
        println!("## Metrics on random boxes\n\n{}", report.markdown());
        println!("(random-box study: {:.1} s)\n", t.elapsed().as_secs_f64());
        out.insert("approx".into(), serde_json::to_value(&report)?);
    }
    if visits {
        let mut trees = Vec::new();
        for name in &scenes {
            let sc = scene::load(name, None, LoadOptions::default())?;
            for h in [Heuristic::Sah, Heuristic::Siroh] {
                let bc = BuildConfig {
                    heuristic: h,
                    ..BuildConfig::default()
                };
                let bvh = build_triangles(&sc.triangles, &bc)?;
                let t = Instant::now();
                let tv = measure_tree(name, &bvh, &cfg);
                eprintln!(
                    "{name} {h}: {} triangles, {} nodes, measured in {:.1} s",
                    sc.triangles.len(),
                    bvh.nodes.len(),
                    t.elapsed().as_secs_f64()
                );
                trees.push(tv);
            }
        }
        let report = VisitReport::new(cfg, trees);
        println!("## Visit frequencies\n\n{}", report.markdown());
        out.insert("visits".into(), serde_json::to_value(&report)?);
    }
    if let Some(path) = json {
        std::fs::write(&path, serde_json::to_string_pretty(&out)?)
            .map_err(|e| format!("{path}: {e}"))?;
    }
    Ok(())
}
