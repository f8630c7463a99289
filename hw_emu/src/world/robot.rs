//! The project's URDF robot model ([`kinematics::Robot`]) as the world's
//! arm and hand: its forward kinematics and analytic Jacobian, the collision
//! shapes of every link below a finger's first joint, those of the palm and
//! the moving arm links, the palm, and the pad frames.

use super::geometry::{ShapeSpec, Solid};
use super::hand::{
    BodyLink, DOF, FINGERS, HandLink, HandModel, JointVector, Kinematics, PadMount, finger_joint,
};
use kinematics::{Frames, Robot, Shape};
use nalgebra::{DMatrix, Isometry3, Matrix3x4, Point3};
use std::sync::{Mutex, PoisonError};

/// Why a robot model cannot serve as the world's hand.
#[derive(Debug, thiserror::Error)]
pub enum RobotHandError {
    /// The model has fewer joints than arm + four 4-joint fingers.
    #[error(
        "robot model {name:?} has {dof} joints; the world needs at least {DOF} (6 arm + 4×4 finger)"
    )]
    TooFewJoints {
        /// The model's name.
        name: String,
        /// Its joint count.
        dof: usize,
    },
    /// No collision shape hangs below some finger's joints.
    #[error(
        "robot model {name:?}: finger {finger} has no collision shapes, so it could touch nothing"
    )]
    FingerWithoutShapes {
        /// The model's name.
        name: String,
        /// The finger.
        finger: usize,
    },
}

#[derive(Debug)]
struct Buffers {
    frames: Frames,
    q: Vec<f64>,
    jacobian: DMatrix<f64>,
}

/// [`Robot`] behind the world's [`Kinematics`] trait.
#[derive(Debug)]
pub struct RobotKinematics {
    robot: Robot,
    /// Reused buffers, so neither FK nor Jacobians allocate: frames, the
    /// full joint vector (models may have more than 22 joints; the extra
    /// ones stay at 0) and a Jacobian. A mutex, uncontended, so the world can
    /// be shared between the emulator's threads.
    buffers: Mutex<Buffers>,
}

impl RobotKinematics {
    /// Wraps a loaded model.
    pub fn new(robot: Robot) -> Self {
        let buffers = Mutex::new(Buffers {
            frames: robot.new_frames(),
            q: vec![0.0; robot.dof()],
            jacobian: DMatrix::zeros(6, robot.dof()),
        });
        RobotKinematics { robot, buffers }
    }

    /// The model.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }
}

impl Kinematics for RobotKinematics {
    fn link_count(&self) -> usize {
        self.robot.link_count()
    }

    fn forward(&self, q: &JointVector, poses: &mut [Isometry3<f64>]) {
        let mut b = self.buffers.lock().unwrap_or_else(PoisonError::into_inner);
        let Buffers {
            frames, q: full, ..
        } = &mut *b;
        full[..DOF].copy_from_slice(q);
        self.robot.forward_into(full, frames);
        for (out, pose) in poses.iter_mut().zip(frames.as_slice()) {
            *out = *pose;
        }
    }

    fn finger_point_jacobian(
        &self,
        q: &JointVector,
        link: usize,
        point: &Point3<f64>,
        finger: usize,
        _scratch: &mut Vec<Isometry3<f64>>,
    ) -> Matrix3x4<f64> {
        let mut b = self.buffers.lock().unwrap_or_else(PoisonError::into_inner);
        let Buffers {
            frames,
            q: full,
            jacobian,
        } = &mut *b;
        full[..DOF].copy_from_slice(q);
        self.robot.forward_into(full, frames);
        self.robot
            .jacobian_into(frames, &[(link, *point)], jacobian);
        Matrix3x4::from_fn(|r, c| jacobian[(r, finger_joint(finger, c))])
    }
}

/// The finger a link belongs to: the one whose first joint's child link is
/// the link or one of its ancestors.
fn finger_of(robot: &Robot, link: usize) -> Option<usize> {
    let roots: Vec<usize> = (0..FINGERS)
        .map(|f| robot.joint_link(finger_joint(f, 0)))
        .collect();
    let mut node = Some(link);
    while let Some(n) = node {
        if let Some(f) = roots.iter().position(|&r| r == n) {
            return Some(f);
        }
        node = robot.parent_link(n);
    }
    None
}

/// Whether a link moves with some actuated joint (it is the child of one,
/// or hangs below one); the fixed base does not.
fn moves(robot: &Robot, link: usize) -> bool {
    let children: Vec<usize> = (0..robot.dof()).map(|j| robot.joint_link(j)).collect();
    let mut node = Some(link);
    while let Some(n) = node {
        if children.contains(&n) {
            return true;
        }
        node = robot.parent_link(n);
    }
    false
}

fn solid_of(s: &kinematics::LinkShape) -> Solid {
    let spec = match s.shape {
        Shape::Box { half_extents } => ShapeSpec::Box { half_extents },
        Shape::Cylinder {
            radius,
            half_length,
        } => ShapeSpec::Cylinder {
            radius,
            half_length,
        },
        Shape::Sphere { radius } => ShapeSpec::Sphere { radius },
    };
    Solid::new(spec, s.origin)
}

impl HandModel {
    /// The arm and hand of a URDF robot model.
    pub fn from_robot(robot: Robot) -> Result<HandModel, RobotHandError> {
        if robot.dof() < DOF {
            return Err(RobotHandError::TooFewJoints {
                name: robot.name().to_string(),
                dof: robot.dof(),
            });
        }
        let mut links = Vec::new();
        let mut body_links = Vec::new();
        for s in robot.collision_shapes() {
            let name = robot.link_name(s.link).to_string();
            match finger_of(&robot, s.link) {
                Some(finger) => links.push(HandLink {
                    finger,
                    name,
                    link: s.link,
                    solid: solid_of(s),
                }),
                None if moves(&robot, s.link) => body_links.push(BodyLink {
                    name,
                    link: s.link,
                    solid: solid_of(s),
                }),
                None => {}
            }
        }
        if let Some(finger) = (0..FINGERS).find(|&f| links.iter().all(|l| l.finger != f)) {
            return Err(RobotHandError::FingerWithoutShapes {
                name: robot.name().to_string(),
                finger,
            });
        }
        let pads = std::array::from_fn(|f| PadMount {
            link: robot.pad_link(f),
            origin: Isometry3::identity(),
        });
        Ok(HandModel {
            palm_link: robot.palm_link(),
            links,
            body_links,
            pads,
            kinematics: Box::new(RobotKinematics::new(robot)),
        })
    }
}
