//! The exact interior metric's slab integrals `∫_{R'_i} Ω_i(x) dx / 4π` (SPEC §2), accurate for
//! nodes of any size.
//!
//! Four evaluations of the same integral: `interior_sum` (what `p_exact` calls) takes each
//! axis's two faces from the **small-node expansion** (4, below) when its rigorous error bound
//! allows, else each face from the first of 1–3 that is accurate ([`face_integrals`]):
//!
//! 1. **Closed form**: the signed sum of the triple antiderivative `G(x, y, h)` over the 32 corner
//!    combinations (face corners × slab lateral bounds × {0, depth}). Exact, but for a face much
//!    smaller than the slab the 32 terms (each ~L³) cancel down to ~ℓ²·L, losing about
//!    `(L/ℓ)²` in relative precision. Each term's parts are summed in absolute value alongside, which
//!    bounds the rounding error of the sum; the closed form is used only when that bound is below
//!    [`CLOSED_FORM_MAX_REL_ERR`] of the result.
//! 2. **Split by depth**: the same sum taken as its `h = depth` part minus its `h = 0` part. The
//!    `h = 0` part's terms scale with the lateral distances only, so it stays exact where a deep
//!    slab (L = the depth) ruins the whole; the depth part is analytic at distance ≥ depth from the
//!    face's corner lines and takes a few quadrature points. Used when both parts' error
//!    estimates stay below [`SPLIT_MAX_REL_ERR`] of the result (issue D9: the faces of a flat or
//!    long scene's nodes, `ℓ × t` against slabs thousands of `t` deep, took tens of thousands of
//!    quadrature points each).
//! 3. **Face quadrature** otherwise: by reciprocity the slab integral equals
//!    `∫∫_face f(a, b) da db / 4π` with `f(p) = ∫_slab h/|x − p|³ dx`, the "irradiance" of the slab
//!    at the face point `p`. `f` is an 8-term signed sum of `M(x, y, h) = ∂x∂y G` at the slab's
//!    corners relative to `p` — each term ~L and their sum ~L, so no catastrophic cancellation.
//!    Each corner's term is analytic over the face except on that corner's lateral lines (a weak
//!    `δ·ln δ` behaviour where the face reaches them: a node touching the scene box) and at
//!    complex points at the depth's or the corner's other lateral line's distance from them; so
//!    each is integrated on its own, by a tensor product of per-axis Gauss–Legendre rules whose
//!    panels are graded toward its own lines ([`corner_rule`]): the integrand varies on the scale
//!    of a face point's distance to them, so that distance — not the face's size against the
//!    slab — sets the points (issue 12: a face small against a long scene's largest dimension, or
//!    spanning a thin or flat scene's thickness, varies on the smallest scale). A face touching a
//!    line starts with a panel taken through the smoothstep substitution `s = 3t² − 2t³`, whose
//!    vanishing derivative flattens the endpoint behaviour.
//!
//! 4. **Small-node expansion** (`pair_expansion`): the face quadrature's integrand expanded
//!    about the face centre (the corrected midpoint rule, exact for cubics) with a bound on the
//!    remainder from bounds on the irradiance's fourth derivatives (edge and corner terms of the
//!    slab), both faces of an axis at once; a face too large against its distance to the slab's
//!    edges is cut into up to 16 sub-faces (`pair_expansion_within`). 36 corner terms per
//!    node (an `atan` and two `ln` each), against 200–400 of the closed form or quadrature: 4× faster over real
//!    trees, and where the bound is met the result is within [`EXPANSION_MAX_REL_ERR`] of them.
//!
//! Elementary functions are written in forms that stay accurate at the limits: `atanh(x/r)` is
//! evaluated as `asinh(x/ρ)` with `ρ = sqrt(r² − x²)` by a `ln_1p` formula, and every term whose
//! factor vanishes (h = 0, ρ = 0) is exactly 0, as SPEC §2 prescribes.

use std::f64::consts::PI;
use std::sync::OnceLock;

use super::box3::Box3;

/// Largest tolerated rounding-error bound of the 32-term closed form, relative to its value; above
/// it the split by depth or the face quadrature is used.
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

    /// The 32-term closed form at the frame's depth and the sum of its parts' magnitudes (what
    /// bounds its rounding error): the depth part minus the `h = 0` part of
    /// [`SlabFrame::closed_form_parts`].
    #[cfg(test)]
    fn closed_form(&self) -> (f64, f64) {
        let (zero, depth) = self.closed_form_parts([self.d, 0.0]);
        (depth[0].0 - zero.0, depth[0].1 + zero.1)
    }

    /// The closed form split by depth, at two depths `d` (the slabs beyond a node's two
    /// faces on one axis share the face and lateral bounds: only the depth differs): the `h = 0`
    /// part `(Σ ±G(·,·,0), Σ |parts|)`, shared, and per depth the `h = d` part (a depth ≤ 0 gives
    /// `(0, 0)`). A depth's closed form is its part minus the `h = 0` part, their magnitudes
    /// summed.
    fn closed_form_parts(&self, d: [f64; 2]) -> ((f64, f64), [(f64, f64); 2]) {
        let mut zero = (0.0, 0.0);
        let mut out = [(0.0, 0.0); 2];
        for (a, sa) in [(self.a[1], 1.0), (self.a[0], -1.0)] {
            for (b, sb) in [(self.b[1], 1.0), (self.b[0], -1.0)] {
                for (x, sx) in [(a - self.u[0], 1.0), (a - self.u[1], -1.0)] {
                    for (y, sy) in [(b - self.v[0], 1.0), (b - self.v[1], -1.0)] {
                        let (g_0, m_0) = g_term(x, y, 0.0);
                        let s: f64 = sa * sb * sx * sy;
                        zero.0 += s * g_0;
                        zero.1 += m_0;
                        for (o, &dk) in out.iter_mut().zip(&d) {
                            if dk > 0.0 {
                                let (g_d, m_d) = g_term(x, y, dk);
                                o.0 += s * g_d;
                                o.1 += m_d;
                            }
                        }
                    }
                }
            }
        }
        (zero, out)
    }

    /// The face integral of the irradiance `f(a, b) = ∫_slab h/|x − p|³ dx = Σ ±(M(a − u_i, b − v_j,
    /// d) − M(a − u_i, b − v_j, 0))` (module docs), one corner term at a time: the term of
    /// slab corner `(u_i, v_j)` is singular only on the lines `a = u_i` and `b = v_j` (and at
    /// complex points at distance `|b − v_j|` or the depth from the first, `|a − u_i|` or the depth
    /// from the second), so each term gets its own tensor rule graded toward its own corner lines
    /// only ([`corner_rule`]), not toward both lateral bounds of each axis: a face touching its
    /// slab's lateral bounds on both axes (a node spanning a flat scene's thickness, or a long
    /// scene's width) takes a quarter of the evaluations of one rule graded toward all four.
    fn quadrature(&self) -> f64 {
        let d = self.d;
        self.per_corner(
            |ui, vj| (d.min(gap(self.b, vj)), d.min(gap(self.a, ui))),
            0.0,
            |x, y| m_term(x, y, d) - m_term(x, y, 0.0),
        )
        .0
    }

    /// One depth's part of the face integral alone: `Σ ±∫∫_face M(a − u_i, b − v_j, h)` at the
    /// depth `h` (`h > 0`), by per-corner rules. `M(·,·,h)` is analytic on the real plane; its
    /// singularities lie at distance ≥ `h` from a corner's lines, so the rules' panels are graded
    /// by `hypot(distance, h)` ([`corner_rule`]'s `lift`): a slab deep against the face takes a
    /// few points. Returns the sum and the sum of the corner terms' magnitudes (what bounds its
    /// quadrature error).
    fn depth_part_quadrature(&self, h: f64) -> (f64, f64) {
        self.per_corner(|_, _| (h, h), h, |x, y| m_term(x, y, h))
    }

    /// `Σ_ij ±∫∫_face term(a − u_i, b − v_j)` over the slab's four lateral corners `(u_i, v_j)`,
    /// each by the tensor product of [`corner_rule`]s toward its own lines with the distances
    /// `c(u_i, v_j)` (for the `a` rule, the `b` rule) and `lift`; and the sum of the corner
    /// integrals' magnitudes.
    fn per_corner(
        &self,
        c: impl Fn(f64, f64) -> (f64, f64),
        lift: f64,
        term: impl Fn(f64, f64) -> f64,
    ) -> (f64, f64) {
        let (mut sum, mut mag) = (0.0, 0.0);
        for (ui, sx) in [(self.u[0], 1.0), (self.u[1], -1.0)] {
            for (vj, sy) in [(self.v[0], 1.0), (self.v[1], -1.0)] {
                let (ca, cb) = c(ui, vj);
                let qa = corner_rule(self.a, ui, ca, lift);
                let qb = corner_rule(self.b, vj, cb, lift);
                let mut corner = 0.0;
                for &(a, wa) in &qa {
                    let x = a - ui;
                    let mut row = 0.0;
                    for &(b, wb) in &qb {
                        row += wb * term(x, b - vj);
                    }
                    corner += wa * row;
                }
                sum += sx * sy * corner;
                mag += corner.abs();
            }
        }
        (sum, mag)
    }
}

/// Distance from the interval `f` to `bound` (0 when it lies inside).
fn gap(f: [f64; 2], bound: f64) -> f64 {
    (f[0] - bound).max(bound - f[1]).max(0.0)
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

/// Points of the smoothstep panel at a (nearly) touching end (8 left the per-corner rules of a
/// long face touching its bound up to 9e-6 off; 12 keep them within 1.3e-6 of a 3×-finer rule).
const SMOOTH_POINTS: usize = 12;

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

/// Quadrature points and weights over the face interval `face` for one corner term of the
/// irradiance: `bound` is the corner's lateral bound on this axis (outside the face or at its
/// end), `c` the smallest distance, across the face, to the term's other singular lines (the depth
/// and the corner's bound on the other axis).
///
/// Along one face axis a corner term is analytic except at `bound` (`x·ln x` behaviour there)
/// and at complex points `bound ± i·c'` with `c'` the depth or the distance to the other axis's
/// bound (`r = 0`, the `atan`'s poles): every singularity lies at least as far from a face point
/// as `bound`, and near a touching bound the term also varies on the scale `c`. So the point count
/// comes from the face's width against its distance to `bound` (and `c`), not against the slab's
/// size (a face spanning a thin scene's whole thickness, or one near a side of a long scene,
/// varies across its whole width). The face is integrated by panels graded geometrically toward
/// `bound` (each no longer than `GRADE` × its distance to it, points from [`panel_points`]); a
/// face touching it, or within [`TOUCH_REL`] of its length, starts with a smoothstep panel
/// (`s = 3t² − 2t³`, whose vanishing derivative flattens the endpoint behaviour) of length `c`
/// (at least `TOUCH_REL` of the face). With `lift > 0` (one depth's part alone, analytic on the
/// real line) every distance is taken as `hypot(distance, lift)`.
fn corner_rule(face: [f64; 2], bound: f64, c: f64, lift: f64) -> Vec<(f64, f64)> {
    let w = face[1] - face[0];
    let mut out = Vec::new();
    if w.is_nan() || w <= 0.0 {
        return out;
    }
    if bound <= face[0] {
        graded_half(&mut out, face[0], w, face[0] - bound, c, 1.0, lift);
    } else {
        graded_half(
            &mut out,
            face[1],
            w,
            (bound - face[1]).max(0.0),
            c,
            -1.0,
            lift,
        );
    }
    out
}

/// Points over `edge + dir·[0, len]`, the integrand's real singularity at `edge − dir·gap` and
/// complex ones at distance `c` from it.
fn graded_half(
    out: &mut Vec<(f64, f64)>,
    edge: f64,
    len: f64,
    gap: f64,
    c: f64,
    dir: f64,
    lift: f64,
) {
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
    if gap.hypot(lift) < TOUCH_REL * len {
        let e = c.max(TOUCH_REL * len).min(len);
        push(0.0, e, SMOOTH_POINTS, true);
        s0 = e;
    }
    while s0 < len {
        let dist = (gap + s0).hypot(lift);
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

/// Largest estimated error, relative to the result, of a slab integral taken as its depth part
/// minus its `h = 0` part ([`face_integrals`]); above it the whole-irradiance quadrature is used.
const SPLIT_MAX_REL_ERR: f64 = 2e-6;

/// Error of [`SlabFrame::depth_part_quadrature`] relative to the sum of its corner terms'
/// magnitudes, as [`face_integrals`] estimates it: 4× the worst difference from the closed form
/// measured for the per-panel tolerance `e^(−PANEL_LN_TOL)` (tests).
const QUADRATURE_REL_ERR: f64 = 1e-5;

/// The face integrals (`4π ×` the slab integrals) of `frame`'s face at the depths `d` (the two
/// slabs beyond a node's faces on one axis share the face and the lateral bounds; a depth ≤ 0
/// gives 0). Each depth takes the first of:
///
/// 1. the **closed form**, when its rounding bound is below [`CLOSED_FORM_MAX_REL_ERR`];
/// 2. the **split by depth**: the integral is `P(d) − P(0)`, `P(h) = Σ ±∫∫_face M(·,·,h)`. The
///    closed form's cancellation comes from its largest scale cubed: `P(0)` has only the lateral
///    scale (not the depth), so it is often exact where the whole is not, and `P(d)` is analytic
///    at distance ≥ d from the face's corner lines, so a slab at least as deep as the face is
///    wide takes it from a few quadrature points ([`SlabFrame::depth_part_quadrature`]). `P(0)`
///    is shared by both depths. Used when the two parts'
///    error estimates stay below [`SPLIT_MAX_REL_ERR`] of the result (they cancel when the slab
///    is shallow against the face);
/// 3. the **face quadrature** of the whole irradiance ([`SlabFrame::quadrature`]).
///
/// A node spanning a flat scene's thickness has faces `ℓ × t` touching the slab's lateral bounds
/// on both axes, in slabs thousands of `t` deep: 2 beats 3 there by two orders of magnitude.
fn face_integrals(frame: &SlabFrame, d: [f64; 2]) -> [f64; 2] {
    let mut out = [0.0; 2];
    if frame.a[1] <= frame.a[0] || frame.b[1] <= frame.b[0] || (d[0] <= 0.0 && d[1] <= 0.0) {
        return out;
    }
    let w = (frame.a[1] - frame.a[0]).max(frame.b[1] - frame.b[0]);
    let lat = (frame.u[1] - frame.u[0]).max(frame.v[1] - frame.v[0]);
    // A face below QUADRATURE_ONLY_REL of a part's scale would fail that part's error bound
    // anyway (it loses ~(L/ℓ)² in precision): its closed form is not evaluated.
    let parts = (w >= QUADRATURE_ONLY_REL * lat).then(|| frame.closed_form_parts(d));
    for (k, &dk) in d.iter().enumerate() {
        if dk <= 0.0 {
            continue;
        }
        let f = SlabFrame { d: dk, ..*frame };
        let closed_d = w >= QUADRATURE_ONLY_REL * lat.max(dk);
        out[k] = parts
            .and_then(|(zero, depth)| {
                let (sum, mag) = (depth[k].0 - zero.0, depth[k].1 + zero.1);
                if closed_d && 16.0 * EPS * mag <= CLOSED_FORM_MAX_REL_ERR * sum.abs() {
                    return Some(sum);
                }
                split_by_depth(&f, zero, w)
            })
            .unwrap_or_else(|| f.quadrature());
    }
    out
}

/// Step 2 of [`face_integrals`] for `f` (its depth `f.d`): `P(d) − P(0)` from the `h = 0` part's
/// closed form `zero` (sum, magnitudes) and the depth part's quadrature, when the slab is at least
/// as deep as the face's width `w` (where the depth part's own closed form would do, the whole
/// closed form of step 1 already has); `None` when the error estimates exceed
/// [`SPLIT_MAX_REL_ERR`] of the result.
fn split_by_depth(f: &SlabFrame, zero: (f64, f64), w: f64) -> Option<f64> {
    let e0 = 16.0 * EPS * zero.1;
    // (NaN-safe: a NaN estimate is not accurate.)
    let zero_accurate = e0 <= SPLIT_MAX_REL_ERR * zero.0.abs();
    if f.d < w || !zero_accurate {
        return None;
    }
    let (p, m) = f.depth_part_quadrature(f.d);
    let total = p - zero.0;
    (e0 + QUADRATURE_REL_ERR * m <= SPLIT_MAX_REL_ERR * total.abs()).then_some(total)
}

/// [`split_by_depth`] for the face of `node` facing `slab` (the parts' closed forms evaluated
/// whatever the face's size), and the whole-irradiance quadrature it replaces.
#[cfg(test)]
pub(crate) fn split_and_quadrature(node: &Box3, slab: &Box3, ax: usize) -> (Option<f64>, f64) {
    let f = SlabFrame::new(node, slab, ax);
    let w = (f.a[1] - f.a[0]).max(f.b[1] - f.b[0]);
    let (zero, _) = f.closed_form_parts([f.d, 0.0]);
    (
        split_by_depth(&f, zero, w).map(|v| v / (4.0 * PI)),
        f.quadrature() / (4.0 * PI),
    )
}

/// [`slab_integral`] of both faces of `node` (inside `s`) perpendicular to axis `ax`, summed
/// ([`face_integrals`] at both depths).
fn slab_integral_pair(node: &Box3, s: &Box3, ax: usize) -> f64 {
    let mut slab = *s;
    slab.hi[ax] = node.lo[ax];
    let frame = SlabFrame::new(node, &slab, ax);
    let d = [node.lo[ax] - s.lo[ax], s.hi[ax] - node.hi[ax]];
    face_integrals(&frame, d)
        .iter()
        .map(|v| (v / (4.0 * PI)).max(0.0))
        .sum()
}

/// `∫_{slab} Ω(x)/4π dx` for the face of `node` perpendicular to axis `ax` that faces `slab`.
pub(crate) fn slab_integral(node: &Box3, slab: &Box3, ax: usize) -> f64 {
    let frame = SlabFrame::new(node, slab, ax);
    (face_integrals(&frame, [frame.d, 0.0])[0] / (4.0 * PI)).max(0.0)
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

/// Error budget of the small-node expansion (`pair_expansion`), relative to the node's whole
/// interior integral `V(N) + Σ_i ∫_{R'_i} Ω_i/4π`: `interior_sum` takes an axis's two faces
/// from the expansion only when its remainder bound is below a third of this, so the expansion
/// adds at most this much to the error of the paths above (closed form ≤ 1e-6, quadrature
/// ~2e-6 per panel) — well inside the 1e-4 that SPEC §2 asks of the metric.
pub const EXPANSION_MAX_REL_ERR: f64 = 1e-5;

/// `sup_x |x|³·∫ |∂x³ (x² + y²)^(−1/2)| dy` over the real line: `∫ |9/ρ⁵ − 15/ρ⁷| dy` at `x = 1`
/// is 5.3097 (trapezoid rule on [−200, 200], 2·10⁶ panels; the tails beyond add < 1e-8), rounded
/// up. (Legendre's bound `3!/|X|⁴` would give `3π`.)
const C3_EDGE: f64 = 5.32;

/// One slab corner's terms for the expansion, at lateral offset `(x, y)` and depth `h` from the
/// face centre: [`m_term`] (cheaper: `ln` for `ln_1p`, `atan` for `atan2`, no square root where
/// `h = 0`) and the edge terms of `f_uu` and `f_vv`,
/// `∫ ∂x (x² + y² + h²)^(−1/2) dy = −x·y / ((x² + h²)·r)` and the same with `x`, `y` swapped
/// (`x, y ≠ 0`); `|·|` of the parts summed into `mag` for the rounding bound (`asinh(q)` as
/// `ln(q + sqrt(1 + q²))` loses relative precision for small `q`, but only to an absolute
/// `~ε·|x|`, which `mag` covers).
#[inline(always)]
fn corner_terms(x: f64, y: f64, h: f64, mag: &mut f64) -> [f64; 3] {
    let (x2, y2, h2) = (x * x, y * y, h * h);
    let r = (x2 + y2 + h2).sqrt();
    let (ax, ay) = (x.abs(), y.abs());
    let (t1, rho_y, rho_x) = if h > 0.0 {
        (
            h * (x * y / (h * r)).atan(),
            (x2 + h2).sqrt(),
            (y2 + h2).sqrt(),
        )
    } else {
        (0.0, ax, ay)
    };
    // x·asinh(y/ρ_y) = sgn(x)·sgn(y)·|x|·ln((|y| + r)/ρ_y) (x, y, ρ > 0 here).
    let sg = if (x < 0.0) != (y < 0.0) { -1.0 } else { 1.0 };
    let t2 = ax * ((ay + r) / rho_y).ln();
    let t3 = ay * ((ax + r) / rho_x).ln();
    *mag += t1.abs() + t2 + t3 + r;
    let xy_r = x * y / r;
    [
        t1 - sg * (t2 + t3),
        -xy_r / (rho_y * rho_y),
        -xy_r / (rho_x * rho_x),
    ]
}

/// The two faces of `n` perpendicular to axis `ax` (each facing the slab of `s` beyond it):
/// `Σ ∫_{R'} Ω/4π dx` by the **small-node expansion**, with a rigorous bound on its truncation
/// error; `None` when a face with area reaches the slab's lateral boundary (the bound is infinite
/// there). `n` lies inside `s`.
///
/// By reciprocity a face's slab integral is `∫∫_face f(u, v) du dv / 4π` (module docs), with the
/// irradiance `f(u, v) = ∫∫_R k(a − u, b − v) da db` over the slab's lateral rectangle `R` and
/// `k(x, y) = φ₀ − φ_D`, `φ_c = (x² + y² + c²)^(−1/2)` (the depth `D` integrated out). The face
/// `[u ± α] × [v ± β]` is integrated by the midpoint rule with its second-order correction,
/// `A·(f + α²/6·f_uu + β²/6·f_vv)` at the face centre, exact for cubics; the remainder is
/// `≤ A·(M₄₀α⁴/120 + M₀₄β⁴/120 + M₂₂α²β²/36 + (M₃₁α³β + M₁₃αβ³)/48)` with `M_ij` bounds of
/// `|∂u^i ∂v^j f|` over the face (Taylor to third order; odd terms integrate to 0). The
/// derivatives reduce to edge and corner terms of `R` — `f_uu = [∫ ∂x k(x, y) dy]` over the two
/// `u` edges (closed form: [`edge_term`]), `f_uuuu` the same with `∂x³ k`, the mixed ones `∂²k`
/// at the four corners — and the directional derivatives of the 3-D potential `1/|X|` are
/// bounded by `n!/|X|^(n+1)` (Legendre's generating function), so with `g` a face's distance to
/// an edge and `r` to a corner: `M₄₀ ≤ Σ_edges (5.32/g³ + 3π/(g² + D²)^(3/2))` (the first part `∫ |∂x³ φ₀| dy`, computed
/// once: [`C3_EDGE`]; the second `∫ 6/|X|⁴ dy`) and `M₃₁, M₂₂, M₁₃ ≤ Σ_corners (2/r³ + 2/(r² + D²)^(3/2))`. A face of size `s` at distance `d ≥ s` from the slab's
/// lateral edges, in a slab of width `W`, gets a relative bound of about `0.01·(s/d)⁴·d/W`: most
/// nodes of a big tree qualify. The two faces share the lateral point and the `φ₀` terms.
pub(crate) fn pair_expansion(n: &Box3, s: &Box3, ax: usize) -> Option<(f64, f64)> {
    let p = Pair::new(n, s, ax)?;
    if p.faces == 0 || !(p.u[1] > p.u[0] && p.v[1] > p.v[0]) {
        return Some((0.0, 0.0));
    }
    let (v, round) = p.value(p.u, p.v);
    Some((v, p.bound()(1, 1) + round))
}

/// The sub-face grids `(k_u, k_v)` [`pair_expansion_within`] tries, fewest cells first: at most
/// 16 (each costs one expansion; the closed form or quadrature it replaces costs 10–50).
const GRIDS: [(usize, usize); 15] = [
    (1, 1),
    (2, 1),
    (1, 2),
    (4, 1),
    (2, 2),
    (1, 4),
    (8, 1),
    (4, 2),
    (2, 4),
    (1, 8),
    (16, 1),
    (8, 2),
    (4, 4),
    (2, 8),
    (1, 16),
];

/// [`pair_expansion`] with the faces cut into a grid of `k_u × k_v` equal sub-faces (each
/// expanded about its own centre, the bounds summed), the first grid of [`GRIDS`] whose bound is
/// at most `budget`; `None` when none gets there or a face reaches the slab's lateral boundary.
pub(crate) fn pair_expansion_within(
    n: &Box3,
    s: &Box3,
    ax: usize,
    budget: f64,
) -> Option<(f64, f64)> {
    let p = Pair::new(n, s, ax)?;
    if p.faces == 0 || !(p.u[1] > p.u[0] && p.v[1] > p.v[0]) {
        return Some((0.0, 0.0));
    }
    // The grid of the fewest sub-faces (powers of two per axis) whose bound meets the budget.
    let b = p.bound();
    let (ku, kv, bound) = GRIDS
        .iter()
        .map(|&(ku, kv)| (ku, kv, b(ku, kv)))
        .find(|&(_, _, bd)| bd <= budget)?;
    let (mut value, mut round) = (0.0, 0.0);
    for i in 0..ku {
        for j in 0..kv {
            let (v, r) = p.value(cell(p.u, i, ku), cell(p.v, j, kv));
            value += v;
            round += r;
        }
    }
    Some((value, bound + round))
}

/// `x^(3/2)`.
#[inline(always)]
fn pow_1_5(x: f64) -> f64 {
    x * x.sqrt()
}

/// The `i`-th of `k` equal parts of `[a, b]` (the last ending exactly at `b`).
#[inline]
fn cell(r: [f64; 2], i: usize, k: usize) -> [f64; 2] {
    let w = (r[1] - r[0]) / k as f64;
    let hi = if i + 1 == k {
        r[1]
    } else {
        r[0] + w * (i + 1) as f64
    };
    [r[0] + w * i as f64, hi]
}

/// The two faces of a node perpendicular to one axis, for the expansion: the face rectangle
/// `u × v`, the slab's lateral rectangle `su × sv`, the depths of the slabs beyond the two faces
/// and how many of them are positive.
struct Pair {
    u: [f64; 2],
    v: [f64; 2],
    su: [f64; 2],
    sv: [f64; 2],
    depths: [f64; 2],
    faces: usize,
}

impl Pair {
    /// `None` when a face reaches the slab's lateral boundary (and has area).
    fn new(n: &Box3, s: &Box3, ax: usize) -> Option<Pair> {
        let (iu, iv) = ((ax + 1) % 3, (ax + 2) % 3);
        let depths = [n.lo[ax] - s.lo[ax], s.hi[ax] - n.hi[ax]];
        let p = Pair {
            u: [n.lo[iu], n.hi[iu]],
            v: [n.lo[iv], n.hi[iv]],
            su: [s.lo[iu], s.hi[iu]],
            sv: [s.lo[iv], s.hi[iv]],
            depths,
            faces: depths.iter().filter(|&&d| d > 0.0).count(),
        };
        let area = p.u[1] > p.u[0] && p.v[1] > p.v[0];
        let inside = p.u[0] > p.su[0] && p.u[1] < p.su[1] && p.v[0] > p.sv[0] && p.v[1] < p.sv[1];
        (inside || !area || p.faces == 0).then_some(p)
    }

    /// Both faces' integrals over the sub-face `u × v` (`/4π`), by the corrected midpoint rule,
    /// and the bound of its rounding error.
    fn value(&self, u: [f64; 2], v: [f64; 2]) -> (f64, f64) {
        let (al, be) = (0.5 * (u[1] - u[0]), 0.5 * (v[1] - v[0]));
        let (cu, cv) = (0.5 * (u[0] + u[1]), 0.5 * (v[0] + v[1]));
        // Irradiance at the centre, the signed corner sum of `m(x, y, D) − m(x, y, 0)` of
        // `SlabFrame::irradiance`, and its second derivatives `f_uu = J(U₂ − u) − J(U₁ − u)` with
        // `J(x)` the edge term between the `v` limits (`φ₀`'s minus `φ_D`'s; the edge term is
        // even under `(x, y) → (−x, −y)`, so the same corner offsets and signs serve): both faces
        // at once, the `h = 0` terms counted once per face.
        let xs = [(cu - self.su[0], 1.0), (cu - self.su[1], -1.0)];
        let ys = [(cv - self.sv[0], 1.0), (cv - self.sv[1], -1.0)];
        let (mut f, mut f_uu, mut f_vv, mut mag) = (0.0, 0.0, 0.0, 0.0);
        let nf = self.faces as f64;
        for &(x, sx) in &xs {
            for &(y, sy) in &ys {
                let [m0, eu0, ev0] = corner_terms(x, y, 0.0, &mut mag);
                let (mut m, mut eu, mut ev) = (-nf * m0, nf * eu0, nf * ev0);
                for &d in &self.depths {
                    if d > 0.0 {
                        let [md, eud, evd] = corner_terms(x, y, d, &mut mag);
                        m += md;
                        eu -= eud;
                        ev -= evd;
                    }
                }
                let sxy = sx * sy;
                f += sxy * m;
                f_uu += sxy * eu;
                f_vv += sxy * ev;
            }
        }
        let area = 4.0 * al * be;
        let value = area * (f + (al * al * f_uu + be * be * f_vv) / 6.0);
        // Rounding: each term's parts are within a few ulps (`mag` sums their magnitudes, the
        // shared `m(·, 0)` once for both faces: hence the 2), and so is the correction (itself
        // no larger than the value).
        let round = area * 16.0 * EPS * (2.0 * mag + f.abs());
        let scale = 1.0 / (4.0 * PI);
        (value * scale, round * scale)
    }

    /// The truncation bound of [`Pair::value`], summed over the `ku × kv` grid of equal
    /// sub-faces of the face, as a function of `(ku, kv)`: the derivative bounds are taken at the
    /// whole face's distances to the slab's edges and corners (no sub-face is nearer), per
    /// face, the `φ₀` and `φ_D` parts of each bounded apart (`φ_D`'s with `|X|² ≥ g² + D²`).
    fn bound(&self) -> impl Fn(usize, usize) -> f64 {
        let (u, v) = (self.u, self.v);
        let gu = [u[0] - self.su[0], self.su[1] - u[1]];
        let gv = [v[0] - self.sv[0], self.sv[1] - v[1]];
        let (mut m40, mut m04, mut mc) = (0.0, 0.0, 0.0);
        for &d in &self.depths {
            if d > 0.0 {
                let dd = d * d;
                let edge = |g: f64| C3_EDGE / (g * g * g) + 3.0 * PI / pow_1_5(g * g + dd);
                m40 += edge(gu[0]) + edge(gu[1]);
                m04 += edge(gv[0]) + edge(gv[1]);
                for g in gu {
                    for h in gv {
                        let r2 = g * g + h * h;
                        mc += 2.0 / pow_1_5(r2) + 2.0 / pow_1_5(r2 + dd);
                    }
                }
            }
        }
        let (al, be) = (0.5 * (u[1] - u[0]), 0.5 * (v[1] - v[0]));
        let area = 4.0 * al * be / (4.0 * PI);
        move |ku, kv| {
            let (a, b) = (al / ku as f64, be / kv as f64);
            let (a2, b2) = (a * a, b * b);
            area * (m40 * a2 * a2 / 120.0
                + m04 * b2 * b2 / 120.0
                + mc * (a2 * b2 / 36.0 + a * b * (a2 + b2) / 48.0))
        }
    }
}

/// `Σ_i ∫_{R'_i} Ω_i/4π dx` over the six faces of `n` (inside `s`, which has positive
/// thickness on every axis): each axis's two faces by the expansion ([`pair_expansion`], cut into
/// sub-faces by [`pair_expansion_within`] where needed) when its bound is below a third of
/// [`EXPANSION_MAX_REL_ERR`] of the node's whole integral `V(N) + Σ`, else by [`slab_integral`]
/// (closed form or quadrature).
pub(crate) fn interior_sum(n: &Box3, s: &Box3) -> f64 {
    let exp = [0, 1, 2].map(|ax| pair_expansion(n, s, ax));
    let lower = n.volume()
        + exp
            .iter()
            .flatten()
            .map(|&(v, b)| (v - b).max(0.0))
            .sum::<f64>();
    let budget = EXPANSION_MAX_REL_ERR / 3.0 * lower;
    let mut sum = 0.0;
    for (ax, e) in exp.into_iter().enumerate() {
        let refined = match e {
            Some((v, b)) if b <= budget => Some(v),
            Some(_) => pair_expansion_within(n, s, ax, budget).map(|(v, _)| v),
            None => None,
        };
        match refined {
            Some(v) => sum += v.max(0.0),
            None => sum += slab_integral_pair(n, s, ax),
        }
    }
    sum
}
