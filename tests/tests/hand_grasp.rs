//! GRASP WITH FORCE (docs/dial.md §7) on the default world's cylinder, through
//! the real hand_ctl over cannelloni: thumb and index close until every
//! monitored tendon pair is over the threshold, as the emulator measured it,
//! and neither finger is pressed into the cylinder.
#![allow(clippy::needless_range_loop)]

mod hand_support;

use hand_support::{HandRig, arm_over, robot, world};
use nalgebra::Vector3;
use shm_layout::hand::{HandCommand, HandCommandKind, Outcome};

/// The default world with the hand pointing down around its cylinder, thumb
/// and index straddling it.
pub fn hand_at_cylinder() -> hw_emu::world::World {
    let mut w = world("default.toml");
    let i = w.object_index("cylinder").expect("cylinder");
    let at = w.objects()[i].pose.translation.vector + Vector3::new(0.0, 0.0, 0.05);
    w.set_arm_joints(&arm_over(&robot(), at));
    w
}

/// Fingers open: straight, MCP at its extension limit.
pub const OPEN: [[f64; 4]; 4] = [[0.0, -0.17, 0.0, 0.0]; 4];

#[test]
fn grasp_with_force_closes_on_the_cylinder_until_every_monitored_pair_is_over_threshold() {
    let rig = HandRig::start_at(100.0, hand_at_cylinder(), OPEN, &[]);
    assert_eq!(
        rig.deepest_contact_m(),
        0.0,
        "the open hand straddles the cylinder"
    );
    let threshold_n = 3.0;
    let mut c = HandCommand::new(0, HandCommandKind::Grasp);
    c.joint_mask = 0x0044;
    c.tendon_mask = 0x0044;
    c.force_threshold_n = threshold_n;
    let done = rig.send(c, 20.0);
    assert_eq!(
        done.outcome,
        Outcome::Grasped.as_u8(),
        "{:?}\n{}",
        done.message,
        rig.stderr()
    );
    let emu = rig.emu();
    for f in [0, 1] {
        let diff = emu[f].flexor_n[2] - emu[f].extensor_n[2];
        assert!(
            diff > threshold_n,
            "finger {f}: the emulator's PIP tendon difference is {diff:.2} N"
        );
    }
    let depth = rig.deepest_contact_m();
    assert!(depth > 0.0, "the fingers touch the cylinder");
    assert!(
        depth < 2.5e-3,
        "a finger is {:.2} mm inside the cylinder",
        depth * 1e3
    );
    // The grasp holds: a second later the fingers are still where they stopped.
    let before = rig.emu();
    std::thread::sleep(std::time::Duration::from_millis(500));
    let after = rig.emu();
    for f in [0, 1] {
        assert!((after[f].q_rad[2] - before[f].q_rad[2]).abs() < 0.01);
    }
}

#[test]
fn grasp_with_force_fails_when_a_finger_closes_to_its_limit_without_contact() {
    // The same hand with no object between the fingers (the cylinder far away).
    let rig = HandRig::start(world("default.toml"), OPEN, &[]);
    let mut c = HandCommand::new(0, HandCommandKind::Grasp);
    c.joint_mask = 0x0400;
    c.tendon_mask = 0x0400;
    c.force_threshold_n = 3.0;
    let done = rig.send(c, 30.0);
    assert_eq!(done.outcome, Outcome::Failed.as_u8());
    assert_eq!(
        done.message.as_str(),
        "grasp_force: finger 2 closed to its limit without contact"
    );
    let q = rig.emu()[2].q_rad[2];
    assert!(
        (q - 100f64.to_radians()).abs() < 0.06,
        "finger 2 PIP closed to its limit: {q}"
    );
}

#[test]
fn a_grasp_closing_a_blocked_joint_fails_as_stalled_instead_of_squeezing_forever() {
    // The reproduction: close finger 1's PIP (0x0040) watching its MCP
    // pair (0x0020), with the PIP blocked: no contact the grasp watches comes.
    let rig = HandRig::start(world("default.toml"), OPEN, &[]);
    rig.nodes
        .control(shm_layout::emu::EmuControlKind::BlockJoint, 1, 2, 1.0);
    let mut c = HandCommand::new(0, HandCommandKind::Grasp);
    c.joint_mask = 0x0040;
    c.tendon_mask = 0x0020;
    c.force_threshold_n = 3.0;
    let t0 = std::time::Instant::now();
    let done = rig.send(c, 20.0);
    assert_eq!(done.outcome, Outcome::Failed.as_u8(), "{:?}", done.message);
    let m = done.message.as_str();
    assert!(
        m.starts_with("grasp_force: finger 1 joint 2 stalled")
            && m.contains("no monitored contact"),
        "{m}"
    );
    // Half a second of standing still, not the caller's timeout or the 10 s limit.
    assert!(t0.elapsed().as_secs_f64() < 3.0, "{:?}", t0.elapsed());
    let emu = rig.emu();
    assert!(
        (emu[1].q_rad[2] - OPEN[1][2]).abs() < 1e-6,
        "the PIP stayed blocked"
    );
    // It stopped squeezing: the target comes back to the finger, and stays.
    std::thread::sleep(std::time::Duration::from_millis(300));
    let st = rig.next_state();
    assert!(
        (st.desired_rad[1][2] - st.joint_rad[1][2]).abs() < 0.02,
        "the PIP target stays wound up to {:.2} rad against the block at {:.2}",
        st.desired_rad[1][2],
        st.joint_rad[1][2]
    );
}

#[test]
fn a_grasp_gives_up_at_the_time_limit_it_was_given() {
    // A monitored pair no closing finger can load (finger 3's MCP, not in
    // the closing mask), fingers closing through free space: without a
    // limit this runs until a caller gives up.
    let rig = HandRig::start(world("default.toml"), OPEN, &[]);
    let mut c = HandCommand::new(0, HandCommandKind::Grasp);
    c.joint_mask = 0x0040;
    c.tendon_mask = 0x2000;
    c.force_threshold_n = 3.0;
    c.duration_s = 1.0;
    let done = rig.send(c, 20.0);
    assert_eq!(done.outcome, Outcome::Failed.as_u8(), "{:?}", done.message);
    assert_eq!(
        done.message.as_str(),
        "grasp_force: no grasp within its 1.0 s limit"
    );
    let cycles = done.ended_cycle - done.accepted_cycle;
    assert!((240..=260).contains(&cycles), "{cycles} cycles at 250 Hz");
}
