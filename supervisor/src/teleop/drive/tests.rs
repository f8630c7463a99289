//! The arm's increments against a model of the path mode: the controller
//! adds each increment to the location values it holds, and the drive sees
//! that location only some cycles late. The increments stay within their
//! bounds, the arm reaches the target without ringing, also with the tool
//! pointing straight down (where O and T are ill-defined).

use super::*;
use nalgebra::Vector3;

/// The path mode as the drive meets it: `lag` cycles between the location
/// the controller holds and the one the drive reads.
struct PathModel {
    history: Vec<[f64; 6]>,
    lag: usize,
}

impl PathModel {
    fn new(start: &ArmPose, lag: usize) -> Self {
        let v = [
            start.pos_m[0],
            start.pos_m[1],
            start.pos_m[2],
            start.oat_rad[0],
            start.oat_rad[1],
            start.oat_rad[2],
        ];
        Self {
            history: vec![v; lag + 1],
            lag,
        }
    }

    /// What the controller reports, `lag` cycles late: its location
    /// normalized (A in [0, π]), as the emulated controller reports it.
    fn seen(&self) -> ArmPose {
        let v = self.history[self.history.len() - 1 - self.lag];
        ArmPose {
            pos_m: [v[0], v[1], v[2]],
            oat_rad: puma560::rotation_to_oat(&puma560::oat_to_rotation([v[3], v[4], v[5]])),
        }
    }

    fn now(&self) -> ArmPose {
        let v = self.history[self.history.len() - 1];
        ArmPose {
            pos_m: [v[0], v[1], v[2]],
            oat_rad: [v[3], v[4], v[5]],
        }
    }

    fn apply(&mut self, inc: &[f64; 6]) {
        let mut v = self.history[self.history.len() - 1];
        for i in 0..6 {
            v[i] += inc[i];
        }
        self.history.push(v);
    }
}

fn distance(a: &ArmPose, b: &ArmPose) -> (f64, f64) {
    let dp = (Vector3::from(a.pos_m) - Vector3::from(b.pos_m)).norm();
    let turn = (b.rotation() * a.rotation().inverse()).angle();
    (dp, turn)
}

/// Runs `cycles` path cycles; checks every increment's bounds and that the
/// position error never grows past its start (no overshoot ringing).
fn run(start: &ArmPose, target: &ArmPose, lag: usize, cycles: usize) -> ArmPose {
    let cfg = DriveConfig::default();
    let mut m = PathModel::new(start, lag);
    let (d0, _) = distance(start, target);
    for n in 0..cycles {
        let inc = arm_increment(&m.seen(), target, &cfg);
        let step = (inc[0] * inc[0] + inc[1] * inc[1] + inc[2] * inc[2]).sqrt();
        assert!(step <= cfg.arm_max_step_m + 1e-12, "cycle {n}: {step} m");
        assert!(
            arm_bridge::process::check_increment(&inc).is_ok(),
            "cycle {n}: {inc:?}"
        );
        let a = m.seen().oat_rad[1];
        let turn = arm_bridge::process::increment_turn_rad(&inc, a);
        assert!(
            arm_bridge::process::check_turn(&inc, a).is_ok(),
            "cycle {n}: turn {turn} of {inc:?} at A = {a}"
        );
        m.apply(&inc);
        let (d, _) = distance(&m.now(), target);
        assert!(
            d <= d0 + 1e-4,
            "cycle {n}: {d} m from the target, started {d0}"
        );
    }
    m.now()
}

fn arm_start() -> [f64; 6] {
    [0.2, -0.6, 0.4, 0.3, 0.9, -0.2]
}

#[test]
fn an_arm_target_2_cm_away_is_reached_with_bounded_increments_despite_lag() {
    let q = arm_start();
    let start = ArmPose::of_joints(&q);
    let mut pose = puma560::forward(&q);
    pose.translation.vector += Vector3::new(0.02, -0.01, 0.005);
    let near = puma560::inverse(&pose, puma560::config_of(&q), &q).unwrap();
    let target = ArmPose::of_joints(&near);
    for lag in [0, 1, 2, 3] {
        let end = run(&start, &target, lag, 80);
        let (d, turn) = distance(&end, &target);
        assert!(d < 2e-4, "lag {lag}: {} mm off", d * 1000.0);
        assert!(turn < 1e-3, "lag {lag}: {turn} rad off");
    }
}

#[test]
fn a_turn_is_reached_in_bounded_steps() {
    let q = arm_start();
    let mut q2 = q;
    q2[3] += 0.3;
    q2[5] -= 0.2;
    let end = run(&ArmPose::of_joints(&q), &ArmPose::of_joints(&q2), 2, 150);
    let (d, turn) = distance(&end, &ArmPose::of_joints(&q2));
    assert!(d < 2e-4 && turn < 2e-3, "{d} m, {turn} rad off");
}

#[test]
fn with_the_tool_pointing_down_a_small_tilt_needs_no_large_turn() {
    // A = 180° exactly: O and T alone are not defined, only O − T.
    let start = ArmPose {
        pos_m: [0.5, 0.1, 0.4],
        oat_rad: [0.4, std::f64::consts::PI, -0.3],
    };
    for (tilt_o, tilt) in [(1.2, 3f64.to_radians()), (-2.5, 0.5f64.to_radians())] {
        let target = ArmPose {
            pos_m: [0.5, 0.11, 0.4],
            oat_rad: [
                tilt_o,
                std::f64::consts::PI - tilt,
                -0.3 + tilt_o - 0.4 + 0.1,
            ],
        };
        let end = run(&start, &target, 1, 200);
        let (d, turn) = distance(&end, &target);
        assert!(d < 2e-4 && turn < 2e-3, "{d} m, {turn} rad off");
    }
}

#[test]
fn equivalent_oat_triples_are_the_same_rotation_and_the_nearest_is_chosen() {
    let near = [3.0, 1.0, -3.0];
    let r = puma560::oat_to_rotation([-3.0, -1.0, 0.2]);
    let v = oat_near(&r, near);
    assert!((puma560::oat_to_rotation(v).angle_to(&r)) < 1e-9, "{v:?}");
    // A as reported, in [0, π]; O and T within half a turn of `near`.
    assert!((0.0..=std::f64::consts::PI).contains(&v[1]), "{v:?}");
    for i in [0, 2] {
        assert!(
            (v[i] - near[i]).abs() <= std::f64::consts::PI + 1e-9,
            "{v:?}"
        );
    }
    // Singular: pointing down, O − T defined; the change is split.
    let down = puma560::oat_to_rotation([0.5, std::f64::consts::PI, 0.1]);
    let v = oat_near(&down, [0.2, std::f64::consts::PI, 0.0]);
    assert!(
        (puma560::oat_to_rotation(v).angle_to(&down)) < 1e-9,
        "{v:?}"
    );
    assert!(
        (v[0] - 0.3).abs() < 1e-9 && (v[2] + 0.1).abs() < 1e-9,
        "{v:?}"
    );
}

#[test]
fn the_fingers_of_a_whole_body_target_are_in_finger_joint_order() {
    let q: WholeBodyQ = std::array::from_fn(|i| i as f64);
    let f = fingers_of(&q);
    assert_eq!(f[0], [6.0, 7.0, 8.0, 9.0]);
    assert_eq!(f[3][2], (6 + 4 * 3 + 2) as f64);
}

/// The IK steps of an arm moving at constant joint velocity `qdot` (rad/s)
/// from `q0`, at the step end times `ends_ms`: each step from where the
/// one before reached.
fn steps_at(q0: [f64; 6], qdot: [f64; 6], ends_ms: &[f64]) -> Vec<ArmStep> {
    let at = |t_ms: f64| core::array::from_fn(|i| q0[i] + qdot[i] * t_ms * 1e-3);
    let mut prev = 0.0;
    ends_ms
        .iter()
        .map(|&t| {
            let s = ArmStep {
                from: at(prev),
                to: at(t),
                dt_s: (t - prev) * 1e-3,
                end_ns: (t * 1e6) as u64 + 1_000_000_000,
            };
            prev = t;
            s
        })
        .collect()
}

#[test]
fn the_follower_sends_the_same_increment_however_many_steps_the_cycle_had() {
    let q0 = arm_start();
    let qdot = [0.05, -0.04, 0.03, 0.1, -0.08, 0.06];
    let cfg = DriveConfig::default();
    let increment_after = |ends: &[f64]| {
        let mut f = ArmFollower::new();
        for s in steps_at(q0, qdot, ends) {
            f.push(&s);
        }
        let now = (ends[ends.len() - 1] * 1e6) as u64 + 1_000_000_000;
        f.increment(now, ArmPose::of_joints(&q0).oat_rad[1], &cfg)
    };
    // Steps every 10 ms; a tick between every frame; frames 0.3 ms after
    // ticks; a 250 Hz tracker: 100 ms of the same motion.
    let grid: Vec<f64> = (1..=10).map(|k| 10.0 * k as f64).collect();
    let halves: Vec<f64> = (1..=20).map(|k| 5.0 * k as f64).collect();
    let close: Vec<f64> = (1..=10)
        .flat_map(|k| [10.0 * k as f64 - 0.3, 10.0 * k as f64])
        .collect();
    let fast: Vec<f64> = (1..=25).map(|k| 4.0 * k as f64).collect();
    let want = increment_after(&grid);
    // What 28 ms of the motion is, times the share.
    let expect = whole_way(
        &ArmPose::of_joints(&steps_at(q0, qdot, &[72.0, 100.0])[1].from),
        &ArmPose::of_joints(&steps_at(q0, qdot, &[100.0])[0].to),
    )
    .map(|d| d * cfg.arm_follow);
    for (i, (w, e)) in want.iter().zip(expect).enumerate() {
        assert!(
            (w - e).abs() < 1e-3 * e.abs().max(1e-6),
            "{i}: {want:?} vs {expect:?}"
        );
    }
    for ends in [&halves, &close, &fast] {
        let got = increment_after(ends);
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            assert!(
                (g - w).abs() < 2e-3 * w.abs().max(1e-6),
                "{i}: {got:?} vs {want:?} (steps {})",
                ends.len()
            );
        }
    }
}

#[test]
fn the_follower_counts_the_part_of_a_step_inside_the_last_path_cycle() {
    let q0 = arm_start();
    let mut q1 = q0;
    q1[0] += 0.01;
    let step = |end_ms: u64| ArmStep {
        from: q0,
        to: q1,
        dt_s: 0.010,
        end_ns: end_ms * 1_000_000,
    };
    let whole = whole_way(&ArmPose::of_joints(&q0), &ArmPose::of_joints(&q1));
    // A step over [65, 75] ms seen at 100 ms: 3 of its 10 ms are inside
    // the window [72, 100] ms.
    let mut f = ArmFollower::new();
    f.push(&step(75));
    let w = f.window(100_000_000);
    for i in 0..6 {
        assert!((w[i] - 0.3 * whole[i]).abs() < 1e-12, "{w:?} vs {whole:?}");
    }
    // Wholly before the window: dropped; a bad step is not taken.
    f.push(&ArmStep {
        dt_s: f64::NAN,
        ..step(99)
    });
    assert_eq!(f.window(103_000_000), [0.0; 6]);
    assert!(f.steps.is_empty());
    // The increment stays within one cycle's bounds however large the
    // motion.
    let mut far = q0;
    far[0] += 0.5;
    f.push(&ArmStep {
        to: far,
        ..step(100)
    });
    let inc = f.increment(
        100_000_000,
        ArmPose::of_joints(&q0).oat_rad[1],
        &DriveConfig::default(),
    );
    let len = (inc[0] * inc[0] + inc[1] * inc[1] + inc[2] * inc[2]).sqrt();
    assert!(
        len <= DriveConfig::default().arm_max_step_m + 1e-12,
        "{inc:?}"
    );
    assert!(
        arm_bridge::process::check_increment(&inc).is_ok(),
        "{inc:?}"
    );
}

#[test]
fn the_follower_keeps_its_newest_steps_in_fixed_room() {
    let q0 = arm_start();
    let mut q1 = q0;
    q1[1] += 0.001;
    let whole = whole_way(&ArmPose::of_joints(&q0), &ArmPose::of_joints(&q1));
    let mut f = ArmFollower::new();
    // 10 kHz steps: 280 in a path cycle, more than it keeps.
    let at = |k: u64| 1_000_000_000 + k * 100_000;
    for k in 1..=300 {
        f.push(&ArmStep {
            from: q0,
            to: q1,
            dt_s: 1e-4,
            end_ns: at(k),
        });
    }
    assert_eq!(f.steps.len(), FOLLOWER_STEPS);
    let w = f.window(at(300));
    for i in 0..6 {
        let want = FOLLOWER_STEPS as f64 * whole[i];
        assert!((w[i] - want).abs() <= 1e-9 * want.abs().max(1.0), "{w:?}");
    }
}
