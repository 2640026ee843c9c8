//! The f32 SIROH filter of the binned split search: every plane priced in f32 with a rigorous
//! error bound, and only the planes that bound cannot rule out re-priced exactly (by the f64
//! [`SirohPricer`](super::pricer::SirohPricer)), so that the chosen split — plane and cost — is
//! the one the all-f64 search picks, bit for bit, while a node's bins need no f64 division.
//!
//! **The f32 price.** For a box B = [lo, hi] inside the scene S (not widened, see
//! [`Siroh32::new`]), in world units: slab depths `d_lo = lo − S.lo`, `d_hi = S.hi − hi` and edges
//! `e = hi − lo`, each one rounding of an exact non-negative difference (relative error ≤ u =
//! 2⁻²⁴); per face the slab term `G_a(d) = V(R')/A(R') = d / (2 + r_a·d)` with
//! `r_a = 2·(1/E_b + 1/E_c)` (E the scene's edges; the reference form `k(1 − q/(q + c·d))`
//! rewritten without its cancellation); and
//!
//! ```text
//! p = T / V(S),   T = Σ_a face_a·(G_a(d_lo,a) + G_a(d_hi,a) + e_a/3),   face_a = e_b·e_c
//! ```
//!
//! (`Σ face_a·e_a/3` is the box's volume). Every operation adds, multiplies or divides
//! non-negative values, so each f32 value is within a relative (1 ± c·u) of its exact value for
//! the count c of roundings behind it: 6 for a slab term, 14 for T, 18 for the scaled cost below
//! (constants included) — up to underflow, which adds at most 2⁻¹³⁰·max(1, L²) to T (L the
//! scene's longest edge, at most 2³⁰ here, so nothing overflows either). A bin's slab terms are
//! prepared once and joined by the minimum, which keeps the bound (G is increasing, so the
//! minimum of the bins' terms is within the bound of the union's). Costs are compared in units
//! of `C_I / V(S)`: `c' = p_P·C_T·V(S)/C_I + T_L·n_L + T_R·n_R`, in f32.
//!
//! **The reference.** The f64 path ([`Metric::siroh_p`](super::Metric::siroh_p)) is within a
//! relative 2⁻⁴⁵ of the formula's exact value plus an absolute error from its own cancellations
//! (slab depths and edges of normalised coordinates, `1 − q/(q + c·d)`): each at most about 2⁻⁵¹
//! in lengths normalised by the scene's longest edge, which moves p by at most about 2⁻⁴⁸·(the
//! sum of the node's normalised edges)/V(S), normalised; [`Siroh32::slack`] allows 2⁻⁴⁰ times
//! that.
//!
//! **The filter.** With `τ` = [`TAU`] (2⁻¹⁸ = 64u, well above both relative bounds) and `E` =
//! `n·`slack, every plane's f64 cost `C` and scaled f32 cost `c'` have
//! `|C·V(S)/C_I − c'| ≤ τ·c' + E`. Each of the f64 search's minimisers therefore has
//! `c' − τ·c' − E ≤ min(c' + τ·c' + E)`: pricing exactly every plane under that threshold, in the
//! f64 search's order (axes, then planes) and keeping the first strict minimum, gives its plane
//! and cost.

use glam::{Vec3A, Vec3Swizzles};

use super::box3::Box3;
use super::topdown::Bx;

/// The filter's relative bound on |f64 cost − f32 cost| / f32 cost (see the module docs).
pub(super) const TAU: f64 = 1.0 / (1u64 << 18) as f64;

/// Scene constants of the f32 price (see the module docs).
#[derive(Clone, Copy, Debug)]
pub(super) struct Siroh32 {
    slo: Vec3A,
    shi: Vec3A,
    /// Per axis `r_a = 2·(1/E_b + 1/E_c)`.
    r: Vec3A,
    /// V(S), world units, and its inverse.
    vol: f64,
    inv_vol: f64,
    /// The square of the least power of two at least the scene's longest edge.
    len2: f64,
}

/// A box prepared for the f32 price: its corners (joined exactly by min and max) and its slab
/// terms per face (joined by the minimum).
#[derive(Clone, Copy, Debug)]
pub(super) struct Bin32 {
    lo: Vec3A,
    hi: Vec3A,
    glo: Vec3A,
    ghi: Vec3A,
}

impl Bin32 {
    /// The identity of [`Bin32::join`] (never priced).
    pub(super) const EMPTY: Bin32 = Bin32 {
        lo: Vec3A::splat(f32::INFINITY),
        hi: Vec3A::splat(f32::NEG_INFINITY),
        glo: Vec3A::splat(f32::INFINITY),
        ghi: Vec3A::splat(f32::INFINITY),
    };

    #[inline(always)]
    pub(super) fn join(self, o: &Bin32) -> Bin32 {
        Bin32 {
            lo: self.lo.min(o.lo),
            hi: self.hi.max(o.hi),
            glo: self.glo.min(o.glo),
            ghi: self.ghi.min(o.ghi),
        }
    }

    /// The box (exact: the union of the joined boxes).
    #[inline(always)]
    pub(super) fn bx(&self) -> Bx {
        Bx {
            min: self.lo,
            max: self.hi,
        }
    }
}

impl Siroh32 {
    /// The constants for SIROH over scene box `scene` (the metric's, not thickened), or `None`
    /// where the filter does not apply and the f64 path prices every plane: a scene widened on
    /// some axis (flat), a non-finite one, or one whose scaled volume or slab constants are not
    /// normal f32 numbers.
    pub(super) fn new(scene: &Box3) -> Option<Siroh32> {
        if !scene.is_finite() || scene.is_empty() {
            return None;
        }
        let (thick, widened) = scene.thickened_axes();
        if widened.iter().any(|&w| w) || thick != *scene {
            return None;
        }
        let lo = scene.lo.as_vec3();
        let hi = scene.hi.as_vec3();
        // The scene's corners must be f32 values (they are: the union of f32 boxes).
        if lo.as_dvec3() != scene.lo || hi.as_dvec3() != scene.hi {
            return None;
        }
        let e = scene.extent();
        let len = e.max_element();
        // World units: T stays far from f32's overflow, and underflow within the slack.
        if !(len >= f64::powi(2.0, -20) && len <= f64::powi(2.0, 30)) {
            return None;
        }
        let len_pow2 = f64::powi(2.0, len.log2().ceil() as i32).max(len);
        let r = glam::DVec3::new(
            2.0 * (1.0 / e.y + 1.0 / e.z),
            2.0 * (1.0 / e.z + 1.0 / e.x),
            2.0 * (1.0 / e.x + 1.0 / e.y),
        );
        let r32 = r.as_vec3();
        let vol = e.x * e.y * e.z;
        if !(r32.x.is_normal() && r32.y.is_normal() && r32.z.is_normal() && vol > 0.0) {
            return None;
        }
        Some(Siroh32 {
            slo: lo.into(),
            shi: hi.into(),
            r: r32.into(),
            vol,
            inv_vol: 1.0 / vol,
            len2: len_pow2 * len_pow2,
        })
    }

    /// A non-empty box inside the scene, prepared.
    #[inline(always)]
    pub(super) fn prep(&self, b: &Bx) -> Bin32 {
        let two = Vec3A::splat(2.0);
        let dl = b.min - self.slo;
        let dh = self.shi - b.max;
        Bin32 {
            lo: b.min,
            hi: b.max,
            glo: dl / (two + self.r * dl),
            ghi: dh / (two + self.r * dh),
        }
    }

    /// `T = p·V(S)` of a prepared (joined) box, in f32.
    #[inline(always)]
    pub(super) fn t(&self, a: &Bin32) -> f32 {
        let e = a.hi - a.lo;
        let face = e.yzx() * e.zxy();
        let w = a.glo + a.ghi + e * (1.0 / 3.0);
        face.dot(w)
    }

    /// V(S): a probability times it is a [`Siroh32::t`].
    #[inline(always)]
    pub(super) fn vol(&self) -> f64 {
        self.vol
    }

    /// 1 / V(S).
    #[inline(always)]
    pub(super) fn inv_vol(&self) -> f64 {
        self.inv_vol
    }

    /// The absolute slack per primitive, in units of T, of the f64 path against the SIROH
    /// formula for any box inside `node`, plus underflow in either path (see the module docs).
    #[inline(always)]
    pub(super) fn slack(&self, node: &Bx) -> f64 {
        let e = glam::Vec3::from(node.max - node.min).as_dvec3();
        // 2^-40 · (Σ normalised edges) / V_n, in T units: · V(S) = · L³, edges / L → · L².
        f64::powi(2.0, -40) * (e.x + e.y + e.z) * 1.01 * self.len2
            + f64::powi(2.0, -130) * self.len2.max(1.0)
    }
}
