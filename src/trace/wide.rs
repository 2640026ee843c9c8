//! The CPU reference traversal of wide trees ([`crate::bvh::WideBvh`], issue 18), with the binary
//! traversal's rules (the same watertight triangle test and slab test, ties at equal t to the lower
//! primitive id, closest or any hit) and counters: wide nodes visited, child boxes tested,
//! triangles tested.
//!
//! A visited node tests every child box against `(tmin, best t]`; the children hit are ordered by
//! entry t (ties: the binary tree's left-to-right order), the nearest is taken next and the others
//! pushed, the farthest deepest. A popped entry whose entry t lies beyond the best hit found since
//! it was pushed is skipped (closest hit). The stack is a vector: a wide tree of depth d needs at
//! most d·(width − 1) entries.

use rayon::prelude::*;

use super::{ray_is_valid, RayPrep, TraceResult, TriTest};
use crate::bvh::{WideBvh, WideKind};
use crate::constants::NO_HIT;
use crate::geom::{Ray, Triangle};
use crate::layout::{Child, GpuHit, GpuTriangle, GpuWideSlot};

/// A wide tree laid out for traversal: per node its children's boxes and links, and the
/// triangles in leaf order.
#[derive(Clone, Debug)]
pub struct FlatWide {
    /// Largest number of children of a node.
    pub width: u32,
    /// Nodes, root first.
    pub nodes: Vec<FlatWideNode>,
    /// Triangles in leaf order.
    pub triangles: Vec<GpuTriangle>,
}

/// One wide node: its children's boxes and what they are.
#[derive(Clone, Debug)]
pub struct FlatWideNode {
    /// Per child: lower corner, upper corner, node or leaf.
    pub children: Vec<([f32; 3], [f32; 3], WideKind)>,
}

impl FlatWide {
    /// The traversal layout of `tree` over the scene's `triangles` (indexed by primitive id).
    pub fn new(tree: &WideBvh, triangles: &[Triangle]) -> FlatWide {
        FlatWide {
            width: tree.width,
            nodes: tree
                .nodes
                .iter()
                .map(|n| FlatWideNode {
                    children: n
                        .children
                        .iter()
                        .map(|c| (c.bounds.min.to_array(), c.bounds.max.to_array(), c.kind))
                        .collect(),
                })
                .collect(),
            triangles: tree
                .prim_order
                .iter()
                .map(|&p| GpuTriangle::new(&triangles[p as usize], p))
                .collect(),
        }
    }
}

impl FlatWide {
    /// The GPU layout: `width` slots per node ([`GpuWideSlot`]), unused slots empty.
    pub fn gpu_slots(&self) -> Vec<GpuWideSlot> {
        let w = self.width as usize;
        let mut out = vec![GpuWideSlot::EMPTY; self.nodes.len() * w];
        for (i, n) in self.nodes.iter().enumerate() {
            for (k, (lo, hi, kind)) in n.children.iter().enumerate() {
                let child = match *kind {
                    WideKind::Node(j) => Child::Inner(j),
                    WideKind::Leaf { first, count } => Child::Leaf { first, count },
                };
                let (link, count) = child.encode();
                out[i * w + k] = GpuWideSlot {
                    min: *lo,
                    link,
                    max: *hi,
                    count,
                };
            }
        }
        out
    }
}

/// A wide traversal's result: the binary result's fields (`nodes_visited` counting wide nodes)
/// and the child boxes tested.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WideTrace {
    /// Hit and counters.
    pub result: TraceResult,
    /// Child boxes tested.
    pub boxes_tested: u32,
}

/// Closest hit (`any_hit` false) or any hit of `ray` in `tree`.
pub fn trace_wide(tree: &FlatWide, ray: &Ray, any_hit: bool) -> WideTrace {
    trace_wide_with(tree, ray, any_hit, TriTest::WatertightFp64)
}

/// [`trace_wide`] with the triangle test `test` (the reference of the kernel built without the
/// f64 fallback: [`TriTest::Watertight`]).
pub fn trace_wide_with(tree: &FlatWide, ray: &Ray, any_hit: bool, test: TriTest) -> WideTrace {
    let mut out = WideTrace {
        result: TraceResult::MISS,
        boxes_tested: 0,
    };
    if !ray_is_valid(ray) || tree.nodes.is_empty() {
        return out;
    }
    let prep = RayPrep::new(ray);
    let (mut best_t, mut best_prim, mut best_u, mut best_v) = (ray.tmax, NO_HIT, 0.0, 0.0);
    let mut stack: Vec<(WideKind, f32)> = Vec::new();
    let mut hits: Vec<(f32, usize)> = Vec::with_capacity(tree.width as usize);
    let mut cur = Some(WideKind::Node(0));
    'walk: while let Some(c) = cur {
        match c {
            WideKind::Node(i) => {
                out.result.nodes_visited += 1;
                let node = &tree.nodes[i as usize];
                hits.clear();
                for (k, (lo, hi, _)) in node.children.iter().enumerate() {
                    out.boxes_tested += 1;
                    let (hit, t) = prep.slab(lo, hi, ray.tmin, best_t);
                    if hit {
                        hits.push((t, k));
                    }
                }
                // Stable: equal entry t keep the children's order.
                hits.sort_by(|a, b| a.0.total_cmp(&b.0));
                for &(t, k) in hits.iter().skip(1).rev() {
                    stack.push((node.children[k].2, t));
                }
                cur = hits.first().map(|&(_, k)| node.children[k].2);
            }
            WideKind::Leaf { first, count } => {
                for j in first..first + count {
                    out.result.tris_tested += 1;
                    let tri = &tree.triangles[j as usize];
                    if let Some((t, u, v)) = prep.intersect_with(test, tri, ray.tmin, best_t) {
                        if t < best_t || (t == best_t && tri.prim_id < best_prim) {
                            (best_t, best_prim, best_u, best_v) = (t, tri.prim_id, u, v);
                            if any_hit {
                                break 'walk;
                            }
                        }
                    }
                }
                cur = None;
            }
        }
        if cur.is_none() {
            while let Some((e, t)) = stack.pop() {
                if any_hit || t <= best_t {
                    cur = Some(e);
                    break;
                }
            }
        }
    }
    if best_prim != NO_HIT {
        out.result.hit = GpuHit {
            t: best_t,
            prim_id: best_prim,
            u: best_u,
            v: best_v,
        };
    }
    out
}

/// [`trace_wide`] for every ray, in parallel (rayon), results in ray order.
pub fn trace_wide_all(tree: &FlatWide, rays: &[Ray], any_hit: bool) -> Vec<WideTrace> {
    trace_wide_all_with(tree, rays, any_hit, TriTest::WatertightFp64)
}

/// [`trace_wide_with`] for every ray, in parallel (rayon), results in ray order.
pub fn trace_wide_all_with(
    tree: &FlatWide,
    rays: &[Ray],
    any_hit: bool,
    test: TriTest,
) -> Vec<WideTrace> {
    rays.par_iter()
        .map(|r| trace_wide_with(tree, r, any_hit, test))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::testutil::{interior_rays, random_triangles, Rng};
    use crate::bvh::{build_triangles, collapse, BuildConfig, Heuristic, WIDTHS};
    use crate::geom::Aabb;
    use crate::trace::{trace_any, trace_closest};
    use glam::Vec3;

    /// Every width finds the binary traversal's hit for every ray (closest: the same primitive
    /// and t, the tie rule making it order-independent; any hit: hit or not), on random, clustered
    /// and coplanar-copy scenes, for SAH and SIROH trees; a visited node tests at most `width`
    /// boxes.
    #[test]
    fn wide_traversal_finds_the_binary_traversals_hits() {
        let mut rng = Rng::new(12);
        let unit = Aabb::new(Vec3::ZERO, Vec3::new(10.0, 4.0, 6.0));
        let mut scenes = vec![
            random_triangles(&mut rng, 2000, &unit, 0.8),
            random_triangles(&mut rng, 300, &unit, 4.0),
        ];
        // Coplanar copies: ties at equal t everywhere.
        let base = random_triangles(&mut rng, 100, &unit, 1.0);
        scenes.push(base.iter().chain(base.iter()).copied().collect());
        for tris in &scenes {
            let bounds = tris.iter().fold(Aabb::EMPTY, |a, t| a.union(t.bounds()));
            let rays = interior_rays(&mut rng, 3000, &bounds);
            for h in [Heuristic::Sah, Heuristic::Siroh] {
                let cfg = BuildConfig {
                    heuristic: h,
                    ..BuildConfig::default()
                };
                let bin = build_triangles(tris, &cfg).unwrap();
                let flat = bin.flatten(tris);
                for w in WIDTHS {
                    let wide = collapse(&bin, w, &cfg).unwrap();
                    let fw = FlatWide::new(&wide, tris);
                    let (mut hits, mut misses) = (0, 0);
                    for r in &rays {
                        let a = trace_closest(&flat, r);
                        let b = trace_wide(&fw, r, false);
                        assert_eq!(
                            (a.hit.prim_id, a.hit.t.to_bits()),
                            (b.result.hit.prim_id, b.result.hit.t.to_bits()),
                            "{h} width {w}: closest hit differs for {r:?}"
                        );
                        let c = trace_any(&flat, r);
                        let d = trace_wide(&fw, r, true);
                        assert_eq!(c.is_hit(), d.result.is_hit(), "{h} width {w}: any hit");
                        assert!(b.boxes_tested <= w * b.result.nodes_visited);
                        assert!(b.result.nodes_visited >= 1);
                        if a.is_hit() {
                            hits += 1;
                        } else {
                            misses += 1;
                        }
                    }
                    assert!(hits > 100 && misses > 0, "{h} width {w}: {hits} hits");
                }
            }
        }
    }

    /// Invalid rays are misses with zero counters, as in the binary traversal.
    #[test]
    fn invalid_rays_are_misses() {
        let tris = vec![Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y)];
        let cfg = BuildConfig::default();
        let wide = collapse(&build_triangles(&tris, &cfg).unwrap(), 4, &cfg).unwrap();
        let fw = FlatWide::new(&wide, &tris);
        for r in [
            Ray::new(Vec3::NAN, Vec3::Z, 0.0, 1.0),
            Ray::new(Vec3::ZERO, Vec3::ZERO, 0.0, 1.0),
            Ray::new(Vec3::ZERO, Vec3::Z, 2.0, 1.0),
        ] {
            let t = trace_wide(&fw, &r, false);
            assert!(!t.result.is_hit());
            assert_eq!((t.result.nodes_visited, t.boxes_tested), (0, 0));
        }
        // A valid ray through the one triangle hits it.
        let r = Ray::new(Vec3::new(0.2, 0.2, -1.0), Vec3::Z, 0.0, f32::INFINITY);
        assert!(trace_wide(&fw, &r, false).result.is_hit());
    }
}
