//! Compressed 8-wide BVHs (Ylitie, Karras & Laine, "Efficient Incoherent Ray Traversal on GPUs
//! Through Compressed Wide BVHs", HPG 2017, §3.2; issue 18): a [`WideBvh`] of up to 8 children per
//! node laid out as 80-byte [`GpuCwNode`]s with 8-bit quantized child boxes, octant-ordered child
//! slots and children stored contiguously, traced by `glsl/trace_cwbvh.comp` and by the CPU
//! reference [`crate::trace::cwbvh`].
//!
//! **Leaves.** The format's meta byte holds a leaf's triangle count in unary in 3 bits, so a leaf
//! holds at most [`CW_MAX_LEAF`] = 3 triangles, and a node's leaf triangles fit the 24 low bits of
//! the traversal's hit mask. [`compressed_config`] collapses with `max_leaf = min(max_leaf, 3)`;
//! a binary leaf bigger than that (the collapse keeps binary leaves whole) becomes an extra node:
//! its triangles sorted by centroid along the longest axis of their centroids' box and cut into
//! `min(8, ⌈n/3⌉)` runs of near-equal size, each a leaf of ≤ 3 or, past 24 triangles, a node again
//! ([`CwStats::split_leaves`] counts them). The command line collapses the tree with its leaves
//! refined to one triangle each first ([`crate::bvh::refine_leaves`]), so there the programme
//! chooses every leaf and none is split.
//!
//! **Slots.** Per node, child i's cost in slot s is `dot(c_i − c, d_s)`, c_i the child box centre,
//! c the node box centre, `d_s = (±1, ±1, ±1)` the diagonal of octant s (bit 2: x negative, bit 1:
//! y, bit 0: z); pairs are taken cheapest first (ties: child, then slot), a pair whose child or
//! slot is taken skipped (the paper's greedy assignment), so the child in slot s is the one a ray
//! of octant s meets first. Traversal visits slot `oct` first, then the others by decreasing
//! `slot ^ (7 ^ oct)` (`glsl/trace_cwbvh.comp`).
//!
//! **Quantization.** Per axis, p is the node box's lower corner and the scale the smallest power of
//! two 2^k with 255·2^k ≥ the node's extent (k ≥ −126, so the scale is a normal f32). A child's lower
//! corner is the largest q with `p + q·2^k ≤ lo` and its upper corner the smallest q with
//! `p + q·2^k ≥ hi`, both evaluated exactly as the decoders do, in f32 ([`decode`]): the product is
//! exact and the sum one rounding, which is monotonic, so the decoded box contains the child's box
//! (checked per child by [`CwBvh::validate`]), and the slab test's padding (Ize 2013) keeps the
//! traversal conservative on the decoded box.
//!
//! **Layout.** Nodes in breadth-first order from the root (node 0): a node's inner children get
//! consecutive indices, in slot order; its leaf triangles are consecutive, in slot order.

use std::collections::VecDeque;

use serde::Serialize;

use crate::bvh::{BuildConfig, Heuristic, Metric, WideBvh, WideKind};
use crate::constants::CW_STACK_DEPTH;
use crate::geom::{Aabb, Triangle};
use crate::layout::{GpuCwNode, GpuTriangle};
use glam::Vec3;

/// Most triangles in one leaf of the compressed format (3 unary bits in the meta byte).
pub const CW_MAX_LEAF: u32 = 3;

/// Children per compressed node.
pub const CW_WIDTH: usize = 8;

/// Bytes of one compressed node.
pub const CW_NODE_BYTES: usize = std::mem::size_of::<GpuCwNode>();

/// The collapse configuration for a compressed tree: `cfg` with leaves of at most
/// [`CW_MAX_LEAF`] triangles.
pub fn compressed_config(cfg: &BuildConfig) -> BuildConfig {
    BuildConfig {
        max_leaf: cfg.max_leaf.min(CW_MAX_LEAF),
        ..*cfg
    }
}

/// One bound of a decoded box: `p + q·scale`, scale = 2^(e − 127), in f32 as every decoder runs it.
#[inline]
pub fn decode(p: f32, e: u8, q: u8) -> f32 {
    p + f32::from(q) * f32::from_bits(u32::from(e) << 23)
}

/// The meta byte of an inner child in slot `k`.
pub fn meta_inner(k: usize) -> u8 {
    (1 << 5) | (24 + k as u8)
}

/// The meta byte of a leaf of `n` (1…3) triangles at `offset` (+ n ≤ 24) from the node's base.
pub fn meta_leaf(offset: u32, n: u32) -> u8 {
    ((((1u32 << n) - 1) << 5) | offset) as u8
}

/// What a meta byte says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Meta {
    /// Unused slot.
    Empty,
    /// An inner child that claims slot `k` (must be its own slot).
    Inner(u32),
    /// `count` triangles from `offset`.
    Leaf {
        /// First triangle relative to the node's `tri_base`.
        offset: u32,
        /// Triangles (1…3).
        count: u32,
    },
    /// Not a valid encoding.
    Invalid(u8),
}

impl Meta {
    /// Decode one meta byte.
    pub fn of(m: u8) -> Meta {
        if m == 0 {
            return Meta::Empty;
        }
        let (hi, lo) = (u32::from(m >> 5), u32::from(m & 31));
        if lo >= 24 {
            if hi == 1 {
                Meta::Inner(lo - 24)
            } else {
                Meta::Invalid(m)
            }
        } else {
            match hi {
                0b001 => Meta::Leaf {
                    offset: lo,
                    count: 1,
                },
                0b011 => Meta::Leaf {
                    offset: lo,
                    count: 2,
                },
                0b111 => Meta::Leaf {
                    offset: lo,
                    count: 3,
                },
                _ => Meta::Invalid(m),
            }
        }
    }
}

impl GpuCwNode {
    /// The decoded box of slot `k` (lower and upper corners).
    pub fn child_box(&self, k: usize) -> ([f32; 3], [f32; 3]) {
        let mut lo = [0.0; 3];
        let mut hi = [0.0; 3];
        for a in 0..3 {
            lo[a] = decode(self.origin[a], self.exp[a], self.q_lo[a][k]);
            hi[a] = decode(self.origin[a], self.exp[a], self.q_hi[a][k]);
        }
        (lo, hi)
    }
}

/// A compressed 8-wide tree: nodes (root first, breadth-first) and triangles in leaf order.
#[derive(Clone, Debug)]
pub struct CwBvh {
    /// Nodes, root first.
    pub nodes: Vec<GpuCwNode>,
    /// Triangles in the order the nodes' `tri_base` and leaf offsets index.
    pub triangles: Vec<GpuTriangle>,
    /// Depth of the deepest leaf (root = 0).
    pub max_depth: u32,
    /// Leaves of more than [`CW_MAX_LEAF`] triangles turned into extra nodes.
    pub split_leaves: usize,
    /// Triangles of the scene (the primitive ids are 0…scene_triangles − 1).
    pub scene_triangles: usize,
    /// The scene box S the metrics price against (the wide tree's).
    pub scene: Aabb,
}

/// Shape and memory of a compressed tree.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CwStats {
    /// Nodes (80 bytes each).
    pub nodes: usize,
    /// Leaves (≤ 3 triangles each).
    pub leaves: usize,
    /// Mean children per node.
    pub mean_children: f64,
    /// Depth of the deepest leaf (root = 0).
    pub max_depth: u32,
    /// Leaves of the wide tree bigger than 3 triangles split into an extra node.
    pub split_leaves: usize,
    /// Node bytes per triangle (80 bytes per node).
    pub node_bytes_per_triangle: f64,
    /// Node and triangle bytes per triangle (48 bytes per triangle, as the binary layout's).
    pub total_bytes_per_triangle: f64,
    /// Mean over children of decoded box area / exact box area (1 = no quantization loss; children
    /// with a flat exact box left out).
    pub quantized_area_ratio: f64,
    /// Cost under SAH of the layout as traced ([`CwBvh::cost`]: decoded boxes, the split leaves'
    /// extra nodes included).
    pub sah_cost: f64,
    /// Cost under SIROH of the layout as traced.
    pub siroh_cost: f64,
    /// Cost under the exact metric of the layout as traced (NaN, `null` in JSON, when not
    /// priced: `--no-exact`).
    #[serde(with = "crate::measures::nan_as_null")]
    pub exact_cost: f64,
}

/// The source tree of the conversion: children per node, leaves as runs of `prims`.
struct Src {
    nodes: Vec<Vec<(Aabb, SrcKind)>>,
    bounds: Vec<Aabb>,
    prims: Vec<u32>,
    split: usize,
}

#[derive(Clone, Copy)]
enum SrcKind {
    Node(usize),
    Leaf(u32, u32),
}

impl Src {
    /// A leaf child of `ids` (indices into `prims`): one leaf when it fits, else a node over runs.
    fn leaf(&mut self, tris: &[Triangle], first: u32, count: u32, bounds: Aabb) -> SrcKind {
        if count <= CW_MAX_LEAF {
            return SrcKind::Leaf(first, count);
        }
        self.split += 1;
        self.split_node(tris, first, count, bounds)
    }

    fn split_node(&mut self, tris: &[Triangle], first: u32, count: u32, bounds: Aabb) -> SrcKind {
        let range = first as usize..(first + count) as usize;
        let centroid = |p: u32| tris[p as usize].bounds().center();
        let cb = self.prims[range.clone()]
            .iter()
            .fold(Aabb::EMPTY, |b, &p| b.grow(centroid(p)));
        let ext = cb.max - cb.min;
        let axis = if ext.x >= ext.y && ext.x >= ext.z {
            0
        } else if ext.y >= ext.z {
            1
        } else {
            2
        };
        self.prims[range].sort_by(|&a, &b| {
            centroid(a)[axis]
                .total_cmp(&centroid(b)[axis])
                .then(a.cmp(&b))
        });
        let runs = count.div_ceil(CW_MAX_LEAF).min(CW_WIDTH as u32);
        let index = self.nodes.len();
        self.nodes.push(Vec::new());
        self.bounds.push(bounds);
        let mut start = first;
        let mut children = Vec::with_capacity(runs as usize);
        for r in 0..runs {
            // Near-equal runs: the first `count % runs` one longer.
            let len = count / runs + u32::from(r < count % runs);
            let b = self.prims[start as usize..(start + len) as usize]
                .iter()
                .fold(Aabb::EMPTY, |b, &p| b.union(tris[p as usize].bounds()));
            let kind = if len <= CW_MAX_LEAF {
                SrcKind::Leaf(start, len)
            } else {
                self.split_node(tris, start, len, b)
            };
            children.push((b, kind));
            start += len;
        }
        self.nodes[index] = children;
        SrcKind::Node(index)
    }
}

/// Slot of each child (greedy octant assignment, module docs).
fn assign_slots(node: Aabb, children: &[(Aabb, SrcKind)]) -> [Option<usize>; CW_WIDTH] {
    let c = node.center().as_dvec3();
    let mut pairs = Vec::with_capacity(children.len() * CW_WIDTH);
    for (i, (b, _)) in children.iter().enumerate() {
        let d = b.center().as_dvec3() - c;
        for s in 0..CW_WIDTH {
            let sign = |bit: usize| if s & bit != 0 { -1.0 } else { 1.0 };
            let cost = d.x * sign(4) + d.y * sign(2) + d.z * sign(1);
            pairs.push((cost, i, s));
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut slot_of = [None; CW_WIDTH];
    let mut child_in = [None; CW_WIDTH];
    for (_, i, s) in pairs {
        if slot_of[i].is_none() && child_in[s].is_none() {
            slot_of[i] = Some(s);
            child_in[s] = Some(i);
        }
    }
    child_in
}

/// Per-axis exponent and quantized corners of `children` in the frame of `node`, or None when an
/// axis cannot be quantized (non-finite bounds).
#[allow(clippy::type_complexity)]
pub(crate) fn quantize(node: Aabb, boxes: &[Aabb]) -> Option<([u8; 3], Vec<[[u8; 2]; 3]>)> {
    let p = node.min;
    let mut exp = [0u8; 3];
    let mut q = vec![[[0u8; 2]; 3]; boxes.len()];
    for a in 0..3 {
        let extent = f64::from(node.max[a]) - f64::from(p[a]);
        if !extent.is_finite() || extent < 0.0 {
            return None;
        }
        let mut k = if extent > 0.0 {
            (extent / 255.0).log2().ceil() as i32
        } else {
            -126
        };
        k = k.clamp(-126, 127);
        'scale: loop {
            let e = (k + 127) as u8;
            for (j, b) in boxes.iter().enumerate() {
                let (lo, hi) = (b.min[a], b.max[a]);
                let scale = f64::from(f32::from_bits(u32::from(e) << 23));
                // A first guess in f64, then corrected to the f32 decode's own rounding.
                let mut ql = ((f64::from(lo) - f64::from(p[a])) / scale)
                    .floor()
                    .clamp(0.0, 255.0) as u8;
                while ql > 0 && decode(p[a], e, ql) > lo {
                    ql -= 1;
                }
                while ql < 255 && decode(p[a], e, ql + 1) <= lo {
                    ql += 1;
                }
                let mut qh = ((f64::from(hi) - f64::from(p[a])) / scale)
                    .ceil()
                    .clamp(0.0, 255.0) as u8;
                while qh < 255 && decode(p[a], e, qh) < hi {
                    qh += 1;
                }
                while qh > 0 && decode(p[a], e, qh - 1) >= hi {
                    qh -= 1;
                }
                if decode(p[a], e, ql) > lo || decode(p[a], e, qh) < hi {
                    if k >= 127 {
                        return None;
                    }
                    k += 1;
                    continue 'scale;
                }
                q[j][a] = [ql, qh];
            }
            exp[a] = e;
            break;
        }
    }
    Some((exp, q))
}

impl CwBvh {
    /// The compressed layout of `tree` (at most 8 children per node) over the scene's `triangles`
    /// (indexed by primitive id). Errors: a node of more than 8 children, a tree deeper than the
    /// kernel's stack, a box that cannot be quantized (non-finite).
    pub fn new(tree: &WideBvh, triangles: &[Triangle]) -> Result<CwBvh, String> {
        if tree.nodes.is_empty() {
            return Err("cannot compress an empty tree".into());
        }
        // The source tree: the wide tree's nodes, then the nodes of split leaves.
        let mut src = Src {
            nodes: Vec::with_capacity(tree.nodes.len()),
            bounds: tree.nodes.iter().map(|n| n.bounds).collect(),
            prims: tree.prim_order.clone(),
            split: 0,
        };
        for n in &tree.nodes {
            if n.children.len() > CW_WIDTH {
                return Err(format!(
                    "a node has {} children; the compressed format holds {CW_WIDTH}",
                    n.children.len()
                ));
            }
            src.nodes.push(Vec::new());
        }
        for (i, n) in tree.nodes.iter().enumerate() {
            let mut kids = Vec::with_capacity(n.children.len());
            for c in &n.children {
                let kind = match c.kind {
                    WideKind::Node(j) => SrcKind::Node(j as usize),
                    WideKind::Leaf { first, count } => src.leaf(triangles, first, count, c.bounds),
                };
                kids.push((c.bounds, kind));
            }
            src.nodes[i] = kids;
        }
        // Breadth-first emission.
        let mut out = CwBvh {
            nodes: vec![GpuCwNode::zeroed(); 1],
            triangles: Vec::with_capacity(src.prims.len()),
            max_depth: 0,
            split_leaves: src.split,
            scene_triangles: triangles.len(),
            scene: tree.scene,
        };
        let mut queue = VecDeque::from([(0usize, 0usize, 0u32)]);
        while let Some((s, o, depth)) = queue.pop_front() {
            if depth >= CW_STACK_DEPTH {
                return Err(format!(
                    "the compressed tree is deeper than the kernel's {CW_STACK_DEPTH}-entry stack"
                ));
            }
            let kids = &src.nodes[s];
            let nb = src.bounds[s];
            let slots = assign_slots(nb, kids);
            let boxes: Vec<Aabb> = kids.iter().map(|k| k.0).collect();
            let (exp, q) = quantize(nb, &boxes).ok_or_else(|| {
                format!(
                    "a node box {}..{} cannot be quantized (not finite)",
                    crate::text::point(nb.min.to_array()),
                    crate::text::point(nb.max.to_array())
                )
            })?;
            let mut node = GpuCwNode::zeroed();
            node.origin = nb.min.to_array();
            node.exp = exp;
            node.child_base = out.nodes.len() as u32;
            node.tri_base = out.triangles.len() as u32;
            for (k, slot) in slots.iter().enumerate() {
                let Some(i) = *slot else { continue };
                for (a, [lo, hi]) in q[i].iter().enumerate() {
                    node.q_lo[a][k] = *lo;
                    node.q_hi[a][k] = *hi;
                }
                match kids[i].1 {
                    SrcKind::Node(j) => {
                        node.imask |= 1 << k;
                        node.meta[k] = meta_inner(k);
                        queue.push_back((j, out.nodes.len(), depth + 1));
                        out.nodes.push(GpuCwNode::zeroed());
                    }
                    SrcKind::Leaf(first, count) => {
                        let offset = out.triangles.len() as u32 - node.tri_base;
                        node.meta[k] = meta_leaf(offset, count);
                        for &p in &src.prims[first as usize..(first + count) as usize] {
                            out.triangles
                                .push(GpuTriangle::new(&triangles[p as usize], p));
                        }
                        out.max_depth = out.max_depth.max(depth + 1);
                    }
                }
            }
            out.nodes[o] = node;
        }
        Ok(out)
    }

    /// Checks the layout: every meta byte valid (inner children in their own slot, `imask`
    /// agreeing), every node reached exactly once from the root through `child_base` + rank, leaf
    /// runs of 1…3 within the node's 24 triangles, disjoint, every primitive 0…n − 1 in exactly one
    /// leaf, depth within the stack, and every decoded child box containing its subtree's
    /// triangles' box (quantization conservative).
    pub fn validate(&self) -> Result<(), String> {
        let n = self.nodes.len();
        if n == 0 {
            return Err("no nodes".into());
        }
        if self.triangles.len() != self.scene_triangles {
            return Err(format!(
                "{} triangles in the layout, {} in the scene",
                self.triangles.len(),
                self.scene_triangles
            ));
        }
        let mut seen = vec![false; self.scene_triangles];
        for t in &self.triangles {
            let s = seen
                .get_mut(t.prim_id as usize)
                .ok_or(format!("primitive {} out of range", t.prim_id))?;
            if *s {
                return Err(format!("primitive {} appears twice", t.prim_id));
            }
            *s = true;
        }
        // Parents before children (breadth-first), so boxes are computed in reverse.
        let mut parent = vec![usize::MAX; n];
        let mut depth = vec![0u32; n];
        let mut covered = vec![false; self.triangles.len()];
        parent[0] = 0;
        for i in 0..n {
            if parent[i] == usize::MAX {
                return Err(format!("node {i} is not reached before its index"));
            }
            let node = &self.nodes[i];
            let mut rank = 0u32;
            for k in 0..CW_WIDTH {
                match Meta::of(node.meta[k]) {
                    Meta::Empty => {
                        if node.imask & (1 << k) != 0 {
                            return Err(format!("node {i} slot {k}: imask set on an empty slot"));
                        }
                    }
                    Meta::Invalid(m) => {
                        return Err(format!("node {i} slot {k}: meta {m:#010b} is not valid"))
                    }
                    Meta::Inner(s) => {
                        if s as usize != k || node.imask & (1 << k) == 0 {
                            return Err(format!(
                                "node {i} slot {k}: inner child claims slot {s} or imask unset"
                            ));
                        }
                        let j = node.child_base as usize + rank as usize;
                        rank += 1;
                        if j <= i || j >= n {
                            return Err(format!("node {i} slot {k}: child {j} out of order"));
                        }
                        if parent[j] != usize::MAX {
                            return Err(format!("node {j} reached twice"));
                        }
                        parent[j] = i;
                        depth[j] = depth[i] + 1;
                        if depth[j] >= CW_STACK_DEPTH {
                            return Err(format!("node {j} is deeper than the stack"));
                        }
                    }
                    Meta::Leaf { offset, count } => {
                        if node.imask & (1 << k) != 0 {
                            return Err(format!("node {i} slot {k}: imask set on a leaf"));
                        }
                        if offset + count > 24 {
                            return Err(format!("node {i} slot {k}: leaf past 24 triangles"));
                        }
                        let a = node.tri_base as usize + offset as usize;
                        for t in a..a + count as usize {
                            let c = covered
                                .get_mut(t)
                                .ok_or(format!("node {i} slot {k}: triangle {t} out of range"))?;
                            if *c {
                                return Err(format!("triangle {t} in two leaves"));
                            }
                            *c = true;
                        }
                    }
                }
            }
            if rank != node.imask.count_ones() {
                return Err(format!("node {i}: imask disagrees with the meta bytes"));
            }
        }
        if let Some(t) = covered.iter().position(|&c| !c) {
            return Err(format!("triangle {t} is in no leaf"));
        }
        // Each decoded box against its child's exact box.
        self.each_child_box(|i, k, exact, (lo, hi)| {
            let inside = (0..3).all(|a| lo[a] <= exact.min[a] && hi[a] >= exact.max[a]);
            if inside {
                Ok(())
            } else {
                Err(format!(
                    "node {i} slot {k}: decoded box {lo:?}–{hi:?} does not contain {exact:?}"
                ))
            }
        })?;
        Ok(())
    }

    /// Shape and memory.
    /// Cost under `h` of the layout as the kernel traces it: `ct` for the root and for every
    /// inner child (the split leaves' extra nodes among them) and `ci` per triangle of every leaf,
    /// each weighted by the visit probability of its **decoded** box (the quantized box the
    /// kernel tests, the root's the union of its children's), against the wide tree's scene box.
    pub fn cost(&self, h: Heuristic, ct: f64, ci: f64) -> f64 {
        let m = Metric::new(h, &self.scene);
        let decoded = |n: &GpuCwNode, k: usize| {
            let (lo, hi) = n.child_box(k);
            Aabb::new(Vec3::from(lo), Vec3::from(hi))
        };
        let root = (0..CW_WIDTH)
            .filter(|&k| {
                matches!(
                    Meta::of(self.nodes[0].meta[k]),
                    Meta::Inner(_) | Meta::Leaf { .. }
                )
            })
            .fold(Aabb::EMPTY, |b, k| b.union(decoded(&self.nodes[0], k)));
        let per_node = |n: &GpuCwNode| {
            let mut c = 0.0;
            for k in 0..CW_WIDTH {
                match Meta::of(n.meta[k]) {
                    Meta::Inner(_) => c += ct * m.visit_probability(&decoded(n, k)),
                    Meta::Leaf { count, .. } => {
                        c += ci * f64::from(count) * m.visit_probability(&decoded(n, k))
                    }
                    _ => {}
                }
            }
            c
        };
        let children: f64 = if h == Heuristic::Exact {
            crate::stats::det_par_sum(&self.nodes, per_node)
        } else {
            self.nodes.iter().map(per_node).sum()
        };
        ct * m.visit_probability(&root) + children
    }

    /// Node bytes per triangle (80 bytes per node).
    pub fn node_bytes_per_triangle(&self) -> f64 {
        (self.nodes.len() * CW_NODE_BYTES) as f64 / self.triangles.len().max(1) as f64
    }

    /// Shape, memory and cost (`ct`, `ci`: the tree's; see [`CwBvh::cost`]).
    /// Its statistics; the exact metric's cost only when `exact` (else NaN).
    pub fn stats(&self, ct: f64, ci: f64, exact: bool) -> CwStats {
        let tris = self.triangles.len().max(1) as f64;
        let (mut children, mut leaves) = (0usize, 0usize);
        for n in &self.nodes {
            for m in n.meta {
                match Meta::of(m) {
                    Meta::Inner(_) => children += 1,
                    Meta::Leaf { .. } => {
                        children += 1;
                        leaves += 1;
                    }
                    _ => {}
                }
            }
        }
        CwStats {
            nodes: self.nodes.len(),
            leaves,
            mean_children: children as f64 / self.nodes.len().max(1) as f64,
            max_depth: self.max_depth,
            split_leaves: self.split_leaves,
            node_bytes_per_triangle: self.node_bytes_per_triangle(),
            total_bytes_per_triangle: (self.nodes.len() * CW_NODE_BYTES
                + self.triangles.len() * std::mem::size_of::<GpuTriangle>())
                as f64
                / tris,
            quantized_area_ratio: self.quantized_area_ratio(),
            sah_cost: self.cost(Heuristic::Sah, ct, ci),
            siroh_cost: self.cost(Heuristic::Siroh, ct, ci),
            exact_cost: if exact {
                self.cost(Heuristic::Exact, ct, ci)
            } else {
                f64::NAN
            },
        }
    }

    /// Mean decoded / exact child box area (exact boxes recomputed from the triangles).
    fn quantized_area_ratio(&self) -> f64 {
        let area = |b: &Aabb| {
            let d = (b.max - b.min).as_dvec3();
            2.0 * (d.x * d.y + d.y * d.z + d.z * d.x)
        };
        let (mut sum, mut count) = (0.0, 0usize);
        let walked: Result<(), String> = self.each_child_box(|_, _, exact, (lo, hi)| {
            let ea = area(&exact);
            if ea > 0.0 && ea.is_finite() {
                sum += area(&Aabb::new(Vec3::from(lo), Vec3::from(hi))) / ea;
                count += 1;
            }
            Ok(())
        });
        if walked.is_err() || count == 0 {
            1.0
        } else {
            sum / count as f64
        }
    }

    /// Calls `f(node, slot, exact box, decoded box)` for every child of every node, children's
    /// subtrees first (nodes are stored parents before children, so in reverse), the exact box of
    /// an inner child being the union of its subtree's triangle boxes; stops at `f`'s first error.
    fn each_child_box(
        &self,
        mut f: impl FnMut(usize, usize, Aabb, ([f32; 3], [f32; 3])) -> Result<(), String>,
    ) -> Result<(), String> {
        let tri_box = |t: &GpuTriangle| {
            Aabb::from_points(&[Vec3::from(t.v0), Vec3::from(t.v1), Vec3::from(t.v2)])
        };
        let mut subtree = vec![Aabb::EMPTY; self.nodes.len()];
        for i in (0..self.nodes.len()).rev() {
            let node = &self.nodes[i];
            let mut rank = 0usize;
            let mut union = Aabb::EMPTY;
            for k in 0..CW_WIDTH {
                let exact = match Meta::of(node.meta[k]) {
                    Meta::Inner(_) => {
                        let j = node.child_base as usize + rank;
                        rank += 1;
                        subtree[j]
                    }
                    Meta::Leaf { offset, count } => {
                        let a = node.tri_base as usize + offset as usize;
                        self.triangles[a..a + count as usize]
                            .iter()
                            .fold(Aabb::EMPTY, |b, t| b.union(tri_box(t)))
                    }
                    _ => continue,
                };
                f(i, k, exact, node.child_box(k))?;
                union = union.union(exact);
            }
            subtree[i] = union;
        }
        Ok(())
    }
}

use bytemuck::Zeroable;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::testutil::{random_triangles, scaled, Rng};
    use crate::bvh::{build_triangles, collapse, Heuristic};

    fn trees(tris: &[Triangle], max_leaf: u32) -> Vec<CwBvh> {
        let mut out = Vec::new();
        for h in [Heuristic::Sah, Heuristic::Siroh] {
            let cfg = BuildConfig {
                heuristic: h,
                max_leaf,
                ..BuildConfig::default()
            };
            let bin = build_triangles(tris, &cfg).unwrap();
            for (w, c) in [(8, compressed_config(&cfg)), (8, cfg), (4, cfg)] {
                let wide = collapse(&bin, w, &c).unwrap();
                out.push(CwBvh::new(&wide, tris).unwrap());
            }
        }
        out
    }

    /// Every conversion is valid (each decoded box contains its child's box, checked per child by
    /// `validate`), 80 bytes a node, leaves of ≤ 3, and big leaves split: random, huge-offset
    /// (coordinates ~1e6 with small triangles, where f32 rounding of p + q·2^k matters), flat
    /// (zero extent on one axis), identical and one-triangle scenes, leaf bounds 1, 3 and 8.
    #[test]
    fn conversions_are_valid_and_conservative() {
        let mut rng = Rng::new(21);
        let unit = Aabb::new(Vec3::ZERO, Vec3::new(8.0, 3.0, 5.0));
        let far = Aabb::new(Vec3::splat(1.0e6), Vec3::splat(1.0e6 + 3.0));
        let flat: Vec<Triangle> = scaled(
            random_triangles(&mut rng, 400, &unit, 0.5),
            Vec3::new(1.0, 0.0, 1.0),
        );
        let scenes = [
            random_triangles(&mut rng, 3000, &unit, 0.4),
            random_triangles(&mut rng, 2000, &far, 0.01),
            flat,
            vec![Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y); 50],
            vec![Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y)],
        ];
        let mut split = 0;
        for tris in &scenes {
            for max_leaf in [1, 3, 8] {
                for t in trees(tris, max_leaf) {
                    t.validate().unwrap_or_else(|e| panic!("{e}"));
                    let s = t.stats(1.0, 1.0, true);
                    assert!(s.mean_children <= 8.0 && s.mean_children >= 1.0);
                    assert!(s.quantized_area_ratio >= 1.0 - 1e-9, "{s:?}");
                    // Priced under the exact metric too, when asked (`siroh build --width 8c`).
                    assert!(s.exact_cost.is_finite() && s.exact_cost > 0.0, "{s:?}");
                    assert_eq!(
                        s.node_bytes_per_triangle,
                        80.0 * t.nodes.len() as f64 / tris.len() as f64
                    );
                    split += s.split_leaves;
                }
            }
        }
        assert!(split > 0, "no leaf was split");
    }

    /// The layout's cost (decoded boxes, split leaves' nodes) equals the collapse's where the
    /// quantization is exact and no leaf is split (integer vertices in [0, 255]: every frame's
    /// scale is a power of two ≤ 1, so every corner decodes exactly), and is never below it with
    /// leaves of ≤ 3 elsewhere (each decoded box contains the exact one).
    #[test]
    fn layout_cost_is_the_collapses_where_quantization_is_exact() {
        let mut rng = Rng::new(5);
        let int = |r: &mut Rng, n: f32| (r.f32() * n).floor();
        let grid: Vec<Triangle> = (0..1500)
            .map(|_| {
                let c = Vec3::new(
                    int(&mut rng, 250.0),
                    int(&mut rng, 250.0),
                    int(&mut rng, 250.0),
                );
                let mut v =
                    || c + Vec3::new(int(&mut rng, 6.0), int(&mut rng, 6.0), int(&mut rng, 6.0));
                Triangle::new(v(), v(), v())
            })
            .collect();
        let unit = Aabb::new(Vec3::ZERO, Vec3::new(8.0, 3.0, 5.0));
        let float = random_triangles(&mut rng, 2000, &unit, 0.4);
        for (tris, exact) in [(&grid, true), (&float, false)] {
            for h in [Heuristic::Sah, Heuristic::Siroh] {
                let cfg = BuildConfig {
                    heuristic: h,
                    max_leaf: 3,
                    ..BuildConfig::default()
                };
                let bin = build_triangles(tris, &cfg).unwrap();
                let wide = collapse(&bin, 8, &compressed_config(&cfg)).unwrap();
                let cw = CwBvh::new(&wide, tris).unwrap();
                assert_eq!(cw.split_leaves, 0);
                let s = cw.stats(1.0, 1.0, false);
                for (m, c) in [
                    (Heuristic::Sah, s.sah_cost),
                    (Heuristic::Siroh, s.siroh_cost),
                ] {
                    let w = wide.cost(m, 1.0, 1.0);
                    assert_eq!(c, cw.cost(m, 1.0, 1.0));
                    if exact {
                        assert!((s.quantized_area_ratio - 1.0).abs() < 1e-12, "{s:?}");
                        assert!((c - w).abs() <= 1e-9 * w, "{h} tree under {m}: {c} vs {w}");
                    } else {
                        assert!(s.quantized_area_ratio > 1.0, "{s:?}");
                        assert!(c > w, "{h} tree under {m}: {c} vs {w}");
                    }
                }
            }
        }
    }

    /// The decoded box contains the exact one on hand-made cases where the f32 sum rounds: a
    /// node far from the origin whose child corners are not on the quantization grid.
    #[test]
    fn quantization_rounds_outwards() {
        let node = Aabb::new(Vec3::splat(1.0e7), Vec3::splat(1.0e7 + 1000.0));
        let kids = [
            Aabb::new(Vec3::splat(1.0e7 + 0.5), Vec3::splat(1.0e7 + 1.5)),
            Aabb::new(Vec3::splat(1.0e7 + 333.25), Vec3::splat(1.0e7 + 999.0)),
            node,
        ];
        let (exp, q) = quantize(node, &kids).unwrap();
        for (j, b) in kids.iter().enumerate() {
            for a in 0..3 {
                let lo = decode(node.min[a], exp[a], q[j][a][0]);
                let hi = decode(node.min[a], exp[a], q[j][a][1]);
                assert!(
                    lo <= b.min[a] && hi >= b.max[a],
                    "{j} {a}: {lo} {hi} vs {b:?}"
                );
                // Tight: one step in would cut the box.
                if q[j][a][0] < 255 {
                    assert!(decode(node.min[a], exp[a], q[j][a][0] + 1) > b.min[a]);
                }
                if q[j][a][1] > 0 {
                    assert!(decode(node.min[a], exp[a], q[j][a][1] - 1) < b.max[a]);
                }
            }
        }
        // Non-finite boxes are refused, not quantized.
        let bad = Aabb::new(Vec3::ZERO, Vec3::new(f32::INFINITY, 1.0, 1.0));
        assert!(quantize(bad, &[bad]).is_none());
    }

    /// Meta bytes round-trip, and bad ones are caught by `validate`.
    #[test]
    fn meta_encoding_and_broken_layouts() {
        for k in 0..8 {
            assert_eq!(Meta::of(meta_inner(k)), Meta::Inner(k as u32));
        }
        for offset in 0..22 {
            for count in 1..=3 {
                assert_eq!(
                    Meta::of(meta_leaf(offset, count)),
                    Meta::Leaf { offset, count }
                );
            }
        }
        assert_eq!(Meta::of(0b010_00001), Meta::Invalid(0b010_00001));
        let mut rng = Rng::new(5);
        let unit = Aabb::new(Vec3::ZERO, Vec3::splat(3.0));
        let tris = random_triangles(&mut rng, 500, &unit, 0.5);
        let t = trees(&tris, 3).remove(0);
        t.validate().unwrap();
        let mut shrunk = t.clone();
        let k = (0..8).find(|&k| shrunk.nodes[0].meta[k] != 0).unwrap();
        shrunk.nodes[0].q_hi[0][k] = 0;
        shrunk.nodes[0].q_lo[0][k] = 1;
        assert!(shrunk.validate().is_err());
        let mut dup = t.clone();
        dup.triangles[1] = dup.triangles[0];
        assert!(dup.validate().is_err());
        let mut mask = t.clone();
        mask.nodes[0].imask ^= 1 << k;
        assert!(mask.validate().is_err());
    }

    /// The slot assignment puts the child a ray of octant s meets first in slot s: 8 unit cubes
    /// at the corners of a box, the one at (−, −, −) in slot 0 (positive directions).
    #[test]
    fn slots_follow_octants() {
        let mut kids = Vec::new();
        for s in 0..8usize {
            let c = Vec3::new(
                if s & 4 != 0 { 3.0 } else { 0.0 },
                if s & 2 != 0 { 3.0 } else { 0.0 },
                if s & 1 != 0 { 3.0 } else { 0.0 },
            );
            kids.push((Aabb::new(c, c + Vec3::ONE), SrcKind::Leaf(s as u32, 1)));
        }
        let node = Aabb::new(Vec3::ZERO, Vec3::splat(4.0));
        let slots = assign_slots(node, &kids);
        for (s, i) in slots.iter().enumerate() {
            assert_eq!(*i, Some(s), "slot {s}");
        }
    }
}
