//! Tree files: a [`Bvh`] written by `siroh build --out` or by another builder, read back by
//! `--tree FILE` (README "Tree files"). Two encodings of the same content, told apart by their
//! first byte: siroh's binary layout (magic `SIROHBVH`) and JSON (`{`) for small trees.
//!
//! Binary, version 1, little endian; the file is exactly `32 + 32·nodes + 4·primitives` bytes:
//!
//! | bytes | field |
//! |---|---|
//! | 0..8 | magic `SIROHBVH` |
//! | 8..12 | version, u32 = 1 |
//! | 12..16 | bytes per node, u32 = 32 |
//! | 16..20 | heuristic the tree stands in for, u32: 0 SAH, 1 SIROH, 2 exact |
//! | 20..24 | node count, u32 (inner nodes and leaves) |
//! | 24..28 | primitive count, u32 |
//! | 28..32 | reserved, zero |
//! | 32 + 32·i .. | node i: f32 min x, y, z, max x, y, z, u32 `a`, u32 `b` |
//! | 32 + 32·nodes .. | primitive order: one u32 per primitive |
//!
//! A node is inner when `a`'s top bit is clear (`a` = left child, `b` = right child, both node
//! indices greater than `i`), a leaf when it is set (`a & 0x7fff_ffff` = first entry of the
//! primitive order, `b` = count ≥ 1). Node 0 is the root.
//!
//! Only the public [`Bvh`], [`BvhNode`] and [`NodeKind`] are used: the tree is what a builder
//! returns, and [`check_for_scene`] runs [`Bvh::validate`] against the scene's boxes.

use std::path::Path;

use glam::Vec3;
use serde::{Deserialize, Serialize};

use super::tree::{Bvh, BvhNode, NodeKind};
use super::{BuildConfig, Heuristic, MAX_DEPTH};
use crate::geom::Aabb;

/// First eight bytes of a binary tree file.
pub const TREE_MAGIC: &[u8; 8] = b"SIROHBVH";
/// The version this build writes and reads.
pub const TREE_VERSION: u32 = 1;
/// Header bytes.
pub const TREE_HEADER_BYTES: usize = 32;
/// Bytes per node record.
pub const TREE_NODE_BYTES: usize = 32;
/// Set in a node's `a` word for a leaf (the GPU layout's [`crate::constants::LEAF_BIT`]).
pub const TREE_LEAF_BIT: u32 = 0x8000_0000;
/// `format` of a JSON tree file.
pub const TREE_JSON_FORMAT: &str = "siroh-bvh";

/// A tree read from a file: the nodes and primitive order, and the heuristic it stands in for.
#[derive(Clone, Debug)]
pub struct TreeFile {
    /// The metric the tree stands in for (which of siroh's trees it replaces).
    pub heuristic: Heuristic,
    /// The tree: `config` is the default with `heuristic`, `build_ms` 0, `scene` the root box.
    pub bvh: Bvh,
}

/// Why a tree file was rejected; every message names the file and the value at fault.
#[derive(Debug, thiserror::Error)]
pub enum TreeFileError {
    /// Reading or writing failed.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        error: std::io::Error,
    },
    /// The file's content is not a valid tree file.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: String,
        /// What is wrong, with the value.
        message: String,
    },
    /// The tree is well formed but not a tree of this scene.
    #[error("{path}: not a tree of scene `{scene}`: {message}")]
    WrongScene {
        /// The file.
        path: String,
        /// The scene's name.
        scene: String,
        /// What does not match.
        message: String,
    },
}

/// The JSON encoding (same content as the binary one).
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonTree {
    /// Always [`TREE_JSON_FORMAT`].
    format: String,
    /// Always [`TREE_VERSION`].
    version: u32,
    /// "sah", "siroh" or "exact".
    heuristic: String,
    /// Number of primitives (= `prim_order.len()`).
    primitives: u32,
    /// Nodes, root first.
    nodes: Vec<JsonNode>,
    /// Primitive order.
    prim_order: Vec<u32>,
}

/// A JSON node: `left`/`right` for an inner node, `first`/`count` for a leaf.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonNode {
    min: [f32; 3],
    max: [f32; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    left: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    right: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    first: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    count: Option<u32>,
}

fn heuristic_code(h: Heuristic) -> u32 {
    match h {
        Heuristic::Sah => 0,
        Heuristic::Siroh => 1,
        Heuristic::Exact => 2,
        Heuristic::Rays => 3,
    }
}

/// The binary encoding of `bvh`, standing in for `heuristic`.
pub fn to_binary(bvh: &Bvh, heuristic: Heuristic) -> Vec<u8> {
    let mut out = Vec::with_capacity(
        TREE_HEADER_BYTES + TREE_NODE_BYTES * bvh.nodes.len() + 4 * bvh.prim_order.len(),
    );
    out.extend_from_slice(TREE_MAGIC);
    for w in [
        TREE_VERSION,
        TREE_NODE_BYTES as u32,
        heuristic_code(heuristic),
        bvh.nodes.len() as u32,
        bvh.prim_order.len() as u32,
        0,
    ] {
        out.extend_from_slice(&w.to_le_bytes());
    }
    for n in &bvh.nodes {
        for f in n
            .bounds
            .min
            .to_array()
            .into_iter()
            .chain(n.bounds.max.to_array())
        {
            out.extend_from_slice(&f.to_le_bytes());
        }
        let (a, b) = match n.kind {
            NodeKind::Inner { left, right } => (left, right),
            NodeKind::Leaf { first, count } => (first | TREE_LEAF_BIT, count),
        };
        out.extend_from_slice(&a.to_le_bytes());
        out.extend_from_slice(&b.to_le_bytes());
    }
    for p in &bvh.prim_order {
        out.extend_from_slice(&p.to_le_bytes());
    }
    out
}

/// The JSON encoding of `bvh`, standing in for `heuristic` (f32 values written so that they read
/// back bit for bit).
pub fn to_json(bvh: &Bvh, heuristic: Heuristic) -> String {
    let nodes = bvh
        .nodes
        .iter()
        .map(|n| {
            let (min, max) = (n.bounds.min.to_array(), n.bounds.max.to_array());
            match n.kind {
                NodeKind::Inner { left, right } => JsonNode {
                    min,
                    max,
                    left: Some(left),
                    right: Some(right),
                    first: None,
                    count: None,
                },
                NodeKind::Leaf { first, count } => JsonNode {
                    min,
                    max,
                    left: None,
                    right: None,
                    first: Some(first),
                    count: Some(count),
                },
            }
        })
        .collect();
    let t = JsonTree {
        format: TREE_JSON_FORMAT.into(),
        version: TREE_VERSION,
        heuristic: heuristic.name().into(),
        primitives: bvh.prim_order.len() as u32,
        nodes,
        prim_order: bvh.prim_order.clone(),
    };
    serde_json::to_string(&t).expect("a tree of finite boxes serializes")
}

/// Write `bvh` to `path`: JSON when the name ends in `.json`, else the binary layout.
pub fn write(path: &Path, bvh: &Bvh, heuristic: Heuristic) -> Result<(), TreeFileError> {
    let bytes = if is_json_name(path) {
        to_json(bvh, heuristic).into_bytes()
    } else {
        to_binary(bvh, heuristic)
    };
    crate::outfile::write_bytes(path, &bytes).map_err(|error| TreeFileError::Io {
        path: path.display().to_string(),
        error,
    })
}

fn is_json_name(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"))
}

/// Read a tree file (binary or JSON, by its first byte) and check that it is a well-formed tree:
/// header, size, finite boxes with min ≤ max, child indices after their parent and in range, leaf
/// ranges inside the primitive order, depth ≤ [`MAX_DEPTH`]. Whether it is a tree of a given scene
/// is [`check_for_scene`]'s question.
pub fn read(path: &Path) -> Result<TreeFile, TreeFileError> {
    let bytes = std::fs::read(path).map_err(|error| TreeFileError::Io {
        path: path.display().to_string(),
        error,
    })?;
    from_bytes(&bytes).map_err(|message| TreeFileError::Format {
        path: path.display().to_string(),
        message,
    })
}

/// [`read`] on bytes in memory; the error is the message without the file name.
pub fn from_bytes(bytes: &[u8]) -> Result<TreeFile, String> {
    let first = bytes.iter().find(|b| !b.is_ascii_whitespace());
    let (heuristic, nodes, prim_order) = match first {
        None => return Err("empty file (expected a SIROHBVH header or JSON)".into()),
        Some(b'{') => parse_json(bytes)?,
        Some(_) => parse_binary(bytes)?,
    };
    check_structure(&nodes, prim_order.len())?;
    let scene = nodes[0].bounds;
    Ok(TreeFile {
        heuristic,
        bvh: Bvh {
            nodes,
            prim_order,
            scene,
            config: BuildConfig {
                heuristic,
                ..BuildConfig::default()
            },
            build_ms: 0.0,
            optimize: Vec::new(),
            exact_pricing: None,
        },
    })
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn parse_binary(b: &[u8]) -> Result<(Heuristic, Vec<BvhNode>, Vec<u32>), String> {
    if b.len() < TREE_HEADER_BYTES {
        return Err(format!(
            "{} bytes is shorter than the {TREE_HEADER_BYTES}-byte header",
            b.len()
        ));
    }
    if &b[..8] != TREE_MAGIC {
        return Err(format!(
            "magic {:?} is not \"SIROHBVH\" (nor is the file JSON)",
            String::from_utf8_lossy(&b[..8])
        ));
    }
    let (version, node_bytes, code, n_nodes, n_prims, reserved) = (
        u32_at(b, 8),
        u32_at(b, 12),
        u32_at(b, 16),
        u32_at(b, 20),
        u32_at(b, 24),
        u32_at(b, 28),
    );
    if version != TREE_VERSION {
        return Err(format!(
            "version {version} is not supported (expected {TREE_VERSION})"
        ));
    }
    if node_bytes as usize != TREE_NODE_BYTES {
        return Err(format!(
            "bytes per node {node_bytes} (expected {TREE_NODE_BYTES})"
        ));
    }
    let heuristic = match code {
        0 => Heuristic::Sah,
        1 => Heuristic::Siroh,
        2 => Heuristic::Exact,
        3 => Heuristic::Rays,
        _ => {
            return Err(format!(
                "heuristic code {code} (expected 0 sah, 1 siroh, 2 exact or 3 rays)"
            ))
        }
    };
    if reserved != 0 {
        return Err(format!("reserved header word is {reserved}, not 0"));
    }
    let expected = TREE_HEADER_BYTES as u64
        + TREE_NODE_BYTES as u64 * u64::from(n_nodes)
        + 4 * u64::from(n_prims);
    if b.len() as u64 != expected {
        return Err(format!(
            "size {} bytes does not match the header's {n_nodes} nodes and {n_prims} primitives ({expected} bytes)",
            b.len()
        ));
    }
    let mut nodes = Vec::with_capacity(n_nodes as usize);
    for i in 0..n_nodes as usize {
        let at = TREE_HEADER_BYTES + TREE_NODE_BYTES * i;
        let f = |k: usize| f32::from_le_bytes(u32_at(b, at + 4 * k).to_le_bytes());
        let bounds = Aabb::new(Vec3::new(f(0), f(1), f(2)), Vec3::new(f(3), f(4), f(5)));
        let (a, w) = (u32_at(b, at + 24), u32_at(b, at + 28));
        let kind = if a & TREE_LEAF_BIT != 0 {
            NodeKind::Leaf {
                first: a & !TREE_LEAF_BIT,
                count: w,
            }
        } else {
            NodeKind::Inner { left: a, right: w }
        };
        nodes.push(BvhNode { bounds, kind });
    }
    let base = TREE_HEADER_BYTES + TREE_NODE_BYTES * n_nodes as usize;
    let prim_order = (0..n_prims as usize)
        .map(|k| u32_at(b, base + 4 * k))
        .collect();
    Ok((heuristic, nodes, prim_order))
}

fn parse_json(b: &[u8]) -> Result<(Heuristic, Vec<BvhNode>, Vec<u32>), String> {
    let t: JsonTree = serde_json::from_slice(b).map_err(|e| format!("JSON: {e}"))?;
    if t.format != TREE_JSON_FORMAT {
        return Err(format!("format {:?} is not {TREE_JSON_FORMAT:?}", t.format));
    }
    if t.version != TREE_VERSION {
        return Err(format!(
            "version {} is not supported (expected {TREE_VERSION})",
            t.version
        ));
    }
    let heuristic: Heuristic = t.heuristic.parse().map_err(|e| format!("heuristic: {e}"))?;
    if t.prim_order.len() != t.primitives as usize {
        return Err(format!(
            "prim_order has {} entries but primitives is {}",
            t.prim_order.len(),
            t.primitives
        ));
    }
    if t.nodes.len() >= TREE_LEAF_BIT as usize {
        return Err(format!("{} nodes exceed 2^31 - 1", t.nodes.len()));
    }
    let mut nodes = Vec::with_capacity(t.nodes.len());
    for (i, n) in t.nodes.iter().enumerate() {
        let kind = match (n.left, n.right, n.first, n.count) {
            (Some(left), Some(right), None, None) => NodeKind::Inner { left, right },
            (None, None, Some(first), Some(count)) => {
                if first & TREE_LEAF_BIT != 0 {
                    return Err(format!("node {i}: leaf first {first} exceeds 2^31 - 1"));
                }
                NodeKind::Leaf { first, count }
            }
            _ => {
                return Err(format!(
                    "node {i}: expected either left and right (inner) or first and count (leaf)"
                ))
            }
        };
        nodes.push(BvhNode {
            bounds: Aabb::new(Vec3::from(n.min), Vec3::from(n.max)),
            kind,
        });
    }
    Ok((heuristic, nodes, t.prim_order))
}

/// The scene-independent invariants: what [`Bvh::validate`] and the flattening (recursive, one
/// level per depth) may assume of a file before they see it.
fn check_structure(nodes: &[BvhNode], n_prims: usize) -> Result<(), String> {
    if nodes.is_empty() {
        return Err("the tree has no nodes".into());
    }
    if n_prims == 0 {
        return Err("the tree has no primitives".into());
    }
    let n = nodes.len() as u64;
    for (i, node) in nodes.iter().enumerate() {
        let b = node.bounds;
        let finite = b.min.is_finite() && b.max.is_finite();
        if !finite || b.min.cmpgt(b.max).any() {
            return Err(format!(
                "node {i}: box min {} max {} is not finite or has min > max",
                crate::text::point(b.min.to_array()),
                crate::text::point(b.max.to_array())
            ));
        }
        match node.kind {
            NodeKind::Inner { left, right } => {
                for c in [left, right] {
                    if u64::from(c) >= n {
                        return Err(format!("node {i}: child {c} out of range ({n} nodes)"));
                    }
                    if c as usize <= i {
                        return Err(format!(
                            "node {i}: child {c} does not come after its parent (children must have larger indices)"
                        ));
                    }
                }
                if left == right {
                    return Err(format!("node {i}: both children are node {left}"));
                }
            }
            NodeKind::Leaf { first, count } => {
                if count == 0 {
                    return Err(format!("node {i}: leaf with count 0"));
                }
                let end = u64::from(first) + u64::from(count);
                if end > n_prims as u64 {
                    return Err(format!(
                        "node {i}: leaf range {first}..{end} exceeds the {n_prims} primitives"
                    ));
                }
            }
        }
    }
    // Depth: children come after their parent, so one forward pass assigns every node's depth
    // (a node reached twice is caught by validate; here the deeper depth is kept).
    let mut depth = vec![0u32; nodes.len()];
    for (i, node) in nodes.iter().enumerate() {
        if let NodeKind::Inner { left, right } = node.kind {
            let d = depth[i] + 1;
            if d > MAX_DEPTH {
                return Err(format!(
                    "node {i}: children at depth {d} exceed the depth limit {MAX_DEPTH} (the GPU's traversal stack)"
                ));
            }
            for c in [left, right] {
                depth[c as usize] = depth[c as usize].max(d);
            }
        }
    }
    Ok(())
}

/// Check that `tree` is a tree of the scene whose triangle boxes are `boxes`: the same number of
/// primitives, and [`Bvh::validate`] (every primitive in one leaf, every box tight).
pub fn check_for_scene(
    tree: &TreeFile,
    path: &Path,
    scene: &str,
    boxes: &[Aabb],
) -> Result<(), TreeFileError> {
    let wrong = |message: String| TreeFileError::WrongScene {
        path: path.display().to_string(),
        scene: scene.to_string(),
        message,
    };
    if tree.bvh.prim_order.len() != boxes.len() {
        return Err(wrong(format!(
            "the tree has {} primitives, the scene {} triangles",
            tree.bvh.prim_order.len(),
            boxes.len()
        )));
    }
    tree.bvh.validate(boxes).map_err(wrong)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::testutil::{interior_rays, random_triangles, Rng};
    use crate::bvh::{build, SplitSearch};
    use crate::geom::Triangle;

    fn scene(n: usize, seed: u64) -> (Vec<Triangle>, Vec<Aabb>) {
        let b = Aabb::new(Vec3::splat(-1.0), Vec3::splat(1.0));
        let tris = random_triangles(&mut Rng::new(seed), n, &b, 0.2);
        let boxes = tris.iter().map(Triangle::bounds).collect();
        (tris, boxes)
    }

    fn tree(n: usize, h: Heuristic) -> (Vec<Triangle>, Vec<Aabb>, Bvh) {
        let (tris, boxes) = scene(n, 7);
        let cfg = BuildConfig {
            heuristic: h,
            split: SplitSearch::Sweep,
            ..BuildConfig::default()
        };
        let t = build(&boxes, &cfg).unwrap();
        (tris, boxes, t)
    }

    #[test]
    fn round_trip_binary_and_json_is_identical_and_traces_identically() {
        for (n, h) in [
            (1, Heuristic::Sah),
            (2, Heuristic::Siroh),
            (300, Heuristic::Sah),
            (300, Heuristic::Exact),
        ] {
            let (tris, boxes, t) = tree(n, h);
            let rays = interior_rays(&mut Rng::new(3), 500, &t.scene);
            let want = crate::trace::trace_closest_all(&t.flatten(&tris), &rays);
            let bin = to_binary(&t, h);
            assert_eq!(bin.len(), 32 + 32 * t.nodes.len() + 4 * n);
            for read in [
                from_bytes(&bin).unwrap(),
                from_bytes(to_json(&t, h).as_bytes()).unwrap(),
            ] {
                assert_eq!(read.heuristic, h);
                assert_eq!(read.bvh.nodes, t.nodes, "{n} {h}");
                assert_eq!(read.bvh.prim_order, t.prim_order);
                assert_eq!(read.bvh.scene, t.scene);
                check_for_scene(&read, Path::new("t.bin"), "s", &boxes).unwrap();
                let got = crate::trace::trace_closest_all(&read.bvh.flatten(&tris), &rays);
                for (i, (a, b)) in want.iter().zip(&got).enumerate() {
                    assert_eq!(format!("{a:?}"), format!("{b:?}"), "ray {i}");
                }
            }
        }
    }

    #[test]
    fn write_picks_json_by_extension() {
        let (_, _, t) = tree(20, Heuristic::Sah);
        let dir = std::env::temp_dir().join(format!("siroh-treefile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for name in ["t.json", "t.bin", "t"] {
            let p = dir.join(name);
            write(&p, &t, Heuristic::Siroh).unwrap();
            let bytes = std::fs::read(&p).unwrap();
            assert_eq!(bytes[0] == b'{', name == "t.json", "{name}");
            assert_eq!(read(&p).unwrap().bvh.nodes, t.nodes);
        }
        let missing = read(&dir.join("none.bin")).unwrap_err().to_string();
        assert!(missing.contains("none.bin"), "{missing}");
        std::fs::remove_dir_all(&dir).ok();
    }

    /// Bytes of `t` with `edit` applied; the message must contain `want`.
    fn rejects(t: &Bvh, edit: impl Fn(&mut Vec<u8>), want: &str) {
        let mut b = to_binary(t, Heuristic::Sah);
        edit(&mut b);
        match from_bytes(&b) {
            Ok(_) => panic!("accepted a file that should fail with {want:?}"),
            Err(e) => {
                assert!(e.contains(want), "{e:?} lacks {want:?}");
                assert!(!e.contains('\n'), "{e:?} is more than one line");
            }
        }
    }

    fn put(b: &mut [u8], at: usize, w: u32) {
        b[at..at + 4].copy_from_slice(&w.to_le_bytes());
    }

    #[test]
    fn bad_binary_files_are_one_clear_line() {
        let (_, _, t) = tree(50, Heuristic::Sah);
        let node = |i: usize| TREE_HEADER_BYTES + TREE_NODE_BYTES * i;
        let leaf = t
            .nodes
            .iter()
            .position(|n| matches!(n.kind, NodeKind::Leaf { .. }))
            .unwrap();
        rejects(&t, |b| b.clear(), "empty file");
        rejects(&t, |b| b.truncate(10), "shorter than");
        rejects(&t, |b| b[0] = b'X', "magic");
        rejects(&t, |b| put(b, 8, 2), "version 2");
        rejects(&t, |b| put(b, 12, 36), "bytes per node 36");
        rejects(&t, |b| put(b, 16, 9), "heuristic code 9");
        rejects(&t, |b| put(b, 28, 1), "reserved");
        rejects(&t, |b| b.push(0), "does not match");
        rejects(&t, |b| b.truncate(b.len() - 4), "does not match");
        rejects(&t, |b| put(b, 20, u32::MAX), "does not match");
        rejects(&t, |b| put(b, node(0), f32::NAN.to_bits()), "not finite");
        rejects(&t, |b| put(b, node(0), 5.0f32.to_bits()), "min > max");
        rejects(
            &t,
            |b| put(b, node(0) + 24, 0),
            "child 0 does not come after",
        );
        rejects(
            &t,
            |b| put(b, node(0) + 28, 100_000),
            "child 100000 out of range",
        );
        rejects(&t, |b| put(b, node(leaf) + 28, 0), "count 0");
        rejects(
            &t,
            |b| put(b, node(leaf) + 28, 1000),
            "exceeds the 50 primitives",
        );
        rejects(
            &t,
            |b| put(b, node(leaf) + 24, TREE_LEAF_BIT | 50),
            "exceeds the 50 primitives",
        );
        rejects(
            &t,
            |b| {
                let right = u32_at(b, node(0) + 28);
                put(b, node(0) + 24, right);
            },
            "both children",
        );
    }

    #[test]
    fn a_chain_deeper_than_the_stack_is_rejected() {
        // A caterpillar: inner node i has leaf 2i+1... here simply node 2k inner with children
        // 2k+1 (leaf) and 2k+2, so the depth grows by one per inner node.
        let depth = MAX_DEPTH as usize + 1;
        let bounds = Aabb::new(Vec3::ZERO, Vec3::ONE);
        let mut nodes = Vec::new();
        for k in 0..depth {
            let i = nodes.len() as u32;
            nodes.push(BvhNode {
                bounds,
                kind: NodeKind::Inner {
                    left: i + 1,
                    right: i + 2,
                },
            });
            nodes.push(BvhNode {
                bounds,
                kind: NodeKind::Leaf {
                    first: k as u32,
                    count: 1,
                },
            });
        }
        nodes.push(BvhNode {
            bounds,
            kind: NodeKind::Leaf {
                first: depth as u32,
                count: 1,
            },
        });
        let e = check_structure(&nodes, depth + 1).unwrap_err();
        assert!(e.contains("depth limit"), "{e}");
        nodes.truncate(2 * (depth - 1));
        nodes.push(BvhNode {
            bounds,
            kind: NodeKind::Leaf {
                first: depth as u32 - 1,
                count: 1,
            },
        });
        check_structure(&nodes, depth).unwrap();
    }

    #[test]
    fn bad_json_files_are_one_clear_line() {
        let (_, _, t) = tree(5, Heuristic::Sah);
        let good = to_json(&t, Heuristic::Sah);
        for (edit, want) in [
            (good.replace("siroh-bvh", "other"), "format \"other\""),
            (good.replace("\"version\":1", "\"version\":3"), "version 3"),
            (good.replace("\"sah\"", "\"median\""), "unknown heuristic"),
            (
                good.replace("\"primitives\":5", "\"primitives\":6"),
                "primitives is 6",
            ),
            (
                good.replace("\"prim_order\"", "\"order\""),
                "JSON: unknown field",
            ),
            (good[..good.len() - 3].to_string(), "JSON:"),
            (
                good.replacen("\"left\":", "\"first\":", 1),
                "expected either",
            ),
            ("{}".to_string(), "JSON: missing field"),
        ] {
            let e = match from_bytes(edit.as_bytes()) {
                Ok(_) => panic!("accepted {edit}"),
                Err(e) => e,
            };
            assert!(
                e.contains(want) && !e.contains('\n'),
                "{e:?} lacks {want:?}"
            );
        }
    }

    #[test]
    fn a_tree_of_another_scene_is_rejected() {
        let (_, _, t) = tree(40, Heuristic::Sah);
        let read = from_bytes(&to_binary(&t, Heuristic::Sah)).unwrap();
        let p = Path::new("their.bin");
        let (_, other) = scene(41, 7);
        let e = check_for_scene(&read, p, "room", &other)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("their.bin") && e.contains("40 primitives, the scene 41"),
            "{e}"
        );
        let (_, moved) = scene(40, 8);
        let e = check_for_scene(&read, p, "room", &moved)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("not a tree of scene `room`") && e.contains("not tight"),
            "{e}"
        );
    }
}
