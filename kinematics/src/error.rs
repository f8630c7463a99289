//! Errors of this crate: what went wrong loading a robot model (each naming the
//! file, joint or link at fault and what to change) and why a fingertip IK
//! request failed.

use std::path::PathBuf;

/// A robot model that cannot be used. Every variant names the element at fault.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The model file could not be read.
    #[error("cannot read robot model `{}`: {source}", path.display())]
    Io {
        /// The file that was asked for.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },
    /// A problem found in a model file; `error` says what and where inside it.
    #[error("robot model `{}`: {error}", path.display())]
    InFile {
        /// The model file.
        path: PathBuf,
        /// The problem inside it (never another `InFile`).
        error: Box<ModelError>,
    },
    /// urdf-rs rejected the XML (malformed XML, a missing required element or
    /// attribute, a value that is not a number).
    #[error("not a valid URDF document: {message}")]
    Parse {
        /// urdf-rs' description of the problem.
        message: String,
    },
    /// Two `<link>` elements share a name.
    #[error("link `{link}` is defined twice; link names must be unique")]
    DuplicateLink {
        /// The repeated name.
        link: String,
    },
    /// Two `<joint>` elements share a name.
    #[error("joint `{joint}` is defined twice; joint names must be unique")]
    DuplicateJoint {
        /// The repeated name.
        joint: String,
    },
    /// A joint's `<parent link=…>` names no `<link>` of the model.
    #[error(
        "joint `{joint}` has parent link `{link}`, which is not defined; add the link or fix the name"
    )]
    UnknownParentLink {
        /// The joint.
        joint: String,
        /// The link it names.
        link: String,
    },
    /// A joint's `<child link=…>` names no `<link>` of the model.
    #[error(
        "joint `{joint}` has child link `{link}`, which is not defined; add the link or fix the name"
    )]
    UnknownChildLink {
        /// The joint.
        joint: String,
        /// The link it names.
        link: String,
    },
    /// A link is the child of two joints (the model must be a tree).
    #[error(
        "link `{link}` is the child of both joint `{first}` and joint `{second}`; a link has one parent"
    )]
    MultipleParents {
        /// The link.
        link: String,
        /// The first joint naming it as child.
        first: String,
        /// The second joint naming it as child.
        second: String,
    },
    /// A link the naming convention requires is absent.
    #[error(
        "the model has no link `{link}`, which this project's convention requires (see models/README.md)"
    )]
    MissingLink {
        /// The required link.
        link: String,
    },
    /// An actuated joint the naming convention requires is absent.
    #[error(
        "the model has no joint `{joint}`, which this project's convention requires (puma_j1..puma_j6, f0_j0..f3_j3)"
    )]
    MissingJoint {
        /// The required joint.
        joint: String,
    },
    /// A joint the convention requires to move is declared `fixed`.
    #[error("joint `{joint}` must be revolute, continuous or prismatic, but is fixed")]
    JointNotActuated {
        /// The joint.
        joint: String,
    },
    /// A link is not connected to `base_link` (it is a second root).
    #[error("link `{link}` is not connected to `base_link`; attach it with a joint")]
    Disconnected {
        /// The unconnected link.
        link: String,
    },
    /// The joints form a loop through this link.
    #[error("link `{link}` lies on a loop of joints; URDF models must be trees")]
    Cycle {
        /// A link on the loop.
        link: String,
    },
    /// `base_link` is the child of a joint; it must be the root.
    #[error("`base_link` is the child of joint `{joint}`; it must be the root of the tree")]
    BaseNotRoot {
        /// The joint whose child is `base_link`.
        joint: String,
    },
    /// A joint type this crate does not model (floating, planar, spherical).
    #[error(
        "joint `{joint}` is of type {kind}, which is not supported; use revolute, continuous, prismatic or fixed"
    )]
    UnsupportedJointType {
        /// The joint.
        joint: String,
        /// The URDF type.
        kind: String,
    },
    /// A `<mimic>` joint (coupled joints are not modelled).
    #[error(
        "joint `{joint}` mimics joint `{mimicked}`; mimic joints are not supported, make it independent"
    )]
    UnsupportedMimic {
        /// The joint carrying `<mimic>`.
        joint: String,
        /// The joint it refers to.
        mimicked: String,
    },
    /// A revolute or prismatic joint without a usable `<limit>`.
    #[error(
        "joint `{joint}` has no <limit> (or an all-zero one); give lower, upper, effort and velocity"
    )]
    MissingLimit {
        /// The joint.
        joint: String,
    },
    /// `lower > upper` in a joint's `<limit>`.
    #[error("joint `{joint}` has lower limit {lower} above upper limit {upper}")]
    InvertedLimit {
        /// The joint.
        joint: String,
        /// The lower limit as written (rad or m).
        lower: f64,
        /// The upper limit as written (rad or m).
        upper: f64,
    },
    /// A limit attribute that is not a finite, allowed number.
    #[error(
        "joint `{joint}` has {field} = {value} in its <limit>; position limits must be finite, velocity and effort finite and not negative"
    )]
    BadLimitValue {
        /// The joint.
        joint: String,
        /// The attribute (`lower`, `upper`, `velocity`, `effort`).
        field: &'static str,
        /// The value found.
        value: f64,
    },
    /// A zero or non-finite `<axis>`.
    #[error("joint `{joint}` has axis {axis:?}; it must be a finite, non-zero vector")]
    BadAxis {
        /// The joint.
        joint: String,
        /// The axis as written.
        axis: [f64; 3],
    },
    /// A joint `<origin>` with a non-finite value.
    #[error("joint `{joint}` has a non-finite <origin>")]
    BadJointOrigin {
        /// The joint.
        joint: String,
    },
    /// A collision geometry kind this crate does not model.
    #[error(
        "link `{link}` has a {kind} collision; use box, cylinder or sphere (a capsule is a cylinder plus two spheres)"
    )]
    UnsupportedGeometry {
        /// The link.
        link: String,
        /// The URDF geometry kind.
        kind: &'static str,
    },
    /// A collision with non-positive or non-finite dimensions or origin.
    #[error(
        "link `{link}` has a collision {kind} with a non-finite origin or a dimension that is not positive"
    )]
    BadGeometry {
        /// The link.
        link: String,
        /// The geometry kind.
        kind: &'static str,
    },
    /// A fingertip or pad frame that does not hang from `palm` through its
    /// finger's four joints.
    #[error(
        "link `{link}` must hang from `palm` through f{finger}_j0, f{finger}_j1, f{finger}_j2, f{finger}_j3 in that order (fixed joints between are fine); its path has the moving joints {found:?}"
    )]
    FingerChain {
        /// The finger (0 thumb .. 3 ring).
        finger: usize,
        /// The tip or pad link.
        link: String,
        /// The moving joints found on its path from `palm`, palm first.
        found: Vec<String>,
    },
}

impl ModelError {
    /// The problem itself, without the file wrapper ([`ModelError::InFile`]).
    pub fn root_cause(&self) -> &ModelError {
        match self {
            ModelError::InFile { error, .. } => error,
            other => other,
        }
    }
}

/// Why [`Robot::fingertip_ik`](crate::Robot::fingertip_ik) found no solution.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkError {
    /// The finger index is not 0..4.
    #[error("there is no finger {finger}; fingers are 0 (thumb) to 3 (ring)")]
    NoSuchFinger {
        /// The index asked for.
        finger: usize,
    },
    /// The target has a NaN or infinite coordinate.
    #[error("fingertip target for finger {finger} is not finite")]
    NonFiniteTarget {
        /// The finger.
        finger: usize,
    },
    /// No joint angles within limits put the fingertip within tolerance.
    #[error(
        "finger {finger} cannot reach the target: closest approach {residual_m} m (tolerance {tolerance_m} m)"
    )]
    Unreachable {
        /// The finger.
        finger: usize,
        /// Distance from the best fingertip position found to the target (m).
        residual_m: f64,
        /// The tolerance asked for (m).
        tolerance_m: f64,
        /// The joint angles of that best attempt (rad, within limits).
        best: [f64; 4],
    },
}

/// Why [`Robot::palm_ik`](crate::Robot::palm_ik) found no arm joints.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PalmIkError {
    /// The seed is not a full joint vector of this model.
    #[error("the seed has {got} joints; the model has {want}")]
    BadSeed {
        /// Its length.
        got: usize,
        /// The model's joints.
        want: usize,
    },
    /// The damped system could not be solved.
    #[error("the arm's palm Jacobian is singular")]
    Singular,
    /// The iterations ended short of the pose.
    #[error("the palm cannot reach the pose: {residual} left (m and rad, combined)")]
    Unreachable {
        /// The remaining error (norm of position m and rotation rad).
        residual: f64,
    },
}
