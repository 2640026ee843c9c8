//! BVH construction: top-down split search (full sweep, binned) over interchangeable cost metrics
//! (SAH, SIROH, exact interior), tree statistics, validation and flattening to [`crate::layout`].
//!
//! Builders see boxes only ([`build`]; each primitive is split on its box centre); the metric is a cost function
//! ([`Metric::visit_probability`]) that every split search calls, so every metric works with every
//! split search.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

mod binned;
mod box3;
pub mod epo;
pub mod exact;
mod filter;
mod flatten;
pub mod hybrid;
mod lookahead;
pub mod metric;
mod optimize;
mod pricer;
pub mod rayfield;
mod refine;
mod stats;
mod sweep;
mod topdown;
mod tree;
pub mod treefile;
mod validate;
pub mod wide;

#[cfg(test)]
pub(crate) mod tests;
#[cfg(test)]
pub(crate) mod testutil;

pub use box3::{Box3, MIN_SCENE_THICKNESS_REL};
pub use epo::{epo, epo_flat, Epo};
pub use hybrid::ExactPricing;
pub use metric::{p_exact, p_exact_unexpanded, p_sah, p_siroh, Metric};
pub use optimize::{
    optimize, Effort, OptimizeConfig, OptimizeReport, PassReport, MAX_TREELET_LEAVES,
};
pub use rayfield::{FieldConfig, FieldInfo, RayField, Segment};
pub use refine::refine_leaves;
pub use stats::TreeStats;
pub use topdown::{build, build_triangles, build_unfiltered, build_with_progress};
pub use tree::{Bvh, BvhNode, NodeKind};
pub use wide::{collapse, WideBvh, WideChild, WideKind, WideNode, WideStats, WIDTHS};

/// Which visit probability p(N) the builder minimises (SPEC §2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Heuristic {
    /// Surface Area Heuristic: ray origins outside the scene box.
    Sah,
    /// SIROH (Fabianowski et al. 2009): origins inside the scene box, area-ratio approximation.
    Siroh,
    /// The exact interior-origin visit probability (solid-angle integrals).
    Exact,
    /// The metric fitted to the scene's own rays ([`rayfield`]): needs a [`RayField`] in
    /// [`BuildConfig::rays`].
    Rays,
}

impl Heuristic {
    /// Every metric that needs only the scene box, in a fixed order (the fitted metric
    /// [`Heuristic::Rays`] also needs the scene's rays).
    pub const ALL: [Heuristic; 3] = [Heuristic::Sah, Heuristic::Siroh, Heuristic::Exact];

    /// The lowercase name used on the command line and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            Heuristic::Sah => "sah",
            Heuristic::Siroh => "siroh",
            Heuristic::Exact => "exact",
            Heuristic::Rays => "rays",
        }
    }
}

impl fmt::Display for Heuristic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Heuristic {
    type Err = BvhError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "sah" => Ok(Heuristic::Sah),
            "siroh" => Ok(Heuristic::Siroh),
            "exact" => Ok(Heuristic::Exact),
            "rays" => Ok(Heuristic::Rays),
            _ => Err(BvhError::UnknownHeuristic(s.to_string())),
        }
    }
}

/// Default bin count of [`SplitSearch::Binned`].
pub const DEFAULT_BINS: u32 = 32;

/// How candidate split planes are enumerated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SplitSearch {
    /// Every boundary between centroid-sorted primitives on all three axes.
    Sweep,
    /// `bins` equal-width centroid bins per axis (planes between bins).
    Binned {
        /// Number of bins per axis (2..=256).
        bins: u32,
    },
}

impl SplitSearch {
    /// The name used on the command line and in JSON ("sweep", "binned").
    pub fn name(self) -> &'static str {
        match self {
            SplitSearch::Sweep => "sweep",
            SplitSearch::Binned { .. } => "binned",
        }
    }
}

impl fmt::Display for SplitSearch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for SplitSearch {
    type Err = BvhError;
    /// "sweep", or "binned" (with [`DEFAULT_BINS`] bins).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "sweep" => Ok(SplitSearch::Sweep),
            "binned" => Ok(SplitSearch::Binned { bins: DEFAULT_BINS }),
            _ => Err(BvhError::UnknownSplit(s.to_string())),
        }
    }
}

/// Builder settings. Defaults: SAH, binned with [`DEFAULT_BINS`] bins, `ct = 1`, `ci = 1`,
/// `min_leaf = 1`, `max_leaf = 8`, `max_depth =` [`MAX_DEPTH`].
///
/// In JSON `optimize_effort` is `null` when `optimize` is not set (no effort applies), as every
/// report writes it; `null` or a missing field reads as the default.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(into = "BuildConfigJson")]
pub struct BuildConfig {
    /// Cost metric.
    pub heuristic: Heuristic,
    /// Split search.
    pub split: SplitSearch,
    /// Traversal cost C_T of an inner node (relative units).
    pub ct: f64,
    /// Intersection cost C_I of one primitive (relative units).
    pub ci: f64,
    /// A node with at most this many primitives becomes a leaf without a split search.
    pub min_leaf: u32,
    /// A node with more primitives than this is always split (the best split when it is cheaper
    /// than the leaf, else a median split on the longest centroid axis). Only the depth cap can
    /// leave a bigger leaf, when `max_depth` is too small for the input.
    pub max_leaf: u32,
    /// Deepest allowed node (root = depth 0). Near the cap the builder switches to median splits so
    /// that no node exceeds it; must stay below [`crate::constants::STACK_DEPTH`].
    pub max_depth: u32,
    /// Run the optimizer ([`optimize()`]) on the top-down tree, under the same metric:
    /// treelet restructuring with leaf collapse, and reinsertion.
    #[serde(default)]
    pub optimize: bool,
    /// How hard the optimizer works when `optimize` is set ([`Effort`]).
    #[serde(default, deserialize_with = "effort_or_null")]
    pub optimize_effort: Effort,
    /// The fitted metric's field, required when `heuristic` is [`Heuristic::Rays`] (ignored by
    /// the other metrics). Not serialized: reports write its [`RayField::info`].
    #[serde(skip)]
    pub rays: Option<&'static RayField>,
    /// The exact metric (`heuristic` [`Heuristic::Exact`]), either split search: price every
    /// candidate plane of every node exactly, instead of only where SIROH and the exact metric
    /// could rank the best planes differently (the default; [`Bvh::exact_pricing`] counts them).
    #[serde(default)]
    pub exact_everywhere: bool,
    /// Greedy build with lookahead at this many top levels (0: none): at each node there, the
    /// greedy subtrees of the metric's own proxy and of the closed-form metrics' (SAH, SIROH)
    /// are built and the node takes the split of the cheapest under the metric (not for the
    /// exact metric; see README "Commands" and `lookahead.rs`).
    #[serde(default)]
    pub lookahead: u32,
}

/// [`BuildConfig`] as written: the effort `null` when the optimizer does not run.
#[derive(Serialize)]
struct BuildConfigJson {
    heuristic: Heuristic,
    split: SplitSearch,
    ct: f64,
    ci: f64,
    min_leaf: u32,
    max_leaf: u32,
    max_depth: u32,
    optimize: bool,
    optimize_effort: Option<Effort>,
    exact_everywhere: bool,
    lookahead: u32,
}

impl From<BuildConfig> for BuildConfigJson {
    fn from(c: BuildConfig) -> Self {
        Self {
            heuristic: c.heuristic,
            split: c.split,
            ct: c.ct,
            ci: c.ci,
            min_leaf: c.min_leaf,
            max_leaf: c.max_leaf,
            max_depth: c.max_depth,
            optimize: c.optimize,
            optimize_effort: c.optimize.then_some(c.optimize_effort),
            exact_everywhere: c.exact_everywhere,
            lookahead: c.lookahead,
        }
    }
}

fn effort_or_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Effort, D::Error> {
    Ok(Option::<Effort>::deserialize(d)?.unwrap_or_default())
}

/// The range of the costs C_T (`ct`, which may also be 0) and C_I (`ci`): only their ratio
/// shapes a tree, and within it every cost and count times a cost stays a short finite number
/// (1e308 overflowed the costs to inf; 1e-320 printed as 320 characters).
pub const COST_RANGE: std::ops::RangeInclusive<f64> = 1e-6..=1e6;

/// Default and largest depth cap: the GPU's fixed traversal stack minus a margin of 8 entries.
pub const MAX_DEPTH: u32 = crate::constants::STACK_DEPTH - 8;
const _: () = assert!(MAX_DEPTH >= 16 && MAX_DEPTH + 8 <= crate::constants::STACK_DEPTH);

impl Default for BuildConfig {
    fn default() -> Self {
        Self {
            heuristic: Heuristic::Sah,
            split: SplitSearch::Binned { bins: DEFAULT_BINS },
            ct: 1.0,
            ci: 1.0,
            min_leaf: 1,
            max_leaf: 8,
            max_depth: MAX_DEPTH,
            optimize: false,
            optimize_effort: Effort::Full,
            rays: None,
            exact_everywhere: false,
            lookahead: 0,
        }
    }
}

impl BuildConfig {
    /// Checks every field, naming the first bad one.
    pub fn check(&self) -> Result<(), BvhError> {
        let bad =
            |field: &'static str, value: String| Err(BvhError::InvalidConfig { field, value });
        let (lo, hi) = (COST_RANGE.start(), COST_RANGE.end());
        if !(self.ct.to_bits() == 0 || COST_RANGE.contains(&self.ct)) {
            return bad(
                "ct",
                format!(
                    "{} (C_T is 0 or in [{lo:e}, {hi:e}])",
                    crate::text::compact(self.ct)
                ),
            );
        }
        if !COST_RANGE.contains(&self.ci) {
            return bad(
                "ci",
                format!(
                    "{} (C_I is in [{lo:e}, {hi:e}])",
                    crate::text::compact(self.ci)
                ),
            );
        }
        if self.min_leaf == 0 {
            return bad("min_leaf", format!("{} (at least 1)", self.min_leaf));
        }
        if self.max_leaf < self.min_leaf {
            return bad(
                "max_leaf",
                format!("{} (at least min_leaf = {})", self.max_leaf, self.min_leaf),
            );
        }
        if self.max_depth == 0 || self.max_depth > MAX_DEPTH {
            return bad(
                "max_depth",
                format!("{} (in 1..={MAX_DEPTH})", self.max_depth),
            );
        }
        if let SplitSearch::Binned { bins } = self.split {
            if !(2..=256).contains(&bins) {
                return bad("bins", format!("{bins} (in 2..=256)"));
            }
        }
        if self.lookahead > 0 && self.heuristic == Heuristic::Exact {
            return bad(
                "lookahead",
                format!("{} (sah, siroh and rays only, not exact)", self.lookahead),
            );
        }
        if self.lookahead >= self.max_depth {
            return bad(
                "lookahead",
                format!(
                    "{} (below the depth cap max_depth = {})",
                    self.lookahead, self.max_depth
                ),
            );
        }
        Ok(())
    }
}

/// Errors of the builder and of parsing its names.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BvhError {
    /// No primitives to build over.
    #[error("cannot build a BVH over an empty scene")]
    Empty,
    /// More primitives than a leaf link can address (31 bits).
    #[error("{0} primitives exceed the 2^31 - 1 a leaf link can address")]
    TooMany(usize),
    /// A primitive's box or its centre (the point it is split on) is empty or not finite.
    #[error("primitive {index}: box {bounds} or its centre {centroid} is empty or not finite")]
    BadPrimitive {
        /// Primitive index.
        index: usize,
        /// Its box, as text.
        bounds: String,
        /// Its centroid, as text.
        centroid: String,
    },
    /// A configuration value is out of range.
    #[error("build config: {field} = {value} is out of range")]
    InvalidConfig {
        /// Field name.
        field: &'static str,
        /// Offending value.
        value: String,
    },
    /// Unknown heuristic name.
    #[error("unknown heuristic {0:?} (expected sah, siroh, exact or rays)")]
    UnknownHeuristic(String),
    /// The fitted metric without its field (a programming error of the caller).
    #[error("the fitted metric `rays` needs the scene's ray field (BuildConfig::rays)")]
    NoRayField,
    /// Unknown split-search name.
    #[error("unknown split search {0:?} (expected sweep or binned)")]
    UnknownSplit(String),
}
