//! Fuzz target `tuio_decoder`: arbitrary bytes as one TUIO datagram into
//! `dex_fuzz::checks::tuio` (see its documentation for what is checked).

#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| dex_fuzz::checks::tuio(data));
