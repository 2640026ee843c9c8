//! Tree statistics: shape, and the tree's cost under every metric (SPEC §6 field names).

use serde::Serialize;

use super::metric::Metric;
use super::tree::{Bvh, NodeKind};
use super::{BuildConfig, Heuristic};

/// Shape and cost of a tree. `nodes` counts inner nodes and leaves; `max_depth` is the depth of the
/// deepest node (root = 0); `leaf_size_histogram[k]` is the number of leaves holding `k`
/// primitives. Each cost is `Σ_inner p·C_T + Σ_leaf p·N·C_I` with p under that metric relative to
/// the root box, so any tree can be priced under every metric.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TreeStats {
    /// Inner nodes plus leaves.
    pub nodes: usize,
    /// Leaves.
    pub leaves: usize,
    /// Depth of the deepest node (root = 0).
    pub max_depth: u32,
    /// `leaf_size_histogram[k]` = number of leaves with `k` primitives.
    pub leaf_size_histogram: Vec<usize>,
    /// Cost under SAH.
    pub sah_cost: f64,
    /// Cost under SIROH.
    pub siroh_cost: f64,
    /// Cost under the exact interior metric.
    pub exact_cost: f64,
    /// Cost under the fitted metric, when the configuration has its field.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rays_cost: Option<f64>,
    /// The tree's build time in milliseconds.
    pub build_ms: f64,
}

impl Bvh {
    /// Cost of this tree under `heuristic` with the traversal/intersection costs of `cfg`.
    pub fn cost(&self, heuristic: Heuristic, cfg: &BuildConfig) -> f64 {
        let m = Metric::with_config(heuristic, cfg, &self.scene);
        let per_node = |n: &super::BvhNode| {
            let p = m.visit_probability(&n.bounds);
            match n.kind {
                NodeKind::Inner { .. } => p * cfg.ct,
                NodeKind::Leaf { count, .. } => p * count as f64 * cfg.ci,
            }
        };
        if heuristic == Heuristic::Exact {
            crate::stats::det_par_sum(&self.nodes, per_node)
        } else {
            self.nodes.iter().map(per_node).sum()
        }
    }

    /// Statistics of this tree, costs with the `ct`/`ci` of `cfg`.
    pub fn stats(&self, cfg: &BuildConfig) -> TreeStats {
        self.stats_with(cfg, true)
    }

    /// [`Bvh::stats`], pricing under the exact metric only when `exact` is set (else its cost is
    /// NaN): on millions of triangles that pricing takes most of the time.
    pub fn stats_with(&self, cfg: &BuildConfig, exact: bool) -> TreeStats {
        let mut leaves = 0;
        let mut hist = Vec::new();
        let mut max_depth = 0;
        let mut stack = vec![(0u32, 0u32)];
        while let Some((i, d)) = stack.pop() {
            max_depth = max_depth.max(d);
            match self.nodes[i as usize].kind {
                NodeKind::Inner { left, right } => {
                    stack.push((left, d + 1));
                    stack.push((right, d + 1));
                }
                NodeKind::Leaf { count, .. } => {
                    leaves += 1;
                    let c = count as usize;
                    if hist.len() <= c {
                        hist.resize(c + 1, 0);
                    }
                    hist[c] += 1;
                }
            }
        }
        TreeStats {
            nodes: self.nodes.len(),
            leaves,
            max_depth,
            leaf_size_histogram: hist,
            sah_cost: self.cost(Heuristic::Sah, cfg),
            siroh_cost: self.cost(Heuristic::Siroh, cfg),
            exact_cost: if exact {
                self.cost(Heuristic::Exact, cfg)
            } else {
                f64::NAN
            },
            rays_cost: cfg.rays.map(|_| self.cost(Heuristic::Rays, cfg)),
            build_ms: self.build_ms,
        }
    }
}

impl TreeStats {
    /// The cost under `h` (NaN for the fitted metric when it was not priced).
    pub fn cost_under(&self, h: Heuristic) -> f64 {
        match h {
            Heuristic::Sah => self.sah_cost,
            Heuristic::Siroh => self.siroh_cost,
            Heuristic::Exact => self.exact_cost,
            Heuristic::Rays => self.rays_cost.unwrap_or(f64::NAN),
        }
    }
}
