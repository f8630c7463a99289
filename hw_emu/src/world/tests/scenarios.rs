//! Grasp, hold, release, the bulb's socket and the pitcher's lid, driven
//! through joint angles at the servo rate as the emulator will drive them.

use super::{pinch, rig_world, run};
use crate::world::geometry::tilt_deg;
use crate::world::{Motion, Support};
use std::f64::consts::FRAC_PI_6;

/// A 40 mm block on a table whose top is at 0.10 m.
const BLOCK: &str = r#"
[table]
top_height = 0.10
size = [1.0, 1.0]
[[object]]
name = "block"
kind = "block"
size = [0.04, 0.04, 0.04]
position = [0.5, 0.0]
mass = 0.1
"#;

/// Palm height that puts the rig's fingertips 15 mm above the table.
const PALM_Z: f64 = 0.10 + 0.015 + 0.08;

/// Closes thumb and index gradually from open to `close` (rad).
fn close_on(world: &mut crate::world::World, palm: [f64; 3], twist: f64, close: f64) {
    for k in 0..=20 {
        world.set_joints(&pinch(palm, twist, close * k as f64 / 20.0));
        world.step(0.004);
    }
}

#[test]
fn an_object_pinched_between_opposing_fingertips_follows_the_hand() {
    let mut w = rig_world(BLOCK);
    close_on(&mut w, [0.5, 0.0, PALM_Z], 0.0, 0.08);
    let block = w.object("block").map(|o| o.held_by());
    assert_eq!(
        block,
        Some(0b11),
        "thumb and index hold it: {:?}",
        w.contacts()
    );
    // Lift 100 mm, move 50 mm along y and twist 30° over half a second.
    for k in 1..=125 {
        let s = k as f64 / 125.0;
        w.set_joints(&pinch(
            [0.5, 0.05 * s, PALM_Z + 0.1 * s],
            FRAC_PI_6 * s,
            0.08,
        ));
        w.step(0.004);
    }
    let o = &w.outcome().objects[0];
    assert_eq!(o.held_by, vec![0, 1]);
    assert!((o.position_m[2] - 0.20).abs() < 1e-3, "{o:?}");
    assert!((o.position_m[1] - 0.05).abs() < 1e-3, "{o:?}");
    assert!((o.position_m[0] - 0.5).abs() < 1e-3, "{o:?}");
    assert!((o.rpy_deg[2] - 30.0).abs() < 0.5, "{o:?}");
    assert!(!o.on_table);
}

#[test]
fn fingers_that_only_touch_one_side_do_not_lift_the_object() {
    let mut w = rig_world(BLOCK);
    // Offset the hand so only the index finger presses on the block.
    close_on(&mut w, [0.5 + 0.03, 0.0, PALM_Z], 0.0, 0.08);
    assert!(
        w.contacts().iter().any(|c| c.finger == 1),
        "index touches: {:?}",
        w.contacts()
    );
    assert_eq!(w.objects()[0].held_by(), 0);
    w.set_joints(&pinch([0.53, 0.0, PALM_Z + 0.05], 0.0, 0.08));
    run(&mut w, 20);
    assert!((w.objects()[0].pose.translation.z - 0.10).abs() < 1e-9);
}

#[test]
fn a_released_object_falls_to_the_table() {
    let mut w = rig_world(BLOCK);
    close_on(&mut w, [0.5, 0.0, PALM_Z], 0.0, 0.08);
    for k in 1..=50 {
        w.set_joints(&pinch(
            [0.5, 0.0, PALM_Z + 0.1 * k as f64 / 50.0],
            0.0,
            0.08,
        ));
        w.step(0.004);
    }
    assert!((w.objects()[0].pose.translation.z - 0.2).abs() < 1e-3);
    // Open the hand: the block drops 100 mm, which takes about 0.14 s.
    w.set_joints(&pinch([0.5, 0.0, PALM_Z + 0.1], 0.0, 0.0));
    run(&mut w, 10);
    let o = &w.objects()[0];
    assert!(matches!(o.motion, Motion::Falling { .. }), "{:?}", o.motion);
    assert!(
        o.pose.translation.z < 0.2 && o.pose.translation.z > 0.1,
        "{}",
        o.pose.translation.z
    );
    assert!(o.velocity.z < 0.0);
    run(&mut w, 50);
    let out = w.outcome();
    let o = &out.objects[0];
    assert!(o.on_table, "{o:?}");
    assert!((o.position_m[2] - 0.10).abs() < 2e-4, "{o:?}");
    assert!((o.position_m[0] - 0.5).abs() < 1e-3 && o.position_m[1].abs() < 1e-3);
    assert_eq!(w.objects()[0].velocity.z, 0.0);
}

#[test]
fn a_held_object_is_not_pushed_into_the_table_and_slips_in_the_grip() {
    let mut w = rig_world(BLOCK);
    close_on(&mut w, [0.5, 0.0, PALM_Z], 0.0, 0.08);
    // Press 10 mm further down than the table allows.
    for k in 1..=25 {
        w.set_joints(&pinch(
            [0.5, 0.0, PALM_Z - 0.01 * k as f64 / 25.0],
            0.0,
            0.08,
        ));
        w.step(0.004);
    }
    let o = &w.objects()[0];
    assert!(
        (o.pose.translation.z - 0.10).abs() < 2e-3,
        "{}",
        o.pose.translation.z
    );
    let Motion::Held(hold) = o.motion else {
        panic!("still held: {:?}", o.motion)
    };
    assert!(
        hold.reaction.z > 0.0,
        "the table pushes back: {:?}",
        hold.reaction
    );
    // Lifting again takes the block along from where it slipped to.
    for k in 1..=25 {
        w.set_joints(&pinch(
            [0.5, 0.0, PALM_Z - 0.01 + 0.05 * k as f64 / 25.0],
            0.0,
            0.08,
        ));
        w.step(0.004);
    }
    let z = w.objects()[0].pose.translation.z;
    assert!(
        z > 0.13 && z < 0.16,
        "slipped about 10 mm up the fingers: {z}"
    );
}

/// A bulb of 20 mm glass radius in a socket that frees after 360°.
const BULB: &str = r#"
[table]
top_height = 0.10
size = [1.0, 1.0]
[[object]]
name = "bulb"
kind = "bulb"
radius = 0.02
height = 0.08
position = [0.5, 0.0]
mass = 0.05
[object.socket]
free_after_deg = 360.0
height = 0.03
"#;

#[test]
fn the_bulb_does_not_come_out_until_it_has_been_unscrewed_far_enough() {
    let mut w = rig_world(BULB);
    let seated = w.objects()[0].pose.translation.z;
    assert!((seated - 0.13).abs() < 1e-12);
    // Fingertip middles at the glass's equator.
    let z = seated + 0.06 + 0.065;
    let mut twist = 0.0;
    let quarter = 100f64.to_radians();
    for turn in 0..4 {
        close_on(&mut w, [0.5, 0.0, z], twist, 0.12);
        assert_eq!(
            w.objects()[0].held_by(),
            0b11,
            "turn {turn}: {:?}",
            w.contacts()
        );
        // Try to pull it out first: the thread holds, the fingers slide.
        for k in (0..=10).chain((0..10).rev()) {
            w.set_joints(&pinch([0.5, 0.0, z + 0.0005 * k as f64], twist, 0.12));
            w.step(0.004);
            let dz = w.objects()[0].pose.translation.z - seated;
            assert!(dz.abs() < 0.004, "turn {turn}: pulled out {dz} m");
        }
        assert!(
            w.objects()[0].in_socket() && w.objects()[0].held_by() == 0b11,
            "turn {turn}"
        );
        // Twist counter-clockwise by 100°, then let go and turn back.
        for k in 1..=25 {
            let t = twist + quarter * k as f64 / 25.0;
            w.set_joints(&pinch([0.5, 0.0, z], t, 0.12));
            w.step(0.004);
        }
        twist += quarter;
        let deg = w.objects()[0]
            .socket
            .as_ref()
            .map_or(0.0, |s| s.unscrewed_deg);
        if turn == 3 {
            // It came free at 360° and turned on with the hand from there.
            assert!((360.0..365.0).contains(&deg), "{deg}°");
            break;
        }
        assert!(
            (deg - 100.0 * (turn + 1) as f64).abs() < 1.0,
            "turn {turn}: {deg}°"
        );
        w.set_joints(&pinch([0.5, 0.0, z], twist, 0.0));
        run(&mut w, 5);
        assert_eq!(w.objects()[0].held_by(), 0);
        let stays = w.objects()[0].pose;
        for k in 1..=25 {
            w.set_joints(&pinch(
                [0.5, 0.0, z],
                twist - quarter * k as f64 / 25.0,
                0.0,
            ));
            w.step(0.004);
        }
        twist -= quarter;
        assert_eq!(w.objects()[0].pose, stays, "let go, it stays where it is");
    }
    // 400° > 360°: free. Now it lifts out with the hand.
    assert!(!w.objects()[0].in_socket());
    for k in 1..=50 {
        w.set_joints(&pinch([0.5, 0.0, z + 0.1 * k as f64 / 50.0], twist, 0.12));
        w.step(0.004);
    }
    let out = w.outcome();
    let o = &out.objects[0];
    assert!(o.position_m[2] > seated + 0.09, "{o:?}");
    assert!(
        !o.in_socket && o.held_by == vec![0, 1] && o.unscrewed_deg >= 360.0,
        "{o:?}"
    );
}

#[test]
fn turning_clockwise_screws_the_bulb_back_in() {
    let mut w = rig_world(BULB);
    let z = 0.13 + 0.06 + 0.065;
    close_on(&mut w, [0.5, 0.0, z], 0.0, 0.12);
    for k in 1..=25 {
        let t = 1.0 * k as f64 / 25.0;
        w.set_joints(&pinch([0.5, 0.0, z], t, 0.12));
        w.step(0.004);
    }
    let after_ccw = w.objects()[0]
        .socket
        .as_ref()
        .map_or(0.0, |s| s.unscrewed_deg);
    for k in 1..=50 {
        w.set_joints(&pinch([0.5, 0.0, z], 1.0 - 2.0 * k as f64 / 50.0, 0.12));
        w.step(0.004);
    }
    let s = w.objects()[0]
        .socket
        .as_ref()
        .map(|s| (s.unscrewed_deg, s.engaged));
    assert!((after_ccw - 57.3).abs() < 0.5, "{after_ccw}");
    assert_eq!(s, Some((0.0, true)), "screwed home, no further");
}

/// A small pitcher with its lid, sized for the rig's fingers.
const PITCHER: &str = r#"
[table]
top_height = 0.10
size = [1.0, 1.0]
[[object]]
name = "pitcher"
kind = "pitcher"
radius = 0.02
height = 0.09
position = [0.5, 0.0]
mass = 0.3
[object.lid]
name = "lid"
radius = 0.022
thickness = 0.008
knob_radius = 0.012
knob_height = 0.03
"#;

#[test]
fn the_lid_rides_on_the_pitcher_until_lifted_off_and_put_down() {
    let mut w = rig_world(PITCHER);
    let lid = w.object_index("lid").unwrap_or(usize::MAX);
    assert!((w.objects()[lid].pose.translation.z - 0.19).abs() < 1e-12);
    // Knob from 0.198 to 0.228: pinch its middle.
    let z = 0.213 + 0.065;
    close_on(&mut w, [0.5, 0.0, z], 0.0, 0.2);
    assert_eq!(w.objects()[lid].held_by(), 0b11, "{:?}", w.contacts());
    for k in 1..=50 {
        let s = k as f64 / 50.0;
        w.set_joints(&pinch([0.5 - 0.15 * s, 0.0, z + 0.05 * s], 0.0, 0.2));
        w.step(0.004);
    }
    assert!(
        (w.objects()[0].pose.translation.z - 0.10).abs() < 1e-9,
        "pitcher stays"
    );
    w.set_joints(&pinch([0.35, 0.0, z + 0.05], 0.0, 0.0));
    run(&mut w, 60);
    let out = w.outcome();
    let l = out.object("lid").cloned();
    assert!(
        l.as_ref()
            .is_some_and(|l| l.on_table && (l.position_m[2] - 0.10).abs() < 2e-4),
        "{l:?}"
    );
}

#[test]
fn pouring_tilts_the_pitcher_past_horizontal_and_it_stands_again_when_put_back() {
    let mut w = rig_world(PITCHER);
    // Grasp the body 30 mm up.
    let z = 0.13 + 0.065;
    close_on(&mut w, [0.5, 0.0, z], 0.0, 0.08);
    assert_eq!(w.objects()[0].held_by(), 0b11, "{:?}", w.contacts());
    let mut q = pinch([0.5, 0.0, z + 0.1], 0.0, 0.08);
    // Lift and move aside, so the lid sliding off lands out of the way.
    for k in 1..=50 {
        q[2] = z + 0.1 * k as f64 / 50.0;
        q[1] = 0.15 * k as f64 / 50.0;
        w.set_joints(&q);
        w.step(0.004);
    }
    for k in 1..=50 {
        q[4] = 1.8 * k as f64 / 50.0;
        w.set_joints(&q);
        w.step(0.004);
    }
    let p = &w.objects()[0];
    assert!(tilt_deg(&p.pose) > 95.0, "{}", tilt_deg(&p.pose));
    let lid = &w.objects()[1];
    assert!(
        !matches!(
            lid.motion,
            Motion::Resting {
                on: Support::Object(0),
                ..
            }
        ),
        "the lid slid off"
    );
    for k in (0..50).rev() {
        q[4] = 1.8 * k as f64 / 50.0;
        w.set_joints(&q);
        w.step(0.004);
    }
    for k in (0..50).rev() {
        q[2] = z + 0.1 * k as f64 / 50.0;
        q[1] = 0.15 * k as f64 / 50.0;
        w.set_joints(&q);
        w.step(0.004);
    }
    q[crate::world::hand::finger_joint(0, 1)] = 0.0;
    q[crate::world::hand::finger_joint(1, 1)] = 0.0;
    w.set_joints(&q);
    run(&mut w, 30);
    let o = w.outcome();
    let p = &o.objects[0];
    assert!(p.max_tilt_deg > 95.0 && p.on_table, "{p:?}");
    assert!(
        p.rpy_deg[0].abs() < 1.0 && p.rpy_deg[1].abs() < 1.0,
        "{p:?}"
    );
}

#[test]
fn the_same_inputs_give_the_same_outcome() {
    let drive = || {
        let mut w = rig_world(BLOCK);
        close_on(&mut w, [0.5, 0.0, PALM_Z], 0.0, 0.08);
        for k in 1..=40 {
            w.set_joints(&pinch(
                [0.5, 0.001 * k as f64, PALM_Z + 0.002 * k as f64],
                0.01 * k as f64,
                0.08,
            ));
            w.step(0.004);
        }
        w.set_joints(&pinch([0.5, 0.04, PALM_Z + 0.08], 0.4, 0.0));
        run(&mut w, 40);
        w.outcome()
    };
    let a = drive();
    assert_eq!(a, drive());
    assert!(
        a.objects[0].position_m[1] > 0.03,
        "the run moved the block: {a:?}"
    );
}
