//! The builder's tree: nodes in an array, root first, and the primitive order its leaves index.
//! Every stage (top-down build, optimizer, collapse) takes and returns a [`Bvh`].

use super::{BuildConfig, OptimizeReport};
use crate::geom::Aabb;

/// What a builder node is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NodeKind {
    /// Primitives `prim_order[first..first + count]`.
    Leaf {
        /// First entry in [`Bvh::prim_order`].
        first: u32,
        /// Number of primitives (≥ 1).
        count: u32,
    },
    /// Two children, by index into [`Bvh::nodes`].
    Inner {
        /// Left child.
        left: u32,
        /// Right child.
        right: u32,
    },
}

/// One node of the builder's tree.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BvhNode {
    /// Tight box of the node's primitives.
    pub bounds: Aabb,
    /// Leaf or inner.
    pub kind: NodeKind,
}

/// A built tree: the builder's own node array (root at index 0), the primitive order its leaves
/// index, and the scene box every probability is relative to.
#[derive(Clone, Debug)]
pub struct Bvh {
    /// Nodes, root first; children always after their parent.
    pub nodes: Vec<BvhNode>,
    /// Primitive indices in leaf order.
    pub prim_order: Vec<u32>,
    /// Scene box (= root box).
    pub scene: Aabb,
    /// The configuration it was built with.
    pub config: BuildConfig,
    /// Wall-clock build time in milliseconds (the split searches and node output, not validation).
    pub build_ms: f64,
    /// What the optimizer did, one report per stage (one metric each), when it ran
    /// ([`BuildConfig::optimize`]); empty otherwise.
    pub optimize: Vec<OptimizeReport>,
    /// How much exact pricing the greedy build did (the exact metric with the binned search,
    /// where it matters: [`super::hybrid`]; `None` for every other build).
    pub exact_pricing: Option<super::ExactPricing>,
}
