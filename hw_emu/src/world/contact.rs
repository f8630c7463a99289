//! Contacts between the finger links and the environment (objects, bulb
//! sockets, the table), and the loads they put on the fingers; contacts of
//! the palm and arm links (which load no finger joint); and the record of
//! every robot link that has touched something during the run (what a task
//! that must not collide is judged by).
//!
//! Contact geometry comes from parry3d's `contact` query between each
//! finger-link solid and each environment solid whose bounding boxes
//! overlap. The normal force is compliant: stiffness × penetration plus
//! damping × penetration rate, never pulling. Torques on the finger joints
//! are τ = −Jᵀ F with J the contact point's Jacobian, so a contact that
//! pushes a flexing finger back gives a positive torque: the load that the
//! flexor must carry over the extensor.

use super::World;
use super::geometry::contact;
use super::hand::{FINGER_JOINTS, FINGERS};
use super::objects::Motion;
use nalgebra::{Point3, Vector3};
use parry3d::bounding_volume::BoundingVolume;

/// What a finger link touches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Body {
    /// The table top.
    Table,
    /// The socket of object `i` (a light bulb).
    Socket(usize),
    /// Object `i`.
    Object(usize),
}

/// One contact between a finger link and the environment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Finger (0 thumb … 3 ring).
    pub finger: usize,
    /// Index of the link solid in [`super::HandModel::links`].
    pub link: usize,
    /// What it touches.
    pub body: Body,
    /// Index of the touched solid within its body.
    pub solid: usize,
    /// Contact point on the finger link's surface (m, base frame).
    pub point: Point3<f64>,
    /// Unit direction of the force on the finger (out of the touched body,
    /// into the finger; base frame).
    pub normal: Vector3<f64>,
    /// Penetration depth (m, > 0).
    pub depth_m: f64,
    /// Normal force magnitude (N, ≥ 0).
    pub force_n: f64,
}

impl Contact {
    /// The force on the finger (N, base frame).
    pub fn force(&self) -> Vector3<f64> {
        self.normal * self.force_n
    }
}

/// The summed contact load on one finger link.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkForce {
    /// Index of the link solid in [`super::HandModel::links`].
    pub link: usize,
    /// The link's name in the model.
    pub name: String,
    /// Total force on the link (N, base frame).
    pub force: Vector3<f64>,
    /// Force-weighted mean contact point (m, base frame).
    pub point: Point3<f64>,
}

/// One contact between a palm or arm link and the environment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyContact {
    /// Index of the link solid in [`super::HandModel::body_links`].
    pub link: usize,
    /// What it touches.
    pub body: Body,
    /// Contact point on the link's surface (m, base frame).
    pub point: Point3<f64>,
    /// Unit direction of the force on the link (base frame).
    pub normal: Vector3<f64>,
    /// Penetration depth (m, > 0).
    pub depth_m: f64,
    /// Normal force magnitude (N): stiffness × depth.
    pub force_n: f64,
}

/// Which robot link solid a [`Collision`] is of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobotSolid {
    /// Index into [`super::HandModel::links`].
    Finger(usize),
    /// Index into [`super::HandModel::body_links`].
    Body(usize),
}

/// A robot link that touched something during the run: one entry per (link
/// solid, body) pair, kept from its first contact on.
#[derive(Debug, Clone, PartialEq)]
pub struct Collision {
    /// The link solid.
    pub solid: RobotSolid,
    /// The link's name in the model.
    pub link: String,
    /// What it touched.
    pub body: Body,
    /// World time at the start of the first step in contact (s).
    pub first_s: f64,
    /// World time at the start of the last step in contact (s).
    pub last_s: f64,
    /// Number of the last step in contact (the world's steps count from 1).
    pub last_step: u64,
    /// Steps in contact.
    pub steps: u64,
    /// Deepest penetration seen (m).
    pub max_depth_m: f64,
}

impl World {
    /// Recomputes the contact list from the current poses.
    pub(super) fn update_contacts(&mut self, dt: f64) {
        self.contacts.clear();
        let n_col = self.colliders.len();
        // Reused buffers: no allocation once the contact list has grown.
        let mut aabbs = std::mem::take(&mut self.aabb_buf);
        aabbs.clear();
        aabbs.extend(
            self.colliders
                .iter()
                .map(|c| self.collider_solid(c).aabb(&self.body_pose(c.body))),
        );
        let mut depths = std::mem::take(&mut self.depth_buf);
        depths.clear();
        depths.resize(self.last_depth.len(), 0.0);
        for (li, hl) in self.hand.links.iter().enumerate() {
            let link_pose = self.poses[hl.link];
            let link_aabb = hl.solid.aabb(&link_pose);
            for (ci, c) in self.colliders.iter().enumerate() {
                if !link_aabb.intersects(&aabbs[ci]) {
                    continue;
                }
                let solid = self.collider_solid(c);
                let Some(hit) = contact(&hl.solid, &link_pose, solid, &self.body_pose(c.body))
                else {
                    continue;
                };
                let depth = -hit.dist;
                if depth <= 0.0 || (c.body == Body::Table && !self.over_table(&hit.point1)) {
                    continue;
                }
                let k = li * n_col + ci;
                depths[k] = depth;
                let rate = if dt > 0.0 {
                    (depth - self.last_depth[k]) / dt
                } else {
                    0.0
                };
                let force = (self.params.stiffness * depth + self.params.damping * rate).max(0.0);
                self.contacts.push(Contact {
                    finger: hl.finger,
                    link: li,
                    body: c.body,
                    solid: c.solid,
                    point: hit.point1,
                    normal: -hit.normal1,
                    depth_m: depth,
                    force_n: force,
                });
            }
        }
        self.body_contacts.clear();
        for (bi, bl) in self.hand.body_links.iter().enumerate() {
            let link_pose = self.poses[bl.link];
            let link_aabb = bl.solid.aabb(&link_pose);
            for (ci, c) in self.colliders.iter().enumerate() {
                if !link_aabb.intersects(&aabbs[ci]) {
                    continue;
                }
                let solid = self.collider_solid(c);
                let Some(hit) = contact(&bl.solid, &link_pose, solid, &self.body_pose(c.body))
                else {
                    continue;
                };
                let depth = -hit.dist;
                if depth <= 0.0 || (c.body == Body::Table && !self.over_table(&hit.point1)) {
                    continue;
                }
                self.body_contacts.push(BodyContact {
                    link: bi,
                    body: c.body,
                    point: hit.point1,
                    normal: -hit.normal1,
                    depth_m: depth,
                    force_n: self.params.stiffness * depth,
                });
            }
        }
        self.depth_buf = std::mem::replace(&mut self.last_depth, depths);
        self.aabb_buf = aabbs;
        self.record_collisions();
    }

    /// Adds this step's contacts to the run's collision record.
    fn record_collisions(&mut self) {
        let (now, step) = (self.time_s, self.step_count);
        let found = self
            .contacts
            .iter()
            .map(|c| (RobotSolid::Finger(c.link), c.body, c.depth_m))
            .chain(
                self.body_contacts
                    .iter()
                    .map(|c| (RobotSolid::Body(c.link), c.body, c.depth_m)),
            );
        for (solid, body, depth) in found {
            match self
                .collisions
                .iter_mut()
                .find(|r| r.solid == solid && r.body == body)
            {
                Some(r) => {
                    if r.last_step != step {
                        r.steps += 1;
                    }
                    r.last_s = now;
                    r.last_step = step;
                    r.max_depth_m = r.max_depth_m.max(depth);
                }
                None => {
                    let link = match solid {
                        RobotSolid::Finger(i) => self.hand.links[i].name.clone(),
                        RobotSolid::Body(i) => self.hand.body_links[i].name.clone(),
                    };
                    self.collisions.push(Collision {
                        solid,
                        link,
                        body,
                        first_s: now,
                        last_s: now,
                        last_step: step,
                        steps: 1,
                        max_depth_m: depth,
                    });
                }
            }
        }
    }

    /// Contacts of the palm and arm links found at the last step.
    pub fn body_contacts(&self) -> &[BodyContact] {
        &self.body_contacts
    }

    /// Every robot link that has touched something since the world was
    /// made, in the order of first contact.
    pub fn collisions(&self) -> &[Collision] {
        &self.collisions
    }

    /// Every contact found at the last step.
    pub fn contacts(&self) -> &[Contact] {
        &self.contacts
    }

    /// The summed contact force on each link of finger `f` that touches
    /// something (links without contact are left out).
    pub fn finger_link_forces(&self, f: usize) -> Vec<LinkForce> {
        let mut out: Vec<LinkForce> = Vec::new();
        for c in self.contacts.iter().filter(|c| c.finger == f) {
            let i = match out.iter().position(|l| l.link == c.link) {
                Some(i) => i,
                None => {
                    out.push(LinkForce {
                        link: c.link,
                        name: self.hand.links[c.link].name.clone(),
                        force: Vector3::zeros(),
                        point: Point3::origin(),
                    });
                    out.len() - 1
                }
            };
            let l = &mut out[i];
            let before = l.force.norm();
            let total = before + c.force_n;
            if total > 0.0 {
                l.point =
                    Point3::from((l.point.coords * before + c.point.coords * c.force_n) / total);
            }
            l.force += c.force();
        }
        out
    }

    /// Joint torques from the contacts (N·m), `[finger][joint]`; positive
    /// resists flexion (the joint's positive direction). A held object
    /// pressed onto a support passes the support's push on to the fingers
    /// holding it, shared equally between their contacts.
    pub fn joint_contact_torques(&self) -> [[f64; FINGER_JOINTS]; FINGERS] {
        let mut tau = [[0.0; FINGER_JOINTS]; FINGERS];
        let mut scratch = Vec::new();
        for c in &self.contacts {
            let mut force = c.force();
            if let Body::Object(i) = c.body
                && let Motion::Held(hold) = self.objects[i].motion
                && hold.fingers & (1 << c.finger) != 0
            {
                let sharing = self
                    .contacts
                    .iter()
                    .filter(|d| d.body == c.body && hold.fingers & (1 << d.finger) != 0)
                    .count();
                force += hold.reaction / sharing.max(1) as f64;
                // The thread's torque reaches the fingers as tangential
                // forces about the bulb's axis, shared by the holding contacts.
                let obj = &self.objects[i].pose;
                let axis = obj.rotation * Vector3::z();
                let arm = c.point.coords - obj.translation.vector;
                let radial = arm - axis * axis.dot(&arm);
                let r = radial.norm();
                if hold.thread_torque_nm != 0.0 && r > 1e-4 {
                    let tangent = axis.cross(&radial) / r;
                    force += tangent * (hold.thread_torque_nm / (sharing.max(1) as f64 * r));
                }
            }
            let hl = &self.hand.links[c.link];
            let local = self.poses[hl.link].inverse_transform_point(&c.point);
            let jac = self.hand.kinematics.finger_point_jacobian(
                &self.q,
                hl.link,
                &local,
                hl.finger,
                &mut scratch,
            );
            let t = jac.transpose() * force;
            for (j, tj) in tau[hl.finger].iter_mut().enumerate() {
                *tj -= t[j];
            }
        }
        tau
    }
}
