//! `dexctl hand` against the real hand_ctl and the emulated finger nodes,
//! judged by the emulated joints: a client that gives up (its timeout,
//! SIGINT) cancels its motion and the hand holds, unless `--detach` leaves
//! it running; and a hand_ctl that restarts (kill -9, started again) while
//! a motion is pending fails the client at once, naming the restart.

mod hand_support;

use std::time::{Duration, Instant};

use dex_tests::{Proc, wait_until};
use hand_support::{HandRig, world};
use nix::sys::signal::Signal;

/// A slow joint trajectory of finger 2: MCP to 60° over 8 s.
const SLOW_MOVE: [&str; 8] = [
    "goto",
    "2",
    "500",
    "6000",
    "5000",
    "3000",
    "--duration-s",
    "8",
];

fn hand_cli(rig: &HandRig, extra: &[&str]) -> Proc {
    let mut args = vec!["hand"];
    args.extend_from_slice(extra);
    args.extend_from_slice(&SLOW_MOVE);
    Proc::spawn("dexctl", &args, &rig.prefix, rig.dir.path())
}

/// Finger 2's MCP as the emulator measures it, degrees.
fn mcp_deg(rig: &HandRig) -> f64 {
    rig.emu()[2].q_rad[1].to_degrees()
}

/// Waits until the slow move has visibly started.
fn wait_moving(rig: &HandRig, cli: &Proc) {
    assert!(
        wait_until(Duration::from_secs(10), || mcp_deg(rig) > 3.0),
        "finger 2 never moved; dexctl stderr:\n{}\nhand_ctl stderr:\n{}",
        cli.stderr(),
        rig.stderr()
    );
}

/// Asserts that finger 2 stays where it is (the hand holds) for 0.8 s.
fn assert_holds(rig: &HandRig) {
    // The joint settles on the measured position it was held at.
    std::thread::sleep(Duration::from_millis(150));
    let q0 = mcp_deg(rig);
    assert!(q0 < 55.0, "the move had nearly ended ({q0:.1}°)");
    let t = Instant::now();
    while t.elapsed() < Duration::from_millis(800) {
        let q = mcp_deg(rig);
        assert!(
            (q - q0).abs() < 1.0,
            "finger 2 went on moving after the client gave up: {q0:.2}° -> {q:.2}°"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_hand_client_that_times_out_cancels_its_motion_and_the_hand_holds() {
    let rig = HandRig::start(world("default.toml"), [[0.0; 4]; 4], &[]);
    let mut cli = hand_cli(&rig, &["--timeout-s", "2.5"]);
    let status = cli
        .wait_exit(Duration::from_secs(10))
        .expect("dexctl hand exits");
    assert!(!status.success(), "a timed-out motion is a failure");
    let err = cli.stderr();
    assert!(err.contains("has no outcome after 2.5 s"), "{err}");
    assert!(err.contains("cancelled it: the hand holds"), "{err}");
    assert!(mcp_deg(&rig) > 3.0, "the move never started: {err}");
    assert_holds(&rig);
}

#[test]
fn an_interrupted_hand_client_cancels_its_motion_and_the_hand_holds() {
    let rig = HandRig::start(world("default.toml"), [[0.0; 4]; 4], &[]);
    let mut cli = hand_cli(&rig, &["--timeout-s", "60"]);
    wait_moving(&rig, &cli);
    cli.signal(Signal::SIGINT);
    let status = cli
        .wait_exit(Duration::from_secs(5))
        .expect("dexctl hand exits on SIGINT");
    assert!(!status.success());
    let err = cli.stderr();
    assert!(err.contains("interrupted (SIGINT/SIGTERM)"), "{err}");
    assert!(err.contains("cancelled it: the hand holds"), "{err}");
    assert_holds(&rig);
}

#[test]
fn a_detached_hand_client_that_times_out_leaves_its_motion_running() {
    let rig = HandRig::start(world("default.toml"), [[0.0; 4]; 4], &[]);
    let mut cli = hand_cli(&rig, &["--timeout-s", "2.5", "--detach"]);
    let status = cli
        .wait_exit(Duration::from_secs(10))
        .expect("dexctl hand exits");
    assert!(!status.success());
    let err = cli.stderr();
    assert!(err.contains("left running (--detach)"), "{err}");
    let q0 = mcp_deg(&rig);
    assert!(
        wait_until(Duration::from_secs(3), || mcp_deg(&rig) > q0 + 3.0),
        "the detached motion stopped at {q0:.1}°"
    );
}

#[test]
fn a_hand_ctl_restart_fails_the_pending_hand_client_at_once_naming_it() {
    let mut rig = HandRig::start(world("default.toml"), [[0.0; 4]; 4], &[]);
    let mut cli = hand_cli(&rig, &["--timeout-s", "60"]);
    wait_moving(&rig, &cli);
    let killed = Instant::now();
    rig.restart_hand();
    let status = cli.wait_exit(Duration::from_secs(10)).unwrap_or_else(|| {
        panic!(
            "dexctl hand still waits {:?} after hand_ctl restarted; hand_ctl stderr:\n{}",
            killed.elapsed(),
            rig.stderr()
        )
    });
    let waited = killed.elapsed();
    assert!(!status.success());
    let err = cli.stderr();
    assert!(err.contains("hand_ctl restarted (epoch"), "{err}");
    assert!(err.contains("the request is lost"), "{err}");
    // The new hand_ctl publishes within a second or so; the client fails
    // with its first state.
    assert!(
        waited < Duration::from_secs(4),
        "the client failed {waited:?} after the kill"
    );
}
