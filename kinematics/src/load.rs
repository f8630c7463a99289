//! URDF → [`Robot`]: parses with urdf-rs, then checks what urdf-rs does not
//! (links and joints that exist, one tree rooted at `base_link`, usable limits
//! and axes, the project's required joints and frames) and lays the tree out in
//! topological order with the actuated joints in the fixed `q` ordering.
//!
//! Every check reports the joint or link at fault, because the person reading
//! the error is editing a URDF file by hand.

use std::collections::{HashMap, HashSet};

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::error::ModelError;
use crate::hand::FingerChain;
use crate::model::{ActuatedJoint, JointKind, JointLimit, LinkNode, Motion, Robot};
use crate::{ARM_JOINTS, CONVENTIONAL_DOF, FINGERS, JOINTS_PER_FINGER};

/// The URDF `<origin>` as a rigid transform (rpy = fixed-axis roll, pitch,
/// yaw: R = Rz(yaw) Ry(pitch) Rx(roll)).
pub(crate) fn pose_to_isometry(pose: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = pose.xyz.0;
    let [roll, pitch, yaw] = pose.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    )
}

/// The name of the conventional joint at `q` index `idx` (< 22).
fn conventional_joint_name(idx: usize) -> String {
    if idx < ARM_JOINTS {
        format!("puma_j{}", idx + 1)
    } else {
        let k = idx - ARM_JOINTS;
        format!("f{}_j{}", k / JOINTS_PER_FINGER, k % JOINTS_PER_FINGER)
    }
}

/// A checked joint, before the tree is ordered.
struct Edge<'a> {
    joint: &'a urdf_rs::Joint,
    parent: usize,
    origin: Isometry3<f64>,
    kind: Option<JointKind>,
    axis: Unit<Vector3<f64>>,
    limit: JointLimit,
}

/// Parses and checks `xml`, then builds the model: links indexed, joints
/// checked, the tree ordered from `base_link`, the actuated joints put in
/// their `q` slots, then the links, shapes and named frames laid out.
pub(crate) fn build(xml: &str) -> Result<Robot, ModelError> {
    let urdf = urdf_rs::read_from_string(xml).map_err(|e| ModelError::Parse {
        message: e.to_string(),
    })?;
    let link_by_name = index_links(&urdf)?;
    let edge_of_child = index_joints(&urdf, &link_by_name)?;
    let order = tree_order(&urdf, &link_by_name, &edge_of_child)?;
    let mut new_index = vec![0usize; urdf.links.len()];
    for (new, &old) in order.iter().enumerate() {
        new_index[old] = new;
    }
    let (joints, q_of_link) = actuated_joints(&order, &edge_of_child, &new_index)?;
    let links = link_nodes(&urdf, &order, &edge_of_child, &new_index, &q_of_link);
    let mut shapes = Vec::new();
    for &old in &order {
        let link = &urdf.links[old];
        for c in &link.collision {
            shapes.push(crate::shape::from_urdf(new_index[old], &link.name, c)?);
        }
    }
    let frames = NamedFrames::find(&links, &joints)?;
    Ok(Robot {
        name: urdf.name.clone(),
        links,
        joints,
        shapes,
        flange: frames.flange,
        palm: frames.palm,
        tips: frames.tips,
        pads: frames.pads,
        tip_chains: frames.tip_chains,
        pad_chains: frames.pad_chains,
    })
}

/// Links by name (URDF index), refusing a name given twice.
fn index_links(urdf: &urdf_rs::Robot) -> Result<HashMap<&str, usize>, ModelError> {
    let mut link_by_name: HashMap<&str, usize> = HashMap::new();
    for (i, link) in urdf.links.iter().enumerate() {
        if link_by_name.insert(link.name.as_str(), i).is_some() {
            return Err(ModelError::DuplicateLink {
                link: link.name.clone(),
            });
        }
    }
    Ok(link_by_name)
}

/// Checks each joint and indexes it by its child link (URDF index): one
/// parent per link, no duplicate names, no mimic joints.
fn index_joints<'a>(
    urdf: &'a urdf_rs::Robot,
    link_by_name: &HashMap<&str, usize>,
) -> Result<Vec<Option<Edge<'a>>>, ModelError> {
    let mut joint_names: HashSet<&str> = HashSet::new();
    let mut edge_of_child: Vec<Option<Edge<'_>>> = (0..urdf.links.len()).map(|_| None).collect();
    for joint in &urdf.joints {
        if !joint_names.insert(joint.name.as_str()) {
            return Err(ModelError::DuplicateJoint {
                joint: joint.name.clone(),
            });
        }
        let edge = check_joint(joint, link_by_name)?;
        let child = *link_by_name.get(joint.child.link.as_str()).ok_or_else(|| {
            ModelError::UnknownChildLink {
                joint: joint.name.clone(),
                link: joint.child.link.clone(),
            }
        })?;
        if let Some(first) = &edge_of_child[child] {
            return Err(ModelError::MultipleParents {
                link: joint.child.link.clone(),
                first: first.joint.name.clone(),
                second: joint.name.clone(),
            });
        }
        edge_of_child[child] = Some(edge);
    }
    if let Some((joint, mimic)) = urdf
        .joints
        .iter()
        .find_map(|j| j.mimic.as_ref().map(|m| (j, m)))
    {
        return Err(ModelError::UnsupportedMimic {
            joint: joint.name.clone(),
            mimicked: mimic.joint.clone(),
        });
    }
    Ok(edge_of_child)
}

/// The links (URDF indices) breadth-first from `base_link`, children in
/// document order of their joints; refuses a second root, a link off the
/// tree and a cycle.
fn tree_order(
    urdf: &urdf_rs::Robot,
    link_by_name: &HashMap<&str, usize>,
    edge_of_child: &[Option<Edge<'_>>],
) -> Result<Vec<usize>, ModelError> {
    let root = *link_by_name
        .get("base_link")
        .ok_or_else(|| missing_link("base_link"))?;
    if let Some(edge) = &edge_of_child[root] {
        return Err(ModelError::BaseNotRoot {
            joint: edge.joint.name.clone(),
        });
    }
    if let Some(other) = (0..urdf.links.len()).find(|&i| i != root && edge_of_child[i].is_none()) {
        return Err(ModelError::Disconnected {
            link: urdf.links[other].name.clone(),
        });
    }
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); urdf.links.len()];
    for joint in &urdf.joints {
        let (Some(&p), Some(&c)) = (
            link_by_name.get(joint.parent.link.as_str()),
            link_by_name.get(joint.child.link.as_str()),
        ) else {
            continue; // unreachable: both were checked above
        };
        children[p].push(c);
    }
    let mut order = vec![root];
    let mut head = 0;
    while head < order.len() {
        let l = order[head];
        head += 1;
        order.extend(children[l].iter().copied());
    }
    if order.len() < urdf.links.len() {
        let mut reached = vec![false; urdf.links.len()];
        order.iter().for_each(|&l| reached[l] = true);
        let on_loop = (0..urdf.links.len()).find(|&l| !reached[l]).unwrap_or(root);
        return Err(ModelError::Cycle {
            link: urdf.links[on_loop].name.clone(),
        });
    }
    Ok(order)
}

/// The actuated joints: the conventional 22 in their slots, then the rest
/// in tree order; and the `q` index of each link's joint (URDF index,
/// `usize::MAX` for a fixed one).
fn actuated_joints(
    order: &[usize],
    edge_of_child: &[Option<Edge<'_>>],
    new_index: &[usize],
) -> Result<(Vec<ActuatedJoint>, Vec<usize>), ModelError> {
    let mut slots: Vec<Option<ActuatedJoint>> = (0..CONVENTIONAL_DOF).map(|_| None).collect();
    let mut extra = Vec::new();
    let mut q_of_link = vec![usize::MAX; edge_of_child.len()];
    for &old in order {
        let Some(edge) = &edge_of_child[old] else {
            continue;
        };
        let slot = (0..CONVENTIONAL_DOF).find(|&i| conventional_joint_name(i) == edge.joint.name);
        let Some(kind) = edge.kind else {
            if slot.is_some() {
                return Err(ModelError::JointNotActuated {
                    joint: edge.joint.name.clone(),
                });
            }
            continue;
        };
        let aj = ActuatedJoint {
            name: edge.joint.name.clone(),
            kind,
            link: new_index[old],
            limit: edge.limit,
        };
        match slot {
            Some(s) => {
                q_of_link[old] = s;
                slots[s] = Some(aj);
            }
            None => {
                q_of_link[old] = CONVENTIONAL_DOF + extra.len();
                extra.push(aj);
            }
        }
    }
    let mut joints = Vec::with_capacity(CONVENTIONAL_DOF + extra.len());
    for (i, slot) in slots.into_iter().enumerate() {
        joints.push(slot.ok_or_else(|| ModelError::MissingJoint {
            joint: conventional_joint_name(i),
        })?);
    }
    joints.extend(extra);
    Ok((joints, q_of_link))
}

/// The links in tree order, each with its parent, origin and motion.
fn link_nodes(
    urdf: &urdf_rs::Robot,
    order: &[usize],
    edge_of_child: &[Option<Edge<'_>>],
    new_index: &[usize],
    q_of_link: &[usize],
) -> Vec<LinkNode> {
    order
        .iter()
        .map(|&old| {
            let name = urdf.links[old].name.clone();
            match &edge_of_child[old] {
                None => LinkNode {
                    name,
                    parent: None,
                    origin: Isometry3::identity(),
                    motion: Motion::Fixed,
                },
                Some(edge) => LinkNode {
                    name,
                    parent: Some(new_index[edge.parent]),
                    origin: edge.origin,
                    motion: match edge.kind {
                        None => Motion::Fixed,
                        Some(JointKind::Prismatic) => Motion::Prismatic {
                            axis: edge.axis,
                            q: q_of_link[old],
                        },
                        Some(_) => Motion::Revolute {
                            axis: edge.axis,
                            q: q_of_link[old],
                        },
                    },
                },
            }
        })
        .collect()
}

/// The frames the convention requires (flange, palm, each finger's tip and
/// pad) and the fingers' chains to them.
struct NamedFrames {
    flange: usize,
    palm: usize,
    tips: [usize; FINGERS],
    pads: [usize; FINGERS],
    tip_chains: [FingerChain; FINGERS],
    pad_chains: [FingerChain; FINGERS],
}

impl NamedFrames {
    fn find(links: &[LinkNode], joints: &[ActuatedJoint]) -> Result<Self, ModelError> {
        let find = |name: &str| -> Result<usize, ModelError> {
            links
                .iter()
                .position(|l| l.name == name)
                .ok_or_else(|| missing_link(name))
        };
        let flange = find("puma_flange")?;
        let palm = find("palm")?;
        let mut tips = [0; FINGERS];
        let mut pads = [0; FINGERS];
        for f in 0..FINGERS {
            tips[f] = find(&format!("f{f}_tip"))?;
            pads[f] = find(&format!("f{f}_pad"))?;
        }
        let chain = |f: usize, link: usize| FingerChain::build(links, joints, palm, f, link);
        let tip_chains = [
            chain(0, tips[0])?,
            chain(1, tips[1])?,
            chain(2, tips[2])?,
            chain(3, tips[3])?,
        ];
        let pad_chains = [
            chain(0, pads[0])?,
            chain(1, pads[1])?,
            chain(2, pads[2])?,
            chain(3, pads[3])?,
        ];
        Ok(Self {
            flange,
            palm,
            tips,
            pads,
            tip_chains,
            pad_chains,
        })
    }
}

fn missing_link(name: &str) -> ModelError {
    ModelError::MissingLink {
        link: name.to_owned(),
    }
}

/// Checks one joint on its own: parent exists, type, origin, axis, limits.
fn check_joint<'a>(
    joint: &'a urdf_rs::Joint,
    link_by_name: &HashMap<&str, usize>,
) -> Result<Edge<'a>, ModelError> {
    let name = || joint.name.clone();
    let parent = *link_by_name
        .get(joint.parent.link.as_str())
        .ok_or_else(|| ModelError::UnknownParentLink {
            joint: name(),
            link: joint.parent.link.clone(),
        })?;
    let kind = match joint.joint_type {
        urdf_rs::JointType::Fixed => None,
        urdf_rs::JointType::Revolute => Some(JointKind::Revolute),
        urdf_rs::JointType::Continuous => Some(JointKind::Continuous),
        urdf_rs::JointType::Prismatic => Some(JointKind::Prismatic),
        ref other => {
            return Err(ModelError::UnsupportedJointType {
                joint: name(),
                kind: format!("{other:?}").to_lowercase(),
            });
        }
    };
    let origin = pose_to_isometry(&joint.origin);
    let finite = |v: &[f64; 3]| v.iter().all(|x| x.is_finite());
    if !finite(&joint.origin.xyz.0) || !finite(&joint.origin.rpy.0) {
        return Err(ModelError::BadJointOrigin { joint: name() });
    }
    let a = joint.axis.xyz.0;
    let axis_vec = Vector3::new(a[0], a[1], a[2]);
    let axis = match kind {
        None => Vector3::z_axis(),
        Some(_) => {
            let norm = axis_vec.norm();
            if !norm.is_finite() || norm < 1e-9 {
                return Err(ModelError::BadAxis {
                    joint: name(),
                    axis: a,
                });
            }
            Unit::new_normalize(axis_vec)
        }
    };
    let limit = match kind {
        None => JointLimit {
            lower: 0.0,
            upper: 0.0,
            velocity: 0.0,
            effort: 0.0,
        },
        Some(kind) => check_limit(&joint.name, kind, &joint.limit)?,
    };
    Ok(Edge {
        joint,
        parent,
        origin,
        kind,
        axis,
        limit,
    })
}

/// Checks the `<limit>` of an actuated joint.
fn check_limit(
    joint: &str,
    kind: JointKind,
    l: &urdf_rs::JointLimit,
) -> Result<JointLimit, ModelError> {
    let bad = |field: &'static str, value: f64| ModelError::BadLimitValue {
        joint: joint.to_owned(),
        field,
        value,
    };
    for (field, value) in [("velocity", l.velocity), ("effort", l.effort)] {
        // +inf is what urdf-rs reports for an omitted value in URDF 1.2.
        if value.is_nan() || value < 0.0 {
            return Err(bad(field, value));
        }
    }
    let velocity = if l.velocity.is_finite() {
        l.velocity
    } else {
        0.0
    };
    let effort = if l.effort.is_finite() { l.effort } else { 0.0 };
    if kind == JointKind::Continuous {
        return Ok(JointLimit {
            lower: f64::NEG_INFINITY,
            upper: f64::INFINITY,
            velocity,
            effort,
        });
    }
    // urdf-rs fills a missing <limit> with zeros (URDF < 1.2) and missing
    // bounds with infinities (URDF 1.2); neither is a usable range.
    let all_zero = l.lower == 0.0 && l.upper == 0.0 && l.velocity == 0.0 && l.effort == 0.0;
    if all_zero || (l.lower.is_infinite() && l.upper.is_infinite()) {
        return Err(ModelError::MissingLimit {
            joint: joint.to_owned(),
        });
    }
    for (field, value) in [("lower", l.lower), ("upper", l.upper)] {
        if !value.is_finite() {
            return Err(bad(field, value));
        }
    }
    if l.lower > l.upper {
        return Err(ModelError::InvertedLimit {
            joint: joint.to_owned(),
            lower: l.lower,
            upper: l.upper,
        });
    }
    Ok(JointLimit {
        lower: l.lower,
        upper: l.upper,
        velocity,
        effort,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn rpy_is_fixed_axis_roll_then_pitch_then_yaw() {
        let (r, p, y) = (0.3, -0.7, 1.9);
        let pose = urdf_rs::Pose {
            xyz: urdf_rs::Vec3([0.1, 0.2, 0.3]),
            rpy: urdf_rs::Vec3([r, p, y]),
        };
        let iso = pose_to_isometry(&pose);
        let expected = Rotation3::from_axis_angle(&Vector3::z_axis(), y)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), p)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), r);
        assert!((iso.rotation.to_rotation_matrix().matrix() - expected.matrix()).amax() < 1e-15);
        assert_eq!(iso.translation.vector, Vector3::new(0.1, 0.2, 0.3));
    }

    #[test]
    fn conventional_names_follow_the_q_layout() {
        assert_eq!(conventional_joint_name(0), "puma_j1");
        assert_eq!(conventional_joint_name(5), "puma_j6");
        assert_eq!(conventional_joint_name(6), "f0_j0");
        assert_eq!(conventional_joint_name(Robot::finger_joint(2, 1)), "f2_j1");
        assert_eq!(conventional_joint_name(21), "f3_j3");
    }

    #[test]
    fn limits_of_continuous_joints_are_unbounded_and_zero_limits_are_missing() {
        let zero = urdf_rs::JointLimit::default();
        assert!(
            check_limit("c", JointKind::Continuous, &zero)
                .unwrap()
                .upper
                .is_infinite()
        );
        assert!(matches!(
            check_limit("r", JointKind::Revolute, &zero),
            Err(ModelError::MissingLimit { joint }) if joint == "r"
        ));
        let inverted = urdf_rs::JointLimit {
            lower: 1.0,
            upper: -1.0,
            velocity: 1.0,
            ..zero
        };
        assert!(matches!(
            check_limit("p", JointKind::Prismatic, &inverted),
            Err(ModelError::InvertedLimit { .. })
        ));
    }
}
