//! Objects at rest on the table pushed and slid by the robot: by any finger,
//! palm or arm link that presses into them from the side, by a fingertip
//! that pins one from above and drags it along, and by another object
//! pushed into them.
//!
//! The model is quasi-static and deterministic (no velocities, no impulses):
//! each step, after the links have moved,
//! 1. every link solid that penetrates an object standing on the table
//!    presses on it with the contact model's force k·depth along the
//!    contact normal. Contacts whose normal points down by more than 45°
//!    press it onto the table (load N); the others push it sideways (their
//!    horizontal components sum to F).
//! 2. The table resists with friction μ_table·(m·g + N).
//! 3. Pinning: if the pressing-down contacts' friction μ_finger·N exceeds
//!    that, the object sticks to them and moves with their (N-weighted)
//!    horizontal motion since the last step. Otherwise the tips slide over
//!    it, adding their kinetic friction μ_finger·N along their motion to F.
//! 4. Pushing: if |F| exceeds the friction, the object moves along F until,
//!    to first order in the contacts' depths, the remaining push equals the
//!    friction: by (|F| − friction) / (k · Σ (nᵢ·F̂)²) over the pushing
//!    contacts. So a push is felt (the contacts keep the depth that carries
//!    the friction) and two fingers squeezing from opposite sides move
//!    nothing: the grasp forms as before.
//! 5. Objects moved that way push the objects on the table that they now
//!    penetrate out of themselves in the table plane, as a chain (a pushed
//!    block pushes the next one), and are pushed back out of sockets and of
//!    objects that are never pushed, so nothing interpenetrates. The friction of the objects pushed along is
//!    not added to the first one's (the fingers are position-servoed: the
//!    extra load would only show in the contact forces).
//! 6. An object pushed until its centre leaves the table top falls.
//!
//! Only objects with a table friction (their own or the world's, see the
//! world file format) are pushed; worlds without one behave as before.
//! Objects only translate (no yaw from off-centre pushes) and stay upright;
//! held, falling and stacked objects are never pushed here (held ones ride
//! on the palm, stacked ones ride on what they stand on).

use super::World;
use super::geometry::{Solid, contact};
use super::objects::{Motion, Support};
use nalgebra::{Isometry3, Translation3, Vector3};
use parry3d::bounding_volume::BoundingVolume;

/// A contact presses an object onto the table (rather than pushing it
/// sideways) when its normal points down by more than 45°.
const PRESS_DOWN_COS: f64 = std::f64::consts::FRAC_1_SQRT_2;

/// At most this many object-out-of-object moves per step (per object): a
/// chain of pushed blocks settles in a few.
const SEPARATION_ROUNDS: usize = 8;

/// Objects' contacts with less horizontal normal than this are stacking,
/// not side by side, and are left to the support logic.
const MIN_SIDE_NORMAL: f64 = 0.3;

impl World {
    /// Every robot link solid: (pose index, solid), finger links first.
    fn robot_solids(&self) -> impl Iterator<Item = (usize, &Solid)> {
        let fingers = self.hand.links.iter().map(|l| (l.link, &l.solid));
        let body = self.hand.body_links.iter().map(|l| (l.link, &l.solid));
        fingers.chain(body)
    }

    /// Whether object `i` stands on the table.
    fn on_table(&self, i: usize) -> bool {
        matches!(
            self.objects[i].motion,
            Motion::Resting {
                on: Support::Table,
                ..
            }
        )
    }

    /// Whether object `i` stands on the table and has a table friction, so
    /// links and other objects push it.
    fn pushable(&self, i: usize) -> bool {
        self.on_table(i)
            && (self.objects[i].table_friction.is_some() || self.params.table_friction.is_some())
    }

    /// Pushes and slides the objects on the table for this step (see the
    /// module documentation).
    pub(super) fn push_objects(&mut self) {
        let mut moved = std::mem::take(&mut self.moved_buf);
        moved.clear();
        moved.resize(self.objects.len(), false);
        for (i, m) in moved.iter_mut().enumerate() {
            if !self.pushable(i) {
                continue;
            }
            let shift = self.link_shift(i);
            if shift.norm_squared() > 0.0 {
                self.objects[i].pose = Translation3::from(shift) * self.objects[i].pose;
                *m = true;
            }
        }
        if moved.iter().any(|&m| m) {
            self.separate(&mut moved);
            for i in (0..moved.len()).filter(|&i| moved[i]) {
                let centre = self.objects[i].pose.translation.vector.into();
                if !self.over_table(&centre) {
                    let o = &mut self.objects[i];
                    o.velocity = Vector3::zeros();
                    o.motion = Motion::Falling { exclude: None };
                }
            }
        }
        self.moved_buf = moved;
    }

    /// How far (m, horizontal) the links move object `i` this step.
    fn link_shift(&self, i: usize) -> Vector3<f64> {
        let obj = &self.objects[i];
        let k = self.params.stiffness;
        let Some(mu_table) = obj.table_friction.or(self.params.table_friction) else {
            return Vector3::zeros();
        };
        let mu_finger = self.params.friction;
        let weight = obj.mass_kg * self.params.gravity;
        let mut side = Vector3::zeros();
        let mut load = 0.0;
        let mut pin_load = 0.0;
        let mut pin_motion = Vector3::zeros();
        // Pushing contacts' horizontal normals and forces, for the step size;
        // at most a few, so a fixed array (dropping the rest from the
        // step-size estimate only makes the step smaller).
        let mut pushing = [(Vector3::zeros(), 0.0); 16];
        let mut n_pushing = 0;
        for solid in &obj.solids {
            let obj_aabb = solid.aabb(&obj.pose);
            for (link, link_solid) in self.robot_solids() {
                let link_pose = self.poses[link];
                if !link_solid.aabb(&link_pose).intersects(&obj_aabb) {
                    continue;
                }
                let Some(hit) = contact(link_solid, &link_pose, solid, &obj.pose) else {
                    continue;
                };
                let depth = -hit.dist;
                if depth <= 0.0 {
                    continue;
                }
                let force = k * depth;
                let n = hit.normal1;
                let down = (-n.z).max(0.0);
                load += force * down;
                if down > PRESS_DOWN_COS {
                    let before =
                        self.prev_poses[link] * link_pose.inverse_transform_point(&hit.point1);
                    let mut d = hit.point1 - before;
                    d.z = 0.0;
                    pin_load += force * down;
                    pin_motion += d * (force * down);
                } else {
                    let h = Vector3::new(n.x, n.y, 0.0);
                    side += h * force;
                    if n_pushing < pushing.len() {
                        pushing[n_pushing] = (h, force);
                        n_pushing += 1;
                    }
                }
            }
        }
        let friction = mu_table * (weight + load);
        let mut shift = Vector3::zeros();
        if pin_load > 0.0 {
            let motion = pin_motion / pin_load;
            if mu_finger * pin_load > friction {
                shift = motion;
            } else if motion.norm() > 0.0 {
                side += motion.normalize() * (mu_finger * pin_load);
            }
        }
        let push = side.norm();
        if shift.norm_squared() == 0.0 && push > friction {
            let dir = side / push;
            let stiffness: f64 = pushing[..n_pushing]
                .iter()
                .map(|(h, _)| h.dot(&dir).max(0.0).powi(2))
                .sum::<f64>()
                * k;
            // (Without a contact pushing along F, the sliding tips' drag
            // alone is below the friction: they cannot start it.)
            if stiffness > 0.0 {
                shift = dir * ((push - friction) / stiffness);
            }
        }
        shift
    }

    /// Moves the objects on the table out of each other, starting from the
    /// ones in `moved` (which gains the ones pushed along), and pushes moved
    /// objects back out of sockets.
    fn separate(&mut self, moved: &mut [bool]) {
        let n = self.objects.len();
        for _ in 0..SEPARATION_ROUNDS * n.max(1) {
            let mut any = false;
            for i in 0..n {
                if !moved[i] || !self.pushable(i) {
                    continue;
                }
                for (j, pushed) in moved.iter_mut().enumerate() {
                    if j == i || !self.on_table(j) {
                        continue;
                    }
                    let Some(out) = self.overlap(i, j) else {
                        continue;
                    };
                    if self.pushable(j) {
                        // i pushes j out of itself.
                        self.objects[j].pose = Translation3::from(out) * self.objects[j].pose;
                        *pushed = true;
                    } else {
                        // j does not move: i stops at it.
                        self.objects[i].pose = Translation3::from(-out) * self.objects[i].pose;
                    }
                    any = true;
                }
                let back = self.out_of_sockets(i);
                if back.norm_squared() > 0.0 {
                    self.objects[i].pose = Translation3::from(back) * self.objects[i].pose;
                    any = true;
                }
            }
            if !any {
                break;
            }
        }
    }

    /// The horizontal move (m) that takes object `j` out of object `i`, if
    /// they penetrate side by side.
    fn overlap(&self, i: usize, j: usize) -> Option<Vector3<f64>> {
        let (a, b) = (&self.objects[i], &self.objects[j]);
        let mut deepest: Option<Vector3<f64>> = None;
        for sa in &a.solids {
            for sb in &b.solids {
                if !sa.aabb(&a.pose).intersects(&sb.aabb(&b.pose)) {
                    continue;
                }
                let Some(hit) = contact(sa, &a.pose, sb, &b.pose) else {
                    continue;
                };
                let h = Vector3::new(hit.normal1.x, hit.normal1.y, 0.0);
                if hit.dist >= 0.0 || h.norm() < MIN_SIDE_NORMAL {
                    continue;
                }
                let out = h.normalize() * -hit.dist;
                if deepest.is_none_or(|d| out.norm() > d.norm()) {
                    deepest = Some(out);
                }
            }
        }
        deepest
    }

    /// The horizontal move (m) that takes object `i` out of every socket it
    /// was pushed into.
    fn out_of_sockets(&self, i: usize) -> Vector3<f64> {
        let obj = &self.objects[i];
        let mut back = Vector3::zeros();
        for (s, other) in self.objects.iter().enumerate() {
            let Some(socket) = other.socket.as_ref().filter(|_| s != i) else {
                continue;
            };
            let at: Isometry3<f64> = socket.seated;
            for solid in &obj.solids {
                if let Some(hit) = contact(solid, &obj.pose, &socket.solid, &at)
                    && hit.dist < 0.0
                {
                    let h = Vector3::new(-hit.normal1.x, -hit.normal1.y, 0.0);
                    if h.norm() >= MIN_SIDE_NORMAL {
                        let v = h.normalize() * -hit.dist;
                        if v.norm() > back.norm() {
                            back = v;
                        }
                    }
                }
            }
        }
        back
    }
}
