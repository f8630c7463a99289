//! Timing of the mapper's collision check on the shipped 22-joint model
//! with a table, four objects and a box near the palm: the free case (every pair tested, nothing
//! found: the common step) and a colliding one (stops at the first pair).
//! Run: `cargo bench -p kinematics --bench collision`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use kinematics::collision::{CheckerOptions, ObjectDesc, SceneDesc, TableDesc};
use kinematics::{CollisionChecker, Robot, Scene};

fn block(name: &str, x: f64, y: f64) -> ObjectDesc {
    ObjectDesc::Block {
        name: name.into(),
        size: [0.04, 0.04, 0.04],
        position: [x, y, 0.10],
        yaw_deg: 0.0,
    }
}

fn benches(c: &mut Criterion) {
    let robot = match Robot::from_urdf_file(&Robot::default_model_path()) {
        Ok(r) => r,
        Err(e) => panic!("shipped model: {e}"),
    };
    let desc = SceneDesc {
        table: Some(TableDesc {
            top_height: 0.10,
            size: [0.9, 1.2],
            centre: [0.55, 0.0],
        }),
        objects: vec![
            block("a", 0.5, 0.1),
            block("b", 0.5, -0.1),
            block("c", 0.6, 0.0),
            ObjectDesc::Cylinder {
                name: "can".into(),
                radius: 0.018,
                height: 0.1,
                position: [0.45, 0.0, 0.10],
                yaw_deg: 0.0,
            },
        ],
    };
    let mut scene = match Scene::from_desc(&desc) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    let mut checker = match CollisionChecker::new(&robot, &CheckerOptions::default()) {
        Ok(c) => c,
        Err(e) => panic!("{e}"),
    };
    // The zero pose (arm up, fingers straight: free), with one more box
    // 5 mm from the palm's side so the scene check runs a narrow-phase
    // query, not only bounding boxes.
    let q: Vec<f64> = vec![0.0; robot.dof()];
    let palm = *robot.forward(&q).link(robot.palm_link());
    let centre = palm * nalgebra::Point3::new(0.0, 0.015 + 0.005 + 0.012, 0.075);
    scene.add_box(
        "near",
        nalgebra::Vector3::new(0.012, 0.012, 0.012),
        nalgebra::Isometry3::from_parts(centre.coords.into(), palm.rotation),
    );
    assert!(
        checker.check(&robot, &q, &scene).is_none(),
        "bench pose collides"
    );
    c.bench_function(
        "collision check (22 joints, table + 5 objects, free)",
        |b| b.iter(|| checker.check(&robot, black_box(&q), &scene)),
    );
    let mut curled = vec![0.0; robot.dof()];
    curled[Robot::finger_joint(0, 1)] = 1.5;
    curled[Robot::finger_joint(0, 2)] = 1.7;
    curled[Robot::finger_joint(0, 3)] = 1.3;
    c.bench_function("collision check (thumb curled into the palm)", |b| {
        b.iter(|| checker.check(&robot, black_box(&curled), &scene))
    });
}

criterion_group!(collision, benches);
criterion_main!(collision);
