//! The arm's inverse kinematics for a palm pose: the six arm joints that put
//! the `palm` frame at a target pose (base frame), by damped least squares
//! on the arm's 6×6 palm Jacobian from a seed configuration. Used to place
//! the hand over a point of a scene (tests, emulated tasks, a teleoperation
//! start pose); the fingers do not move.

use nalgebra::{Isometry3, Matrix6, Point3, Vector6};

use crate::error::PalmIkError;
use crate::model::Robot;
use crate::{ARM_JOINTS, CONVENTIONAL_DOF};

/// Iterations before giving up.
const MAX_ITERATIONS: usize = 200;
/// Damping (squared, m² / rad²): keeps the solve defined near singularities.
const DAMPING_SQ: f64 = 1e-6;
/// Position and orientation error that counts as reached (m, rad).
const TOLERANCE: f64 = 1e-6;

impl Robot {
    /// Arm joints that put the palm at `target` (base frame), starting from
    /// `seed` (a full `q`; its finger joints are kept). Joint limits are not
    /// imposed: check the answer with [`Robot::within_limits`] if it matters.
    pub fn palm_ik(
        &self,
        target: &Isometry3<f64>,
        seed: &[f64],
    ) -> Result<[f64; ARM_JOINTS], PalmIkError> {
        if seed.len() != self.dof() || self.dof() < CONVENTIONAL_DOF {
            return Err(PalmIkError::BadSeed {
                got: seed.len(),
                want: self.dof(),
            });
        }
        let mut q = seed.to_vec();
        let palm = self.palm_link();
        let point = [(palm, Point3::origin())];
        let mut jac = nalgebra::DMatrix::zeros(6, self.dof());
        let mut frames = self.new_frames();
        let mut error = Vector6::zeros();
        for _ in 0..MAX_ITERATIONS {
            self.forward_into(&q, &mut frames);
            let now = frames.link(palm);
            let dp = target.translation.vector - now.translation.vector;
            let dr = (target.rotation * now.rotation.inverse()).scaled_axis();
            error = Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z);
            if error.norm() < TOLERANCE {
                return Ok(core::array::from_fn(|i| q[i]));
            }
            self.jacobian_into(&frames, &point, &mut jac);
            let ja: Matrix6<f64> = jac.fixed_view::<6, ARM_JOINTS>(0, 0).into_owned();
            let a = ja * ja.transpose() + Matrix6::identity() * DAMPING_SQ;
            let Some(x) = a.lu().solve(&error) else {
                return Err(PalmIkError::Singular);
            };
            let dq = ja.transpose() * x;
            for (qi, d) in q.iter_mut().zip(dq.iter()) {
                *qi += d;
            }
        }
        Err(PalmIkError::Unreachable {
            residual: error.norm(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn the_palm_reaches_a_pose_pointing_down_over_the_table() {
        let robot = Robot::from_urdf_file(&Robot::default_model_path()).expect("model");
        let mut seed = vec![0.0; robot.dof()];
        seed[..6].copy_from_slice(&[0.2, 0.3, -2.9, 0.0, -0.3, 0.0]);
        let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), core::f64::consts::PI);
        let target = Isometry3::from_parts(Vector3::new(0.5, 0.0, 0.35).into(), down);
        let arm = robot.palm_ik(&target, &seed).expect("reachable");
        let mut q = seed.clone();
        q[..6].copy_from_slice(&arm);
        let palm = *robot.forward(&q).link(robot.palm_link());
        assert!((palm.translation.vector - target.translation.vector).norm() < 1e-6);
        assert!(palm.rotation.angle_to(&target.rotation) < 1e-6);
    }

    #[test]
    fn a_pose_out_of_reach_is_refused_with_the_residual() {
        let robot = Robot::from_urdf_file(&Robot::default_model_path()).expect("model");
        let seed = vec![0.1; robot.dof()];
        let target = Isometry3::translation(5.0, 0.0, 0.5);
        match robot.palm_ik(&target, &seed) {
            Err(PalmIkError::Unreachable { residual }) => assert!(residual > 3.0, "{residual}"),
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            robot.palm_ik(&target, &[0.0; 3]),
            Err(PalmIkError::BadSeed { got: 3, .. })
        ));
    }
}
