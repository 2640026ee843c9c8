//! Quantized binary nodes for the traversal kernels' `quantized` variants (`glsl/trace.comp`,
//! QUANTIZED): the same tree as [`FlatBvh`], each inner node in 32 bytes instead of 64, so that a
//! traversal step reads two 16-byte words instead of four.
//!
//! A node holds its own box's lower corner `o` (f32), per axis a power-of-two scale `2^e` (the
//! biased exponent byte, as in the compressed 8-wide nodes of [`crate::cwbvh`]) and its two
//! children's boxes as 8-bit offsets in that frame, rounded outwards: a child's decoded box
//! `o + q·2^e` (in f32, exactly as the kernel computes it) contains its real box. The two children
//! sit in consecutive slots of the node array (`base`, `base + 1`); an inner child's slot is its
//! node, a leaf child's slot a leaf record (first triangle, count). Slot 0 is the root.
//!
//! Words of a slot (2 × vec4):
//!
//! ```text
//! inner: (o.x, o.y, o.z, base | left leaf << 31 | right leaf << 30)
//!        (e.x | e.y << 8 | e.z << 16, q0, q1, q2)
//!        q0..q2: bytes left lo x y z, left hi x y z, right lo x y z, right hi x y z
//! leaf:  (first triangle, count, lo.x, lo.y) (lo.z, hi.x, hi.y, hi.z)
//! ```
//!
//! A leaf's slot holds its exact box, which the kernels test (within the best hit) before its
//! triangles: the rounded boxes of leaves around a secondary ray's origin would otherwise let it
//! test their triangles (Conference shadow rays: 4.54 triangles per ray with rounded leaf boxes,
//! 2.66 with exact ones, as on the exact tree).
//!
//! The boxes grow by at most 1/255 of the node's extent per side, so a ray may visit a few more
//! nodes than on the exact tree; [`QuantizedBvh::decoded`] is the exact-layout tree with the
//! decoded boxes, on which the CPU reference visits the same nodes and tests the same triangles
//! as the quantized kernels.

use bytemuck::{Pod, Zeroable};
use glam::Vec3;

use crate::cwbvh::decode;
use crate::geom::Aabb;
use crate::layout::{Child, FlatBvh, GpuNode};

/// Flag bits of an inner slot's `base` word: the left or right child is a leaf record.
pub const LEFT_LEAF: u32 = 1 << 31;
/// See [`LEFT_LEAF`].
pub const RIGHT_LEAF: u32 = 1 << 30;
/// Most slots a quantized tree can have (the `base` word's index bits).
pub const MAX_SLOTS: u64 = 1 << 30;

/// One slot of the quantized node array, 32 bytes = 2 × vec4 (see the module docs).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct GpuQSlot {
    pub w: [u32; 8],
}
const _: () = assert!(std::mem::size_of::<GpuQSlot>() == 32);

/// A tree's quantized node array and the tree its decoded boxes make.
#[derive(Clone, Debug)]
pub struct QuantizedBvh {
    /// Slots, root first.
    pub slots: Vec<GpuQSlot>,
    /// The input tree (same nodes, links and triangles) with every child box replaced by its
    /// decoded box: what the quantized kernels traverse.
    pub decoded: FlatBvh,
    /// Per triangle index, the exact box of the leaf that starts there (empty elsewhere): what
    /// the kernels test a leaf against before its triangles.
    pub leaf_boxes: Vec<crate::trace::LeafBox>,
}

impl QuantizedBvh {
    /// The CPU reference of the quantized kernels: the decoded tree, leaves entered through
    /// their exact boxes (the same nodes visited, triangles tested and hits, ray by ray).
    pub fn reference(
        &self,
        rays: &[crate::geom::Ray],
        any_hit: bool,
        traversal: crate::trace::Traversal,
        test: crate::trace::TriTest,
    ) -> Vec<crate::trace::TraceResult> {
        crate::trace::trace_all_leaf_boxes(
            &self.decoded,
            Some(&self.leaf_boxes),
            rays,
            any_hit,
            traversal,
            test,
        )
    }
}

/// The decoded box of one child: axis `a` from bytes `q[a]` (lo) and `q[3 + a]` (hi).
fn decode_box(o: [f32; 3], e: [u8; 3], q: &[u8; 6]) -> Aabb {
    let lo: [f32; 3] = std::array::from_fn(|a| decode(o[a], e[a], q[a]));
    let hi: [f32; 3] = std::array::from_fn(|a| decode(o[a], e[a], q[3 + a]));
    Aabb::new(Vec3::from(lo), Vec3::from(hi))
}

/// Whether `b` is the empty box of an absent child (see [`GpuNode`]).
fn is_empty(b: &Aabb) -> bool {
    (0..3).any(|a| b.min[a] > b.max[a])
}

/// Quantize `tree`; an error names a node whose boxes cannot be quantized (non-finite) or a tree
/// too large for the slot index.
pub fn quantize(tree: &FlatBvh) -> Result<QuantizedBvh, String> {
    if tree.nodes.is_empty() {
        return Err("an empty tree has no quantized nodes".into());
    }
    let slots_needed = 1 + 2 * tree.nodes.len() as u64;
    if slots_needed > MAX_SLOTS {
        return Err(format!(
            "{} inner nodes need {slots_needed} quantized slots; at most {MAX_SLOTS}",
            tree.nodes.len()
        ));
    }
    let mut slots = vec![GpuQSlot::zeroed(); slots_needed as usize];
    let mut decoded = tree.clone();
    let empty = (Aabb::EMPTY.min.to_array(), Aabb::EMPTY.max.to_array());
    let mut leaf_boxes = vec![empty; tree.triangles.len()];
    // Breadth first: (inner node index, its slot).
    let mut queue = std::collections::VecDeque::from([(0u32, 0u32)]);
    let mut next = 1u32;
    while let Some((i, slot)) = queue.pop_front() {
        let n = &tree.nodes[i as usize];
        let boxes = [n.left_box(), n.right_box()];
        let live: Vec<Aabb> = boxes.iter().copied().filter(|b| !is_empty(b)).collect();
        let frame = live.iter().fold(Aabb::EMPTY, |a, &b| a.union(b));
        if live.is_empty() {
            return Err(format!("node {i} has no child with a box"));
        }
        let (exp, q) = crate::cwbvh::quantize(frame, &live)
            .ok_or_else(|| format!("node {i}: its children's boxes cannot be quantized"))?;
        let o = frame.min.to_array();
        // Per child: bytes lo x y z, hi x y z; an absent child lo 255, hi 0 on every axis.
        let mut bytes = [[255u8, 255, 255, 0, 0, 0]; 2];
        let mut k = 0;
        for (c, b) in boxes.iter().enumerate() {
            if !is_empty(b) {
                for a in 0..3 {
                    bytes[c][a] = q[k][a][0];
                    bytes[c][3 + a] = q[k][a][1];
                }
                k += 1;
            }
        }
        let base = next;
        next += 2;
        let mut flags = 0;
        for (c, child) in [n.left(), n.right()].into_iter().enumerate() {
            let s = base + c as u32;
            match child {
                Child::Inner(j) => queue.push_back((j, s)),
                Child::Leaf { first, count } => {
                    flags |= if c == 0 { LEFT_LEAF } else { RIGHT_LEAF };
                    let (lo, hi) = (boxes[c].min.to_array(), boxes[c].max.to_array());
                    let f = |v: f32| v.to_bits();
                    slots[s as usize].w = [
                        first,
                        count,
                        f(lo[0]),
                        f(lo[1]),
                        f(lo[2]),
                        f(hi[0]),
                        f(hi[1]),
                        f(hi[2]),
                    ];
                    if count > 0 {
                        leaf_boxes[first as usize] = (lo, hi);
                    }
                }
            }
        }
        let q = [bytes[0], bytes[1]].concat();
        let word =
            |k: usize| u32::from_le_bytes([q[4 * k], q[4 * k + 1], q[4 * k + 2], q[4 * k + 3]]);
        slots[slot as usize].w = [
            o[0].to_bits(),
            o[1].to_bits(),
            o[2].to_bits(),
            base | flags,
            u32::from(exp[0]) | u32::from(exp[1]) << 8 | u32::from(exp[2]) << 16,
            word(0),
            word(1),
            word(2),
        ];
        let (l, r) = (decode_box(o, exp, &bytes[0]), decode_box(o, exp, &bytes[1]));
        let d = &mut decoded.nodes[i as usize];
        *d = GpuNode {
            left_min: l.min.to_array(),
            left_max: l.max.to_array(),
            right_min: r.min.to_array(),
            right_max: r.max.to_array(),
            ..*d
        };
    }
    debug_assert_eq!(next as usize, slots.len());
    Ok(QuantizedBvh {
        slots,
        decoded,
        leaf_boxes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::Triangle;

    fn tree(tris: &[Triangle]) -> FlatBvh {
        let boxes: Vec<Aabb> = tris.iter().map(|t| t.bounds()).collect();
        let bvh = crate::bvh::build(&boxes, &crate::bvh::BuildConfig::default()).unwrap();
        bvh.flatten(tris)
    }

    fn exact_of(n: &GpuNode, c: usize) -> Aabb {
        if c == 0 {
            n.left_box()
        } else {
            n.right_box()
        }
    }

    fn soup(n: usize, seed: u64) -> Vec<Triangle> {
        let mut s = seed;
        let mut r = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32) / (1u64 << 24) as f32
        };
        (0..n)
            .map(|_| {
                let c = Vec3::new(r() * 100.0 - 50.0, r() * 3.0 + 1000.0, r() * 1e-3);
                let d = |r: &mut dyn FnMut() -> f32| Vec3::new(r(), r(), r()) * 0.5;
                Triangle::new(c, c + d(&mut r), c + d(&mut r))
            })
            .collect()
    }

    /// Every decoded child box contains the exact one, the decoded tree keeps links and counts,
    /// and the slots encode the same topology and leaf ranges.
    #[test]
    fn boxes_are_conservative_and_the_layout_is_the_tree() {
        for (n, seed) in [(1, 1), (2, 2), (7, 3), (500, 4)] {
            let tris = soup(n, seed);
            let flat = tree(&tris);
            let qb = quantize(&flat).unwrap();
            assert_eq!(qb.slots.len(), 1 + 2 * flat.nodes.len());
            let mut stack = vec![(0u32, 0u32)];
            let mut seen = 0;
            while let Some((i, s)) = stack.pop() {
                seen += 1;
                let (n, d) = (&flat.nodes[i as usize], &qb.decoded.nodes[i as usize]);
                assert_eq!((n.left(), n.right()), (d.left(), d.right()));
                for (exact, dec) in [(n.left_box(), d.left_box()), (n.right_box(), d.right_box())] {
                    if is_empty(&exact) {
                        assert!(is_empty(&dec) || dec.min == dec.max, "absent child {dec:?}");
                        continue;
                    }
                    for a in 0..3 {
                        assert!(dec.min[a] <= exact.min[a] && dec.max[a] >= exact.max[a]);
                    }
                }
                let w = qb.slots[s as usize].w;
                let base = w[3] & (MAX_SLOTS as u32 - 1);
                for (c, child) in [n.left(), n.right()].into_iter().enumerate() {
                    let leaf = w[3] & if c == 0 { LEFT_LEAF } else { RIGHT_LEAF } != 0;
                    let cs = base + c as u32;
                    match child {
                        Child::Inner(j) => {
                            assert!(!leaf);
                            stack.push((j, cs));
                        }
                        Child::Leaf { first, count } => {
                            assert!(leaf);
                            let w = &qb.slots[cs as usize].w;
                            assert_eq!(&w[..2], &[first, count]);
                            let b = exact_of(n, c);
                            let bits = |v: Vec3| v.to_array().map(f32::to_bits);
                            assert_eq!(&w[2..5], &bits(b.min));
                            assert_eq!(&w[5..8], &bits(b.max));
                            if count > 0 {
                                let lb = qb.leaf_boxes[first as usize];
                                assert_eq!((lb.0, lb.1), (b.min.to_array(), b.max.to_array()));
                            }
                        }
                    }
                }
            }
            assert_eq!(seen, flat.nodes.len());
        }
    }

    #[test]
    fn non_finite_boxes_are_an_error() {
        let mut flat = tree(&soup(3, 9));
        flat.nodes[0].left_max[1] = f32::INFINITY;
        let e = quantize(&flat).unwrap_err();
        assert!(e.contains("node 0"), "{e}");
        assert!(quantize(&FlatBvh::default()).is_err());
    }
}
