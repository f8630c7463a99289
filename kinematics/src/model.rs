//! The loaded robot: a kinematic tree in topological order, its actuated joints
//! in the project's fixed `q` ordering, joint limits and the named frames other
//! crates ask for. Loading and validation live in `load.rs`; this file owns the
//! data and the cheap accessors.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::error::ModelError;
use crate::hand::FingerChain;
use crate::shape::LinkShape;
use crate::{ARM_JOINTS, FINGERS, JOINTS_PER_FINGER};

/// Position, velocity and effort limits of one actuated joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimit {
    /// Lowest position (rad, or m for a prismatic joint); `-inf` for a
    /// continuous joint.
    pub lower: f64,
    /// Highest position (rad or m), `>= lower`; `+inf` for a continuous joint.
    pub upper: f64,
    /// Largest speed (rad/s or m/s); 0 when the URDF leaves it unspecified.
    pub velocity: f64,
    /// Largest torque (N·m) or force (N); 0 when unspecified.
    pub effort: f64,
}

impl JointLimit {
    /// `x` moved into `[lower, upper]`. A NaN becomes the joint's zero
    /// position moved into its range, so a clamped command is always a number
    /// within limits.
    pub fn clamp(&self, x: f64) -> f64 {
        let x = if x.is_nan() { 0.0 } else { x };
        x.clamp(self.lower, self.upper)
    }

    /// Whether `x` is within `[lower, upper]` (false for NaN).
    pub fn contains(&self, x: f64) -> bool {
        self.lower <= x && x <= self.upper
    }
}

/// How an actuated joint moves its child link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis, limited (rad).
    Revolute,
    /// Rotation about the axis, unlimited (rad).
    Continuous,
    /// Translation along the axis (m).
    Prismatic,
}

/// The motion a tree edge adds after its fixed origin. `q` is the index of the
/// joint variable that drives it (in `Robot` the index into the full `q`; in a
/// finger chain the finger-local joint 0..4).
#[derive(Debug, Clone, Copy)]
pub(crate) enum Motion {
    Fixed,
    Revolute { axis: Unit<Vector3<f64>>, q: usize },
    Prismatic { axis: Unit<Vector3<f64>>, q: usize },
}

impl Motion {
    /// The transform this motion adds at joint position `x` (rad or m).
    #[inline]
    pub(crate) fn transform(&self, x: f64) -> Isometry3<f64> {
        match *self {
            Motion::Fixed => Isometry3::identity(),
            Motion::Revolute { axis, .. } => Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&axis, x),
            ),
            Motion::Prismatic { axis, .. } => Isometry3::from_parts(
                Translation3::from(axis.into_inner() * x),
                UnitQuaternion::identity(),
            ),
        }
    }
}

/// One link of the tree and the joint that attaches it to its parent.
#[derive(Debug, Clone)]
pub(crate) struct LinkNode {
    pub(crate) name: String,
    /// Parent link index (always smaller than this link's); `None` for the root.
    pub(crate) parent: Option<usize>,
    /// Pose of the joint frame in the parent link frame (URDF `<origin>`).
    pub(crate) origin: Isometry3<f64>,
    pub(crate) motion: Motion,
}

/// One actuated joint, at its place in `q`.
#[derive(Debug, Clone)]
pub(crate) struct ActuatedJoint {
    pub(crate) name: String,
    pub(crate) kind: JointKind,
    /// The link this joint moves.
    pub(crate) link: usize,
    pub(crate) limit: JointLimit,
}

/// A loaded robot model: immutable, cheap to share (clone it or put it in an
/// `Arc`). Link indices are topological (a parent's index is below its
/// children's; `base_link` is 0); joint indices follow the crate's `q` ordering.
#[derive(Debug, Clone)]
pub struct Robot {
    pub(crate) name: String,
    pub(crate) links: Vec<LinkNode>,
    pub(crate) joints: Vec<ActuatedJoint>,
    pub(crate) shapes: Vec<LinkShape>,
    pub(crate) flange: usize,
    pub(crate) palm: usize,
    pub(crate) tips: [usize; FINGERS],
    pub(crate) pads: [usize; FINGERS],
    pub(crate) tip_chains: [FingerChain; FINGERS],
    pub(crate) pad_chains: [FingerChain; FINGERS],
}

impl Robot {
    /// Loads and checks a URDF file.
    pub fn from_urdf_file(path: &Path) -> Result<Robot, ModelError> {
        let xml = std::fs::read_to_string(path).map_err(|source| ModelError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Robot::from_urdf_str(&xml).map_err(|error| ModelError::InFile {
            path: path.to_path_buf(),
            error: Box::new(error),
        })
    }

    /// Loads and checks a URDF document held in memory.
    pub fn from_urdf_str(xml: &str) -> Result<Robot, ModelError> {
        crate::load::build(xml)
    }

    /// The model this project ships: `models/dexhand_puma560.urdf` under the
    /// project's root ([`crate::project_root`], which honours `DEX_HOME`).
    pub fn default_model_path() -> PathBuf {
        crate::project_path("models/dexhand_puma560.urdf")
    }

    /// The `<robot name=…>` of the model.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Number of actuated joints, the length of every `q` (22 for the shipped
    /// model).
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// Index in `q` of arm joint `i` (0..6 for `puma_j1`..`puma_j6`).
    ///
    /// # Panics
    /// If `i >= 6`.
    pub const fn arm_joint(i: usize) -> usize {
        assert!(i < ARM_JOINTS, "arm joints are 0..6");
        i
    }

    /// Index in `q` of finger `f` joint `j`: `6 + 4 f + j` (f 0 thumb .. 3 ring;
    /// j 0 abduction, 1 MCP, 2 PIP, 3 DIP).
    ///
    /// # Panics
    /// If `f >= 4` or `j >= 4`.
    pub const fn finger_joint(f: usize, j: usize) -> usize {
        assert!(
            f < FINGERS && j < JOINTS_PER_FINGER,
            "fingers are 0..4, finger joints 0..4"
        );
        ARM_JOINTS + JOINTS_PER_FINGER * f + j
    }

    /// The four joint values of finger `f`, copied out of a full `q`.
    ///
    /// # Panics
    /// If `f >= 4` or `q` is shorter than the conventional 22 joints.
    pub fn finger_q(q: &[f64], f: usize) -> [f64; JOINTS_PER_FINGER] {
        let s = Robot::finger_joint(f, 0);
        [q[s], q[s + 1], q[s + 2], q[s + 3]]
    }

    /// Index in `q` of the joint called `name`, if it is actuated.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Name of actuated joint `idx`.
    ///
    /// # Panics
    /// If `idx >= dof()`.
    pub fn joint_name(&self, idx: usize) -> &str {
        &self.joints[idx].name
    }

    /// How actuated joint `idx` moves.
    ///
    /// # Panics
    /// If `idx >= dof()`.
    pub fn joint_kind(&self, idx: usize) -> JointKind {
        self.joints[idx].kind
    }

    /// The link actuated joint `idx` moves (its URDF child).
    ///
    /// # Panics
    /// If `idx >= dof()`.
    pub fn joint_link(&self, idx: usize) -> usize {
        self.joints[idx].link
    }

    /// Limits of actuated joint `idx`.
    ///
    /// # Panics
    /// If `idx >= dof()`.
    pub fn limits(&self, idx: usize) -> JointLimit {
        self.joints[idx].limit
    }

    /// Moves every entry of `q` into its joint's limits (NaN: see
    /// [`JointLimit::clamp`]).
    ///
    /// # Panics
    /// If `q.len() != dof()`.
    pub fn clamp(&self, q: &mut [f64]) {
        assert_eq!(
            q.len(),
            self.dof(),
            "q must have one entry per actuated joint"
        );
        for (x, j) in q.iter_mut().zip(&self.joints) {
            *x = j.limit.clamp(*x);
        }
    }

    /// Moves finger `f`'s four joint values into their limits.
    ///
    /// # Panics
    /// If `f >= 4`.
    pub fn clamp_finger(&self, f: usize, finger_q: &mut [f64; JOINTS_PER_FINGER]) {
        for (j, x) in finger_q.iter_mut().enumerate() {
            *x = self.joints[Robot::finger_joint(f, j)].limit.clamp(*x);
        }
    }

    /// Whether every entry of `q` is within its joint's limits (false for NaN
    /// or a `q` of the wrong length).
    pub fn within_limits(&self, q: &[f64]) -> bool {
        q.len() == self.dof()
            && q.iter()
                .zip(&self.joints)
                .all(|(x, j)| j.limit.contains(*x))
    }

    /// Number of links (the length of [`Frames`](crate::Frames)).
    pub fn link_count(&self) -> usize {
        self.links.len()
    }

    /// Index of the link called `name`.
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }

    /// Name of link `idx`.
    ///
    /// # Panics
    /// If `idx >= link_count()`.
    pub fn link_name(&self, idx: usize) -> &str {
        &self.links[idx].name
    }

    /// Parent of link `idx` (`None` for `base_link`).
    ///
    /// # Panics
    /// If `idx >= link_count()`.
    pub fn parent_link(&self, idx: usize) -> Option<usize> {
        self.links[idx].parent
    }

    /// The root, `base_link` (always 0).
    pub fn base_link(&self) -> usize {
        0
    }

    /// The arm flange, `puma_flange` (DH frame 6).
    pub fn flange_link(&self) -> usize {
        self.flange
    }

    /// The `palm` link, the frame of the "in palm" functions.
    pub fn palm_link(&self) -> usize {
        self.palm
    }

    /// Fingertip contact frame `f{F}_tip` of finger `f` (the pad centre, on
    /// the pad surface, oriented like the pad frame).
    ///
    /// # Panics
    /// If `f >= 4`.
    pub fn tip_link(&self, f: usize) -> usize {
        self.tips[f]
    }

    /// Tactile pad frame `f{F}_pad` of finger `f`: origin at the pad corner, x
    /// along columns, y along rows, z the outward pad normal; taxel (r, c)
    /// centre at (c + 0.5, r + 0.5, 0) mm.
    ///
    /// # Panics
    /// If `f >= 4`.
    pub fn pad_link(&self, f: usize) -> usize {
        self.pads[f]
    }

    /// Collision shapes of all links, in link order.
    pub fn collision_shapes(&self) -> &[LinkShape] {
        &self.shapes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_limit_clamps_and_contains() {
        let l = JointLimit {
            lower: -0.5,
            upper: 1.0,
            velocity: 1.0,
            effort: 1.0,
        };
        assert_eq!(l.clamp(2.0), 1.0);
        assert_eq!(l.clamp(-2.0), -0.5);
        assert_eq!(l.clamp(0.25), 0.25);
        assert_eq!(l.clamp(f64::NAN), 0.0);
        let positive = JointLimit { lower: 0.2, ..l };
        assert_eq!(
            positive.clamp(f64::NAN),
            0.2,
            "NaN goes to zero moved into range"
        );
        assert!(l.contains(1.0) && l.contains(-0.5) && !l.contains(1.0 + 1e-12));
        assert!(!l.contains(f64::NAN));
    }

    #[test]
    fn motion_transforms_rotate_and_translate_along_the_axis() {
        let axis = Vector3::y_axis();
        let r = Motion::Revolute { axis, q: 0 }.transform(std::f64::consts::FRAC_PI_2);
        assert!(
            (r * nalgebra::Point3::new(0.0, 0.0, 1.0) - nalgebra::Point3::new(1.0, 0.0, 0.0))
                .norm()
                < 1e-15
        );
        let p = Motion::Prismatic { axis, q: 0 }.transform(0.3);
        assert_eq!(p.translation.vector, Vector3::new(0.0, 0.3, 0.0));
        assert_eq!(Motion::Fixed.transform(5.0), Isometry3::identity());
    }

    #[test]
    fn index_helpers_follow_the_documented_layout() {
        assert_eq!(Robot::arm_joint(5), 5);
        assert_eq!(Robot::finger_joint(0, 0), 6);
        assert_eq!(Robot::finger_joint(3, 3), 21);
        let q: Vec<f64> = (0..22).map(f64::from).collect();
        assert_eq!(Robot::finger_q(&q, 2), [14.0, 15.0, 16.0, 17.0]);
    }
}
