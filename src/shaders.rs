//! The SPIR-V of every kernel in `glsl/`, compiled by `build.rs` and embedded in the binary.

include!(concat!(env!("OUT_DIR"), "/shaders.rs"));

/// The SPIR-V bytes of `kernel` (file stem in `glsl/`) in `variant` (`"base"` or a `// @variant`).
pub fn spirv(kernel: &str, variant: &str) -> Option<&'static [u8]> {
    SPIRV
        .iter()
        .find(|(k, v, _)| *k == kernel && *v == variant)
        .map(|(_, _, b)| *b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_module_is_spirv() {
        assert!(!SPIRV.is_empty());
        for (k, v, bytes) in SPIRV {
            assert_eq!(bytes.len() % 4, 0, "{k}/{v}");
            assert_eq!(
                &bytes[..4],
                &0x0723_0203u32.to_le_bytes(),
                "{k}/{v}: SPIR-V magic"
            );
        }
    }
}
