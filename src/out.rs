//! Standard output and standard error for the command line, without panics.
//!
//! `std`'s `println!` panics when the write fails: `siroh build … | head -1` (a broken pipe) or
//! `> /dev/full` ended with exit 101, and a command that prints before writing its files (render:
//! the frame's summary, then the EXR and PNG) lost them. Inside this crate `println!` and
//! `eprintln!` are this module's (the macros at the top of `lib.rs`; unit tests keep `std`'s,
//! whose output the test harness captures): a failed write to standard output is remembered and
//! every later one skipped, so the command finishes its work and its files; the binary then
//! exits quietly on a broken pipe (the reader has gone, as `head` does) and with one error line
//! and exit 1 on any other failure ([`stdout_failure`]). A failed write to standard error is
//! ignored (there is nowhere left to report it).

use std::fmt;
use std::io::{self, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

/// Set after the first failed write to standard output.
static STDOUT_FAILED: AtomicBool = AtomicBool::new(false);
/// That failure, unless it was a broken pipe.
static STDOUT_ERROR: Mutex<Option<String>> = Mutex::new(None);

/// Writes `args` and a newline to standard output (see the module docs).
pub fn line(args: fmt::Arguments<'_>) {
    if STDOUT_FAILED.load(Ordering::Relaxed) {
        return;
    }
    let mut o = io::stdout().lock();
    if let Err(e) = o.write_fmt(args).and_then(|()| o.write_all(b"\n")) {
        record(e);
    }
}

/// Writes `args` and a newline to standard error, ignoring a failure.
pub fn eline(args: fmt::Arguments<'_>) {
    let mut o = io::stderr().lock();
    let _ = o.write_fmt(args).and_then(|()| o.write_all(b"\n"));
}

/// Flushes standard output (its last lines may still be buffered), recording a failure.
pub fn flush() {
    if STDOUT_FAILED.load(Ordering::Relaxed) {
        return;
    }
    if let Err(e) = io::stdout().lock().flush() {
        record(e);
    }
}

fn record(e: io::Error) {
    if !STDOUT_FAILED.swap(true, Ordering::Relaxed) && e.kind() != io::ErrorKind::BrokenPipe {
        if let Ok(mut slot) = STDOUT_ERROR.lock() {
            *slot = Some(e.to_string());
        }
    }
}

/// After [`flush`]: the first failure to write standard output other than a broken pipe, as
/// one line (`None`: every write succeeded, or the reader went away).
pub fn stdout_failure() -> Option<String> {
    STDOUT_ERROR.lock().ok().and_then(|s| s.clone())
}
