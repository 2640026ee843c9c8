//! PNG previews: tone-mapped colour, and heat maps of a per-pixel quantity with a legend bar.

use std::path::Path;

use super::colormap::{diverging, sequential, to8};
use super::font::{draw_text, text_width};
use super::ReportError;

/// Write an 8-bit RGB image.
pub fn write_rgb8(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<(), ReportError> {
    let err = |message: String| ReportError::Png {
        path: path.display().to_string(),
        message,
    };
    if rgb.len() != 3 * width as usize * height as usize {
        return Err(err(format!(
            "{} bytes for a {width}x{height} RGB image",
            rgb.len()
        )));
    }
    let mut bytes = Vec::new();
    let mut enc = png::Encoder::new(&mut bytes, width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().map_err(|e| err(e.to_string()))?;
    w.write_image_data(rgb).map_err(|e| err(e.to_string()))?;
    w.finish().map_err(|e| err(e.to_string()))?;
    crate::outfile::write_bytes(path, &bytes).map_err(|e| err(e.to_string()))
}

/// The value at quantile `q` of the finite entries of `values` (0 when there are none).
pub fn quantile(values: &[f32], q: f64) -> f32 {
    let mut v: Vec<f32> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f32::total_cmp);
    v[((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize]
}

/// Format a legend number compactly.
fn fmt_num(x: f32) -> String {
    let a = x.abs();
    if a == 0.0 {
        "0".into()
    } else if !(0.01..10_000.0).contains(&a) {
        format!("{x:.1e}")
    } else if a >= 100.0 {
        format!("{x:.0}")
    } else {
        format!("{x:.2}")
    }
}

/// How a heat map maps values to colours.
#[derive(Clone, Copy, Debug)]
pub enum Scale {
    /// Sequential from `0` to `max` (values above are clamped; the legend says so).
    Sequential {
        /// Value of the top colour.
        max: f32,
    },
    /// Diverging, symmetric about 0, from `-limit` (blue) to `+limit` (red).
    Diverging {
        /// Magnitude of the end colours.
        limit: f32,
    },
}

impl Scale {
    /// A sequential scale to the 99.5th percentile of `values` (robust to a few extreme pixels).
    pub fn sequential_for(values: &[f32]) -> Self {
        Scale::Sequential {
            max: quantile(values, 0.995).max(f32::MIN_POSITIVE),
        }
    }

    /// A diverging scale to the 99th percentile of |values|.
    pub fn diverging_for(values: &[f32]) -> Self {
        let abs: Vec<f32> = values.iter().map(|v| v.abs()).collect();
        Scale::Diverging {
            limit: quantile(&abs, 0.99).max(f32::MIN_POSITIVE),
        }
    }
}

/// Legend height in pixels below the map.
const LEGEND: u32 = 34;

/// Write `values` (row-major `width × height`) as a heat map with a legend bar labelled `label`
/// (non-finite values are drawn black).
pub fn write_heatmap(
    path: &Path,
    width: u32,
    height: u32,
    values: &[f32],
    scale: Scale,
    label: &str,
) -> Result<(), ReportError> {
    let n = width as usize * height as usize;
    if values.len() != n {
        return Err(ReportError::Png {
            path: path.display().to_string(),
            message: format!("{} values for a {width}x{height} map", values.len()),
        });
    }
    let total_h = height + LEGEND;
    let mut img = vec![0u8; 3 * width as usize * total_h as usize];
    let colour = |v: f32| -> [u8; 3] {
        if !v.is_finite() {
            return [0, 0, 0];
        }
        match scale {
            Scale::Sequential { max } => to8(sequential(v / max)),
            Scale::Diverging { limit } => to8(diverging(v / limit)),
        }
    };
    for (i, &v) in values.iter().enumerate() {
        img[3 * i..3 * i + 3].copy_from_slice(&colour(v));
    }
    // Legend: a colour bar across the width, then labels: low end, label, high end.
    let bar_y = height + 4;
    let (lo, hi) = match scale {
        Scale::Sequential { max } => (0.0, max),
        Scale::Diverging { limit } => (-limit, limit),
    };
    for x in 0..width {
        let v = lo + (hi - lo) * (x as f32 + 0.5) / width as f32;
        let c = colour(v);
        for y in bar_y..bar_y + 10 {
            let o = 3 * (y * width + x) as usize;
            img[o..o + 3].copy_from_slice(&c);
        }
    }
    let white = [235, 235, 235];
    let ty = bar_y + 13;
    let lo_s = fmt_num(lo);
    let hi_s = match scale {
        Scale::Sequential { .. } => format!("{}+", fmt_num(hi)),
        Scale::Diverging { .. } => format!("+{}", fmt_num(hi)),
    };
    let legend = legend_layout(width, &lo_s, &hi_s, label);
    for (x, scale, text) in [
        (
            legend.lo.map(|p| p.0),
            legend.lo.map(|p| p.1),
            lo_s.as_str(),
        ),
        (
            legend.hi.map(|p| p.0),
            legend.hi.map(|p| p.1),
            hi_s.as_str(),
        ),
        (legend.label.map(|p| p.0), legend.label.map(|p| p.1), label),
    ] {
        if let (Some(x), Some(scale)) = (x, scale) {
            // Scale-1 text sits lower, centred on the scale-2 line.
            let y = if scale == 1 { ty + 4 } else { ty };
            draw_text(&mut img, width, x, y, text, scale, white);
        }
    }
    write_rgb8(path, width, total_h, &img)
}

/// Where the legend's texts go: `(x, scale)` of the low end, the high end and the label, each
/// `None` when it does not fit. The largest layout that keeps the three apart and inside the
/// image: all at scale 2; the label at scale 1; all at scale 1; the ends alone at 2, then at 1;
/// nothing (a 16-pixel map has only its colour bar). At 64–128 pixels the scale-2 ends overlapped
/// the label before.
#[derive(Debug, PartialEq)]
struct Legend {
    lo: Option<(u32, u32)>,
    hi: Option<(u32, u32)>,
    label: Option<(u32, u32)>,
}

fn legend_layout(width: u32, lo: &str, hi: &str, label: &str) -> Legend {
    const MARGIN: u32 = 2;
    const GAP: u32 = 6;
    for (ends, lab) in [
        (2, Some(2)),
        (2, Some(1)),
        (1, Some(1)),
        (2, None),
        (1, None),
    ] {
        let (lw, hw) = (text_width(lo, ends), text_width(hi, ends));
        let hi_x = width.saturating_sub(hw + MARGIN);
        if MARGIN + lw + GAP > hi_x || hw + MARGIN > width {
            continue;
        }
        let label_at = match lab {
            None => None,
            Some(ls) => {
                let w = text_width(label, ls);
                let x = width.saturating_sub(w) / 2;
                if x < MARGIN + lw + GAP || x + w + GAP > hi_x {
                    continue;
                }
                Some((x, ls))
            }
        };
        return Legend {
            lo: Some((MARGIN, ends)),
            hi: Some((hi_x, ends)),
            label: label_at,
        };
    }
    Legend {
        lo: None,
        hi: None,
        label: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// At every width from 8 to 400 pixels the legend's texts lie inside the image and apart
    /// (at least 6 pixels between them), and wide maps get everything at scale 2.
    #[test]
    fn legend_texts_never_overlap() {
        for label in ["COST", "COST siroh-sah", "COST rays-siroh"] {
            for (lo, hi) in [("0", "42.00+"), ("-1234.5", "+1234.5"), ("0", "7+")] {
                for width in 8..=400u32 {
                    let l = legend_layout(width, lo, hi, label);
                    let mut spans = Vec::new();
                    for (p, t) in [(l.lo, lo), (l.hi, hi), (l.label, label)] {
                        if let Some((x, scale)) = p {
                            spans.push((x, x + text_width(t, scale)));
                        }
                    }
                    spans.sort();
                    for s in &spans {
                        assert!(s.1 <= width, "{width}: {l:?}");
                    }
                    for w in spans.windows(2) {
                        assert!(w[0].1 + 6 <= w[1].0, "{width} {label} {lo} {hi}: {l:?}");
                    }
                    if width >= 300 && label == "COST" {
                        assert_eq!(l.label.map(|p| p.1), Some(2), "{width}: {l:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn heatmap_writes_a_png_with_legend() {
        let dir = std::env::temp_dir().join(format!("siroh-png-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("h.png");
        let (w, h) = (64u32, 32u32);
        let v: Vec<f32> = (0..w * h).map(|i| (i % w) as f32).collect();
        write_heatmap(&path, w, h, &v, Scale::sequential_for(&v), "COST").unwrap();
        let dec = png::Decoder::new(std::fs::File::open(&path).unwrap());
        let reader = dec.read_info().unwrap();
        assert_eq!(reader.info().width, w);
        assert_eq!(reader.info().height, h + LEGEND);
        let d: Vec<f32> = (0..w * h).map(|i| (i % w) as f32 - 32.0).collect();
        write_heatmap(&path, w, h, &d, Scale::diverging_for(&d), "SIROH-SAH").unwrap();
        assert!(write_heatmap(&path, w, h, &d[1..], Scale::diverging_for(&d), "X").is_err());
        assert_eq!(quantile(&[f32::NAN, 3.0, 1.0, 2.0], 0.5), 2.0);
        std::fs::remove_dir_all(&dir).ok();
    }
}
