//! What `dexctl` prints: `arm cmd` shows a monitor command's whole output
//! (WHERE's joints line, a LISTL longer than one shared-memory sample),
//! `arm/state.speed_percent` follows a raw `SPEED`, and output into a pipe
//! whose reader has gone (`dexctl … | head -1`) ends quietly, without a
//! panic, in every printing subcommand.

mod arm_common;

use std::process::{Command, Stdio};
use std::time::Duration;

use arm_common::{Client, Emu, Setup, bridge};
use dex_tests::{PrefixGuard, bin, run, unique_prefix};

/// A VAL-II file of `n` extra locations, so LISTL needs several parts.
fn many_locations(dir: &std::path::Path, n: usize) -> std::path::PathBuf {
    let mut text = String::from(".LOCATIONS\n");
    for i in 0..n {
        text.push_str(&format!(
            "extra_{i:02}  {:.1}  -150.0  600.0  0.0  180.0  0.0\n",
            400.0 + i as f64
        ));
    }
    text.push_str(".END\n");
    let p = dir.join("many.v2");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn arm_cmd_prints_the_whole_output_and_the_speed_stays_true() {
    let mut setup = Setup::start("armcmdout", |dir| vec![many_locations(dir, 40)]);
    let Setup {
        prefix,
        emu,
        client: c,
        ..
    } = &mut setup;

    let (status, out, err) = run("dexctl", &["arm", "cmd", "WHERE"], prefix);
    assert!(status.success(), "{out}{err}");
    let lines: Vec<&str> = out.lines().collect();
    let header = lines
        .iter()
        .position(|l| l.split_whitespace().eq(["X", "Y", "Z", "O", "A", "T"]))
        .unwrap_or_else(|| panic!("no WHERE header: {out}"));
    let numbers = |l: &str| {
        l.split_whitespace()
            .filter(|w| w.parse::<f64>().is_ok())
            .count()
    };
    assert_eq!(lines.get(header + 1).map(|l| numbers(l)), Some(6), "{out}");
    assert_eq!(
        lines.get(header + 2).map(|l| numbers(l)),
        Some(6),
        "the joints line is missing: {out}"
    );

    let (status, out, err) = run("dexctl", &["arm", "cmd", "LISTL"], prefix);
    assert!(status.success(), "{out}{err}");
    assert!(
        out.len() > 2 * shm_layout::arm::ARM_REPLY_PART_BYTES,
        "{out}"
    );
    for name in ["final_arm_pos", "bulb_ccw90", "extra_00", "extra_39"] {
        assert!(out.contains(name), "{name} missing from LISTL: {out}");
    }
    assert!(!out.contains("cut"), "{out}");

    let (status, out, err) = run("dexctl", &["arm", "cmd", "WHERE", "--json"], prefix);
    assert!(status.success(), "{out}{err}");
    let j: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(j["output"].as_array().map(Vec::len), Some(3), "{j}");

    let (status, out, err) = run("dexctl", &["arm", "cmd", "SPEED 37"], prefix);
    assert!(status.success(), "{out}{err}");
    assert!(
        c.wait_state(Duration::from_secs(2), |s| s.speed_percent == 37.0)
            .is_some(),
        "arm/state.speed_percent stale after SPEED 37: {:?}",
        c.last.map(|s| s.speed_percent)
    );
    let (_, out, _) = run("dexctl", &["arm", "where"], prefix);
    assert!(out.contains("speed 37%"), "{out}");
    emu.shutdown();
}

#[test]
fn output_into_a_closed_pipe_ends_quietly() {
    let prefix = unique_prefix("armpipe");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("arm");
    let mut emu = Emu::start(&link, &[]);
    let _bridge = bridge(&prefix, &link, dir.path());
    Client::new(&prefix).wait_link();

    for args in [
        &["echo", "arm/state", "--count", "5"][..],
        &["echo", "arm/state", "--json", "--count", "5"],
        &["arm", "where"],
        &["arm", "where", "--json"],
        &["arm", "cmd", "WHERE"],
        &["status"],
        &["--help"],
    ] {
        let mut child = Command::new(bin("dexctl"))
            .args(args)
            .env("DEX_PREFIX", &prefix)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // The reader closes before anything was written: the first write
        // meets a broken pipe.
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(!err.contains("Broken pipe"), "{args:?}: {err}");
        assert_ne!(out.status.code(), Some(101), "{args:?}: {err}");
        if !matches!(args[0], "status" | "--help") {
            assert_eq!(out.status.code(), Some(141), "{args:?}: {err}");
        }
    }
    emu.shutdown();
}
