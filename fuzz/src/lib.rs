//! The fuzz targets' bodies, shared with the stable proptests of
//! `tests/tests/fuzz_inputs.rs` (see `checks`).

pub mod checks;
