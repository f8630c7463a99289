//! The world on the project's URDF robot: a block pinched between the thumb
//! and index pads is held, rides with the arm and falls to the table when
//! the fingers open; the contact torques come from the model's Jacobian and
//! resist flexion.

use crate::world::hand::{DOF, JointVector, Kinematics, finger_joint};
use crate::world::robot::RobotKinematics;
use crate::world::{Body, HandModel, World};
use kinematics::Robot;
use nalgebra::{Isometry3, Point3};

fn robot() -> Robot {
    match Robot::from_urdf_file(&Robot::default_model_path()) {
        Ok(r) => r,
        Err(e) => panic!("{e}"),
    }
}

/// A block 10 × 29 × 10 mm: 1 mm wider than the 27 mm between the straight
/// thumb's and index's pads.
const WORLD: &str = r#"
[table]
top_height = 0.10
size = [1.6, 1.6]
centre = [0.3, 0.0]
[[object]]
name = "block"
kind = "block"
size = [0.01, 0.029, 0.01]
position = [0.5, 0.3]
mass = 0.05
"#;

/// A world on the robot with the block placed between thumb and index.
fn pinched() -> World {
    let hand = match HandModel::from_robot(robot()) {
        Ok(h) => h,
        Err(e) => panic!("{e}"),
    };
    let mut w = match World::from_toml_str(WORLD, hand) {
        Ok(w) => w,
        Err(e) => panic!("{e}"),
    };
    w.step(0.004);
    // In the palm frame the straight fingers point along +z; the thumb's pad
    // faces +y at y = −36 mm, the index's faces −y at y = −9 mm.
    let palm = w.palm_pose();
    let block = palm * Isometry3::translation(0.02, -0.0225, 0.2 - 0.005);
    w.place_object(0, block);
    w.step(0.004);
    w
}

#[test]
fn the_robot_hand_has_the_finger_links_and_pads_of_the_model() {
    let hand = HandModel::from_robot(robot());
    let hand = hand.as_ref().ok();
    let names: Vec<&str> = hand.map_or(vec![], |h| {
        h.links.iter().map(|l| l.name.as_str()).collect()
    });
    for f in 0..4 {
        for part in ["base", "proximal", "middle", "distal"] {
            assert!(
                names.contains(&format!("f{f}_{part}").as_str()),
                "{names:?}"
            );
        }
    }
    assert!(
        !names.iter().any(|n| n.starts_with("puma") || *n == "palm"),
        "{names:?}"
    );
}

#[test]
fn a_block_pinched_by_the_robot_hand_rides_with_the_arm_and_falls_when_let_go() {
    let mut w = pinched();
    assert_eq!(w.objects()[0].held_by(), 0b11, "{:?}", w.contacts());
    let in_palm = w.palm_pose().inverse() * w.objects()[0].pose;
    let mut q: JointVector = *w.joints();
    for k in 1..=50 {
        q[0] = 0.3 * k as f64 / 50.0;
        q[1] = -0.2 * k as f64 / 50.0;
        w.set_joints(&q);
        w.step(0.004);
    }
    let now = w.palm_pose().inverse() * w.objects()[0].pose;
    assert!((now.translation.vector - in_palm.translation.vector).norm() < 1e-6);
    assert!(
        w.objects()[0].pose.translation.y > 0.0,
        "the waist turned it"
    );
    // Extend thumb and index away from the block.
    q[finger_joint(0, 1)] = -0.17;
    q[finger_joint(1, 1)] = -0.17;
    w.set_joints(&q);
    run(&mut w, 150);
    let out = w.outcome();
    let o = &out.objects[0];
    assert!(o.on_table && (o.position_m[2] - 0.10).abs() < 2e-4, "{o:?}");
}

#[test]
fn robot_contact_torques_resist_flexion_and_use_the_models_jacobian() {
    let w = pinched();
    let tau = w.joint_contact_torques();
    for f in [0, 1] {
        for j in 1..4 {
            assert!(tau[f][j] > 0.0, "finger {f} joint {j}: {tau:?}");
        }
    }
    assert_eq!(tau[2], [0.0; 4]);
    // The analytic Jacobian agrees with differentiating the model's FK.
    #[derive(Debug)]
    struct Numeric(RobotKinematics);
    impl Kinematics for Numeric {
        fn link_count(&self) -> usize {
            self.0.link_count()
        }
        fn forward(&self, q: &[f64; DOF], poses: &mut [Isometry3<f64>]) {
            self.0.forward(q, poses)
        }
    }
    let k = RobotKinematics::new(robot());
    let numeric = Numeric(RobotKinematics::new(robot()));
    let c = w
        .contacts()
        .iter()
        .find(|c| c.finger == 0 && c.body == Body::Object(0));
    let Some(c) = c else {
        panic!("thumb touches: {:?}", w.contacts())
    };
    let link = w.hand().links[c.link].link;
    let local: Point3<f64> = w
        .link_pose(link)
        .map_or(c.point, |p| p.inverse_transform_point(&c.point));
    let mut scratch = Vec::new();
    let a = k.finger_point_jacobian(w.joints(), link, &local, 0, &mut scratch);
    let n = numeric.finger_point_jacobian(w.joints(), link, &local, 0, &mut scratch);
    assert!((a - n).norm() < 1e-6, "{a}\n{n}");
    assert!(a.norm() > 0.01);
}

fn run(w: &mut World, n: usize) {
    super::run(w, n);
}

/// Not a check: prints how long a step takes on the robot hand with a
/// grasp in progress (`cargo test --release -p hw_emu step_time -- --ignored
/// --nocapture`).
#[test]
#[ignore = "a measurement, not a test"]
fn step_time() {
    let mut w = pinched();
    let mut q = *w.joints();
    let n = 2500;
    let start = std::time::Instant::now();
    for k in 0..n {
        q[0] = 0.3 * (k as f64 / n as f64);
        w.set_joints(&q);
        w.step(0.004);
    }
    let per_step = start.elapsed() / n;
    let start = std::time::Instant::now();
    let mut lit = 0;
    for _ in 0..100 {
        lit += w
            .pad_pressure_image(0)
            .iter()
            .flatten()
            .filter(|d| **d > 0.0)
            .count();
    }
    let per_image = start.elapsed() / 100;
    let start = std::time::Instant::now();
    let mut sum = 0.0;
    for _ in 0..100 {
        sum += w.joint_contact_torques()[0][1];
    }
    let per_torques = start.elapsed() / 100;
    assert!(sum.is_finite());
    println!("joint_contact_torques: {per_torques:?}");
    println!(
        "step: {per_step:?} ({} contacts, held by {:#b}); pad image: {per_image:?} ({} taxels pressed)",
        w.contacts().len(),
        w.objects()[0].held_by(),
        lit / 100
    );
}

#[test]
fn in_the_guarded_world_each_closing_finger_meets_the_post_with_its_pad() {
    let hand = match HandModel::from_robot(robot()) {
        Ok(h) => h,
        Err(e) => panic!("{e}"),
    };
    let path = kinematics::project_path("models/worlds/guarded.toml");
    let mut w = match World::from_file(&path, hand) {
        Ok(w) => w,
        Err(e) => panic!("{e}"),
    };
    assert!(w.arm_start().is_some());
    w.step(0.004);
    assert!(
        w.contacts().is_empty(),
        "the open hand touches nothing: {:?}",
        w.contacts()
    );
    for f in [0, 1] {
        let mut q = *w.joints();
        let mut touched_at = None;
        for k in 0..=90 {
            let a = (k as f64).to_radians();
            q[finger_joint(f, 1)] = a;
            q[finger_joint(f, 2)] = 0.8 * a;
            q[finger_joint(f, 3)] = 0.6 * a;
            w.set_joints(&q);
            w.step(0.004);
            let pressed = w
                .pad_pressure_image(f)
                .iter()
                .flatten()
                .filter(|d| **d > 0.0)
                .count();
            if pressed > 0 {
                touched_at = Some(k);
                break;
            }
        }
        assert!(
            touched_at.is_some_and(|k| k > 0 && k < 60),
            "finger {f}: {touched_at:?}"
        );
        assert!(
            w.contacts()
                .iter()
                .all(|c| c.finger == f && c.body == Body::Object(0)),
            "{:?}",
            w.contacts()
        );
        // Open it again for the next finger.
        let mut open = *w.joints();
        for j in 1..4 {
            open[finger_joint(f, j)] = 0.0;
        }
        w.set_joints(&open);
        w.step(0.004);
    }
}
