//! The shipped default world on the shipped robot: with the hand pointing
//! down over the block (arm joints from a damped least-squares IK on the
//! model), thumb and index close on it, the arm lifts it, and opening the
//! fingers drops it back onto the table.

use crate::world::hand::{JointVector, finger_joint};
use crate::world::{HandModel, World};
use kinematics::Robot;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::f64::consts::PI;

fn robot() -> Robot {
    match Robot::from_urdf_file(&Robot::default_model_path()) {
        Ok(r) => r,
        Err(e) => panic!("{e}"),
    }
}

/// Where thumb and index pinch, in the palm frame (m): between their pads
/// and clear of the middle finger.
const PINCH_IN_PALM: [f64; 3] = [0.03, -0.0225, 0.195];

/// Arm joints putting the palm pointing straight down, turned `twist` rad
/// about the vertical, with the pinch point at `at` (base frame), from `q`
/// on (damped least squares on the arm joints).
fn arm_ik(robot: &Robot, q: &JointVector, at: Vector3<f64>, twist: f64) -> JointVector {
    arm_ik_tilted(robot, q, at, twist, 0.0)
}

/// As [`arm_ik`], the hand also tilted `tilt` rad about the base x axis
/// through the pinch point (pouring).
fn arm_ik_tilted(
    robot: &Robot,
    q: &JointVector,
    at: Vector3<f64>,
    twist: f64,
    tilt: f64,
) -> JointVector {
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), twist)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI);
    let target = Isometry3::from_parts(
        Translation3::from(at - down * Vector3::from(PINCH_IN_PALM)),
        down,
    );
    let mut full = vec![0.0; robot.dof()];
    full[..22].copy_from_slice(q);
    let arm = robot
        .palm_ik(&target, &full)
        .unwrap_or_else(|e| panic!("IK did not reach {at} turned {twist} rad: {e}"));
    full[..6].copy_from_slice(&arm);
    let mut out = *q;
    out[..6].copy_from_slice(&full[..6]);
    let palm = *robot.forward(&full).link(robot.palm_link());
    let miss = (palm.translation.vector - target.translation.vector).norm();
    let turn = palm.rotation.angle_to(&target.rotation);
    assert!(
        miss < 1e-6 && turn < 1e-6,
        "IK did not reach {at} turned {twist} rad: {miss} m, {turn} rad off"
    );
    out
}

/// The shipped world `name` on the model hand.
fn shipped(robot: &Robot, name: &str) -> World {
    let hand = match HandModel::from_robot(robot.clone()) {
        Ok(h) => h,
        Err(e) => panic!("{e}"),
    };
    let path = kinematics::project_path("models/worlds").join(name);
    match World::from_file(&path, hand) {
        Ok(w) => w,
        Err(e) => panic!("{e}"),
    }
}

/// Sets thumb and index MCP to `a` (rad).
fn pinch_to(q: &mut JointVector, a: f64) {
    q[finger_joint(0, 1)] = a;
    q[finger_joint(1, 1)] = a;
}

/// Moves the arm joints linearly from `q` to `to` over `n` steps.
fn arm_to(w: &mut World, q: &mut JointVector, to: &JointVector, n: usize) {
    let from = *q;
    for k in 1..=n {
        let s = k as f64 / n as f64;
        for i in 0..6 {
            q[i] = from[i] + s * (to[i] - from[i]);
        }
        w.set_joints(q);
        w.step(0.004);
    }
}

/// Closes thumb and index from their extension limit until object `i` is
/// held; the MCP angle it took.
fn close_until_held(w: &mut World, q: &mut JointVector, i: usize) -> Option<f64> {
    for k in 0..60 {
        let a = -0.17 + 0.005 * k as f64;
        pinch_to(q, a);
        w.set_joints(q);
        w.step(0.004);
        if w.objects()[i].held_by() == 0b11 {
            return Some(a);
        }
    }
    None
}

/// Joints a little way from the arm's singularities, for IK to start from.
const ARM_SEED: [f64; 6] = [0.2, 0.3, -2.9, 0.0, -0.3, 0.0];

#[test]
fn the_model_hand_picks_up_the_default_block_and_drops_it_back() {
    let r = robot();
    let mut w = shipped(&r, "default.toml");
    let b = w.object_index("block").unwrap_or(usize::MAX);
    let start = w.objects()[b].pose.translation.vector;
    let centre = start + Vector3::new(0.0, 0.0, 0.02);
    // Arm over the block, thumb and index opened to their extension limit.
    let mut q = [0.0; 22];
    q[..6].copy_from_slice(&ARM_SEED);
    q = arm_ik(&r, &q, centre, 0.0);
    pinch_to(&mut q, -0.17);
    w.set_joints(&q);
    w.step(0.004);
    assert!(
        w.contacts().is_empty(),
        "the open hand straddles the block: {:?}",
        w.contacts()
    );
    let closed_at = close_until_held(&mut w, &mut q, b);
    assert!(
        closed_at.is_some_and(|a| a < -0.05),
        "pinched before the fingers straighten: {closed_at:?}"
    );
    let up = arm_ik(&r, &q, centre + Vector3::new(0.0, 0.0, 0.1), 0.0);
    arm_to(&mut w, &mut q, &up, 50);
    let lifted = w.objects()[b].pose.translation.vector;
    assert!(
        (lifted - (start + Vector3::new(0.0, 0.0, 0.1))).norm() < 2e-3,
        "{lifted}"
    );
    pinch_to(&mut q, -0.17);
    w.set_joints(&q);
    for _ in 0..100 {
        w.step(0.004);
    }
    let out = w.outcome();
    let o = out.object("block").cloned();
    assert!(o.as_ref().is_some_and(|o| o.on_table), "{o:?}");
    let end = w.objects()[b].pose.translation.vector;
    assert!(
        (end - start).norm() < 2e-3,
        "back where it was: {end} vs {start}"
    );
}

#[test]
fn the_model_hand_unscrews_the_shipped_bulb_by_twists_about_its_axis_then_lifts_it_out() {
    let r = robot();
    let mut w = shipped(&r, "light_bulb.toml");
    let b = w.object_index("bulb").unwrap_or(usize::MAX);
    let seated = w.objects()[b].pose.translation.vector;
    let Some(free_after) = w.objects()[b].socket.as_ref().map(|s| s.free_after_deg) else {
        panic!("the bulb has a socket");
    };
    // Pinch the glass at its equator: 85 mm tall, 20 mm radius.
    let glass = seated + Vector3::new(0.0, 0.0, 0.065);
    let mut q = [0.0; 22];
    q[..6].copy_from_slice(&ARM_SEED);
    q = arm_ik(&r, &q, glass, 0.0);
    pinch_to(&mut q, -0.17);
    w.set_joints(&q);
    w.step(0.004);
    assert!(w.contacts().is_empty(), "{:?}", w.contacts());
    let turn = 100f64.to_radians();
    let mut cycles = 0;
    while w.objects()[b].in_socket() {
        cycles += 1;
        assert!(cycles <= 8, "still in its socket after {cycles} twists");
        let held = close_until_held(&mut w, &mut q, b);
        assert!(held.is_some(), "cycle {cycles}: {:?}", w.contacts());
        let grip = q;
        let gripped = w.joint_contact_torques()[0][0];
        // Twist counter-clockwise about the bulb's axis, in small IK steps.
        for k in 1..=15 {
            let to = arm_ik(&r, &q, glass, turn * k as f64 / 15.0);
            arm_to(&mut w, &mut q, &to, 2);
            assert_eq!(w.objects()[b].held_by(), 0b11, "cycle {cycles} step {k}");
        }
        // While the thread holds, its friction stays wound up in the grip
        // and loads the thumb's abduction (about 0.075 N·m); once it lets go
        // only the grip's own shift with the last turn remains (~0.01).
        let wound = (w.joint_contact_torques()[0][0] - gripped).abs();
        if w.objects()[b].in_socket() {
            assert!(wound > 0.05, "cycle {cycles}: thread torque {wound} N·m");
        } else {
            assert!(wound < 0.025, "cycle {cycles}: free bulb {wound} N·m");
        }
        assert!(
            w.objects()[b].held_by() == 0b11,
            "cycle {cycles}: let go while twisting"
        );
        // Ungrasp, turn back with the hand open.
        pinch_to(&mut q, -0.17);
        w.set_joints(&q);
        w.step(0.004);
        assert_eq!(w.objects()[b].held_by(), 0, "cycle {cycles}");
        let back = [grip[0], grip[1], grip[2], grip[3], grip[4], grip[5]];
        let mut to = q;
        to[..6].copy_from_slice(&back);
        arm_to(&mut w, &mut q, &to, 20);
    }
    let deg = w.outcome().object("bulb").map_or(0.0, |o| o.unscrewed_deg);
    assert!(
        deg >= free_after && cycles == (free_after / 100.0).ceil() as usize,
        "{deg}° in {cycles}"
    );
    // Grasp once more and lift it out.
    assert!(close_until_held(&mut w, &mut q, b).is_some());
    let up = arm_ik(&r, &q, glass + Vector3::new(0.0, 0.0, 0.1), 0.0);
    arm_to(&mut w, &mut q, &up, 50);
    let out = w.outcome();
    let o = out.object("bulb").cloned();
    assert!(
        o.as_ref()
            .is_some_and(|o| !o.in_socket && o.position_m[2] > seated.z + 0.09),
        "{o:?}"
    );
}

#[test]
fn the_model_hand_lifts_the_lid_off_sets_it_down_and_pours_the_pitcher() {
    let r = robot();
    let mut w = shipped(&r, "pitcher.toml");
    let (p, l) = (w.object_index("pitcher"), w.object_index("lid"));
    let (Some(p), Some(l)) = (p, l) else {
        panic!("pitcher and lid")
    };
    // The knob spans 228–253 mm; pinch it high so the fingertips clear the disc.
    let knob = w.objects()[l].pose.translation.vector + Vector3::new(0.0, 0.0, 0.0275);
    let mut q = [0.0; 22];
    q[..6].copy_from_slice(&ARM_SEED);
    q = arm_ik(&r, &q, knob, 0.0);
    pinch_to(&mut q, -0.17);
    w.set_joints(&q);
    w.step(0.004);
    assert!(w.contacts().is_empty(), "{:?}", w.contacts());
    assert!(
        close_until_held(&mut w, &mut q, l).is_some(),
        "{:?}",
        w.contacts()
    );
    // Up, aside, down onto the table (1 mm too far), let go.
    for to in [
        knob + Vector3::new(0.0, 0.0, 0.08),
        knob + Vector3::new(0.0, 0.15, 0.08),
    ] {
        let to = arm_ik(&r, &q, to, 0.0);
        arm_to(&mut w, &mut q, &to, 40);
    }
    let down = knob + Vector3::new(0.0, 0.15, -(0.22 - 0.10) - 0.001);
    let to = arm_ik(&r, &q, down, 0.0);
    arm_to(&mut w, &mut q, &to, 40);
    pinch_to(&mut q, -0.17);
    w.set_joints(&q);
    for _ in 0..20 {
        w.step(0.004);
    }
    let out = w.outcome();
    let lid = out.objects[l].clone();
    assert!(
        lid.on_table && (lid.position_m[1] - 0.15).abs() < 2e-3,
        "{lid:?}"
    );
    assert!(out.objects[p].on_table && out.objects[p].max_tilt_deg < 1e-6);
    // Grasp the pitcher 20 mm below its rim, lift, pour, put it back.
    let rim = w.objects()[p].pose.translation.vector + Vector3::new(0.0, 0.0, 0.10);
    let up = arm_ik(&r, &q, rim + Vector3::new(0.0, 0.0, 0.1), 0.0);
    arm_to(&mut w, &mut q, &up, 40);
    let to = arm_ik(&r, &q, rim, 0.0);
    arm_to(&mut w, &mut q, &to, 40);
    assert!(w.contacts().is_empty(), "{:?}", w.contacts());
    assert!(
        close_until_held(&mut w, &mut q, p).is_some(),
        "{:?}",
        w.contacts()
    );
    let lifted = rim + Vector3::new(0.0, 0.0, 0.1);
    let to = arm_ik(&r, &q, lifted, 0.0);
    arm_to(&mut w, &mut q, &to, 40);
    for k in (1..=20).chain((0..20).rev()) {
        let to = arm_ik_tilted(&r, &q, lifted, 0.0, 1.8 * k as f64 / 20.0);
        arm_to(&mut w, &mut q, &to, 2);
        assert_eq!(w.objects()[p].held_by(), 0b11, "pouring, step {k}");
    }
    let to = arm_ik(&r, &q, rim, 0.0);
    arm_to(&mut w, &mut q, &to, 40);
    pinch_to(&mut q, -0.17);
    w.set_joints(&q);
    for _ in 0..20 {
        w.step(0.004);
    }
    let out = w.outcome();
    let pitcher = &out.objects[p];
    assert!(
        pitcher.max_tilt_deg > 100.0 && pitcher.on_table,
        "{pitcher:?}"
    );
    assert!(
        pitcher.rpy_deg[0].abs() < 0.5 && pitcher.rpy_deg[1].abs() < 0.5,
        "{pitcher:?}"
    );
}
