//! The fuzz targets' checks (`fuzz/src/checks.rs`) on stable: each over the
//! committed seeds (`fuzz/seeds/<target>/`) and as a bounded proptest of
//! arbitrary bytes. `cargo fuzz run` does the same with libFuzzer on
//! nightly, for millions of inputs (see fuzz/README.md).

#[path = "../../fuzz/src/checks.rs"]
#[allow(dead_code, clippy::unwrap_used)]
mod checks;

use proptest::prelude::*;

fn corpus(target: &str, check: fn(&[u8])) {
    let dir = dex_tests::project_path(&format!("fuzz/seeds/{target}"));
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let path = entry.expect("corpus entry").path();
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        check(&bytes);
        n += 1;
    }
    assert!(n > 0, "no corpus files in {}", dir.display());
}

macro_rules! target {
    ($name:ident, $dir:literal, $check:path, $max:expr) => {
        mod $name {
            use super::*;

            #[test]
            fn committed_corpus_passes() {
                corpus($dir, $check);
            }

            proptest! {
                #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]
                #[test]
                fn arbitrary_bytes_pass(data in proptest::collection::vec(any::<u8>(), 0..$max)) {
                    $check(&data);
                }
            }
        }
    };
}

target!(dial_parser, "dial_parser", checks::dial, 2048);
target!(dial_render, "dial_parser", checks::dial_render, 2048);
target!(tactile_decoder, "tactile_decoder", checks::tactile, 4096);
target!(manifest, "manifest", checks::manifest, 2048);
target!(val2_lines, "val2_lines", checks::val2_lines, 1024);
target!(alter_packets, "alter_packets", checks::alter_packets, 512);
target!(
    puma_controller,
    "puma_controller",
    checks::puma_controller,
    512
);
target!(
    cannelloni_records,
    "cannelloni_records",
    checks::cannelloni_records,
    1024
);
target!(
    cannelloni_udp,
    "cannelloni_udp",
    checks::cannelloni_udp,
    1024
);
target!(
    cannelloni_tcp,
    "cannelloni_tcp",
    checks::cannelloni_tcp,
    1024
);
target!(tuio_decoder, "tuio_decoder", checks::tuio, 1024);
