//! `--width` (issue 18): the tree layouts a command can trace. `2` is the binary tree; `4` and `8`
//! the tree collapsed to uncompressed 4- and 8-wide nodes (`glsl/trace_wide.comp`); `8c` the tree
//! collapsed to 8 wide with leaves of ≤ 3 triangles and laid out as compressed 80-byte nodes
//! ([`crate::cwbvh`], `glsl/trace_cwbvh.comp`).

use std::fmt;

use serde::Serialize;

use super::common::BoxError;
use crate::bvh::{self, BuildConfig, Bvh, Heuristic, WideBvh};
use crate::cwbvh::{compressed_config, CwBvh, CwStats};
use crate::geom::{Aabb, Ray, Triangle};
use crate::gpu::trace::Query;
use crate::gpu::wide::{DeviceWideTree, WideVariant};
use crate::gpu::Gpu;
use crate::trace::cwbvh::trace_cw_all_with;
use crate::trace::wide::{trace_wide_all_with, FlatWide, WideTrace};
use crate::trace::TriTest;

/// A tree layout named by `--width`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Width {
    /// The binary tree (`2`).
    #[default]
    Binary,
    /// Uncompressed 4-wide nodes (`4`).
    W4,
    /// Uncompressed 8-wide nodes (`8`).
    W8,
    /// Compressed 8-wide nodes (`8c`).
    Cw8,
}

/// What `--width` accepts, for error messages.
pub const WIDTH_CHOICES: &str = "a width is 2, 4, 8 or 8c (compressed 8-wide)";

impl Width {
    /// Every layout, narrowest first.
    pub const ALL: [Width; 4] = [Width::Binary, Width::W4, Width::W8, Width::Cw8];

    /// Parse one `--width` value; the error is the one line the user sees.
    pub fn parse(s: &str) -> Result<Width, String> {
        match s.trim() {
            "2" => Ok(Width::Binary),
            "4" => Ok(Width::W4),
            "8" => Ok(Width::W8),
            "8c" | "8C" => Ok(Width::Cw8),
            other => Err(format!("--width {other}: {WIDTH_CHOICES}")),
        }
    }

    /// Parse a list (each item already split on commas by clap).
    pub fn parse_list(items: &[String]) -> Result<Vec<Width>, String> {
        let list: Vec<Width> = items
            .iter()
            .map(|s| Width::parse(s))
            .collect::<Result<_, _>>()?;
        crate::cli::common::no_duplicates("--width", &list).map_err(|e| e.to_string())?;
        Ok(list)
    }

    /// Children per node.
    pub fn children(self) -> u32 {
        match self {
            Width::Binary => 2,
            Width::W4 => 4,
            Width::W8 | Width::Cw8 => 8,
        }
    }

    /// True for the compressed layout.
    pub fn compressed(self) -> bool {
        self == Width::Cw8
    }

    /// The wide kernel variant tracing this layout (not [`Width::Binary`]): `query`, with or
    /// without counters.
    pub fn variant(self, query: Query, counters: bool) -> WideVariant {
        WideVariant {
            width: self.children(),
            query,
            counters,
            compressed: self.compressed(),
        }
    }
}

impl fmt::Display for Width {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Width::Cw8 => write!(f, "8c"),
            w => write!(f, "{}", w.children()),
        }
    }
}

impl Serialize for Width {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> serde::Deserialize<'de> for Width {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        Width::parse(&s).map_err(serde::de::Error::custom)
    }
}

/// A wide tree ready to trace: the collapse and its traversal layout.
pub enum WideTree {
    /// Uncompressed (4 or 8).
    Plain(WideBvh, FlatWide),
    /// Compressed 8-wide.
    Compressed(WideBvh, CwBvh),
}

impl WideTree {
    /// Collapse `tree` to `width` (not [`Width::Binary`]) under `cfg` and lay it out, both
    /// validated; errors name the scene and tree. The collapse runs over `tree` with its leaves
    /// refined to one primitive each ([`bvh::refine_leaves`]), so that the collapse chooses the
    /// wide tree's leaves.
    pub fn build(
        what: &str,
        tree: &Bvh,
        cfg: &BuildConfig,
        boxes: &[Aabb],
        triangles: &[Triangle],
        width: Width,
    ) -> Result<WideTree, BoxError> {
        let c = if width.compressed() {
            compressed_config(cfg)
        } else {
            *cfg
        };
        if width == Width::Binary {
            return Err(format!("{what}: width 2 is the binary tree, not a wide one").into());
        }
        let refined = bvh::refine_leaves(tree, boxes, &c);
        let wide = bvh::collapse(&refined, width.children(), &c)?;
        wide.validate(boxes)
            .map_err(|e| format!("{what}: the {width}-wide tree is invalid: {e}"))?;
        Ok(if width.compressed() {
            let cw = CwBvh::new(&wide, triangles)
                .map_err(|e| format!("{what}: cannot compress the 8-wide tree: {e}"))?;
            cw.validate()
                .map_err(|e| format!("{what}: the compressed tree is invalid: {e}"))?;
            WideTree::Compressed(wide, cw)
        } else {
            let fw = FlatWide::new(&wide, triangles);
            WideTree::Plain(wide, fw)
        })
    }

    /// The collapsed tree.
    pub fn wide(&self) -> &WideBvh {
        match self {
            WideTree::Plain(w, _) | WideTree::Compressed(w, _) => w,
        }
    }

    /// Its layout.
    pub fn width(&self) -> Width {
        match self {
            WideTree::Plain(w, _) if w.width == 4 => Width::W4,
            WideTree::Plain(..) => Width::W8,
            WideTree::Compressed(..) => Width::Cw8,
        }
    }

    /// The CPU reference over every ray (closest or any hit).
    pub fn trace_all(&self, rays: &[Ray], any_hit: bool) -> Vec<WideTrace> {
        self.trace_all_with(rays, any_hit, TriTest::WatertightFp64)
    }

    /// [`WideTree::trace_all`] with the triangle test `test` (the reference of the wide kernel
    /// built without the f64 fallback: [`TriTest::Watertight`]).
    pub fn trace_all_with(&self, rays: &[Ray], any_hit: bool, test: TriTest) -> Vec<WideTrace> {
        match self {
            WideTree::Plain(_, f) => trace_wide_all_with(f, rays, any_hit, test),
            WideTree::Compressed(_, c) => trace_cw_all_with(c, rays, any_hit, test),
        }
    }

    /// Upload to the device.
    pub fn upload(&self, gpu: &Gpu, name: &str) -> Result<DeviceWideTree, BoxError> {
        Ok(match self {
            WideTree::Plain(_, f) => DeviceWideTree::upload(gpu, name, f)?,
            WideTree::Compressed(_, c) => DeviceWideTree::upload_compressed(gpu, name, c)?,
        })
    }

    /// Node bytes per triangle of the layout traced (32 bytes per uncompressed child slot, 80
    /// per compressed node).
    pub fn node_bytes_per_triangle(&self) -> f64 {
        match self {
            WideTree::Plain(w, _) => w.stats(false).node_bytes_per_triangle,
            WideTree::Compressed(_, c) => c.node_bytes_per_triangle(),
        }
    }

    /// The cost under `h` of the layout traced: the collapse's, or for the compressed layout its
    /// own ([`CwBvh::cost`]: decoded boxes, the split leaves' extra nodes included).
    pub fn cost(&self, h: Heuristic, ct: f64, ci: f64) -> f64 {
        match self {
            WideTree::Plain(w, _) => w.cost(h, ct, ci),
            WideTree::Compressed(_, c) => c.cost(h, ct, ci),
        }
    }

    /// The compressed layout's statistics (None for an uncompressed tree), priced under the
    /// exact metric when `exact`.
    pub fn compressed_stats(&self, exact: bool) -> Option<CwStats> {
        match self {
            WideTree::Plain(..) => None,
            WideTree::Compressed(w, c) => Some(c.stats(w.config.ct, w.config.ci, exact)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn widths_parse_print_and_refuse_others() {
        for w in Width::ALL {
            assert_eq!(Width::parse(&w.to_string()), Ok(w));
        }
        assert_eq!(Width::parse("8C"), Ok(Width::Cw8));
        for bad in ["3", "16", "", "4c", "8cc", "-8"] {
            let e = Width::parse(bad).unwrap_err();
            assert!(e.starts_with(&format!("--width {bad}:")), "{e}");
            assert!(!e.contains('\n'));
        }
        assert_eq!(
            serde_json::to_string(&Width::Cw8).unwrap(),
            "\"8c\"".to_string()
        );
        for w in Width::ALL {
            let back: Width = serde_json::from_str(&serde_json::to_string(&w).unwrap()).unwrap();
            assert_eq!(back, w);
        }
        assert!(serde_json::from_str::<Width>("\"3\"").is_err());
        let v = Width::Cw8.variant(Query::Any, true);
        assert_eq!((v.width, v.compressed, v.counters), (8, true, true));
    }
}
