//! Objects on the table pushed by a finger, held by their friction when too
//! heavy, slid by fingertips pinning them from above (or not, when the
//! press is too light for the load), pushed in a chain until they touch,
//! pushed off the edge, and the palm's collisions with objects and the
//! table, all on the rig driven through joint angles at the servo rate.

use super::{pinch, rig_world, run};
use crate::world::rig::{PALM_HALF, rig_model_with_palm};
use crate::world::{Body, JointVector, Motion, Support, World};

/// Palm height that puts the rig's fingertips 15 mm above a table at 0.10.
const PALM_Z: f64 = 0.10 + 0.015 + 0.08;

/// A table at 0.10 m with table friction 0.5, and the given objects.
fn table_with(objects: &str) -> String {
    format!(
        "[table]\ntop_height = 0.10\nsize = [1.0, 1.0]\n[contact]\ntable_friction = 0.5\n{objects}"
    )
}

fn block(name: &str, x: f64, mass: f64) -> String {
    format!(
        "[[object]]\nname = \"{name}\"\nkind = \"block\"\nsize = [0.04, 0.04, 0.04]\n\
         position = [{x}, 0.0]\nmass = {mass}\n"
    )
}

/// Moves the palm (fingers straight) from `from` to `to` in `n` steps.
fn sweep(w: &mut World, from: [f64; 3], to: [f64; 3], n: usize) {
    for k in 0..=n {
        let s = k as f64 / n as f64;
        let at: [f64; 3] = std::array::from_fn(|i| from[i] + (to[i] - from[i]) * s);
        w.set_joints(&pinch(at, 0.0, 0.0));
        w.step(0.004);
    }
}

fn x_of(w: &World, name: &str) -> f64 {
    w.object(name).map_or(f64::NAN, |o| o.pose.translation.x)
}

/// The rig's thumb (on the palm's +x side, 24–36 mm out) starts 5 mm short
/// of a block whose −x face is at 0.48.
const THUMB_START_X: f64 = 0.48 - 0.036 - 0.005;

#[test]
fn a_finger_pushes_a_block_along_the_table_against_its_friction() {
    let mut w = rig_world(&table_with(&block("block", 0.5, 0.1)));
    sweep(
        &mut w,
        [THUMB_START_X, 0.0, PALM_Z],
        [THUMB_START_X + 0.05, 0.0, PALM_Z],
        250,
    );
    // The thumb went 45 mm into where the block was: it moved that far,
    // less the contact depth that carries its friction (μ m g / k).
    let lag = 0.5 * 0.1 * 9.81 / 2000.0;
    let x = x_of(&w, "block");
    assert!((x - (0.545 - lag)).abs() < 2e-4, "block at {x}");
    let o = w.object("block").map(|o| (o.pose.translation, o.motion));
    assert!(
        o.is_some_and(|(t, m)| t.y.abs() < 1e-9
            && (t.z - 0.10).abs() < 1e-12
            && matches!(
                m,
                Motion::Resting {
                    on: Support::Table,
                    ..
                }
            )),
        "{o:?}"
    );
    // The thumb feels the friction it pushes against.
    let push: f64 = w
        .contacts()
        .iter()
        .filter(|c| c.finger == 0 && c.body == Body::Object(0))
        .map(|c| c.force_n)
        .sum();
    assert!((push - 0.5 * 0.1 * 9.81).abs() < 0.05, "push {push} N");
    let out = w.outcome();
    assert!(
        out.collisions_with("block")
            .any(|c| c.link.starts_with("f0_"))
    );
}

#[test]
fn a_block_too_heavy_for_the_push_stays_where_it_is() {
    let mut w = rig_world(&table_with(&block("anvil", 0.5, 100.0)));
    sweep(
        &mut w,
        [THUMB_START_X, 0.0, PALM_Z],
        [THUMB_START_X + 0.02, 0.0, PALM_Z],
        100,
    );
    assert_eq!(x_of(&w, "anvil"), 0.5);
    assert!(w.contacts().iter().any(|c| c.body == Body::Object(0)));
}

/// A flat plate 80 × 60 × 10 mm under thumb and index, its own table
/// friction given.
fn plate(mass: f64) -> String {
    table_with(&format!(
        "[[object]]\nname = \"plate\"\nkind = \"block\"\nsize = [0.08, 0.06, 0.01]\n\
         position = [0.5, 0.0]\nmass = {mass}\nfriction = 0.5\n"
    ))
}

/// Thumb and index tips pressed `depth` m into the plate's top, then the
/// hand moved 0.2 m along y.
fn pin_and_drag(w: &mut World, depth: f64) {
    let z = 0.11 + 0.08 - depth;
    sweep(w, [0.5, 0.0, z + 0.005], [0.5, 0.0, z], 10);
    sweep(w, [0.5, 0.0, z], [0.5, 0.2, z], 500);
}

#[test]
fn fingertips_pinning_a_plate_drag_it_along_when_their_friction_beats_the_tables() {
    // N = 2 × 2000 N/m × 2 mm = 8 N; μ_f N = 6.4 N > μ_t (m g + N) = 4.1 N.
    let mut w = rig_world(&plate(0.05));
    pin_and_drag(&mut w, 0.002);
    let p = w.object("plate").map(|o| o.pose.translation);
    assert!(
        p.is_some_and(|t| (t.y - 0.2).abs() < 1e-6 && (t.x - 0.5).abs() < 1e-9),
        "{p:?}"
    );
    let out = w.outcome();
    let o = out.object("plate");
    assert!(
        o.is_some_and(|o| o.on_table && o.held_by.is_empty()),
        "{o:?}"
    );
}

#[test]
fn a_light_press_on_a_heavy_plate_slides_over_it() {
    // μ_f N = 6.4 N < μ_t (m g + N) = 0.5 × (19.6 + 8) N.
    let mut w = rig_world(&plate(2.0));
    pin_and_drag(&mut w, 0.002);
    let p = w.object("plate").map(|o| o.pose.translation);
    assert!(p.is_some_and(|t| t.y == 0.0 && t.x == 0.5), "{p:?}");
}

#[test]
fn a_pushed_block_pushes_the_next_until_all_three_touch() {
    let objects = [
        block("a", 0.5, 0.1),
        block("b", 0.55, 0.1),
        block("c", 0.6, 0.1),
    ];
    let mut w = rig_world(&table_with(&objects.concat()));
    let before = w.outcome();
    assert!(before.objects.iter().all(|o| o.touching.is_empty()));
    sweep(
        &mut w,
        [THUMB_START_X, 0.0, PALM_Z],
        [THUMB_START_X + 0.06, 0.0, PALM_Z],
        300,
    );
    let (a, b, c) = (x_of(&w, "a"), x_of(&w, "b"), x_of(&w, "c"));
    // 40 mm blocks: centres at least 40 mm apart (no interpenetration beyond
    // parry's precision), and pushed together.
    assert!(b - a > 0.04 - 1e-5 && c - b > 0.04 - 1e-5, "{a} {b} {c}");
    assert!(b - a < 0.0405 && c - b < 0.0405, "{a} {b} {c}");
    let out = w.outcome();
    let touching = |n: &str| out.object(n).map(|o| o.touching.clone());
    assert_eq!(touching("a"), Some(vec!["b".to_string()]));
    assert_eq!(touching("b"), Some(vec!["a".to_string(), "c".to_string()]));
    assert_eq!(touching("c"), Some(vec!["b".to_string()]));
    // Only the first was touched by the robot.
    assert!(out.collisions_with("a").count() > 0);
    assert_eq!(out.collisions_with("c").count(), 0);
}

#[test]
fn a_block_pushed_off_the_edge_falls_to_the_floor() {
    let text = "[table]\ntop_height = 0.10\nsize = [0.2, 1.0]\ncentre = [0.45, 0.0]\n\
                [contact]\ntable_friction = 0.5\n"
        .to_string()
        + &block("block", 0.5, 0.1);
    let mut w = rig_world(&text);
    sweep(
        &mut w,
        [THUMB_START_X, 0.0, PALM_Z],
        [THUMB_START_X + 0.08, 0.0, PALM_Z],
        200,
    );
    run(&mut w, 200);
    let o = w.outcome();
    let b = o.object("block");
    assert!(b.is_some_and(|b| b.resting_on == "floor"), "{b:?}");
}

fn palm_world(objects: &str) -> World {
    match World::from_toml_str(&table_with(objects), rig_model_with_palm()) {
        Ok(w) => w,
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn the_palm_pushes_a_tall_block_and_reports_the_collision() {
    let tall = "[[object]]\nname = \"tall\"\nkind = \"block\"\nsize = [0.04, 0.04, 0.14]\n\
                position = [0.5, 0.0]\nmass = 0.1\n";
    let mut w = palm_world(tall);
    // The palm block reaches 4 mm beyond the thumb: it meets the block first.
    let start = 0.48 - PALM_HALF[0] - 0.005;
    let q: JointVector = pinch([start, 0.0, PALM_Z], 0.0, 0.0);
    w.set_joints(&q);
    w.step(0.004);
    assert!(w.body_contacts().is_empty());
    sweep(
        &mut w,
        [start, 0.0, PALM_Z],
        [start + 0.03, 0.0, PALM_Z],
        150,
    );
    assert!(
        w.body_contacts().iter().any(|c| c.body == Body::Object(0)),
        "{:?}",
        w.body_contacts()
    );
    assert!(x_of(&w, "tall") > 0.52, "{}", x_of(&w, "tall"));
    // The thumb never reached it.
    assert!(w.contacts().iter().all(|c| c.body != Body::Object(0)));
    let out = w.outcome();
    let palm: Vec<_> = out
        .collisions_with("tall")
        .map(|c| c.link.as_str())
        .collect();
    assert_eq!(palm, ["palm"]);
}

#[test]
fn the_palm_lowered_onto_the_table_reports_palm_table() {
    let mut w = palm_world("");
    // Fingers curled 90° so they lie level in the palm, then the palm
    // lowered until its underside is 1 mm into the table top.
    let mut q = pinch([0.5, 0.0, 0.3], 0.0, 0.0);
    for f in 0..4 {
        q[crate::world::hand::finger_joint(f, 1)] = std::f64::consts::FRAC_PI_2;
    }
    w.set_joints(&q);
    w.step(0.004);
    let free = w.outcome();
    assert!(free.collisions.is_empty(), "{:?}", free.collisions);
    q[2] = 0.10 + PALM_HALF[2] - 0.001;
    w.set_joints(&q);
    w.step(0.004);
    let out = w.outcome();
    let on_table: Vec<_> = out
        .collisions_with("table")
        .map(|c| c.link.as_str())
        .collect();
    assert!(on_table.contains(&"palm"), "{on_table:?}");
    let depth = w
        .body_contacts()
        .iter()
        .find(|c| c.body == Body::Table)
        .map(|c| c.depth_m);
    assert!(depth.is_some_and(|d| (d - 0.001).abs() < 1e-6), "{depth:?}");
}

fn model_hand() -> crate::world::HandModel {
    let robot = match kinematics::Robot::from_urdf_file(&kinematics::Robot::default_model_path()) {
        Ok(r) => r,
        Err(e) => panic!("{e}"),
    };
    match crate::world::HandModel::from_robot(robot) {
        Ok(h) => h,
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn the_model_hand_has_palm_and_arm_solids_but_not_the_fixed_base() {
    let hand = model_hand();
    let names: Vec<&str> = hand.body_links.iter().map(|l| l.name.as_str()).collect();
    for expected in [
        "palm",
        "puma_link1",
        "puma_link2",
        "puma_link3",
        "puma_link6",
    ] {
        assert!(names.contains(&expected), "{expected} missing: {names:?}");
    }
    assert!(!names.contains(&"base_link"), "{names:?}");
    assert_eq!(hand.links.len(), 16, "four solids per finger");
}

#[test]
fn the_model_arm_and_palm_in_a_raised_table_collide_with_it() {
    // At the zero pose the forearm stands up with the palm on top (flange
    // 1.1036 m above the base): a table top 50 mm above the flange holds
    // the palm's lower half and the forearm, not the fingers.
    let text = "[table]\ntop_height = 1.1536\nsize = [2.0, 2.0]\ncentre = [0.0, 0.0]\n";
    let mut w = match World::from_toml_str(text, model_hand()) {
        Ok(w) => w,
        Err(e) => panic!("{e}"),
    };
    w.step(0.004);
    let out = w.outcome();
    let links: Vec<&str> = out
        .collisions_with("table")
        .map(|c| c.link.as_str())
        .collect();
    assert!(links.contains(&"palm"), "{links:?}");
    assert!(
        links.iter().any(|l| l.starts_with("puma_link")),
        "{links:?}"
    );
    assert!(links.iter().all(|l| !l.starts_with('f')), "{links:?}");
    assert!(w.contacts().is_empty(), "{:?}", w.contacts());
}
