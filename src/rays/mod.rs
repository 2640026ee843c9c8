//! Ray distributions of SPEC §3, deterministic from a seed.
