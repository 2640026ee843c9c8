//! The `bvh` crate's builder (binned SAH with 6 buckets on the longest centroid axis, one
//! primitive per leaf), run on our per-triangle boxes and converted to our [`Bvh`].

use std::time::Instant;

use bvh::aabb::{Aabb as BAabb, Bounded};
use bvh::bounding_hierarchy::{BHShape, BoundingHierarchy};
use bvh::bvh::{Bvh as BTree, BvhNode as BNode};
use nalgebra::Point3;

use super::{convert, PeerNode};
use crate::bvh::Bvh;
use crate::geom::Aabb;

/// One primitive as the `bvh` crate sees it: its box and the node the builder assigns it.
#[derive(Clone, Debug)]
pub struct Shape {
    bounds: BAabb<f32, 3>,
    node: usize,
}

impl Bounded<f32, 3> for Shape {
    fn aabb(&self) -> BAabb<f32, 3> {
        self.bounds
    }
}

impl BHShape<f32, 3> for Shape {
    fn set_bh_node_index(&mut self, i: usize) {
        self.node = i;
    }
    fn bh_node_index(&self) -> usize {
        self.node
    }
}

/// Our boxes as the crate's shapes (prepared once, outside any timing).
pub fn input(boxes: &[Aabb]) -> Vec<Shape> {
    boxes
        .iter()
        .map(|b| Shape {
            bounds: BAabb::with_bounds(
                Point3::new(b.min.x, b.min.y, b.min.z),
                Point3::new(b.max.x, b.max.y, b.max.z),
            ),
            node: 0,
        })
        .collect()
}

/// Builds single-threaded (`Bvh::build`) or with rayon (`Bvh::build_par`, on the calling thread's
/// pool); returns the tree and the wall time of the call in ms.
pub fn build(shapes: &mut [Shape], parallel: bool) -> (BTree<f32, 3>, f64) {
    let t0 = Instant::now();
    let tree = if parallel {
        BTree::build_par(shapes)
    } else {
        BTree::build(shapes)
    };
    (tree, t0.elapsed().as_secs_f64() * 1e3)
}

fn ours(b: &BAabb<f32, 3>) -> Aabb {
    Aabb::new(
        glam::Vec3::new(b.min.x, b.min.y, b.min.z),
        glam::Vec3::new(b.max.x, b.max.y, b.max.z),
    )
}

/// Converts a `bvh` tree (root `nodes[0]`; inner nodes hold their children's boxes, a leaf holds
/// one shape index). `shapes` gives a one-leaf tree its root box.
pub fn to_bvh(tree: &BTree<f32, 3>, shapes: &[Shape], build_ms: f64) -> Result<Bvh, String> {
    let root_box = match tree.nodes.first().ok_or("bvh built no node")? {
        BNode::Node {
            child_l_aabb,
            child_r_aabb,
            ..
        } => ours(child_l_aabb).union(ours(child_r_aabb)),
        BNode::Leaf { shape_index, .. } => ours(
            &shapes
                .get(*shape_index)
                .ok_or("bvh leaf: shape out of range")?
                .bounds,
        ),
    };
    // Leaves hold one shape as a `usize`; ours are `u32` slices, so keep them in a table.
    let leaf_prims: Vec<u32> = tree
        .nodes
        .iter()
        .map(|n| match n {
            BNode::Leaf { shape_index, .. } => *shape_index as u32,
            BNode::Node { .. } => u32::MAX,
        })
        .collect();
    convert(
        (0, root_box),
        shapes.len(),
        build_ms,
        |h| -> Result<PeerNode<'_>, String> {
            match tree
                .nodes
                .get(h)
                .ok_or(format!("bvh node {h} out of range"))?
            {
                BNode::Leaf { .. } => Ok(PeerNode::Leaf(std::slice::from_ref(&leaf_prims[h]))),
                BNode::Node {
                    child_l_index,
                    child_l_aabb,
                    child_r_index,
                    child_r_aabb,
                    ..
                } => Ok(PeerNode::Inner {
                    left: (*child_l_index, ours(child_l_aabb)),
                    right: (*child_r_index, ours(child_r_aabb)),
                }),
            }
        },
    )
}
