//! Colour maps: a sequential map for costs (viridis, by its published control points, linearly
//! interpolated) and a diverging blue–white–red map for signed differences.

/// Viridis (van der Walt & Smith, matplotlib 2015) at 9 evenly spaced points (its published hex
/// values), sRGB 0..1.
const VIRIDIS: [[f32; 3]; 9] = [
    [0.267, 0.004, 0.329], // #440154
    [0.278, 0.176, 0.482], // #472d7b
    [0.231, 0.322, 0.545], // #3b528b
    [0.173, 0.447, 0.557], // #2c728e
    [0.129, 0.569, 0.549], // #21918c
    [0.157, 0.682, 0.502], // #28ae80
    [0.369, 0.788, 0.384], // #5ec962
    [0.678, 0.863, 0.188], // #addc30
    [0.992, 0.906, 0.145], // #fde725
];

fn lerp3(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

/// Sequential colour (sRGB 0..1) of `x` in [0, 1] (clamped; NaN maps to 0).
pub fn sequential(x: f32) -> [f32; 3] {
    let x = if x.is_nan() { 0.0 } else { x.clamp(0.0, 1.0) };
    let f = x * (VIRIDIS.len() - 1) as f32;
    let i = (f.floor() as usize).min(VIRIDIS.len() - 2);
    lerp3(VIRIDIS[i], VIRIDIS[i + 1], f - i as f32)
}

/// Diverging colour (sRGB 0..1) of `x` in [-1, 1]: blue for negative, white at 0, red for positive.
pub fn diverging(x: f32) -> [f32; 3] {
    let x = if x.is_nan() { 0.0 } else { x.clamp(-1.0, 1.0) };
    let blue = [0.129, 0.400, 0.674];
    let red = [0.698, 0.094, 0.169];
    let white = [0.969, 0.969, 0.969];
    if x < 0.0 {
        lerp3(white, blue, -x)
    } else {
        lerp3(white, red, x)
    }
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
        assert_eq!(sequential(0.0), VIRIDIS[0]);
        assert!((0..3).all(|k| (sequential(1.0)[k] - VIRIDIS[8][k]).abs() < 1e-6));
        assert_eq!(sequential(-3.0), VIRIDIS[0]);
        assert_eq!(sequential(f32::NAN), VIRIDIS[0]);
        for i in 0..100 {
            let (a, b) = (
                sequential(i as f32 / 100.0),
                sequential((i + 1) as f32 / 100.0),
            );
            assert!((0..3).all(|k| (a[k] - b[k]).abs() < 0.1), "jump at {i}");
        }
        assert_eq!(diverging(0.0), [0.969, 0.969, 0.969]);
        assert!(diverging(1.0)[0] > diverging(1.0)[2]);
        assert!(diverging(-1.0)[2] > diverging(-1.0)[0]);
        assert_eq!(tonemap_srgb8(0.0), 0);
        assert_eq!(tonemap_srgb8(f32::INFINITY), 0);
        assert!(tonemap_srgb8(1e9) >= 254);
    }
}
