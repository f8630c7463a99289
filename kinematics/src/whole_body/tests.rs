//! Scenarios of the whole-body IK: convergence, singularity hold and
//! release, changing active sets, out-of-reach targets, the nullspace goals,
//! the thumb's outer contact point and refused requests.

use nalgebra::{Point3, Vector3};

use super::*;

fn robot() -> Robot {
    match Robot::from_urdf_file(&Robot::default_model_path()) {
        Ok(r) => r,
        Err(e) => panic!("shipped model: {e}"),
    }
}

fn solver(options: WholeBodyOptions) -> WholeBodyIk {
    match WholeBodyIk::new(&robot(), options) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    }
}

/// The arm at the emulator's READY pose, every finger bent the same way.
fn start_q(finger: [f64; JOINTS_PER_FINGER]) -> Vec<f64> {
    let arm = [0.0f64, 49.2, -203.7, 0.0, -25.5, 0.0].map(f64::to_radians);
    let mut q = arm.to_vec();
    for _ in 0..FINGERS {
        q.extend_from_slice(&finger);
    }
    q
}

const BENT: [f64; JOINTS_PER_FINGER] = [0.0, 0.6, 0.5, 0.3];
const DT: f64 = 0.01;

fn targets_of(
    ik: &WholeBodyIk,
    q: &[f64],
    active: [bool; FINGERS],
) -> [Option<Point3<f64>>; FINGERS] {
    std::array::from_fn(|f| active[f].then(|| ik.contact_point(q, f)))
}

fn step(ik: &mut WholeBodyIk, q: &mut [f64], t: &[Option<Point3<f64>>; FINGERS]) -> StepReport {
    match ik.step(q, t, DT) {
        Ok(r) => r,
        Err(e) => panic!("{e}"),
    }
}

fn total(r: &StepReport) -> f64 {
    r.residual_m
        .iter()
        .flatten()
        .map(|x| x * x)
        .sum::<f64>()
        .sqrt()
}

#[test]
fn four_reachable_fingertip_targets_are_reached() {
    let mut ik = solver(WholeBodyOptions::default());
    let mut q = start_q(BENT);
    let mut goal = q.clone();
    for (j, g) in goal.iter_mut().enumerate() {
        *g += if j < 6 { 0.08 } else { 0.15 } * if j % 2 == 0 { 1.0 } else { -0.5 };
    }
    let t = targets_of(&ik, &goal, [true; FINGERS]);
    let first = step(&mut ik, &mut q, &t);
    assert!(first.residual_before_m > 0.02, "{first:?}");
    let mut last = first;
    for _ in 0..400 {
        last = step(&mut ik, &mut q, &t);
    }
    for (f, r) in last.residual_m.iter().enumerate() {
        let r = r.unwrap_or(f64::NAN);
        assert!(r < 1e-3, "finger {f} residual {r} m: {last:?}");
    }
    assert!(last.condition_number < 17.0, "an ordinary pose: {last:?}");
    assert!(last.manipulability > 0.0);
}

#[test]
fn thumb_contact_point_is_on_the_outer_face_opposite_its_pad() {
    let r = robot();
    let ik = solver(WholeBodyOptions::default());
    let (link, p) = ik.contact_link_point(0);
    assert_eq!(r.link_name(link), "f0_distal");
    assert!((p - Point3::new(0.0, 0.009, 0.015)).norm() < 1e-12, "{p}");
    let q = start_q(BENT);
    let frames = r.forward(&q);
    let pad = frames.link(r.tip_link(0)).translation.vector;
    let outer = ik.contact_point(&q, 0).coords;
    assert!(
        ((pad - outer).norm() - 0.018).abs() < 1e-9,
        "18 mm through the distal link"
    );
    for f in 1..FINGERS {
        let tip = frames.link(r.tip_link(f)).translation.vector;
        assert!(
            (ik.contact_point(&q, f).coords - tip).norm() < 1e-12,
            "finger {f} uses its pad centre"
        );
    }
}

/// Options whose thresholds put the current pose's condition number between
/// slow-down and hold (or beyond hold), so the law is tested on a real pose.
fn thresholds_around(kappa: f64, slow: f64, hold: f64) -> WholeBodyOptions {
    WholeBodyOptions {
        slowdown_condition: kappa * slow,
        hold_condition: kappa * hold,
        ..WholeBodyOptions::default()
    }
}

/// Candidate targets near `q0`: the contact points of nearby poses (fingers
/// straighter or more bent, the arm nudged joint by joint).
fn nearby_targets(ik: &WholeBodyIk, q0: &[f64]) -> Vec<[Option<Point3<f64>>; FINGERS]> {
    let mut out = Vec::new();
    for k in [-0.04, 0.04, -0.1, 0.1] {
        let mut q = q0.to_vec();
        for x in &mut q[6..] {
            *x += k;
        }
        out.push(targets_of(ik, &q, [true; FINGERS]));
        for j in 0..6 {
            let mut q = q0.to_vec();
            q[j] += k;
            out.push(targets_of(ik, &q, [true; FINGERS]));
        }
    }
    out
}

/// The condition number before and after one unthrottled step toward `t`.
fn condition_change(q0: &[f64], t: &[Option<Point3<f64>>; FINGERS]) -> (f64, f64) {
    let mut free = solver(WholeBodyOptions {
        slowdown_condition: 1e6,
        hold_condition: 2e6,
        ..WholeBodyOptions::default()
    });
    let mut q = q0.to_vec();
    let before = step(&mut free, &mut q, t).condition_number;
    let after = step(&mut free, &mut q.clone(), t).condition_number;
    (before, after)
}

/// Nearly straight fingers, and a target whose step raises (`deeper`) or
/// lowers the condition number.
fn singular_case(deeper: bool) -> (Vec<f64>, f64, [Option<Point3<f64>>; FINGERS]) {
    let q0 = start_q([0.0, 0.08, 0.08, 0.08]);
    let ik = solver(WholeBodyOptions::default());
    for t in nearby_targets(&ik, &q0) {
        let (before, after) = condition_change(&q0, &t);
        if (after > before) == deeper && (after - before).abs() > 1e-3 * before {
            return (q0, before, t);
        }
    }
    panic!(
        "no nearby target {} the condition number",
        if deeper { "raises" } else { "lowers" }
    );
}

#[test]
fn a_step_deeper_into_a_singularity_is_held_with_the_reason() {
    let (q0, kappa, t) = singular_case(true);
    let mut ik = solver(thresholds_around(kappa, 0.5, 0.9));
    let mut q = q0.clone();
    let r = step(&mut ik, &mut q, &t);
    assert_eq!(r.hold, Some(HoldReason::Singularity), "{r:?}");
    assert_eq!(r.limited_by, Some(Limiter::Singularity));
    assert_eq!(r.speed_scale, 0.0);
    assert_eq!(q, q0, "held: nothing moved");
    assert_eq!(r.hold.map(HoldReason::as_str), Some("singularity"));
}

#[test]
fn between_the_thresholds_a_step_deeper_is_slowed_linearly() {
    let (q0, kappa, t) = singular_case(true);
    let options = thresholds_around(kappa, 0.5, 1.5);
    let expected =
        (options.hold_condition - kappa) / (options.hold_condition - options.slowdown_condition);
    let mut ik = solver(options);
    let mut q = q0.clone();
    let r = step(&mut ik, &mut q, &t);
    assert_eq!(r.limited_by, Some(Limiter::Singularity), "{r:?}");
    assert!(
        (r.speed_scale - expected).abs() < 1e-9 || r.speed_scale < expected,
        "{} vs {expected}",
        r.speed_scale
    );
    assert!(r.speed_scale > 0.0 && r.hold.is_none(), "{r:?}");
    assert!(
        r.damping_m > ik.options().damping_m,
        "damping grows past the slow-down threshold"
    );
}

#[test]
fn leaving_a_singularity_moves_at_full_speed() {
    let (q0, kappa, t) = singular_case(false);
    let mut ik = solver(thresholds_around(kappa, 0.5, 0.9));
    let mut q = q0.clone();
    let r = step(&mut ik, &mut q, &t);
    assert_eq!(r.hold, None, "{r:?}");
    assert_ne!(r.limited_by, Some(Limiter::Singularity));
    assert!(r.max_joint_step > 0.0 && total(&r) < r.residual_before_m);
}

#[test]
fn the_active_set_may_change_from_step_to_step() {
    let mut ik = solver(WholeBodyOptions::default());
    let mut q = start_q(BENT);
    let mut goal = q.clone();
    goal[1] += 0.05;
    for g in &mut goal[6..] {
        *g += 0.2;
    }
    let sets = [
        [true, true, false, false],
        [false, true, true, true],
        [true, false, false, false],
        [true, true, true, true],
        [false, false, false, false],
    ];
    for i in 0..300 {
        let active = sets[(i / 7) % sets.len()];
        let t = targets_of(&ik, &goal, active);
        let r = step(&mut ik, &mut q, &t);
        for (f, &on) in active.iter().enumerate() {
            assert_eq!(r.residual_m[f].is_some(), on, "step {i}: {r:?}");
        }
        assert!(
            total(&r) <= r.residual_before_m.max(1e-4) + 1e-12,
            "step {i}: {r:?}"
        );
        assert!(ik.robot.within_limits(&q));
    }
    let t = targets_of(&ik, &goal, [true; FINGERS]);
    for _ in 0..300 {
        step(&mut ik, &mut q, &t);
    }
    let r = step(&mut ik, &mut q, &t);
    assert!(
        total(&r) < 2e-3,
        "all four reached after the switching: {r:?}"
    );
}

#[test]
fn an_out_of_reach_target_is_sought_without_blowing_up() {
    let mut ik = solver(WholeBodyOptions::default());
    let mut q = start_q(BENT);
    let here = ik.contact_point(&q, 1);
    let far = here + Vector3::new(2.0, 1.0, 0.5);
    let t = [None, Some(far), None, None];
    let start = (far - here).norm();
    let mut previous = start;
    let mut history = Vec::new();
    for i in 0..1500 {
        let r = step(&mut ik, &mut q, &t);
        let now = r.residual_m[1].unwrap_or(f64::NAN);
        assert!(
            now.is_finite() && q.iter().all(|x| x.is_finite()),
            "step {i}"
        );
        assert!(now <= previous + 1e-12, "step {i}: {now} after {previous}");
        assert!(ik.robot.within_limits(&q));
        previous = now;
        history.push(q.clone());
    }
    // The arm reaches ~0.9 m from the shoulder; the target is ~2.3 m away.
    assert!(
        previous < start - 0.3,
        "moved toward it: {previous} of {start}"
    );
    let settle = history[history.len() - 100]
        .iter()
        .zip(&q)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(
        settle < 0.05,
        "settled near the closest point: {settle} rad in the last 100 steps"
    );
}

#[test]
fn the_palm_rolls_level_while_the_fingertips_stay_on_target() {
    let mut ik = solver(WholeBodyOptions::default());
    let mut q = start_q(BENT);
    q[3] = 0.4; // wrist roll: palm x tilted
    q[5] = 0.3;
    let roll = |ik: &WholeBodyIk, q: &[f64]| {
        let frames = ik.robot.forward(q);
        (frames.link(ik.robot.palm_link()).rotation * Vector3::x())
            .z
            .abs()
    };
    let before = roll(&ik, &q);
    assert!(before > 0.05, "the palm starts rolled: {before}");
    let t = targets_of(&ik, &q, [false, true, false, false]);
    for _ in 0..500 {
        step(&mut ik, &mut q, &t);
    }
    let r = step(&mut ik, &mut q, &t);
    let after = roll(&ik, &q);
    assert!(after < 0.01, "palm level: |x·z| {before} -> {after}");
    assert!(r.residual_m[1].unwrap_or(f64::NAN) < 2e-4, "{r:?}");
}

#[test]
fn inactive_fingers_move_to_the_rest_pose() {
    let rest = [[0.0, 0.3, 0.4, 0.2]; FINGERS];
    let mut ik = solver(WholeBodyOptions::default());
    assert!(
        ik.set_rest_pose([[f64::NAN; JOINTS_PER_FINGER]; FINGERS])
            .is_err()
    );
    assert_eq!(ik.set_rest_pose(rest), Ok(()));
    let mut q = start_q([0.1, 1.0, 1.0, 0.8]);
    let t = targets_of(&ik, &q, [false, true, false, false]);
    for _ in 0..600 {
        step(&mut ik, &mut q, &t);
    }
    for f in [0, 2, 3] {
        let fq = Robot::finger_q(&q, f);
        for j in 0..JOINTS_PER_FINGER {
            assert!(
                (fq[j] - rest[f][j]).abs() < 1e-3,
                "finger {f} joint {j}: {fq:?}"
            );
        }
    }
    let index = Robot::finger_q(&q, 1);
    assert!(
        (index[1] - rest[1][1]).abs() > 0.1,
        "the active finger keeps its task: {index:?}"
    );
}

#[test]
fn without_the_nullspace_goals_only_the_tasks_move_the_joints() {
    let mut ik = solver(WholeBodyOptions::default());
    ik.set_rest_pose([[0.0, 0.3, 0.4, 0.2]; FINGERS])
        .unwrap_or_else(|e| panic!("{e}"));
    let mut q = start_q([0.1, 1.0, 1.0, 0.8]);
    let q0 = q.clone();
    // The index 1 cm down; the others idle, far from the rest pose.
    let mut t = targets_of(&ik, &q, [false, true, false, false]);
    t[1] = t[1].map(|p| p - Vector3::new(0.0, 0.0, 0.01));
    for _ in 0..50 {
        let r = ik
            .step_without_nullspace(&mut q, &t, DT)
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(r.hold.is_none(), "{r:?}");
    }
    assert!(
        (ik.contact_point(&q, 1) - t[1].unwrap_or_else(Point3::origin)).norm() < 1e-3,
        "the task is still served"
    );
    for f in [0, 2, 3] {
        assert_eq!(
            Robot::finger_q(&q, f),
            Robot::finger_q(&q0, f),
            "finger {f}"
        );
    }
    // With them, the idle fingers head for the rest pose.
    step(&mut ik, &mut q, &t);
    assert_ne!(Robot::finger_q(&q, 0), Robot::finger_q(&q0, 0));
}

#[test]
fn refused_requests_say_what_is_wrong_and_change_nothing() {
    let mut ik = solver(WholeBodyOptions::default());
    let mut q = start_q(BENT);
    let q0 = q.clone();
    let t = [None, Some(Point3::new(f64::NAN, 0.0, 0.0)), None, None];
    assert_eq!(
        ik.step(&mut q, &t, DT),
        Err(WholeBodyError::NonFiniteTarget { finger: 1 })
    );
    assert!(matches!(
        ik.step(&mut q, &[None; 4], 0.0),
        Err(WholeBodyError::BadTimeStep { .. })
    ));
    let mut short = vec![0.0; 5];
    assert!(matches!(
        ik.step(&mut short, &[None; 4], DT),
        Err(WholeBodyError::WrongLength {
            what: "q",
            expected: 22,
            found: 5
        })
    ));
    assert_eq!(q, q0);
    let bad = WholeBodyOptions {
        hold_condition: 10.0,
        ..WholeBodyOptions::default()
    };
    let err = WholeBodyIk::new(&robot(), bad).err();
    assert!(err.is_some_and(|e| e.to_string().contains("hold_condition")));
    let bad = WholeBodyOptions {
        velocity_limits: Some(vec![1.0; 3]),
        ..WholeBodyOptions::default()
    };
    assert!(matches!(
        WholeBodyIk::new(&robot(), bad),
        Err(WholeBodyError::WrongLength {
            what: "velocity_limits",
            ..
        })
    ));
}

#[test]
fn a_joint_inside_its_margin_only_moves_away_from_its_limit() {
    let mut ik = solver(WholeBodyOptions::default());
    let mut q = start_q([0.0, 0.6, 0.005, 0.3]);
    // Targets that want the PIP joints extended (below their 0 limit).
    let mut goal = q.clone();
    for f in 0..FINGERS {
        goal[Robot::finger_joint(f, 2)] = 0.0;
        goal[Robot::finger_joint(f, 1)] -= 0.1;
    }
    let t = targets_of(&ik, &goal, [true; FINGERS]);
    for _ in 0..50 {
        let before = q.clone();
        step(&mut ik, &mut q, &t);
        for f in 0..FINGERS {
            let j = Robot::finger_joint(f, 2);
            assert!(
                q[j] >= before[j].min(0.02) - 1e-12,
                "PIP {f}: {} -> {}",
                before[j],
                q[j]
            );
        }
    }
}

/// A pose (from a fixed pseudo-random sequence of in-limit poses) whose
/// condition number at the default thresholds lies in `range`, with a nearby
/// target whose step raises it.
fn pose_with_condition(
    range: std::ops::Range<f64>,
) -> (Vec<f64>, f64, [Option<Point3<f64>>; FINGERS]) {
    let r = robot();
    let mut ik = solver(WholeBodyOptions::default());
    let mut seed = 0x9e37_79b9_7f4a_7c15u64;
    let mut uniform = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    for _ in 0..5000 {
        let q: Vec<f64> = (0..r.dof())
            .map(|j| {
                let l = r.limits(j);
                l.lower + 0.05 + (l.upper - l.lower - 0.1) * uniform()
            })
            .collect();
        let kappa = condition_at(&mut ik, &q);
        if !range.contains(&kappa) {
            continue;
        }
        for t in nearby_targets(&ik, &q) {
            let (before, after) = condition_change(&q, &t);
            if after > before * 1.001 {
                return (q, kappa, t);
            }
        }
    }
    panic!("no pose with a condition number in {range:?}");
}

#[test]
fn default_thresholds_hold_a_step_deeper_from_a_pose_past_30() {
    let (q0, kappa, t) = pose_with_condition(30.0..1e9);
    let mut ik = solver(WholeBodyOptions::default());
    let mut q = q0.clone();
    let r = step(&mut ik, &mut q, &t);
    assert!(kappa >= 30.0);
    assert_eq!(r.hold, Some(HoldReason::Singularity), "κ {kappa}: {r:?}");
    assert_eq!(q, q0);
    assert_eq!(r.damping_m, ik.options().max_damping_m);
}

#[test]
fn default_thresholds_slow_a_step_deeper_between_17_and_30() {
    let (q0, kappa, t) = pose_with_condition(18.0..29.0);
    let mut ik = solver(WholeBodyOptions::default());
    let mut q = q0.clone();
    let r = step(&mut ik, &mut q, &t);
    assert_eq!(r.limited_by, Some(Limiter::Singularity), "κ {kappa}: {r:?}");
    assert!(
        r.speed_scale <= (30.0 - kappa) / 13.0 + 1e-12,
        "κ {kappa}: {r:?}"
    );
    assert!(r.max_joint_step > 0.0 && r.hold.is_none(), "{r:?}");
}

/// κ at `q` (a step toward where the contacts already are moves nothing).
fn condition_at(ik: &mut WholeBodyIk, q: &[f64]) -> f64 {
    let t = targets_of(ik, q, [true; FINGERS]);
    step(ik, &mut q.to_vec(), &t).condition_number
}
