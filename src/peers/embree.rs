//! A thin FFI of our own to Intel Embree 3 (`libembree3`, Debian `libembree-dev` 3.13.5): a device,
//! a scene holding one triangle geometry over shared vertex and index buffers, commit, and closest
//! hits with `rtcIntersect1` (one ray) and `rtcIntersect8` (packets of 8). Only the handful of
//! declarations used are written out, copied from `embree3/rtcore_*.h` of that version (where
//! `RTC_MAX_INSTANCE_LEVEL_COUNT = 1` and `RTC_MIN_WIDTH = 0`, which fix the struct layouts below).

use std::ffi::{c_char, c_int, c_uint, c_void, CString};
use std::marker::PhantomData;
use std::ptr::NonNull;
use std::time::Instant;

use crate::constants::NO_HIT;
use crate::geom::{Ray, Triangle};
use crate::layout::GpuHit;

#[allow(non_camel_case_types)]
type RTCDevice = *mut c_void;
#[allow(non_camel_case_types)]
type RTCScene = *mut c_void;
#[allow(non_camel_case_types)]
type RTCGeometry = *mut c_void;

const RTC_GEOMETRY_TYPE_TRIANGLE: c_int = 0;
const RTC_BUFFER_TYPE_INDEX: c_int = 0;
const RTC_BUFFER_TYPE_VERTEX: c_int = 1;
const RTC_FORMAT_UINT3: c_int = 0x5003;
const RTC_FORMAT_FLOAT3: c_int = 0x9003;
const RTC_INVALID_GEOMETRY_ID: c_uint = u32::MAX;
const RTC_INTERSECT_CONTEXT_FLAG_INCOHERENT: c_int = 0;
const RTC_INTERSECT_CONTEXT_FLAG_COHERENT: c_int = 1;

/// `RTCIntersectContext` with one instance level and no minimum width.
#[repr(C)]
struct RTCIntersectContext {
    flags: c_int,
    filter: Option<unsafe extern "C" fn(*const c_void)>,
    inst_id: [c_uint; 1],
}

/// `RTCRay`.
#[repr(C, align(16))]
#[derive(Clone, Copy)]
struct RTCRay {
    org: [f32; 3],
    tnear: f32,
    dir: [f32; 3],
    time: f32,
    tfar: f32,
    mask: c_uint,
    id: c_uint,
    flags: c_uint,
}

/// `RTCHit` with one instance level.
#[repr(C, align(16))]
#[derive(Clone, Copy)]
struct RTCHit {
    ng: [f32; 3],
    u: f32,
    v: f32,
    prim_id: c_uint,
    geom_id: c_uint,
    inst_id: [c_uint; 1],
}

/// `RTCRayHit`.
#[repr(C)]
#[derive(Clone, Copy)]
struct RTCRayHit {
    ray: RTCRay,
    hit: RTCHit,
}

/// `RTCRayHit8` (`RTCRay8` then `RTCHit8`, both 32-byte aligned, structure of arrays).
#[repr(C, align(32))]
struct RTCRayHit8 {
    org_x: [f32; 8],
    org_y: [f32; 8],
    org_z: [f32; 8],
    tnear: [f32; 8],
    dir_x: [f32; 8],
    dir_y: [f32; 8],
    dir_z: [f32; 8],
    time: [f32; 8],
    tfar: [f32; 8],
    mask: [c_uint; 8],
    id: [c_uint; 8],
    flags: [c_uint; 8],
    ng_x: [f32; 8],
    ng_y: [f32; 8],
    ng_z: [f32; 8],
    u: [f32; 8],
    v: [f32; 8],
    prim_id: [c_uint; 8],
    geom_id: [c_uint; 8],
    inst_id: [c_uint; 8],
}
const _: () = assert!(std::mem::size_of::<RTCRayHit>() == 80);
const _: () = assert!(std::mem::size_of::<RTCIntersectContext>() == 24);
const _: () = assert!(std::mem::size_of::<RTCRayHit8>() == 20 * 32);

#[link(name = "embree3")]
extern "C" {
    fn rtcNewDevice(config: *const c_char) -> RTCDevice;
    fn rtcReleaseDevice(device: RTCDevice);
    fn rtcGetDeviceError(device: RTCDevice) -> c_int;
    fn rtcGetDeviceProperty(device: RTCDevice, prop: c_int) -> isize;
    fn rtcNewScene(device: RTCDevice) -> RTCScene;
    fn rtcReleaseScene(scene: RTCScene);
    fn rtcNewGeometry(device: RTCDevice, kind: c_int) -> RTCGeometry;
    fn rtcReleaseGeometry(geometry: RTCGeometry);
    fn rtcSetSharedGeometryBuffer(
        geometry: RTCGeometry,
        kind: c_int,
        slot: c_uint,
        format: c_int,
        ptr: *const c_void,
        byte_offset: usize,
        byte_stride: usize,
        item_count: usize,
    );
    fn rtcCommitGeometry(geometry: RTCGeometry);
    fn rtcAttachGeometry(scene: RTCScene, geometry: RTCGeometry) -> c_uint;
    fn rtcCommitScene(scene: RTCScene);
    fn rtcIntersect1(scene: RTCScene, context: *mut RTCIntersectContext, rayhit: *mut RTCRayHit);
    fn rtcIntersect8(
        valid: *const c_int,
        scene: RTCScene,
        context: *mut RTCIntersectContext,
        rayhit: *mut RTCRayHit8,
    );
}

fn error_name(code: c_int) -> &'static str {
    match code {
        1 => "RTC_ERROR_UNKNOWN",
        2 => "RTC_ERROR_INVALID_ARGUMENT",
        3 => "RTC_ERROR_INVALID_OPERATION",
        4 => "RTC_ERROR_OUT_OF_MEMORY",
        5 => "RTC_ERROR_UNSUPPORTED_CPU",
        6 => "RTC_ERROR_CANCELLED",
        _ => "unknown Embree error",
    }
}

/// Environment variable whose value is appended to every device's Embree configuration string.
pub const CONFIG_ENV: &str = "SIROH_EMBREE_CONFIG";

/// Device properties (`rtcGetDeviceProperty`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Properties {
    /// `RTC_DEVICE_PROPERTY_VERSION`, e.g. 31305 for 3.13.5.
    pub version: isize,
    /// 4-wide packets run natively.
    pub native_ray4: bool,
    /// 8-wide packets run natively.
    pub native_ray8: bool,
    /// 16-wide packets run natively.
    pub native_ray16: bool,
    /// Backface culling compiled in (must be false for hits to match ours).
    pub backface_culling: bool,
}

/// An Embree device (owns its handle; released on drop, after every scene made from it).
pub struct Device {
    raw: NonNull<c_void>,
    threads: Option<usize>,
}

// SAFETY: Embree devices are thread-safe objects (the API may be called from any thread).
unsafe impl Send for Device {}
unsafe impl Sync for Device {}

impl Device {
    /// A device using `threads` build threads (`None`: Embree's default, every core). The
    /// environment variable [`CONFIG_ENV`] appends to Embree's configuration string (e.g.
    /// `verbose=2` prints the ISA, the builder and the intersectors Embree picked).
    pub fn new(threads: Option<usize>) -> Result<Self, String> {
        let mut parts: Vec<String> = threads
            .map(|n| format!("threads={n}"))
            .into_iter()
            .collect();
        if let Ok(extra) = std::env::var(CONFIG_ENV) {
            parts.push(extra);
        }
        let config = parts.join(",");
        let c = CString::new(config).map_err(|e| e.to_string())?;
        // SAFETY: `c` is a valid NUL-terminated string that outlives the call.
        let raw = unsafe { rtcNewDevice(c.as_ptr()) };
        let raw = NonNull::new(raw).ok_or_else(|| {
            // SAFETY: a null device is allowed here and reports the creation error.
            let code = unsafe { rtcGetDeviceError(std::ptr::null_mut()) };
            format!("Embree: rtcNewDevice failed: {}", error_name(code))
        })?;
        Ok(Self { raw, threads })
    }

    /// Build threads asked for (`None`: all).
    pub fn threads(&self) -> Option<usize> {
        self.threads
    }

    /// What the library reports about itself: version, and which packet widths run natively on
    /// this CPU (Embree picks its widest ISA at run time).
    pub fn properties(&self) -> Properties {
        // SAFETY: the device handle is live; the property ids are those of rtcore_device.h.
        let get = |p: c_int| unsafe { rtcGetDeviceProperty(self.raw.as_ptr(), p) };
        Properties {
            version: get(0),
            native_ray4: get(32) != 0,
            native_ray8: get(33) != 0,
            native_ray16: get(34) != 0,
            backface_culling: get(65) != 0,
        }
    }

    /// The raw handle, for the builder API ([`super::embree_builder`]).
    pub(super) fn raw(&self) -> *mut c_void {
        self.raw.as_ptr()
    }

    /// The device's last error as `Err("Embree: {what}: ...")`, if any.
    pub(super) fn check(&self, what: &str) -> Result<(), String> {
        // SAFETY: the device handle is live for `self`'s lifetime.
        let code = unsafe { rtcGetDeviceError(self.raw.as_ptr()) };
        if code == 0 {
            Ok(())
        } else {
            Err(format!("Embree: {what}: {}", error_name(code)))
        }
    }
}

impl Drop for Device {
    fn drop(&mut self) {
        // SAFETY: scenes borrow the device (`Scene<'d>`), so none outlives this release.
        unsafe { rtcReleaseDevice(self.raw.as_ptr()) }
    }
}

/// A committed Embree scene of one triangle mesh; primitive ids are the scene's triangle indices.
/// Owns the vertex and index buffers Embree reads in place.
pub struct Scene<'d> {
    raw: NonNull<c_void>,
    // Shared with Embree (never moved: a Vec's heap buffer stays put when the Vec moves). Vertices
    // are 16 bytes apart so that Embree's 16-byte loads never read past the buffer's end.
    _vertices: Vec<[f32; 4]>,
    _indices: Vec<[u32; 3]>,
    /// Wall time of `rtcCommitScene` (the BVH build), ms.
    pub commit_ms: f64,
    _device: PhantomData<&'d Device>,
}

// SAFETY: a committed scene is immutable and Embree allows concurrent queries from many threads.
unsafe impl Send for Scene<'_> {}
unsafe impl Sync for Scene<'_> {}

impl<'d> Scene<'d> {
    /// Builds a scene of `triangles` with Embree's default scene flags and build quality (medium).
    pub fn build(device: &'d Device, triangles: &[Triangle]) -> Result<Self, String> {
        if triangles.is_empty() || triangles.len() > u32::MAX as usize / 3 {
            return Err(format!(
                "Embree: cannot build a scene of {} triangles",
                triangles.len()
            ));
        }
        let vertices: Vec<[f32; 4]> = triangles
            .iter()
            .flat_map(|t| t.v.map(|p| [p.x, p.y, p.z, 0.0]))
            .collect();
        let indices: Vec<[u32; 3]> = (0..triangles.len() as u32)
            .map(|i| [3 * i, 3 * i + 1, 3 * i + 2])
            .collect();
        let dev = device.raw.as_ptr();
        // SAFETY: `dev` is live; every handle made here is checked for null and released below or
        // owned by the returned Scene; the shared buffers live in the Scene as long as the handle.
        unsafe {
            let scene = NonNull::new(rtcNewScene(dev)).ok_or("Embree: rtcNewScene failed")?;
            let geom = rtcNewGeometry(dev, RTC_GEOMETRY_TYPE_TRIANGLE);
            if geom.is_null() {
                rtcReleaseScene(scene.as_ptr());
                return Err("Embree: rtcNewGeometry failed".into());
            }
            rtcSetSharedGeometryBuffer(
                geom,
                RTC_BUFFER_TYPE_VERTEX,
                0,
                RTC_FORMAT_FLOAT3,
                vertices.as_ptr().cast(),
                0,
                16,
                vertices.len(),
            );
            rtcSetSharedGeometryBuffer(
                geom,
                RTC_BUFFER_TYPE_INDEX,
                0,
                RTC_FORMAT_UINT3,
                indices.as_ptr().cast(),
                0,
                12,
                indices.len(),
            );
            rtcCommitGeometry(geom);
            let id = rtcAttachGeometry(scene.as_ptr(), geom);
            rtcReleaseGeometry(geom);
            let mut out = Scene {
                raw: scene,
                _vertices: vertices,
                _indices: indices,
                commit_ms: 0.0,
                _device: PhantomData,
            };
            if id != 0 {
                return Err(format!("Embree: geometry attached as id {id}, expected 0"));
            }
            device.check("setting up the geometry")?;
            let t0 = Instant::now();
            rtcCommitScene(out.raw.as_ptr());
            out.commit_ms = t0.elapsed().as_secs_f64() * 1e3;
            device.check("rtcCommitScene")?;
            Ok(out)
        }
    }

    fn context(coherent: bool) -> RTCIntersectContext {
        // What the header's inline rtcInitIntersectContext does.
        RTCIntersectContext {
            flags: if coherent {
                RTC_INTERSECT_CONTEXT_FLAG_COHERENT
            } else {
                RTC_INTERSECT_CONTEXT_FLAG_INCOHERENT
            },
            filter: None,
            inst_id: [RTC_INVALID_GEOMETRY_ID],
        }
    }

    /// Closest hit of one ray (`rtcIntersect1`); `u`/`v` are the weights of v1/v2 as ours.
    pub fn intersect1(&self, ray: &Ray) -> GpuHit {
        let mut rh = RTCRayHit {
            ray: RTCRay {
                org: ray.origin.to_array(),
                tnear: ray.tmin,
                dir: ray.dir.to_array(),
                time: 0.0,
                tfar: ray.tmax,
                mask: u32::MAX,
                id: 0,
                flags: 0,
            },
            hit: RTCHit {
                ng: [0.0; 3],
                u: 0.0,
                v: 0.0,
                prim_id: RTC_INVALID_GEOMETRY_ID,
                geom_id: RTC_INVALID_GEOMETRY_ID,
                inst_id: [RTC_INVALID_GEOMETRY_ID],
            },
        };
        let mut ctx = Self::context(false);
        // SAFETY: the scene is committed and live; `ctx` and `rh` are valid, aligned and exclusive.
        unsafe { rtcIntersect1(self.raw.as_ptr(), &mut ctx, &mut rh) };
        if rh.hit.geom_id == RTC_INVALID_GEOMETRY_ID {
            miss()
        } else {
            GpuHit {
                t: rh.ray.tfar,
                prim_id: rh.hit.prim_id,
                u: rh.hit.u,
                v: rh.hit.v,
            }
        }
    }

    /// Closest hits of up to 8 rays as one packet (`rtcIntersect8`), written to `out` (same length
    /// as `rays`). `coherent` sets the context's coherent-rays hint.
    pub fn intersect8(&self, rays: &[Ray], out: &mut [GpuHit], coherent: bool) {
        debug_assert!(rays.len() <= 8 && out.len() == rays.len());
        let mut p = RTCRayHit8 {
            org_x: [0.0; 8],
            org_y: [0.0; 8],
            org_z: [0.0; 8],
            tnear: [0.0; 8],
            dir_x: [0.0; 8],
            dir_y: [0.0; 8],
            dir_z: [1.0; 8],
            time: [0.0; 8],
            tfar: [0.0; 8],
            mask: [u32::MAX; 8],
            id: [0; 8],
            flags: [0; 8],
            ng_x: [0.0; 8],
            ng_y: [0.0; 8],
            ng_z: [0.0; 8],
            u: [0.0; 8],
            v: [0.0; 8],
            prim_id: [RTC_INVALID_GEOMETRY_ID; 8],
            geom_id: [RTC_INVALID_GEOMETRY_ID; 8],
            inst_id: [RTC_INVALID_GEOMETRY_ID; 8],
        };
        let mut valid = [0 as c_int; 8];
        for (k, r) in rays.iter().enumerate().take(8) {
            valid[k] = -1;
            p.org_x[k] = r.origin.x;
            p.org_y[k] = r.origin.y;
            p.org_z[k] = r.origin.z;
            p.tnear[k] = r.tmin;
            p.dir_x[k] = r.dir.x;
            p.dir_y[k] = r.dir.y;
            p.dir_z[k] = r.dir.z;
            p.tfar[k] = r.tmax;
        }
        let mut ctx = Self::context(coherent);
        // SAFETY: the scene is committed; `valid` and `p` are 32-byte-aligned-as-required locals
        // (`valid` needs only int alignment), exclusive for the call.
        unsafe { rtcIntersect8(valid.as_ptr(), self.raw.as_ptr(), &mut ctx, &mut p) };
        for (k, o) in out.iter_mut().enumerate().take(8) {
            *o = if p.geom_id[k] == RTC_INVALID_GEOMETRY_ID {
                miss()
            } else {
                GpuHit {
                    t: p.tfar[k],
                    prim_id: p.prim_id[k],
                    u: p.u[k],
                    v: p.v[k],
                }
            };
        }
    }
}

impl Drop for Scene<'_> {
    fn drop(&mut self) {
        // SAFETY: the handle is live and released once; the buffers are freed after this runs.
        unsafe { rtcReleaseScene(self.raw.as_ptr()) }
    }
}

fn miss() -> GpuHit {
    GpuHit {
        t: f32::INFINITY,
        prim_id: NO_HIT,
        u: 0.0,
        v: 0.0,
    }
}

/// Closest hits of every ray with `rtcIntersect1`, in parallel on the current rayon pool.
pub fn intersect1_all(scene: &Scene<'_>, rays: &[Ray]) -> Vec<GpuHit> {
    use rayon::prelude::*;
    rays.par_iter().map(|r| scene.intersect1(r)).collect()
}

/// Closest hits of every ray in packets of 8 consecutive rays (`rtcIntersect8`), in parallel.
pub fn intersect8_all(scene: &Scene<'_>, rays: &[Ray], coherent: bool) -> Vec<GpuHit> {
    use rayon::prelude::*;
    let mut out = vec![miss(); rays.len()];
    out.par_chunks_mut(8)
        .zip(rays.par_chunks(8))
        .for_each(|(o, r)| scene.intersect8(r, o, coherent));
    out
}
