//! Every struct the host uploads to or reads back from the GPU. Each is `#[repr(C)]`, `Pod`, sized by
//! a compile-time check, and documented field by field; the GLSL side (`glsl/layout.glsl`) reads the
//! same bytes as `vec4`/`uvec4` words and decodes them explicitly, and a GPU test checks the round trip.

use bytemuck::{Pod, Zeroable};
use glam::Vec3;

use crate::constants::LEAF_BIT;
use crate::geom::Aabb;

/// An inner BVH node holding both children's boxes (Aila & Laine 2009), 64 bytes = 4 × vec4.
///
/// A child link with [`LEAF_BIT`] set is a leaf whose triangles are `triangles[first..first+count]`
/// (`first = link & !LEAF_BIT`, `count` in the matching count field). A link without it is the index
/// of an inner node (its count field is 0). An absent child (a one-leaf tree's right side) is a leaf of
/// count 0 with the empty box (min = +inf, max = -inf), which every slab test misses.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct GpuNode {
    /// Left child's box, lower corner (world units).
    pub left_min: [f32; 3],
    /// Left child link (see type docs).
    pub left_link: u32,
    /// Left child's box, upper corner.
    pub left_max: [f32; 3],
    /// Right child link.
    pub right_link: u32,
    /// Right child's box, lower corner.
    pub right_min: [f32; 3],
    /// Triangles in the left leaf; 0 when the left child is an inner node.
    pub left_count: u32,
    /// Right child's box, upper corner.
    pub right_max: [f32; 3],
    /// Triangles in the right leaf; 0 when the right child is an inner node.
    pub right_count: u32,
}
const _: () = assert!(std::mem::size_of::<GpuNode>() == 64);

/// One child slot of a wide node (`glsl/trace_wide.comp`), 32 bytes = 2 × vec4: the child's box
/// and its link and count, encoded as a [`GpuNode`] child's ([`Child::encode`]). A node of width W
/// is W consecutive slots; an unused slot is the empty box (min = +inf, max = −inf) with a leaf
/// link of count 0, which every slab test misses.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct GpuWideSlot {
    /// Child box, lower corner.
    pub min: [f32; 3],
    /// Child link.
    pub link: u32,
    /// Child box, upper corner.
    pub max: [f32; 3],
    /// Triangles of a leaf child; 0 for a node.
    pub count: u32,
}
const _: () = assert!(std::mem::size_of::<GpuWideSlot>() == 32);

impl GpuWideSlot {
    /// The unused slot.
    pub const EMPTY: GpuWideSlot = GpuWideSlot {
        min: [f32::INFINITY; 3],
        link: LEAF_BIT,
        max: [f32::NEG_INFINITY; 3],
        count: 0,
    };
}

/// A compressed 8-wide node (Ylitie, Karras & Laine, HPG 2017, §3.2; `glsl/trace_cwbvh.comp`),
/// 80 bytes = 5 × uvec4. Child slot k's box is decoded per axis a as
/// `lo = origin[a] + q_lo[a][k] · 2^(exp[a] − 127)`, `hi = origin[a] + q_hi[a][k] · 2^(exp[a] − 127)`,
/// in f32 (the product is exact, the sum rounds once); the quantized values are chosen so that the
/// decoded box always contains the child's box ([`crate::cwbvh`]).
///
/// `meta[k]`: 0 for an empty slot; `0b001_11sss` (= 32 + 24 + k) for an inner child in slot k;
/// `unary(n) << 5 | offset` for a leaf of n = 1…3 triangles `tri_base + offset …` (`unary(n)` =
/// `2^n − 1`, offset + n ≤ 24). Inner children's nodes are consecutive from `child_base`, in slot
/// order (the child in slot k is `child_base + popcount(imask & (2^k − 1))`); every leaf
/// triangle of the node is in `tri_base … tri_base + 23`. Bytes: origin 0–11, exp 12–14, imask
/// 15, child_base 16–19, tri_base 20–23, meta 24–31, q_lo x/y/z 32–55, q_hi x/y/z 56–79.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct GpuCwNode {
    /// Quantization origin p (world units): the node box's lower corner.
    pub origin: [f32; 3],
    /// Biased exponents of the per-axis scale (the f32 exponent field: scale = 2^(e − 127)).
    pub exp: [u8; 3],
    /// Bit k set when slot k holds an inner child.
    pub imask: u8,
    /// Index of the first inner child's node.
    pub child_base: u32,
    /// Index of the node's first leaf triangle.
    pub tri_base: u32,
    /// Per slot: empty, inner or leaf (see type docs).
    pub meta: [u8; 8],
    /// Quantized lower corners, [axis][slot], rounded down.
    pub q_lo: [[u8; 8]; 3],
    /// Quantized upper corners, [axis][slot], rounded up.
    pub q_hi: [[u8; 8]; 3],
}
const _: () = assert!(std::mem::size_of::<GpuCwNode>() == 80);

/// One child of a [`GpuNode`] as Rust sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Child {
    /// An inner node, by index into the node array.
    Inner(u32),
    /// A leaf: `count` triangles starting at `first` in the triangle array.
    Leaf { first: u32, count: u32 },
}

impl Child {
    /// The (link, count) words that encode this child.
    pub fn encode(self) -> (u32, u32) {
        match self {
            Child::Inner(i) => {
                debug_assert!(i & LEAF_BIT == 0);
                (i, 0)
            }
            Child::Leaf { first, count } => {
                debug_assert!(first & LEAF_BIT == 0);
                (first | LEAF_BIT, count)
            }
        }
    }

    /// Decode a (link, count) pair.
    pub fn decode(link: u32, count: u32) -> Child {
        if link & LEAF_BIT != 0 {
            Child::Leaf {
                first: link & !LEAF_BIT,
                count,
            }
        } else {
            Child::Inner(link)
        }
    }
}

impl GpuNode {
    /// A node from its two children and their boxes.
    pub fn new(left_box: Aabb, left: Child, right_box: Aabb, right: Child) -> Self {
        let (left_link, left_count) = left.encode();
        let (right_link, right_count) = right.encode();
        Self {
            left_min: left_box.min.to_array(),
            left_link,
            left_max: left_box.max.to_array(),
            right_link,
            right_min: right_box.min.to_array(),
            left_count,
            right_max: right_box.max.to_array(),
            right_count,
        }
    }

    /// Left child's box.
    pub fn left_box(&self) -> Aabb {
        Aabb::new(Vec3::from(self.left_min), Vec3::from(self.left_max))
    }

    /// Right child's box.
    pub fn right_box(&self) -> Aabb {
        Aabb::new(Vec3::from(self.right_min), Vec3::from(self.right_max))
    }

    /// Left child.
    pub fn left(&self) -> Child {
        Child::decode(self.left_link, self.left_count)
    }

    /// Right child.
    pub fn right(&self) -> Child {
        Child::decode(self.right_link, self.right_count)
    }
}

/// A triangle in leaf order, 48 bytes = 3 × vec4: the vertices, and in the first word's `w` the index
/// of the triangle in the scene (the primitive id reported by hits).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct GpuTriangle {
    /// Vertex 0 (world units).
    pub v0: [f32; 3],
    /// Index of this triangle in the scene's triangle list.
    pub prim_id: u32,
    /// Vertex 1.
    pub v1: [f32; 3],
    /// Unused; keeps vec4 alignment (0).
    pub pad1: u32,
    /// Vertex 2.
    pub v2: [f32; 3],
    /// Unused; keeps vec4 alignment (0).
    pub pad2: u32,
}
const _: () = assert!(std::mem::size_of::<GpuTriangle>() == 48);

impl GpuTriangle {
    /// The GPU form of `t`, reported as primitive `prim_id`.
    pub fn new(t: &crate::geom::Triangle, prim_id: u32) -> Self {
        Self {
            v0: t.v[0].to_array(),
            prim_id,
            v1: t.v[1].to_array(),
            pad1: 0,
            v2: t.v[2].to_array(),
            pad2: 0,
        }
    }
}

/// A ray, 32 bytes = 2 × vec4: `origin + t·dir` for `t` in `(tmin, tmax]`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct GpuRay {
    /// Origin (world units).
    pub origin: [f32; 3],
    /// Smallest accepted t (units of |dir|).
    pub tmin: f32,
    /// Direction (not necessarily normalised).
    pub dir: [f32; 3],
    /// Largest accepted t.
    pub tmax: f32,
}
const _: () = assert!(std::mem::size_of::<GpuRay>() == 32);

/// A closest-hit result, 16 bytes = 1 × vec4/uvec4.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct GpuHit {
    /// Hit distance (units of |dir|); +inf for a miss.
    pub t: f32,
    /// Primitive id of the hit triangle, or [`NO_HIT`](crate::constants::NO_HIT).
    pub prim_id: u32,
    /// Barycentric u (weight of v1).
    pub u: f32,
    /// Barycentric v (weight of v2).
    pub v: f32,
}
const _: () = assert!(std::mem::size_of::<GpuHit>() == 16);

/// The flattened tree as uploaded: node 0 is the root. A scene whose tree is a single leaf is stored
/// as one node with that leaf on the left and an empty right child.
#[derive(Clone, Debug, Default)]
pub struct FlatBvh {
    /// Inner nodes, root first.
    pub nodes: Vec<GpuNode>,
    /// Triangles in leaf order.
    pub triangles: Vec<GpuTriangle>,
}
