//! The fitted metric `rays` (issue 17): a box's visit probability estimated from a sample of the
//! scene's own rays, each carried to where it ends (its closest hit, or where it leaves the scene
//! box), rather than from an assumed origin distribution as SAH (outside) and SIROH (inside) do.
//!
//! **Model.** A ray the traversal carries to its hit is a segment. A segment meets a box N exactly
//! when it crosses N's boundary or ends inside N, and counting both gives the number of segments
//! meeting N exactly: a segment with both ends outside crosses the boundary twice, one with one end
//! inside crosses once and has one end inside, one with both ends inside crosses never (tangent
//! segments have measure zero). So
//!
//! ```text
//! p(N) = (Σ_faces ∫_face f_a dA + ∫_N e dV) / (2 W)
//! ```
//!
//! with `f_a` the density of crossings of planes perpendicular to axis `a` (crossings per unit
//! area), `e` the density of segment ends, and `W` the total weight of the segments meeting the
//! scene box (weights make each ray distribution count equally). Both densities are estimated
//! piecewise constant on a grid of cells over the (thickened) scene box: in cell C,
//! `∫_C f_a dV = Σ w·(extent of the segment along a inside C)`, so the cell's mean crossing
//! density is that over V(C), and `∫_C e dV = Σ w·(ends in C)`. Summed-area tables (per slice of
//! cells for the faces, over the grid for the ends) make every integral O(1): the integral of a
//! piecewise-constant density from the grid corner is the multilinear interpolation of its prefix
//! sums, exactly. A box spanning at most two cells per axis is summed cell by cell instead (no
//! cancellation between large prefix sums for a small box).
//!
//! **What it assumes.** (1) Traversal visits a node when the ray's segment up to its final hit
//! meets the node's box: the ideal of an ordered traversal (real traversal visits a little more,
//! before the closest hit is known). (2) The densities are uniform within a cell along the face
//! (a face inside one cell gets its area times the cell's density) and averaged over the cell's
//! thickness across it; near a surface where rays end the crossing density jumps, and a face there
//! gets the cell's mean. (3) The sample stands for the rays the scene casts. (4) A prior blend
//! `p = (1 − β)·p_field + β·p_SAH` keeps a box that no sample ray met from being free; with no
//! segment in the scene box at all, p = p_SAH. (5) In a flat scene (an axis thinner than
//! [`super::box3::MIN_SCENE_THICKNESS_REL`] of its size, thickened for the grid as for SIROH), a
//! segment meets a box only where it reaches the geometry's own thickness on that axis: segments
//! are clipped to it, an end inside the thickened grid (a hit, off the plane only by rounding) is
//! moved onto it, and a segment that meets the grid but not the plane — a secondary leaving the
//! surface, whose origin lies strictly on its normal's side — is charged to the root alone (to a
//! box covering the whole grid), whose test it costs. Without this, every box under such an
//! origin was charged for it, and a flat scene's fitted cost was 3× its measured ray-set cost.

use std::fmt;

use glam::DVec3;
use serde::{Deserialize, Serialize};

use super::box3::Box3;
use super::metric::p_sah;

/// `(x, y, z)` in [`crate::text::compact`] form, for messages.
fn point64(v: DVec3) -> String {
    use crate::text::compact;
    format!("({}, {}, {})", compact(v.x), compact(v.y), compact(v.z))
}

/// A ray's segment: from `a` to `b`, with weight `w` (≥ 0, finite).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// Start (the ray's origin).
    pub a: DVec3,
    /// End (the hit, or the ray's end).
    pub b: DVec3,
    /// Weight.
    pub w: f64,
}

/// Grid size and prior weight of a [`RayField`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FieldConfig {
    /// About how many cells the grid has (cells are near cubes; axes thinner than a cell get one).
    pub cells: usize,
    /// Weight β of the SAH prior, in [0, 1].
    pub prior: f64,
}

impl Default for FieldConfig {
    /// 32,768 cells, β = 0.1 (see README "The fitted metric" for how they were chosen).
    fn default() -> Self {
        Self {
            cells: 32_768,
            prior: 0.1,
        }
    }
}

impl FieldConfig {
    /// Checks both values, naming the bad one.
    pub fn check(&self) -> Result<(), String> {
        if !(1..=MAX_FIELD_CELLS).contains(&self.cells) {
            return Err(format!(
                "fitted metric: cells = {} is out of range 1..={MAX_FIELD_CELLS}",
                self.cells
            ));
        }
        if !(self.prior.is_finite() && (0.0..=1.0).contains(&self.prior)) {
            return Err(format!(
                "fitted metric: prior = {} is out of range [0, 1]",
                self.prior
            ));
        }
        Ok(())
    }
}

/// Largest [`FieldConfig::cells`] accepted (the tables take about 40 bytes per cell).
pub const MAX_FIELD_CELLS: usize = 1 << 22;

/// What a field was fitted from, for reports (text and JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FieldInfo {
    /// Cells per axis.
    pub dims: [usize; 3],
    /// Segments meeting the scene box.
    pub segments: usize,
    /// Their total weight W.
    pub weight: f64,
    /// Prior weight β.
    pub prior: f64,
    /// How the segments were sampled (set by the caller).
    pub sample: String,
    /// Time to sample and fit, ms (set by the caller).
    pub ms: f64,
}

/// The fitted visit probability of boxes in one scene (module docs).
pub struct RayField {
    /// The grid's box: the scene box thickened as for SIROH.
    grid: Box3,
    /// The scene box (the SAH prior's reference).
    scene: Box3,
    /// Axes on which the scene was thickened (boxes span them).
    widened: [bool; 3],
    dims: [usize; 3],
    /// Cells per world unit, per axis.
    inv_cell: DVec3,
    /// Per cell: for each axis a, Σ w·(extent along a inside the cell) / cell size along a (the
    /// crossings of one plane ⊥ a through the cell, averaged over the cell's thickness), then
    /// Σ w·(segment ends in it).
    cells: Vec<[f64; 4]>,
    /// Per axis a, per slice i of cells along a: the 2D prefix sums of `cross[a]` over the slice's
    /// other two axes `(u, v) = (a + 1, a + 2) mod 3`, `(dims[u] + 1) × (dims[v] + 1)` each.
    face_prefix: [Vec<f64>; 3],
    /// 3D prefix sums of `ends`, `(dims + 1)` per axis.
    ends_prefix: Vec<f64>,
    /// 1 / (2W), or 0 when no segment met the scene box.
    inv_two_w: f64,
    /// In a flat scene, twice the weight of the segments that met the grid but not the
    /// geometry's plane (a secondary leaving the surface): charged to a box covering the whole
    /// grid, the root, whose test they cost; 0 elsewhere.
    root_only: f64,
    /// 1 / A(scene), or 0 when the scene has no area (the prior is then 1).
    inv_area: f64,
    prior: f64,
    /// What it was fitted from.
    pub info: FieldInfo,
}

impl fmt::Debug for RayField {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("RayField")
            .field("dims", &self.dims)
            .field("segments", &self.info.segments)
            .field("prior", &self.prior)
            .finish_non_exhaustive()
    }
}

/// Fields compare by identity: two fields are the same metric only if they are one field.
impl PartialEq for RayField {
    fn eq(&self, other: &Self) -> bool {
        std::ptr::eq(self, other)
    }
}

/// Cells per axis for about `cells` near-cubic cells over extent `e`; axes thinner than a cell,
/// and `widened` ones, get one cell.
fn grid_dims(e: DVec3, widened: [bool; 3], cells: usize) -> [usize; 3] {
    let e = e.to_array();
    let mut active = [!widened[0], !widened[1], !widened[2]];
    let mut h = 0.0;
    loop {
        let k = active.iter().filter(|&&a| a).count();
        if k == 0 {
            break;
        }
        let prod: f64 = (0..3).filter(|&a| active[a]).map(|a| e[a]).product();
        h = (prod / cells as f64).powf(1.0 / k as f64);
        let mut changed = false;
        for a in 0..3 {
            if active[a] && (e[a] < h || e[a].is_nan()) {
                active[a] = false;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    let mut dims = [1usize; 3];
    for a in 0..3 {
        if active[a] && h > 0.0 {
            dims[a] = ((e[a] / h).round() as usize).clamp(1, 4096);
        }
    }
    dims
}

/// The part `[s0, s1]` of `a + s·d`, s ∈ [0, 1], inside `b`, if any.
fn clip_segment(a: DVec3, d: DVec3, b: &Box3) -> Option<(f64, f64)> {
    let (mut s0, mut s1) = (0.0f64, 1.0f64);
    for ax in 0..3 {
        if d[ax] == 0.0 {
            if a[ax] < b.lo[ax] || a[ax] > b.hi[ax] {
                return None;
            }
        } else {
            let inv = 1.0 / d[ax];
            let (t0, t1) = ((b.lo[ax] - a[ax]) * inv, (b.hi[ax] - a[ax]) * inv);
            let (t0, t1) = if t0 < t1 { (t0, t1) } else { (t1, t0) };
            s0 = s0.max(t0);
            s1 = s1.min(t1);
        }
    }
    (s0 <= s1).then_some((s0, s1))
}

impl RayField {
    /// The field of `segments` in scene box `scene`. Errors name a bad configuration value, a
    /// non-finite or empty scene box, or a segment with a non-finite point or a negative or
    /// non-finite weight.
    pub fn new(scene: &Box3, segments: &[Segment], cfg: &FieldConfig) -> Result<RayField, String> {
        cfg.check()?;
        if !scene.is_finite() || scene.is_empty() {
            return Err(format!(
                "fitted metric: the scene box {}..{} is empty or not finite",
                point64(scene.lo),
                point64(scene.hi)
            ));
        }
        let (grid, widened) = scene.thickened_axes();
        // Where a flat scene's boxes are: the grid on the other axes, the scene's own thickness
        // (often zero) on the widened ones (module docs, assumption 5).
        let mask = glam::BVec3::from(widened);
        let flat = widened.contains(&true);
        let slab = Box3::new(
            DVec3::select(mask, scene.lo, grid.lo),
            DVec3::select(mask, scene.hi, grid.hi),
        );
        let dims = grid_dims(grid.extent(), widened, cfg.cells);
        let n = dims[0] * dims[1] * dims[2];
        let inv_cell = DVec3::new(dims[0] as f64, dims[1] as f64, dims[2] as f64) / grid.extent();
        let mut cross = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        let mut ends = vec![0.0; n];
        let (mut weight, mut count, mut root_only) = (0.0, 0usize, 0.0);
        let nd = DVec3::new(dims[0] as f64, dims[1] as f64, dims[2] as f64);
        let cell_of = |g: DVec3| -> [usize; 3] {
            let mut c = [0usize; 3];
            for a in 0..3 {
                // `as usize` saturates (a negative or NaN value gives 0).
                c[a] = (g[a].floor() as usize).min(dims[a] - 1);
            }
            c
        };
        let index = |c: [usize; 3]| (c[2] * dims[1] + c[1]) * dims[0] + c[0];
        for (i, s) in segments.iter().enumerate() {
            if !(s.a.is_finite() && s.b.is_finite() && s.w.is_finite() && s.w >= 0.0) {
                return Err(format!(
                    "fitted metric: segment {i} ({} -> {}, weight {}) is not finite",
                    point64(s.a),
                    point64(s.b),
                    crate::text::compact(s.w)
                ));
            }
            let mut d = s.b - s.a;
            let Some((mut s0, mut s1)) = clip_segment(s.a, d, &grid) else {
                continue;
            };
            count += 1;
            weight += s.w;
            if s.w == 0.0 {
                continue;
            }
            if flat {
                // An end inside the thickened grid is a hit on the geometry, off its plane only
                // by rounding: moved onto it. Origins stay where they are (a secondary leaves
                // the surface strictly on its normal's side).
                let mut b = s.b;
                if b.cmpge(grid.lo).all() && b.cmple(grid.hi).all() {
                    b = b.clamp(slab.lo, slab.hi);
                }
                d = b - s.a;
                match clip_segment(s.a, d, &slab) {
                    Some((t0, t1)) => (s0, s1) = (t0, t1),
                    None => {
                        // Met the grid, not the geometry's plane: only the root is tested.
                        root_only += s.w;
                        continue;
                    }
                }
            }
            // In grid units (cells), clamped onto the grid against rounding.
            let to_grid = |p: DVec3| ((p - grid.lo) * inv_cell).clamp(DVec3::ZERO, nd);
            let g0 = to_grid(s.a + d * s0);
            let g1 = to_grid(s.a + d * s1);
            let c0 = cell_of(g0);
            ends[index(c0)] += s.w;
            ends[index(cell_of(g1))] += s.w;
            // Walk the cells the segment passes (Amanatides & Woo), adding its extent per axis.
            let dg = g1 - g0;
            let mut c = c0;
            let mut next = [f64::INFINITY; 3];
            let mut step = [0isize; 3];
            let mut delta = [f64::INFINITY; 3];
            for a in 0..3 {
                if dg[a] > 0.0 {
                    next[a] = ((c[a] + 1) as f64 - g0[a]) / dg[a];
                    step[a] = 1;
                    delta[a] = 1.0 / dg[a];
                } else if dg[a] < 0.0 {
                    next[a] = (c[a] as f64 - g0[a]) / dg[a];
                    step[a] = -1;
                    delta[a] = -1.0 / dg[a];
                }
            }
            let adg = dg.abs();
            let mut at = 0.0f64;
            // Each step enters a new cell; a segment inside the grid crosses at most the sum of
            // the dimensions of cell boundaries (the bound guards against rounding).
            for _ in 0..=(dims[0] + dims[1] + dims[2] + 3) {
                let a = if next[0] <= next[1] && next[0] <= next[2] {
                    0
                } else if next[1] <= next[2] {
                    1
                } else {
                    2
                };
                let end = next[a].min(1.0);
                let ds = (end - at).max(0.0);
                let k = index(c);
                for (ax, cr) in cross.iter_mut().enumerate() {
                    cr[k] += s.w * adg[ax] * ds;
                }
                if next[a] >= 1.0 {
                    break;
                }
                at = end;
                let ci = c[a] as isize + step[a];
                if ci < 0 || ci >= dims[a] as isize {
                    break;
                }
                c[a] = ci as usize;
                next[a] += delta[a];
            }
        }
        let face_prefix = [0, 1, 2].map(|a| {
            let (u, v) = ((a + 1) % 3, (a + 2) % 3);
            let (nu, nv) = (dims[u], dims[v]);
            let mut t = vec![0.0; dims[a] * (nu + 1) * (nv + 1)];
            for i in 0..dims[a] {
                let base = i * (nu + 1) * (nv + 1);
                for j in 0..nu {
                    let mut row = 0.0;
                    for k in 0..nv {
                        let mut c = [0; 3];
                        c[a] = i;
                        c[u] = j;
                        c[v] = k;
                        row += cross[a][index(c)];
                        t[base + (j + 1) * (nv + 1) + k + 1] = t[base + j * (nv + 1) + k + 1] + row;
                    }
                }
            }
            t
        });
        let (px, py) = (dims[0] + 1, dims[1] + 1);
        let mut ends_prefix = vec![0.0; px * py * (dims[2] + 1)];
        let at = |i: usize, j: usize, k: usize| (k * py + j) * px + i;
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    // Inclusion–exclusion over the seven smaller prefixes.
                    ends_prefix[at(i + 1, j + 1, k + 1)] = ends[index([i, j, k])]
                        + ends_prefix[at(i, j + 1, k + 1)]
                        + ends_prefix[at(i + 1, j, k + 1)]
                        + ends_prefix[at(i + 1, j + 1, k)]
                        - ends_prefix[at(i, j, k + 1)]
                        - ends_prefix[at(i, j + 1, k)]
                        - ends_prefix[at(i + 1, j, k)]
                        + ends_prefix[at(i, j, k)];
                }
            }
        }
        let cells = (0..n)
            .map(|k| [cross[0][k], cross[1][k], cross[2][k], ends[k]])
            .collect();
        Ok(RayField {
            grid,
            scene: *scene,
            widened,
            dims,
            inv_cell,
            cells,
            face_prefix,
            ends_prefix,
            inv_two_w: if weight > 0.0 { 0.5 / weight } else { 0.0 },
            root_only: 2.0 * root_only,
            inv_area: {
                let a = scene.area();
                if a > 0.0 && a.is_finite() {
                    1.0 / a
                } else {
                    0.0
                }
            },
            prior: cfg.prior,
            info: FieldInfo {
                dims,
                segments: count,
                weight,
                prior: cfg.prior,
                sample: String::new(),
                ms: 0.0,
            },
        })
    }

    /// Keep the field for the rest of the process and return it as `&'static`, so that builder
    /// configurations referring to it stay `Copy` ([`super::BuildConfig::rays`]). A field takes
    /// about 40 bytes per cell (1.3 MB at the default size); a process fits one per scene it
    /// builds with the fitted metric.
    pub fn leak(self) -> &'static RayField {
        Box::leak(Box::new(self))
    }

    /// Cells per axis.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    #[inline(always)]
    fn index(&self, c: [usize; 3]) -> usize {
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    /// `∫ cross[a]` over the rectangle `[u0, u1] × [v0, v1]` (grid units on axes a + 1, a + 2) of
    /// slice `i` along `a`.
    #[inline(always)]
    fn face_integral(&self, a: usize, i: usize, u0: f64, u1: f64, v0: f64, v1: f64) -> f64 {
        let (u, v) = ((a + 1) % 3, (a + 2) % 3);
        let (nu, nv) = (self.dims[u], self.dims[v]);
        // A zero-width side on a cell boundary has its upper cell below its lower one.
        let (j0, k0) = (cell(u0, nu), cell(v0, nv));
        let (j1, k1) = (cell_hi(u1, nu).max(j0), cell_hi(v1, nv).max(k0));
        if j1 - j0 <= 1 && k1 - k0 <= 1 {
            // Cell by cell.
            let mut sum = 0.0;
            for j in j0..=j1 {
                let fu = (u1.min((j + 1) as f64) - u0.max(j as f64)).max(0.0);
                for k in k0..=k1 {
                    let fv = (v1.min((k + 1) as f64) - v0.max(k as f64)).max(0.0);
                    let mut c = [0; 3];
                    c[a] = i;
                    c[u] = j;
                    c[v] = k;
                    sum += fu * fv * self.cells[self.index(c)][a];
                }
            }
            return sum;
        }
        let t = &self.face_prefix[a][i * (nu + 1) * (nv + 1)..(i + 1) * (nu + 1) * (nv + 1)];
        let f = |x: f64, y: f64| {
            let (j, fx) = split(x, nu);
            let (k, fy) = split(y, nv);
            let at = |j: usize, k: usize| t[j * (nv + 1) + k];
            let lo = at(j, k) + fx * (at(j + 1, k) - at(j, k));
            let hi = at(j, k + 1) + fx * (at(j + 1, k + 1) - at(j, k + 1));
            lo + fy * (hi - lo)
        };
        (f(u1, v1) - f(u0, v1)) - (f(u1, v0) - f(u0, v0))
    }

    /// The first and last cell per axis of the box `[lo, hi]` (grid units; a side of zero width on
    /// a cell boundary has its last cell equal to its first).
    #[inline(always)]
    fn cells_of(&self, lo: DVec3, hi: DVec3) -> ([usize; 3], [usize; 3]) {
        let d = self.dims;
        let c0 = [cell(lo.x, d[0]), cell(lo.y, d[1]), cell(lo.z, d[2])];
        let c1 = [0, 1, 2].map(|a| cell_hi(hi[a], d[a]).max(c0[a]));
        (c0, c1)
    }

    /// `∫ ends` over the box `[lo, hi]` (grid units).
    #[inline(always)]
    fn ends_integral(&self, lo: DVec3, hi: DVec3) -> f64 {
        let d = self.dims;
        let (c0, c1) = self.cells_of(lo, hi);
        if (0..3).all(|a| c1[a] - c0[a] <= 1) {
            let frac =
                |a: usize, j: usize| (hi[a].min((j + 1) as f64) - lo[a].max(j as f64)).max(0.0);
            let mut sum = 0.0;
            for k in c0[2]..=c1[2] {
                let fz = frac(2, k);
                for j in c0[1]..=c1[1] {
                    let fy = frac(1, j) * fz;
                    for i in c0[0]..=c1[0] {
                        sum += frac(0, i) * fy * self.cells[self.index([i, j, k])][3];
                    }
                }
            }
            return sum;
        }
        let (px, py) = (d[0] + 1, d[1] + 1);
        let t = &self.ends_prefix;
        let f = |x: f64, y: f64, z: f64| {
            let (i, fx) = split(x, d[0]);
            let (j, fy) = split(y, d[1]);
            let (k, fz) = split(z, d[2]);
            let at = |i: usize, j: usize, k: usize| t[(k * py + j) * px + i];
            let lx = |j: usize, k: usize| at(i, j, k) + fx * (at(i + 1, j, k) - at(i, j, k));
            let ly = |k: usize| lx(j, k) + fy * (lx(j + 1, k) - lx(j, k));
            ly(k) + fz * (ly(k + 1) - ly(k))
        };
        let (x0, y0, z0, x1, y1, z1) = (lo.x, lo.y, lo.z, hi.x, hi.y, hi.z);
        ((f(x1, y1, z1) - f(x0, y1, z1)) - (f(x1, y0, z1) - f(x0, y0, z1)))
            - ((f(x1, y1, z0) - f(x0, y1, z0)) - (f(x1, y0, z0) - f(x0, y0, z0)))
    }

    /// The crossings plus ends of a box `[lo, hi]` (grid units) spanning at most two cells per
    /// axis, `c0..=c1`, summed cell by cell: what the general path of [`RayField::p_field`]
    /// gives (a test), in one pass over at most eight cells.
    #[inline(always)]
    fn local(&self, lo: DVec3, hi: DVec3, nd: DVec3, c0: [usize; 3], c1: [usize; 3]) -> f64 {
        // Per axis, the box's extent in its first and (if it has one) second cell.
        let mut fr = [[0.0f64; 2]; 3];
        for a in 0..3 {
            if c1[a] == c0[a] {
                fr[a][0] = hi[a] - lo[a];
            } else {
                let m = (c0[a] + 1) as f64;
                fr[a] = [m - lo[a], hi[a] - m];
            }
        }
        // Faces counted per axis: the low one in the first cell, the high one in the last, none
        // on the grid's boundary.
        let lo_in = [lo.x > 0.0, lo.y > 0.0, lo.z > 0.0].map(f64::from);
        let hi_in = [hi.x < nd.x, hi.y < nd.y, hi.z < nd.z].map(f64::from);
        let (nx, ny, nz) = (c1[0] - c0[0], c1[1] - c0[1], c1[2] - c0[2]);
        let mut total = 0.0;
        for dk in 0..=nz {
            let fz = fr[2][dk];
            let wz = if dk == 0 { lo_in[2] } else { 0.0 } + if dk == nz { hi_in[2] } else { 0.0 };
            for dj in 0..=ny {
                let fy = fr[1][dj];
                let wy =
                    if dj == 0 { lo_in[1] } else { 0.0 } + if dj == ny { hi_in[1] } else { 0.0 };
                let row = self.index([c0[0], c0[1] + dj, c0[2] + dk]);
                for (di, &fx) in fr[0][..=nx].iter().enumerate() {
                    let wx = if di == 0 { lo_in[0] } else { 0.0 }
                        + if di == nx { hi_in[0] } else { 0.0 };
                    let c = &self.cells[row + di];
                    total += fx * fy * fz * c[3]
                        + wx * fy * fz * c[0]
                        + wy * fz * fx * c[1]
                        + wz * fx * fy * c[2];
                }
            }
        }
        total
    }

    /// The crossings plus ends of any box `[lo, hi]` (grid units): the face integrals from the
    /// slices' 2D prefix sums and the ends from the 3D ones, each coordinate split into cell and
    /// fraction once. Where a face spans at most two cells per side it is summed cell by cell
    /// ([`RayField::face_integral`]), as the ends are where the box spans at most two per axis.
    fn general(&self, lo: DVec3, hi: DVec3, nd: DVec3) -> f64 {
        let d = self.dims;
        let sl = [split(lo.x, d[0]), split(lo.y, d[1]), split(lo.z, d[2])];
        let sh = [split(hi.x, d[0]), split(hi.y, d[1]), split(hi.z, d[2])];
        let (c0, c1) = self.cells_of(lo, hi);
        let mut total = if (0..3).all(|a| c1[a] - c0[a] <= 1) {
            self.ends_integral(lo, hi)
        } else {
            let (px, py) = (d[0] + 1, d[1] + 1);
            let t = &self.ends_prefix;
            let f = |x: (usize, f64), y: (usize, f64), z: (usize, f64)| {
                let (i, fx) = x;
                let (j, fy) = y;
                let (k, fz) = z;
                let at = |j: usize, k: usize| (k * py + j) * px + i;
                let lx = |j: usize, k: usize| {
                    let b = at(j, k);
                    t[b] + fx * (t[b + 1] - t[b])
                };
                let ly = |k: usize| lx(j, k) + fy * (lx(j + 1, k) - lx(j, k));
                ly(k) + fz * (ly(k + 1) - ly(k))
            };
            let (x0, y0, z0, x1, y1, z1) = (sl[0], sl[1], sl[2], sh[0], sh[1], sh[2]);
            ((f(x1, y1, z1) - f(x0, y1, z1)) - (f(x1, y0, z1) - f(x0, y0, z1)))
                - ((f(x1, y1, z0) - f(x0, y1, z0)) - (f(x1, y0, z0) - f(x0, y0, z0)))
        };
        for a in 0..3 {
            let (u, v) = ((a + 1) % 3, (a + 2) % 3);
            // Each face in the slice on the box's side of it (a face on a cell boundary belongs to
            // the slice inside the box). A face on the grid's boundary is crossed by no segment
            // (segments are clipped to the grid); the slice's mean would count crossings inside.
            let lo_slice = c0[a];
            let hi_slice = c1[a];
            let small = c1[u] - c0[u] <= 1 && c1[v] - c0[v] <= 1;
            let (nu, nv) = (d[u], d[v]);
            let face = |slice: usize| {
                if small {
                    return self.face_integral(a, slice, lo[u], hi[u], lo[v], hi[v]);
                }
                let t = &self.face_prefix[a][slice * (nu + 1) * (nv + 1)..];
                let f = |x: (usize, f64), y: (usize, f64)| {
                    let (j, fx) = x;
                    let (k, fy) = y;
                    let b0 = j * (nv + 1) + k;
                    let b1 = b0 + nv + 1;
                    let lo = t[b0] + fx * (t[b1] - t[b0]);
                    let hi = t[b0 + 1] + fx * (t[b1 + 1] - t[b0 + 1]);
                    lo + fy * (hi - lo)
                };
                (f(sh[u], sh[v]) - f(sl[u], sh[v])) - (f(sh[u], sl[v]) - f(sl[u], sl[v]))
            };
            let lo_face = if lo[a] <= 0.0 { 0.0 } else { face(lo_slice) };
            let hi_face = if hi[a] >= nd[a] {
                0.0
            } else if hi_slice == lo_slice && lo[a] > 0.0 {
                lo_face
            } else {
                face(hi_slice)
            };
            total += lo_face + hi_face;
        }
        total
    }

    /// The field's estimate alone (no prior): expected crossings plus ends over twice the
    /// weight, clamped to [0, 1]; `None` when no segment met the scene box.
    pub fn p_field(&self, node: &Box3) -> Option<f64> {
        if self.inv_two_w == 0.0 {
            return None;
        }
        if !node.is_finite() {
            return Some(1.0);
        }
        if node.is_empty() {
            return Some(0.0);
        }
        let n = node.spanning(&self.grid, self.widened).clip(&self.grid);
        if n.is_empty() {
            return Some(0.0);
        }
        Some(self.p_grid(n.lo, n.hi))
    }

    /// [`RayField::p_field`] of a non-empty box `[lo, hi]` already spanning the widened axes and
    /// inside the grid, `inv_two_w > 0`.
    #[inline(always)]
    fn p_grid(&self, lo: DVec3, hi: DVec3) -> f64 {
        let root =
            if self.root_only > 0.0 && lo.cmple(self.grid.lo).all() && hi.cmpge(self.grid.hi).all()
            {
                self.root_only
            } else {
                0.0
            };
        let nd = DVec3::new(
            self.dims[0] as f64,
            self.dims[1] as f64,
            self.dims[2] as f64,
        );
        // A side on the grid's boundary maps onto it exactly: its face is crossed by no segment
        // and is not counted (`local`, `general`), where `(hi − lo)·inv_cell` could round to just
        // under the grid's size and count it with its cell's mean crossing density (a floor's
        // boxes spanning its thickness priced 25 % dearer at one thickness than at the next).
        let lo = DVec3::select(
            lo.cmple(self.grid.lo),
            DVec3::ZERO,
            ((lo - self.grid.lo) * self.inv_cell).clamp(DVec3::ZERO, nd),
        );
        let hi = DVec3::select(
            hi.cmpge(self.grid.hi),
            nd,
            ((hi - self.grid.lo) * self.inv_cell).clamp(DVec3::ZERO, nd),
        );
        let (c0, c1) = self.cells_of(lo, hi);
        let total = if c1[0] - c0[0] <= 1 && c1[1] - c0[1] <= 1 && c1[2] - c0[2] <= 1 {
            self.local(lo, hi, nd, c0, c1)
        } else {
            self.general(lo, hi, nd)
        };
        let p = (total + root) * self.inv_two_w;
        if p.is_finite() {
            p.clamp(0.0, 1.0)
        } else {
            1.0
        }
    }

    /// [`RayField::p`] of a builder's box: non-empty, finite and inside the scene box (what the
    /// split searches price), without its guards; equal to [`RayField::p`] up to the rounding of
    /// the prior's area ratio (a test: within 1e-12 relative).
    #[inline(always)]
    pub(crate) fn p_inside(&self, min: DVec3, max: DVec3) -> f64 {
        let e = max - min;
        let prior = if self.inv_area == 0.0 {
            1.0
        } else {
            (2.0 * (e.x * e.y + e.y * e.z + e.z * e.x) * self.inv_area).min(1.0)
        };
        if self.inv_two_w == 0.0 {
            return prior;
        }
        let w = glam::BVec3::from(self.widened);
        let lo = DVec3::select(w, self.grid.lo, min.max(self.grid.lo));
        let hi = DVec3::select(w, self.grid.hi, max.min(self.grid.hi));
        (1.0 - self.prior) * self.p_grid(lo, hi) + self.prior * prior
    }

    /// The fitted visit probability of `node`: `(1 − β)·p_field + β·p_SAH`, or p_SAH when no
    /// segment met the scene box.
    #[inline]
    pub fn p(&self, node: &Box3) -> f64 {
        let prior = p_sah(node, &self.scene);
        match self.p_field(node) {
            Some(f) => (1.0 - self.prior) * f + self.prior * prior,
            None => prior,
        }
    }
}

/// The cell of a lower coordinate `x` (grid units in `[0, n]`): `floor(x)`, the last cell at `n`.
#[inline(always)]
fn cell(x: f64, n: usize) -> usize {
    // `as usize` truncates (floor for x ≥ 0) and saturates (0 for a negative x or NaN); no libm
    // call, as `floor` is on x86-64 without SSE4.1.
    (x as usize).min(n - 1)
}

/// The cell of an upper coordinate `x`: `ceil(x) − 1`, the first cell at 0.
#[inline(always)]
fn cell_hi(x: f64, n: usize) -> usize {
    let t = x as usize;
    let ceil = if (t as f64) < x { t + 1 } else { t };
    (ceil.max(1) - 1).min(n - 1)
}

/// `x` (in `[0, n]`) as a cell and the fraction into it, the last cell taking `x = n`.
#[inline(always)]
fn split(x: f64, n: usize) -> (usize, f64) {
    let j = cell(x, n);
    (j, x - j as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::testutil::Rng;

    fn scene() -> Box3 {
        Box3::new(DVec3::new(-1.0, 0.0, 2.0), DVec3::new(3.0, 2.0, 3.0))
    }

    fn rand_point(r: &mut Rng, b: &Box3) -> DVec3 {
        b.lo + (b.hi - b.lo) * DVec3::new(r.f64(), r.f64(), r.f64())
    }

    /// Does the segment meet the box (closed)?
    fn meets(s: &Segment, b: &Box3) -> bool {
        clip_segment(s.a, s.b - s.a, b).is_some()
    }

    fn segments(r: &mut Rng, s: &Box3, n: usize) -> Vec<Segment> {
        (0..n)
            .map(|_| Segment {
                a: rand_point(r, s),
                b: rand_point(r, s),
                w: 1.0,
            })
            .collect()
    }

    /// `n` random segments in the test scene and their field with `cells` cells and no prior.
    fn random_field(r: &mut Rng, n: usize, cells: usize) -> (Box3, Vec<Segment>, RayField) {
        let s = scene();
        let segs = segments(r, &s, n);
        let f = RayField::new(&s, &segs, &FieldConfig { cells, prior: 0.0 }).unwrap();
        (s, segs, f)
    }

    fn grid_box(f: &RayField, lo: [usize; 3], hi: [usize; 3]) -> Box3 {
        let cell = f.grid.extent() / DVec3::from_array(f.dims.map(|d| d as f64));
        Box3::new(
            f.grid.lo + cell * DVec3::from_array(lo.map(|x| x as f64)),
            f.grid.lo + cell * DVec3::from_array(hi.map(|x| x as f64)),
        )
    }

    /// With one cell, the estimate is exact for the grid box itself (every segment meets it) and
    /// for boxes made of whole cells the ends are counted exactly.
    #[test]
    fn the_scene_box_has_probability_one_and_ends_are_counted() {
        let mut r = Rng::new(3);
        let (s, segs, f) = random_field(&mut r, 500, 512);
        assert_eq!(f.info.segments, 500);
        // The scene box: no crossings at the boundary (segments stay inside), 2 ends each.
        assert!((f.p(&s) - 1.0).abs() < 1e-12, "{}", f.p(&s));
        // Ends of a block of whole cells: exactly the ends inside it.
        let d = f.dims();
        let b = grid_box(&f, [1, 0, 0], [d[0] - 1, d[1] / 2 + 1, d[2]]);
        let ends = segs
            .iter()
            .map(|x| {
                let inside = |p: DVec3| (p.cmpge(b.lo) & p.cmple(b.hi)).all() as u32;
                inside(x.a) + inside(x.b)
            })
            .sum::<u32>() as f64;
        let lo = ((b.lo - f.grid.lo) * f.inv_cell).round();
        let hi = ((b.hi - f.grid.lo) * f.inv_cell).round();
        assert!((f.ends_integral(lo, hi) - ends).abs() < 1e-9, "{ends}");
    }

    /// Boxes reaching the grid's far side on some axis: their face there lies on the boundary,
    /// which no segment crosses (clipped segments end there), so it adds nothing, whatever the
    /// scene's extent — `(hi − lo)·inv_cell` rounding to just under the grid's size counted it
    /// with its cell's mean crossing density (25 % dearer boxes on some floors, not others).
    /// Vertical segments through a box of any height: a box spanning the height, over a
    /// footprint holding k of them, is visited by exactly those k.
    #[test]
    fn faces_on_the_far_boundary_add_nothing_at_any_extent() {
        let n = 16;
        for step in 1..=60 {
            for (ax, cells) in [(1usize, 64usize), (0, 32_768)] {
                // The scene: the unit cube with axis `ax` of extent `e` (thin to thick).
                let e = step as f64 * 1.37e-3;
                let mut hi = DVec3::ONE;
                hi[ax] = e;
                let s = Box3::new(DVec3::ZERO, hi);
                // Segments along `ax`, through the whole box, at a lattice off the cell lines.
                let (u, v) = ((ax + 1) % 3, (ax + 2) % 3);
                let mut segs = Vec::new();
                for i in 0..n {
                    for j in 0..n {
                        let mut a = DVec3::ZERO;
                        a[u] = (i as f64 + 0.37) / n as f64;
                        a[v] = (j as f64 + 0.61) / n as f64;
                        let mut b = a;
                        a[ax] = -1.0;
                        b[ax] = 2.0;
                        segs.push(Segment { a, b, w: 1.0 });
                    }
                }
                let cfg = FieldConfig { cells, prior: 0.0 };
                let f = RayField::new(&s, &segs, &cfg).unwrap();
                // A footprint of 5 × 3 lattice columns, the box spanning `ax` fully.
                let mut lo = DVec3::ZERO;
                let mut top = hi;
                top[u] = 5.0 / n as f64;
                top[v] = 3.0 / n as f64;
                lo[ax] = 0.0;
                let b = Box3::new(lo, top);
                let p = f.p_field(&b).unwrap();
                let want = 15.0 / (n * n) as f64;
                assert!(
                    (p - want).abs() < 1e-9 * want.max(1.0) + 0.02 * want,
                    "axis {ax} of extent {e}, dims {:?}: p {p}, {want} expected",
                    f.dims()
                );
            }
        }
    }

    /// Against a brute-force count of the segments meeting random boxes, for segments spread
    /// through the scene: the estimate is unbiased up to the grid's averaging, so the mean
    /// relative error over boxes of every size is small.
    #[test]
    fn the_estimate_matches_a_brute_force_count() {
        let mut r = Rng::new(11);
        let (s, segs, f) = random_field(&mut r, 20_000, 4096);
        let mut errs = Vec::new();
        for k in 0..300 {
            let size = [0.02, 0.1, 0.3, 0.7][k % 4];
            let c = rand_point(&mut r, &s);
            let h = (s.extent() * size * 0.5) * DVec3::new(1.0, 0.6 + 0.8 * r.f64(), 1.0);
            let b = Box3::new(c - h, c + h).clip(&s);
            let truth = segs.iter().filter(|x| meets(x, &b)).count() as f64 / segs.len() as f64;
            let est = f.p(&b);
            if truth > 0.01 {
                errs.push((est - truth).abs() / truth);
            }
        }
        errs.sort_by(f64::total_cmp);
        let median = errs[errs.len() / 2];
        assert!(median < 0.04, "median relative error {median}");
        assert!(errs[errs.len() * 9 / 10] < 0.12, "90th percentile {errs:?}");
    }

    /// Small boxes (summed cell by cell) and big boxes (through the prefix sums) agree where both
    /// apply: a box of 2×2×2 cells summed both ways.
    #[test]
    fn the_two_ways_of_integrating_agree() {
        let mut r = Rng::new(5);
        let (_, _, f) = random_field(&mut r, 3000, 1000);
        for _ in 0..200 {
            let lo = DVec3::new(r.f64() * 5.0, r.f64() * 5.0, r.f64() * 5.0);
            let d = DVec3::from_array(f.dims().map(|x| x as f64));
            let hi = (lo + DVec3::new(r.f64(), r.f64(), r.f64()) * 1.9).min(d);
            let lo = lo.min(hi);
            let direct = f.ends_integral(lo, hi);
            // Split into halves along x so that each half may take the other path; the sum is the
            // whole.
            let mid = 0.5 * (lo.x + hi.x);
            let a = f.ends_integral(lo, DVec3::new(mid, hi.y, hi.z));
            let b = f.ends_integral(DVec3::new(mid, lo.y, lo.z), hi);
            assert!((direct - (a + b)).abs() < 1e-9 * (1.0 + direct));
            let big = f.ends_integral(DVec3::ZERO, hi + DVec3::splat(3.0));
            let rest = f.ends_integral(DVec3::ZERO, hi + DVec3::splat(3.0));
            assert_eq!(big, rest);
            let u = f.face_integral(1, 2, lo.z, hi.z, lo.x, hi.x);
            let split = f.face_integral(1, 2, lo.z, 0.5 * (lo.z + hi.z), lo.x, hi.x)
                + f.face_integral(1, 2, 0.5 * (lo.z + hi.z), hi.z, lo.x, hi.x);
            assert!((u - split).abs() < 1e-9 * (1.0 + u));
        }
        // A box across many cells against the sum of its cells.
        let d = f.dims();
        let hi = [d[0] - 1, d[1] - 2, d[2]];
        let whole = f.ends_integral(
            DVec3::new(1.0, 1.0, 0.0),
            DVec3::from_array(hi.map(|x| x as f64)),
        );
        let mut sum = 0.0;
        for k in 0..hi[2] {
            for j in 1..hi[1] {
                for i in 1..hi[0] {
                    sum += f.cells[f.index([i, j, k])][3];
                }
            }
        }
        assert!((whole - sum).abs() < 1e-9 * sum.max(1.0), "{whole} {sum}");
    }

    /// The cell-by-cell path for boxes of at most two cells per axis gives what the general path
    /// gives, on and off cell boundaries and at the grid's boundary.
    #[test]
    fn the_local_path_is_the_general_one() {
        let mut r = Rng::new(8);
        let (_, _, f) = random_field(&mut r, 2000, 600);
        let nd = DVec3::from_array(f.dims().map(|x| x as f64));
        for k in 0..2000 {
            let mut lo = DVec3::new(r.f64(), r.f64(), r.f64()) * nd;
            let mut hi = lo + DVec3::new(r.f64(), r.f64(), r.f64()) * 1.5;
            match k % 4 {
                1 => lo = lo.floor(),
                2 => hi = hi.ceil(),
                3 => {
                    lo.x = 0.0;
                    hi.y = nd.y;
                }
                _ => {}
            }
            let hi = hi.min(nd);
            let lo = lo.min(hi);
            let d = f.dims();
            let c0 = [0, 1, 2].map(|a| cell(lo[a], d[a]));
            let c1 = [0, 1, 2].map(|a| cell_hi(hi[a], d[a]).max(c0[a]));
            if (0..3).any(|a| c1[a] - c0[a] > 1) {
                continue;
            }
            let (a, b) = (f.local(lo, hi, nd, c0, c1), f.general(lo, hi, nd));
            assert!((a - b).abs() <= 1e-9 * (1.0 + b), "{lo} {hi}: {a} {b}");
        }
    }

    /// The slow oracle: every cell's overlap with the box and with its faces, summed.
    fn by_cells(f: &RayField, lo: DVec3, hi: DVec3) -> f64 {
        let d = f.dims();
        let nd = DVec3::from_array(d.map(|x| x as f64));
        let ov = |a: usize, j: usize| (hi[a].min((j + 1) as f64) - lo[a].max(j as f64)).max(0.0);
        let mut total = 0.0;
        for k in 0..d[2] {
            for j in 0..d[1] {
                for i in 0..d[0] {
                    let c = [i, j, k];
                    let m = f.cells[f.index(c)];
                    total += ov(0, i) * ov(1, j) * ov(2, k) * m[3];
                    for a in 0..3 {
                        let (u, v) = ((a + 1) % 3, (a + 2) % 3);
                        let area = ov(u, c[u]) * ov(v, c[v]);
                        let lo_slice = cell(lo[a], d[a]);
                        let hi_slice = cell_hi(hi[a], d[a]).max(lo_slice);
                        if lo[a] > 0.0 && c[a] == lo_slice {
                            total += area * m[a];
                        }
                        if hi[a] < nd[a] && c[a] == hi_slice {
                            total += area * m[a];
                        }
                    }
                }
            }
        }
        total
    }

    /// Both evaluation paths against the slow cell-by-cell oracle, for boxes of every size.
    #[test]
    fn both_paths_match_the_cell_by_cell_oracle() {
        let mut r = Rng::new(21);
        let (_, _, f) = random_field(&mut r, 3000, 700);
        let nd = DVec3::from_array(f.dims().map(|x| x as f64));
        for k in 0..600 {
            let size = [0.05, 0.2, 0.5, 1.0][k % 4];
            let a = DVec3::new(r.f64(), r.f64(), r.f64()) * nd;
            let b = a + DVec3::new(r.f64(), r.f64(), r.f64()) * nd * size;
            let (lo, hi) = (a.min(nd), b.min(nd));
            let lo = if k % 7 == 0 { lo.floor() } else { lo };
            let want = by_cells(&f, lo, hi);
            let got = f.general(lo, hi, nd);
            assert!(
                (got - want).abs() <= 1e-9 * (1.0 + want),
                "{lo} {hi}: {got} {want}"
            );
        }
    }

    /// The builder's fast path gives what the guarded one gives, for boxes inside the scene.
    #[test]
    fn the_fast_path_is_the_guarded_one() {
        let mut r = Rng::new(4);
        let s = scene();
        let segs = segments(&mut r, &s, 2000);
        let f = RayField::new(&s, &segs, &FieldConfig::default()).unwrap();
        for _ in 0..3000 {
            let a = rand_point(&mut r, &s);
            let b = a + (s.hi - a) * DVec3::new(r.f64(), r.f64(), r.f64()).powf(3.0);
            let (x, y) = (f.p(&Box3::new(a, b)), f.p_inside(a, b));
            assert!((x - y).abs() <= 1e-12 * x.max(1e-300), "{a} {b}: {x} {y}");
        }
    }

    /// Hard cases: a flat scene (one cell thick), a point-like segment, segments outside the
    /// scene box, zero weights, a degenerate (flat) node, and no segment at all (the prior alone);
    /// bad input is an error, never a panic; every p is in [0, 1].
    #[test]
    fn hard_cases_are_finite_and_bad_input_is_an_error() {
        let flat = Box3::new(DVec3::new(0.0, 0.0, 5.0), DVec3::new(4.0, 2.0, 5.0));
        let mut r = Rng::new(2);
        let mut segs: Vec<Segment> = (0..400)
            .map(|_| {
                let p = |r: &mut Rng| DVec3::new(4.0 * r.f64(), 2.0 * r.f64(), 5.0);
                Segment {
                    a: p(&mut r),
                    b: p(&mut r),
                    w: 1.0,
                }
            })
            .collect();
        segs.push(Segment {
            a: DVec3::new(1.0, 1.0, 5.0),
            b: DVec3::new(1.0, 1.0, 5.0),
            w: 0.5,
        });
        segs.push(Segment {
            a: DVec3::new(10.0, 1.0, 5.0),
            b: DVec3::new(11.0, 1.0, 5.0),
            w: 1.0,
        });
        segs.push(Segment {
            a: DVec3::new(1.0, 1.5, 5.0),
            b: DVec3::new(2.0, 1.0, 5.0),
            w: 0.0,
        });
        let f = RayField::new(&flat, &segs, &FieldConfig::default()).unwrap();
        assert_eq!(f.dims()[2], 1);
        assert_eq!(f.info.segments, 403 - 1);
        for b in [
            flat,
            Box3::new(DVec3::new(1.0, 0.5, 5.0), DVec3::new(1.5, 0.5, 5.0)),
            Box3::new(DVec3::new(0.9, 0.9, 5.0), DVec3::new(1.1, 1.1, 5.0)),
            Box3::new(DVec3::new(-9.0, -9.0, -9.0), DVec3::new(-8.0, -8.0, -8.0)),
            Box3::new(DVec3::splat(f64::NAN), DVec3::splat(1.0)),
        ] {
            let p = f.p(&b);
            assert!((0.0..=1.0).contains(&p), "{b:?}: {p}");
        }
        assert_eq!(f.p(&flat), 1.0);
        // No segment: SAH.
        let s = scene();
        let none = RayField::new(&s, &[], &FieldConfig::default()).unwrap();
        let b = Box3::new(DVec3::new(0.0, 0.5, 2.2), DVec3::new(1.0, 1.0, 2.9));
        assert_eq!(none.p(&b), p_sah(&b, &s));
        // Errors.
        let bad = [
            RayField::new(
                &s,
                &[],
                &FieldConfig {
                    cells: 0,
                    prior: 0.1,
                },
            ),
            RayField::new(
                &s,
                &[],
                &FieldConfig {
                    cells: 10,
                    prior: 1.5,
                },
            ),
            RayField::new(
                &s,
                &[],
                &FieldConfig {
                    cells: 10,
                    prior: f64::NAN,
                },
            ),
            RayField::new(
                &Box3::new(DVec3::splat(f64::INFINITY), DVec3::splat(1.0)),
                &[],
                &FieldConfig::default(),
            ),
            RayField::new(
                &s,
                &[Segment {
                    a: DVec3::ZERO,
                    b: DVec3::splat(f64::NAN),
                    w: 1.0,
                }],
                &FieldConfig::default(),
            ),
            RayField::new(
                &s,
                &[Segment {
                    a: DVec3::ZERO,
                    b: DVec3::ONE,
                    w: -1.0,
                }],
                &FieldConfig::default(),
            ),
        ];
        for b in bad {
            let e = b.unwrap_err();
            assert!(e.starts_with("fitted metric:"), "{e}");
        }
    }

    /// A flat scene (zero thickness in z, so its grid is thickened): a ray leaving a point of
    /// the plane (a secondary, whose origin lies strictly on its normal's side) meets no box but
    /// the root, whose test it costs; a ray ending on the plane (its hit off it only by rounding,
    /// either side) meets the boxes holding its end; one passing through the plane meets the
    /// boxes holding the crossing. The field equals that count exactly on cell-aligned boxes
    /// (before, every box under a secondary's origin was charged for it).
    #[test]
    fn a_flat_scene_charges_rays_leaving_its_plane_to_the_root_alone() {
        let scene = Box3::new(DVec3::ZERO, DVec3::new(4.0, 2.0, 0.0));
        let mut r = Rng::new(17);
        let xy = |r: &mut Rng| (4.0 * r.f64(), 2.0 * r.f64());
        // (segment, where it meets the plane if it does)
        let mut segs: Vec<(Segment, Option<(f64, f64)>)> = Vec::new();
        for i in 0..300 {
            let (x, y) = xy(&mut r);
            let (ax, ay) = xy(&mut r);
            let off = if i % 2 == 0 { 1e-12 } else { -1e-12 };
            let s = Segment {
                a: DVec3::new(ax, ay, 3.0),
                b: DVec3::new(x, y, off),
                w: 1.0,
            };
            segs.push((s, Some((x, y))));
        }
        let above = f64::from(f32::from_bits(1));
        for _ in 0..300 {
            let (x, y) = xy(&mut r);
            let (bx, by) = xy(&mut r);
            let s = Segment {
                a: DVec3::new(x, y, above),
                b: DVec3::new(bx, by, 2.0),
                w: 1.0,
            };
            segs.push((s, None));
        }
        for _ in 0..200 {
            let (x, y) = xy(&mut r);
            let (dx, dy) = (r.f64() - 0.5, r.f64() - 0.5);
            let s = Segment {
                a: DVec3::new(x - dx, y - dy, 1.0),
                b: DVec3::new(x + dx, y + dy, -1.0),
                w: 1.0,
            };
            // Crosses z = 0 at its middle: (x, y), if that is over the scene.
            let inside = (0.0..=4.0).contains(&x) && (0.0..=2.0).contains(&y);
            segs.push((s, inside.then_some((x, y))));
        }
        let only: Vec<Segment> = segs.iter().map(|s| s.0).collect();
        let f = RayField::new(
            &scene,
            &only,
            &FieldConfig {
                cells: 32,
                prior: 0.0,
            },
        )
        .unwrap();
        assert_eq!(f.dims(), [8, 4, 1]);
        assert_eq!(f.info.segments, 800);
        assert_eq!(f.p_field(&scene), Some(1.0));
        assert_eq!(f.p(&scene), 1.0);
        for (lo, hi) in [
            ((0.0, 0.0), (2.0, 1.0)),
            ((0.5, 0.5), (1.0, 2.0)),
            ((1.5, 0.0), (4.0, 1.5)),
            ((0.0, 0.0), (4.0, 1.0)),
            ((3.5, 1.5), (4.0, 2.0)),
        ] {
            let b = Box3::new(DVec3::new(lo.0, lo.1, 0.0), DVec3::new(hi.0, hi.1, 0.0));
            let truth = segs
                .iter()
                .filter(|(_, m)| {
                    m.is_some_and(|(x, y)| x >= lo.0 && x <= hi.0 && y >= lo.1 && y <= hi.1)
                })
                .count() as f64
                / 800.0;
            let p = f.p_field(&b).unwrap();
            assert!((p - truth).abs() < 1e-9, "{b:?}: field {p}, truth {truth}");
            // The builders' path gives the same.
            assert!((f.p_inside(b.lo, b.hi) - p).abs() < 1e-12);
        }
    }

    /// Rays all along one axis: faces perpendicular to it get every crossing, faces parallel none;
    /// a box stacked behind a wall (where the segments end) gets nothing but the prior.
    #[test]
    fn it_follows_where_rays_go_and_where_they_stop() {
        let s = Box3::new(DVec3::ZERO, DVec3::new(10.0, 10.0, 10.0));
        let mut r = Rng::new(9);
        // Rays from x = 0 going +x, stopped by a wall at x = 6.
        let segs: Vec<Segment> = (0..5000)
            .map(|_| {
                let y = 10.0 * r.f64();
                let z = 10.0 * r.f64();
                Segment {
                    a: DVec3::new(0.0, y, z),
                    b: DVec3::new(6.0, y, z),
                    w: 1.0,
                }
            })
            .collect();
        let f = RayField::new(
            &s,
            &segs,
            &FieldConfig {
                cells: 1000,
                prior: 0.1,
            },
        )
        .unwrap();
        let front = Box3::new(DVec3::new(2.0, 2.0, 2.0), DVec3::new(4.0, 4.0, 4.0));
        let behind = Box3::new(DVec3::new(7.0, 2.0, 2.0), DVec3::new(9.0, 4.0, 4.0));
        // Truth for the front box: the fraction of (y, z) in [2, 4]², 0.04.
        let pf = f.p_field(&front).unwrap();
        assert!((pf - 0.04).abs() < 0.006, "{pf}");
        assert_eq!(f.p_field(&behind).unwrap(), 0.0);
        assert_eq!(f.p(&behind), 0.1 * p_sah(&behind, &s));
        // The same box turned to face along y gets no more than its x-facing area lets through.
        let slab = Box3::new(DVec3::new(2.0, 2.0, 2.0), DVec3::new(2.5, 6.0, 6.0));
        let ps = f.p_field(&slab).unwrap();
        assert!((ps - 0.16).abs() < 0.02, "{ps}");
    }
}
