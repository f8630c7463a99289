//! The device backend over real shared memory, against stand-ins for
//! hand_ctl and arm_bridge that speak the services as the processes do
//! (`hand/command` → the ring `recent` of `hand/state`, `arm/command` → the
//! ring `recent` of `arm/state`): a script runs to the end, a failing grasp
//! stops it with the hand told to hold and the arm to abort, and a dead,
//! restarted or missing hand_ctl is reported at once.

#![allow(clippy::unwrap_used)] // test helpers too: a failed unwrap is a failed test with a location

mod dial_common;

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use dex_runtime::ipc::{Ipc, retire_prefix};
use dial_common::{library, script};
use shm_layout::arm::{ArmCommand, ArmCommandKind, ArmOutcome, ArmRequestOutcome, ArmState};
use shm_layout::hand::{HandCommand, HandCommandKind, HandState, Outcome, RequestStatus};
use shm_layout::services;
use supervisor::dial::devices::DeviceBackend;
use supervisor::dial::engine::{self, Options, RealClock};
use supervisor::dial::load_file;

static COUNTER: AtomicU64 = AtomicU64::new(0);

fn prefix() -> String {
    format!(
        "tdial{}x{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::SeqCst)
    )
}

fn hand_state(cycle: u64) -> HandState {
    HandState {
        cycle,
        time_ns: shm_layout::monotonic_ns(),
        epoch: 1,
        ..HandState::EMPTY
    }
}

fn arm_state() -> ArmState {
    ArmState {
        time_ns: shm_layout::monotonic_ns(),
        epoch: 1,
        wrist_m: [0.45, -0.15, 0.6],
        wrist_oat_rad: [0.0; 3],
        joint_rad: [0.0; 6],
        link_ok: 1,
        speed_percent: 100.0,
        ..ArmState::EMPTY
    }
}

/// How the stand-ins behave.
#[derive(Clone, Copy)]
struct Fakes {
    hand: bool,
    grasp_fails: bool,
    hand_dies_after: Option<Duration>,
    /// After this long the stand-in "restarts": a new epoch, and the
    /// requests it was running are gone.
    hand_restarts_after: Option<Duration>,
}

#[derive(Default)]
struct Seen {
    hand: Vec<HandCommand>,
    arm: Vec<ArmCommand>,
}

/// A stand-in hand_ctl: each request ends after its duration (a grasp after
/// 50 ms) and goes into the ring `recent` (and `last_done`), at 4 ms cycles.
fn fake_hand(prefix: &str, f: Fakes, stop: &AtomicBool, seen: &Mutex<Seen>) {
    let ipc = Ipc::open("hand_ctl", prefix).unwrap();
    let cmds = ipc
        .subscriber::<HandCommand>(&services::HAND_COMMAND)
        .unwrap();
    let states = ipc.publisher::<HandState>(&services::HAND_STATE).unwrap();
    let t0 = Instant::now();
    let mut running: Vec<(HandCommand, Instant)> = Vec::new();
    let mut s = hand_state(0);
    let mut cycle = 0;
    while !stop.load(Ordering::Relaxed) {
        if f.hand_dies_after.is_some_and(|d| t0.elapsed() > d) {
            return;
        }
        if f.hand_restarts_after.is_some_and(|d| t0.elapsed() > d) && s.epoch == 1 {
            running.clear();
            s = hand_state(0);
            s.epoch = 2;
        }
        let mut ended: Vec<RequestStatus> = Vec::new();
        while let Ok(Some(c)) = cmds.receive() {
            seen.lock().unwrap().hand.push(*c);
            let d = if c.kind == HandCommandKind::Grasp.as_u8() {
                0.05
            } else {
                c.duration_s
            };
            running.push((*c, Instant::now() + Duration::from_secs_f64(d)));
        }
        let now = Instant::now();
        running.retain(|(c, end)| {
            if *end > now {
                return true;
            }
            let mut s = RequestStatus::none();
            s.request_id = c.request_id;
            s.kind = c.kind;
            let fail = f.grasp_fails && c.kind == HandCommandKind::Grasp.as_u8();
            s.outcome = if fail {
                Outcome::Failed
            } else {
                Outcome::Reached
            }
            .as_u8();
            if fail {
                s.message
                    .set("grasp_force: finger 2 closed to its limit without contact");
            }
            ended.push(s);
            false
        });
        for d in ended.drain(..) {
            s.last_done = d;
            s.recent.push(d);
        }
        s.cycle = cycle;
        s.time_ns = shm_layout::monotonic_ns();
        let _ = states.send_copy(s);
        cycle += 1;
        std::thread::sleep(Duration::from_millis(4));
    }
}

/// A stand-in arm_bridge: every request but ABORT ends after 60 ms.
fn fake_arm(prefix: &str, stop: &AtomicBool, seen: &Mutex<Seen>) {
    let ipc = Ipc::open("arm_bridge", prefix).unwrap();
    let cmds = ipc
        .subscriber::<ArmCommand>(&services::ARM_COMMAND)
        .unwrap();
    let states = ipc.publisher::<ArmState>(&services::ARM_STATE).unwrap();
    let mut state = arm_state();
    let mut busy: Option<(u64, u8, Instant, bool)> = None;
    while !stop.load(Ordering::Relaxed) {
        while let Ok(Some(c)) = cmds.receive() {
            seen.lock().unwrap().arm.push(*c);
            if c.kind != ArmCommandKind::Abort.as_u8() {
                let touch = c.kind == ArmCommandKind::MoveUntilTouch.as_u8();
                busy = Some((
                    c.request_id,
                    c.kind,
                    Instant::now() + Duration::from_millis(60),
                    touch,
                ));
                state.last_request_id = c.request_id;
                state.outcome = ArmOutcome::Running.as_u8();
            }
        }
        if let Some((id, kind, end, touch)) = busy
            && Instant::now() >= end
        {
            state.outcome = if touch {
                ArmOutcome::Touched
            } else {
                ArmOutcome::Done
            }
            .as_u8();
            let mut d = ArmRequestOutcome::none();
            d.request_id = id;
            d.kind = kind;
            d.outcome = state.outcome;
            state.recent.push(d);
            busy = None;
        }
        let _ = states.send_copy(state);
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Runs `file` on the stand-ins at 20 ms ticks; returns the run's result
/// and what the stand-ins received.
fn run_on_fakes(file: &str, f: Fakes) -> (anyhow::Result<Result<(), String>>, Seen) {
    let prefix = prefix();
    let stop = AtomicBool::new(false);
    let seen = Mutex::new(Seen::default());
    let program = load_file(&script(file), &library()).unwrap();
    let result = std::thread::scope(|s| {
        if f.hand {
            s.spawn(|| fake_hand(&prefix, f, &stop, &seen));
        }
        s.spawn(|| fake_arm(&prefix, &stop, &seen));
        std::thread::sleep(Duration::from_millis(100));
        let result = DeviceBackend::open(&prefix).map(|mut backend| {
            // Let the stand-ins' subscribers see the backend's publishers.
            std::thread::sleep(Duration::from_millis(50));
            let opts = Options {
                tick_override: Some(Duration::from_millis(20)),
                ..Options::default()
            };
            let (_, r) = engine::run(&program, &RealClock::default(), &mut backend, &opts);
            // Give the stand-ins time to receive HOLD/ABORT.
            std::thread::sleep(Duration::from_millis(60));
            r.map_err(|e| e.to_string())
        });
        stop.store(true, Ordering::Relaxed);
        result
    });
    let left = retire_prefix(&prefix).unwrap();
    assert!(left.is_empty(), "files left of prefix {prefix}: {left:?}");
    (result, seen.into_inner().unwrap())
}

const FAKES: Fakes = Fakes {
    hand: true,
    grasp_fails: false,
    hand_dies_after: None,
    hand_restarts_after: None,
};

#[test]
fn pick_and_place_runs_on_the_services_with_one_request_per_occurrence() {
    let (result, seen) = run_on_fakes("pick_and_place.dial", FAKES);
    result.unwrap().unwrap();
    let hand: Vec<(u8, String)> = seen
        .hand
        .iter()
        .map(|c| (c.kind, c.pose.as_str().to_string()))
        .collect();
    assert_eq!(
        hand,
        vec![
            (
                HandCommandKind::TrajectoryPose.as_u8(),
                "3_fing_preshape".to_string()
            ),
            (HandCommandKind::Grasp.as_u8(), String::new()),
            (
                HandCommandKind::TrajectoryPose.as_u8(),
                "open_hand".to_string()
            ),
        ]
    );
    assert!((seen.hand[0].duration_s - 8.0 * 0.02).abs() < 1e-9);
    assert_eq!(seen.hand[1].force_threshold_n, 3.0, "300 cN is 3 N");
    let arm: Vec<(u8, &str)> = seen.arm.iter().map(|c| (c.kind, c.text.as_str())).collect();
    let ex = ArmCommandKind::Execute.as_u8();
    assert_eq!(
        arm,
        vec![
            (ex, "move_to_object"),
            (ex, "relocate_object"),
            (ArmCommandKind::MoveUntilTouch.as_u8(), ""),
            (ex, "retract_arm"),
        ]
    );
    let mut ids: Vec<u64> = seen.hand.iter().map(|c| c.request_id).collect();
    ids.extend(seen.arm.iter().map(|c| c.request_id));
    assert!(ids.iter().all(|i| *i != 0));
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), 7, "one id per occurrence");
}

#[test]
fn a_failing_grasp_stops_the_run_and_the_hand_holds_and_the_arm_aborts() {
    let (result, seen) = run_on_fakes(
        "pick_and_place.dial",
        Fakes {
            grasp_fails: true,
            ..FAKES
        },
    );
    let e = result.unwrap().unwrap_err();
    assert!(
        e.ends_with(
            "pick_and_place.dial:9: event `grasp` failed in tick 15: \
             hand_ctl: grasp_force: finger 2 closed to its limit without contact"
        ),
        "{e}"
    );
    assert_eq!(
        seen.hand.last().map(|c| c.kind),
        Some(HandCommandKind::Hold.as_u8())
    );
    assert_eq!(
        seen.arm.last().map(|c| c.kind),
        Some(ArmCommandKind::Abort.as_u8())
    );
    assert!(
        !seen
            .arm
            .iter()
            .any(|c| c.text.as_str() == "relocate_object")
    );
}

#[test]
fn a_hand_ctl_that_dies_mid_run_fails_the_run_naming_it() {
    let (result, _) = run_on_fakes(
        "curl_extend.dial",
        Fakes {
            hand_dies_after: Some(Duration::from_millis(250)),
            ..FAKES
        },
    );
    let e = result.unwrap().unwrap_err();
    assert!(e.contains("event `"), "{e}");
    assert!(e.contains("hand_ctl stopped publishing hand/state"), "{e}");
}

#[test]
fn a_hand_ctl_that_restarts_mid_run_fails_the_pending_request_at_once_naming_the_restart() {
    let t0 = Instant::now();
    let (result, _) = run_on_fakes(
        "curl_extend.dial",
        Fakes {
            // After the backend's open, which waits up to 250 ms for the
            // set's heartbeats (the fakes publish none).
            hand_restarts_after: Some(Duration::from_millis(450)),
            ..FAKES
        },
    );
    let e = result.unwrap().unwrap_err();
    assert!(e.contains("event `"), "{e}");
    assert!(
        e.contains("hand_ctl restarted (epoch 0x1 -> 0x2) while request"),
        "{e}"
    );
    assert!(e.contains("the request is lost"), "{e}");
    assert!(
        t0.elapsed() < Duration::from_secs(5),
        "the lost request failed only after {:?}",
        t0.elapsed()
    );
}

#[test]
fn run_against_a_set_without_hand_ctl_says_so_at_once() {
    let (result, _) = run_on_fakes(
        "curl_extend.dial",
        Fakes {
            hand: false,
            ..FAKES
        },
    );
    let e = format!("{:#}", result.err().unwrap());
    assert!(e.contains("hand_ctl (no hand/state) not running"), "{e}");
    assert!(!e.contains("arm_bridge"), "the arm bridge is running: {e}");
}
