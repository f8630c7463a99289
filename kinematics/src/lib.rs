//! The robot model: arm + hand loaded from URDF, forward kinematics of the whole
//! tree, geometric Jacobians for any set of points, joint limits, the
//! hand-only fingertip kinematics (palm frame) the hand servo runs at its loop
//! rate, and the whole-body differential IK ([`WholeBodyIk`], see
//! [`whole_body`]) that teleoperation steps toward fingertip targets.
//!
//! One model drives hand_ctl's fingertip trajectories, the supervisor's IK
//! mapper and the emulator, so everything that knows where a link is asks this
//! crate. The model is a URDF file (parsed by `urdf-rs`); another hand is another
//! URDF that follows the naming convention below, not new code.
//!
//! # Joint ordering (the `q` vector)
//! `q[0..6]` are the arm joints `puma_j1`..`puma_j6`; `q[6 + 4 f + j]` is finger
//! `f` joint `j` (`f{F}_j{J}`: f = 0 thumb, 1 index, 2 middle, 3 ring; j = 0
//! abduction, 1 MCP, 2 PIP, 3 DIP). Any further actuated joints of a URDF follow,
//! in tree order. Angles in rad, prismatic positions in m. See
//! [`Robot::arm_joint`] and [`Robot::finger_joint`].
//!
//! # Frames
//! All poses are in the `base_link` frame (the arm base on the floor, z up)
//! unless a function says "in palm": those are in the `palm` frame (origin at the
//! arm flange, z out of the wrist along the fingers).
//!
//! # The shipped model (`models/dexhand_puma560.urdf`)
//! A PUMA 560 by standard DH (Corke's Robotics Toolbox `Puma560`: a2 = 0.4318,
//! d3 = 0.15005, a3 = 0.0203, d4 = 0.4318 m; its joint limits), shoulder 0.6718 m
//! above `base_link`; `puma_flange` is DH frame 6. The `palm` frame is the
//! flange frame: x across the palm (90 mm), y through it (30 mm), z along the
//! fingers (100 mm). Index, middle and ring stand on the palm's end (z = 0.1 m)
//! at x = +27, 0, −27 mm and close toward palm −y; the thumb stands opposite at
//! x = +13.5 mm, y = −45 mm and closes toward +y, so thumb and index or middle
//! tips meet. Positive abduction swings every tip toward palm −x (the ring
//! side); positive MCP, PIP, DIP flex (close). Phalanges 45, 30, 25 mm after a
//! 12 mm knuckle, 18 mm wide. Each distal link carries a 16 × 16 mm tactile pad
//! on its palmar face (`f{F}_pad`, z = outward normal) whose centre is the
//! fingertip contact point `f{F}_tip`.
//!
//! ```
//! use kinematics::Robot;
//! let robot = Robot::from_urdf_file(&Robot::default_model_path()).unwrap();
//! let q = vec![0.0; robot.dof()];
//! let frames = robot.forward(&q);
//! let flange = frames.link(robot.flange_link());
//! assert!((flange.translation.z - (0.6718 + 0.4318)).abs() < 1e-9);
//! ```

pub mod collision;
mod error;
mod fk;
mod hand;
pub mod home;
mod ik;
mod jacobian;
mod load;
mod model;
mod palm_ik;
mod shape;
pub mod whole_body;

pub use collision::{CollisionChecker, Scene};
pub use error::{IkError, ModelError, PalmIkError};
pub use fk::Frames;
pub use home::{project_path, project_root};
pub use ik::IkOptions;
pub use model::{JointKind, JointLimit, Robot};
pub use shape::{LinkShape, Shape};
pub use whole_body::{
    HoldReason, Limiter, StepReport, WholeBodyError, WholeBodyIk, WholeBodyOptions,
};

/// The hand's numbers, from their one home in `shm_layout`: arm joints
/// (`puma_j1`..`puma_j6`, the first entries of `q`), fingers (0 thumb,
/// 1 index, 2 middle, 3 ring) and joints per finger (0 abduction, 1 MCP,
/// 2 PIP, 3 DIP). The model's naming convention requires exactly these.
pub use shm_layout::{ARM_JOINTS, FINGERS, JOINTS_PER_FINGER};
/// Actuated joints the naming convention requires: arm + all fingers (22).
pub const CONVENTIONAL_DOF: usize = ARM_JOINTS + FINGERS * JOINTS_PER_FINGER;
