//! The emulated world: a table, objects loaded from a world file, the arm
//! and hand joint state, compliant contacts between the finger links and the
//! objects, grasping, and a report of where everything ended up.
//!
//! The world has no clock of its own and no randomness: the same world file
//! and the same sequence of [`World::set_joints`] (or per-finger) calls and
//! [`World::step`]s give the same state, bit for bit. The finger-node
//! emulator steps it once per SYNC frame of the hand bus by dt = 1 / the
//! configured servo rate. A whole run repeats only as far as that sequence
//! does: a step owed while another emulator held the world's lock is taken
//! at the next SYNC with the newer finger angles (and dropped past a
//! catch-up limit; both are counted by `finger_nodes::Handle`), the hw_emu
//! process free-runs the world on its own timer when no SYNC has come for a
//! while, and the PUMA and tactile emulators set the arm and read the pads
//! at their own wall-clock pace. One step:
//! 1. forward kinematics of the new joint angles;
//! 2. objects move: held ones with the grip, the palm's orientation at the
//!    holding fingers' pads ([`World::grip_pose`]; a bulb only turns in its socket
//!    until it is free; nothing held is pushed into the table), released
//!    ones fall and land, objects on the table (in worlds that give them a
//!    table friction) are pushed by the finger, palm and arm links, slid by
//!    a fingertip pinning them from above, and push each other out of the
//!    way (a quasi-static model against the table's friction, see
//!    `push.rs`), objects standing on another object ride along;
//! 3. contacts between every finger-link solid and every object, socket and
//!    the table are found with parry3d, with a compliant normal force; so
//!    are the palm's and arm links' ([`World::body_contacts`]); every link
//!    that touches something is kept in [`World::collisions`];
//! 4. grasps start and end from those contacts ([`grasp`]).
//!
//! What it does not model, on purpose: pushed objects only translate (no
//! yaw, no tipping over) and the friction of objects pushed along in a
//! chain does not load the first; a held object only stays out of what it
//! is pressed onto (the table, sockets, objects at rest), not out of other
//! held or falling ones; a released object is set upright and drops
//! straight down (no tumbling).
//!
//! Queries for the emulators built on it: [`World::contacts`],
//! [`World::finger_link_forces`] and [`World::joint_contact_torques`] for
//! tendon loading, [`World::pad_pressure_image`] for the tactile pads, and
//! [`World::outcome`] for the task result.

pub mod contact;
pub mod file;
pub mod geometry;
pub mod grasp;
pub mod hand;
mod motion;
pub mod objects;
pub mod outcome;
pub mod pads;
pub use pads::PadScene;
mod push;
/// The test rig (a simple gripper with the hand's joint numbering): for
/// tests only, so the emulator itself carries no test fixture.
#[cfg(any(test, feature = "test-rig"))]
pub mod rig;
pub mod robot;
#[cfg(test)]
mod tests;

pub use contact::{Body, BodyContact, Collision, Contact, LinkForce, RobotSolid};
pub use file::{ContactParams, TableSpec, WorldError, WorldSpec};
pub use geometry::{ShapeSpec, Solid};
pub use hand::{BodyLink, DOF, FINGERS, HandLink, HandModel, JointVector, Kinematics, PadMount};
pub use objects::{Hold, Motion, Object, ObjectKind, Socket, Support};
pub use outcome::{CollisionOutcome, ObjectOutcome, Outcome};

use nalgebra::{Isometry3, Vector3};
use std::path::Path;

/// One solid of the environment that finger links can touch.
#[derive(Debug, Clone, Copy)]
struct Collider {
    body: Body,
    solid: usize,
}

/// The emulated world. See the module documentation for what a step does.
#[derive(Debug)]
pub struct World {
    hand: HandModel,
    table: TableSpec,
    table_solid: Solid,
    params: ContactParams,
    objects: Vec<Object>,
    colliders: Vec<Collider>,
    q: JointVector,
    poses: Vec<Isometry3<f64>>,
    /// Link poses at the step before, for how far a pinning tip moved.
    prev_poses: Vec<Isometry3<f64>>,
    contacts: Vec<Contact>,
    body_contacts: Vec<BodyContact>,
    collisions: Vec<Collision>,
    /// Scratch for [`World::push_objects`].
    moved_buf: Vec<bool>,
    step_count: u64,
    /// Penetration of each (hand link, collider) pair at the last step (m),
    /// for contact damping.
    last_depth: Vec<f64>,
    /// Scratch for [`World::update_contacts`].
    depth_buf: Vec<f64>,
    aabb_buf: Vec<parry3d::bounding_volume::Aabb>,
    time_s: f64,
    arm_start: Option<[f64; 6]>,
    hand_start: Option<[[f64; 4]; 4]>,
}

impl World {
    /// A world from a parsed world file, with the given arm and hand. The
    /// arm starts where the file's `[arm]` says (else at zero), the fingers
    /// straight; call [`World::set_joints`] and [`World::step`].
    pub fn new(spec: WorldSpec, hand: HandModel) -> Self {
        let WorldSpec {
            table,
            contact: params,
            objects,
            arm_start,
            hand_start,
        } = spec;
        // The table top is a half-space (exact contacts however shallow),
        // limited to its extent by `over_table`.
        let table_solid = Solid::new(
            ShapeSpec::HalfSpace,
            Isometry3::translation(table.centre[0], table.centre[1], table.top_height),
        );
        let mut colliders = vec![Collider {
            body: Body::Table,
            solid: 0,
        }];
        for (i, o) in objects.iter().enumerate() {
            if o.socket.is_some() {
                colliders.push(Collider {
                    body: Body::Socket(i),
                    solid: 0,
                });
            }
            for s in 0..o.solids.len() {
                colliders.push(Collider {
                    body: Body::Object(i),
                    solid: s,
                });
            }
        }
        let poses = vec![Isometry3::identity(); hand.kinematics.link_count()];
        let last_depth = vec![0.0; hand.links.len() * colliders.len()];
        let mut world = World {
            hand,
            table,
            table_solid,
            params,
            objects,
            colliders,
            q: [0.0; DOF],
            arm_start,
            hand_start,
            prev_poses: poses.clone(),
            poses,
            contacts: Vec::new(),
            body_contacts: Vec::new(),
            collisions: Vec::new(),
            moved_buf: Vec::new(),
            step_count: 0,
            last_depth,
            depth_buf: Vec::new(),
            aabb_buf: Vec::new(),
            time_s: 0.0,
        };
        if let Some(arm) = arm_start {
            world.q[..6].copy_from_slice(&arm);
        }
        if let Some(hand) = hand_start {
            for (f, q) in hand.iter().enumerate() {
                for (j, a) in q.iter().enumerate() {
                    world.q[hand::finger_joint(f, j)] = *a;
                }
            }
        }
        world.hand.kinematics.forward(&world.q, &mut world.poses);
        world.prev_poses.copy_from_slice(&world.poses);
        world
    }

    /// The finger joints (rad) the world file asks the hand to start at.
    pub fn hand_start(&self) -> Option<[[f64; 4]; 4]> {
        self.hand_start
    }

    /// The arm joints (rad) the world file asks the arm to start at.
    pub fn arm_start(&self) -> Option<[f64; 6]> {
        self.arm_start
    }

    /// A world from a world file (see [`mod@file`] for the format).
    pub fn from_file(path: &Path, hand: HandModel) -> Result<Self, WorldError> {
        Ok(Self::new(WorldSpec::from_file(path)?, hand))
    }

    /// A world from world-file text.
    pub fn from_toml_str(text: &str, hand: HandModel) -> Result<Self, WorldError> {
        Ok(Self::new(WorldSpec::parse(text, "<world text>")?, hand))
    }

    /// Sets all joint angles (rad; `q[0..6]` arm, `q[6 + 4f + j]` finger f
    /// joint j). They take effect at the next [`World::step`]. A vector with
    /// a non-finite angle is ignored (the joints keep their last values), so
    /// a bad sample cannot poison the geometry.
    pub fn set_joints(&mut self, q: &JointVector) {
        if q.iter().all(|x| x.is_finite()) {
            self.q = *q;
        }
    }

    /// Sets the six arm joints (rad); ignored if one is not finite.
    pub fn set_arm_joints(&mut self, arm: &[f64; 6]) {
        if arm.iter().all(|x| x.is_finite()) {
            self.q[..6].copy_from_slice(arm);
        }
    }

    /// Sets finger `f`'s four joints (rad); ignored for a finger number of 4
    /// or more, or if one is not finite.
    pub fn set_finger_joints(&mut self, f: usize, joints: &[f64; 4]) {
        if f >= FINGERS || !joints.iter().all(|x| x.is_finite()) {
            return;
        }
        let i = hand::finger_joint(f, 0);
        self.q[i..i + 4].copy_from_slice(joints);
    }

    /// The joint angles last set (rad).
    pub fn joints(&self) -> &JointVector {
        &self.q
    }

    /// Advances the world by `dt` seconds (one SYNC period); a negative or
    /// non-finite `dt` counts as 0 (the hand moves, nothing falls).
    pub fn step(&mut self, dt: f64) {
        let dt = if dt.is_finite() { dt.max(0.0) } else { 0.0 };
        self.step_count += 1;
        self.prev_poses.copy_from_slice(&self.poses);
        self.hand.kinematics.forward(&self.q, &mut self.poses);
        self.move_objects(dt);
        self.update_contacts(dt);
        self.update_grasps();
        self.time_s += dt;
    }

    /// Puts object `i` at `pose` (base frame, as it is: not set upright) and
    /// lets go of it there, for setting up a scene: it falls from there at
    /// the next step (with gravity 0 it stays). Out-of-range `i` or a pose
    /// that is not finite is ignored.
    pub fn place_object(&mut self, i: usize, pose: Isometry3<f64>) {
        let finite = pose.translation.vector.iter().all(|x| x.is_finite())
            && pose.rotation.coords.iter().all(|x| x.is_finite());
        if !finite {
            return;
        }
        if let Some(o) = self.objects.get_mut(i) {
            o.pose = pose;
            o.velocity = Vector3::zeros();
            o.motion = Motion::Falling { exclude: None };
            if let Some(s) = o.socket.as_mut() {
                s.engaged = false;
            }
        }
    }

    /// Time stepped so far (s).
    pub fn time(&self) -> f64 {
        self.time_s
    }

    /// The objects and their state.
    pub fn objects(&self) -> &[Object] {
        &self.objects
    }

    /// The object with this name.
    pub fn object(&self, name: &str) -> Option<&Object> {
        self.objects.iter().find(|o| o.name == name)
    }

    /// Index of the object with this name.
    pub fn object_index(&self, name: &str) -> Option<usize> {
        self.objects.iter().position(|o| o.name == name)
    }

    /// The table.
    pub fn table(&self) -> &TableSpec {
        &self.table
    }

    /// Contact parameters in force.
    pub fn params(&self) -> &ContactParams {
        &self.params
    }

    /// The arm and hand model.
    pub fn hand(&self) -> &HandModel {
        &self.hand
    }

    /// Pose of link `link` of the kinematic model at the last step.
    pub fn link_pose(&self, link: usize) -> Option<&Isometry3<f64>> {
        self.poses.get(link)
    }

    /// Pose of the palm at the last step.
    pub fn palm_pose(&self) -> Isometry3<f64> {
        self.poses[self.hand.palm_link]
    }

    /// The frame an object held by `fingers` (bit f = finger f) rides on:
    /// the palm's orientation at the centre of those fingers' pads (the
    /// palm itself when `fingers` names none). While the fingers keep still
    /// in the palm it moves rigidly with the palm; when the fingers move in
    /// the palm as they hold (a whole-body IK sharing a motion between arm
    /// and fingers), the object goes with the fingertips that hold it.
    pub fn grip_pose(&self, fingers: u8) -> Isometry3<f64> {
        self.grip_of(&self.poses, fingers).0
    }

    /// [`World::grip_pose`] for link poses `poses`, and the grip's span: the
    /// pads' mean distance from their centre (m).
    fn grip_of(&self, poses: &[Isometry3<f64>], fingers: u8) -> (Isometry3<f64>, f64) {
        let palm = poses[self.hand.palm_link];
        let mut pads = [Vector3::zeros(); FINGERS];
        let mut n = 0;
        for (f, pad) in self.hand.pads.iter().enumerate() {
            if fingers & (1 << f) != 0 {
                pads[n] = (poses[pad.link] * pad.origin).translation.vector;
                n += 1;
            }
        }
        if n == 0 {
            return (palm, 0.0);
        }
        let centre = pads[..n].iter().sum::<Vector3<f64>>() / n as f64;
        let span = pads[..n].iter().map(|p| (p - centre).norm()).sum::<f64>() / n as f64;
        (Isometry3::from_parts(centre.into(), palm.rotation), span)
    }

    /// Pose of a collider's solid's body frame.
    fn body_pose(&self, body: Body) -> Isometry3<f64> {
        match body {
            Body::Table => Isometry3::identity(),
            Body::Socket(i) => self.objects[i]
                .socket
                .as_ref()
                .map_or(Isometry3::identity(), |s| s.seated),
            Body::Object(i) => self.objects[i].pose,
        }
    }

    /// Whether a point (m, base frame) lies over the table top's extent.
    pub fn over_table(&self, p: &nalgebra::Point3<f64>) -> bool {
        (p.x - self.table.centre[0]).abs() <= 0.5 * self.table.size[0]
            && (p.y - self.table.centre[1]).abs() <= 0.5 * self.table.size[1]
    }

    /// A collider's solid.
    fn collider_solid(&self, c: &Collider) -> &Solid {
        match c.body {
            Body::Table => &self.table_solid,
            Body::Socket(i) => match &self.objects[i].socket {
                Some(s) => &s.solid,
                // Socket colliders exist only for objects with a socket.
                None => &self.table_solid,
            },
            Body::Object(i) => &self.objects[i].solids[c.solid],
        }
    }
}
