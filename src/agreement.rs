//! Per-ray comparison of two sets of hits for the same rays (GPU against the CPU reference, or
//! either against the f64 brute force): the same primitive, or both hit at an equal t (a tie
//! between overlapping or adjacent triangles), else a mismatch. Never a tolerance on a sum.

use serde::Serialize;

use crate::constants::NO_HIT;
use crate::layout::GpuHit;

/// Default relative tolerance for "equal t": a few f32 ULPs of the distance (GPU division may be
/// 2.5 ULP off per the Vulkan spec), scaled by max(t, 1).
pub const DEFAULT_REL_TOL: f64 = 1e-5;

/// How one ray's two answers relate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Both missed, or both hit the same primitive at t within the tolerance.
    Agree,
    /// Both hit different primitives at t within the tolerance.
    Tie,
    /// Anything else.
    Mismatch,
}

/// Compare two hits of the same ray: t "equal" within `rel_tol·max(|t|, 1)` (two GPU/CPU answers
/// of the same f32 arithmetic, whose differences are a few ULP of t; below t = 1 the tolerance is
/// `rel_tol` in world units). For a scene far smaller than 1 use [`verdict_abs`] with a floor
/// scaled to the scene.
pub fn verdict(a: &GpuHit, b: &GpuHit, rel_tol: f64) -> Verdict {
    verdict_abs(a, b, rel_tol, rel_tol)
}

/// As [`verdict`], with t "equal" within `max(rel_tol·|t|, abs_tol)`: the absolute floor
/// `abs_tol` (world units) is the caller's, e.g. a fraction of the scene's diagonal for comparisons
/// with the f64 brute force, where f32 rounding of t for grazing rays scales with the scene, not
/// with t — and where a fixed floor of 1 would make every pair of hits in a scene of extent 1e-9
/// a tie.
pub fn verdict_abs(a: &GpuHit, b: &GpuHit, rel_tol: f64, abs_tol: f64) -> Verdict {
    let (ha, hb) = (a.prim_id != NO_HIT, b.prim_id != NO_HIT);
    if !ha && !hb {
        return Verdict::Agree;
    }
    if ha != hb {
        return Verdict::Mismatch;
    }
    let (ta, tb) = (a.t as f64, b.t as f64);
    let close = (ta - tb).abs() <= (rel_tol * ta.abs().max(tb.abs())).max(abs_tol);
    match (a.prim_id == b.prim_id, close) {
        (true, true) => Verdict::Agree,
        (false, true) => Verdict::Tie,
        _ => Verdict::Mismatch,
    }
}

/// One disagreeing ray, for reports.
#[derive(Clone, Debug, Serialize)]
pub struct Disagreement {
    /// Ray index.
    pub ray: usize,
    /// First answer (e.g. GPU): t, prim.
    pub a: (f32, u32),
    /// Second answer (e.g. CPU): t, prim.
    pub b: (f32, u32),
    /// |ta − tb| / max(|t|, 1) (infinite when one side missed).
    pub rel_dt: f64,
}

/// Counts over a set of rays, with the worst disagreements.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Agreement {
    /// Rays compared.
    pub rays: usize,
    /// Same answer.
    pub agree: usize,
    /// Equal-t ties between different primitives.
    pub ties: usize,
    /// Mismatches.
    pub mismatches: usize,
    /// Disagreements on rays the f64 oracle flagged ambiguous (an exact hit within the f32 test's
    /// error bound past `tmin`, which the f32 test may reject): not mismatches
    /// ([`compare_with_oracle`]).
    pub ambiguous: usize,
    /// Rays whose hit/miss status agrees but whose counters differ (when counters were compared).
    pub counter_differences: usize,
    /// Up to 10 mismatches (largest rel_dt first), then up to 5 ties.
    pub worst: Vec<Disagreement>,
}

/// Compare `a[i]` with `b[i]` for every ray, as [`verdict`].
pub fn compare(a: &[GpuHit], b: &[GpuHit], rel_tol: f64) -> Agreement {
    compare_abs(a, b, rel_tol, rel_tol)
}

/// As [`compare`], with the absolute t floor `abs_tol` of [`verdict_abs`] instead of `rel_tol`.
pub fn compare_abs(a: &[GpuHit], b: &[GpuHit], rel_tol: f64, abs_tol: f64) -> Agreement {
    compare_with_oracle(a, b, &[], rel_tol, abs_tol)
}

/// As [`compare_abs`] against an oracle (the f64 brute force) whose answer for ray `i` is flagged
/// `ambiguous[i]` (missing entries: not ambiguous): a disagreement on such a ray is counted in
/// [`Agreement::ambiguous`] instead of the mismatches.
pub fn compare_with_oracle(
    a: &[GpuHit],
    b: &[GpuHit],
    ambiguous: &[bool],
    rel_tol: f64,
    abs_tol: f64,
) -> Agreement {
    let mut out = Agreement {
        rays: a.len().min(b.len()),
        ..Default::default()
    };
    let mut mism = Vec::new();
    let mut ties = Vec::new();
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        let v = verdict_abs(x, y, rel_tol, abs_tol);
        let d = || {
            let rel_dt = if (x.prim_id == NO_HIT) != (y.prim_id == NO_HIT) {
                f64::INFINITY
            } else {
                (x.t as f64 - y.t as f64).abs() / (x.t as f64).abs().max(1.0)
            };
            Disagreement {
                ray: i,
                a: (x.t, x.prim_id),
                b: (y.t, y.prim_id),
                rel_dt,
            }
        };
        match v {
            Verdict::Agree => out.agree += 1,
            Verdict::Tie => {
                out.ties += 1;
                if ties.len() < 5 {
                    ties.push(d());
                }
            }
            Verdict::Mismatch if ambiguous.get(i).copied().unwrap_or(false) => out.ambiguous += 1,
            Verdict::Mismatch => {
                out.mismatches += 1;
                mism.push(d());
            }
        }
    }
    mism.sort_by(|p, q| q.rel_dt.total_cmp(&p.rel_dt));
    mism.truncate(10);
    out.worst = mism;
    out.worst.extend(ties);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn h(t: f32, p: u32) -> GpuHit {
        GpuHit {
            t,
            prim_id: p,
            u: 0.0,
            v: 0.0,
        }
    }

    #[test]
    fn verdicts() {
        let miss = h(f32::INFINITY, NO_HIT);
        assert_eq!(verdict(&miss, &miss, 1e-5), Verdict::Agree);
        assert_eq!(verdict(&h(2.0, 3), &h(2.0, 3), 1e-5), Verdict::Agree);
        assert_eq!(verdict(&h(2.0, 3), &h(2.000001, 4), 1e-5), Verdict::Tie);
        assert_eq!(verdict(&h(2.0, 3), &h(2.5, 4), 1e-5), Verdict::Mismatch);
        assert_eq!(verdict(&h(2.0, 3), &h(2.5, 3), 1e-5), Verdict::Mismatch);
        assert_eq!(verdict(&h(2.0, 3), &miss, 1e-5), Verdict::Mismatch);
        let a = compare(
            &[h(1.0, 1), h(1.0, 1), miss],
            &[h(1.0, 1), h(1.0, 2), h(3.0, 0)],
            1e-5,
        );
        assert_eq!((a.rays, a.agree, a.ties, a.mismatches), (3, 1, 1, 1));
        assert_eq!(a.worst[0].ray, 2);
        assert!(a.worst[0].rel_dt.is_infinite());
    }
}

#[cfg(test)]
mod oracle_tests {
    use super::*;

    #[test]
    fn ambiguous_rays_are_not_mismatches() {
        let h = |t: f32, p: u32| GpuHit {
            t,
            prim_id: p,
            u: 0.0,
            v: 0.0,
        };
        let miss = h(f32::INFINITY, NO_HIT);
        let a = compare_with_oracle(
            &[miss, miss, h(1.0, 1)],
            &[h(1e-7, 0), h(1e-7, 0), h(1.0, 1)],
            &[true, false],
            1e-5,
            0.0,
        );
        assert_eq!((a.agree, a.ambiguous, a.mismatches), (1, 1, 1));
        assert_eq!(a.worst[0].ray, 1);
    }
}

#[cfg(test)]
mod abs_tests {
    use super::*;

    #[test]
    fn absolute_tolerance_widens_equal_t() {
        let a = GpuHit {
            t: 0.00867,
            prim_id: 3,
            u: 0.0,
            v: 0.0,
        };
        let b = GpuHit {
            t: 0.00878,
            prim_id: 3,
            u: 0.0,
            v: 0.0,
        };
        assert_eq!(verdict(&a, &b, 1e-4), Verdict::Mismatch);
        assert_eq!(verdict_abs(&a, &b, 1e-4, 4e-4), Verdict::Agree);
        assert_eq!(
            verdict_abs(&a, &GpuHit { prim_id: 4, ..b }, 1e-4, 4e-4),
            Verdict::Tie
        );
    }

    /// The floor is the caller's: in a scene of extent ~1e-13, a hit 60 times nearer is a
    /// mismatch under a floor scaled to the scene (it was a tie under the fixed floor of 1 that
    /// [`verdict`] keeps), and a few ULP of t still agree.
    #[test]
    fn the_absolute_floor_scales_with_the_scene() {
        let h = |t: f32, prim_id: u32| GpuHit {
            t,
            prim_id,
            u: 0.0,
            v: 0.0,
        };
        let (far, near) = (h(3.02e-14, 0), h(5.1e-16, 120));
        assert_eq!(verdict(&far, &near, 1e-5), Verdict::Tie);
        let floor = 1e-5 * 1e-13;
        assert_eq!(verdict_abs(&far, &near, 1e-5, floor), Verdict::Mismatch);
        let ulps = h(f32::from_bits(3.02e-14f32.to_bits() + 3), 0);
        assert_eq!(verdict_abs(&far, &ulps, 1e-5, floor), Verdict::Agree);
        // No floor at all: relative only.
        assert_eq!(
            verdict_abs(&h(1e-3, 1), &h(1.001e-3, 1), 1e-5, 0.0),
            Verdict::Mismatch
        );
    }
}
