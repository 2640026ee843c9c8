//! Colour maps (from the `colorous` crate): a sequential map for costs (viridis) and a diverging
//! blue–white–red map for signed differences (RdBu).

fn srgb(c: colorous::Color) -> [f32; 3] {
    [c.r, c.g, c.b].map(|v| f32::from(v) / 255.0)
}

/// Sequential colour (sRGB 0..1) of `x` in [0, 1] (clamped; NaN maps to 0): viridis (van der Walt
/// & Smith, matplotlib 2015), from the `colorous` crate's continuous version of it.
pub fn sequential(x: f32) -> [f32; 3] {
    let x = if x.is_nan() { 0.0 } else { x.clamp(0.0, 1.0) };
    srgb(colorous::VIRIDIS.eval_continuous(f64::from(x)))
}

/// Diverging colour (sRGB 0..1) of `x` in [-1, 1]: blue for negative, near-white at 0, red for
/// positive (ColorBrewer's RdBu, from `colorous`).
pub fn diverging(x: f32) -> [f32; 3] {
    let x = if x.is_nan() { 0.0 } else { x.clamp(-1.0, 1.0) };
    srgb(colorous::RED_BLUE.eval_continuous(f64::from((1.0 - x) * 0.5)))
}

/// Linear radiance to an 8-bit sRGB value (Reinhard tone mapping x/(1+x), then the sRGB curve).
pub fn tonemap_srgb8(linear: f32) -> u8 {
    let x = if linear.is_finite() {
        linear.max(0.0)
    } else {
        0.0
    };
    let x = x / (1.0 + x);
    let s = if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5).clamp(0.0, 255.0) as u8
}

/// sRGB 0..1 to 8 bits.
pub fn to8(c: [f32; 3]) -> [u8; 3] {
    c.map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_are_continuous_and_clamped() {
        // Viridis's published end points, #440154 and #fde725.
        let end = |c: [f32; 3], hex: [u8; 3]| {
            (0..3).all(|k| (c[k] * 255.0 - f32::from(hex[k])).abs() <= 1.5)
        };
        assert!(
            end(sequential(0.0), [0x44, 0x01, 0x54]),
            "{:?}",
            sequential(0.0)
        );
        assert!(
            end(sequential(1.0), [0xfd, 0xe7, 0x25]),
            "{:?}",
            sequential(1.0)
        );
        assert_eq!(sequential(-3.0), sequential(0.0));
        assert_eq!(sequential(f32::NAN), sequential(0.0));
        for i in 0..100 {
            let (a, b) = (
                sequential(i as f32 / 100.0),
                sequential((i + 1) as f32 / 100.0),
            );
            assert!((0..3).all(|k| (a[k] - b[k]).abs() < 0.1), "jump at {i}");
        }
        assert!(
            diverging(0.0).iter().all(|&v| v > 0.9),
            "{:?}",
            diverging(0.0)
        );
        assert!(diverging(1.0)[0] > diverging(1.0)[2]);
        assert!(diverging(-1.0)[2] > diverging(-1.0)[0]);
        assert_eq!(tonemap_srgb8(0.0), 0);
        assert_eq!(tonemap_srgb8(f32::INFINITY), 0);
        assert!(tonemap_srgb8(1e9) >= 254);
    }
}
