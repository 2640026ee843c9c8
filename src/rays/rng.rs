//! A counter-based random number generator: every sample is a pure function of
//! `(seed, index, dimension)`, so any ray can be regenerated alone, in any order, on the CPU or in a
//! shader. The mixing function is the PCG hash of Jarzynski & Olano, "Hash Functions for GPU
//! Rendering" (JCGT 2020), chained over the three inputs:
//!
//! ```text
//! pcg_hash(x):  state = x * 747796405u + 2891336453u
//!               word  = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u
//!               return (word >> 22u) ^ word
//! random_u32(seed, index, dim) = pcg_hash(pcg_hash(pcg_hash(seed) + index) + dim)
//! random_f32(...) = float(random_u32(...) >> 8) * 2^-24        (in [0, 1), 24 exact bits)
//! ```
//!
//! All arithmetic wraps modulo 2^32, as GLSL `uint` does; the GLSL port is those five lines.

/// The PCG hash (Jarzynski & Olano 2020), a 32-bit permutation.
#[inline]
pub fn pcg_hash(x: u32) -> u32 {
    let state = x.wrapping_mul(747_796_405).wrapping_add(2_891_336_453);
    let word = ((state >> ((state >> 28) + 4)) ^ state).wrapping_mul(277_803_737);
    (word >> 22) ^ word
}

/// 32 random bits for sample `dim` of item `index` under `seed`.
#[inline]
pub fn random_u32(seed: u32, index: u32, dim: u32) -> u32 {
    pcg_hash(pcg_hash(pcg_hash(seed).wrapping_add(index)).wrapping_add(dim))
}

/// A uniform number in `[0, 1)` with 24 random bits (exactly representable in `f32`).
#[inline]
pub fn random_f32(seed: u32, index: u32, dim: u32) -> f32 {
    (random_u32(seed, index, dim) >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// A small sequential generator over the same hash, for procedural geometry: the `k`-th draw of
/// stream `seed` is `random_f32(seed, k, 0)`.
#[derive(Clone, Debug)]
pub struct Stream {
    seed: u32,
    counter: u32,
}

impl Stream {
    /// A stream for `seed`.
    pub fn new(seed: u32) -> Self {
        Self { seed, counter: 0 }
    }

    /// Next uniform number in `[0, 1)`.
    pub fn next_f32(&mut self) -> f32 {
        let x = random_f32(self.seed, self.counter, 0);
        self.counter = self.counter.wrapping_add(1);
        x
    }

    /// Next uniform number in `[lo, hi)`.
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.next_f32()
    }
}
