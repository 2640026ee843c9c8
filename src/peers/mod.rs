//! Peers side by side (issue 7, `siroh compare`, built with the `peers` feature): the BVH builders
//! of the `obvhs` and `bvh` crates and Intel Embree 3, run on the same scenes and rays as ours.
//!
//! - [`obvhs_peer`], [`bvh_crate`]: build the peer's tree from the same per-triangle boxes ours
//!   builds from, then **convert it to our [`Bvh`]** (same topology, same boxes, same leaves) so our
//!   metrics price it ([`Bvh::stats`]), [`Bvh::validate`] checks it, and our CPU traversal counts
//!   nodes and triangles per ray over its flattened layout. The peers' own traversals are not used.
//! - [`embree`]: a thin FFI of our own to the system's `libembree3` (Debian `libembree-dev`,
//!   3.13.5): device, scene, one triangle geometry over shared buffers, commit, `rtcIntersect1`
//!   and `rtcIntersect8`. The scene's trees are Embree's own (BVH4/BVH8 with SIMD leaves): only
//!   their build time, speed and hits are compared.
//! - [`embree_builder`]: Embree's builder API (`rtcBuildBVH`) run with our cost model and leaf
//!   bounds, its binary tree converted to our [`Bvh`] like the crates' trees.

pub mod bvh_crate;
pub mod compare;
pub mod embree;
pub mod embree_builder;
pub mod obvhs_peer;

use crate::bvh::{BuildConfig, Bvh, BvhNode, NodeKind};
use crate::geom::Aabb;

/// One node of a peer's binary tree, as the converter sees it.
pub(crate) enum PeerNode<'a> {
    /// Two children (peer node handles) and their boxes.
    Inner {
        /// Left child handle and box.
        left: (usize, Aabb),
        /// Right child handle and box.
        right: (usize, Aabb),
    },
    /// Primitive indices (into the boxes the tree was built over).
    Leaf(&'a [u32]),
}

/// Converts a peer's binary tree into our [`Bvh`]: nodes in depth-first order from `root` (children
/// after their parent, as our builder emits them), leaves' primitives in leaf order. `node(h)` reads
/// peer node `h`; boxes are copied bit for bit (not refitted), so [`Bvh::validate`] tells whether
/// the peer's boxes are tight. `config` records nothing the converted tree obeys: it is ours with
/// default settings, kept because [`Bvh`] carries one.
pub(crate) fn convert<'a>(
    root: (usize, Aabb),
    prim_count: usize,
    build_ms: f64,
    mut node: impl FnMut(usize) -> Result<PeerNode<'a>, String>,
) -> Result<Bvh, String> {
    let mut nodes = vec![BvhNode {
        bounds: root.1,
        kind: NodeKind::Leaf { first: 0, count: 0 },
    }];
    let mut prim_order = Vec::with_capacity(prim_count);
    let mut stack = vec![(root.0, 0usize)];
    while let Some((h, slot)) = stack.pop() {
        if nodes.len() > 4 * prim_count.max(1) {
            return Err("peer tree has more nodes than a binary tree over its primitives".into());
        }
        match node(h)? {
            PeerNode::Leaf(prims) => {
                nodes[slot].kind = NodeKind::Leaf {
                    first: prim_order.len() as u32,
                    count: prims.len() as u32,
                };
                prim_order.extend_from_slice(prims);
            }
            PeerNode::Inner { left, right } => {
                let l = nodes.len();
                nodes.push(BvhNode {
                    bounds: left.1,
                    kind: NodeKind::Leaf { first: 0, count: 0 },
                });
                nodes.push(BvhNode {
                    bounds: right.1,
                    kind: NodeKind::Leaf { first: 0, count: 0 },
                });
                nodes[slot].kind = NodeKind::Inner {
                    left: l as u32,
                    right: l as u32 + 1,
                };
                stack.push((right.0, l + 1));
                stack.push((left.0, l));
            }
        }
    }
    Ok(Bvh {
        nodes,
        prim_order,
        scene: root.1,
        config: BuildConfig::default(),
        build_ms,
        optimize: Vec::new(),
        exact_pricing: None,
    })
}

/// Runs `f` on a rayon pool of `threads` threads (`None`: the global pool, all cores). Peers that
/// parallelise with rayon (obvhs, bvh) then use exactly that many threads.
pub fn with_threads<R: Send>(
    threads: Option<usize>,
    f: impl FnOnce() -> R + Send,
) -> Result<R, String> {
    match threads {
        None => Ok(f()),
        Some(n) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| format!("rayon pool of {n} threads: {e}"))?;
            Ok(pool.install(f))
        }
    }
}
