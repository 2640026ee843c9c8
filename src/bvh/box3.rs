//! The f64 box every visit probability is computed on, and the scene's minimum thickness for the
//! volume-based metrics (see [`super::metric`]'s module docs). Its own module so that the metric and
//! the exact integrals it calls ([`super::exact`]) both depend on it, not on each other.

use glam::DVec3;

use crate::geom::Aabb;

/// Minimum thickness of the scene box, relative to its longest edge, used by the volume-based
/// metrics so that a flat scene has a non-zero volume.
pub const MIN_SCENE_THICKNESS_REL: f64 = 1e-6;

/// Minimum thickness of the scene box relative to its largest coordinate magnitude, so that the
/// widening survives rounding for a scene far from the origin.
pub const MIN_SCENE_THICKNESS_COORD: f64 = 1e-9;

/// Minimum thickness of the scene box in world units (for a point scene at the origin).
pub const MIN_SCENE_THICKNESS_ABS: f64 = 1e-30;

/// An axis-aligned box in f64, the precision every probability is computed in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Box3 {
    /// Lower corner.
    pub lo: DVec3,
    /// Upper corner.
    pub hi: DVec3,
}

impl Box3 {
    /// A box from its corners (not reordered).
    pub fn new(lo: DVec3, hi: DVec3) -> Self {
        Self { lo, hi }
    }

    /// Edge lengths (negative edges clamp to 0).
    pub fn extent(&self) -> DVec3 {
        (self.hi - self.lo).max(DVec3::ZERO)
    }

    /// Surface area.
    pub fn area(&self) -> f64 {
        let e = self.extent();
        2.0 * (e.x * e.y + e.y * e.z + e.z * e.x)
    }

    /// Volume.
    pub fn volume(&self) -> f64 {
        let e = self.extent();
        e.x * e.y * e.z
    }

    /// True when every coordinate is finite.
    pub fn is_finite(&self) -> bool {
        self.lo.is_finite() && self.hi.is_finite()
    }

    /// True when the box holds no point (some `lo > hi`, or NaN).
    pub fn is_empty(&self) -> bool {
        !(self.lo.x <= self.hi.x && self.lo.y <= self.hi.y && self.lo.z <= self.hi.z)
    }

    /// The part of `self` inside `o`.
    pub fn clip(&self, o: &Box3) -> Box3 {
        Box3::new(self.lo.max(o.lo), self.hi.min(o.hi))
    }

    /// The box widened symmetrically so that every edge is at least the documented minimum
    /// thickness (see the module docs).
    pub fn thickened(&self) -> Box3 {
        self.thickened_axes().0
    }

    /// [`Box3::thickened`] and which axes were widened.
    pub(super) fn thickened_axes(&self) -> (Box3, [bool; 3]) {
        let (s, grow) = self.thickened_by();
        (s, [grow.x > 0.0, grow.y > 0.0, grow.z > 0.0])
    }

    /// [`Box3::thickened`] and how much it grew on each side, per axis (0 where not widened).
    pub(super) fn thickened_by(&self) -> (Box3, DVec3) {
        let e = self.extent();
        let longest = e.x.max(e.y).max(e.z);
        let coord = self.lo.abs().max(self.hi.abs()).max_element();
        let t = (longest * MIN_SCENE_THICKNESS_REL)
            .max(coord * MIN_SCENE_THICKNESS_COORD)
            .max(MIN_SCENE_THICKNESS_ABS);
        let grow = (DVec3::splat(t) - e).max(DVec3::ZERO) * 0.5;
        (Box3::new(self.lo - grow, self.hi + grow), grow)
    }

    /// A node of this (scene) box as the volume-based metrics price it in the thickened scene
    /// `s` = [`Box3::thickened_by`]`(self)` (grown by `grow`): on an axis where the scene is flat
    /// (zero extent) the node spans `s`, as every node spans the flat scene; on an axis where the
    /// scene is thin but not flat (0 < extent < the minimum) the node grows by the scene's own
    /// `grow` on each side, clipped to `s` — so a node spanning the thin scene spans `s`, a node
    /// of zero thickness keeps `2·grow`, and the price is continuous in the geometry (spanning
    /// every node on a thin axis priced a floor whose relief was just under the minimum as if it
    /// were flat: 40 % dearer than at just over it). Elsewhere the node is unchanged.
    pub(super) fn node_in_thickened(&self, node: &Box3, s: &Box3, grow: DVec3) -> Box3 {
        let e = self.extent();
        let flat = glam::BVec3::new(e.x == 0.0, e.y == 0.0, e.z == 0.0);
        let thin = grow.cmpgt(DVec3::ZERO) & !flat;
        let lo = DVec3::select(thin, (node.lo - grow).max(s.lo), node.lo);
        let hi = DVec3::select(thin, (node.hi + grow).min(s.hi), node.hi);
        Box3::new(DVec3::select(flat, s.lo, lo), DVec3::select(flat, s.hi, hi))
    }

    /// `self` spanning `s` fully on the axes in `axes` (a node of a flat scene spans the widened
    /// scene's thickness, as every node of that scene spans its zero thickness).
    pub(super) fn spanning(&self, s: &Box3, axes: [bool; 3]) -> Box3 {
        let mask = glam::BVec3::from(axes);
        Box3::new(
            DVec3::select(mask, s.lo, self.lo),
            DVec3::select(mask, s.hi, self.hi),
        )
    }
}

impl From<Aabb> for Box3 {
    fn from(b: Aabb) -> Self {
        Box3::new(b.min.as_dvec3(), b.max.as_dvec3())
    }
}

impl From<&Aabb> for Box3 {
    fn from(b: &Aabb) -> Self {
        Box3::from(*b)
    }
}
