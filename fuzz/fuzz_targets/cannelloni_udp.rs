//! Fuzz target `cannelloni_udp`: arbitrary bytes into `dex_fuzz::checks::cannelloni_udp`
//! (see its documentation for what is checked).

#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| dex_fuzz::checks::cannelloni_udp(data));
