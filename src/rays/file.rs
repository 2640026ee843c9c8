//! Ray files: rays made elsewhere (another renderer's dump) traced as one more distribution
//! (`--rays file:PATH`), and any generated distribution written out (`siroh rays`).
//!
//! Two formats, told apart by their first bytes (not by the file name):
//!
//! - **siroh ray file**, version 1, all little endian: a 32-byte header, then the rays.
//!
//!   | bytes | field |
//!   |---|---|
//!   | 0..8 | magic `SIROHRAY` (ASCII) |
//!   | 8..12 | version, u32 = 1 |
//!   | 12..16 | bytes per ray, u32 = 32 |
//!   | 16..24 | ray count N, u64 |
//!   | 24..32 | reserved, zero |
//!   | 32.. | N rays of 8 f32: origin x, y, z, tmin, direction x, y, z, tmax |
//!
//!   The file is exactly 32 + 32·N bytes. A ray is [`crate::layout::GpuRay`], the kernels' layout.
//! - **NumPy `.npy`** (format 1.0, 2.0 or 3.0): dtype `<f4`, `fortran_order` False, shape (N, 8),
//!   each row the same eight values. `np.save("rays.npy", a.astype("<f4"))` writes one.
//!
//! Every ray is kept, bit for bit (NaN payloads and −0 included), at its index in the file. Rays
//! the kernels reject ([`crate::trace::ray_is_valid`]: a non-finite origin or direction, a zero
//! direction, a NaN bound, or `tmin > tmax`) are counted by [`InvalidRays`] and traced as the kernel
//! traces them: a clean miss with zero counters. `tmin < 0` and `tmin = tmax` are valid (the
//! interval `(tmin, tmax]` may reach behind the origin, or be empty), and negative `tmin` is counted
//! apart so that a dump with that convention is visible.

use std::path::{Path, PathBuf};

use serde::Serialize;
use thiserror::Error;

use crate::geom::Ray;
use crate::trace::ray_is_valid;
use glam::Vec3;

/// The siroh ray file magic.
pub const MAGIC: [u8; 8] = *b"SIROHRAY";
/// The format version written and read.
pub const VERSION: u32 = 1;
/// Bytes of the header.
pub const HEADER_BYTES: usize = 32;
/// Bytes of one ray (eight f32).
pub const RAY_BYTES: usize = 32;
const _: () = assert!(std::mem::size_of::<crate::layout::GpuRay>() == RAY_BYTES);

/// The NumPy magic.
const NPY_MAGIC: &[u8] = b"\x93NUMPY";

/// What can go wrong reading or writing a ray file; messages name the file and the value.
#[derive(Debug, Error)]
pub enum RayFileError {
    /// The file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not a valid ray file.
    #[error("{}: {message}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong, with the value found.
        message: String,
    },
}

/// The two ray file formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RayFileFormat {
    /// siroh's binary format (module docs).
    Binary,
    /// NumPy `.npy`, float32 N×8.
    Npy,
}

impl RayFileFormat {
    /// The format [`write_rays`] uses for `path`: `.npy` (any case) for NumPy, else binary.
    pub fn for_path(path: &Path) -> RayFileFormat {
        if path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("npy"))
        {
            RayFileFormat::Npy
        } else {
            RayFileFormat::Binary
        }
    }
}

/// Rays the kernels reject, by the first reason that applies, and valid rays with `tmin < 0`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct InvalidRays {
    /// Rays rejected ([`crate::trace::ray_is_valid`] false): traced as clean misses.
    pub count: usize,
    /// ... with a NaN or infinite origin or direction component.
    pub non_finite: usize,
    /// ... with a zero direction.
    pub zero_direction: usize,
    /// ... with a NaN `tmin` or `tmax`, or `tmin > tmax`.
    pub bad_interval: usize,
    /// Index of the first rejected ray.
    pub first: Option<usize>,
    /// Valid rays whose `tmin` is negative (their interval reaches behind the origin).
    pub negative_tmin: usize,
}

impl InvalidRays {
    /// Count the rays of `rays` the kernels reject.
    pub fn of(rays: &[Ray]) -> InvalidRays {
        let mut v = InvalidRays::default();
        for (i, r) in rays.iter().enumerate() {
            if ray_is_valid(r) {
                if r.tmin < 0.0 {
                    v.negative_tmin += 1;
                }
                continue;
            }
            v.count += 1;
            v.first.get_or_insert(i);
            if !(r.origin.is_finite() && r.dir.is_finite()) {
                v.non_finite += 1;
            } else if r.dir == Vec3::ZERO {
                v.zero_direction += 1;
            } else {
                v.bad_interval += 1;
            }
        }
        v
    }

    /// One line for the CLI, e.g. "2 invalid (1 non-finite, 1 zero direction; first: ray 17),
    /// traced as clean misses as the kernel does".
    pub fn describe(&self) -> String {
        let mut s = if self.count == 0 {
            "0 invalid".to_string()
        } else {
            let mut parts = Vec::new();
            for (n, what) in [
                (self.non_finite, "non-finite"),
                (self.zero_direction, "zero direction"),
                (self.bad_interval, "NaN bound or tmin > tmax"),
            ] {
                if n > 0 {
                    parts.push(format!("{n} {what}"));
                }
            }
            format!(
                "{} invalid ({}; first: ray {}), traced as clean misses as the kernel does",
                self.count,
                parts.join(", "),
                self.first.unwrap_or(0)
            )
        };
        if self.negative_tmin > 0 {
            s += &format!(
                "; {} with tmin < 0 (hits behind the origin count)",
                self.negative_tmin
            );
        }
        s
    }
}

/// Rays read from a file.
#[derive(Clone, Debug)]
pub struct RayFile {
    /// The file.
    pub path: PathBuf,
    /// Its format.
    pub format: RayFileFormat,
    /// Every ray, in file order.
    pub rays: Vec<Ray>,
    /// The rays the kernels reject.
    pub invalid: InvalidRays,
}

fn format_error(path: &Path, message: String) -> RayFileError {
    RayFileError::Format {
        path: path.to_path_buf(),
        message,
    }
}

/// Read a ray file in either format (told apart by its magic).
pub fn read_rays(path: &Path) -> Result<RayFile, RayFileError> {
    let bytes = std::fs::read(path).map_err(|source| RayFileError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let (format, rays) = decode(path, &bytes)?;
    let invalid = InvalidRays::of(&rays);
    Ok(RayFile {
        path: path.to_path_buf(),
        format,
        rays,
        invalid,
    })
}

/// Decode the bytes of a ray file (`path` names it in messages).
pub fn decode(path: &Path, bytes: &[u8]) -> Result<(RayFileFormat, Vec<Ray>), RayFileError> {
    if bytes.starts_with(&MAGIC) {
        Ok((RayFileFormat::Binary, decode_binary(path, bytes)?))
    } else if bytes.starts_with(NPY_MAGIC) {
        Ok((RayFileFormat::Npy, decode_npy(path, bytes)?))
    } else {
        let head: String = bytes
            .iter()
            .take(8)
            .map(|&b| std::ascii::escape_default(b).to_string())
            .collect();
        Err(format_error(
            path,
            format!(
                "starts with \"{head}\": neither a siroh ray file (magic SIROHRAY) nor a NumPy .npy file"
            ),
        ))
    }
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// The rays of `data`, a whole number of 32-byte rays.
fn rays_of(data: &[u8]) -> Vec<Ray> {
    data.chunks_exact(RAY_BYTES)
        .map(|c| {
            let f = |k: usize| f32::from_bits(u32_at(c, 4 * k));
            Ray::new(
                Vec3::new(f(0), f(1), f(2)),
                Vec3::new(f(4), f(5), f(6)),
                f(3),
                f(7),
            )
        })
        .collect()
}

fn decode_binary(path: &Path, b: &[u8]) -> Result<Vec<Ray>, RayFileError> {
    if b.len() < HEADER_BYTES {
        return Err(format_error(
            path,
            format!(
                "{} bytes: shorter than the {HEADER_BYTES}-byte ray file header",
                b.len()
            ),
        ));
    }
    let version = u32_at(b, 8);
    if version != VERSION {
        return Err(format_error(
            path,
            format!("ray file version {version}; this siroh reads version {VERSION}"),
        ));
    }
    let ray_bytes = u32_at(b, 12);
    if ray_bytes as usize != RAY_BYTES {
        return Err(format_error(
            path,
            format!("header says {ray_bytes} bytes per ray; version {VERSION} has {RAY_BYTES}"),
        ));
    }
    let count = u64::from_le_bytes(b[16..24].try_into().unwrap_or_default());
    if b[24..32].iter().any(|&x| x != 0) {
        return Err(format_error(
            path,
            format!(
                "reserved header bytes 24..32 are {:02x?}, not zero",
                &b[24..32]
            ),
        ));
    }
    let expected = count
        .checked_mul(RAY_BYTES as u64)
        .and_then(|x| x.checked_add(HEADER_BYTES as u64));
    if expected != Some(b.len() as u64) {
        return Err(format_error(
            path,
            format!(
                "header says {count} rays ({} bytes with the header), but the file has {} bytes",
                expected.map_or("more than 2^64".to_string(), |e| e.to_string()),
                b.len()
            ),
        ));
    }
    Ok(rays_of(&b[HEADER_BYTES..]))
}

/// A value of the `.npy` header's Python dict literal.
#[derive(Debug, PartialEq)]
enum PyValue {
    Str(String),
    Bool(bool),
    Tuple(Vec<u64>),
    /// Any other literal, as written.
    Other(String),
}

/// Parse the `.npy` header dict `{'descr': '<f4', 'fortran_order': False, 'shape': (N, 8), }`.
fn parse_py_dict(text: &str) -> Option<Vec<(String, PyValue)>> {
    let s = text.trim();
    let inner = s.strip_prefix('{')?.strip_suffix('}')?;
    let mut out = Vec::new();
    let mut rest = inner.trim_start();
    let quoted = |r: &str| -> Option<(String, usize)> {
        let q = r.chars().next().filter(|c| *c == '\'' || *c == '"')?;
        let end = r[1..].find(q)? + 1;
        Some((r[1..end].to_string(), end + 1))
    };
    while !rest.is_empty() {
        let (key, n) = quoted(rest)?;
        rest = rest[n..].trim_start().strip_prefix(':')?.trim_start();
        let value = if rest.starts_with(['\'', '"']) {
            let (v, n) = quoted(rest)?;
            rest = &rest[n..];
            PyValue::Str(v)
        } else if let Some(r) = rest.strip_prefix("True") {
            rest = r;
            PyValue::Bool(true)
        } else if let Some(r) = rest.strip_prefix("False") {
            rest = r;
            PyValue::Bool(false)
        } else if let Some(r) = rest.strip_prefix('(') {
            let end = r.find(')')?;
            let dims = r[..end]
                .split(',')
                .map(str::trim)
                .filter(|d| !d.is_empty())
                .map(|d| d.trim_end_matches('L').parse::<u64>().ok())
                .collect::<Option<Vec<u64>>>()?;
            rest = &r[end + 1..];
            PyValue::Tuple(dims)
        } else {
            // Any other literal (a structured dtype's list, a number): kept as its text, up
            // to the comma that ends it outside brackets and quotes.
            let (mut depth, mut quote, mut end) = (0i32, None::<char>, rest.len());
            for (i, c) in rest.char_indices() {
                match (quote, c) {
                    (Some(q), c) if c == q => quote = None,
                    (Some(_), _) => {}
                    (None, '\'' | '"') => quote = Some(c),
                    (None, '(' | '[' | '{') => depth += 1,
                    (None, ')' | ']' | '}') => depth -= 1,
                    (None, ',') if depth == 0 => {
                        end = i;
                        break;
                    }
                    _ => {}
                }
                if depth < 0 {
                    return None;
                }
            }
            if depth != 0 || quote.is_some() || end == 0 {
                return None;
            }
            let v = rest[..end].trim_end().to_string();
            rest = &rest[end..];
            PyValue::Other(v)
        };
        out.push((key, value));
        rest = rest.trim_start();
        match rest.strip_prefix(',') {
            Some(r) => rest = r.trim_start(),
            None if rest.is_empty() => {}
            None => return None,
        }
    }
    Some(out)
}

fn decode_npy(path: &Path, b: &[u8]) -> Result<Vec<Ray>, RayFileError> {
    let bad = |m: String| format_error(path, m);
    if b.len() < 10 {
        return Err(bad(format!("{} bytes: a truncated .npy header", b.len())));
    }
    let (major, minor) = (b[6], b[7]);
    let (header_len, start) = match major {
        1 => (u16::from_le_bytes([b[8], b[9]]) as usize, 10usize),
        2 | 3 if b.len() >= 12 => (u32_at(b, 8) as usize, 12),
        _ => {
            return Err(bad(format!(
                ".npy format version {major}.{minor}; this siroh reads 1.0, 2.0 and 3.0"
            )))
        }
    };
    let Some(header) = b.get(start..start.saturating_add(header_len)) else {
        return Err(bad(format!(
            ".npy header of {header_len} bytes runs past the end of the file ({} bytes)",
            b.len()
        )));
    };
    let text: String = if major == 3 {
        String::from_utf8_lossy(header).into_owned()
    } else {
        header.iter().map(|&c| c as char).collect()
    };
    // The header as written (control characters escaped), cut at 120 characters with an ellipsis.
    let trimmed = text.trim();
    let mut shown: String = trimmed
        .chars()
        .take(120)
        .flat_map(|c| {
            if c.is_control() {
                c.escape_debug().collect::<Vec<_>>()
            } else {
                vec![c]
            }
        })
        .collect();
    if trimmed.chars().count() > 120 {
        shown.push('…');
    }
    let Some(dict) = parse_py_dict(&text) else {
        return Err(bad(format!(
            ".npy header is not a Python dict literal: {shown}"
        )));
    };
    let get = |k: &str| dict.iter().find(|(key, _)| key == k).map(|(_, v)| v);
    match get("descr") {
        Some(PyValue::Str(d)) if d == "<f4" => {}
        Some(PyValue::Str(d)) => {
            return Err(bad(format!(
            ".npy dtype '{}' is not '<f4' (little-endian float32); convert with a.astype('<f4')",
            d.escape_debug()
        )))
        }
        Some(PyValue::Other(d)) => {
            return Err(bad(format!(
                ".npy dtype {} is not '<f4': rays are a plain little-endian float32 array of shape (N, 8) (a structured array: np.ascontiguousarray(a).view('<f4').reshape(-1, 8))",
                d.chars().take(80).collect::<String>()
            )))
        }
        _ => return Err(bad(format!(".npy header has no string 'descr': {shown}"))),
    }
    match get("fortran_order") {
        Some(PyValue::Bool(false)) => {}
        Some(PyValue::Bool(true)) => {
            return Err(bad(
                ".npy fortran_order is True; rays need C order (np.ascontiguousarray)".into(),
            ))
        }
        _ => {
            return Err(bad(format!(
                ".npy header has no boolean 'fortran_order': {shown}"
            )))
        }
    }
    let n = match get("shape") {
        Some(PyValue::Tuple(s)) if s.len() == 2 && s[1] == 8 => s[0],
        Some(PyValue::Tuple(s)) => {
            let dims: Vec<String> = s.iter().map(u64::to_string).collect();
            return Err(bad(format!(
                ".npy shape ({}{}) is not (N, 8): one row of origin xyz, tmin, direction xyz, tmax per ray",
                dims.join(", "),
                if s.len() == 1 { "," } else { "" }
            )));
        }
        _ => return Err(bad(format!(".npy header has no tuple 'shape': {shown}"))),
    };
    let data = &b[start + header_len..];
    let expected = n.checked_mul(RAY_BYTES as u64);
    if expected != Some(data.len() as u64) {
        return Err(bad(format!(
            ".npy shape ({n}, 8) needs {} bytes of data after the header, the file has {}",
            expected.map_or("more than 2^64".to_string(), |e| e.to_string()),
            data.len()
        )));
    }
    Ok(rays_of(data))
}

/// The rays as 32-byte records (little endian).
fn ray_bytes(rays: &[Ray], out: &mut Vec<u8>) {
    out.reserve(rays.len() * RAY_BYTES);
    for r in rays {
        for x in [
            r.origin.x, r.origin.y, r.origin.z, r.tmin, r.dir.x, r.dir.y, r.dir.z, r.tmax,
        ] {
            out.extend_from_slice(&x.to_bits().to_le_bytes());
        }
    }
}

/// `rays` in siroh's binary format.
pub fn encode_binary(rays: &[Ray]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_BYTES + rays.len() * RAY_BYTES);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&(RAY_BYTES as u32).to_le_bytes());
    out.extend_from_slice(&(rays.len() as u64).to_le_bytes());
    out.extend_from_slice(&[0; 8]);
    ray_bytes(rays, &mut out);
    out
}

/// `rays` as a NumPy `.npy` file (format 1.0, float32, shape (N, 8), the header padded so the data
/// starts at a multiple of 64 bytes, as NumPy writes it).
pub fn encode_npy(rays: &[Ray]) -> Vec<u8> {
    let mut header = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, 8), }}",
        rays.len()
    );
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + rays.len() * RAY_BYTES);
    out.extend_from_slice(NPY_MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    ray_bytes(rays, &mut out);
    out
}

/// An error naming `path` unless its `n` rays can be traced: 1 to 2^32 − 2 (a kernel's ray count
/// is a `u32`), the one message of every command that traces a ray file.
pub fn check_traceable(path: &Path, n: usize) -> Result<(), String> {
    if n == 0 || n >= u32::MAX as usize {
        return Err(format!(
            "{}: holds {n} rays; 1 to 2^32 − 2 can be traced",
            path.display()
        ));
    }
    Ok(())
}

/// Write `rays` to `path` in the format its name asks for ([`RayFileFormat::for_path`]), never
/// leaving a partial file there ([`crate::outfile`]; missing folders are made).
pub fn write_rays(path: &Path, rays: &[Ray]) -> Result<RayFileFormat, RayFileError> {
    let format = RayFileFormat::for_path(path);
    let bytes = match format {
        RayFileFormat::Binary => encode_binary(rays),
        RayFileFormat::Npy => encode_npy(rays),
    };
    crate::outfile::write_bytes(path, &bytes).map_err(|source| RayFileError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(format)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Vec<Ray> {
        let v = Vec3::new;
        vec![
            Ray::new(v(1.0, 2.0, 3.0), v(0.0, 0.0, 1.0), 0.0, f32::INFINITY),
            Ray::new(v(-0.0, 1e-45, -3e38), v(-0.0, 1e-40, 1.0), -0.0, 7.5),
            Ray::new(v(f32::NAN, 0.0, 0.0), v(1.0, 0.0, 0.0), 0.0, 1.0),
            Ray::new(v(0.0, 0.0, 0.0), v(0.0, -0.0, 0.0), 0.0, 1.0),
            Ray::new(v(0.0, 0.0, 0.0), v(0.0, 1.0, 0.0), 2.0, 1.0),
            Ray::new(v(0.0, 0.0, 0.0), v(0.0, 1.0, 0.0), -1.0, 1.0),
            Ray::new(v(0.0, 0.0, 0.0), v(f32::INFINITY, 1.0, 0.0), 0.0, f32::NAN),
            Ray::new(
                v(0.0, 0.0, 0.0),
                v(0.0, 1.0, 0.0),
                f32::from_bits(0x7FC0_1234),
                1.0,
            ),
        ]
    }

    fn bits(r: &[Ray]) -> Vec<[u32; 8]> {
        r.iter()
            .map(|r| {
                [
                    r.origin.x, r.origin.y, r.origin.z, r.tmin, r.dir.x, r.dir.y, r.dir.z, r.tmax,
                ]
                .map(f32::to_bits)
            })
            .collect()
    }

    #[test]
    fn both_formats_round_trip_every_bit() {
        let rays = sample();
        let p = Path::new("x");
        for (format, bytes) in [
            (RayFileFormat::Binary, encode_binary(&rays)),
            (RayFileFormat::Npy, encode_npy(&rays)),
        ] {
            let (f, back) = decode(p, &bytes).unwrap();
            assert_eq!(f, format);
            assert_eq!(bits(&back), bits(&rays), "{format:?}");
        }
        assert_eq!(encode_binary(&rays).len(), 32 + 32 * rays.len());
        let npy = encode_npy(&rays);
        assert_eq!((npy.len() - 32 * rays.len()) % 64, 0, "data aligned to 64");
        assert_eq!(decode(p, &encode_binary(&[])).unwrap().1.len(), 0);
    }

    /// Missing folders are made (as for every output, `crate::outfile`); a path that cannot be
    /// written (through a file) is an error naming the file, and leaves nothing behind.
    #[test]
    fn writing_makes_missing_folders_and_a_bad_path_is_an_error_naming_it() {
        let dir = std::env::temp_dir().join(format!("siroh-rays-nodir-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = dir.join("sub").join("x.bin");
        write_rays(&path, &sample()).unwrap();
        assert_eq!(read_rays(&path).unwrap().rays.len(), sample().len());
        let through = path.join("y.bin");
        let e = write_rays(&through, &sample()).unwrap_err().to_string();
        assert!(e.starts_with(&format!("{}: ", through.display())), "{e}");
        let left: Vec<_> = std::fs::read_dir(dir.join("sub")).unwrap().collect();
        assert_eq!(left.len(), 1, "only x.bin");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn invalid_rays_are_counted_as_the_kernel_rejects_them() {
        let v = InvalidRays::of(&sample());
        assert_eq!(
            v,
            InvalidRays {
                count: 5,
                non_finite: 2,
                zero_direction: 1,
                bad_interval: 2,
                first: Some(2),
                negative_tmin: 1,
            }
        );
        let text = v.describe();
        assert!(text.starts_with("5 invalid (2 non-finite, 1 zero direction, 2 NaN bound or tmin > tmax; first: ray 2)"), "{text}");
        assert!(text.contains("1 with tmin < 0"), "{text}");
    }

    /// Decoding `bytes` fails with a message containing `expect`.
    fn fails(bytes: &[u8], expect: &str) {
        let err = decode(Path::new("dir/rays.bin"), bytes).unwrap_err();
        let msg = err.to_string();
        assert!(msg.starts_with("dir/rays.bin: "), "{msg}");
        assert!(!msg.contains('\n'), "{msg:?}");
        assert!(msg.contains(expect), "expected {expect:?} in {msg}");
    }

    #[test]
    fn bad_files_are_one_line_errors_naming_the_value() {
        let rays = sample();
        let good = encode_binary(&rays);
        fails(b"", "starts with \"\": neither a siroh ray file");
        fails(b"GIF89a..", "starts with \"GIF89a..\"");
        fails(
            &good[..20],
            "20 bytes: shorter than the 32-byte ray file header",
        );
        let mut b = good.clone();
        b[8] = 2;
        fails(&b, "ray file version 2; this siroh reads version 1");
        let mut b = good.clone();
        b[12] = 16;
        fails(&b, "header says 16 bytes per ray");
        let mut b = good.clone();
        b[30] = 1;
        fails(&b, "reserved header bytes 24..32 are");
        fails(
            &good[..good.len() - 4],
            "header says 8 rays (288 bytes with the header), but the file has 284 bytes",
        );
        let mut b = good.clone();
        b.push(0);
        fails(&b, "but the file has 289 bytes");
        let mut b = good.clone();
        b[16..24].copy_from_slice(&u64::MAX.to_le_bytes());
        fails(
            &b,
            "header says 18446744073709551615 rays (more than 2^64 bytes",
        );

        let npy = encode_npy(&rays);
        let with_header = |h: &str| {
            let mut out = b"\x93NUMPY\x01\x00".to_vec();
            out.extend_from_slice(&(h.len() as u16).to_le_bytes());
            out.extend_from_slice(h.as_bytes());
            out.extend_from_slice(&npy[128..]);
            out
        };
        fails(
            &with_header("{'descr': '<f8', 'fortran_order': False, 'shape': (8, 8), }\n"),
            ".npy dtype '<f8' is not '<f4'",
        );
        fails(
            &with_header("{'descr': '>f4', 'fortran_order': False, 'shape': (8, 8), }\n"),
            ".npy dtype '>f4' is not '<f4'",
        );
        fails(
            &with_header("{'descr': '<f4', 'fortran_order': True, 'shape': (8, 8), }\n"),
            "fortran_order is True",
        );
        // A structured dtype is named as a dtype, not as a broken header; an extra key is
        // ignored.
        fails(
            &with_header("{'descr': [('o', '<f4', (3,)), ('tmin', '<f4')], 'fortran_order': False, 'shape': (8,), }\n"),
            ".npy dtype [('o', '<f4', (3,)), ('tmin', '<f4')] is not '<f4': rays are a plain",
        );
        fails(
            &with_header("{'descr': '<f4', 'fortran_order': False, 'shape': (8, 7), 'x': 1}\n"),
            ".npy shape (8, 7) is not (N, 8)",
        );
        fails(
            &with_header("{'descr': '<f4', 'fortran_order': False, 'shape': (8, 7), }\n"),
            ".npy shape (8, 7) is not (N, 8)",
        );
        fails(
            &with_header("{'descr': '<f4', 'fortran_order': False, 'shape': (64,), }\n"),
            ".npy shape (64,) is not (N, 8)",
        );
        fails(
            &with_header("{'descr': '<f4', 'fortran_order': False, 'shape': (9, 8), }\n"),
            ".npy shape (9, 8) needs 288 bytes of data after the header, the file has 256",
        );
        fails(
            &with_header("{'descr': '<f4', 'shape': (8 8)}\n"),
            "not a Python dict literal",
        );
        fails(&with_header("{'shape': (8, 8)}"), "no string 'descr'");
        let mut b = npy.clone();
        b[6] = 4;
        fails(&b, ".npy format version 4.0");
        let mut b = npy.clone();
        b[8] = 0xFF;
        b[9] = 0x7F;
        fails(&b, "header of 32767 bytes runs past the end of the file");
        // Format 2.0 (4-byte header length) reads too.
        let mut v2 = b"\x93NUMPY\x02\x00".to_vec();
        let h = "{'descr': '<f4', 'fortran_order': False, 'shape': (8, 8)}\n";
        v2.extend_from_slice(&(h.len() as u32).to_le_bytes());
        v2.extend_from_slice(h.as_bytes());
        v2.extend_from_slice(&npy[128..]);
        assert_eq!(bits(&decode(Path::new("v2"), &v2).unwrap().1), bits(&rays));
    }
}
