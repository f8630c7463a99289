//! A bridge that dies while the arm runs a program, and comes back: the
//! restarted bridge sends ABORT on connecting, so the program its
//! predecessor started stops at once — with the e-stop latched while no
//! bridge was there, and also without (the new bridge cannot know what the
//! controller is doing). Judged by the emulated arm's joints, not by what
//! the bridge reports.

mod arm_common;

use std::time::{Duration, Instant};

use arm_common::{MotionWatch, Setup, bridge, command, long_program, outcome, set_estop};
use dex_tests::{Proc, wait_until};
use nix::sys::signal::Signal;
use shm_layout::arm::{ArmCommandKind, ArmOutcome};
use shm_layout::monotonic_ns;

/// Starts `long_sweep` at SPEED 10 through `dexctl arm ex`, kills the
/// bridge with SIGKILL (and latches the e-stop if `latch`), restarts the
/// bridge and checks by the emulated joints that the arm stops by the time
/// the new bridge's link is up; prints the delays.
fn kill_bridge_mid_program(tag: &str, latch: bool) {
    let mut setup = Setup::start(tag, |dir| vec![long_program(dir)]);
    let Setup {
        prefix,
        dir,
        link,
        emu,
        bridge: first,
        client: c,
        ..
    } = &mut setup;
    let s = c.request(
        command(ArmCommandKind::Monitor, "SPEED 10"),
        Duration::from_secs(10),
    );
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);

    let mut watch = MotionWatch::new(emu);
    let _ex = Proc::spawn("dexctl", &["arm", "ex", "long_sweep"], prefix, dir.path());
    assert!(
        wait_until(Duration::from_secs(10), || watch.sample(emu)),
        "long_sweep did not start: {}",
        first.stderr()
    );
    std::thread::sleep(Duration::from_millis(700));
    first.signal(Signal::SIGKILL);
    assert!(first.wait_exit(Duration::from_secs(5)).is_some());
    // As the supervisor does before a restart: clean the dead node.
    c.ipc.cleanup_dead_nodes();
    let mut keep = Vec::new();
    if latch {
        set_estop(&c.ipc, &mut keep, true);
    }
    // With no bridge, nothing stops the controller: the program goes on.
    assert!(
        watch.moved_within(emu, Duration::from_millis(300)),
        "the arm stopped by itself: the test shows nothing"
    );

    // Nothing of the dead bridge's may pass for the new one's link.
    c.poll();
    c.last = None;
    let restart = Instant::now();
    let restart_ns = monotonic_ns();
    let second = bridge(prefix, link, dir.path());
    assert!(
        c.wait_state(Duration::from_secs(20), |s| s.link_ok == 1
            && s.time_ns > restart_ns)
            .is_some(),
        "the restarted bridge did not connect: {}",
        second.stderr()
    );
    let linked = restart.elapsed();
    // Stopped by the time the link is up (ABORT goes first), and stays so.
    watch.moved_within(emu, Duration::from_millis(1500));
    let stopped = watch.last_change.duration_since(restart);
    assert!(
        stopped < linked + Duration::from_millis(100),
        "the arm moved {:.0} ms after the restart, the link was up after {:.0} ms: {}",
        stopped.as_secs_f64() * 1000.0,
        linked.as_secs_f64() * 1000.0,
        second.stderr()
    );
    eprintln!(
        "figures: latch {latch}: arm stopped {:.0} ms after the bridge restart, link up after {:.0} ms",
        stopped.as_secs_f64() * 1000.0,
        linked.as_secs_f64() * 1000.0
    );
    assert!(
        second.stderr().contains("sent ABORT"),
        "{}",
        second.stderr()
    );
    if latch {
        // Still refused while latched (republished, as `dexctl up` does for
        // processes that join late).
        set_estop(&c.ipc, &mut keep, true);
        std::thread::sleep(Duration::from_millis(200));
        let s = c.request(
            command(ArmCommandKind::MoveTo, "final_arm_pos"),
            Duration::from_secs(5),
        );
        assert_eq!(outcome(&s), ArmOutcome::Failed, "{}", s.message);
        keep.clear();
        set_estop(&c.ipc, &mut keep, false);
        std::thread::sleep(Duration::from_millis(200));
    }
    // The restarted bridge serves requests.
    let s = c.request(
        command(ArmCommandKind::MoveTo, "final_arm_pos"),
        Duration::from_secs(90),
    );
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    drop(second);
    emu.shutdown();
}

#[test]
fn a_restarted_bridge_aborts_the_running_program_when_the_estop_was_latched_meanwhile() {
    kill_bridge_mid_program("armrestest", true);
}

#[test]
fn a_restarted_bridge_aborts_a_program_it_cannot_know_about() {
    kill_bridge_mid_program("armresunk", false);
}
