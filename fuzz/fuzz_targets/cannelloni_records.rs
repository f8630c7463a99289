//! Fuzz target `cannelloni_records`: arbitrary bytes into `dex_fuzz::checks::cannelloni_records`
//! (see its documentation for what is checked).

#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| dex_fuzz::checks::cannelloni_records(data));
