//! The scheduler of §5 on the simulated clock and backend: occurrences start
//! at the beginning of their first tick, planned motions follow logical time,
//! ticks stretch for indeterminate events and slow devices (and the clock
//! stands meanwhile), the stretch limit, guarded outcomes, directives at run
//! time, and failures that stop the run with the hand holding.

#![allow(clippy::unwrap_used)] // test helpers too: a failed unwrap is a failed test with a location

mod dial_common;

use std::time::Duration;

use dial_common::{library, load, load_in, script};
use supervisor::dial::Program;
use supervisor::dial::engine::{
    self, Backend, BackendError, Options, Progress, Report, RunError, Start, Status, Time,
};
use supervisor::dial::load_file;
use supervisor::dial::predicate::{Outcome, Sensor};
use supervisor::dial::sim::{Behaviour, SimBackend, SimClock};

/// Wraps the simulated backend and records every start and poll.
struct Recorder {
    sim: SimBackend,
    starts: Vec<(u64, String, u64, Time)>,
    polls: Vec<(u64, Time)>,
    /// (tick, real time of the last poll): a stop with its tick, a restart as tick 0.
    clock: Vec<(u64, Option<Duration>)>,
}

impl Recorder {
    fn new(sim: SimBackend) -> Self {
        Self {
            sim,
            starts: Vec::new(),
            polls: Vec::new(),
            clock: Vec::new(),
        }
    }
}

impl Backend for Recorder {
    fn start(&mut self, req: &Start<'_>, now: Time) -> Result<(), BackendError> {
        self.starts
            .push((req.id, req.event.to_string(), req.first_tick, now));
        self.sim.start(req, now)
    }
    fn poll(&mut self, id: u64, now: Time) -> Status {
        self.polls.push((id, now));
        self.sim.poll(id, now)
    }
    fn hold_hand(&mut self) {
        self.sim.hold_hand()
    }
    fn stop_arm(&mut self) {
        self.sim.stop_arm()
    }
    fn sensor(&mut self, s: Sensor) -> Result<f64, BackendError> {
        self.sim.sensor(s)
    }
    fn clock_stopped(&mut self, tick: u64) {
        self.clock.push((tick, self.polls.last().map(|p| p.1.real)));
        self.sim.clock_stopped(tick)
    }
    fn clock_running(&mut self) {
        self.clock.push((0, self.polls.last().map(|p| p.1.real)));
        self.sim.clock_running()
    }
}

fn run_with(
    p: &Program,
    b: &mut dyn Backend,
    opts: &Options,
) -> (Report, Result<(), RunError>, Duration) {
    let clock = SimClock::default();
    let (r, res) = engine::run(p, &clock, b, opts);
    (r, res, engine::Clock::now(&clock))
}

fn secs(d: Duration) -> f64 {
    d.as_secs_f64()
}

#[test]
fn a_grasp_that_closes_on_nothing_fails_naming_the_event_and_leaves_the_hand_holding() {
    let p = load_file(&script("pick_and_place.dial"), &library()).unwrap();
    let mut sim = SimBackend::new().with(
        "grasp",
        vec![Behaviour::Fails {
            after: Duration::from_millis(60),
            cause: "grasp_force: finger 2 closed to its limit without contact".into(),
        }],
    );
    let (report, res, _) = run_with(&p, &mut sim, &Options::default());
    let e = res.unwrap_err();
    let RunError::Occurrence {
        event,
        line,
        tick,
        cause,
        file,
    } = &e
    else {
        panic!("{e}")
    };
    assert_eq!((event.as_str(), *line, *tick), ("grasp", 9, 15));
    assert!(file.ends_with("pick_and_place.dial"), "{file}");
    assert_eq!(
        cause,
        "grasp_force: finger 2 closed to its limit without contact"
    );
    assert!(e.to_string().ends_with(
        "pick_and_place.dial:9: event `grasp` failed in tick 15: grasp_force: finger 2 closed to its limit without contact"
    ), "{e}");
    assert!(sim.hand_holding, "the hand must hold");
    assert!(sim.arm_stopped, "the arm must stop");
    assert_eq!(sim.log.last().map(String::as_str), Some("stop_arm"));
    assert!(
        !sim.log.iter().any(|l| l.contains("relocate")),
        "nothing starts after the failure: {:?}",
        sim.log
    );
    assert_eq!(report.ticks, 14, "tick 15 did not complete");
}

#[test]
fn a_failure_in_the_middle_of_an_occurrence_stops_the_run_in_that_tick() {
    let p = load("% c move_finger 1 0 6000 7000 5000\n% w wait\nc #=========\nw #\n").unwrap();
    let mut sim = SimBackend::new().with(
        "c",
        vec![Behaviour::Fails {
            after: Duration::from_millis(450),
            cause: "finger 1 node fault".into(),
        }],
    );
    let (report, res, _) = run_with(&p, &mut sim, &Options::default());
    let e = res.unwrap_err().to_string();
    assert_eq!(
        e,
        "test.dial:1: event `c` failed in tick 5: finger 1 node fault"
    );
    assert_eq!(report.ticks, 4);
    assert!(sim.hand_holding && sim.arm_stopped);
}

#[test]
fn an_indeterminate_event_stretches_its_tick_and_the_clock_stands() {
    let text = "% g grasp_force 0x0666 0x0666 300\n% arm puma_command \"ex relocate_object\"\n\
                % h hand_pose \"open_hand\"\n\
                g   #\narm  #=========\nh       #==\n";
    let p = load(text).unwrap();
    let mut rec = Recorder::new(
        SimBackend::new().with("g", vec![Behaviour::Takes(Duration::from_millis(1350))]),
    );
    let (report, res, end) = run_with(&p, &mut rec, &Options::default());
    res.unwrap();
    // Nothing goes on past tick 1: the stretch pauses nothing.
    assert!(rec.clock.is_empty(), "{:?}", rec.clock);
    assert_eq!(report.stretches.len(), 1);
    let (tick, d) = report.stretches[0];
    assert_eq!(tick, 1);
    assert!((secs(d) - 1.25).abs() < 0.005, "stretch {d:?}");
    // The arm starts at the beginning of tick 2, after the stretch: 1.35 s.
    let arm = rec.starts.iter().find(|s| s.1 == "arm").unwrap();
    assert_eq!(arm.2, 2);
    assert!((secs(arm.3.real) - 1.35).abs() < 0.005, "{:?}", arm.3);
    assert_eq!(arm.3.logical, 1.0);
    // 11 ticks of 100 ms plus the stretch.
    assert!((secs(end) - (1.1 + 1.25)).abs() < 0.01, "{end:?}");
    assert_eq!(report.ticks, 11);
}

#[test]
fn planned_motions_pause_while_a_slow_arm_program_stretches_its_last_tick() {
    // The arm's program takes 2.5 s for 10 ticks (1 s); the hand pose runs ticks 5-14.
    let text = "% arm puma_command \"ex relocate_object\"\n% h hand_pose \"3_fing_preshape\"\n\
                arm #=========\nh       #=========\n";
    let p = load(text).unwrap();
    let mut rec = Recorder::new(
        SimBackend::new().with("arm", vec![Behaviour::Takes(Duration::from_millis(2500))]),
    );
    let (report, res, end) = run_with(&p, &mut rec, &Options::default());
    res.unwrap();
    assert_eq!(report.stretches.len(), 1);
    assert_eq!(report.stretches[0].0, 10);
    let h = rec.starts.iter().find(|s| s.1 == "h").unwrap().0;
    let during: Vec<f64> = rec
        .polls
        .iter()
        .filter(|(id, t)| {
            *id == h && t.real > Duration::from_millis(1000) && t.real < Duration::from_millis(2500)
        })
        .map(|(_, t)| t.logical)
        .collect();
    assert!(!during.is_empty());
    assert!(
        during.iter().all(|l| *l == 10.0),
        "logical time must stand at 10: {during:?}"
    );
    // The backend was told the clock stopped in tick 10 (the pose goes on
    // past it, so its motion pauses) and when it ran again.
    assert_eq!(rec.clock.len(), 2, "{:?}", rec.clock);
    assert_eq!(rec.clock[0].0, 10);
    assert_eq!(rec.clock[1].0, 0);
    assert!(
        rec.clock[1].1.is_some_and(|t| secs(t) >= 2.49),
        "{:?}",
        rec.clock
    );
    // The pose ends at the end of tick 14: 1.5 s of stretch later than planned.
    assert!((secs(end) - 2.9).abs() < 0.01, "{end:?}");
    let done = report.executed.iter().find(|e| e.event == "h").unwrap();
    assert_eq!(
        (done.start, done.end, done.outcome),
        (5, 14, Outcome::Reached)
    );
}

#[test]
fn the_observer_hears_each_tick_start_end_and_stretch_as_it_happens() {
    let text = "% g grasp_force 0x0666 0x0666 300\n% s guarded_force 1 0 5000 5000 5000\n\
                % arm puma_command \"ex relocate_object\"\n\
                g   #\ns    #===\narm  #==\n";
    let p = load(text).unwrap();
    let mut sim = SimBackend::new()
        .with("g", vec![Behaviour::Takes(Duration::from_millis(1350))])
        .with("s", vec![Behaviour::ContactAt(0.5)]);
    let clock = SimClock::default();
    let mut heard = Vec::new();
    let mut lasts = Vec::new();
    let (report, res) = engine::run_observed(&p, &clock, &mut sim, &Options::default(), &mut |e| {
        if let Progress::Start { event, last, .. } = e {
            lasts.push((event.to_string(), *last));
        }
        heard.push(e.to_string());
    });
    res.unwrap();
    assert_eq!(
        heard,
        [
            "tick   1  begins (0.100 s)",
            "tick   1  start  g (grasp_force, hand)",
            "tick   1  end    g: reached",
            "tick   1  stretched 1.250 s",
            "tick   2  begins (0.100 s)",
            "tick   2  start  s (guarded_force, finger 1)",
            "tick   2  start  arm (puma_command, arm)",
            "tick   3  begins (0.100 s)",
            "tick   3  end    s: contact",
            "tick   4  begins (0.100 s)",
            "tick   4  end    arm: reached",
            "tick   5  begins (0.100 s)",
        ]
    );
    assert_eq!(lasts, [("g".into(), 1), ("s".into(), 5), ("arm".into(), 4)]);
    // The same run without an observer reports the same.
    let mut again = SimBackend::new()
        .with("g", vec![Behaviour::Takes(Duration::from_millis(1350))])
        .with("s", vec![Behaviour::ContactAt(0.5)]);
    let (quiet, res, _) = run_with(&p, &mut again, &Options::default());
    res.unwrap();
    assert_eq!(quiet.executed, report.executed);
    assert_eq!(quiet.stretches, report.stretches);
}

#[test]
fn a_stretch_past_the_limit_fails() {
    let p = load_file(&script("pick_and_place.dial"), &library()).unwrap();
    let mut sim = SimBackend::new().with("grasp", vec![Behaviour::Never]);
    let (report, res, end) = run_with(&p, &mut sim, &Options::default());
    let e = res.unwrap_err().to_string();
    assert!(
        e.contains("event `grasp` failed in tick 15: not complete at the end of tick 15"),
        "{e}"
    );
    assert!(e.contains("past the stretch limit of 30.000 s"), "{e}");
    assert!((secs(end) - (1.5 + 30.0)).abs() < 0.01, "{end:?}");
    assert_eq!(report.ticks, 14);
    assert!(sim.hand_holding && sim.arm_stopped);
}

#[test]
fn stretch_limit_directive_sets_the_limit() {
    let text = "@stretch_limit 2s\n% g get_force 0x0666 0x0666 2\ng #\n";
    let p = load(text).unwrap();
    let mut ok = SimBackend::new().with("g", vec![Behaviour::Takes(Duration::from_millis(1900))]);
    let (report, res, _) = run_with(&p, &mut ok, &Options::default());
    res.unwrap();
    assert_eq!(report.stretches.len(), 1);
    let mut slow = SimBackend::new().with("g", vec![Behaviour::Takes(Duration::from_millis(2300))]);
    let (_, res, _) = run_with(&p, &mut slow, &Options::default());
    assert!(
        res.unwrap_err()
            .to_string()
            .contains("past the stretch limit of 2.000 s")
    );
}

#[test]
fn guarded_moves_end_early_on_contact_which_is_an_outcome_not_a_failure() {
    let p = load_file(&script("guarded_moves.dial"), &library()).unwrap();
    let mut rec = Recorder::new(
        SimBackend::new()
            .with("stop0", vec![Behaviour::ContactAt(0.5)])
            .with("stop1", vec![Behaviour::Nominal]),
    );
    let (report, res, _) = run_with(&p, &mut rec, &Options::default());
    res.unwrap();
    let outcome = |e: &str| {
        report
            .executed
            .iter()
            .find(|x| x.event == e)
            .unwrap()
            .outcome
    };
    assert_eq!(outcome("stop0"), Outcome::Contact);
    assert_eq!(outcome("stop1"), Outcome::Reached);
    // stop0 halted half way (tick 6) while stop1 went on: stop0 completed first.
    assert_eq!(report.executed[0].event, "stop0");
    assert!(report.stretches.is_empty());
    assert_eq!(report.ticks, 16);
}

#[test]
fn occurrences_start_at_the_beginning_of_their_first_tick_with_increasing_ids() {
    let p = load("@tick 50ms\n% a wait\n% b limp 0x0001\na #=  #\nb   #==\n").unwrap();
    let mut rec = Recorder::new(SimBackend::new());
    let (_, res, end) = run_with(&p, &mut rec, &Options::default());
    res.unwrap();
    let got: Vec<(u64, &str, u64, f64)> = rec
        .starts
        .iter()
        .map(|s| (s.0, s.1.as_str(), s.2, secs(s.3.real)))
        .collect();
    assert_eq!(
        got,
        vec![(1, "a", 1, 0.0), (2, "b", 3, 0.1), (3, "a", 5, 0.2)]
    );
    assert!((secs(end) - 0.25).abs() < 1e-9, "{end:?}");
    // --tick-ms wins over @tick.
    let opts = Options {
        tick_override: Some(Duration::from_millis(10)),
        ..Options::default()
    };
    let (_, res, end) = run_with(&p, &mut SimBackend::new(), &opts);
    res.unwrap();
    assert!((secs(end) - 0.05).abs() < 1e-9, "{end:?}");
}

#[test]
fn repeat_run_and_if_at_run_time() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("yes.dial"), "@tick 10ms\n% y wait\ny #=\n").unwrap();
    std::fs::write(dir.path().join("no.dial"), "% n wait\nn #==\n").unwrap();
    let text = "% s guarded_force 1 0 5000 5000 5000\n% w wait\n\
                @repeat 3\nw #\n\
                /* another block */\ns #===\n\
                @if contact(s) run \"yes.dial\" else run \"no.dial\"\n\
                @run \"no.dial\"\n";
    let p = load_in(text, dir.path()).unwrap();
    let order = |r: &Report| {
        r.executed
            .iter()
            .map(|e| format!("{}:{}", e.event, e.start))
            .collect::<Vec<_>>()
    };
    let mut contact = SimBackend::new().with("s", vec![Behaviour::ContactAt(0.25)]);
    let (r, res, end) = run_with(&p, &mut contact, &Options::default());
    res.unwrap();
    assert_eq!(order(&r), ["w:1", "w:2", "w:3", "s:4", "y:8", "n:10"]);
    // yes.dial's @tick 10ms holds for its own two ticks only.
    assert!((secs(end) - (0.7 + 0.02 + 0.3)).abs() < 1e-6, "{end:?}");
    let (r, res, _) = run_with(&p, &mut SimBackend::new(), &Options::default());
    res.unwrap();
    assert_eq!(order(&r), ["w:1", "w:2", "w:3", "s:4", "n:8", "n:11"]);
}

#[test]
fn a_predicate_that_cannot_be_read_fails_the_run_naming_the_directive() {
    struct NoSensors(SimBackend);
    impl Backend for NoSensors {
        fn start(&mut self, r: &Start<'_>, t: Time) -> Result<(), BackendError> {
            self.0.start(r, t)
        }
        fn poll(&mut self, id: u64, t: Time) -> Status {
            self.0.poll(id, t)
        }
        fn hold_hand(&mut self) {
            self.0.hold_hand()
        }
        fn stop_arm(&mut self) {
            self.0.stop_arm()
        }
        fn sensor(&mut self, _: Sensor) -> Result<f64, BackendError> {
            Err(BackendError::NotRunning {
                process: "tactile_ctl",
                topic: "tactile/scan",
            })
        }
    }
    let p = load("% w wait\n@repeat until tactile_area(1) > 3\nw #\n").unwrap();
    let mut b = NoSensors(SimBackend::new());
    let (_, res, _) = run_with(&p, &mut b, &Options::default());
    assert_eq!(
        res.unwrap_err().to_string(),
        "test.dial:2: cannot evaluate the condition: no tactile/scan: tactile_ctl is not running (after tick 1)"
    );
    assert!(b.0.hand_holding);
}

#[test]
fn a_refused_start_fails_the_run() {
    struct Refuse(SimBackend);
    impl Backend for Refuse {
        fn start(&mut self, _: &Start<'_>, _: Time) -> Result<(), BackendError> {
            Err(BackendError::NotRunning {
                process: "hand_ctl",
                topic: "hand/state",
            })
        }
        fn poll(&mut self, id: u64, t: Time) -> Status {
            self.0.poll(id, t)
        }
        fn hold_hand(&mut self) {
            self.0.hold_hand()
        }
        fn stop_arm(&mut self) {
            self.0.stop_arm()
        }
        fn sensor(&mut self, s: Sensor) -> Result<f64, BackendError> {
            self.0.sensor(s)
        }
    }
    let p = load("% w wait\n% h hand_pose \"fist\"\nw #\nh  #\n").unwrap();
    let mut b = Refuse(SimBackend::new());
    let (_, res, _) = run_with(&p, &mut b, &Options::default());
    assert_eq!(
        res.unwrap_err().to_string(),
        "test.dial:1: event `w` failed in tick 1: refused: no hand/state: hand_ctl is not running"
    );
    assert!(b.0.hand_holding && b.0.arm_stopped);
}
