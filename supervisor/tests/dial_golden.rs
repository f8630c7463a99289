//! Golden schedules: for each reference script of docs/dial.md §8, the start and
//! end tick of every occurrence — as `dexctl check` computes them, and as a
//! dry run on the simulated clock executes them — equal the timings of the
//! paper's text (tests/golden/*.golden, written from docs/dial.md §8).

#![allow(clippy::unwrap_used)] // test helpers too: a failed unwrap is a failed test with a location

mod dial_common;

use std::fmt::Write as _;

use dial_common::{golden, library, script};
use supervisor::dial::engine::{self, Options, Report};
use supervisor::dial::predicate::Sensor;
use supervisor::dial::schedule::Schedule;
use supervisor::dial::sim::{SimBackend, SimClock};
use supervisor::dial::{Program, load_file};

fn load(name: &str) -> std::sync::Arc<Program> {
    load_file(&script(name), &library()).unwrap_or_else(|d| panic!("{name}:\n{}", d.render()))
}

fn executed(report: &Report) -> String {
    let mut rows = report.executed.clone();
    rows.sort_by_key(|r| (r.start, r.request_id));
    let mut out = String::new();
    for r in rows {
        let _ = writeln!(out, "{} {}-{}", r.event, r.start, r.end);
    }
    let _ = writeln!(out, "ticks {}", report.ticks);
    out
}

fn dry_run(program: &Program, backend: &mut SimBackend) -> Report {
    let clock = SimClock::default();
    let (report, result) = engine::run(program, &clock, backend, &Options::default());
    result.unwrap();
    report
}

#[test]
fn each_reference_script_schedules_as_the_paper_says() {
    for (name, gold) in [
        ("curl_extend.dial", "curl_extend.golden"),
        ("guarded_moves.dial", "guarded_moves.golden"),
        ("pick_and_place.dial", "pick_and_place.golden"),
        ("pitcher.dial", "pitcher.golden"),
        ("light_bulb.dial", "light_bulb.golden"),
    ] {
        let p = load(name);
        assert_eq!(Schedule::of(&p).golden(), golden(gold), "check of {name}");
        let report = dry_run(&p, &mut SimBackend::new());
        assert_eq!(executed(&report), golden(gold), "dry run of {name}");
        assert!(
            report.stretches.is_empty(),
            "{name}: {:?}",
            report.stretches
        );
    }
}

#[test]
fn the_repeat_until_bulb_runs_as_the_copied_one_when_the_sixth_twist_frees_it() {
    let p = load("light_bulb_repeat.dial");
    // While the thread holds, the twist leaves the grip uneven (index over,
    // middle under the even grip's ~4200 cN, as on the emulated set); the
    // sixth twist frees the bulb and the grip is even again.
    let mut sim = SimBackend::new()
        .sensor_value(Sensor::TendonDiff(1, 1), 5200.0)
        .sensor_value(Sensor::TendonDiff(2, 1), 3100.0)
        .on_completion("twist_armCCW", 6, Sensor::TendonDiff(1, 1), 4200.0)
        .on_completion("twist_armCCW", 6, Sensor::TendonDiff(2, 1), 4200.0);
    let report = dry_run(&p, &mut sim);
    assert_eq!(executed(&report), golden("light_bulb.golden"));
}

#[test]
fn the_repeat_until_bulb_fails_when_the_bulb_never_frees() {
    let p = load("light_bulb_repeat.dial");
    let mut sim = SimBackend::new()
        .sensor_value(Sensor::TendonDiff(1, 1), 5200.0)
        .sensor_value(Sensor::TendonDiff(2, 1), 3100.0);
    let clock = SimClock::default();
    let (report, result) = engine::run(&p, &clock, &mut sim, &Options::default());
    let e = result.unwrap_err().to_string();
    assert!(e.contains("light_bulb_repeat.dial:"), "{e}");
    assert!(
        e.contains("did not reach its condition within 8 iterations"),
        "{e}"
    );
    // 10 + 10 + 8 iterations of 20 ticks, and no retract.
    assert_eq!(report.ticks, 180);
    assert!(sim.hand_holding && sim.arm_stopped);
}

#[test]
fn check_of_the_repeat_until_bulb_shows_one_iteration() {
    let s = Schedule::of(&load("light_bulb_repeat.dial"));
    assert_eq!(s.ticks, 50);
    let notes: Vec<&str> = s.rows.iter().map(|r| r.note.as_str()).collect();
    assert_eq!(
        notes.iter().filter(|n| n.contains("repeat until")).count(),
        6
    );
    assert!(notes[5].contains("1 of at most 8"), "{notes:?}");
}
