//! What the world needs to know about the arm and hand: link poses from the
//! 22 joint angles, a Jacobian for turning contact forces into joint
//! torques, the collision solids of the finger links (and of the palm and
//! arm links, which push and collide but load no finger), the palm link
//! (whose orientation held objects take), and where the four tactile pads
//! sit (held objects ride at the holding fingers' pads).
//!
//! The world never walks a kinematic tree itself; it asks a [`Kinematics`]
//! backend (the project's URDF robot model, or the small [`rig`] used by the
//! world's own tests) and keeps only the geometry.
//!
//! [`rig`]: super::rig

use super::geometry::Solid;
use nalgebra::{Isometry3, Matrix3x4, Point3};
use std::fmt;

/// Joints of arm + hand: 6 arm joints, then 4 per finger.
pub const DOF: usize = shm_layout::emu::ROBOT_JOINTS;
/// Number of fingers (0 thumb, 1 index, 2 middle, 3 ring).
pub const FINGERS: usize = shm_layout::FINGERS;
/// Joints per finger (0 abduction, 1 MCP, 2 PIP, 3 DIP).
pub const FINGER_JOINTS: usize = shm_layout::JOINTS_PER_FINGER;

/// All joint angles (rad): `q[0..6]` arm, `q[6 + 4f + j]` finger f joint j.
pub type JointVector = [f64; DOF];

/// Index into a [`JointVector`] of finger `f`'s joint `j`.
pub const fn finger_joint(f: usize, j: usize) -> usize {
    shm_layout::ARM_JOINTS + FINGER_JOINTS * f + j
}

/// Forward kinematics of arm and hand in the base frame (z up; the table
/// plane is horizontal in it).
pub trait Kinematics: fmt::Debug + Send + Sync {
    /// Number of link poses [`Kinematics::forward`] writes.
    fn link_count(&self) -> usize;

    /// Writes the pose of every link for joint angles `q` (rad) into
    /// `poses`, which has [`Kinematics::link_count`] entries.
    fn forward(&self, q: &JointVector, poses: &mut [Isometry3<f64>]);

    /// Linear velocity Jacobian (m/rad) of `point` (fixed in `link`, link
    /// frame, m) with respect to finger `finger`'s four joints. The default
    /// differentiates [`Kinematics::forward`] numerically; a model with an
    /// analytic Jacobian should override it. `scratch` is reused storage.
    fn finger_point_jacobian(
        &self,
        q: &JointVector,
        link: usize,
        point: &Point3<f64>,
        finger: usize,
        scratch: &mut Vec<Isometry3<f64>>,
    ) -> Matrix3x4<f64> {
        const H: f64 = 1e-6;
        scratch.resize(self.link_count(), Isometry3::identity());
        let mut jac = Matrix3x4::zeros();
        for j in 0..FINGER_JOINTS {
            let i = finger_joint(finger, j);
            let mut qp = *q;
            qp[i] += H;
            self.forward(&qp, scratch);
            let p_plus = scratch[link] * point;
            qp[i] = q[i] - H;
            self.forward(&qp, scratch);
            let p_minus = scratch[link] * point;
            jac.set_column(j, &((p_plus - p_minus) / (2.0 * H)));
        }
        jac
    }
}

/// One collision solid of a finger link.
#[derive(Debug, Clone)]
pub struct HandLink {
    /// The finger the link belongs to (0 thumb … 3 ring).
    pub finger: usize,
    /// The link's name in the robot model (`"f2_distal"`).
    pub name: String,
    /// Index of the link's pose in [`Kinematics::forward`]'s output.
    pub link: usize,
    /// The solid, in the link frame.
    pub solid: Solid,
}

/// One collision solid of a link that belongs to no finger: the palm and
/// the arm links that move (the fixed base is left out: it stands where the
/// table was set up around it). These push objects and report collisions,
/// but load no finger joint.
#[derive(Debug, Clone)]
pub struct BodyLink {
    /// The link's name in the robot model (`"palm"`, `"puma_link3"`).
    pub name: String,
    /// Index of the link's pose in [`Kinematics::forward`]'s output.
    pub link: usize,
    /// The solid, in the link frame.
    pub solid: Solid,
}

/// Where a 16×16 tactile pad sits: pad frame origin at the corner of taxel
/// (0, 0), x along the columns, y along the rows, z the outward normal;
/// taxel (r, c) is centred at (c + 0.5, r + 0.5, 0) mm.
#[derive(Debug, Clone, Copy)]
pub struct PadMount {
    /// Index of the link that carries the pad.
    pub link: usize,
    /// The pad frame in that link's frame.
    pub origin: Isometry3<f64>,
}

/// The arm and hand as the world sees them.
#[derive(Debug)]
pub struct HandModel {
    /// Forward kinematics.
    pub kinematics: Box<dyn Kinematics>,
    /// The palm link (held objects take its orientation, see
    /// [`super::World::grip_pose`]).
    pub palm_link: usize,
    /// Collision solids of the finger links.
    pub links: Vec<HandLink>,
    /// Collision solids of the palm and the moving arm links.
    pub body_links: Vec<BodyLink>,
    /// The tactile pad of each finger.
    pub pads: [PadMount; FINGERS],
}
