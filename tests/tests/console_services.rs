//! The two services the consoles read, on the emulated set: `teleop/state`
//! shows the fingers a TUIO trace registers with `dexctl teleop` (thumb
//! first, then index, named and touching where the trace put them, with
//! targets, residuals and the input counters), and then the stale-input
//! hold; `dial/timeline` follows `dexctl run scripts/curl_extend.dial` —
//! its three occurrences from the schedule, running and then ok, the
//! current tick moving to the end — and a failing run marks the event it
//! failed on. `dexctl echo` prints both.

use std::time::Duration;

use dex_runtime::ipc::Ipc;
use dex_tests::{EmulatedSet, Proc, free_udp_port, project_path, run, wait_until};
use shm_layout::dial::{DialTimeline, EventOutcome, RunState};
use shm_layout::services;
use shm_layout::teleop::{TeleopHold, TeleopState};
use supervisor::teleop::builder::{Stroke, TraceBuilder};
use supervisor::teleop::trace::replay;

#[test]
fn teleop_state_shows_the_registered_fingers_of_a_trace_and_then_the_hold() {
    let set = EmulatedSet::up("tstate", "models/worlds/default.toml");
    let dir = tempfile::tempdir().expect("tmp");
    let ipc = Ipc::open("teleop_state_test", &set.prefix).expect("ipc");
    let sub = ipc
        .subscriber::<TeleopState>(&services::TELEOP_STATE)
        .expect("teleop/state");
    let port = free_udp_port();
    let addr = format!("127.0.0.1:{port}");
    let teleop = Proc::spawn(
        "dexctl",
        &["teleop", "--tuio", &addr],
        &set.prefix,
        dir.path(),
    );
    let mut states: Vec<TeleopState> = Vec::new();
    let drain = |states: &mut Vec<TeleopState>| {
        while let Ok(Some(s)) = sub.receive() {
            states.push(*s);
        }
    };
    // Cycles come at 100 Hz while nothing touches: the clutch is open.
    assert!(
        wait_until(Duration::from_secs(10), || {
            drain(&mut states);
            states
                .last()
                .is_some_and(|s| s.hold == TeleopHold::Clutch.as_u8())
        }),
        "no teleop/state with the clutch open: {:?}\n{}",
        states.last(),
        teleop.stderr()
    );
    let trace = TraceBuilder::new("test@127.0.0.1")
        .stroke(
            Stroke::new(1)
                .at(0.0, 0.61, 0.55)
                .hold_until(0.3)
                .at(1.0, 0.66, 0.55)
                .hold_until(1.6),
        )
        .stroke(
            Stroke::new(2)
                .at(0.1, 0.46, 0.61)
                .hold_until(0.3)
                .at(1.0, 0.51, 0.61)
                .hold_until(1.6),
        )
        .build();
    // Cut at 1.2 s with both fingers still down: the input goes stale.
    let cut: Vec<_> = trace
        .into_iter()
        .filter(|r| r.t_ns <= 1_200_000_000)
        .collect();
    // Replayed from another thread, so this one drains the subscriber
    // (which queues 8 samples) as the cycles come.
    let to = addr.parse().expect("addr");
    let sender = std::thread::spawn(move || replay(&cut, to));
    assert!(
        wait_until(Duration::from_secs(5), || {
            drain(&mut states);
            sender.is_finished()
                && states
                    .last()
                    .is_some_and(|s| s.hold == TeleopHold::StaleInput.as_u8())
        }),
        "no stale-input hold after the trace: {:?}",
        states.last()
    );
    sender.join().expect("replay thread").expect("replay");
    let both: Vec<&TeleopState> = states
        .iter()
        .filter(|s| s.fingers[0].down == 1 && s.fingers[1].down == 1)
        .collect();
    assert!(
        both.len() > 20,
        "{} of {} samples with thumb and index down",
        both.len(),
        states.len()
    );
    let s = both[both.len() - 1];
    assert_eq!(s.fingers[0].name.as_str(), "thumb");
    assert_eq!(s.fingers[1].name.as_str(), "index");
    assert_eq!((s.fingers[2].down, s.fingers[3].down), (0, 0));
    assert!(
        (s.fingers[0].touch_xy[0] - 0.66).abs() < 0.02
            && (s.fingers[1].touch_xy[1] - 0.61).abs() < 0.02,
        "thumb {:?}, index {:?}",
        s.fingers[0].touch_xy,
        s.fingers[1].touch_xy
    );
    assert!(s.fingers[0].session != s.fingers[1].session);
    assert!(s.fingers[0].has_target == 1 && s.fingers[1].has_target == 1);
    assert!(s.region_size_m[0] > 0.0 && s.region_size_m[1] > 0.0);
    assert!(s.frames > 10, "{} frames", s.frames);
    let moved = both.iter().filter(|s| s.moved == 1).count();
    assert!(moved > 10, "{moved} moving cycles");
    let with_residual = both
        .iter()
        .find(|s| s.has_ik == 1 && s.fingers[1].has_residual == 1)
        .expect("a cycle with the IK's residuals");
    assert!(with_residual.condition_number >= 1.0);
    let last = states.last().expect("a state");
    assert!(
        last.hold_text.as_str().starts_with("stale input"),
        "{}",
        last.hold_text
    );
    assert!(
        states.windows(2).all(|w| w[1].cycle > w[0].cycle),
        "cycle numbers increase"
    );

    let (st, out, err) = run(
        "dexctl",
        &["echo", "teleop/state", "--count", "1", "--json"],
        &set.prefix,
    );
    assert!(st.success(), "{err}");
    let v: serde_json::Value =
        serde_json::from_str(out.lines().next().unwrap_or("")).expect("teleop/state as JSON");
    assert_eq!(v["fingers"][0]["name"], "thumb", "{v}");
    assert!(v["hold_text"].is_string(), "{v}");
}

/// Collects `dial/timeline` samples while `dexctl run` runs `args`; returns
/// them and the run's exit status and stderr.
fn timeline_of(
    set: &EmulatedSet,
    args: &[&str],
) -> (Vec<DialTimeline>, std::process::ExitStatus, String) {
    let dir = tempfile::tempdir().expect("tmp");
    let ipc = Ipc::open("dial_timeline_test", &set.prefix).expect("ipc");
    let sub = ipc
        .subscriber::<DialTimeline>(&services::DIAL_TIMELINE)
        .expect("dial/timeline");
    let mut run = Proc::spawn("dexctl", args, &set.prefix, dir.path());
    let mut seen: Vec<DialTimeline> = Vec::new();
    let mut status = None;
    wait_until(Duration::from_secs(60), || {
        while let Ok(Some(s)) = sub.receive() {
            seen.push(*s);
        }
        status = run.wait_exit(Duration::ZERO);
        status.is_some()
    });
    while let Ok(Some(s)) = sub.receive() {
        seen.push(*s);
    }
    let status = status.expect("dexctl run ended within 60 s");
    (seen, status, run.stderr())
}

#[test]
fn dial_timeline_follows_a_run_of_curl_extend_and_marks_a_failing_event() {
    let set = EmulatedSet::up("ttime", "models/worlds/default.toml");
    let script = project_path("scripts/curl_extend.dial")
        .display()
        .to_string();
    let (seen, status, err) = timeline_of(&set, &["run", &script, "--tick-ms", "150"]);
    assert!(status.success(), "{err}");
    assert!(seen.len() > 10, "{} samples", seen.len());
    let names = |s: &DialTimeline| -> Vec<(String, u32, u32)> {
        s.events()
            .iter()
            .map(|e| (e.name.to_string(), e.start_tick, e.ticks))
            .collect()
    };
    assert_eq!(
        names(&seen[0]),
        [
            ("curl".to_string(), 1, 6),
            ("extend".to_string(), 7, 4),
            ("curl".to_string(), 11, 10)
        ]
    );
    assert!(seen[0].script.as_str().ends_with("curl_extend.dial"));
    assert!((seen[0].tick_s - 0.15).abs() < 1e-9 || seen[0].current_tick == 0);
    // Seen running, the first curl done and extend running.
    let o = |s: &DialTimeline, i: usize| EventOutcome::try_from(s.events()[i].outcome).ok();
    assert!(
        seen.iter().any(|s| o(s, 0) == Some(EventOutcome::Ok)
            && o(s, 1) == Some(EventOutcome::Running)
            && o(s, 2) == Some(EventOutcome::Pending)),
        "never saw extend running after curl"
    );
    let ticks: Vec<u64> = seen.iter().map(|s| s.current_tick).collect();
    assert!(ticks.windows(2).all(|w| w[1] >= w[0]), "{ticks:?}");
    assert!(
        ticks
            .iter()
            .filter(|&&t| t > 0)
            .collect::<std::collections::BTreeSet<_>>()
            .len()
            >= 10,
        "the current tick moved: {ticks:?}"
    );
    assert!(seen.windows(2).all(|w| w[1].seq > w[0].seq));
    let last = seen.last().expect("a sample");
    assert_eq!(RunState::try_from(last.state), Ok(RunState::Ok));
    assert_eq!(last.current_tick, 20);
    assert!(
        last.events()
            .iter()
            .all(|e| e.outcome == EventOutcome::Ok.as_u8())
    );

    // pick and place on the empty default world: the grasp closes on nothing.
    let script = project_path("scripts/pick_and_place.dial")
        .display()
        .to_string();
    let (seen, status, err) = timeline_of(&set, &["run", &script]);
    assert!(
        !status.success(),
        "the run succeeded on an empty place: {err}"
    );
    let last = seen.last().expect("a sample");
    assert_eq!(RunState::try_from(last.state), Ok(RunState::Failed));
    let failing: Vec<_> = last.events().iter().filter(|e| e.failing == 1).collect();
    assert_eq!(failing.len(), 1, "{:?}", last.events());
    assert_eq!(failing[0].name.as_str(), "grasp");
    assert_eq!(failing[0].outcome, EventOutcome::Failed.as_u8());
    assert_eq!(failing[0].start_tick, 15);
    assert!(
        last.error.as_str().contains("event `grasp` failed"),
        "{}",
        last.error
    );
    assert!(
        last.events()
            .iter()
            .filter(|e| e.start_tick > 15)
            .all(|e| e.outcome == EventOutcome::Skipped.as_u8()),
        "what never started is skipped"
    );
}

#[test]
fn dexctl_echo_prints_the_timeline_of_a_running_script() {
    let set = EmulatedSet::up("techo", "models/worlds/default.toml");
    let dir = tempfile::tempdir().expect("tmp");
    let script = project_path("scripts/curl_extend.dial")
        .display()
        .to_string();
    let mut r = Proc::spawn(
        "dexctl",
        &["run", &script, "--tick-ms", "400"],
        &set.prefix,
        dir.path(),
    );
    let (st, out, err) = run(
        "dexctl",
        &[
            "echo",
            "dial/timeline",
            "--count",
            "1",
            "--json",
            "--timeout",
            "10",
        ],
        &set.prefix,
    );
    assert!(st.success(), "{err}");
    let v: serde_json::Value =
        serde_json::from_str(out.lines().next().unwrap_or("")).expect("dial/timeline as JSON");
    assert_eq!(v["events"][0]["name"], "curl", "{v}");
    assert!(
        v["script"]
            .as_str()
            .is_some_and(|s| s.ends_with("curl_extend.dial")),
        "{v}"
    );
    assert!(
        r.wait_exit(Duration::from_secs(30))
            .is_some_and(|s| s.success())
    );
}
