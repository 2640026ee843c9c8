//! Shared GPU test harness: every GPU test opens its device with the Khronos validation layer
//! (synchronization validation on) and fails if the debug messenger saw any error or warning,
//! including messages emitted while the device and instance are destroyed and allocator leaks.
#![allow(dead_code)]

use siroh::gpu::{Gpu, GpuOptions};

/// The device tests run on: `$SIROH_DEVICE` (index or name substring), else the default choice.
pub fn options(gpu_assisted: bool) -> GpuOptions {
    GpuOptions {
        validation: true,
        gpu_assisted,
        device: std::env::var("SIROH_DEVICE").ok(),
        ..Default::default()
    }
}

/// Run `f` on a validated GPU, drop it, then assert that no validation message was recorded.
pub fn validated<R>(f: impl FnOnce(&Gpu) -> R) -> R {
    validated_with(options(false), f)
}

/// As [`validated`], with explicit options.
pub fn validated_with<R>(opts: GpuOptions, f: impl FnOnce(&Gpu) -> R) -> R {
    let gpu = Gpu::new(&opts).unwrap_or_else(|e| panic!("opening the GPU with validation: {e}"));
    assert!(gpu.validation(), "validation layer not active");
    let log = gpu.log();
    let r = f(&gpu);
    drop(gpu);
    let failures = log.failures();
    assert!(
        failures.is_empty(),
        "{} validation message(s):\n{}",
        failures.len(),
        failures
            .iter()
            .map(|m| m.to_string())
            .collect::<Vec<_>>()
            .join("\n")
    );
    r
}

/// Assert that a command failed with exactly one non-empty stderr line containing `expect`.
pub fn one_line_error(out: &std::process::Output, expect: &str) {
    assert!(!out.status.success(), "the command succeeded");
    let stderr = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<_> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected one error line, got:\n{stderr}");
    assert!(
        lines[0].starts_with("error: ") && lines[0].contains(expect),
        "{stderr}"
    );
}

/// Deterministic pseudo-random numbers for test scenes and rays (a 64-bit LCG).
pub struct Lcg(pub u64);

impl Lcg {
    /// Uniform in [0, 1).
    pub fn f(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32) / (1u64 << 24) as f32
    }

    /// Uniform in the unit cube.
    pub fn v(&mut self) -> glam::Vec3 {
        glam::Vec3::new(self.f(), self.f(), self.f())
    }

    /// Uniform unit direction (rejection sampling in the ball).
    pub fn dir(&mut self) -> glam::Vec3 {
        loop {
            let d = self.v() * 2.0 - 1.0;
            if d.length_squared() > 1e-4 && d.length_squared() <= 1.0 {
                return d.normalize();
            }
        }
    }
}

/// Whether `gpu` divides like the CPU (`siroh::gpu::rounding::probe_division`), probed once per
/// test process (every test of a process opens the same device).
pub fn division_exact(gpu: &Gpu) -> bool {
    static EXACT: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *EXACT.get_or_init(|| siroh::gpu::rounding::probe_division(gpu).unwrap().exact())
}

/// How a GPU test compares the kernel's hits with the CPU reference's. Where every probed division
/// of the device was correctly rounded (`siroh::gpu::rounding::probe_division`; lavapipe), the
/// same primitive and t bit for bit (any hit: the same hit/miss). Elsewhere (Vulkan allows 2.5
/// ULP of division error, and NVIDIA's compiler divides by a reciprocal) t may differ by a few
/// ULP and, where a slab or an edge test falls on the other side of a comparison, a ray may hit a
/// neighbouring triangle: each ray must then agree within `siroh::agreement::DEFAULT_REL_TOL`
/// (same primitive, or an equal-t tie), and the rays that do not are allowed on at most the
/// fraction of rays `siroh validate` allows for differing counters, checked by
/// [`HitCheck::finish`].
pub struct HitCheck {
    exact: bool,
    rays: usize,
    off: Vec<String>,
}

impl HitCheck {
    /// A check for a device whose division probe was `exact`.
    pub fn new(exact: bool) -> Self {
        Self {
            exact,
            rays: 0,
            off: Vec::new(),
        }
    }

    /// The check for `gpu` ([`division_exact`]).
    pub fn of(gpu: &Gpu) -> Self {
        Self::new(division_exact(gpu))
    }

    /// Whether the device divides like the CPU (hits and counters must then match exactly).
    pub fn exact(&self) -> bool {
        self.exact
    }

    /// One closest hit: `gpu` against `cpu`.
    pub fn closest(
        &mut self,
        gpu: &siroh::layout::GpuHit,
        cpu: &siroh::layout::GpuHit,
        what: impl FnOnce() -> String,
    ) {
        self.rays += 1;
        if self.exact {
            assert_eq!(
                (gpu.prim_id, gpu.t.to_bits()),
                (cpu.prim_id, cpu.t.to_bits()),
                "{}",
                what()
            );
        } else if siroh::agreement::verdict(gpu, cpu, siroh::agreement::DEFAULT_REL_TOL)
            == siroh::agreement::Verdict::Mismatch
        {
            self.off
                .push(format!("{}: GPU {gpu:?}, CPU {cpu:?}", what()));
        }
    }

    /// One any-hit answer: whether the GPU and the CPU found a hit.
    pub fn any(&mut self, gpu_hit: bool, cpu_hit: bool, what: impl FnOnce() -> String) {
        self.rays += 1;
        if self.exact {
            assert_eq!(gpu_hit, cpu_hit, "{}", what());
        } else if gpu_hit != cpu_hit {
            self.off
                .push(format!("{}: GPU hit {gpu_hit}, CPU hit {cpu_hit}", what()));
        }
    }

    /// Asserts that the rays outside the tolerance are few enough (none where the device divides
    /// exactly: those failed at once).
    pub fn finish(self, what: &str) {
        let allowed = (siroh::cli::validate::COUNTER_MAX_DIFF_FRACTION * self.rays as f64) as usize;
        assert!(
            self.off.len() <= allowed,
            "{what}: {} of {} rays differ from the CPU beyond the tolerance ({allowed} allowed on this device, whose division is not correctly rounded); first: {:?}",
            self.off.len(),
            self.rays,
            &self.off[..self.off.len().min(5)]
        );
    }
}
