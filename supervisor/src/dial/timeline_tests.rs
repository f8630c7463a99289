//! The timeline against the scheduler on the simulated clock and backend:
//! rows from the schedule, outcomes as the run goes, stretches, a failure
//! marking its event and aborting what ran beside it, and the limits.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test with a location

use std::path::Path;
use std::time::Duration;

use shm_layout::dial::{EventEnd, EventOutcome, RunState, TIMELINE_EVENTS};

use super::*;
use crate::dial::engine::{self, Options};
use crate::dial::sim::{Behaviour, SimBackend, SimClock};
use crate::dial::{Library, LibraryPaths, load_str};

fn library() -> Library {
    let root = kinematics::project_root();
    Library::load(&LibraryPaths::under(&root)).unwrap()
}

/// Runs `text` on the simulated pair; the timeline after every report, and
/// the final one.
fn run(text: &str, sim: SimBackend) -> (Vec<DialTimeline>, Timeline) {
    let program = load_str("t.dial", text, Path::new("."), &library()).unwrap();
    let clock = SimClock::default();
    let schedule = Schedule::of(&program);
    let mut t = Timeline::new("t.dial", &schedule, 0);
    let mut seen = Vec::new();
    let ns = |c: &SimClock| engine::Clock::now(c).as_nanos() as u64;
    let mut sim = sim;
    let (_, result) =
        engine::run_observed(&program, &clock, &mut sim, &Options::default(), &mut |p| {
            t.observe(p, ns(&clock));
            seen.push(*t.sample());
        });
    t.finish(&result, ns(&clock));
    (seen, t)
}

fn outcome(e: &TimelineEvent) -> EventOutcome {
    EventOutcome::try_from(e.outcome).unwrap()
}

const CURL: &str = "% curl    move_finger 1 0 6000 7000 5000\n\
                    % extend  move_finger 1 0 0 0 0\n\
                    curl    #=====    #=========\n\
                    extend        #===\n";

#[test]
fn the_rows_follow_the_schedule_and_end_ok_with_the_current_tick_moving() {
    let (seen, t) = run(CURL, SimBackend::new());
    let first = &seen[0];
    assert_eq!(
        first.n_events, 3,
        "curl twice and extend, from the schedule"
    );
    let rows: Vec<(String, u32, u32)> = first
        .events()
        .iter()
        .map(|e| (e.name.to_string(), e.start_tick, e.ticks))
        .collect();
    assert_eq!(
        rows,
        [
            ("curl".into(), 1, 6),
            ("extend".into(), 7, 4),
            ("curl".into(), 11, 10)
        ]
    );
    assert_eq!(first.current_tick, 1);
    assert!((first.tick_s - 0.1).abs() < 1e-12);
    // While extend runs, the first curl is done and the second pending.
    let mid = seen
        .iter()
        .find(|s| s.current_tick == 8)
        .expect("a sample in tick 8");
    let o: Vec<EventOutcome> = mid.events().iter().map(outcome).collect();
    assert_eq!(
        o,
        [
            EventOutcome::Ok,
            EventOutcome::Running,
            EventOutcome::Pending
        ]
    );
    let s = t.sample();
    assert_eq!(RunState::try_from(s.state).unwrap(), RunState::Ok);
    assert_eq!(s.current_tick, 20);
    assert_eq!(s.nominal_ticks, 20);
    assert!(s.events().iter().all(|e| outcome(e) == EventOutcome::Ok));
    assert!(
        s.events()
            .iter()
            .all(|e| EventEnd::try_from(e.ended).unwrap() == EventEnd::Reached)
    );
    let e = &s.events()[2];
    assert!(
        (e.started_s - 1.0).abs() < 1e-6 && e.ended_s > e.started_s,
        "the second curl began at 1 s: {} .. {}",
        e.started_s,
        e.ended_s
    );
    assert_eq!(s.error.as_str(), "");
}

#[test]
fn a_failure_marks_its_event_and_aborts_the_one_beside_it_and_skips_the_rest() {
    let text = "% a  move_finger 1 0 6000 7000 5000\n\
                % b  move_finger 2 0 6000 7000 5000\n\
                % c  move_finger 1 0 0 0 0\n\
                a  #=====\n\
                b  #=========\n\
                c        #===\n";
    let sim = SimBackend::new().with(
        "a",
        vec![Behaviour::Fails {
            after: Duration::from_millis(250),
            cause: "node silent".into(),
        }],
    );
    let (_, t) = run(text, sim);
    let s = t.sample();
    assert_eq!(RunState::try_from(s.state).unwrap(), RunState::Failed);
    let by = |n: &str| s.events().iter().find(|e| e.name.as_str() == n).unwrap();
    assert_eq!(outcome(by("a")), EventOutcome::Failed);
    assert_eq!(by("a").failing, 1);
    assert_eq!(outcome(by("b")), EventOutcome::Aborted);
    assert_eq!(by("b").failing, 0);
    assert_eq!(outcome(by("c")), EventOutcome::Skipped);
    assert!(s.error.as_str().contains("node silent"), "{}", s.error);
    assert_eq!(s.current_tick, 3, "failed in tick 3");
}

#[test]
fn a_stretched_tick_is_listed_with_how_long_the_clock_stood() {
    let text = "% g  grasp_force 0x0666 0x0666 300\n\
                g  #==\n";
    let sim = SimBackend::new().with("g", vec![Behaviour::Takes(Duration::from_millis(1350))]);
    let (_, t) = run(text, sim);
    let s = t.sample();
    assert_eq!(s.stretch_count, 1);
    assert_eq!(s.stretches()[0].tick, 3);
    assert!(
        (s.stretches()[0].duration_s - 1.05).abs() < 0.01,
        "{}",
        s.stretches()[0].duration_s
    );
    assert!((s.stretched_s - s.stretches()[0].duration_s).abs() < 1e-12);
    assert_eq!(outcome(&s.events()[0]), EventOutcome::Ok);
}

#[test]
fn beyond_its_capacity_the_oldest_ended_rows_make_room_and_are_counted() {
    // 120 occurrences of one tick each, one after another.
    let mut text = String::from("% e  move_finger 1 0 0 0 0\n@repeat 120\ne  #\n");
    text.push('\n');
    let (_, t) = run(&text, SimBackend::new());
    let s = t.sample();
    assert_eq!(s.n_events as usize, TIMELINE_EVENTS);
    assert!(s.dropped_events >= (120 - TIMELINE_EVENTS) as u32);
    let last = s.events().last().unwrap();
    assert_eq!(last.start_tick, 120, "the newest occurrence is kept");
    assert_eq!(outcome(last), EventOutcome::Ok);
}
