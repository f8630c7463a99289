//! Faults on the hand bus, injected into the emulated finger nodes, against
//! the real hand_ctl: random frame loss (the loop goes on, losses counted), a
//! node falling silent (reported, its finger holds while the others move),
//! hand_ctl killed mid-trajectory (the nodes hold on their own within 50 ms
//! of the last command), corrupt datagrams (counted, ignored).
#![allow(clippy::needless_range_loop)]

mod hand_support;

use std::time::Duration;

use dex_tests::wait_until;
use hand_ctl::protocol::{fault_bit, node_state};
use hand_support::{HandRig, world};
use hw_emu::finger_nodes::node::WATCHDOG_NS;
use shm_layout::emu::EmuControlKind;
use shm_layout::hand::{HandCommand, HandCommandKind, Outcome};

const START: [[f64; 4]; 4] = [[0.0, 0.1, 0.1, 0.1]; 4];

fn pose(name: &str, duration_s: f64) -> HandCommand {
    let mut c = HandCommand::new(0, HandCommandKind::TrajectoryPose);
    c.pose.set(name);
    c.duration_s = duration_s;
    c
}

#[test]
fn ten_percent_frame_loss_is_counted_and_the_servo_goes_on() {
    let rig = HandRig::start(world("default.toml"), START, &[]);
    rig.nodes.control(EmuControlKind::DropFraction, 0, 0, 0.1);
    let before = rig.next_state();
    let s = rig.send(pose("3_fing_preshape", 1.0), 10.0);
    assert_eq!(s.outcome, Outcome::Reached.as_u8(), "{:?}", s.message);
    std::thread::sleep(Duration::from_millis(500));
    let after = rig.next_state();
    let cycles = after.cycle - before.cycle;
    let missed: u64 = (0..4)
        .map(|f| after.node[f].frames_missed - before.node[f].frames_missed)
        .sum();
    // A tenth of the 12 state frames a cycle, each counted once (binomial:
    // ±0.3 of it is seven standard deviations). It may count more: on a
    // machine running other real-time sets beside this test, the nodes'
    // thread (in the test process, SCHED_FIFO 60: below the other sets'
    // servos and nodes) now and then answers a whole cycle late, 12 frames
    // at once; up to 5 % of the cycles may,
    // still well below what counting each loss twice would add (10 %).
    let expected = 0.1 * 12.0 * cycles as f64;
    let stalls = 12.0 * (0.05 * cycles as f64).ceil();
    assert!(
        (missed as f64) > 0.7 * expected && (missed as f64) < 1.3 * expected + stalls,
        "{missed} state frames counted missing over {cycles} cycles at 10% loss"
    );
    for f in 0..4 {
        assert_eq!(
            after.node[f].host_faulted, 0,
            "finger {f} faulted by random loss"
        );
    }
    assert!(rig.nodes.frames_dropped() > 0);
    // The pose arrived in spite of the loss (last values kept for lost frames).
    let q = rig.emu();
    assert!(
        (q[3].q_rad[2] - 70f64.to_radians()).abs() < 0.03,
        "{}",
        q[3].q_rad[2]
    );
}

#[test]
fn a_silent_node_is_reported_and_its_finger_holds_while_the_others_move() {
    let rig = HandRig::start(world("default.toml"), START, &[]);
    rig.nodes.control(EmuControlKind::SilenceNode, 2, 0, 1.0);
    assert!(
        wait_until(Duration::from_secs(2), || rig.next_state().node[2]
            .host_faulted
            == 1),
        "node 2 not reported faulted"
    );
    let held = rig.emu()[2].q_rad;
    let s = rig.send(pose("fist", 1.0), 10.0);
    // The others close; the move fails, naming the finger that held.
    assert_eq!(s.outcome, Outcome::Failed.as_u8(), "{:?}", s.message);
    assert!(
        s.message.as_str().starts_with("finger 2 faulted and held"),
        "{:?}",
        s.message
    );
    std::thread::sleep(Duration::from_millis(300));
    let q = rig.emu();
    for j in 0..4 {
        assert!(
            (q[2].q_rad[j] - held[j]).abs() < 1e-3,
            "silent finger 2 joint {j} moved"
        );
    }
    assert!(
        (q[1].q_rad[2] - 90f64.to_radians()).abs() < 0.03,
        "finger 1 closed: {}",
        q[1].q_rad[2]
    );
    let st = rig.next_state();
    assert_eq!(st.node[2].host_faulted, 1);
    assert_eq!(
        (
            st.node[0].host_faulted,
            st.node[1].host_faulted,
            st.node[3].host_faulted
        ),
        (0, 0, 0)
    );
    // It answers again: taken back after a run of complete cycles.
    rig.nodes.control(EmuControlKind::SilenceNode, 2, 0, 0.0);
    assert!(wait_until(Duration::from_secs(2), || rig.next_state().node
        [2]
    .host_faulted
        == 0));
}

#[test]
fn a_faulted_node_is_published_and_holds() {
    let rig = HandRig::start(world("default.toml"), START, &[]);
    rig.nodes.control(
        EmuControlKind::FaultNode,
        3,
        0,
        f64::from(fault_bit::OVER_TEMPERATURE),
    );
    assert!(wait_until(Duration::from_secs(2), || {
        let n = rig.next_state().node[3];
        n.state == node_state::FAULT && n.fault_bits & fault_bit::OVER_TEMPERATURE != 0
    }));
    let held = rig.emu()[3].q_rad;
    let s = rig.send(pose("fist", 0.5), 10.0);
    assert_eq!(s.outcome, Outcome::Failed.as_u8(), "{:?}", s.message);
    assert!(
        s.message.as_str().starts_with("finger 3 faulted and held"),
        "{:?}",
        s.message
    );
    std::thread::sleep(Duration::from_millis(200));
    for j in 0..4 {
        assert!((rig.emu()[3].q_rad[j] - held[j]).abs() < 1e-3);
    }
}

#[test]
fn killed_mid_trajectory_the_nodes_hold_within_50ms_of_the_last_command() {
    let mut rig = HandRig::start(world("default.toml"), START, &[]);
    let p = rig.prefix.clone();
    let _mover = std::thread::spawn(move || {
        let _ = hand_ctl::cli::send_and_wait(&p, pose("fist", 3.0), Duration::from_secs(5));
    });
    assert!(
        wait_until(Duration::from_secs(3), || rig.emu()[1].q_rad[2] > 0.3),
        "the fingers move"
    );
    rig.hand
        .as_ref()
        .expect("hand_ctl")
        .signal(nix::sys::signal::Signal::SIGKILL);
    assert!(wait_until(Duration::from_secs(2), || rig
        .emu()
        .iter()
        .all(|n| n.tripped_ns != 0)));
    let r = rig.emu();
    for (f, n) in r.iter().enumerate() {
        assert_eq!(n.state, node_state::HOLD, "finger {f}");
        assert_ne!(n.fault_bits & fault_bit::COMMAND_TIMEOUT, 0, "finger {f}");
        let after_ms = (n.tripped_ns - n.last_cmd_ns) as f64 / 1e6;
        // The node checks between frames every 2 ms; allow for a loaded test machine.
        assert!(
            n.tripped_ns - n.last_cmd_ns <= WATCHDOG_NS + 10_000_000,
            "finger {f} held {after_ms:.1} ms after its last command"
        );
    }
    rig.hand.take();
}

#[test]
fn corrupt_datagrams_are_counted_and_ignored() {
    let mut rig = HandRig::start(world("default.toml"), START, &[]);
    // One at a time: a node is faulted after 3 cycles in a row without its state
    // frames, and on a loaded test machine an answer is now and then late as well;
    // two corrupt in a row plus one late would be a fault the test did not mean.
    for _ in 0..20 {
        rig.nodes
            .control(EmuControlKind::CorruptDatagrams, 0, 0, 1.0);
        std::thread::sleep(Duration::from_millis(30));
    }
    let st = rig.next_state();
    for f in 0..4 {
        assert_eq!(st.node[f].host_faulted, 0, "a bad datagram faults nobody");
    }
    let s = rig.send(pose("open_hand", 0.3), 10.0);
    assert_eq!(s.outcome, Outcome::Reached.as_u8(), "the servo goes on");
    let mut hand = rig.hand.take().expect("hand_ctl");
    hand.signal(nix::sys::signal::Signal::SIGTERM);
    assert!(
        hand.wait_exit(Duration::from_secs(5))
            .is_some_and(|s| s.success()),
        "{}",
        hand.stderr()
    );
    let err = hand.stderr();
    let line = err
        .lines()
        .find(|l| l.contains("corrupt datagrams"))
        .unwrap_or_else(|| panic!("{err}"));
    let n: u64 = line
        .split(", ")
        .find(|p| p.ends_with("corrupt datagrams"))
        .and_then(|p| p.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    assert!(n >= 20, "{n} corrupt datagrams counted: {line}");
}

#[test]
fn the_emergency_stop_holds_the_hand_within_a_cycle_and_refuses_requests_until_cleared() {
    let rig = HandRig::start(world("default.toml"), START, &[]);
    let p = rig.prefix.clone();
    let mover = std::thread::spawn(move || {
        hand_ctl::cli::send_and_wait(&p, pose("fist", 3.0), Duration::from_secs(10)).expect("move")
    });
    assert!(
        wait_until(Duration::from_secs(3), || rig.emu()[1].q_rad[2] > 0.3),
        "the fingers move"
    );
    dex_runtime::process::publish_estop(&rig.ipc, true, "test").expect("estop");
    let s = mover.join().expect("mover");
    assert_eq!(s.outcome, Outcome::Failed.as_u8());
    assert_eq!(s.message.as_str(), "emergency stop");
    let st = rig.next_state();
    assert_eq!(st.estop, 1);
    std::thread::sleep(Duration::from_millis(300));
    let a = rig.emu();
    std::thread::sleep(Duration::from_millis(300));
    let b = rig.emu();
    for f in 0..4 {
        for j in 0..4 {
            assert!(
                (a[f].q_rad[j] - b[f].q_rad[j]).abs() < 1e-3,
                "finger {f} joint {j} holds"
            );
        }
    }
    let refused = rig.send(pose("open_hand", 0.5), 5.0);
    assert_eq!(refused.outcome, Outcome::Failed.as_u8());
    assert!(
        refused
            .message
            .as_str()
            .starts_with("emergency stop latched"),
        "{:?}",
        refused.message
    );
    dex_runtime::process::publish_estop(&rig.ipc, false, "test").expect("clear");
    assert!(wait_until(Duration::from_secs(2), || rig
        .next_state()
        .estop
        == 0));
    let s = rig.send(pose("open_hand", 0.5), 5.0);
    assert_eq!(s.outcome, Outcome::Reached.as_u8(), "{:?}", s.message);
}

fn clear() -> HandCommand {
    HandCommand::new(0, HandCommandKind::Clear)
}

#[test]
fn the_command_timeout_bits_of_a_host_stall_are_cleared_by_the_next_request() {
    let rig = HandRig::start(world("default.toml"), START, &[]);
    // A 150 ms stall of the host: every node's watchdog trips (bit 0).
    let hand = rig.hand.as_ref().expect("hand_ctl");
    hand.signal(nix::sys::signal::Signal::SIGSTOP);
    std::thread::sleep(Duration::from_millis(150));
    hand.signal(nix::sys::signal::Signal::SIGCONT);
    assert!(
        wait_until(Duration::from_secs(2), || {
            let s = rig.next_state();
            (0..4).all(|f| s.node[f].fault_bits & fault_bit::COMMAND_TIMEOUT != 0)
        }),
        "the stall did not trip the watchdogs"
    );
    // The condition is gone (the host commands again): a new request clears it.
    let s = rig.send(pose("open_hand", 0.3), 10.0);
    assert_eq!(s.outcome, Outcome::Reached.as_u8(), "{:?}", s.message);
    assert!(
        wait_until(Duration::from_secs(1), || {
            let s = rig.next_state();
            (0..4).all(|f| s.node[f].fault_bits == 0)
        }),
        "fault bits after the request: {:?}",
        rig.next_state().node.map(|n| n.fault_bits)
    );
    for (f, n) in rig.emu().iter().enumerate() {
        assert_eq!(
            n.fault_bits, 0,
            "finger {f}: the node still latches its bits"
        );
    }
}

#[test]
fn a_node_reporting_the_joint_limit_bit_holds_its_finger_and_clear_takes_it_back() {
    // Finger 1's node allows its PIP only to 1.0 rad, less than the model's
    // limit: a command the servo thinks is fine makes the node latch bit 2.
    let rig = HandRig::start_with(250.0, world("default.toml"), START, &[], |c| {
        c.params[1].upper_rad[2] = 1.0;
    });
    let mut c = HandCommand::new(0, HandCommandKind::TrajectoryJoint);
    c.finger_mask = 0b0110;
    c.target_rad[1] = [0.0, 0.3, 1.3, 0.3];
    c.target_rad[2] = [0.0, 0.3, 1.3, 0.3];
    c.duration_s = 1.0;
    let s = rig.send(c, 10.0);
    assert_eq!(s.outcome, Outcome::Failed.as_u8(), "{:?}", s.message);
    assert_eq!(
        s.message.as_str(),
        "finger 1 faulted and held (joint limit (bit 2)); the others: trajectory ended"
    );
    assert_eq!(s.finger_outcome[1], Outcome::Failed.as_u8());
    let st = rig.next_state();
    assert_eq!(st.fingers[1].held_for, fault_bit::JOINT_LIMIT);
    assert_eq!(st.fingers[1].frozen, 1);
    assert_ne!(st.node[1].fault_bits & fault_bit::JOINT_LIMIT, 0);
    // Finger 1 holds where it was when the node spoke up (its target no
    // longer the trajectory's 1.3 rad); finger 2 went on.
    let q = rig.emu();
    assert!(
        st.desired_rad[1][2] <= 1.0 && (st.desired_rad[1][2] - q[1].q_rad[2]).abs() < 0.05,
        "finger 1 target {:.3} at {:.3}",
        st.desired_rad[1][2],
        q[1].q_rad[2]
    );
    assert!(
        (q[2].q_rad[2] - 1.3).abs() < 0.03,
        "finger 2: {:?}",
        q[2].q_rad
    );
    // `dexctl hand clear`: the bit is gone and the finger is taken back.
    let s = rig.send(clear(), 5.0);
    assert_eq!(s.outcome, Outcome::Reached.as_u8(), "{:?}", s.message);
    assert_eq!(s.message.as_str(), "fault bits cleared");
    assert!(wait_until(Duration::from_secs(1), || {
        let st = rig.next_state();
        st.node[1].fault_bits == 0 && st.fingers[1].frozen == 0 && st.fingers[1].held_for == 0
    }));
    assert_eq!(rig.emu()[1].fault_bits, 0);
}

#[test]
fn clear_names_the_bits_a_node_keeps_reporting() {
    let rig = HandRig::start(world("default.toml"), START, &[]);
    rig.nodes.control(
        EmuControlKind::FaultNode,
        3,
        0,
        f64::from(fault_bit::OVER_TEMPERATURE),
    );
    assert!(wait_until(Duration::from_secs(2), || {
        rig.next_state().node[3].fault_bits != 0
    }));
    let s = rig.send(clear(), 5.0);
    assert_eq!(s.outcome, Outcome::Failed.as_u8(), "{:?}", s.message);
    assert_eq!(
        s.message.as_str(),
        "finger 3 still reports over-temperature (bit 3)"
    );
    // Cooled down: the node is taken back without a restart.
    rig.nodes.control(EmuControlKind::FaultNode, 3, 0, 0.0);
    let s = rig.send(clear(), 5.0);
    assert_eq!(s.outcome, Outcome::Reached.as_u8(), "{:?}", s.message);
    let s = rig.send(pose("3_fing_preshape", 0.5), 10.0);
    assert_eq!(s.outcome, Outcome::Reached.as_u8(), "{:?}", s.message);
}

#[test]
fn hold_puts_every_node_in_hold_mode() {
    let rig = HandRig::start(world("default.toml"), START, &[]);
    let s = rig.send(HandCommand::new(0, HandCommandKind::Hold), 5.0);
    assert_eq!(s.outcome, Outcome::Reached.as_u8(), "{:?}", s.message);
    assert!(
        wait_until(Duration::from_secs(1), || rig
            .emu()
            .iter()
            .all(|n| n.state == node_state::HOLD)),
        "node states after hold: {:?}",
        rig.emu().map(|n| n.state)
    );
    // The next motion takes the nodes back to servo mode.
    let s = rig.send(pose("open_hand", 0.3), 10.0);
    assert_eq!(s.outcome, Outcome::Reached.as_u8(), "{:?}", s.message);
    assert!(rig.emu().iter().all(|n| n.state == node_state::SERVO));
}

#[test]
fn a_node_silent_for_a_moment_rejoins_the_trajectory_and_the_move_succeeds() {
    let rig = HandRig::start(world("default.toml"), START, &[]);
    let p = rig.prefix.clone();
    let mover = std::thread::spawn(move || {
        hand_ctl::cli::send_and_wait(&p, pose("fist", 2.0), Duration::from_secs(10))
    });
    assert!(
        wait_until(Duration::from_secs(3), || rig.emu()[2].q_rad[2] > 0.3),
        "the fingers move"
    );
    rig.nodes.control(EmuControlKind::SilenceNode, 2, 0, 1.0);
    assert!(
        wait_until(Duration::from_secs(1), || rig.next_state().node[2]
            .host_faulted
            == 1),
        "node 2 not faulted for silence"
    );
    rig.nodes.control(EmuControlKind::SilenceNode, 2, 0, 0.0);
    let s = mover.join().expect("mover").expect("the move ends");
    assert_eq!(s.outcome, Outcome::Reached.as_u8(), "{:?}", s.message);
    assert!(
        (rig.emu()[2].q_rad[2] - 90f64.to_radians()).abs() < 0.03,
        "finger 2 closed with the others: {:?}",
        rig.emu()[2].q_rad
    );
}

#[test]
fn a_node_silent_for_a_moment_during_a_guarded_position_move_gives_no_false_contact() {
    let rig = HandRig::start(world("default.toml"), START, &[]);
    let p = rig.prefix.clone();
    let mover = std::thread::spawn(move || {
        let mut c = HandCommand::new(0, HandCommandKind::Guarded);
        c.contact = shm_layout::hand::ContactKind::Position.as_u8();
        c.finger_mask = 0b1000;
        c.target_rad[3] = [0.0, 0.8, 1.0, 0.6];
        c.duration_s = 2.0;
        hand_ctl::cli::send_and_wait(&p, c, Duration::from_secs(10))
    });
    assert!(
        wait_until(Duration::from_secs(3), || rig.emu()[3].q_rad[2] > 0.3),
        "finger 3 moves"
    );
    rig.nodes.control(EmuControlKind::SilenceNode, 3, 0, 1.0);
    assert!(
        wait_until(Duration::from_secs(1), || rig.next_state().node[3]
            .host_faulted
            == 1),
        "node 3 not faulted for silence"
    );
    std::thread::sleep(Duration::from_millis(200));
    rig.nodes.control(EmuControlKind::SilenceNode, 3, 0, 0.0);
    let s = mover.join().expect("mover").expect("the move ends");
    assert_eq!(s.outcome, Outcome::Reached.as_u8(), "{:?}", s.message);
    assert_eq!(s.finger_outcome[3], Outcome::Reached.as_u8());
    assert!((rig.emu()[3].q_rad[2] - 1.0).abs() < 0.03);
}

#[test]
fn measured_angles_beyond_the_model_limits_are_flagged_in_hand_state() {
    // Finger 2's node lets its DIP go further than the model says it can.
    let rig = HandRig::start_with(250.0, world("default.toml"), START, &[], |c| {
        c.params[2].upper_rad[3] += 0.3;
    });
    let s = rig.send(HandCommand::new(0, HandCommandKind::Relax), 5.0);
    assert_eq!(s.outcome, Outcome::Reached.as_u8(), "{:?}", s.message);
    assert_eq!(rig.next_state().fingers[2].beyond_limits, 0);
    // Someone pushes the relaxed finger past the model's limit.
    rig.nodes.control(EmuControlKind::PushJoint, 2, 3, 1.6);
    assert!(
        wait_until(Duration::from_secs(1), || rig.next_state().fingers[2]
            .beyond_limits
            == 0b1000),
        "flags {:?} at {:?}",
        rig.next_state().fingers[2],
        rig.next_state().joint_rad[2]
    );
}
