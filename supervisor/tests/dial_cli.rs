//! `dexctl check` and `dexctl run --dry-run` through their library entry
//! points (`supervisor::dial::cli`): exit codes, the schedule table, the
//! JSON forms, and `run` on a prefix where no set runs saying so.

#![allow(clippy::unwrap_used)] // test helpers too: a failed unwrap is a failed test with a location

mod dial_common;

use std::process::ExitCode;

use dial_common::{errors, golden, library, root, script};
use supervisor::dial::cli::{self, CheckArgs, ModelArgs, RunArgs};
use supervisor::dial::engine::{self, Options};
use supervisor::dial::load_file;
use supervisor::dial::schedule::Schedule;
use supervisor::dial::sim::{SimBackend, SimClock};

fn models() -> ModelArgs {
    ModelArgs {
        poses: Some(root().join("models/poses.toml")),
        val2: Some(root().join("models/val2")),
    }
}

#[test]
fn check_exits_zero_on_a_good_script_and_non_zero_on_a_bad_one() {
    let good = CheckArgs {
        file: script("pitcher.dial"),
        json: false,
        models: models(),
    };
    assert_eq!(cli::check(&good).unwrap(), ExitCode::SUCCESS);
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.dial");
    std::fs::write(&bad, "% a hand_pose \"claw\"\na #\n").unwrap();
    let args = CheckArgs {
        file: bad,
        json: true,
        models: models(),
    };
    assert_eq!(cli::check(&args).unwrap(), ExitCode::FAILURE);
    let missing = CheckArgs {
        file: dir.path().join("none.dial"),
        json: false,
        models: models(),
    };
    assert_eq!(cli::check(&missing).unwrap(), ExitCode::FAILURE);
}

#[test]
fn the_schedule_table_lists_event_instruction_ticks_and_resource() {
    let p = load_file(&script("pick_and_place.dial"), &library()).unwrap();
    let t = Schedule::of(&p).table();
    let lines: Vec<&str> = t.lines().collect();
    assert!(lines[0].starts_with("event"), "{t}");
    for col in ["instruction", "start", "end", "resource"] {
        assert!(lines[0].contains(col), "{t}");
    }
    let grasp: Vec<&str> = lines[3].split_whitespace().collect();
    assert_eq!(
        &grasp[..5],
        ["grasp", "grasp_force", "15", "15", "hand"],
        "{t}"
    );
    let retract: Vec<&str> = lines[7].split_whitespace().collect();
    assert_eq!(
        &retract[..5],
        ["retract_arm", "puma_command", "36", "45", "arm"],
        "{t}"
    );
    assert_eq!(lines.last(), Some(&"45 ticks"));
    let json = serde_json::to_value(Schedule::of(&p)).unwrap();
    assert_eq!(json["rows"][2]["event"], "grasp");
    assert_eq!(json["rows"][2]["start"], 15);
    assert_eq!(json["ticks"], 45);
}

#[test]
fn diagnostics_as_json_carry_code_position_and_message() {
    let d = errors("% a wait\n% b move_arm \"moon\"\n");
    let v = cli::diags_json(&d);
    assert_eq!(v["ok"], false);
    let e = &v["errors"][0];
    assert_eq!(e["code"], "dial::unknown_location");
    assert_eq!((e["line"].as_u64(), e["col"].as_u64()), (Some(2), Some(14)));
    assert_eq!(e["message"], "expected a known location, found `moon`");
}

#[test]
fn dry_run_exits_zero_and_reports_every_occurrence() {
    let args = RunArgs {
        file: script("light_bulb.dial"),
        tick_ms: Some(std::time::Duration::from_millis(20)),
        dry_run: true,
        json: false,
        models: models(),
    };
    assert_eq!(cli::run(&args, "dex_t_dial").unwrap(), ExitCode::SUCCESS);
    let p = load_file(&script("light_bulb.dial"), &library()).unwrap();
    let clock = SimClock::default();
    let (report, res) = engine::run(&p, &clock, &mut SimBackend::new(), &Options::default());
    res.unwrap();
    let t = cli::report_table(&report, engine::Clock::now(&clock), "s simulated");
    assert_eq!(
        t.lines().count(),
        1 + golden("light_bulb.golden").lines().count()
    );
    assert!(t.ends_with("130 ticks, 13.000 s simulated\n"), "{t}");
}

/// `dexctl run --dry-run` as a user runs it; returns its stdout.
fn dexctl_dry_run(file: &str, json: bool) -> String {
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_dexctl"));
    cmd.args(["--prefix", &format!("tdialdry{}", std::process::id())])
        .args(["run", "--dry-run", "--tick-ms", "10"])
        .arg(script(file))
        .arg("--poses")
        .arg(root().join("models/poses.toml"))
        .arg("--val2")
        .arg(root().join("models/val2"));
    if json {
        cmd.arg("--json");
    }
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "{out:?}");
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn run_prints_each_start_and_end_live_then_the_table_and_json_stays_one_document() {
    let text = dexctl_dry_run("curl_extend.dial", false);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        &lines[..6],
        [
            "tick   1  start  curl (move_finger, finger 1)",
            "tick   6  end    curl: reached",
            "tick   7  start  extend (move_finger, finger 1)",
            "tick  10  end    extend: reached",
            "tick  11  start  curl (move_finger, finger 1)",
            "tick  20  end    curl: reached",
        ],
        "{text}"
    );
    assert!(lines[6].starts_with("event"), "the table follows: {text}");
    assert!(text.ends_with("20 ticks, 0.200 s simulated\n"), "{text}");
    let json: serde_json::Value =
        serde_json::from_str(&dexctl_dry_run("curl_extend.dial", true)).unwrap();
    assert_eq!(json["ok"], true);
    assert_eq!(json["report"]["ticks"], 20);
    assert!(json["world"].is_null(), "a dry run has no world: {json}");
}

#[test]
fn run_on_a_prefix_with_no_set_says_which_processes_are_missing() {
    let prefix = format!("tdialcli{}", std::process::id());
    let args = RunArgs {
        file: script("curl_extend.dial"),
        tick_ms: None,
        dry_run: false,
        json: false,
        models: models(),
    };
    let e = format!("{:#}", cli::run(&args, &prefix).unwrap_err());
    assert!(
        e.contains("hand_ctl (no hand/state) and arm_bridge (no arm/state) not running"),
        "{e}"
    );
    assert!(e.contains("dexctl up"), "{e}");
    assert!(dex_runtime::ipc::retire_prefix(&prefix).unwrap().is_empty());
}
