//! `siroh`: a Vulkan compute ray tracer that measures whether a BVH built with the Surface Area
//! Heuristic or with SIROH (Fabianowski, Fowler & Dingliana 2009, scene-interior ray origins) makes
//! rays faster, with GPU timestamps, per-ray agreement checks and accuracy reports.
//!
//! Layers: [`scene`] loads geometry, [`bvh`] builds and flattens trees under interchangeable cost
//! metrics, [`rays`] generates the ray distributions, [`trace`] is the CPU reference traversal,
//! [`gpu`] is the Vulkan runtime the kernels in `glsl/` run on, and [`cli`] is the command line.

// `println!` and `eprintln!` everywhere in this crate (textual scope: every module below) are
// [`out`]'s, which never panic on a closed or full standard output (see its docs). Unit tests
// keep `std`'s, whose output the test harness captures.
#[cfg(not(test))]
macro_rules! println {
    () => {
        $crate::out::line(format_args!(""))
    };
    ($($arg:tt)*) => {
        $crate::out::line(format_args!($($arg)*))
    };
}
#[cfg(not(test))]
macro_rules! eprintln {
    () => {
        $crate::out::eline(format_args!(""))
    };
    ($($arg:tt)*) => {
        $crate::out::eline(format_args!($($arg)*))
    };
}

pub mod accuracy;
pub mod agreement;
pub mod bench;
pub mod bvh;
pub mod cli;
pub mod constants;
pub mod cwbvh;
pub mod fit;
pub mod frame;
pub mod geom;
pub mod gpu;
pub mod layout;
pub mod measures;
pub mod out;
pub mod outfile;
#[cfg(feature = "peers")]
pub mod peers;
pub mod qbvh;
pub mod rays;
pub mod report;
pub mod scene;
pub mod shaders;
pub mod stats;
pub mod text;
pub mod trace;
