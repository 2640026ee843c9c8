//! Charts drawn with the `plotters` library (its SVG backend, no fonts needed: text is written as
//! SVG `<text>`): the bench's grouped bar charts (FPS, cost per ray) and its forest plot of Δ FPS
//! with confidence intervals. Each returns one standalone SVG document.

use plotters::prelude::*;

use super::svg::{fmt, Axis};
pub use super::svg::{pareto_front, ForestRow, Point, Series};

/// The series colours (Tableau 10, as matplotlib's default cycle).
fn colour(i: usize) -> RGBColor {
    let c = colorous::TABLEAU10[i % colorous::TABLEAU10.len()];
    RGBColor(c.r, c.g, c.b)
}

/// Escapes text for the SVG written by hand here (plotters escapes its own labels).
fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Draws with `f` into an SVG of `size`; a drawing error (none is expected: the backend writes to
/// a string) yields an SVG that says so instead of a panic.
fn svg(
    size: (u32, u32),
    f: impl FnOnce(&DrawingArea<SVGBackend, plotters::coord::Shift>) -> Result<(), String>,
) -> String {
    let mut out = String::new();
    let r = {
        let root = SVGBackend::with_string(&mut out, size).into_drawing_area();
        root.fill(&WHITE)
            .map_err(|e| e.to_string())
            .and_then(|()| f(&root))
            .and_then(|()| root.present().map_err(|e| e.to_string()))
    };
    match r {
        Ok(()) => out,
        Err(e) => format!(
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="400" height="40"><text x="4" y="20">chart failed: {}</text></svg>"#,
            esc(&e)
        ),
    }
}

/// A grouped bar chart: `groups` along x, one bar per series in each (with its (min, max) range
/// as an error bar where given), y from 0.
pub fn grouped_bars(title: &str, y_label: &str, groups: &[String], series: &[Series]) -> String {
    let ng = groups.len().max(1);
    let ns = series.len().max(1);
    let w = (140.0 + 90.0 * ng as f64 * (ns as f64 * 0.5 + 0.5)).min(4000.0) as u32;
    let ymax = series
        .iter()
        .flat_map(|s| {
            s.values
                .iter()
                .flatten()
                .copied()
                .chain(s.range.iter().flatten().map(|r| r.1))
        })
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    // Headroom above the tallest bar for the legend (upper right).
    let ymax = if ymax > 0.0 { ymax * 1.3 } else { 1.0 };
    let names = groups;
    svg((w, 440), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(90)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0f64..ng as f64, 0.0f64..ymax)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_desc(y_label)
            .draw()
            .map_err(|e| e.to_string())?;
        // Group labels under each group, rotated.
        let area = chart.plotting_area();
        for (g, name) in names.iter().enumerate() {
            let (x, y) = area.map_coordinate(&(g as f64 + 0.5, 0.0));
            root.draw(&Text::new(
                name.clone(),
                (x, y + 8),
                ("sans-serif", 12)
                    .into_font()
                    .transform(FontTransform::Rotate90)
                    .color(&BLACK),
            ))
            .map_err(|e| e.to_string())?;
        }
        let bw = 0.8 / ns as f64;
        for (s, ser) in series.iter().enumerate() {
            let c = colour(s);
            let bars = ser.values.iter().enumerate().filter_map(|(g, v)| {
                let v = (*v)?;
                let x0 = g as f64 + 0.1 + bw * s as f64;
                Some(Rectangle::new(
                    [(x0, 0.0), (x0 + bw * 0.92, v.max(0.0))],
                    c.filled(),
                ))
            });
            chart
                .draw_series(bars)
                .map_err(|e| e.to_string())?
                .label(ser.name.clone())
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], c.filled()));
            let whiskers = ser.range.iter().enumerate().filter_map(|(g, r)| {
                let (lo, hi) = (*r)?;
                let cx = g as f64 + 0.1 + bw * s as f64 + bw * 0.46;
                Some(PathElement::new(vec![(cx, lo), (cx, hi)], BLACK))
            });
            chart.draw_series(whiskers).map_err(|e| e.to_string())?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())
    })
}

/// A forest plot: one row per estimate, a dot at the value and a line over its interval, a dashed
/// line at 0, x in `x_label` units. A resolved row (a 95 % interval that excludes 0) is drawn in
/// the first colour, otherwise grey; a row without an interval (NaN) has no line; a control
/// row's dot is hollow.
pub fn forest(title: &str, x_label: &str, rows: &[ForestRow]) -> String {
    let n = rows.len().max(1);
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    for r in rows {
        for v in [r.value, r.ci.0, r.ci.1] {
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    let pad = 0.08 * (hi - lo).max(1e-9);
    let (lo, hi) = (lo - pad, hi + pad);
    let labels: Vec<String> = rows.iter().map(|r| r.label.clone()).collect();
    let h = (90 + 20 * n) as u32;
    svg((820, h), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(300)
            .build_cartesian_2d(lo..hi, 0.0f64..n as f64)
            .map_err(|e| e.to_string())?;
        let label_of = |y: &f64| {
            let i = (n as f64 - y - 0.5).round();
            if (0.0..n as f64).contains(&i) && (y.fract() - 0.5).abs() < 1e-6 {
                labels.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        };
        chart
            .configure_mesh()
            .disable_y_mesh()
            .y_labels(2 * n + 1)
            .y_label_formatter(&label_of)
            .x_desc(x_label)
            .draw()
            .map_err(|e| e.to_string())?;
        chart
            .draw_series(DashedLineSeries::new(
                vec![(0.0, 0.0), (0.0, n as f64)],
                4,
                3,
                BLACK.into(),
            ))
            .map_err(|e| e.to_string())?;
        let resolved = colour(0);
        let grey = RGBColor(150, 150, 150);
        for (i, r) in rows.iter().enumerate() {
            let y = n as f64 - i as f64 - 0.5;
            let c = if r.resolved { resolved } else { grey };
            if r.ci.0.is_finite() && r.ci.1.is_finite() {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(r.ci.0, y), (r.ci.1, y)],
                        c.stroke_width(2),
                    )))
                    .map_err(|e| e.to_string())?;
            }
            if r.value.is_finite() {
                let style = if r.control {
                    c.stroke_width(2)
                } else {
                    c.filled()
                };
                chart
                    .draw_series(std::iter::once(Circle::new((r.value, y), 4, style)))
                    .map_err(|e| e.to_string())?;
            }
        }
        Ok(())
    })
}

/// A scatter plot of `points` (x: larger is better, y: smaller is better) with the Pareto front
/// drawn as a dashed line through its points and those points ringed. `log_x` and `log_y` plot
/// that axis on a log scale (whole decades; zeros and negatives on a floor one decade below the
/// smallest positive value, labelled 0); linear axes have round ticks. Points are plotted in the
/// axes' own units ([`Axis`]), the tick labels are the axes' own.
pub fn scatter(
    title: &str,
    x_label: &str,
    y_label: &str,
    points: &[Point],
    log_x: bool,
    log_y: bool,
    pareto: bool,
) -> String {
    let finite: Vec<&Point> = points
        .iter()
        .filter(|p| p.x.is_finite() && p.y.is_finite())
        .collect();
    let xs: Vec<f64> = finite.iter().map(|p| p.x).collect();
    let ys: Vec<f64> = finite.iter().map(|p| p.y).collect();
    let (ax, ay) = (Axis::new(&xs, log_x), Axis::new(&ys, log_y));
    let x_desc = format!("{x_label}{}", if log_x { " (log)" } else { "" });
    let y_desc = format!("{y_label}{}", if log_y { " (log)" } else { "" });
    let front = if pareto {
        pareto_front(points)
    } else {
        Vec::new()
    };
    let tick_label = |ticks: &[(f64, String)], v: f64, span: f64| {
        ticks
            .iter()
            .find(|(t, _)| (t - v).abs() <= 1e-9 * span.max(1e-300))
            .map(|(_, l)| l.clone())
            .unwrap_or_default()
    };
    svg((680, 460), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 16))
            .margin(14)
            .x_label_area_size(46)
            .y_label_area_size(70)
            .build_cartesian_2d(ax.lo..ax.hi, ay.lo..ay.hi)
            .map_err(|e| e.to_string())?;
        let (xt, yt): (Vec<f64>, Vec<f64>) = (
            ax.ticks.iter().map(|t| t.0).collect(),
            ay.ticks.iter().map(|t| t.0).collect(),
        );
        let (xspan, yspan) = (ax.hi - ax.lo, ay.hi - ay.lo);
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(0)
            .y_labels(0)
            .x_desc(x_desc.as_str())
            .y_desc(y_desc.as_str())
            .draw()
            .map_err(|e| e.to_string())?;
        // The axes' own ticks: light grid lines and labels.
        let grid = RGBColor(221, 221, 221);
        chart
            .draw_series(
                xt.iter()
                    .map(|&x| PathElement::new(vec![(x, ay.lo), (x, ay.hi)], grid)),
            )
            .map_err(|e| e.to_string())?;
        chart
            .draw_series(
                yt.iter()
                    .map(|&y| PathElement::new(vec![(ax.lo, y), (ax.hi, y)], grid)),
            )
            .map_err(|e| e.to_string())?;
        let font = ("sans-serif", 11).into_font().color(&BLACK);
        for &x in &xt {
            let (px, py) = chart.backend_coord(&(x, ay.lo));
            let l = tick_label(&ax.ticks, x, xspan);
            root.draw(&Text::new(l, (px - 8, py + 6), font.clone()))
                .map_err(|e| e.to_string())?;
        }
        for &y in &yt {
            let (px, py) = chart.backend_coord(&(ax.lo, y));
            let l = tick_label(&ay.ticks, y, yspan);
            root.draw(&Text::new(l, (px - 44, py - 6), font.clone()))
                .map_err(|e| e.to_string())?;
        }
        let red = RGBColor(196, 78, 82);
        let mut fp: Vec<(f64, f64)> = front
            .iter()
            .map(|&i| &points[i])
            .filter(|p| p.x.is_finite() && p.y.is_finite())
            .map(|p| (ax.t(p.x), ay.t(p.y)))
            .collect();
        fp.sort_by(|a, b| a.0.total_cmp(&b.0));
        if fp.len() > 1 {
            chart
                .draw_series(DashedLineSeries::new(fp, 4, 3, red.into()))
                .map_err(|e| e.to_string())?;
        }
        let blue = colour(0);
        for (i, p) in points.iter().enumerate() {
            if !(p.x.is_finite() && p.y.is_finite()) {
                continue;
            }
            let at = (ax.t(p.x), ay.t(p.y));
            chart
                .draw_series(std::iter::once(Circle::new(at, 4, blue.filled())))
                .map_err(|e| e.to_string())?;
            if front.contains(&i) {
                chart
                    .draw_series(std::iter::once(Circle::new(at, 7, red.stroke_width(1))))
                    .map_err(|e| e.to_string())?;
            }
            let (px, py) = chart.backend_coord(&at);
            root.draw(&Text::new(
                format!("{} ({}, {})", p.label, fmt(p.x), fmt(p.y)),
                (px + 8, py - 14),
                font.clone(),
            ))
            .map_err(|e| e.to_string())?;
        }
        if pareto {
            root.draw(&Text::new(
                "ringed, dashed: Pareto front (faster: right; more accurate: down)".to_string(),
                (300, 30),
                ("sans-serif", 11).into_font().color(&red),
            ))
            .map_err(|e| e.to_string())?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bars_draw_every_value_a_legend_and_escaped_text() {
        let s = grouped_bars(
            "FPS <by scene>",
            "fps",
            &["a&b".into(), "b".into()],
            &[
                Series {
                    name: "SAH".into(),
                    values: vec![Some(1.0), Some(2.0)],
                    range: vec![Some((0.9, 1.1)), None],
                },
                Series {
                    name: "SIROH".into(),
                    values: vec![Some(1.5), None],
                    range: vec![],
                },
            ],
        );
        assert!(
            s.starts_with("<svg") && s.trim_end().ends_with("</svg>"),
            "{s}"
        );
        assert!(s.contains("FPS &lt;by scene&gt;"));
        assert!(s.contains("a&amp;b"));
        assert!(s.contains("SAH") && s.contains("SIROH"));
        // Three bars in the two series' colours (plus each legend swatch).
        for (i, bars) in [(0, 2 + 1), (1, 1 + 1)] {
            let c = colour(i);
            let fill = format!("fill=\"#{:02X}{:02X}{:02X}\"", c.0, c.1, c.2);
            assert_eq!(s.matches(&fill).count(), bars, "{fill}");
        }
        assert!(!s.contains("chart failed"));
    }

    #[test]
    fn forest_draws_every_row_and_the_zero_line() {
        let rows = vec![
            ForestRow {
                label: "sibenik primary siroh".into(),
                value: 3.0,
                ci: (1.0, 5.0),
                resolved: true,
                control: false,
            },
            ForestRow {
                label: "sibenik primary A/A".into(),
                value: 0.1,
                ci: (-1.0, 1.2),
                resolved: false,
                control: true,
            },
            ForestRow {
                label: "nan row".into(),
                value: f64::NAN,
                ci: (f64::NAN, f64::NAN),
                resolved: false,
                control: false,
            },
        ];
        let s = forest("Δ FPS", "Δ FPS (%)", &rows);
        assert!(s.starts_with("<svg") && s.trim_end().ends_with("</svg>"));
        for r in &rows {
            assert!(s.contains(&r.label), "{}", r.label);
        }
        assert_eq!(s.matches("<circle").count(), 2, "a dot per finite row");
        assert!(s.contains("stroke-dasharray") || s.matches("<polyline").count() >= 3);
        assert!(!s.contains("chart failed"));
        // No rows at all: still a document.
        assert!(forest("t", "x", &[]).starts_with("<svg"));
    }

    #[test]
    fn scatter_draws_every_finite_point_rings_the_front_and_labels_log_decades() {
        let pts = vec![
            Point {
                label: "a".into(),
                x: 10.0,
                y: 0.0,
            },
            Point {
                label: "b".into(),
                x: 100.0,
                y: 1e-3,
            },
            Point {
                label: "c".into(),
                x: 50.0,
                y: 1e-1,
            },
            Point {
                label: "nan".into(),
                x: f64::NAN,
                y: 1.0,
            },
        ];
        let s = scatter("t <x>", "Mrays/s", "error", &pts, true, true, true);
        assert!(s.starts_with("<svg") && s.trim_end().ends_with("</svg>"));
        assert!(!s.contains("chart failed"));
        assert!(s.contains("t &lt;x&gt;"));
        // Three dots and a ring per front point (a and b: c is dominated by b).
        assert_eq!(s.matches("<circle").count(), 3 + 2, "{s}");
        assert!(s.contains("(log)"));
        // The y axis's zero floor is labelled 0.
        assert!(
            s.contains(">\n0\n<") || s.contains(">0<"),
            "zero floor label"
        );
        assert!(!s.contains("nan ("));
    }
}
