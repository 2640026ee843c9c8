//! Flattening the builder's tree into the GPU layout of [`crate::layout`] (Aila–Laine 2009 nodes
//! holding both children's boxes).

use bytemuck::Zeroable;

use super::tree::{Bvh, NodeKind};
use crate::geom::{Aabb, Triangle};
use crate::layout::{Child, FlatBvh, GpuNode, GpuTriangle};

impl Bvh {
    /// The tree as uploaded: inner nodes in depth-first order (left subtree first, so a left inner
    /// child directly follows its parent), root at 0; triangles in leaf order carrying their scene
    /// index as `prim_id`. A one-leaf tree becomes one node with the leaf on the left and an empty
    /// right child (count 0, empty box). `triangles` are the scene's triangles, indexed as the boxes
    /// the tree was built over.
    pub fn flatten(&self, triangles: &[Triangle]) -> FlatBvh {
        let tris = self
            .prim_order
            .iter()
            .map(|&p| GpuTriangle::new(&triangles[p as usize], p))
            .collect();
        let mut nodes = Vec::with_capacity(self.nodes.len() / 2 + 1);
        match self.nodes[0].kind {
            NodeKind::Leaf { first, count } => nodes.push(GpuNode::new(
                self.nodes[0].bounds,
                Child::Leaf { first, count },
                Aabb::EMPTY,
                Child::Leaf { first: 0, count: 0 },
            )),
            NodeKind::Inner { .. } => {
                self.emit(0, &mut nodes);
            }
        }
        FlatBvh {
            nodes,
            triangles: tris,
        }
    }

    /// Writes inner node `i` and its inner descendants; returns its flat index.
    fn emit(&self, i: u32, out: &mut Vec<GpuNode>) -> u32 {
        let at = out.len() as u32;
        out.push(GpuNode::zeroed());
        let NodeKind::Inner { left, right } = self.nodes[i as usize].kind else {
            unreachable!("emit is only called on inner nodes");
        };
        let child = |c: u32, out: &mut Vec<GpuNode>| match self.nodes[c as usize].kind {
            NodeKind::Leaf { first, count } => Child::Leaf { first, count },
            NodeKind::Inner { .. } => Child::Inner(self.emit(c, out)),
        };
        let l = child(left, out);
        let r = child(right, out);
        out[at as usize] = GpuNode::new(
            self.nodes[left as usize].bounds,
            l,
            self.nodes[right as usize].bounds,
            r,
        );
        at
    }
}
