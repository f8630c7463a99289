//! `dexctl latency --quick` on the emulated set (`dexctl up`): every
//! available path produces samples, matched on the bus by hw_emu's
//! `emu/probe` (touch-can through a `dexctl teleop` mapper the tool
//! starts, with the mapper's period error beside it; web-can through a
//! `dexctl web` server it starts too); the JSON holds every histogram in a form that deserializes, the plots are
//! written, and an earlier run serves as a baseline. Without a set the
//! tool fails, saying why.

use dex_tests::{EmulatedSet, PrefixGuard, run, unique_prefix};
use serde_json::Value;

/// The figures every run on the emulated set must have samples of.
const FIGURES: [&str; 14] = [
    "shm",
    "shm-raw",
    "command-can",
    "stream-can",
    "sync-state",
    "arm-command",
    "arm-motion",
    "arm-rt",
    "arm-rt-jitter",
    "tactile-halt",
    "touch-can",
    "mapper-period",
    "web-can",
    "wake-up",
];

#[test]
fn latency_quick_measures_every_path_of_the_emulated_set() {
    let set = EmulatedSet::up("latq", "models/worlds/default.toml");
    let dir = tempfile::tempdir().expect("tmp");
    let json = dir.path().join("latency.json");
    let plots = dir.path().join("plots");
    let (st, out, err) = run(
        "dexctl",
        &[
            "latency",
            "--quick",
            "--json",
            json.to_str().expect("utf-8 path"),
            "--plot",
            plots.to_str().expect("utf-8 path"),
        ],
        &set.prefix,
    );
    assert!(st.success(), "dexctl latency --quick failed:\n{out}\n{err}");
    assert!(
        out.contains("touch-can: drove a dexctl teleop mapper this tool started"),
        "touch-can must say which mapper it drove:\n{out}"
    );
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(&json).expect("json written"))
        .expect("valid JSON");
    let mut figures: Vec<Value> = doc["figures"].as_array().expect("figures").clone();
    figures.push(doc["platform"]["wake_up"].clone());
    for name in FIGURES {
        let f = figures
            .iter()
            .find(|f| f["name"] == name)
            .unwrap_or_else(|| panic!("no figure {name} in the JSON:\n{out}"));
        let n = f["samples"].as_u64().unwrap_or(0);
        assert!(n > 0, "figure {name} has no samples:\n{out}\n{err}");
        assert!(
            f["hdr_v2_deflate_base64"]
                .as_str()
                .is_some_and(|s| !s.is_empty()),
            "figure {name} lacks its serialized histogram"
        );
        for ext in ["png", "svg"] {
            let p = plots.join(format!("{name}.{ext}"));
            assert!(p.exists(), "no plot {}", p.display());
        }
    }

    // The run serves as the baseline of the next.
    let (st, out, err) = run(
        "dexctl",
        &[
            "latency",
            "--path",
            "shm",
            "--count",
            "50",
            "--baseline",
            json.to_str().expect("utf-8 path"),
        ],
        &set.prefix,
    );
    assert!(st.success(), "the baseline run failed:\n{out}\n{err}");
    let row = out
        .lines()
        .skip_while(|l| !l.starts_with("compared with"))
        .find(|l| l.starts_with("shm "))
        .unwrap_or_else(|| panic!("no baseline row for shm:\n{out}"));
    assert!(row.contains('×'), "no ratio in {row:?}");
    drop(set);
}

#[test]
fn latency_without_a_set_fails_saying_so() {
    let prefix = unique_prefix("latnone");
    let _guard = PrefixGuard(prefix.clone());
    let (st, out, err) = run(
        "dexctl",
        &["latency", "--quick", "--path", "command-can"],
        &prefix,
    );
    assert!(!st.success(), "latency without a set succeeded:\n{out}");
    assert!(
        err.contains("dexctl up"),
        "the error does not say what to do:\n{err}"
    );
}
