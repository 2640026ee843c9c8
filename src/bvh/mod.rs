//! BVH construction: top-down split search (full sweep, binned) over interchangeable cost metrics
//! (SAH, SIROH, exact interior), tree statistics, validation and flattening to [`crate::layout`].
