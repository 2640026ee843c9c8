//! Node-visit probabilities under the three cost metrics of SPEC §2, in f64, and the [`Metric`]
//! cost function the split searches call.
//!
//! Every probability is relative to the **scene** box S (the root's box), never the parent.
//!
//! Degenerate input, all finite and documented (never NaN, never a panic):
//! - The node is clipped to S first (a node poking out of S by rounding counts only its inside).
//! - For the volume-based metrics (SIROH, exact) S is widened, symmetrically about its centre, to a
//!   minimum thickness on every axis: the largest of [`MIN_SCENE_THICKNESS_REL`] × its longest edge,
//!   [`MIN_SCENE_THICKNESS_COORD`] × its largest coordinate magnitude and [`MIN_SCENE_THICKNESS_ABS`],
//!   so a flat (V(S) = 0) or point scene still has a volume. Nodes keep their own (possibly zero)
//!   thickness, except on a widened axis: where the scene is flat every node is taken to span the
//!   widened scene (in a flat scene every node spans its zero thickness), and where it is thin but
//!   not flat every node grows by the scene's own widening on each side (clipped to it), so that a
//!   node spanning the scene spans the widened one and the price is continuous as the scene's
//!   thickness crosses the minimum ([`Box3::node_in_thickened`]); the root still has p = 1. Should the volume
//!   still be 0 or not finite, every node gets p = 1.
//! - SAH on a scene of zero surface area (a point, or a segment) gives p = 1 for every node.
//! - A slab R'_i of zero depth (the node touches the scene boundary on that side) contributes 0.
//! - An empty node gives 0; a node or scene with a non-finite coordinate gives 1 (the pessimistic
//!   value: "always visited").

use glam::DVec3;

pub use super::box3::{
    Box3, MIN_SCENE_THICKNESS_ABS, MIN_SCENE_THICKNESS_COORD, MIN_SCENE_THICKNESS_REL,
};
use super::exact;
use super::rayfield::RayField;
use super::{BuildConfig, Heuristic};
use crate::geom::Aabb;

/// Common guards: `Some(p)` when the answer is fixed by a degenerate case, else the node clipped
/// to the scene.
fn guard(node: &Box3, scene: &Box3) -> Result<Box3, f64> {
    if !node.is_finite() || !scene.is_finite() {
        return Err(1.0);
    }
    if node.is_empty() {
        return Err(0.0);
    }
    let n = node.clip(scene);
    if n.is_empty() {
        return Err(0.0);
    }
    Ok(n)
}

/// SAH visit probability A(N) / A(S) (see the module docs for degenerate cases).
pub fn p_sah(node: &Box3, scene: &Box3) -> f64 {
    let n = match guard(node, scene) {
        Ok(n) => n,
        Err(p) => return p,
    };
    let a_s = scene.area();
    if a_s <= 0.0 {
        return 1.0;
    }
    (n.area() / a_s).min(1.0)
}

/// The six slabs R'_i of SPEC §2 for node `n` (already clipped) in scene `s`: for each axis and side,
/// `(axis, slab box)`. The slab is the part of S beyond that face plane of N.
pub(crate) fn slabs(n: &Box3, s: &Box3) -> [(usize, Box3); 6] {
    let mut out = [(0, *s); 6];
    for ax in 0..3 {
        let mut lo_slab = *s;
        lo_slab.hi[ax] = n.lo[ax];
        let mut hi_slab = *s;
        hi_slab.lo[ax] = n.hi[ax];
        out[2 * ax] = (ax, lo_slab);
        out[2 * ax + 1] = (ax, hi_slab);
    }
    out
}

/// Area of the face of `n` perpendicular to `ax`.
fn face_area(n: &Box3, ax: usize) -> f64 {
    let e = n.extent();
    let (u, v) = ((ax + 1) % 3, (ax + 2) % 3);
    e[u] * e[v]
}

/// SIROH visit probability (Fabianowski et al. 2009 as reconstructed in SPEC §2):
/// `(V(N) + Σ_i V(R'_i)·A(N_i)/A(R'_i)) / V(S)`, with S thickened (module docs).
pub fn p_siroh(node: &Box3, scene: &Box3) -> f64 {
    interior_probability(node, scene, |n, s| {
        per_slab(n, s, |n, r, ax| r.volume() * face_area(n, ax) / r.area())
    })
}

/// Exact interior visit probability: `(V(N) + Σ_i ∫_{R'_i} Ω_i(x)/4π dx) / V(S)`, evaluated to
/// better than 1e-4 relative error for nodes down to 1e-8 of the scene extent (see
/// [`exact`](super::exact) for how), with S thickened (module docs).
pub fn p_exact(node: &Box3, scene: &Box3) -> f64 {
    interior_probability(node, scene, exact::interior_sum)
}

/// [`p_exact`] with every face through the closed form or the quadrature, never the small-node
/// expansion: the reference the expansion is checked against (tests, `build_bench`).
#[doc(hidden)]
pub fn p_exact_unexpanded(node: &Box3, scene: &Box3) -> f64 {
    interior_probability(node, scene, |n, s| per_slab(n, s, exact::slab_integral))
}

/// `Σ slab_term(N, R'_i, axis)` over the slabs of positive volume.
fn per_slab(n: &Box3, s: &Box3, slab_term: impl Fn(&Box3, &Box3, usize) -> f64) -> f64 {
    let mut total = 0.0;
    for (ax, r) in slabs(n, s) {
        if r.volume() > 0.0 {
            total += slab_term(n, &r, ax);
        }
    }
    total
}

/// The interior-origin visit probability shared by SIROH and the exact metric:
/// `(V(N) + slab_sum(N, S)) / V(S)`, `slab_sum` the sum of the slab terms over the slabs of
/// positive volume, with S thickened, the node spanning the widened axes, and the degenerate cases
/// of the module docs.
fn interior_probability(node: &Box3, scene: &Box3, slab_sum: impl Fn(&Box3, &Box3) -> f64) -> f64 {
    let (s, grow) = scene.thickened_by();
    if node.is_empty() && node.is_finite() {
        return 0.0;
    }
    let n = match guard(&scene.node_in_thickened(node, &s, grow), &s) {
        Ok(n) => n,
        Err(p) => return p,
    };
    let v_s = s.volume();
    if !(v_s > 0.0 && v_s.is_finite()) {
        return 1.0;
    }
    let p = (n.volume() + slab_sum(&n, &s)) / v_s;
    if p.is_finite() {
        p.clamp(0.0, 1.0)
    } else {
        1.0
    }
}

/// A cost metric prepared for one scene: the visit probability the split searches call.
///
/// SAH and SIROH have fast paths for the builder's inner loop (boxes inside the scene box): SIROH
/// works in coordinates normalised by the thickened scene's longest edge, through [`SirohBox`] (the
/// split searches use that directly, see [`Metric::siroh_prepare`]). A test checks both against
/// [`p_sah`] and [`p_siroh`].
#[derive(Clone, Copy, Debug)]
pub struct Metric {
    heuristic: Heuristic,
    scene: Box3,
    /// 1 / A(S), or 0 when A(S) = 0 (then SAH returns 1).
    inv_area: f64,
    siroh: SirohConsts,
    /// The fitted metric's field ([`Heuristic::Rays`]).
    rays: Option<&'static RayField>,
}

/// Scene constants of the SIROH fast path (normalised units).
#[derive(Clone, Copy, Debug)]
struct SirohConsts {
    /// Lower corner of the thickened scene (world units).
    lo: DVec3,
    /// 1 / longest edge of the thickened scene.
    inv_len: f64,
    /// Thickened scene extent, normalised.
    ext: DVec3,
    /// Axes on which the scene is flat (nodes span the widened scene there) and thin but not
    /// flat (nodes grow by `grow_n` on each side there), [`Box3::node_in_thickened`].
    flat: glam::BVec3,
    thin: glam::BVec3,
    grow_n: DVec3,
    any_widened: bool,
    /// Per face (three lower faces, then three upper): product `q` and sum `c` of the other two
    /// normalised scene extents, and `k = q / (2c)`.
    q: [f64; 6],
    c: [f64; 6],
    k: [f64; 6],
    /// 1 / V(S), normalised.
    inv_vol: f64,
}

impl SirohConsts {
    fn new(scene: &Box3) -> Self {
        let (s, grow) = scene.thickened_by();
        let e0 = scene.extent();
        let flat =
            glam::BVec3::new(e0.x == 0.0, e0.y == 0.0, e0.z == 0.0) & grow.cmpgt(DVec3::ZERO);
        let thin = grow.cmpgt(DVec3::ZERO) & !flat;
        let e = s.extent();
        let len = e.max_element();
        let inv_len = if len > 0.0 && len.is_finite() {
            1.0 / len
        } else {
            0.0
        };
        let ext = e * inv_len;
        let q = DVec3::new(ext.y * ext.z, ext.z * ext.x, ext.x * ext.y);
        let c = DVec3::new(ext.y + ext.z, ext.z + ext.x, ext.x + ext.y);
        let v = ext.x * ext.y * ext.z;
        Self {
            lo: s.lo,
            inv_len,
            ext,
            flat,
            thin,
            grow_n: grow * inv_len,
            any_widened: (flat | thin).any(),
            q: [q.x, q.y, q.z, q.x, q.y, q.z],
            c: [c.x, c.y, c.z, c.x, c.y, c.z],
            k: {
                // c = 0 only for a scene of no finite extent (then every p is 1 regardless).
                let k = DVec3::select(c.cmpgt(DVec3::ZERO), 0.5 * q / c, DVec3::ZERO);
                [k.x, k.y, k.z, k.x, k.y, k.z]
            },
            inv_vol: if v > 0.0 && v.is_finite() {
                1.0 / v
            } else {
                0.0
            },
        }
    }

    /// `b` (corners in world units) prepared for [`SirohConsts::p_prepared`].
    #[inline(always)]
    fn prepare(&self, min: DVec3, max: DVec3) -> SirohBox {
        let lo = ((min - self.lo) * self.inv_len).clamp(DVec3::ZERO, self.ext);
        let hi = ((max - self.lo) * self.inv_len).clamp(DVec3::ZERO, self.ext);
        let (lo, hi) = if self.any_widened {
            // Monotone in the corners (a subtraction, an addition and clamps), so that the
            // prepared union stays the element-wise minimum of the keys.
            let lo = DVec3::select(self.thin, (lo - self.grow_n).max(DVec3::ZERO), lo);
            let hi = DVec3::select(self.thin, (hi + self.grow_n).min(self.ext), hi);
            (
                DVec3::select(self.flat, DVec3::ZERO, lo),
                DVec3::select(self.flat, self.ext, hi),
            )
        } else {
            (lo, hi)
        };
        // Slab of depth d beyond a face perpendicular to axis a: V = d·q_a, A = 2(q_a + d·c_a), so
        // V/A = (q_a/2)·d / (q_a + c_a·d) = k_a·(1 − q_a / (q_a + c_a·d)), k_a = q_a/(2c_a) > 0:
        // one division, and every step a correctly rounded operation monotone in d (c·d and q + ·
        // rise, q / · falls, 1 − · rises, k·· rises), so the term is exactly non-decreasing in d,
        // and d = 0 gives exactly 0 (q / q = 1). The cancellation in 1 − · for a shallow slab costs
        // at most an absolute k_a·2^-53 in a term that the node's own volume or its opposite slab
        // (depth ≥ half the scene's on one side) outweighs; the reference test bounds it at 1e-12
        // relative to p_siroh.
        let d = [
            lo.x,
            lo.y,
            lo.z,
            self.ext.x - hi.x,
            self.ext.y - hi.y,
            self.ext.z - hi.z,
        ];
        let mut g = [0.0; 6];
        for k in 0..6 {
            g[k] = self.k[k] * (1.0 - self.q[k] / (self.q[k] + self.c[k] * d[k]));
        }
        SirohBox {
            key: [lo.x, lo.y, lo.z, -hi.x, -hi.y, -hi.z],
            g,
        }
    }

    /// `(V(N) + Σ_i A(N_i)·V(R'_i)/A(R'_i)) / V(S)` from a prepared box.
    #[inline(always)]
    fn p_prepared(&self, b: &SirohBox) -> f64 {
        if self.inv_vol == 0.0 {
            return 1.0;
        }
        let k = &b.key;
        let e = (-DVec3::new(k[3], k[4], k[5]) - DVec3::new(k[0], k[1], k[2])).max(DVec3::ZERO);
        let g = &b.g;
        let slabs = DVec3::new(g[0] + g[3], g[1] + g[4], g[2] + g[5]);
        let face = DVec3::new(e.y * e.z, e.z * e.x, e.x * e.y);
        let p = (e.x * e.y * e.z + face.dot(slabs)) * self.inv_vol;
        if p.is_finite() {
            p.clamp(0.0, 1.0)
        } else {
            1.0
        }
    }
}

/// A box prepared for the SIROH fast path: its corners normalised and clamped to the thickened
/// scene, and per face the slab term `G(d) = V(R')/A(R')` of the slab of depth `d` beyond it.
/// Normalisation and `G` are exactly monotone (module code), so the prepared union of two boxes is
/// the element-wise minimum of their keys (`lo` and `-hi` per axis) and terms — bit for bit what
/// preparing the union box gives, with no division: a split search prepares each primitive or bin
/// once and prices every prefix and suffix of them with a few multiplications.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(align(16))]
pub(crate) struct SirohBox {
    key: [f64; 6],
    g: [f64; 6],
}

impl SirohBox {
    /// The identity of [`SirohBox::union`] (never priced).
    pub(crate) const EMPTY: SirohBox = SirohBox {
        key: [f64::INFINITY; 6],
        g: [f64::INFINITY; 6],
    };

    /// The prepared union of two prepared boxes.
    #[inline(always)]
    pub(crate) fn union(self, o: SirohBox) -> SirohBox {
        let mut u = self;
        for k in 0..6 {
            // `a < b ? a : b`, not `f64::min`: one instruction, and no NaN can occur here.
            u.key[k] = if o.key[k] < u.key[k] {
                o.key[k]
            } else {
                u.key[k]
            };
            u.g[k] = if o.g[k] < u.g[k] { o.g[k] } else { u.g[k] };
        }
        u
    }
}

impl Metric {
    /// The metric `heuristic` over scene box `scene`.
    pub fn new(heuristic: Heuristic, scene: &Aabb) -> Self {
        let scene = Box3::from(scene);
        let a = scene.area();
        Self {
            heuristic,
            scene,
            inv_area: if a > 0.0 && a.is_finite() {
                1.0 / a
            } else {
                0.0
            },
            siroh: SirohConsts::new(&scene),
            rays: None,
        }
    }

    /// The metric `heuristic` over `scene`, the fitted metric's field taken from `cfg` (where
    /// `heuristic` is [`Heuristic::Rays`] and `cfg` has no field, every probability is NaN:
    /// [`BuildConfig::check`] refuses such a build).
    pub fn with_config(heuristic: Heuristic, cfg: &BuildConfig, scene: &Aabb) -> Self {
        Self {
            rays: cfg.rays,
            ..Self::new(heuristic, scene)
        }
    }

    /// [`Metric::with_config`] for `cfg`'s own heuristic.
    pub fn for_config(cfg: &BuildConfig, scene: &Aabb) -> Self {
        Self::with_config(cfg.heuristic, cfg, scene)
    }

    /// SAH fast path for a non-empty box inside the scene box (what [`Metric::visit_probability`]
    /// gives it under SAH).
    #[inline(always)]
    pub(crate) fn sah_p(&self, min: glam::Vec3A, max: glam::Vec3A) -> f64 {
        if self.inv_area == 0.0 {
            return 1.0;
        }
        let e = DVec3::from(glam::Vec3::from(max)) - DVec3::from(glam::Vec3::from(min));
        (2.0 * (e.x * e.y + e.y * e.z + e.z * e.x) * self.inv_area).min(1.0)
    }

    /// 1 / A(S) when the scene has a positive area (else SAH gives every box p = 1).
    #[inline(always)]
    pub(crate) fn sah_inv_area(&self) -> Option<f64> {
        (self.inv_area != 0.0).then_some(self.inv_area)
    }

    /// A non-empty box (world corners) prepared for [`Metric::siroh_p`]; prepared boxes combine
    /// with [`SirohBox::union`].
    #[inline(always)]
    pub(crate) fn siroh_prepare(&self, min: glam::Vec3A, max: glam::Vec3A) -> SirohBox {
        #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
        if !self.siroh.any_widened {
            return siroh_prepare_sse2(&self.siroh, min, max);
        }
        self.siroh_prepare_scalar(min, max)
    }

    /// [`Metric::siroh_prepare`] one element at a time.
    #[inline(always)]
    pub(crate) fn siroh_prepare_scalar(&self, min: glam::Vec3A, max: glam::Vec3A) -> SirohBox {
        self.siroh.prepare(
            DVec3::from(glam::Vec3::from(min)),
            DVec3::from(glam::Vec3::from(max)),
        )
    }

    /// SIROH visit probability of a prepared box: what [`Metric::visit_probability`] gives the
    /// box under SIROH, bit for bit.
    #[inline(always)]
    pub(crate) fn siroh_p(&self, b: &SirohBox) -> f64 {
        self.siroh.p_prepared(b)
    }

    /// [`Metric::siroh_p`] of two prepared boxes at once (bit for bit the same values): with SSE2
    /// (in the x86-64 baseline) the two boxes share the two f64 lanes of every operation.
    #[inline(always)]
    pub(crate) fn siroh_p2(&self, a: &SirohBox, b: &SirohBox) -> (f64, f64) {
        #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
        if self.siroh.inv_vol != 0.0 {
            return siroh_p2_sse2(a, b, self.siroh.inv_vol);
        }
        (self.siroh_p(a), self.siroh_p(b))
    }

    /// The binned search's f32 filter for this scene ([`super::filter`]), where it applies (the
    /// scene not widened and of positive volume).
    pub(super) fn siroh32(&self) -> Option<super::filter::Siroh32> {
        if self.siroh.any_widened || self.siroh.inv_vol == 0.0 {
            return None;
        }
        super::filter::Siroh32::new(&self.scene)
    }

    /// The fitted metric's field, when it has one.
    pub(crate) fn rays_field(&self) -> Option<&'static RayField> {
        self.rays
    }

    /// Which metric this is.
    pub fn heuristic(&self) -> Heuristic {
        self.heuristic
    }

    /// Probability that a ray visits a node with box `b`, relative to the scene box.
    #[inline(always)]
    pub fn visit_probability(&self, b: &Aabb) -> f64 {
        if b.is_empty() {
            return 0.0;
        }
        match self.heuristic {
            // Fast paths: the builder's boxes lie inside the scene box.
            Heuristic::Sah => self.sah_p(b.min.into(), b.max.into()),
            Heuristic::Siroh => self
                .siroh
                .p_prepared(&self.siroh.prepare(b.min.as_dvec3(), b.max.as_dvec3())),
            Heuristic::Exact => p_exact(&Box3::from(b), &self.scene),
            Heuristic::Rays => self.rays.map_or(f64::NAN, |f| f.p(&Box3::from(b))),
        }
    }
}

/// [`SirohConsts::p_prepared`] of `a` and `b` (lanes 0 and 1), the same operations in the same
/// order (`inv_vol` > 0), so the same values bit for bit: `-k - l` for the edges, `max(e, 0)`
/// (keys are finite), and `min(p, 1)` before `max(·, 0)`, which gives 1 for a NaN or infinite p as
/// the `is_finite` test does.
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
#[inline(always)]
fn siroh_p2_sse2(a: &SirohBox, b: &SirohBox, inv_vol: f64) -> (f64, f64) {
    use std::arch::x86_64::*;
    // SAFETY: the intrinsics need SSE2, which this function is compiled for (its `cfg`); they
    // only compute on values.
    unsafe {
        let lanes = |k: usize| (_mm_set_pd(b.key[k], a.key[k]), _mm_set_pd(b.g[k], a.g[k]));
        let zero = _mm_setzero_pd();
        let sign = _mm_set1_pd(-0.0);
        let (k0, g0) = lanes(0);
        let (k1, g1) = lanes(1);
        let (k2, g2) = lanes(2);
        let (k3, g3) = lanes(3);
        let (k4, g4) = lanes(4);
        let (k5, g5) = lanes(5);
        let edge =
            |hi: __m128d, lo: __m128d| _mm_max_pd(_mm_sub_pd(_mm_xor_pd(hi, sign), lo), zero);
        let (ex, ey, ez) = (edge(k3, k0), edge(k4, k1), edge(k5, k2));
        let (sx, sy, sz) = (_mm_add_pd(g0, g3), _mm_add_pd(g1, g4), _mm_add_pd(g2, g5));
        let (fx, fy, fz) = (_mm_mul_pd(ey, ez), _mm_mul_pd(ez, ex), _mm_mul_pd(ex, ey));
        let dot = _mm_add_pd(
            _mm_add_pd(_mm_mul_pd(fx, sx), _mm_mul_pd(fy, sy)),
            _mm_mul_pd(fz, sz),
        );
        let vol = _mm_mul_pd(_mm_mul_pd(ex, ey), ez);
        let p = _mm_mul_pd(_mm_add_pd(vol, dot), _mm_set1_pd(inv_vol));
        let p = _mm_max_pd(_mm_min_pd(p, _mm_set1_pd(1.0)), zero);
        (_mm_cvtsd_f64(p), _mm_cvtsd_f64(_mm_unpackhi_pd(p, p)))
    }
}

/// [`SirohConsts::prepare`] for a scene that was not widened, with SSE2: the same operations in
/// the same order on pairs of lanes (three divisions of two lanes each instead of six of one).
/// Every element equals the scalar one; only the sign of a zero may differ (`max(x, 0)` of the
/// scalar code keeps either zero), which changes no visit probability.
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
#[inline(always)]
fn siroh_prepare_sse2(k: &SirohConsts, min: glam::Vec3A, max: glam::Vec3A) -> SirohBox {
    use std::arch::x86_64::*;
    let mut out = SirohBox {
        key: [0.0; 6],
        g: [0.0; 6],
    };
    // SAFETY: SSE2 is compiled for (the `cfg`). The loads and stores each cover elements k, k + 1
    // of a 6-element array, k in {0, 2, 4}; everything else computes on values.
    unsafe {
        let (min, max): (__m128, __m128) = (min.into(), max.into());
        let zero = _mm_setzero_pd();
        let sign = _mm_set1_pd(-0.0);
        let inv_len = _mm_set1_pd(k.inv_len);
        let (slo_xy, slo_z) = (_mm_set_pd(k.lo.y, k.lo.x), _mm_set_sd(k.lo.z));
        let (ext_xy, ext_z) = (_mm_set_pd(k.ext.y, k.ext.x), _mm_set_sd(k.ext.z));
        // ((v - lo) · inv_len).clamp(0, ext) on [x, y] and [z, -].
        let norm = |v: __m128| {
            let xy = _mm_cvtps_pd(v);
            let z = _mm_cvtps_pd(_mm_movehl_ps(v, v));
            let f = |c: __m128d, lo: __m128d, ext: __m128d| {
                _mm_min_pd(
                    _mm_max_pd(_mm_mul_pd(_mm_sub_pd(c, lo), inv_len), zero),
                    ext,
                )
            };
            (f(xy, slo_xy, ext_xy), f(z, slo_z, ext_z))
        };
        let (lo_xy, lo_z) = norm(min);
        let (hi_xy, hi_z) = norm(max);
        // Slab depths [lo.x, lo.y], [lo.z, ext.x - hi.x], [ext.y - hi.y, ext.z - hi.z].
        let (dh_xy, dh_z) = (_mm_sub_pd(ext_xy, hi_xy), _mm_sub_pd(ext_z, hi_z));
        let d = [
            lo_xy,
            _mm_unpacklo_pd(lo_z, dh_xy),
            _mm_shuffle_pd::<0b01>(dh_xy, dh_z),
        ];
        let (nh_xy, nh_z) = (_mm_xor_pd(hi_xy, sign), _mm_xor_pd(hi_z, sign));
        let key = [
            lo_xy,
            _mm_unpacklo_pd(lo_z, nh_xy),
            _mm_shuffle_pd::<0b01>(nh_xy, nh_z),
        ];
        for (i, (d, key)) in d.into_iter().zip(key).enumerate() {
            let j = 2 * i;
            let q = _mm_loadu_pd(k.q.as_ptr().add(j));
            let c = _mm_loadu_pd(k.c.as_ptr().add(j));
            let kk = _mm_loadu_pd(k.k.as_ptr().add(j));
            let g = _mm_mul_pd(
                kk,
                _mm_sub_pd(
                    _mm_set1_pd(1.0),
                    _mm_div_pd(q, _mm_add_pd(q, _mm_mul_pd(c, d))),
                ),
            );
            _mm_storeu_pd(out.key.as_mut_ptr().add(j), key);
            _mm_storeu_pd(out.g.as_mut_ptr().add(j), g);
        }
    }
    out
}
