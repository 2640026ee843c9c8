//! Output files that are never left half-written.
//!
//! Every file a command writes goes through [`write_with`]: the content is written to a
//! temporary file beside the target (`.NAME.tmpPID.K`), which is renamed over the target only
//! once complete, so an interrupt, a full disk or a failing encoder leaves the previous file (or
//! none) — never a truncated one — and a failed write removes its temporary file and nothing else
//! (before, a failing EXR write unlinked the target path itself, and `build --out` or `rays
//! --out` interrupted left a cut-off file under the user's name). A symbolic link is written
//! through: the file it points to is replaced and the link kept. A target that exists and is not
//! a regular file (a character device such as `/dev/null` or `/dev/stdout`'s terminal, a named
//! pipe, a socket) is written in place, since it cannot be replaced by a rename.

use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Distinguishes the temporary files of one process.
static NEXT: AtomicU64 = AtomicU64::new(0);

/// Most symbolic links followed from an output path (as the kernel's ELOOP limit).
const MAX_LINKS: usize = 40;

/// `path` with its symbolic links followed to the path they finally name (which need not
/// exist); `path` itself when it is not a link. The file [`write_with`] replaces.
pub fn resolved(path: &Path) -> io::Result<PathBuf> {
    let mut p = path.to_path_buf();
    for _ in 0..MAX_LINKS {
        match std::fs::symlink_metadata(&p) {
            Ok(m) if m.file_type().is_symlink() => {
                let target = std::fs::read_link(&p)?;
                p = if target.is_absolute() {
                    target
                } else {
                    p.parent().unwrap_or(Path::new("")).join(target)
                };
            }
            _ => return Ok(p),
        }
    }
    Err(io::Error::other(format!(
        "more than {MAX_LINKS} symbolic links"
    )))
}

/// Whether `path` exists and is something other than a regular file or a directory.
pub fn is_special(path: &Path) -> bool {
    std::fs::metadata(path).is_ok_and(|m| !m.is_file() && !m.is_dir())
}

/// Writes the output `path` through `write`, which is given the path to write to (a temporary
/// file, or the target itself when that is a device or a pipe; see the module docs). Missing
/// folders on the way are created. The error is `write`'s or the file system's; callers name
/// `path` (the user's name for the file) in their message.
pub fn write_with(path: &Path, write: impl FnOnce(&Path) -> io::Result<()>) -> io::Result<()> {
    // Asked of the path itself (`metadata` follows every link, `/proc`'s `pipe:[N]` ones too).
    if is_special(path) {
        return write(path);
    }
    let target = resolved(path)?;
    if let Some(dir) = target.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let name = target
        .file_name()
        .ok_or_else(|| io::Error::other("not a file name"))?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(
        ".tmp{}.{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    ));
    let tmp = target.with_file_name(tmp_name);
    if let Err(e) = write(&tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, &target).inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })
}

/// Writes `bytes` to the output `path` ([`write_with`]).
pub fn write_bytes(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_with(path, |p| std::fs::write(p, bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("siroh-outfile-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn names(d: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    /// A write that fails half-way keeps the previous file whole and leaves no temporary file;
    /// a good one replaces it; folders on the way are made.
    #[test]
    fn a_failed_write_keeps_the_old_file_and_leaves_nothing_else() {
        let d = dir("fail");
        let p = d.join("out.txt");
        write_bytes(&p, b"old").unwrap();
        let e = write_with(&p, |tmp| {
            std::fs::write(tmp, b"half").unwrap();
            Err(io::Error::other("disk full"))
        })
        .unwrap_err();
        assert_eq!(e.to_string(), "disk full");
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert_eq!(names(&d), ["out.txt"]);
        write_bytes(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        let deep = d.join("a/b/c.txt");
        write_bytes(&deep, b"x").unwrap();
        assert_eq!(std::fs::read(&deep).unwrap(), b"x");
    }

    /// A symbolic link is written through (its target replaced, the link kept), also when the
    /// link is relative and its target does not exist yet.
    #[cfg(unix)]
    #[test]
    fn a_symbolic_link_is_written_through() {
        let d = dir("link");
        let target = d.join("real.json");
        std::fs::write(&target, b"old").unwrap();
        let link = d.join("link.json");
        std::os::unix::fs::symlink("real.json", &link).unwrap();
        write_bytes(&link, b"new").unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read(&target).unwrap(), b"new");
        let dangling = d.join("dangling.json");
        std::os::unix::fs::symlink("sub/later.json", &dangling).unwrap();
        write_bytes(&dangling, b"made").unwrap();
        assert_eq!(std::fs::read(d.join("sub/later.json")).unwrap(), b"made");
        assert_eq!(
            names(&d),
            ["dangling.json", "link.json", "real.json", "sub"]
        );
    }

    /// A device is written in place, not replaced by a regular file.
    #[cfg(unix)]
    #[test]
    fn a_device_is_written_in_place() {
        let null = Path::new("/dev/null");
        if !null.exists() {
            return;
        }
        assert!(is_special(null));
        write_bytes(null, b"x").unwrap();
        assert!(is_special(null));
        let full = Path::new("/dev/full");
        if full.exists() {
            assert!(write_bytes(full, b"x").is_err());
            assert!(is_special(full), "/dev/full is still the device");
        }
    }
}
