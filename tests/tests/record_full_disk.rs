//! `dexctl record` on a file system that fills up: a 3 MiB tmpfs mounted in
//! a private mount namespace (`unshare -m`, as root) holds the recording
//! of the emulated set. The recorder stops at the first write error, long
//! before its `--duration-s`, says how many messages it wrote and lost,
//! exits non-zero, and leaves a file that the PyPI `mcap` reader opens
//! and reads exactly the messages it said it wrote.
//!
//! Where a tmpfs cannot be mounted (not root, no `unshare`) or python3's
//! `mcap` module is missing the test prints SKIPPED, unless
//! `DEX_REQUIRE_TMPFS=1` / `DEX_REQUIRE_PYTHON_MCAP=1` (or `CI`) is set, as
//! `.ci/run` does: then it fails.

use std::path::Path;
use std::process::Command;

use dex_tests::{EmulatedSet, bin, python_modules, skip_unless_required};
use serde_json::Value;

/// Reads every message of the file from its start (the reader does so by
/// itself when the file has no summary section): count per topic.
const READER: &str = r#"
import json, sys
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    r = make_reader(f)
    count = {}
    for schema, ch, m in r.iter_messages(log_time_order=False):
        count[ch.topic] = count.get(ch.topic, 0) + 1
    print(json.dumps({"count": count, "summary": r.get_summary() is not None}))
"#;

/// Whether this machine lets the test mount a tmpfs of its own.
fn can_mount_tmpfs() -> Result<(), String> {
    let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
    let d = dir.path().display().to_string();
    let out = Command::new("unshare")
        .args([
            "-m",
            "sh",
            "-c",
            &format!("mount -t tmpfs -o size=1m dextest {d}"),
        ])
        .output()
        .map_err(|e| format!("unshare cannot be run: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "cannot mount a tmpfs in a private mount namespace (needs root and unshare -m): {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// The number after `label` in `text` (`"123 lost"` → 123 for " lost").
fn number_before(text: &str, label: &str) -> u64 {
    let at = text
        .find(label)
        .unwrap_or_else(|| panic!("no {label:?} in:\n{text}"));
    let digits: String = text[..at]
        .chars()
        .rev()
        .take_while(char::is_ascii_digit)
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect();
    digits
        .parse()
        .unwrap_or_else(|_| panic!("no number before {label:?} in:\n{text}"))
}

#[test]
fn a_full_disk_stops_the_recording_at_once_and_leaves_a_readable_file() {
    if let Err(why) = can_mount_tmpfs() {
        skip_unless_required("DEX_REQUIRE_TMPFS", &why);
        return;
    }
    if let Err(why) = python_modules("mcap.reader", "mcap") {
        skip_unless_required("DEX_REQUIRE_PYTHON_MCAP", &why);
        return;
    }
    let set = EmulatedSet::up("trfull", "models/worlds/default.toml");
    let dir = tempfile::tempdir().expect("tmp");
    let mnt = dir.path().join("small");
    std::fs::create_dir(&mnt).expect("mount point");
    let kept = dir.path().join("full.mcap");
    // Mount, record into the small file system until it fills, keep the
    // file outside it (the mount lives only in this namespace), and pass
    // the recorder's exit status on.
    let script = r#"
set -u
mount -t tmpfs -o size=3m dexfull "$1" || exit 100
rc=0
"$2" record -o "$1/full.mcap" --duration-s 120 > "$3/out" 2> "$3/err" || rc=$?
cp "$1/full.mcap" "$4" || exit 101
exit $rc
"#;
    let status = Command::new("unshare")
        .args(["-m", "sh", "-c", script, "sh"])
        .arg(&mnt)
        .arg(bin("dexctl"))
        .arg(dir.path())
        .arg(&kept)
        .env("DEX_PREFIX", &set.prefix)
        .status()
        .expect("run the recorder in its namespace");
    let out = std::fs::read_to_string(dir.path().join("out")).unwrap_or_default();
    let err = std::fs::read_to_string(dir.path().join("err")).unwrap_or_default();
    let code = status.code();
    assert!(
        code != Some(100) && code != Some(101),
        "the test's mount or copy failed ({status}): {err}"
    );
    assert_eq!(code, Some(1), "exit status; stdout:\n{out}\nstderr:\n{err}");
    assert!(
        out.contains("writing stopped at the first error: write: ")
            && out.contains("No space left on device"),
        "the error is named:\n{out}"
    );
    let written = number_before(&out, " messages written");
    let lost = number_before(&out, " lost (the file ends");
    assert!(written > 0, "some messages are in the file:\n{out}");
    assert!(
        lost > 0,
        "the messages after the last chunk are counted:\n{out}"
    );
    assert_eq!(
        number_before(&out, " samples of "),
        written,
        "the first line counts what is in the file:\n{out}"
    );
    // It stopped at the error, not at its duration.
    let secs: f64 = out
        .split(" dropped, in ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no duration in:\n{out}"));
    assert!(
        secs < 60.0,
        "recorded for {secs} s of the 120 asked:\n{out}"
    );
    // The file holds exactly what it said, and ends as MCAP does.
    let bytes = std::fs::read(&kept).expect("the kept file");
    assert_eq!(
        &bytes[bytes.len() - 8..],
        b"\x89MCAP0\r\n",
        "ends with the magic"
    );
    let doc = read_back(&kept);
    let read: u64 = doc["count"]
        .as_object()
        .expect("counts")
        .values()
        .map(|v| v.as_u64().expect("a count"))
        .sum();
    assert_eq!(read, written, "messages read back: {doc}\n{out}");
    assert!(doc["count"]["hand/state"].as_u64() > Some(0), "{doc}");
}

fn read_back(path: &Path) -> Value {
    let out = Command::new("python3")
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
