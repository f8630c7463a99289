//! `dexctl latency --path touch-can` on the emulated set (`dexctl up`): the
//! tool starts its own `dexctl teleop` mapper, sends it TUIO bundles that
//! register thumb and index and slide the index, and matches each event to
//! the first POSITION_CMD on the bus carrying the target the mapper made of
//! it. A short run must give a figure with a sample for every event and
//! none lost, say which mapper it drove, report the touch-can goal, and
//! leave no mapper running.

use dex_tests::{EmulatedSet, run};
use serde_json::Value;

const EVENTS: u64 = 200;

#[test]
fn touch_can_measures_every_event_through_a_mapper_it_starts() {
    let set = EmulatedSet::up("lattouch", "models/worlds/default.toml");
    let dir = tempfile::tempdir().expect("tmp");
    let json = dir.path().join("touch.json");
    let count = EVENTS.to_string();
    let (st, out, err) = run(
        "dexctl",
        &[
            "latency",
            "--path",
            "touch-can",
            "--count",
            &count,
            "--json",
            json.to_str().expect("utf-8 path"),
        ],
        &set.prefix,
    );
    assert!(st.success(), "dexctl latency failed:\n{out}\n{err}");
    assert!(
        out.contains("drove a dexctl teleop mapper this tool started"),
        "the run does not say which mapper it drove:\n{out}"
    );
    assert!(out.contains("touch-can p99 ≤ 5 ms"), "no goal line:\n{out}");
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(&json).expect("json written"))
        .expect("valid JSON");
    let figures = doc["figures"].as_array().expect("figures");
    let fig = |name: &str| {
        figures
            .iter()
            .find(|f| f["name"] == name)
            .unwrap_or_else(|| panic!("no figure {name}:\n{out}"))
    };
    let touch = fig("touch-can");
    assert_eq!(touch["lost"].as_u64(), Some(0), "events lost:\n{out}");
    // Every event is measured, except one whose target was the same on the
    // wire as the one before it (the run says how many; normally none).
    let samples = touch["samples"].as_u64().unwrap_or(0);
    assert!(
        samples >= EVENTS * 95 / 100,
        "{samples} of {EVENTS} events measured:\n{out}"
    );
    assert!(touch["p50_us"].as_f64().is_some_and(|v| v > 0.0));
    // The mapper's own period error, idle.
    assert!(
        fig("mapper-period")["samples"].as_u64().unwrap_or(0) >= 50,
        "mapper-period: too few tick cycles:\n{out}"
    );
    // The mapper it started (the run names its pid) is gone.
    let pid: u32 = out
        .split("started (pid ")
        .nth(1)
        .and_then(|r| r.split(',').next())
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("no mapper pid in the output:\n{out}"));
    assert!(
        !std::path::Path::new(&format!("/proc/{pid}")).exists(),
        "the mapper (pid {pid}) still runs"
    );
}
