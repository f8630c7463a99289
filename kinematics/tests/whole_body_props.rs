//! Invariants of the whole-body IK over random poses, active sets and
//! targets: the residual never grows over a step toward reachable targets,
//! the nullspace motion moves no active contact point to first order, and no
//! step crosses a limit margin or a speed limit, also for unreachable targets.

mod common;

use common::{q_within_limits, robot};
use kinematics::{FINGERS, WholeBodyIk, WholeBodyOptions};
use nalgebra::{Point3, Vector3};
use proptest::prelude::*;

fn solver() -> WholeBodyIk {
    WholeBodyIk::new(robot(), WholeBodyOptions::default()).expect("default options are valid")
}

/// A random subset of the fingers (possibly empty).
fn active_set() -> impl Strategy<Value = [bool; FINGERS]> {
    proptest::array::uniform4(any::<bool>())
}

/// A joint offset of up to ±`rad` per joint.
fn offsets(rad: f64) -> impl Strategy<Value = Vec<f64>> {
    proptest::collection::vec(-rad..=rad, 22)
}

/// Distance of `x` from the nearer limit of joint `j`.
fn to_limit(j: usize, x: f64) -> f64 {
    let l = robot().limits(j);
    (x - l.lower).min(l.upper - x)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Targets are the contact points of an in-limit pose near q (so they are
    /// reachable); the total residual after a step is never above its value
    /// before (or the documented tolerance, 0.1 mm, once below it), step
    /// after step.
    #[test]
    fn residual_never_grows_toward_reachable_targets(
        q in q_within_limits(),
        delta in offsets(0.15),
        active in active_set(),
        dt in 0.002..0.05f64,
    ) {
        let r = robot();
        let mut ik = solver();
        let mut goal: Vec<f64> = q.iter().zip(&delta).map(|(a, d)| a + d).collect();
        r.clamp(&mut goal);
        let targets: [Option<Point3<f64>>; FINGERS] =
            std::array::from_fn(|f| active[f].then(|| ik.contact_point(&goal, f)));
        let tolerance = ik.options().residual_tolerance_m;
        let mut q = q;
        for i in 0..10 {
            let rep = ik.step(&mut q, &targets, dt).expect("valid request");
            let after: f64 = (0..FINGERS)
                .filter_map(|f| targets[f].map(|t| (t - ik.contact_point(&q, f)).norm_squared()))
                .sum::<f64>()
                .sqrt();
            prop_assert!(
                after <= rep.residual_before_m.max(tolerance) + 1e-12,
                "step {}: {} -> {} ({:?})", i, rep.residual_before_m, after, rep
            );
            prop_assert!(after.is_finite());
        }
    }

    /// J · dq_null ≈ 0 for the nullspace goals' projected motion. The
    /// projector is regularised with ε = 1e-12 (m²), which bounds the
    /// first-order motion of the active points by √ε/2 = 5e-7 times the size
    /// of the (lever-arm scaled) unprojected goal motion; 1e-12 m more covers
    /// rounding.
    #[test]
    fn nullspace_motion_moves_no_active_contact_point(
        q in q_within_limits(),
        active in active_set(),
        target_offset in proptest::array::uniform3(-0.05..0.05f64),
    ) {
        let r = robot();
        let mut ik = solver();
        let off = Vector3::from(target_offset);
        let targets: [Option<Point3<f64>>; FINGERS] =
            std::array::from_fn(|f| active[f].then(|| ik.contact_point(&q, f) + off));
        let q0 = {
            let mut q0 = q.clone();
            r.clamp(&mut q0);
            q0
        };
        let mut q1 = q0.clone();
        ik.step(&mut q1, &targets, 0.01).expect("valid request");
        let (goal, null) = ik.last_nullspace_step();
        let lever = ik.lever_arms();
        let scaled_goal = goal
            .iter()
            .zip(lever)
            .map(|(g, l)| (g * l).powi(2))
            .sum::<f64>()
            .sqrt();
        let points: Vec<_> = (0..FINGERS)
            .filter(|&f| active[f])
            .map(|f| ik.contact_link_point(f))
            .collect();
        let jac = r.jacobian(&q0, &points);
        for (k, _) in points.iter().enumerate() {
            let mut v = Vector3::zeros();
            for (j, d) in null.iter().enumerate() {
                v += jac.fixed_view::<3, 1>(6 * k, j) * *d;
            }
            prop_assert!(
                v.norm() <= 5e-7 * scaled_goal + 1e-12,
                "point {}: |J dq_null| = {} for a goal of {}", k, v.norm(), scaled_goal
            );
        }
    }

    /// Random poses (also inside the margins), random active sets, random
    /// targets up to 3 m away (mostly unreachable) and time steps: every
    /// step stays within the limits, keeps the margin (or does not get closer
    /// to the limit when it started inside the margin) and keeps every
    /// joint's speed within its limit over dt.
    #[test]
    fn no_step_crosses_a_margin_or_a_speed_limit(
        q in q_within_limits(),
        active in active_set(),
        targets in proptest::array::uniform4(proptest::array::uniform3(-1.5..3.0f64)),
        dt in 0.001..0.05f64,
    ) {
        let r = robot();
        let mut ik = solver();
        let margin = ik.options().limit_margin;
        let t: [Option<Point3<f64>>; FINGERS] =
            std::array::from_fn(|f| active[f].then(|| Point3::from(targets[f])));
        let mut q = q;
        for i in 0..8 {
            let before = q.clone();
            ik.step(&mut q, &t, dt).expect("valid request");
            prop_assert!(r.within_limits(&q), "step {}: {:?}", i, q);
            for j in 0..r.dof() {
                let (was, now) = (to_limit(j, before[j]), to_limit(j, q[j]));
                prop_assert!(
                    now >= was.min(margin) - 1e-12,
                    "step {} joint {}: {} from its limit, was {}", i, j, now, was
                );
                let speed = (q[j] - before[j]).abs() / dt;
                let limit = r.limits(j).velocity;
                prop_assert!(speed <= limit * (1.0 + 1e-9), "step {} joint {}: {} rad/s > {}", i, j, speed, limit);
                prop_assert!(q[j].is_finite());
            }
        }
    }
}
