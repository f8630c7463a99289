//! Unit tests of the mapper: holds and why, the pull toward a target, and
//! getting past collisions (a crossing that used to hold for good, a wall
//! that still holds).

use super::*;
use crate::teleop::builder::{SetArgs, cursor_bundle};

/// The arm over the table, fingers a little flexed.
fn start(robot: &Robot) -> Vec<f64> {
    let mut q = vec![0.2; robot.dof()];
    q[..ARM_JOINTS].copy_from_slice(&[0.2, 0.3, -2.9, 0.0, -0.3, 0.0]);
    q
}

fn mapper() -> Mapper {
    let robot = Robot::from_urdf_file(&Robot::default_model_path()).expect("model");
    let q = start(&robot);
    let cfg = TeleopConfig::default();
    let mut scene = Scene::new();
    scene.add_table(0.1, [0.5, 0.0], [2.0, 2.0]);
    Mapper::new(robot, &cfg, &q, 0.1, scene).expect("mapper")
}

const MS: u64 = 1_000_000;

/// A surface displacement (normalized, y down) that moves a target by
/// `d` (base_link x, y, m) under the default region and the start
/// pose's yaw.
fn surface_step(m: &Mapper, d: [f64; 2]) -> [f32; 2] {
    let start = StartPose {
        tips_m: core::array::from_fn(|f| {
            let p = m.contact_point(f);
            [p.x, p.y, p.z]
        }),
        table_z_m: 0.1,
    };
    let (s, c) = start.natural_yaw_rad().sin_cos();
    let size = TeleopConfig::default().region_size_m;
    // up = (c, s) per 1 / size[1]; right = (s, −c) per 1 / size[0].
    let up = d[0] * c + d[1] * s;
    let right = d[0] * s - d[1] * c;
    [(right / size[0]) as f32, (-up / size[1]) as f32]
}

/// Feeds `touches` (session, x, y) as one frame at `t` and runs a cycle
/// 1 ms later with the arm where the commanded configuration has it.
fn frame(m: &mut Mapper, t: u64, touches: &[(i32, f32, f32)], fseq: i32) -> Cycle {
    let alive: Vec<i32> = touches.iter().map(|t| t.0).collect();
    let sets: Vec<SetArgs> = touches
        .iter()
        .map(|&(s, x, y)| SetArgs::at(s, x, y))
        .collect();
    m.feed(&cursor_bundle(None, &alive, &sets, fseq), t);
    m.cycle(t + MS, None, false)
}

fn checker_for(m: &Mapper) -> CollisionChecker {
    CollisionChecker::new(
        &m.robot,
        &CheckerOptions {
            reference_poses: vec![start(&m.robot)],
            ..CheckerOptions::default()
        },
    )
    .expect("checker")
}

#[test]
fn index_and_middle_crossing_no_longer_hold_the_hand_for_good() {
    let mut m = mapper();
    let tips: Vec<Point3<f64>> = (0..FINGERS).map(|f| m.contact_point(f)).collect();
    // Index and middle swap places (their links must meet on the way)
    // while the thumb moves 1 cm away from the fingers.
    let swap = surface_step(&m, [tips[2].x - tips[1].x, tips[2].y - tips[1].y]);
    let thumb_d = {
        let d = [tips[0].x - tips[2].x, tips[0].y - tips[2].y];
        let l = d[0].hypot(d[1]);
        surface_step(&m, [0.01 * d[0] / l, 0.01 * d[1] / l])
    };
    let (t0, i0, m0) = ((1, 0.5, 0.8), (2, 0.4, 0.3), (3, 0.5, 0.3));
    let mut checker = checker_for(&m);
    let scene = m.scene.clone();
    let mut eased = 0;
    let mut collision_holds = 0;
    let mut last = None;
    for k in 0..400u64 {
        let u = (k as f32 / 100.0).min(1.0);
        let touches = [
            (t0.0, t0.1 + u * thumb_d[0], t0.2 + u * thumb_d[1]),
            (i0.0, i0.1 + u * swap[0], i0.2 + u * swap[1]),
            (m0.0, m0.1 - u * swap[0], m0.2 - u * swap[1]),
        ];
        // Thumb first, then index and middle.
        let touches = &touches[..if k == 0 { 1 } else { 3 }];
        let c = frame(&mut m, 10 * MS * (k + 1), touches, k as i32 + 1);
        if c.moved {
            assert!(
                checker.check(&m.robot, m.q(), &scene).is_none(),
                "cycle {k} took a step into a collision ({:?})",
                c.eased
            );
        }
        eased += usize::from(c.eased.is_some());
        collision_holds += usize::from(matches!(c.hold, Some(Hold::Collision(_))));
        if let Some(e) = &c.eased {
            assert!(e.contains("distal") || e.contains("middle"), "{e}");
        }
        last = Some(c);
    }
    let last = last.expect("cycles");
    let thumb = last.targets.active[0].expect("thumb target");
    let r = (m.contact_point(0) - Point3::from(thumb)).norm();
    assert!(
        r < 0.002,
        "the thumb is {r} m from its target after {eased} eased cycles and {collision_holds} collision holds"
    );
    assert!(
        eased > 0,
        "no cycle needed easing: the test lost its collision"
    );
}

#[test]
fn a_wall_in_the_way_still_holds_and_says_what_it_hits() {
    let mut m = mapper();
    let tips: Vec<Point3<f64>> = (0..FINGERS).map(|f| m.contact_point(f)).collect();
    let centre = tips
        .iter()
        .map(|p| p.coords)
        .sum::<nalgebra::Vector3<f64>>()
        / 4.0;
    let up = {
        let d = (tips[1].coords + tips[2].coords + tips[3].coords) / 3.0 - tips[0].coords;
        nalgebra::Vector3::new(d.x, d.y, 0.0).normalize()
    };
    // A wall 3 cm beyond the fingers, from the table to above the wrist;
    // every finger slides 8 cm toward it and through.
    let wall_at = centre + up * 0.045;
    let yaw = up.y.atan2(up.x);
    let pose = nalgebra::Isometry3::new(
        nalgebra::Vector3::new(wall_at.x, wall_at.y, 0.5),
        nalgebra::Vector3::z() * yaw,
    );
    m.scene_mut()
        .add_box("wall", nalgebra::Vector3::new(0.01, 0.3, 0.4), pose);
    let scene = m.scene.clone();
    let d = surface_step(&m, [up.x * 0.08, up.y * 0.08]);
    let mut checker = checker_for(&m);
    assert!(
        checker.check(&m.robot, m.q(), &scene).is_none(),
        "the wall is clear at the start"
    );
    let at = [(1, 0.5, 0.8), (2, 0.4, 0.3), (3, 0.5, 0.3), (4, 0.6, 0.3)];
    let mut last = None;
    for k in 0..300u64 {
        let u = (k as f32 / 100.0).min(1.0);
        let touches = at.map(|(s, x, y)| (s, x + u * d[0], y + u * d[1]));
        let c = frame(
            &mut m,
            10 * MS * (k + 1),
            &touches[..(k as usize + 1).min(4)],
            k as i32 + 1,
        );
        if c.moved {
            assert!(
                checker.check(&m.robot, m.q(), &scene).is_none(),
                "cycle {k} collided"
            );
        }
        last = Some(c);
    }
    let last = last.expect("cycles");
    match &last.hold {
        Some(Hold::Collision(what)) => assert!(what.contains("wall"), "{what}"),
        other => panic!("not held by the wall: {other:?} (eased {:?})", last.eased),
    }
    assert!(
        last.hold
            .as_ref()
            .is_some_and(|h| h.why().starts_with("collision: "))
    );
}

#[test]
fn without_touches_or_with_the_estop_the_robot_holds_and_says_why() {
    let mut m = mapper();
    let q0 = m.q().to_vec();
    let c = m.cycle(10 * MS, None, false);
    assert_eq!(c.hold, Some(Hold::Clutch));
    m.feed(
        &cursor_bundle(None, &[1], &[SetArgs::at(1, 0.5, 0.5)], 1),
        15 * MS,
    );
    let c = m.cycle(20 * MS, None, true);
    assert_eq!(c.hold, Some(Hold::EStop));
    assert_eq!(m.q(), &q0[..], "nothing moved");
    assert_eq!(Hold::EStop.why(), "e-stop latched");
}

#[test]
fn a_touch_pulls_the_thumb_to_its_target_and_stopped_input_holds() {
    let mut m = mapper();
    let thumb0 = m.contact_point(0);
    let mut first = None;
    let mut last = None;
    for k in 1..=60u64 {
        let t = k * 10 * MS;
        // Down at 0.5, then (second frame on) a tenth of the width on.
        let x = if k == 1 { 0.5 } else { 0.6 };
        let n = m.feed(
            &cursor_bundle(None, &[1], &[SetArgs::at(1, x, 0.5)], k as i32),
            t,
        );
        assert_eq!(n, 1, "one frame per bundle");
        let c = m.cycle(t + MS, None, false);
        if k == 1 {
            // Placing the finger does not move its target off the tip.
            let target = c.targets.active[0].expect("thumb target");
            let jump = (Point3::from(target) - thumb0).norm();
            assert!(jump < 1e-9, "the thumb's target jumped {jump} m");
        }
        if let Some(r) = c.report.as_ref().and_then(|r| r.residual_m[0]) {
            first.get_or_insert(r);
            last = Some(r);
        }
        assert!(c.hold.is_none() || k == 1, "cycle {k}: {:?}", c.hold);
    }
    let (Some(r0), Some(r1)) = (first, last) else {
        panic!("the thumb never had a residual");
    };
    assert!(
        r0 > 0.01,
        "the slide asked for 3 cm: residual {r0} m after the first step"
    );
    assert!(r1 < 0.5 * r0, "thumb residual {r0} -> {r1} m");
    assert!(
        (m.contact_point(0) - thumb0).norm() > 0.005,
        "the thumb moved"
    );
    // No frame for 0.1 s: hold, and nothing moves.
    let q = m.q().to_vec();
    let c = m.cycle(600 * MS + 105 * MS, None, false);
    assert!(
        matches!(c.hold, Some(Hold::StaleInput(s)) if s > 0.1),
        "{:?}",
        c.hold
    );
    assert_eq!(m.q(), &q[..]);
}
