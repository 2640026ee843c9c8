//! `siroh report OUT.html`: one self-contained page (no network: inline CSS, SVG and script, PNG
//! images as `data:` URIs) from the JSON that bench, accuracy and compare wrote, whichever are
//! given: the device and the exact command, the paper table and the per-distribution tables
//! (recomputed from the bench's raw intervals, as `bench-report` does), the charts, the render
//! previews and cost heat maps given with `--image`, and the accuracy and compare tables.

use std::path::{Path, PathBuf};

use super::bench::{charts, markdown, BenchJson};
use super::common::{write_file, BoxError};
use super::CliResult;
use crate::report::html::{escape, json_tables, markdown_to_html, page, png_img, svg_inline};

/// Arguments of `siroh report`.
#[derive(clap::Args, Debug)]
pub struct ReportArgs {
    /// The HTML file to write.
    pub out: PathBuf,
    /// JSON written by `siroh bench --json`.
    #[arg(long)]
    pub bench: Option<PathBuf>,
    /// JSON written by `siroh accuracy` (accuracy.json).
    #[arg(long)]
    pub accuracy: Option<PathBuf>,
    /// JSON written by `siroh compare --json`.
    #[arg(long)]
    pub compare: Option<PathBuf>,
    /// PNG images to show (render previews, NAME.cost.png heat maps), in order; repeatable.
    #[arg(long)]
    pub image: Vec<PathBuf>,
    /// Also write what the page holds as JSON: the command, each section's title and source
    /// file, the images and the page's size.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// What `siroh report --json` writes: the page's contents, section by section.
#[derive(serde::Serialize)]
pub struct ReportManifest {
    /// The HTML file written.
    pub out: PathBuf,
    /// The command line that wrote it.
    pub command: String,
    /// The sections in page order: title and the file each was made from.
    pub sections: Vec<(String, PathBuf)>,
    /// The images shown, in order.
    pub images: Vec<PathBuf>,
    /// The page's size in bytes.
    pub bytes: usize,
}

/// This process's command line, each argument quoted when it holds a space or a quote.
pub fn command_line() -> String {
    std::env::args()
        .map(|a| {
            if a.is_empty() || a.contains([' ', '"', '\'', '$', '\\']) {
                format!("'{}'", a.replace('\'', "'\\''"))
            } else {
                a
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

fn read(path: &Path) -> Result<Vec<u8>, BoxError> {
    std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()).into())
}

fn read_json(path: &Path, what: &str) -> Result<serde_json::Value, BoxError> {
    serde_json::from_slice(&read(path)?)
        .map_err(|e| format!("{}: not a JSON file ({what}): {e}", path.display()).into())
}

fn images(paths: &[PathBuf]) -> Result<String, BoxError> {
    let mut s = String::new();
    for p in paths {
        let bytes = read(p)?;
        if !bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
            return Err(format!("{}: not a PNG file", p.display()).into());
        }
        s += &png_img(
            &bytes,
            &p.file_name()
                .map_or(String::new(), |n| n.to_string_lossy().into_owned()),
        );
    }
    Ok(s)
}

/// The bench's section: device, command, tables and charts.
fn bench_section(json: &BenchJson) -> String {
    let mut s = String::from("<h2>Benchmark</h2>\n");
    s += &format!(
        "<p>Device: <b>{}</b>; {} (UTC){}.</p>\n",
        escape(&json.device.describe()),
        escape(&json.date),
        if json.complete {
            ""
        } else {
            "; incomplete run"
        }
    );
    if let Some(c) = &json.command {
        s += &format!(
            "<p>Command:</p><pre id=\"bench-command\">{}</pre>\n",
            escape(c)
        );
    }
    s += &markdown_to_html(&markdown(
        &json.scenes,
        &json.failed,
        &json.config,
        &json.device.describe(),
    ));
    s += "<h3>Charts</h3>\n";
    for (name, svg) in charts(&json.scenes, &json.config) {
        s += &svg_inline(&svg, name);
    }
    s
}

/// The page `siroh bench --html` writes: the bench section and `images`.
pub fn bench_page(json: &BenchJson, image_paths: &[PathBuf]) -> Result<String, BoxError> {
    let mut body = bench_section(json);
    if !image_paths.is_empty() {
        body += "<h2>Images</h2>\n";
        body += &images(image_paths)?;
    }
    Ok(page("siroh report", &body))
}

/// Run `siroh report`.
pub fn run(args: &ReportArgs) -> CliResult {
    crate::cli::common::check_outputs(
        &[
            ("OUT", Some(args.out.as_path())),
            ("--json", args.json.as_deref()),
        ],
        &[],
    )?;
    if args.bench.is_none()
        && args.accuracy.is_none()
        && args.compare.is_none()
        && args.image.is_empty()
    {
        return Err("nothing to report: give --bench, --accuracy, --compare and/or --image".into());
    }
    let mut body = format!(
        "<p>Written by: <code id=\"report-command\">{}</code></p>\n",
        escape(&command_line())
    );
    let mut sections = Vec::new();
    if let Some(p) = &args.bench {
        body += &bench_section(&super::bench::read_bench_json(p)?);
        sections.push(("Benchmark".to_string(), p.clone()));
    }
    if !args.image.is_empty() {
        body += "<h2>Images</h2>\n";
        body += &images(&args.image)?;
    }
    for (path, title) in [
        (&args.accuracy, "Accuracy"),
        (&args.compare, "Peers (siroh compare)"),
    ] {
        if let Some(p) = path {
            let v = read_json(p, title)?;
            // The file must be what the flag says: `siroh accuracy`'s has its speed-against-error
            // points, `siroh compare`'s scenes with the peers' quality and speed rows.
            let is_kind = if title == "Accuracy" {
                v.get("speed_error").is_some_and(|x| x.is_array())
            } else {
                v.get("scenes").and_then(|x| x.as_array()).is_some_and(|a| {
                    a.iter()
                        .all(|s| s.get("quality").is_some() && s.get("speed").is_some())
                })
            };
            if !is_kind {
                let flag = if title == "Accuracy" {
                    "--accuracy"
                } else {
                    "--compare"
                };
                let by = if title == "Accuracy" {
                    "siroh accuracy (accuracy.json)"
                } else {
                    "siroh compare --json"
                };
                return Err(format!(
                    "{}: {flag} needs a JSON file written by {by}, and this is not one",
                    p.display()
                )
                .into());
            }
            body += &format!(
                "<h2>{title}</h2>\n<p>From <code>{}</code>.</p>\n",
                escape(&p.display().to_string())
            );
            body += &json_tables(&v);
            sections.push((title.to_string(), p.clone()));
        }
    }
    let html = page("siroh report", &body);
    write_file(&args.out, &html)?;
    println!("wrote {}", args.out.display());
    if let Some(j) = &args.json {
        let m = ReportManifest {
            out: args.out.clone(),
            command: command_line(),
            sections,
            images: args.image.clone(),
            bytes: html.len(),
        };
        write_file(j, &(serde_json::to_string_pretty(&m)? + "\n"))?;
    }
    Ok(())
}
