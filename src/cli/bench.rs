//! `siroh bench [SCENE ...]`: the paper's table (primary-ray FPS, Δ, build time, Δ build) and the
//! same comparison per ray distribution, with GPU timestamps, run-to-run spread and the counts that
//! make each figure reproducible; JSON, CSV, Markdown and SVG charts.

use std::fmt::Write as _;
use std::path::PathBuf;

use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use super::common::{check_validation, parse_size, write_file as write, GpuOpts, TreeOpts};
use super::CliResult;
use crate::bench::{self, BenchConfig, BenchRow, Progress, SceneResult};
use crate::bvh::Heuristic;
use crate::rays::RayKind;
use crate::report::svg::{grouped_bars, Series};

/// Arguments of `siroh bench`.
#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Scenes (default: every built-in scene and every bundled scene whose mesh is found).
    pub scenes: Vec<String>,
    /// Heuristics compared, the first being the baseline.
    #[arg(long, default_value = "sah,siroh")]
    pub heuristic: String,
    /// Ray distributions.
    #[arg(long, default_value = "primary,shadow,diffuse,interior")]
    pub rays: String,
    /// Frames of the flight (evenly spaced over the whole closed flight).
    #[arg(long, default_value_t = 16)]
    pub frames: usize,
    /// Timed rounds per frame, trees interleaved (2 or more measure the run-to-run spread that a
    /// difference is flagged "within noise" against)
    #[arg(long, default_value_t = 3)]
    pub repeat: usize,
    /// Builds per tree for the build-time median.
    #[arg(long, default_value_t = 3)]
    pub build_repeat: usize,
    /// Image size.
    #[arg(long, default_value = "512x512")]
    pub size: String,
    /// AO rays per primary hit (with --rays ao).
    #[arg(long, default_value_t = crate::frame::DEFAULT_AO_RAYS)]
    pub ao_rays: u32,
    #[command(flatten)]
    pub tree: TreeOpts,
    #[command(flatten)]
    pub gpu: GpuOpts,
    /// Write the results as JSON (SPEC §6: device, config, results).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write one CSV row per tree and distribution.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write the tables as Markdown.
    #[arg(long)]
    pub md: Option<PathBuf>,
    /// Write SVG charts (fps.svg, cost.svg) into this directory.
    #[arg(long)]
    pub svg_dir: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

struct Bar(ProgressBar);
impl Progress for Bar {
    fn step(&self, msg: &str) {
        self.0.set_message(msg.to_string());
    }
    fn tick(&self) {
        self.0.inc(1);
    }
    fn start(&self, total: u64, msg: &str) {
        self.0.reset();
        self.0.set_length(total);
        self.0.set_message(msg.to_string());
    }
}

#[derive(Serialize)]
struct DeviceJson<'a> {
    name: &'a str,
    #[serde(rename = "type")]
    device_type: &'a str,
    driver: &'a str,
    api_version: &'a str,
    timestamp_period_ns: f32,
    subgroup_size: u32,
}

#[derive(Serialize)]
struct BenchJson<'a> {
    device: DeviceJson<'a>,
    config: &'a BenchConfig,
    split: String,
    date: String,
    results: Vec<&'a BenchRow>,
    scenes: &'a [SceneResult],
}

fn pct(new: f64, base: f64) -> f64 {
    100.0 * (new - base) / base
}

/// The paper's table and the per-distribution tables, as Markdown.
pub fn markdown(results: &[SceneResult], cfg: &BenchConfig, device: &str) -> String {
    let mut s = String::new();
    let base = cfg.heuristics[0];
    let _ = writeln!(s, "Device: {device}. {}×{} frames, {} frames of each flight, {} interleaved rounds, build time median of {}.\n", cfg.width, cfg.height, cfg.frames, cfg.repeats, cfg.build_repeats);
    let others: Vec<Heuristic> = cfg.heuristics[1..].to_vec();
    let mut head = format!(
        "| Scene | tris | {} FPS (min–max) |",
        base.name().to_uppercase()
    );
    for h in &others {
        let _ = write!(head, " {} FPS | Δ FPS |", h.name().to_uppercase());
    }
    let _ = write!(head, " {} build (ms) |", base.name().to_uppercase());
    for h in &others {
        let _ = write!(head, " Δ build {} |", h.name());
    }
    let _ = writeln!(s, "{head}");
    let _ = writeln!(s, "|{}", "---|".repeat(head.matches('|').count() - 1));
    for r in results {
        let row =
            |h: Heuristic, k: RayKind| r.rows.iter().find(|x| x.tree.heuristic == h && x.rays == k);
        let Some(p0) = row(base, RayKind::Primary) else {
            continue;
        };
        let _ = write!(
            s,
            "| {} | {} | {:.2} ({:.2}–{:.2}) |",
            r.scene,
            p0.tree.triangles,
            p0.fps,
            1e3 / p0.gpu_ms_max,
            1e3 / p0.gpu_ms_min
        );
        for &h in &others {
            match row(h, RayKind::Primary) {
                Some(p) => {
                    let noise = bench::noise_note(p, p0);
                    let _ = write!(s, " {:.2} | {:+.1}%{noise} |", p.fps, pct(p.fps, p0.fps));
                }
                None => s.push_str(" – | – |"),
            }
        }
        let _ = write!(s, " {:.1} |", p0.tree.build_ms);
        for &h in &others {
            if let Some(t) = r.trees.iter().find(|t| t.heuristic == h) {
                let _ = write!(s, " {:+.1}% |", pct(t.build_ms, p0.tree.build_ms));
            }
        }
        s.push('\n');
    }
    let _ = writeln!(s, "\nPer distribution (GPU ms per frame: median over rounds of the mean over the flight, min–max over rounds; nodes and triangles per ray from the counting pass; measured cost = C_T·nodes + C_I·tris; predicted costs from each metric):\n");
    let _ = writeln!(s, "| Scene | rays | tree | rays/frame | GPU ms/frame (min–max) | Mrays/s | Δ vs {} | nodes/ray | tris/ray | measured cost | pred. SAH | pred. SIROH | pred. exact |", base.name());
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in results {
        for &k in &cfg.rays {
            let b = r
                .rows
                .iter()
                .find(|x| x.tree.heuristic == base && x.rays == k);
            for x in r.rows.iter().filter(|x| x.rays == k) {
                let delta = match b {
                    Some(b) if x.tree.heuristic != base => {
                        let noise = bench::noise_note(x, b);
                        format!("{:+.1}%{noise}", pct(x.mrays_per_s, b.mrays_per_s))
                    }
                    _ => "–".into(),
                };
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {:.2} ({:.2}–{:.2}) | {:.2} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} |",
                    r.scene,
                    k,
                    x.tree.heuristic,
                    x.ray_count / x.frames as u64,
                    x.gpu_ms_median,
                    x.gpu_ms_min,
                    x.gpu_ms_max,
                    x.mrays_per_s,
                    delta,
                    x.nodes_per_ray,
                    x.tris_per_ray,
                    x.measured_cost,
                    x.tree.sah_cost,
                    x.tree.siroh_cost,
                    x.tree.exact_cost
                );
            }
        }
    }
    s
}

fn csv(rows: &[&BenchRow]) -> String {
    let mut s = String::from(
        "scene,triangles,heuristic,split,nodes,leaves,max_depth,build_ms,build_ms_min,build_ms_max,sah_cost,siroh_cost,exact_cost,ct,ci,rays,ray_count,frames,repeats,gpu_ms_median,gpu_ms_min,gpu_ms_max,mrays_per_s,fps,nodes_per_ray,tris_per_ray,measured_cost\n",
    );
    for r in rows {
        let t = &r.tree;
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{:.3},{:.3},{:.3},{:.6},{:.6},{:.6},{},{},{},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
            t.scene, t.triangles, t.heuristic, t.split, t.nodes, t.leaves, t.max_depth, t.build_ms, t.build_ms_min, t.build_ms_max,
            t.sah_cost, t.siroh_cost, t.exact_cost, t.ct, t.ci, r.rays, r.ray_count, r.frames, r.repeats, r.gpu_ms_median, r.gpu_ms_min,
            r.gpu_ms_max, r.mrays_per_s, r.fps, r.nodes_per_ray, r.tris_per_ray, r.measured_cost
        );
    }
    s
}

fn charts(results: &[SceneResult], cfg: &BenchConfig) -> (String, String) {
    let scenes: Vec<String> = results.iter().map(|r| r.scene.clone()).collect();
    let fps = cfg
        .heuristics
        .iter()
        .map(|&h| {
            let rows: Vec<Option<&BenchRow>> = results
                .iter()
                .map(|r| {
                    r.rows
                        .iter()
                        .find(|x| x.tree.heuristic == h && x.rays == RayKind::Primary)
                })
                .collect();
            Series {
                name: h.name().to_uppercase(),
                values: rows.iter().map(|r| r.map(|x| x.fps)).collect(),
                range: rows
                    .iter()
                    .map(|r| r.map(|x| (1e3 / x.gpu_ms_max, 1e3 / x.gpu_ms_min)))
                    .collect(),
            }
        })
        .collect::<Vec<_>>();
    let groups: Vec<String> = results
        .iter()
        .flat_map(|r| cfg.rays.iter().map(move |k| format!("{} {k}", r.scene)))
        .collect();
    let cost = cfg
        .heuristics
        .iter()
        .map(|&h| Series {
            name: h.name().to_uppercase(),
            values: results
                .iter()
                .flat_map(|r| {
                    cfg.rays.iter().map(move |&k| {
                        r.rows
                            .iter()
                            .find(|x| x.tree.heuristic == h && x.rays == k)
                            .map(|x| x.measured_cost)
                    })
                })
                .collect(),
            range: vec![],
        })
        .collect::<Vec<_>>();
    (
        grouped_bars(
            "Primary-ray FPS by scene (bars: median; lines: min–max over rounds)",
            "frames per second",
            &scenes,
            &fps,
        ),
        grouped_bars(
            "Measured cost per ray (C_T·nodes + C_I·tris)",
            "cost per ray",
            &groups,
            &cost,
        ),
    )
}

/// Run `siroh bench`.
pub fn run(args: &BenchArgs) -> CliResult {
    let heuristics: Vec<Heuristic> = args
        .heuristic
        .split(',')
        .map(|h| h.trim().parse())
        .collect::<Result<_, _>>()?;
    let rays = RayKind::parse_list(&args.rays)?;
    if heuristics.is_empty() || rays.is_empty() {
        return Err("--heuristic and --rays need at least one entry each".into());
    }
    if args.frames == 0 {
        return Err("--frames 0: give at least one frame".into());
    }
    if args.repeat == 0 || args.build_repeat == 0 {
        return Err("--repeat and --build-repeat must be at least 1".into());
    }
    let (width, height) = parse_size(&args.size)?;
    // Every scene is loaded first, so a bad name fails before any work.
    let scenes = args.tree.load_named_or(&args.scenes, |_| true)?;
    let cfg = BenchConfig {
        heuristics,
        rays,
        frames: args.frames,
        repeats: args.repeat,
        build_repeats: args.build_repeat,
        width,
        height,
        ao_rays: args.ao_rays,
    };
    let base = args.tree.config(cfg.heuristics[0])?;
    let gpu = args.gpu.open()?;
    let info = gpu.info().clone();
    println!(
        "bench on {} ({}, driver {}): {} scene(s), trees {:?}, rays {:?}",
        info.name,
        info.device_type,
        info.driver,
        scenes.len(),
        cfg.heuristics.iter().map(|h| h.name()).collect::<Vec<_>>(),
        cfg.rays.iter().map(|k| k.name()).collect::<Vec<_>>()
    );
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(1)
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}")
            .map_err(|e| e.to_string())?
            .progress_chars("=> "),
    );
    let progress = Bar(bar);
    let mut results = Vec::new();
    for s in &scenes {
        let r = bench::run_scene(&gpu, s, &base, &cfg, &progress)?;
        progress
            .0
            .println(format!("{}: {:.1} s", r.scene, r.wall_s));
        results.push(r);
    }
    progress.0.finish_and_clear();
    let md = markdown(
        &results,
        &cfg,
        &format!(
            "{} ({}), driver {}",
            info.name, info.device_type, info.driver
        ),
    );
    println!("\n{md}");
    let rows: Vec<&BenchRow> = results.iter().flat_map(|r| r.rows.iter()).collect();
    if let Some(p) = &args.json {
        let json = BenchJson {
            device: DeviceJson {
                name: &info.name,
                device_type: &info.device_type,
                driver: &info.driver,
                api_version: &info.api_version,
                timestamp_period_ns: info.timestamp_period_ns,
                subgroup_size: info.subgroup_size,
            },
            config: &cfg,
            split: base.split.to_string(),
            date: today(),
            results: rows.clone(),
            scenes: &results,
        };
        write(p, &(serde_json::to_string_pretty(&json)? + "\n"))?;
    }
    if let Some(p) = &args.csv {
        write(p, &csv(&rows))?;
    }
    if let Some(p) = &args.md {
        write(p, &md)?;
    }
    if let Some(d) = &args.svg_dir {
        let (fps, cost) = charts(&results, &cfg);
        write(&d.join("fps.svg"), &fps)?;
        write(&d.join("cost.svg"), &cost)?;
    }
    check_validation(&gpu)?;
    Ok(())
}

/// Today's date (UTC) as YYYY-MM-DD, from the system clock.
fn today() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = (secs / 86_400) as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + (m <= 2) as i64;
    format!("{y:04}-{m:02}-{d:02}")
}

#[cfg(test)]
mod tests {
    #[test]
    fn today_is_a_date() {
        let t = super::today();
        assert_eq!(t.len(), 10);
        assert!(t.starts_with("20"));
    }
}
