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
    let file = std::fs::File::create(path).map_err(|e| err(e.to_string()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().map_err(|e| err(e.to_string()))?;
    w.write_image_data(rgb).map_err(|e| err(e.to_string()))?;
    w.finish().map_err(|e| err(e.to_string()))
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
    draw_text(&mut img, width, 2, ty, &lo_s, 2, white);
    let hw = text_width(&hi_s, 2);
    draw_text(
        &mut img,
        width,
        width.saturating_sub(hw + 2),
        ty,
        &hi_s,
        2,
        white,
    );
    let lw = text_width(label, 2);
    if lw + text_width(&lo_s, 2) + hw + 16 <= width {
        draw_text(&mut img, width, (width - lw) / 2, ty, label, 2, white);
    } else {
        draw_text(
            &mut img,
            width,
            (width.saturating_sub(text_width(label, 1))) / 2,
            ty + 4,
            label,
            1,
            white,
        );
    }
    write_rgb8(path, width, total_h, &img)
}

#[cfg(test)]
mod tests {
    use super::*;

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
