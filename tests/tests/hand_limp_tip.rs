//! LIMP and the Cartesian fingertip trajectory through the real hand_ctl
//! over cannelloni, as the emulator measured them: a limp joint stays where
//! a push left it while a held one springs back; a fingertip moved in the
//! palm frame stays within 1 mm of the straight line.
#![allow(clippy::needless_range_loop)]

mod hand_support;

use std::time::Duration;

use dex_tests::wait_until;
use hand_support::{HandRig, robot, world};
use shm_layout::emu::EmuControlKind;
use shm_layout::hand::{HandCommand, HandCommandKind, Outcome};

const START: [[f64; 4]; 4] = [[0.0, 0.3, 0.5, 0.3]; 4];

#[test]
fn limp_joints_follow_a_push_and_the_others_hold() {
    let rig = HandRig::start(world("default.toml"), START, &[]);
    let mut c = HandCommand::new(0, HandCommandKind::Limp);
    c.joint_mask = 0x0020; // index MCP
    let s = rig.send(c, 5.0);
    assert_eq!(
        s.outcome,
        Outcome::Running.as_u8(),
        "limp runs until replaced"
    );
    rig.nodes.control(EmuControlKind::PushJoint, 1, 1, 0.3);
    rig.nodes.control(EmuControlKind::PushJoint, 2, 1, 0.3);
    std::thread::sleep(Duration::from_millis(600));
    let q = rig.emu();
    assert!(
        (q[1].q_rad[1] - 0.6).abs() < 0.02,
        "the limp index MCP stayed where pushed: {}",
        q[1].q_rad[1]
    );
    assert!(
        (q[2].q_rad[1] - 0.3).abs() < 0.02,
        "the held middle MCP went back: {}",
        q[2].q_rad[1]
    );
    let st = rig.next_state();
    assert!(
        (st.desired_rad[1][1] - 0.6).abs() < 0.02,
        "desired follows actual: {}",
        st.desired_rad[1][1]
    );
    // HOLD ends the limp: it is preempted, and the index stays at 0.6.
    let s = rig.send(HandCommand::new(0, HandCommandKind::Hold), 5.0);
    assert_eq!(s.outcome, Outcome::Reached.as_u8());
    rig.nodes.control(EmuControlKind::PushJoint, 1, 1, -0.2);
    std::thread::sleep(Duration::from_millis(600));
    assert!(
        (rig.emu()[1].q_rad[1] - 0.6).abs() < 0.02,
        "held again: {}",
        rig.emu()[1].q_rad[1]
    );
}

#[test]
fn a_cartesian_fingertip_trajectory_stays_within_1mm_of_the_straight_line() {
    let rig = HandRig::start(world("default.toml"), START, &[]);
    let r = robot();
    let a = r.fingertip_in_palm(1, &START[1]);
    let b = r.fingertip_in_palm(1, &[0.15, 0.7, 0.9, 0.5]);
    assert!(
        (b - a).norm() > 0.02,
        "a move of some length: {} m",
        (b - a).norm()
    );
    let mut c = HandCommand::new(0, HandCommandKind::TrajectoryTip);
    c.finger_mask = 0b0010;
    c.tip_m[1] = [b.x, b.y, b.z];
    c.duration_s = 2.0;
    let p = rig.prefix.clone();
    let h = std::thread::spawn(move || {
        hand_ctl::cli::send_and_wait(&p, c, Duration::from_secs(10)).expect("tip move")
    });
    let dir = (b - a).normalize();
    let mut worst = 0.0f64;
    let mut samples = 0;
    while !h.is_finished() {
        let q = rig.emu()[1].q_rad;
        let t = r.fingertip_in_palm(1, &q);
        let along = (t - a).dot(&dir);
        let off = ((t - a) - dir * along).norm();
        worst = worst.max(off);
        samples += 1;
        std::thread::sleep(Duration::from_millis(5));
    }
    let s = h.join().expect("join");
    assert_eq!(s.outcome, Outcome::Reached.as_u8(), "{:?}", s.message);
    assert!(samples > 100, "{samples} samples");
    assert!(
        worst < 1e-3,
        "the measured fingertip left the line by {:.3} mm",
        worst * 1e3
    );
    let settled = wait_until(Duration::from_secs(2), || {
        (r.fingertip_in_palm(1, &rig.emu()[1].q_rad) - b).norm() < 1e-3
    });
    let e = rig.emu()[1];
    let st = rig.next_state();
    assert!(
        settled,
        "the fingertip is {:.3} mm from its target 2 s after the move; joints {:?} rad, node target {:?}, \
         hand_ctl desired {:?} (tip {:.3} mm off), node state {} faults {:#04x}",
        (r.fingertip_in_palm(1, &e.q_rad) - b).norm() * 1e3,
        e.q_rad,
        e.target_rad,
        st.desired_rad[1],
        (r.fingertip_in_palm(1, &st.desired_rad[1]) - b).norm() * 1e3,
        e.state,
        e.fault_bits
    );
}
