//! The slab-padding stress case (issue 6): rays grazing axis-aligned flat boxes and thin slabs
//! whose triangles lie exactly in the box faces, aimed at the faces' edges, near the origin and far
//! from it. Closed spheres do not stress box culling (their rays enter boxes well inside the
//! faces); here the exact ray meets a triangle on the boundary of its box, where an unpadded float
//! slab test can report the box as missed.
//!
//! Scene (per placement, size `s`): three axis-aligned unit quads (normal z, x and y), each two
//! triangles whose box is flat, and a thin slab (a closed box of 12 triangles, `s/1024` thick).
//! Every vertex coordinate is `center + k·s/4` or the slab's thickness, rounded once to f32.
//!
//! Rays: a target `P` on an edge (7/8) or a corner (1/8) of one of the rectangles (the quads and
//! the slab's six faces), nudged 0–3 f32 ulps into the rectangle; an origin `o` at distance
//! `s·10^[−1, 1.5]` from `P`, the direction at a grazing angle `θ`, log-uniform in
//! `[1e−5, 0.3]` rad, to the rectangle's plane (either side, any azimuth); then the direction is
//! `P − o` evaluated in f64 and rounded to f32 (not normalised: where the subtraction is exact in
//! f32, far from the origin, the ray passes exactly through `P`).
//!
//! Per ray: the f64 brute force ([`brute_closest_f64`]), the f32 watertight test over every
//! triangle with no boxes at all, and for each slab padding factor the CPU reference traversal
//! [`reach`] with that factor (same arithmetic as `src/trace`, every box that passes the slab test
//! is entered) and the GPU kernel variant with that padding.

use glam::{DVec3, Vec3};
use serde::Serialize;

use crate::constants::NO_HIT;
use crate::geom::{Ray, Triangle};
use crate::layout::{Child, FlatBvh, GpuHit};
use crate::rays::rng::random_f32;
use crate::rays::{next_down, next_up};
use crate::trace::{brute_closest_f64, triangles_of, RayPrep, TriTest, SLAB_PAD};

/// The paddings studied: name, GPU `pad_ulps` (`None` = the kernel's default), and the factor the
/// far slab distances are multiplied by.
pub fn paddings() -> Vec<(String, Option<u32>, f32)> {
    let mut v: Vec<(String, Option<u32>, f32)> = (0..3)
        .map(|u| {
            (
                format!("pad {u} ULP"),
                Some(u),
                f32::from_bits(1.0f32.to_bits() + u),
            )
        })
        .collect();
    v.push(("pad 1+2γ(3) = 3 ULP (default)".into(), None, SLAB_PAD));
    v
}

/// One placement of the case.
#[derive(Clone, Debug)]
pub struct GrazeCase {
    /// Name, with the placement.
    pub name: String,
    /// The quads and the thin slab.
    pub triangles: Vec<Triangle>,
    /// Rays aimed at the rectangles' edges and corners.
    pub rays: Vec<Ray>,
    /// What each ray was aimed at.
    pub aims: Vec<Aim>,
}

/// What a ray of a [`GrazeCase`] was aimed at.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aim {
    /// The target lies on a flat quad (a zero-thickness box) rather than on a face of the slab.
    pub flat_box: bool,
    /// The target is a corner of the rectangle (else a point on an edge).
    pub corner: bool,
    /// Ulps the target was nudged into the rectangle (0–3).
    pub nudge: u32,
    /// Grazing angle to the rectangle's plane, radians.
    pub theta: f64,
}

/// The placements: at the origin (size 1), at ~(1.5e5, 1e3, −2e5) (size 10) and at ~1e7 (size
/// 1e3), as the leak studies.
pub fn placements() -> Vec<(String, Vec3, f32)> {
    vec![
        ("flat boxes at origin".into(), Vec3::ZERO, 1.0),
        (
            "flat boxes at (1.5e5, 1e3, -2e5)".into(),
            Vec3::new(1.5e5, 1e3, -2e5),
            10.0,
        ),
        (
            "flat boxes at (1e7, 1e7, 1e7), size 1e3".into(),
            Vec3::splat(1e7),
            1e3,
        ),
    ]
}

/// An axis-aligned rectangle: the plane `axis = at`, spanning `lo..hi` on the two other axes
/// (`(axis + 1) % 3`, `(axis + 2) % 3`).
#[derive(Clone, Copy, Debug)]
struct Rect {
    axis: usize,
    at: f32,
    lo: [f32; 2],
    hi: [f32; 2],
}

impl Rect {
    fn point(&self, a: f32, b: f32) -> Vec3 {
        let mut p = [0.0f32; 3];
        p[self.axis] = self.at;
        p[(self.axis + 1) % 3] = a;
        p[(self.axis + 2) % 3] = b;
        Vec3::from_array(p)
    }

    fn triangles(&self) -> [Triangle; 2] {
        let c00 = self.point(self.lo[0], self.lo[1]);
        let c10 = self.point(self.hi[0], self.lo[1]);
        let c11 = self.point(self.hi[0], self.hi[1]);
        let c01 = self.point(self.lo[0], self.hi[1]);
        [Triangle::new(c00, c10, c11), Triangle::new(c00, c11, c01)]
    }
}

/// The first [`rects`] are the flat quads.
const FLAT_QUADS: usize = 3;

/// The rectangles of the scene around `c` with size `s`: three flat quads ([`FLAT_QUADS`]) and the
/// thin slab's six faces.
fn rects(c: Vec3, s: f32) -> Vec<Rect> {
    let at = |axis: usize, k: f32| c[axis] + k * s;
    let span = |axis: usize, k0: f32, k1: f32, l0: f32, l1: f32| {
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        ([at(u, k0), at(v, l0)], [at(u, k1), at(v, l1)])
    };
    let mut out = Vec::new();
    // Flat quads: normal z at z = c.z over x, y in [0, 1]; normal x at x = c.x + 2 over y, z in
    // [0, 1]; normal y at y = c.y - 1 over z in [2, 3], x in [0, 1].
    for (axis, k, (k0, k1, l0, l1)) in [
        (2usize, 0.0f32, (0.0f32, 1.0f32, 0.0f32, 1.0f32)),
        (0, 2.0, (0.0, 1.0, 0.0, 1.0)),
        (1, -1.0, (2.0, 3.0, 0.0, 1.0)),
    ] {
        let (lo, hi) = span(axis, k0, k1, l0, l1);
        out.push(Rect {
            axis,
            at: at(axis, k),
            lo,
            hi,
        });
    }
    // Thin slab [3, 4] × [0, 1] × [0, 1/1024] (units of s), as six faces.
    let lo = Vec3::new(at(0, 3.0), at(1, 0.0), at(2, 0.0));
    let hi = Vec3::new(at(0, 4.0), at(1, 1.0), c.z + s / 1024.0);
    for axis in 0..3 {
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        for plane in [lo[axis], hi[axis]] {
            out.push(Rect {
                axis,
                at: plane,
                lo: [lo[u], lo[v]],
                hi: [hi[u], hi[v]],
            });
        }
    }
    out
}

/// `x` moved `k` f32 ulps towards `toward`.
fn nudge(x: f32, toward: f32, k: u32) -> f32 {
    let mut y = x;
    for _ in 0..k {
        if toward > y {
            y = next_up(y);
        } else if toward < y {
            y = next_down(y);
        }
    }
    y
}

/// The case at `center`, size `s`, with `n` rays.
pub fn graze_case(name: &str, center: Vec3, s: f32, n: usize, seed: u32) -> GrazeCase {
    let rs = rects(center, s);
    let triangles: Vec<Triangle> = rs.iter().flat_map(|r| r.triangles()).collect();
    let (rays, aims) = (0..n as u32)
        .map(|i| {
            let r = |d: u32| random_f32(seed, i, d);
            let which = ((r(0) * rs.len() as f32) as usize).min(rs.len() - 1);
            let rect = rs[which];
            let mid = [
                0.5 * (rect.lo[0] + rect.hi[0]),
                0.5 * (rect.lo[1] + rect.hi[1]),
            ];
            let k = (r(1) * 4.0) as u32;
            let lerp = |j: usize, t: f32| rect.lo[j] + (rect.hi[j] - rect.lo[j]) * t;
            let edge_or_corner = r(2);
            let side = |x: f32| if x < 0.5 { 0 } else { 1 };
            let bound = |j: usize, which: usize| if which == 0 { rect.lo[j] } else { rect.hi[j] };
            let (a, b) = if edge_or_corner < 0.125 {
                (bound(0, side(r(3))), bound(1, side(r(4))))
            } else if edge_or_corner < 0.5625 {
                (bound(0, side(r(3))), lerp(1, r(4)))
            } else {
                (lerp(0, r(4)), bound(1, side(r(3))))
            };
            let p = rect.point(nudge(a, mid[0], k), nudge(b, mid[1], k));
            // Grazing direction: angle θ to the plane, azimuth φ in it, from either side.
            let theta = (1e-5f64.ln() + (0.3f64.ln() - 1e-5f64.ln()) * r(5) as f64).exp();
            let phi = std::f64::consts::TAU * r(6) as f64;
            let sign = if r(7) < 0.5 { -1.0 } else { 1.0 };
            let mut w = [0.0f64; 3];
            w[rect.axis] = sign * theta.sin();
            w[(rect.axis + 1) % 3] = theta.cos() * phi.cos();
            w[(rect.axis + 2) % 3] = theta.cos() * phi.sin();
            let dist = s as f64 * 10f64.powf(-1.0 + 2.5 * r(8) as f64);
            let pd = p.as_dvec3();
            let o = (pd - DVec3::from_array(w) * dist).as_vec3();
            let dir = (pd - o.as_dvec3()).as_vec3();
            let aim = Aim {
                flat_box: which < FLAT_QUADS,
                corner: edge_or_corner < 0.125,
                nudge: k,
                theta,
            };
            (Ray::new(o, dir, 0.0, f32::INFINITY), aim)
        })
        .unzip();
    GrazeCase {
        name: name.into(),
        triangles,
        rays,
        aims,
    }
}

/// CPU reference traversal with slab padding factor `pad`: every box whose slab test
/// ([`RayPrep::slab_padded`], far distances multiplied by `pad`) passes over
/// `[tmin, tmax]` is entered, and each reached leaf's triangles get the triangle test `test` (the
/// kernel's: [`TriTest::Watertight`] for the f32 kernels, the default of every timing run). Returns
/// the closest hit found (lowest primitive id on ties). Whether it is a hit is exactly whether the
/// closest-hit traversal with that padding hits: that traversal narrows `tmax` only after a hit.
pub fn reach(bvh: &FlatBvh, ray: &Ray, pad: f32, test: TriTest) -> GpuHit {
    let mut best = GpuHit {
        t: f32::INFINITY,
        prim_id: NO_HIT,
        u: 0.0,
        v: 0.0,
    };
    if !crate::trace::ray_is_valid(ray) || bvh.nodes.is_empty() {
        return best;
    }
    let p = RayPrep::new(ray);
    let slab = |lo: &[f32; 3], hi: &[f32; 3]| p.slab_padded(lo, hi, ray.tmin, ray.tmax, pad).0;
    let mut stack = vec![Child::Inner(0)];
    while let Some(c) = stack.pop() {
        match c {
            Child::Inner(i) => {
                let n = &bvh.nodes[i as usize];
                if slab(&n.left_min, &n.left_max) {
                    stack.push(n.left());
                }
                if slab(&n.right_min, &n.right_max) {
                    stack.push(n.right());
                }
            }
            Child::Leaf { first, count } => {
                for tri in &bvh.triangles[first as usize..(first + count) as usize] {
                    if let Some((t, u, v)) = p.intersect_with(test, tri, ray.tmin, ray.tmax) {
                        if t < best.t || (t == best.t && tri.prim_id < best.prim_id) {
                            best = GpuHit {
                                t,
                                prim_id: tri.prim_id,
                                u,
                                v,
                            };
                        }
                    }
                }
            }
        }
    }
    best
}

/// Triangle test `test` against every triangle, no boxes: what any traversal can find at best.
pub fn no_boxes(bvh: &FlatBvh, ray: &Ray, test: TriTest) -> bool {
    if !crate::trace::ray_is_valid(ray) {
        return false;
    }
    let p = RayPrep::new(ray);
    bvh.triangles
        .iter()
        .any(|t| p.intersect_with(test, t, ray.tmin, ray.tmax).is_some())
}

/// Per-ray references of a case: the f64 brute force hits, and the f32 test with no boxes hits.
#[derive(Clone, Debug)]
pub struct References {
    /// The f64 brute force hits the ray.
    pub f64_hit: Vec<bool>,
    /// The kernel's triangle test (f32 watertight in the accuracy study) over every triangle, no
    /// boxes, hits the ray.
    pub f32_hit: Vec<bool>,
}

impl References {
    /// Computes both references for `rays` (rayon), the box-free one with triangle test `test`.
    pub fn new(bvh: &FlatBvh, rays: &[Ray], test: TriTest) -> Self {
        use rayon::prelude::*;
        let tris = triangles_of(bvh);
        let f64_hit = rays
            .par_iter()
            .map(|r| brute_closest_f64(&tris, r).prim_id != NO_HIT)
            .collect();
        let f32_hit = rays.par_iter().map(|r| no_boxes(bvh, r, test)).collect();
        Self { f64_hit, f32_hit }
    }
}

/// False misses of one traversal's hits against the references.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct FalseMisses {
    /// Rays traced.
    pub rays: usize,
    /// Rays the f64 brute force hits.
    pub f64_hits: usize,
    /// Rays the f64 brute force hits and the traversal misses.
    pub vs_f64: usize,
    /// Of those, rays the f32 test with no boxes hits: culled by a box.
    pub vs_f64_culled: usize,
    /// Rays the f32 test with no boxes hits and the traversal misses (box culling only, whatever
    /// the f64 reference says).
    pub vs_no_boxes: usize,
}

impl FalseMisses {
    /// Counts `hit[i]` (the traversal's outcome per ray) against `refs`.
    pub fn count(hit: &[bool], refs: &References) -> Self {
        let mut f = FalseMisses {
            rays: hit.len(),
            ..Default::default()
        };
        for (i, &h) in hit.iter().enumerate() {
            let (a, b) = (refs.f64_hit[i], refs.f32_hit[i]);
            f.f64_hits += a as usize;
            if !h && a {
                f.vs_f64 += 1;
                f.vs_f64_culled += b as usize;
            }
            if !h && b {
                f.vs_no_boxes += 1;
            }
        }
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::{build_triangles, BuildConfig};
    use crate::trace::{trace_all_ref, Traversal};

    fn flat(tris: &[Triangle]) -> FlatBvh {
        build_triangles(tris, &BuildConfig::default())
            .unwrap()
            .flatten(tris)
    }

    #[test]
    fn reach_with_the_default_padding_is_the_traversal() {
        for (name, c, s) in placements() {
            let case = graze_case(&name, c, s, 20_000, 77);
            let bvh = flat(&case.triangles);
            for test in [TriTest::Watertight, TriTest::WatertightFp64] {
                let traced = trace_all_ref(&bvh, &case.rays, false, Traversal::Ordered, test);
                for (r, t) in case.rays.iter().zip(&traced) {
                    assert_eq!(
                        reach(&bvh, r, SLAB_PAD, test).prim_id != NO_HIT,
                        t.is_hit(),
                        "{name} {test:?}: {r:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn ize_padding_culls_nothing_unpadded_does() {
        // The CPU side of the CI assertion in tests/hard_cases.rs: with the default padding no ray
        // the f64 reference hits is lost to a box, and without padding some are.
        let mut unpadded = 0;
        for (name, c, s) in placements() {
            let case = graze_case(&name, c, s, 1 << 15, 78);
            let bvh = flat(&case.triangles);
            let refs = References::new(&bvh, &case.rays, TriTest::Watertight);
            let hits = |pad: f32| -> Vec<bool> {
                case.rays
                    .iter()
                    .map(|r| reach(&bvh, r, pad, TriTest::Watertight).prim_id != NO_HIT)
                    .collect()
            };
            let ize = FalseMisses::count(&hits(SLAB_PAD), &refs);
            assert!(ize.f64_hits > case.rays.len() / 4, "{name}: {ize:?}");
            assert_eq!(ize.vs_f64_culled, 0, "{name}: {ize:?}");
            unpadded += FalseMisses::count(&hits(1.0), &refs).vs_f64_culled;
        }
        assert!(unpadded > 0, "no unpadded false miss");
    }

    #[test]
    fn targets_lie_on_the_rectangles() {
        let case = graze_case("t", Vec3::splat(1e7), 1e3, 1000, 5);
        let bvh = flat(&case.triangles);
        // Every ray passes near the scene: its closest approach to the scene box is small.
        let b = case
            .triangles
            .iter()
            .fold(crate::geom::Aabb::EMPTY, |b, t| b.union(t.bounds()));
        for r in &case.rays {
            let p = r.origin + r.dir;
            assert!(
                (p - b.min).min_element() >= -1.0 && (b.max - p).min_element() >= -1.0,
                "{r:?}"
            );
        }
        assert_eq!(bvh.triangles.len(), 18);
        assert_eq!(case.aims.len(), case.rays.len());
        assert!(case.aims.iter().any(|a| a.flat_box) && case.aims.iter().any(|a| !a.flat_box));
        assert!(case
            .aims
            .iter()
            .all(|a| a.theta >= 1e-5 * 0.999 && a.theta <= 0.3 * 1.001));
    }
}
