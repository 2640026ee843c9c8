//! `siroh`: a Vulkan compute ray tracer that measures whether a BVH built with the Surface Area
//! Heuristic or with SIROH (Fabianowski, Fowler & Dingliana 2009, scene-interior ray origins) makes
//! rays faster, with GPU timestamps, per-ray agreement checks and accuracy reports.
//!
//! Layers: [`scene`] loads geometry, [`bvh`] builds and flattens trees under interchangeable cost
//! metrics, [`rays`] generates the ray distributions, [`trace`] is the CPU reference traversal,
//! [`gpu`] is the Vulkan runtime the kernels in `glsl/` run on, and [`cli`] is the command line.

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
#[cfg(feature = "peers")]
pub mod peers;
pub mod rays;
pub mod report;
pub mod scene;
pub mod shaders;
pub mod stats;
pub mod trace;
