//! Fuzz target `val2_lines`: arbitrary bytes into `dex_fuzz::checks::val2_lines`
//! (see its documentation for what is checked).

#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| dex_fuzz::checks::val2_lines(data));
