//! Embree 3's own BVH builder through its builder API (`rtcNewBVH`, `rtcBuildBVH`, declared in
//! `embree3/rtcore_builder.h` of 3.13.5): the same binned-SAH builder as behind `rtcCommitScene`
//! ("medium" quality), run on our per-triangle boxes with **our** cost model — branching factor 2,
//! leaf cost `C_I · n` (SAH block size 1), `C_T`, `C_I` and the leaf-size bounds of our builder —
//! and its tree converted to our [`Bvh`] through callbacks that write plain nodes into Embree's
//! thread-local allocator. Our metrics then price it, [`Bvh::validate`] checks it and our traversal
//! counts it, like the obvhs and bvh trees.
//!
//! Why: `rtcCommitScene` builds Embree's BVH4/BVH8 with SIMD leaves whose SAH counts blocks of 4
//! triangles, so its time is another tree's time. The builder API builds the tree we build, so its
//! time is the like-for-like figure beside our binned SAH (issue 15), and its tree is one more peer
//! tree (issue 16).

use std::ffi::{c_int, c_uint, c_void};
use std::ptr::NonNull;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use super::embree::Device;
use super::{convert, PeerNode};
use crate::bvh::{BuildConfig, Bvh};
use crate::geom::Aabb;

type RtcBvh = *mut c_void;
#[allow(non_camel_case_types)]
type RTCThreadLocalAllocator = *mut c_void;

const RTC_BUILD_QUALITY_LOW: c_int = 0;
const RTC_BUILD_QUALITY_MEDIUM: c_int = 1;
const RTC_BUILD_FLAG_NONE: c_int = 0;
/// `RTC_BUILD_MAX_PRIMITIVES_PER_LEAF`: the largest leaf the builder API makes.
pub const MAX_LEAF: u32 = 32;

/// `RTCBuildPrimitive` (32 bytes, 32-byte aligned).
#[repr(C, align(32))]
#[derive(Clone, Copy)]
struct RTCBuildPrimitive {
    lower: [f32; 3],
    geom_id: c_uint,
    upper: [f32; 3],
    prim_id: c_uint,
}

/// `RTCBounds`.
#[repr(C, align(16))]
#[derive(Clone, Copy)]
struct RTCBounds {
    lower: [f32; 3],
    align0: f32,
    upper: [f32; 3],
    align1: f32,
}

type CreateNode = unsafe extern "C" fn(RTCThreadLocalAllocator, c_uint, *mut c_void) -> *mut c_void;
type SetChildren = unsafe extern "C" fn(*mut c_void, *mut *mut c_void, c_uint, *mut c_void);
type SetBounds = unsafe extern "C" fn(*mut c_void, *mut *const RTCBounds, c_uint, *mut c_void);
type CreateLeaf = unsafe extern "C" fn(
    RTCThreadLocalAllocator,
    *const RTCBuildPrimitive,
    usize,
    *mut c_void,
) -> *mut c_void;

/// `RTCBuildArguments`.
#[repr(C)]
struct RTCBuildArguments {
    byte_size: usize,
    build_quality: c_int,
    build_flags: c_int,
    max_branching_factor: c_uint,
    max_depth: c_uint,
    sah_block_size: c_uint,
    min_leaf_size: c_uint,
    max_leaf_size: c_uint,
    traversal_cost: f32,
    intersection_cost: f32,
    bvh: RtcBvh,
    primitives: *mut RTCBuildPrimitive,
    primitive_count: usize,
    primitive_array_capacity: usize,
    create_node: Option<CreateNode>,
    set_node_children: Option<SetChildren>,
    set_node_bounds: Option<SetBounds>,
    create_leaf: Option<CreateLeaf>,
    split_primitive: *const c_void,
    build_progress: *const c_void,
    user_ptr: *mut c_void,
}
const _: () = assert!(std::mem::size_of::<RTCBuildPrimitive>() == 32);
const _: () = assert!(std::mem::size_of::<RTCBounds>() == 32);
const _: () = assert!(std::mem::size_of::<RTCBuildArguments>() == 136);

#[link(name = "embree3")]
extern "C" {
    fn rtcNewBVH(device: *mut c_void) -> RtcBvh;
    fn rtcBuildBVH(args: *const RTCBuildArguments) -> *mut c_void;
    fn rtcThreadLocalAlloc(
        allocator: RTCThreadLocalAllocator,
        bytes: usize,
        align: usize,
    ) -> *mut c_void;
    fn rtcReleaseBVH(bvh: RtcBvh);
}

/// Our inner node in Embree's memory: tag 0, two children, their boxes (min xyz, max xyz).
#[repr(C)]
struct Inner {
    tag: u32,
    _pad: u32,
    children: [*mut c_void; 2],
    bounds: [[f32; 6]; 2],
}

/// Our leaf in Embree's memory: tag 1, then `count` primitive ids right after the header.
#[repr(C)]
struct Leaf {
    tag: u32,
    count: u32,
}

const TAG_INNER: u32 = 0;
const TAG_LEAF: u32 = 1;

/// What the callbacks report back (shared by Embree's build threads).
#[derive(Default)]
struct Report {
    /// A callback met something it cannot store (a node of other than 2 children, no memory).
    failed: AtomicBool,
}

unsafe extern "C" fn create_node(
    alloc: RTCThreadLocalAllocator,
    child_count: c_uint,
    user: *mut c_void,
) -> *mut c_void {
    // SAFETY: `user` is the `Report` of `build`, alive for the whole rtcBuildBVH call.
    let report = &*(user as *const Report);
    if child_count != 2 {
        report.failed.store(true, Ordering::Relaxed);
    }
    let p = rtcThreadLocalAlloc(alloc, std::mem::size_of::<Inner>(), 16) as *mut Inner;
    if p.is_null() {
        report.failed.store(true, Ordering::Relaxed);
        return p.cast();
    }
    p.write(Inner {
        tag: TAG_INNER,
        _pad: 0,
        children: [std::ptr::null_mut(); 2],
        bounds: [[0.0; 6]; 2],
    });
    p.cast()
}

/// The binary inner node `node` of a set-children or set-bounds callback, or `None` (and the build
/// flagged as failed) when it is null or `count` is not 2.
///
/// # Safety
/// `user` is the build's `Report`; a non-null `node` came from [`create_node`].
unsafe fn binary_node<'a>(
    node: *mut c_void,
    count: c_uint,
    user: *mut c_void,
) -> Option<&'a mut Inner> {
    let report = &*(user as *const Report);
    if node.is_null() || count != 2 {
        report.failed.store(true, Ordering::Relaxed);
        return None;
    }
    Some(&mut *(node as *mut Inner))
}

unsafe extern "C" fn set_children(
    node: *mut c_void,
    children: *mut *mut c_void,
    count: c_uint,
    user: *mut c_void,
) {
    // SAFETY: as `binary_node`; `children` holds `count` (= 2) pointers.
    if let Some(n) = binary_node(node, count, user) {
        n.children = [*children, *children.add(1)];
    }
}

unsafe extern "C" fn set_bounds(
    node: *mut c_void,
    bounds: *mut *const RTCBounds,
    count: c_uint,
    user: *mut c_void,
) {
    // SAFETY: as `binary_node`; `bounds` holds `count` (= 2) pointers to boxes.
    if let Some(n) = binary_node(node, count, user) {
        for k in 0..2 {
            let b = &**bounds.add(k);
            n.bounds[k] = [
                b.lower[0], b.lower[1], b.lower[2], b.upper[0], b.upper[1], b.upper[2],
            ];
        }
    }
}

unsafe extern "C" fn create_leaf(
    alloc: RTCThreadLocalAllocator,
    prims: *const RTCBuildPrimitive,
    count: usize,
    user: *mut c_void,
) -> *mut c_void {
    // SAFETY: `user` is the `Report`; `prims` holds `count` build primitives.
    let report = &*(user as *const Report);
    let bytes = std::mem::size_of::<Leaf>() + 4 * count;
    let p = rtcThreadLocalAlloc(alloc, bytes, 16) as *mut Leaf;
    if p.is_null() || count > u32::MAX as usize {
        report.failed.store(true, Ordering::Relaxed);
        return p.cast();
    }
    p.write(Leaf {
        tag: TAG_LEAF,
        count: count as u32,
    });
    let ids = p.add(1) as *mut u32;
    for k in 0..count {
        ids.add(k).write((*prims.add(k)).prim_id);
    }
    p.cast()
}

/// Build quality: Embree's Morton builder or its binned SAH builder.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quality {
    /// `RTC_BUILD_QUALITY_LOW`: Morton codes.
    Low,
    /// `RTC_BUILD_QUALITY_MEDIUM`: binned SAH (what `rtcCommitScene` uses by default).
    Medium,
}

impl Quality {
    /// Short name for tables.
    pub fn name(self) -> &'static str {
        match self {
            Quality::Low => "low",
            Quality::Medium => "medium",
        }
    }
}

/// The build primitives of a scene's boxes, made once outside the timing (each build copies them:
/// Embree reorders its array in place).
pub struct Input {
    prims: Vec<RTCBuildPrimitive>,
    root_box: Aabb,
}

/// The build primitives of `boxes`, primitive ids their indices.
pub fn input(boxes: &[Aabb]) -> Input {
    Input {
        prims: boxes
            .iter()
            .enumerate()
            .map(|(i, b)| RTCBuildPrimitive {
                lower: b.min.to_array(),
                geom_id: 0,
                upper: b.max.to_array(),
                prim_id: i as u32,
            })
            .collect(),
        root_box: boxes.iter().fold(Aabb::EMPTY, |a, b| a.union(*b)),
    }
}

/// A tree built by `rtcBuildBVH` (its nodes live in Embree's allocator until dropped).
pub struct Built {
    bvh: NonNull<c_void>,
    root: *mut c_void,
    prims: usize,
    root_box: Aabb,
    /// Wall time of `rtcBuildBVH` (the build and our node callbacks), ms.
    pub build_ms: f64,
}

impl Drop for Built {
    fn drop(&mut self) {
        // SAFETY: the handle is live and released once; nothing reads the nodes afterwards.
        unsafe { rtcReleaseBVH(self.bvh.as_ptr()) }
    }
}

/// Builds a binary tree over the boxes of `input` with the cost model and leaf bounds of `cfg`. Leaves hold at most
/// `min(cfg.max_leaf, 32)` primitives; the depth cap is `cfg.max_depth`.
pub fn build(
    device: &Device,
    input: &Input,
    cfg: &BuildConfig,
    quality: Quality,
) -> Result<Built, String> {
    if input.prims.is_empty() || input.prims.len() > u32::MAX as usize {
        return Err(format!(
            "Embree builder: cannot build over {} primitives",
            input.prims.len()
        ));
    }
    let mut buf = input.prims.clone();
    let report = Report::default();
    let t0 = Instant::now();
    // SAFETY: the device is live; `buf` and `report` outlive the call; the callbacks only write
    // into memory Embree's allocator hands them and read what Embree passes.
    let (bvh, root) = unsafe {
        let bvh = NonNull::new(rtcNewBVH(device.raw())).ok_or("Embree: rtcNewBVH failed")?;
        let args = RTCBuildArguments {
            byte_size: std::mem::size_of::<RTCBuildArguments>(),
            build_quality: match quality {
                Quality::Low => RTC_BUILD_QUALITY_LOW,
                Quality::Medium => RTC_BUILD_QUALITY_MEDIUM,
            },
            build_flags: RTC_BUILD_FLAG_NONE,
            max_branching_factor: 2,
            max_depth: cfg.max_depth,
            sah_block_size: 1,
            min_leaf_size: cfg.min_leaf.max(1),
            max_leaf_size: cfg.max_leaf.clamp(1, MAX_LEAF),
            traversal_cost: cfg.ct as f32,
            intersection_cost: cfg.ci as f32,
            bvh: bvh.as_ptr(),
            primitives: buf.as_mut_ptr(),
            primitive_count: buf.len(),
            primitive_array_capacity: buf.len(),
            create_node: Some(create_node),
            set_node_children: Some(set_children),
            set_node_bounds: Some(set_bounds),
            create_leaf: Some(create_leaf),
            split_primitive: std::ptr::null(),
            build_progress: std::ptr::null(),
            user_ptr: &report as *const Report as *mut c_void,
        };
        let root = rtcBuildBVH(&args);
        (bvh, root)
    };
    let build_ms = t0.elapsed().as_secs_f64() * 1e3;
    let out = Built {
        bvh,
        root,
        prims: buf.len(),
        root_box: input.root_box,
        build_ms,
    };
    device.check("rtcBuildBVH")?;
    if root.is_null() || report.failed.load(Ordering::Relaxed) {
        return Err(format!(
            "Embree builder: the build returned {} (a node of other than 2 children or no memory)",
            if root.is_null() {
                "no root"
            } else {
                "a tree our callbacks could not store"
            }
        ));
    }
    Ok(out)
}

impl Built {
    /// The tree as our [`Bvh`] (same topology, boxes bit for bit, leaves in Embree's order).
    pub fn to_bvh(&self) -> Result<Bvh, String> {
        let bx = |b: &[f32; 6]| {
            Aabb::new(
                glam::Vec3::new(b[0], b[1], b[2]),
                glam::Vec3::new(b[3], b[4], b[5]),
            )
        };
        convert(
            (self.root as usize, self.root_box),
            self.prims,
            self.build_ms,
            |h| -> Result<PeerNode<'_>, String> {
                let p = h as *const u32;
                if p.is_null() {
                    return Err("Embree builder: a null child".into());
                }
                // SAFETY: every handle is a node our callbacks wrote into this BVH's memory,
                // alive while `self` is; the tag tells which struct it is.
                unsafe {
                    match *p {
                        TAG_INNER => {
                            let n = &*(p as *const Inner);
                            Ok(PeerNode::Inner {
                                left: (n.children[0] as usize, bx(&n.bounds[0])),
                                right: (n.children[1] as usize, bx(&n.bounds[1])),
                            })
                        }
                        TAG_LEAF => {
                            let l = &*(p as *const Leaf);
                            let ids = (p as *const Leaf).add(1) as *const u32;
                            Ok(PeerNode::Leaf(std::slice::from_raw_parts(
                                ids,
                                l.count as usize,
                            )))
                        }
                        t => Err(format!("Embree builder: a node with tag {t}")),
                    }
                }
            },
        )
    }
}
