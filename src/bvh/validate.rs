//! Tree invariants, checked in tests and after every build in debug builds.

use super::tree::{Bvh, NodeKind};
use crate::geom::Aabb;

impl Bvh {
    /// Checks that every primitive is in exactly one leaf, that no leaf is empty, that every node is
    /// reachable once from the root, that child boxes lie inside their parent's, and that every box
    /// is tight (a leaf's box is the union of its primitives' boxes, an inner node's the union of
    /// its children's). The error names the first node at fault.
    pub fn validate(&self, boxes: &[Aabb]) -> Result<(), String> {
        if self.nodes.is_empty() {
            return Err("no nodes".into());
        }
        if self.prim_order.len() != boxes.len() {
            return Err(format!(
                "prim_order has {} entries for {} primitives",
                self.prim_order.len(),
                boxes.len()
            ));
        }
        let mut seen_prim = vec![false; boxes.len()];
        let mut seen_slot = vec![false; self.prim_order.len()];
        let mut seen_node = vec![false; self.nodes.len()];
        let mut stack = vec![0u32];
        while let Some(i) = stack.pop() {
            let node = self
                .nodes
                .get(i as usize)
                .ok_or(format!("node {i} out of range"))?;
            if std::mem::replace(&mut seen_node[i as usize], true) {
                return Err(format!("node {i} reached twice"));
            }
            let union = match node.kind {
                NodeKind::Leaf { first, count } => {
                    if count == 0 {
                        return Err(format!("leaf {i} is empty"));
                    }
                    let (f, c) = (first as usize, count as usize);
                    if f + c > self.prim_order.len() {
                        return Err(format!("leaf {i} range {f}..{} out of bounds", f + c));
                    }
                    let mut u = Aabb::EMPTY;
                    for (k, seen) in seen_slot[f..f + c].iter_mut().enumerate() {
                        if std::mem::replace(seen, true) {
                            return Err(format!("leaf {i}: slot {} in two leaves", f + k));
                        }
                        let p = self.prim_order[f + k] as usize;
                        if p >= boxes.len() {
                            return Err(format!("leaf {i}: primitive {p} out of range"));
                        }
                        if std::mem::replace(&mut seen_prim[p], true) {
                            return Err(format!("primitive {p} in two leaves"));
                        }
                        u = u.union(boxes[p]);
                    }
                    u
                }
                NodeKind::Inner { left, right } => {
                    let mut u = Aabb::EMPTY;
                    for c in [left, right] {
                        let child = self
                            .nodes
                            .get(c as usize)
                            .ok_or(format!("node {i}: child {c} out of range"))?;
                        if !node.bounds.contains_box(&child.bounds) {
                            return Err(format!("node {i}: child {c} box sticks out"));
                        }
                        u = u.union(child.bounds);
                        stack.push(c);
                    }
                    u
                }
            };
            if union != node.bounds {
                use crate::text::point;
                return Err(format!(
                    "node {i}: box {}..{} is not tight (the union of its contents is {}..{})",
                    point(node.bounds.min.to_array()),
                    point(node.bounds.max.to_array()),
                    point(union.min.to_array()),
                    point(union.max.to_array())
                ));
            }
        }
        if let Some(p) = seen_prim.iter().position(|&s| !s) {
            return Err(format!("primitive {p} in no leaf"));
        }
        if let Some(n) = seen_node.iter().position(|&s| !s) {
            return Err(format!("node {n} unreachable"));
        }
        if self.nodes[0].bounds != self.scene {
            return Err("root box differs from the scene box".into());
        }
        Ok(())
    }
}
