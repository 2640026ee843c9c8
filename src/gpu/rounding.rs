//! Does this device round division like the CPU? The traversal kernels divide (`1/dir` for the slab
//! test, `dir[kx]/dir[kz]` and `1/dir[kz]` for the watertight shear, `1/det`), and Vulkan allows
//! 2.5 ULP of error there, while the CPU reference divides correctly rounded. Where the two differ,
//! a slab distance or an edge function can land on the other side of a comparison, and a ray may
//! visit other nodes in another order: its counters differ although both traversals are correct.
//! `siroh validate` runs this probe first and demands bit-identical counters only where every
//! probed division matched (README, "What validate demands").

use ash::vk;

use super::{Gpu, Result};
use crate::rays::rng::random_u32;

/// Pairs probed: every binade of the directions and determinants the kernels see, twice over.
pub const PROBE_PAIRS: u32 = 1 << 16;

/// The probe's outcome.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct DivisionProbe {
    /// Pairs `(a, b)` probed.
    pub pairs: u32,
    /// `1/b` differing from the correctly rounded result.
    pub reciprocal_differences: u32,
    /// `a/b` differing from the correctly rounded result.
    pub quotient_differences: u32,
}

impl DivisionProbe {
    /// Every probed division was correctly rounded.
    pub fn exact(&self) -> bool {
        self.reciprocal_differences == 0 && self.quotient_differences == 0
    }
}

/// The probed pairs: `a` and `b` with random signs and mantissas, exponents uniform over
/// 2^-40 … 2^40 (unit-direction components, their ratios and determinants), plus ±1, powers of two
/// and values next to them.
pub fn probe_pairs() -> Vec<[f32; 2]> {
    let value = |i: u32, dim: u32| {
        let bits = random_u32(0x5EED, i, dim);
        let exponent = 127 - 40 + (random_u32(0x5EED, i, dim + 2) % 81);
        f32::from_bits((bits & 0x8000_0000) | (exponent << 23) | (bits & 0x007F_FFFF))
    };
    let mut pairs: Vec<[f32; 2]> = (0..PROBE_PAIRS)
        .map(|i| [value(i, 0), value(i, 1)])
        .collect();
    for (k, b) in [
        1.0f32,
        -1.0,
        2.0,
        0.5,
        3.0,
        1.0 + f32::EPSILON,
        1.0 - f32::EPSILON / 2.0,
    ]
    .into_iter()
    .enumerate()
    {
        pairs[k] = [1.0, b];
    }
    pairs
}

/// Run the probe on `gpu`.
pub fn probe_division(gpu: &Gpu) -> Result<DivisionProbe> {
    let pairs = probe_pairs();
    let n = pairs.len() as u32;
    let kernel = gpu.kernel("division", "base", 2, 4)?;
    let input = gpu.upload(
        "division probe pairs",
        &pairs,
        vk::BufferUsageFlags::STORAGE_BUFFER,
    )?;
    let output = gpu.buffer(
        "division probe results",
        n as u64 * 8,
        vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_SRC,
        gpu_allocator::MemoryLocation::GpuOnly,
    )?;
    let set = kernel.bind(&[&input, &output])?;
    gpu.run("division probe", |r| {
        r.dispatch(
            &kernel,
            &set,
            bytemuck::bytes_of(&n),
            [n.div_ceil(crate::constants::WORKGROUP_SIZE), 1, 1],
        );
        Ok(())
    })?;
    let got: Vec<[f32; 2]> = gpu.download(&output, pairs.len())?;
    let mut out = DivisionProbe {
        pairs: n,
        reciprocal_differences: 0,
        quotient_differences: 0,
    };
    for (&[a, b], &[r, q]) in pairs.iter().zip(&got) {
        out.reciprocal_differences += u32::from(r.to_bits() != (1.0 / b).to_bits());
        out.quotient_differences += u32::from(q.to_bits() != (a / b).to_bits());
    }
    Ok(out)
}
