//! A small two-link-per-finger gripper with the hand's joint numbering, so
//! the world's behaviour (contacts, grasping, pads) can be tested without the
//! URDF robot model.
//!
//! The arm joints place the palm directly: `q[0..3]` its position (m),
//! `q[3]` a twist about the world z axis, `q[4]` a tilt about the palm's y
//! axis (rad). Each finger hangs from the palm along −z: the thumb on the +x
//! side, the index opposite it on −x, the middle and ring fingers beside the
//! index at y = ±45 mm. Joint 1 (MCP) and joint 2 (PIP) of every finger
//! flex the finger towards the palm's centre line (x = 0); joints 0 and 3 do
//! nothing. Each distal link carries its pad on the inner face.

use super::geometry::Solid;
use super::hand::{FINGERS, HandLink, HandModel, JointVector, Kinematics, PadMount, finger_joint};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Distance of a finger's MCP pivot from the palm centre line (m).
pub const PIVOT_X: f64 = 0.03;
/// Length of the proximal link (m).
pub const PROXIMAL_LENGTH: f64 = 0.05;
/// Length of the distal link (m).
pub const DISTAL_LENGTH: f64 = 0.03;
/// Half thickness of a link along the closing direction (m).
pub const LINK_HALF_THICKNESS: f64 = 0.006;
/// Half width of a link (m), so a pad just fits on the distal link.
pub const LINK_HALF_WIDTH: f64 = 0.008;

/// Side (+1: +x, −1: −x) and y offset (m) of each finger's pivot.
const FINGER_PLACE: [(f64, f64); FINGERS] =
    [(1.0, 0.0), (-1.0, 0.0), (-1.0, 0.045), (-1.0, -0.045)];

/// The rig's kinematics: link 0 palm, then (proximal, distal) per finger.
#[derive(Debug, Clone, Copy, Default)]
pub struct RigKinematics;

/// Index of finger `f`'s proximal link; the distal link is the next one.
pub const fn proximal_link(f: usize) -> usize {
    1 + 2 * f
}

impl Kinematics for RigKinematics {
    fn link_count(&self) -> usize {
        1 + 2 * FINGERS
    }

    fn forward(&self, q: &JointVector, poses: &mut [Isometry3<f64>]) {
        let palm = Isometry3::from_parts(
            Translation3::new(q[0], q[1], q[2]),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q[3])
                * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), q[4]),
        );
        poses[0] = palm;
        for (f, &(side, y)) in FINGER_PLACE.iter().enumerate() {
            let flex = |j: usize| {
                UnitQuaternion::from_axis_angle(&Vector3::y_axis(), side * q[finger_joint(f, j)])
            };
            let proximal =
                palm * Isometry3::from_parts(Translation3::new(side * PIVOT_X, y, 0.0), flex(1));
            let distal = proximal
                * Isometry3::from_parts(Translation3::new(0.0, 0.0, -PROXIMAL_LENGTH), flex(2));
            poses[proximal_link(f)] = proximal;
            poses[proximal_link(f) + 1] = distal;
        }
    }
}

/// The rig as a [`HandModel`].
pub fn rig_model() -> HandModel {
    let mut links = Vec::new();
    let mut pads = [PadMount {
        link: 0,
        origin: Isometry3::identity(),
    }; FINGERS];
    for (f, &(side, _)) in FINGER_PLACE.iter().enumerate() {
        for (k, (name, len)) in [("proximal", PROXIMAL_LENGTH), ("distal", DISTAL_LENGTH)]
            .into_iter()
            .enumerate()
        {
            links.push(HandLink {
                finger: f,
                name: format!("f{f}_{name}"),
                link: proximal_link(f) + k,
                solid: Solid::cuboid(
                    Vector3::new(LINK_HALF_THICKNESS, LINK_HALF_WIDTH, 0.5 * len),
                    Vector3::new(0.0, 0.0, -0.5 * len),
                ),
            });
        }
        // Pad on the inner face (towards x = 0), rows running down the link.
        let normal = Vector3::new(-side, 0.0, 0.0);
        let cols = Vector3::new(0.0, side, 0.0);
        let rows = normal.cross(&cols);
        let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[cols, rows, normal]));
        let corner = Vector3::new(-side * LINK_HALF_THICKNESS, -side * LINK_HALF_WIDTH, -0.008);
        pads[f] = PadMount {
            link: proximal_link(f) + 1,
            origin: Isometry3::from_parts(
                Translation3::from(corner),
                UnitQuaternion::from_rotation_matrix(&rot),
            ),
        };
    }
    HandModel {
        kinematics: Box::new(RigKinematics),
        palm_link: 0,
        links,
        body_links: Vec::new(),
        pads,
    }
}

/// Half extents of the palm block of [`rig_model_with_palm`] (m).
pub const PALM_HALF: [f64; 3] = [0.04, 0.06, 0.01];

/// The rig with a palm block centred on the palm frame (the finger pivots
/// inside it, so its underside is below fingers curled level): for tests
/// of palm pushes and collisions. The plain rig has no palm solid, so the grasp tests never
/// meet one.
pub fn rig_model_with_palm() -> HandModel {
    let mut m = rig_model();
    m.body_links.push(super::hand::BodyLink {
        name: "palm".into(),
        link: 0,
        solid: Solid::cuboid(
            Vector3::new(PALM_HALF[0], PALM_HALF[1], PALM_HALF[2]),
            Vector3::zeros(),
        ),
    });
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn flexing_moves_the_tips_towards_the_centre_line() {
        let k = RigKinematics;
        let mut poses = vec![Isometry3::identity(); k.link_count()];
        let mut q = [0.0; 22];
        k.forward(&q, &mut poses);
        let tip = Point3::new(0.0, 0.0, -DISTAL_LENGTH);
        let open: Vec<f64> = (0..4)
            .map(|f| (poses[proximal_link(f) + 1] * tip).x.abs())
            .collect();
        for f in 0..4 {
            q[finger_joint(f, 1)] = 0.2;
        }
        k.forward(&q, &mut poses);
        for (f, open_x) in open.iter().enumerate() {
            let closed = (poses[proximal_link(f) + 1] * tip).x.abs();
            assert!(closed < open_x - 0.01, "finger {f}: {open_x} -> {closed}");
        }
    }

    #[test]
    fn pads_face_each_other_and_sit_on_the_distal_face() {
        let m = rig_model();
        let mut poses = vec![Isometry3::identity(); m.kinematics.link_count()];
        m.kinematics.forward(&[0.0; 22], &mut poses);
        let n = |f: usize| (poses[m.pads[f].link] * m.pads[f].origin).rotation * Vector3::z();
        assert!((n(0) - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
        assert!((n(1) - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
        // The last taxel's far corner stays on the link face.
        for f in 0..4 {
            let pad = poses[m.pads[f].link] * m.pads[f].origin;
            let corner = pad * Point3::new(0.016, 0.016, 0.0);
            let local = poses[m.pads[f].link].inverse() * corner;
            assert!(local.y.abs() <= LINK_HALF_WIDTH + 1e-12, "{local}");
            assert!(local.z < 0.0 && local.z > -DISTAL_LENGTH, "{local}");
        }
    }

    #[test]
    fn numeric_jacobian_matches_the_lever_arm() {
        let k = RigKinematics;
        let mut scratch = Vec::new();
        let tip = Point3::new(0.0, 0.0, -DISTAL_LENGTH);
        let jac = k.finger_point_jacobian(&[0.0; 22], proximal_link(0) + 1, &tip, 0, &mut scratch);
        // The thumb's MCP flexes the tip towards −x at the full finger length.
        let lever = PROXIMAL_LENGTH + DISTAL_LENGTH;
        assert!((jac[(0, 1)] + lever).abs() < 1e-6, "{jac}");
        assert!((jac[(0, 2)] + DISTAL_LENGTH).abs() < 1e-6, "{jac}");
        assert!(jac.column(0).norm() < 1e-9 && jac.column(3).norm() < 1e-9);
    }
}
