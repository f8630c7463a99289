//! Hand-only kinematics in the palm frame: the fixed chain from `palm` to each
//! finger's tip and pad frames, driven by that finger's four joints alone.
//!
//! The hand servo evaluates these at its loop rate (250 Hz, for fingertip
//! trajectories), so they use only fixed-size nalgebra types: no allocation,
//! no tree walk, no look-ups by name.

use nalgebra::{Isometry3, Matrix3x4, Point3, Vector3};

use crate::JOINTS_PER_FINGER;
use crate::error::ModelError;
use crate::model::{ActuatedJoint, LinkNode, Motion, Robot};

/// The edges from `palm` down to one frame of one finger. Each step's motion
/// carries the finger-local joint index (0..4).
#[derive(Debug, Clone)]
pub(crate) struct FingerChain {
    steps: Vec<(Isometry3<f64>, Motion)>,
}

impl FingerChain {
    /// The chain from `palm` to `link`, which must pass through `f{f}_j0..j3`
    /// in order and through no other moving joint.
    pub(crate) fn build(
        links: &[LinkNode],
        joints: &[ActuatedJoint],
        palm: usize,
        f: usize,
        link: usize,
    ) -> Result<FingerChain, ModelError> {
        let mut steps = Vec::new();
        let mut found = Vec::new();
        let mut node = link;
        let mut reached_palm = false;
        while let Some(parent) = links[node].parent {
            // Re-index the finger's joints 0..4; a joint of another finger
            // gets a meaningless index here but fails the check below.
            let motion = match links[node].motion {
                Motion::Fixed => Motion::Fixed,
                Motion::Revolute { axis, q } => {
                    found.push(q);
                    Motion::Revolute {
                        axis,
                        q: q.wrapping_sub(Robot::finger_joint(f, 0)),
                    }
                }
                Motion::Prismatic { axis, q } => {
                    found.push(q);
                    Motion::Prismatic {
                        axis,
                        q: q.wrapping_sub(Robot::finger_joint(f, 0)),
                    }
                }
            };
            steps.push((links[node].origin, motion));
            node = parent;
            if node == palm {
                reached_palm = true;
                break;
            }
        }
        steps.reverse();
        found.reverse();
        let expected: Vec<usize> = (0..JOINTS_PER_FINGER)
            .map(|j| Robot::finger_joint(f, j))
            .collect();
        if !reached_palm || found != expected {
            return Err(ModelError::FingerChain {
                finger: f,
                link: links[link].name.clone(),
                found: if reached_palm {
                    found.iter().map(|&q| joints[q].name.clone()).collect()
                } else {
                    vec!["(does not hang from palm)".to_owned()]
                },
            });
        }
        Ok(FingerChain { steps })
    }

    /// Pose of the chain's end frame in the palm frame.
    #[inline]
    pub(crate) fn pose(&self, q: &[f64; JOINTS_PER_FINGER]) -> Isometry3<f64> {
        let mut t = Isometry3::identity();
        for (origin, motion) in &self.steps {
            t *= origin;
            if let Motion::Revolute { q: j, .. } | Motion::Prismatic { q: j, .. } = *motion {
                t *= motion.transform(q[j]);
            }
        }
        t
    }

    /// End-frame origin in the palm frame and its 3×4 position Jacobian.
    #[inline]
    pub(crate) fn position_jacobian(
        &self,
        q: &[f64; JOINTS_PER_FINGER],
    ) -> (Point3<f64>, Matrix3x4<f64>) {
        let mut t = Isometry3::identity();
        // (axis, point on axis or None for prismatic) per finger joint, palm frame.
        let mut axes = [(Vector3::zeros(), None::<Vector3<f64>>); JOINTS_PER_FINGER];
        for (origin, motion) in &self.steps {
            t *= origin;
            match *motion {
                Motion::Fixed => {}
                Motion::Revolute { axis, q: j } => {
                    axes[j] = (t.rotation * axis.into_inner(), Some(t.translation.vector));
                    t *= motion.transform(q[j]);
                }
                Motion::Prismatic { axis, q: j } => {
                    axes[j] = (t.rotation * axis.into_inner(), None);
                    t *= motion.transform(q[j]);
                }
            }
        }
        let p = t.translation.vector;
        let mut jac = Matrix3x4::zeros();
        for (j, (a, o)) in axes.iter().enumerate() {
            let col = match o {
                Some(o) => a.cross(&(p - o)),
                None => *a,
            };
            jac.set_column(j, &col);
        }
        (Point3::from(p), jac)
    }
}

impl Robot {
    /// Fingertip contact point of finger `f` in the palm frame (m), from the
    /// finger's four joint angles (rad). Does not allocate.
    ///
    /// # Panics
    /// If `f >= 4`.
    pub fn fingertip_in_palm(&self, f: usize, finger_q: &[f64; JOINTS_PER_FINGER]) -> Point3<f64> {
        Point3::from(self.tip_chains[f].pose(finger_q).translation.vector)
    }

    /// Pose of finger `f`'s tip frame (`f{F}_tip`) in the palm frame.
    ///
    /// # Panics
    /// If `f >= 4`.
    pub fn tip_pose_in_palm(
        &self,
        f: usize,
        finger_q: &[f64; JOINTS_PER_FINGER],
    ) -> Isometry3<f64> {
        self.tip_chains[f].pose(finger_q)
    }

    /// Pose of finger `f`'s tactile pad frame (`f{F}_pad`) in the palm frame:
    /// maps taxel coordinates (m, pad frame) to the palm.
    ///
    /// # Panics
    /// If `f >= 4`.
    pub fn pad_pose_in_palm(
        &self,
        f: usize,
        finger_q: &[f64; JOINTS_PER_FINGER],
    ) -> Isometry3<f64> {
        self.pad_chains[f].pose(finger_q)
    }

    /// ∂(fingertip position in palm, m) / ∂(finger joints, rad): column `j` is
    /// finger joint `j`. Does not allocate.
    ///
    /// # Panics
    /// If `f >= 4`.
    pub fn fingertip_jacobian_in_palm(
        &self,
        f: usize,
        finger_q: &[f64; JOINTS_PER_FINGER],
    ) -> Matrix3x4<f64> {
        self.tip_chains[f].position_jacobian(finger_q).1
    }

    /// Fingertip position and its Jacobian together (one chain walk).
    ///
    /// # Panics
    /// If `f >= 4`.
    pub fn fingertip_and_jacobian_in_palm(
        &self,
        f: usize,
        finger_q: &[f64; JOINTS_PER_FINGER],
    ) -> (Point3<f64>, Matrix3x4<f64>) {
        self.tip_chains[f].position_jacobian(finger_q)
    }
}
