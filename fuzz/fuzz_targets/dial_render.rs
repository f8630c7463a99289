//! Fuzz target `dial_render`: arbitrary bytes into `dex_fuzz::checks::dial_render`
//! (see its documentation for what is checked).

#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| dex_fuzz::checks::dial_render(data));
