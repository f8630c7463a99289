//! ABORT mid-move stops the emulated arm at once, and the bridge goes on.

mod arm_common;

use std::time::{Duration, Instant};

use arm_common::{Setup, command, outcome};
use dex_tests::wait_until;
use shm_layout::arm::{ArmCommandKind, ArmOutcome};

#[test]
fn abort_mid_move_stops_the_arm() {
    let mut setup = Setup::start("armabort", |_| vec![]);
    let Setup { emu, client: c, .. } = &mut setup;
    let s = c.request(
        command(ArmCommandKind::Monitor, "SPEED 10"),
        Duration::from_secs(10),
    );
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);

    let q0 = emu.q();
    let id = c.send(command(ArmCommandKind::MoveTo, "block_place"));
    assert!(
        wait_until(Duration::from_secs(10), || emu.q() != q0),
        "the arm never started moving"
    );
    std::thread::sleep(Duration::from_millis(300));
    let abort = c.send(command(ArmCommandKind::Abort, ""));
    let s = c
        .wait_outcome(abort, Duration::from_secs(5))
        .expect("the ABORT request ends");
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    // The arm is still, short of the target.
    let q1 = emu.q();
    let t = Instant::now();
    while t.elapsed() < Duration::from_millis(500) {
        assert_eq!(emu.q(), q1, "the arm moved after ABORT");
        std::thread::sleep(Duration::from_millis(20));
    }
    let target = {
        let mut lib = hw_emu::puma::Library::default();
        lib.load_path(&arm_common::root().join("models/val2"))
            .unwrap();
        lib.locations["block_place"].to_pose().translation.vector
    };
    let reached = arm_bridge::puma560::forward(&q1).translation.vector;
    assert!(
        (reached - target).norm() > 0.01,
        "the move had already ended"
    );
    // The aborted move failed with the controller's `*Aborted*`: its
    // outcome is in the ring beside the ABORT's, not overwritten by it.
    let s = c
        .wait_outcome(id, Duration::from_secs(1))
        .expect("the aborted move's outcome is kept beside the ABORT's");
    assert_eq!(outcome(&s), ArmOutcome::Failed, "{}", s.message);
    assert!(s.message.as_str().contains("Aborted"), "{}", s.message);
    // A raw "ABORT" monitor line preempts the same way instead of queueing.
    let q2 = emu.q();
    c.send(command(ArmCommandKind::MoveTo, "block_place"));
    assert!(
        wait_until(Duration::from_secs(10), || emu.q() != q2),
        "no second move"
    );
    let raw = c.send(command(ArmCommandKind::Monitor, "abort"));
    let s = c
        .wait_outcome(raw, Duration::from_secs(5))
        .expect("the raw ABORT request ends");
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    let q3 = emu.q();
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(emu.q(), q3, "the arm moved after the raw ABORT");
    // A new move works.
    let s = c.request(
        command(ArmCommandKind::MoveTo, "final_arm_pos"),
        Duration::from_secs(60),
    );
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    emu.shutdown();
}

/// ABORT while nothing runs but the bridge's own WHERE poll (which is in
/// flight most of the time at 9600 baud): answered, and the link stays up —
/// the next WHERE and the next request are not refused as "already
/// running" behind the WHERE the ABORT met (that took the link down).
#[test]
fn abort_while_only_the_where_poll_runs_keeps_the_link_up() {
    let mut setup = Setup::start("armabortidle", |_| vec![]);
    let Setup {
        client: c, bridge, ..
    } = &mut setup;
    for k in 0..12u64 {
        // Spread over the poll's cycle: some meet a WHERE on the line,
        // some none.
        std::thread::sleep(Duration::from_millis(37 * (k % 5) + 5));
        let abort = c.send(command(ArmCommandKind::Abort, ""));
        let s = c
            .wait_outcome(abort, Duration::from_secs(5))
            .unwrap_or_else(|| panic!("ABORT {k} has no outcome\n{}", bridge.stderr()));
        assert_eq!(outcome(&s), ArmOutcome::Done, "ABORT {k}: {}", s.message);
        // The link stays up over the next WHERE polls.
        let end = Instant::now() + Duration::from_millis(150);
        while Instant::now() < end {
            if let Some(s) = c.poll() {
                assert_eq!(
                    s.link_ok,
                    1,
                    "the link went down after ABORT {k}\n{}",
                    bridge.stderr()
                );
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    // And a request after them runs.
    let s = c.request(
        command(ArmCommandKind::Monitor, "SPEED 20"),
        Duration::from_secs(10),
    );
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    assert_eq!(s.link_ok, 1);
}
