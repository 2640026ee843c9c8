//! Debian 12 ships `libshaderc_combined.a` without glslang and SPIRV-Tools inside it, so the
//! `shaderc` crate's static link leaves their symbols undefined. This crate has no code; its only
//! job is to add the missing static libraries (packages `glslang-dev`, `spirv-tools`) to whatever
//! links it — here, `siroh`'s build script.
use std::path::Path;

/// Order matters for static linking: a library must come before the ones it depends on.
const LIBS: &[&str] = &[
    "glslang",
    "MachineIndependent",
    "GenericCodeGen",
    "OSDependent",
    "OGLCompiler",
    "HLSL",
    "SPIRV",
    "SPIRV-Tools-opt",
    "SPIRV-Tools",
    "glslang-default-resource-limits",
];

fn main() {
    println!("cargo:rerun-if-env-changed=SIROH_GLSLANG_LIB_DIR");
    let dirs: Vec<String> = match std::env::var("SIROH_GLSLANG_LIB_DIR") {
        Ok(dir) => vec![dir],
        Err(_) => [
            "/usr/lib/x86_64-linux-gnu",
            "/usr/lib/aarch64-linux-gnu",
            "/usr/lib64",
            "/usr/lib",
            "/usr/local/lib",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect(),
    };
    let found = dirs
        .iter()
        .find(|d| Path::new(d).join("libglslang.a").exists());
    let Some(dir) = found else {
        panic!(
            "libglslang.a not found in {dirs:?}: install `libshaderc-dev glslang-dev` \
             (make test does this), set SIROH_GLSLANG_LIB_DIR, or build with \
             `--no-default-features --features shaderc-from-source`"
        );
    };
    println!("cargo:rustc-link-search=native={dir}");
    for lib in LIBS {
        if Path::new(dir).join(format!("lib{lib}.a")).exists() {
            println!("cargo:rustc-link-lib=static={lib}");
        }
    }
    println!("cargo:rustc-link-lib=dylib=stdc++");
}
