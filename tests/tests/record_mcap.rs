//! `dexctl record` and `dexctl up --record` on the emulated set, read back
//! by an independent MCAP reader (the PyPI `mcap` package): the file is
//! finalized (summary and footer), every service is a channel with JSON
//! messages and a JSON Schema (`jsonschema`) named after its shm type whose
//! properties are the sample's keys, the message counts are the ones the
//! recorder reported and `hand/state` comes at ≈ 250 per second, and each
//! channel's times run forward. Bad arguments are refused clearly.
//!
//! Without python3's `mcap` module the reading tests print SKIPPED, unless
//! `DEX_REQUIRE_PYTHON_MCAP=1` (or `CI`) is set, as `.ci/run` does: then
//! they fail.

use std::path::Path;
use std::time::Duration;

use dex_tests::{
    EmulatedSet, PrefixGuard, Proc, SET_AND_SUPERVISOR, project_path, python_modules, run,
    skip_unless_required, unique_prefix, wait_healthy,
};
use serde_json::Value;

const REQUIRE: &str = "DEX_REQUIRE_PYTHON_MCAP";

/// Reads `path` with the PyPI reader: per topic its channel, schema,
/// message count, whether its log times never go back, whether
/// publish_time = log_time, and whether the first message's keys are its
/// schema's properties; the summary's per-channel counts.
const READER: &str = r#"
import json, sys
from mcap.reader import make_reader
out = {"channels": {}, "count": {}, "forward": {}, "same_times": {}, "keys_ok": {}, "first": {}, "last": {}}
with open(sys.argv[1], "rb") as f:
    r = make_reader(f)
    summary = r.get_summary()
    if summary is None:
        sys.exit("no summary section: the file was not finalized")
    props = {}
    for ch in summary.channels.values():
        sc = summary.schemas[ch.schema_id]
        schema = json.loads(sc.data)
        props[ch.topic] = set(schema.get("properties", {}).keys())
        out["channels"][ch.topic] = {
            "message_encoding": ch.message_encoding,
            "schema_name": sc.name,
            "schema_encoding": sc.encoding,
            "schema_type": schema.get("type"),
        }
    out["stats"] = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
    for schema, ch, m in r.iter_messages(log_time_order=False):
        t = ch.topic
        out["count"][t] = out["count"].get(t, 0) + 1
        if t in out["last"] and m.log_time < out["last"][t]:
            out["forward"][t] = False
        out["forward"].setdefault(t, True)
        if m.publish_time != m.log_time:
            out["same_times"][t] = False
        out["same_times"].setdefault(t, True)
        if t not in out["keys_ok"]:
            sample = json.loads(m.data)
            out["keys_ok"][t] = sorted(set(sample.keys()) ^ props[t])
        out["first"].setdefault(t, m.log_time)
        out["last"][t] = m.log_time
print(json.dumps(out))
"#;

/// The reader's report on `path`.
fn read_back(path: &Path) -> Value {
    let out = std::process::Command::new("python3")
        .args(["-c", READER, &path.display().to_string()])
        .output()
        .expect("run python3");
    assert!(
        out.status.success(),
        "the mcap reader failed on {}: {}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("the reader's JSON")
}

/// Whether the PyPI reader is there (else SKIPPED, or a failure where required).
fn have_reader() -> bool {
    match python_modules("mcap.reader", "mcap") {
        Ok(()) => true,
        Err(why) => {
            skip_unless_required(REQUIRE, &why);
            false
        }
    }
}

/// `(samples, services, dropped)` from `recorded N samples of S services, D dropped`.
fn totals(text: &str) -> (u64, u64, u64) {
    let line = text
        .lines()
        .find(|l| l.contains("recorded "))
        .unwrap_or_else(|| panic!("no summary line in:\n{text}"));
    let nums: Vec<u64> = line
        .split(|c: char| !c.is_ascii_digit())
        .filter(|s| !s.is_empty())
        .take(3)
        .map(|s| s.parse().expect("a number"))
        .collect();
    (nums[0], nums[1], nums[2])
}

/// The samples the recorder reported for `service`.
fn reported(text: &str, service: &str) -> u64 {
    let line = text
        .lines()
        .find(|l| l.trim_start().starts_with(&format!("{service} ")))
        .unwrap_or_else(|| panic!("no line for {service} in:\n{text}"));
    line.split_whitespace()
        .nth(1)
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no count in {line:?}"))
}

/// The recording's duration from the summary (`in 4.0 s`).
fn seconds(text: &str) -> f64 {
    let line = text
        .lines()
        .find(|l| l.contains("recorded "))
        .expect("summary");
    let at = line.find(" in ").expect("duration") + 4;
    line[at..]
        .split_whitespace()
        .next()
        .and_then(|s| s.parse().ok())
        .expect("seconds")
}

fn check_channels(doc: &Value) {
    let names = [
        ("hand/state", "dex.HandState.v2"),
        ("tactile/scan", "dex.TactileScan.v2"),
        ("arm/state", "dex.ArmState.v2"),
        ("system/health", "dex.Health.v2"),
        ("emu/world", "dex.WorldState.v3"),
        ("teleop/state", "dex.TeleopState.v2"),
        ("dial/timeline", "dex.DialTimeline.v1"),
    ];
    for (topic, schema) in names {
        let c = &doc["channels"][topic];
        assert_eq!(c["message_encoding"], "json", "{topic}: {c}");
        assert_eq!(c["schema_encoding"], "jsonschema", "{topic}: {c}");
        assert_eq!(c["schema_name"], schema, "{topic}: {c}");
        assert_eq!(c["schema_type"], "object", "{topic}: {c}");
    }
    assert!(
        doc["channels"]
            .as_object()
            .is_some_and(|m| m.keys().all(|k| !k.starts_with("latency/"))),
        "no latency channels: {}",
        doc["channels"]
    );
    for (topic, diff) in doc["keys_ok"].as_object().expect("keys") {
        assert_eq!(
            diff,
            &Value::Array(vec![]),
            "{topic}: sample keys ≠ schema properties"
        );
    }
    for (topic, ok) in doc["forward"].as_object().expect("forward") {
        assert_eq!(ok, true, "{topic}: log times went back");
    }
    for (topic, ok) in doc["same_times"].as_object().expect("times") {
        assert_eq!(ok, true, "{topic}: publish_time ≠ log_time");
    }
}

#[test]
fn a_recording_of_the_running_set_reads_back_with_every_channel_and_its_counts() {
    if !have_reader() {
        return;
    }
    let set = EmulatedSet::up("trec", "models/worlds/default.toml");
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("run.mcap");
    let mut rec = Proc::spawn(
        "dexctl",
        &[
            "record",
            "-o",
            &path.display().to_string(),
            "--duration-s",
            "4",
        ],
        &set.prefix,
        dir.path(),
    );
    // A DIAL run during the recording, for the timeline and the commands.
    std::thread::sleep(Duration::from_millis(500));
    let script = project_path("scripts/curl_extend.dial")
        .display()
        .to_string();
    let (st, _, err) = run("dexctl", &["run", &script], &set.prefix);
    assert!(st.success(), "{err}");
    let status = rec
        .wait_exit(Duration::from_secs(30))
        .expect("record ended");
    let out = rec.stdout();
    assert!(status.success(), "{out}\n{}", rec.stderr());
    let (n, services, dropped) = totals(&out);
    assert_eq!(services, 13, "{out}");
    let doc = read_back(&path);
    check_channels(&doc);
    let count = |t: &str| doc["count"][t].as_u64().unwrap_or(0);
    let total: u64 = doc["count"]
        .as_object()
        .expect("counts")
        .values()
        .filter_map(Value::as_u64)
        .sum();
    assert_eq!(total, n, "the file holds what the recorder said it wrote");
    for t in [
        "hand/state",
        "tactile/scan",
        "arm/state",
        "system/health",
        "dial/timeline",
    ] {
        assert_eq!(count(t), reported(&out, t), "{t}: {out}");
        assert_eq!(
            doc["stats"][t].as_u64(),
            Some(count(t)),
            "{t}: the summary's statistics"
        );
    }
    let secs = seconds(&out);
    let hand = count("hand/state") as f64 / secs;
    assert!(
        (200.0..=275.0).contains(&hand),
        "hand/state at {hand:.1}/s over {secs:.2} s: {out}"
    );
    let tactile = count("tactile/scan") as f64 / secs;
    assert!(
        (80.0..=110.0).contains(&tactile),
        "tactile/scan at {tactile:.1}/s"
    );
    assert!(count("hand/command") > 0, "the run's hand commands: {out}");
    assert!(count("dial/timeline") > 5, "{out}");
    // Nothing lost at 250 Hz + 100 Hz (a stall of the drain thread longer
    // than a subscriber's buffer would show here; allow a trace of one).
    assert!(
        dropped * 200 <= n,
        "{dropped} of {n} samples dropped: {out}"
    );
}

#[test]
fn up_with_record_holds_the_whole_run_and_finalizes_the_file_on_ctrl_c() {
    if !have_reader() {
        return;
    }
    let prefix = unique_prefix("trup");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("up.mcap");
    let world = project_path("models/worlds/default.toml")
        .display()
        .to_string();
    let mut up = Proc::spawn(
        "dexctl",
        &[
            "up",
            "--world",
            &world,
            "--record",
            &path.display().to_string(),
        ],
        &prefix,
        dir.path(),
    );
    assert!(
        wait_healthy(&prefix, &SET_AND_SUPERVISOR, Duration::from_secs(30)),
        "{}",
        up.stderr()
    );
    std::thread::sleep(Duration::from_secs(2));
    up.signal(nix::sys::signal::Signal::SIGINT);
    let status = up
        .wait_exit(Duration::from_secs(20))
        .expect("dexctl up ended");
    let err = up.stderr();
    assert!(status.success(), "{err}");
    let (n, _, _) = totals(&err);
    let doc = read_back(&path);
    check_channels(&doc);
    let total: u64 = doc["count"]
        .as_object()
        .expect("counts")
        .values()
        .filter_map(Value::as_u64)
        .sum();
    assert_eq!(total, n, "{err}");
    assert!(
        doc["count"]["hand/state"].as_u64().unwrap_or(0) > 250,
        "{err}"
    );
    // From the set's start: hw_emu's first heartbeat (starting) is in it.
    let health_first = doc["first"]["system/health"].as_u64().expect("heartbeats");
    let hand_first = doc["first"]["hand/state"].as_u64().expect("hand");
    assert!(
        health_first < hand_first,
        "heartbeats before the hand's first state"
    );
}

#[test]
fn bad_arguments_are_refused_naming_what_is_wrong() {
    let prefix = unique_prefix("trbad");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("tmp");
    let file = dir.path().join("x.mcap").display().to_string();
    let (st, _, err) = run(
        "dexctl",
        &["record", "-o", &file, "--services", "hand/state,hand/stat"],
        &prefix,
    );
    assert!(!st.success());
    assert!(
        err.contains("unknown service \"hand/stat\"") && err.contains("tactile/scan"),
        "{err}"
    );
    assert!(
        !Path::new(&file).exists(),
        "nothing written for a refused command"
    );
    let (st, _, err) = run(
        "dexctl",
        &[
            "record",
            "-o",
            "/nonexistent-dir/x.mcap",
            "--duration-s",
            "1",
        ],
        &prefix,
    );
    assert!(!st.success());
    assert!(
        err.contains("cannot write the recording /nonexistent-dir/x.mcap")
            && err.contains("No such file or directory"),
        "{err}"
    );
    let (st, _, err) = run(
        "dexctl",
        &["record", "-o", &file, "--duration-s=-2"],
        &prefix,
    );
    assert!(!st.success());
    assert!(
        err.contains("invalid value '-2' for '--duration-s <N>'")
            && err.contains("expected a number of seconds above 0"),
        "{err}"
    );
}
