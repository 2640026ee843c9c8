//! The exact interior metric's slab integrals `∫_{R'_i} Ω_i(x) dx / 4π` (SPEC §2), accurate for
//! nodes of any size.
//!
//! Two evaluations of the same integral, chosen per face:
//!
//! 1. **Closed form**: the signed sum of the triple antiderivative `G(x, y, h)` over the 32 corner
//!    combinations (face corners × slab lateral bounds × {0, depth}). Exact, but for a face much
//!    smaller than the slab the 32 terms (each ~L³) cancel down to ~ℓ²·L, losing about
//!    `(L/ℓ)²` in relative precision. Each term's parts are summed in absolute value alongside, which
//!    bounds the rounding error of the sum; the closed form is used only when that bound is below
//!    [`CLOSED_FORM_MAX_REL_ERR`] of the result.
//! 2. **Face quadrature** otherwise: by reciprocity the slab integral equals
//!    `∫∫_face f(a, b) da db / 4π` with `f(p) = ∫_slab h/|x − p|³ dx`, the "irradiance" of the slab
//!    at the face point `p`. `f` is an 8-term signed sum of `M(x, y, h) = ∂x∂y G` at the slab's
//!    corners relative to `p` — each term ~L and their sum ~L, so no catastrophic cancellation — and
//!    it is analytic over the face except at the slab's lateral bounds (a weak `δ·ln δ` behaviour
//!    where the face reaches them: a node touching the scene box) and at complex points at the
//!    depth's or the other lateral bounds' distance from them. The face integral is a tensor
//!    product of per-axis Gauss–Legendre rules whose panels are graded toward the slab's lateral
//!    bounds ([`axis_rule`]): the integrand varies on the scale of a face point's distance to the
//!    slab boundary, so that distance — not the face's size against the slab — sets the points
//!    (issue 12: a face small against a long scene's largest dimension, or spanning a thin or
//!    flat scene's thickness, varies on the smallest scale). A half-face touching the boundary
//!    ends in a panel taken through the smoothstep substitution `s = 3t² − 2t³`, whose vanishing
//!    derivative flattens the endpoint behaviour.
//!
//! Elementary functions are written in forms that stay accurate at the limits: `atanh(x/r)` is
//! evaluated as `asinh(x/ρ)` with `ρ = sqrt(r² − x²)` by a `ln_1p` formula, and every term whose
//! factor vanishes (h = 0, ρ = 0) is exactly 0, as SPEC §2 prescribes.

use std::f64::consts::PI;
use std::sync::OnceLock;

use super::box3::Box3;

/// Largest tolerated rounding-error bound of the 32-term closed form, relative to its value; above
/// it the face quadrature is used.
pub const CLOSED_FORM_MAX_REL_ERR: f64 = 1e-6;

/// Faces smaller than this fraction of their slab's scale skip the closed form.
const QUADRATURE_ONLY_REL: f64 = 1e-4;

/// Unit roundoff of f64.
const EPS: f64 = f64::EPSILON * 0.5;

/// `asinh(x / rho)` for `rho >= 0`, accurate for every ratio; 0 when `rho == 0` (the callers'
/// factors vanish there). Written with `r = sqrt(x² + rho²)` given, to share it.
#[inline]
fn asinh_ratio(x: f64, rho: f64, r: f64) -> f64 {
    if rho <= 0.0 || x == 0.0 {
        return 0.0;
    }
    let ax = x.abs();
    // asinh(q) = ln(1 + q + q²/(1 + sqrt(1 + q²))), q = |x|/rho, written without forming q².
    let arg = (ax + ax * ax / (r + rho)) / rho;
    arg.ln_1p().copysign(x)
}

/// `G(x, y, h)` of SPEC §2 (∂x∂y∂h G = atan(xy / (h r))) and the sum of its parts' magnitudes.
#[inline]
fn g_term(x: f64, y: f64, h: f64) -> (f64, f64) {
    let (x2, y2, h2) = (x * x, y * y, h * h);
    let r2 = x2 + y2 + h2;
    if r2 == 0.0 {
        return (0.0, 0.0);
    }
    let r = r2.sqrt();
    let t1 = if h != 0.0 {
        x * y * h * (x * y).atan2(h * r)
    } else {
        0.0
    };
    let rho_x = (y2 + h2).sqrt();
    let rho_y = (x2 + h2).sqrt();
    let t2 = x * (h2 - y2) * 0.5 * asinh_ratio(x, rho_x, r);
    let t3 = y * (h2 - x2) * 0.5 * asinh_ratio(y, rho_y, r);
    let t4 = (x2 + y2) * r * 0.5;
    let t5 = r2 * r / 3.0;
    (
        t1 + t2 + t3 + t4 - t5,
        t1.abs() + t2.abs() + t3.abs() + t4 + t5,
    )
}

/// `M(x, y, h) = ∂x∂y G = ∫ atan(xy / (h r)) dh = h·atan(xy/(hr)) − x·atanh(y/r) − y·atanh(x/r)`,
/// the triple antiderivative of `h / r³`.
#[inline]
fn m_term(x: f64, y: f64, h: f64) -> f64 {
    let (x2, y2, h2) = (x * x, y * y, h * h);
    let r2 = x2 + y2 + h2;
    if r2 == 0.0 {
        return 0.0;
    }
    let r = r2.sqrt();
    let t1 = if h != 0.0 {
        h * (x * y).atan2(h * r)
    } else {
        0.0
    };
    let rho_for_y = (x2 + h2).sqrt();
    let rho_for_x = (y2 + h2).sqrt();
    t1 - x * asinh_ratio(y, rho_for_y, r) - y * asinh_ratio(x, rho_for_x, r)
}

/// Geometry of one slab integral in the slab's own frame: face `[a1,a2]×[b1,b2]` on the plane
/// `h = 0`, slab lateral bounds `[u1,u2]×[v1,v2]`, depth `d`.
struct SlabFrame {
    a: [f64; 2],
    b: [f64; 2],
    u: [f64; 2],
    v: [f64; 2],
    d: f64,
}

impl SlabFrame {
    /// The face of `node` perpendicular to axis `ax` and the `slab` beyond it, in the face's frame.
    fn new(node: &Box3, slab: &Box3, ax: usize) -> Self {
        let (iu, iv) = ((ax + 1) % 3, (ax + 2) % 3);
        SlabFrame {
            a: [node.lo[iu], node.hi[iu]],
            b: [node.lo[iv], node.hi[iv]],
            u: [slab.lo[iu], slab.hi[iu]],
            v: [slab.lo[iv], slab.hi[iv]],
            d: slab.hi[ax] - slab.lo[ax],
        }
    }

    fn closed_form(&self) -> (f64, f64) {
        let mut sum = 0.0;
        let mut mag = 0.0;
        for (a, sa) in [(self.a[1], 1.0), (self.a[0], -1.0)] {
            for (b, sb) in [(self.b[1], 1.0), (self.b[0], -1.0)] {
                for (x, sx) in [(a - self.u[0], 1.0), (a - self.u[1], -1.0)] {
                    for (y, sy) in [(b - self.v[0], 1.0), (b - self.v[1], -1.0)] {
                        let (g_d, m_d) = g_term(x, y, self.d);
                        let (g_0, m_0) = g_term(x, y, 0.0);
                        let s: f64 = sa * sb * sx * sy;
                        sum += s * (g_d - g_0);
                        mag += m_d + m_0;
                    }
                }
            }
        }
        (sum, mag)
    }

    /// `f(a, b) = ∫_slab h/|x − p|³ dx` at face point `(a, b)`.
    #[inline]
    fn irradiance(&self, a: f64, b: f64) -> f64 {
        let mut f = 0.0;
        for (x, sx) in [(a - self.u[0], 1.0), (a - self.u[1], -1.0)] {
            for (y, sy) in [(b - self.v[0], 1.0), (b - self.v[1], -1.0)] {
                f += sx * sy * (m_term(x, y, self.d) - m_term(x, y, 0.0));
            }
        }
        f
    }

    fn quadrature(&self) -> f64 {
        let gap = |f: [f64; 2], l: [f64; 2]| (f[0] - l[0]).min(l[1] - f[1]).max(0.0);
        let qa = axis_rule(self.a, self.u, self.d.min(gap(self.b, self.v)));
        let qb = axis_rule(self.b, self.v, self.d.min(gap(self.a, self.u)));
        let mut sum = 0.0;
        for &(a, wa) in &qa {
            let mut row = 0.0;
            for &(b, wb) in &qb {
                row += wb * self.irradiance(a, b);
            }
            sum += wa * row;
        }
        sum
    }
}

/// `ln(1 / tolerance)` of one Gauss–Legendre panel: the point count is chosen so that the
/// classical error bound `~ρ^(−2n)` for a function analytic inside the Bernstein ellipse of
/// parameter `ρ` is below `e^(−PANEL_LN_TOL)`.
const PANEL_LN_TOL: f64 = 13.0;

/// A gap to the slab boundary below this fraction of the half-face it faces counts as touching:
/// the end panel nearest the boundary is taken through the smoothstep substitution.
const TOUCH_REL: f64 = 1.0 / 64.0;

/// Largest panel length of the graded rule relative to the panel's distance to the boundary.
const GRADE: f64 = 1.0;

/// Points of the smoothstep panel at a (nearly) touching end.
const SMOOTH_POINTS: usize = 8;

/// Gauss–Legendre points for a panel of length `len` whose nearest singularity of the integrand
/// lies at distance `dist` beyond its end: the Bernstein ellipse through it has
/// `ρ = z + sqrt(z² − 1)`, `z = 1 + 2·dist/len`.
fn panel_points(len: f64, dist: f64) -> usize {
    if dist.is_nan() || dist <= 0.0 {
        return 16;
    }
    let z = 1.0 + 2.0 * dist / len;
    let rho = z + (z * z - 1.0).sqrt();
    ((PANEL_LN_TOL / (2.0 * rho.ln())).ceil() as usize).clamp(1, 16)
}

/// Quadrature points and weights over the face interval `face` inside the slab's lateral interval
/// `lat`; `c` is the smallest distance, across the face, to the other singular lines (the depth
/// and the other axis's lateral bounds).
///
/// Along one face axis the irradiance is analytic except at the slab's lateral bounds `lat[0]`,
/// `lat[1]` (`x·ln x` behaviour there) and at complex points `bound ± i·c'` with `c'` the depth
/// or the distance to the other axis's bounds (`r = 0`, the `atan`'s poles): every singularity
/// lies at least as far from a face point as the nearer bound, and near a touching bound the
/// integrand also varies on the scale `c`. So the point count must come from the face's width
/// against its distance to the slab's lateral boundary (and `c`), not against the slab's size (a
/// face spanning a thin scene's whole thickness, or one near a side of a long scene, varies across
/// its whole width). The face is split at the point equidistant from both bounds; each half is
/// integrated by panels graded geometrically toward its bound (each no longer than `GRADE` × its
/// distance to the bound, points from [`panel_points`]); a half touching its bound, or within
/// [`TOUCH_REL`] of its length, ends in a smoothstep panel (`s = 3t² − 2t³`, whose vanishing
/// derivative flattens the endpoint behaviour) of length `c` (at least `TOUCH_REL` of the half).
fn axis_rule(face: [f64; 2], lat: [f64; 2], c: f64) -> Vec<(f64, f64)> {
    let w = face[1] - face[0];
    if w.is_nan() || w <= 0.0 {
        return Vec::new();
    }
    let mid = (0.5 * (lat[0] + lat[1])).clamp(face[0], face[1]);
    let mut out = Vec::new();
    let gaps = [(face[0] - lat[0]).max(0.0), (lat[1] - face[1]).max(0.0)];
    graded_half(&mut out, face[0], mid - face[0], gaps[0], c, 1.0);
    graded_half(&mut out, face[1], face[1] - mid, gaps[1], c, -1.0);
    out
}

/// Points over `edge + dir·[0, len]`, the integrand's real singularity at `edge − dir·gap` and
/// complex ones at distance `c` from it.
fn graded_half(out: &mut Vec<(f64, f64)>, edge: f64, len: f64, gap: f64, c: f64, dir: f64) {
    if len.is_nan() || len <= 0.0 {
        return;
    }
    let mut push = |s0: f64, s1: f64, n: usize, smooth: bool| {
        let h = s1 - s0;
        for &(t, wt) in gauss_legendre(n) {
            let (s, ds) = if smooth {
                (t * t * (3.0 - 2.0 * t), 6.0 * t * (1.0 - t))
            } else {
                (t, 1.0)
            };
            out.push((edge + dir * (s0 + h * s), h * wt * ds));
        }
    };
    let mut s0 = 0.0;
    if gap < TOUCH_REL * len {
        let e = c.max(TOUCH_REL * len).min(len);
        push(0.0, e, SMOOTH_POINTS, true);
        s0 = e;
    }
    while s0 < len {
        let dist = gap + s0;
        let s1 = (s0 + GRADE * dist).min(len);
        push(s0, s1, panel_points(s1 - s0, dist), false);
        s0 = s1;
    }
}

/// Gauss–Legendre nodes and weights on [0, 1] for `n` in 1..=16 (computed once by Newton's method).
fn gauss_legendre(n: usize) -> &'static [(f64, f64)] {
    static RULES: OnceLock<Vec<Vec<(f64, f64)>>> = OnceLock::new();
    let rules = RULES.get_or_init(|| (0..=16).map(gl_rule).collect());
    &rules[n.clamp(1, 16)]
}

fn gl_rule(n: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        // Initial guess (Tricomi), then Newton on P_n.
        let mut x = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=n {
                let kf = k as f64;
                let p2 = ((2.0 * kf - 1.0) * x * p1 - (kf - 1.0) * p0) / kf;
                p0 = p1;
                p1 = p2;
            }
            let pn = if n == 0 { 1.0 } else { p1 };
            let pn1 = if n <= 1 { 1.0 } else { p0 };
            dp = n as f64 * (x * pn - pn1) / (x * x - 1.0);
            let dx = pn / dp;
            x -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        let w = 2.0 / ((1.0 - x * x) * dp * dp);
        out.push(((1.0 - x) * 0.5, w * 0.5));
    }
    out
}

/// `∫_{slab} Ω(x)/4π dx` for the face of `node` perpendicular to axis `ax` that faces `slab`.
pub(crate) fn slab_integral(node: &Box3, slab: &Box3, ax: usize) -> f64 {
    let frame = SlabFrame::new(node, slab, ax);
    if frame.a[1] <= frame.a[0] || frame.b[1] <= frame.b[0] || frame.d <= 0.0 {
        return 0.0;
    }
    // A face below QUADRATURE_ONLY_REL of the slab's scale would fail the closed form's error
    // bound anyway (it loses ~(L/ℓ)² in precision): go straight to the quadrature.
    let w = (frame.a[1] - frame.a[0]).max(frame.b[1] - frame.b[0]);
    let scale = (frame.u[1] - frame.u[0])
        .max(frame.v[1] - frame.v[0])
        .max(frame.d);
    let value = if w < QUADRATURE_ONLY_REL * scale {
        frame.quadrature()
    } else {
        let (sum, mag) = frame.closed_form();
        if 16.0 * EPS * mag <= CLOSED_FORM_MAX_REL_ERR * sum.abs() {
            sum
        } else {
            frame.quadrature()
        }
    };
    (value / (4.0 * PI)).max(0.0)
}

#[cfg(test)]
pub(crate) fn slab_integral_both(node: &Box3, slab: &Box3, ax: usize) -> (f64, f64) {
    let frame = SlabFrame::new(node, slab, ax);
    (
        frame.closed_form().0 / (4.0 * PI),
        frame.quadrature() / (4.0 * PI),
    )
}

/// The closed form's rounding-error bound relative to its value (what [`slab_integral`] compares
/// with [`CLOSED_FORM_MAX_REL_ERR`]).
#[cfg(test)]
pub(crate) fn closed_form_rel_bound(node: &Box3, slab: &Box3, ax: usize) -> f64 {
    let (sum, mag) = SlabFrame::new(node, slab, ax).closed_form();
    16.0 * EPS * mag / sum.abs()
}
