//! The `obvhs` crate's BVH2 builder (PLOC, Meister & Bittner 2018, then parallel reinsertion and
//! leaf collapsing), run on our per-triangle boxes and converted to our [`Bvh`].
//!
//! Only presets without spatial pre-splits are offered: with pre-splits one triangle lands in several
//! leaves, which our layout (every primitive in exactly one leaf, [`Bvh::validate`]) does not express.

use std::fmt;
use std::time::Instant;

use obvhs::aabb::Aabb as OAabb;
use obvhs::bvh2::Bvh2;
use obvhs::BvhBuildParams;

use super::{convert, PeerNode};
use crate::bvh::Bvh;
use crate::geom::Aabb;

/// An obvhs build preset (their names; each is `BvhBuildParams::<name>()`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    /// `very_fast_build`: PLOC search distance minimum, 1% reinsertion, leaves up to 8.
    VeryFast,
    /// `fast_build`: PLOC low, 2% reinsertion, leaves up to 8.
    Fast,
    /// `medium_build`: PLOC medium, 5% reinsertion (×2 after collapsing), leaves up to 8.
    Medium,
}

impl Preset {
    /// Every preset offered, fastest first.
    pub const ALL: [Preset; 3] = [Preset::VeryFast, Preset::Fast, Preset::Medium];

    /// The preset's parameters.
    pub fn params(self) -> BvhBuildParams {
        match self {
            Preset::VeryFast => BvhBuildParams::very_fast_build(),
            Preset::Fast => BvhBuildParams::fast_build(),
            Preset::Medium => BvhBuildParams::medium_build(),
        }
    }

    /// Short name for tables ("very_fast", "fast", "medium").
    pub fn name(self) -> &'static str {
        match self {
            Preset::VeryFast => "very_fast",
            Preset::Fast => "fast",
            Preset::Medium => "medium",
        }
    }
}

impl fmt::Display for Preset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Our boxes in obvhs's type (prepared once, outside any timing).
pub fn input(boxes: &[Aabb]) -> Vec<OAabb> {
    boxes
        .iter()
        .map(|b| OAabb::new(b.min.to_array().into(), b.max.to_array().into()))
        .collect()
}

/// Builds with `preset` on the calling thread's rayon pool; returns the tree and the wall time of
/// the whole `build_bvh2` call in ms.
pub fn build(input: &[OAabb], preset: Preset) -> (Bvh2, f64) {
    let t0 = Instant::now();
    let mut core = std::time::Duration::ZERO;
    let tree = obvhs::bvh2::builder::build_bvh2(input, preset.params(), &mut core);
    (tree, t0.elapsed().as_secs_f64() * 1e3)
}

fn ours(b: &OAabb) -> Aabb {
    Aabb::new(b.min.to_array().into(), b.max.to_array().into())
}

/// Converts an obvhs tree (root `nodes[0]`; an inner node's children at `first_index` and
/// `first_index + 1`; a leaf's primitives `primitive_indices[first_index..][..prim_count]`).
pub fn to_bvh(tree: &Bvh2, prim_count: usize, build_ms: f64) -> Result<Bvh, String> {
    let root = tree.nodes.first().ok_or("obvhs built no node")?;
    convert(
        (0, ours(root.aabb())),
        prim_count,
        build_ms,
        |h| -> Result<PeerNode<'_>, String> {
            let n = tree
                .nodes
                .get(h)
                .ok_or(format!("obvhs node {h} out of range"))?;
            let first = n.first_index as usize;
            if n.is_leaf() {
                tree.primitive_indices
                    .get(first..first + n.prim_count as usize)
                    .map(PeerNode::Leaf)
                    .ok_or(format!("obvhs leaf {h}: primitives out of range"))
            } else {
                let child = |c: usize| {
                    tree.nodes
                        .get(c)
                        .map(|x| (c, ours(x.aabb())))
                        .ok_or(format!("obvhs node {h}: child {c} out of range"))
                };
                Ok(PeerNode::Inner {
                    left: child(first)?,
                    right: child(first + 1)?,
                })
            }
        },
    )
}
