//! Link-only crate: see `build.rs`. Referenced from `siroh`'s build script so its libraries link.
#![no_std]
