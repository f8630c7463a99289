//! How objects move in a step: held objects ride on the grip (the palm's
//! orientation at the holding fingers' pads, [`World::grip_pose`]; a bulb in its
//! socket only turns, and only counter-clockwise turning unscrews it), held
//! objects are never pushed into what is below them (the support pushes
//! back on the fingers, and the grip slips when that push exceeds friction),
//! objects standing on another object ride along with it (and slide off
//! when it tilts too far), released objects fall and land, and objects on
//! the table are pushed and slid by the links ([`super::push`]).
//!
//! Landing uses parry3d shape casts straight down against the table, the
//! sockets and the other objects; objects are set upright when let go, so
//! they land standing ("settle upright-ish" without a rigid-body solver).

use super::World;
use super::contact::Body;
use super::geometry::{contact, metres, mm, tilt_deg, upright};
use super::objects::{Motion, Support};
use nalgebra::{Isometry3, Translation3, Vector3};
use parry3d::query::{ShapeCastOptions, cast_shapes};
use std::f64::consts::PI;

/// Tilt of a supporting object past which what stands on it slides off
/// (degrees).
pub const SLIDE_OFF_DEG: f64 = 45.0;

/// Friction torque of a bulb's thread while it holds (N·m): what turning a
/// small bulb in its socket takes.
pub const THREAD_TORQUE_NM: f64 = 0.04;

/// A grip whose span (the pads' mean distance from their centre) shrinks
/// by more than this in a step is closing (m).
pub const CLOSING_M: f64 = 1e-5;

/// Wraps an angle to (−π, π].
fn wrap_pi(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI { w + 2.0 * PI } else { w }
}

impl World {
    /// Moves every object for one step of `dt` seconds.
    pub(super) fn move_objects(&mut self, dt: f64) {
        for i in 0..self.objects.len() {
            if let Motion::Held(_) = self.objects[i].motion {
                let candidate = self.held_candidate(i);
                if self.objects[i].in_socket() {
                    self.turn_in_socket(i, &candidate);
                } else {
                    self.objects[i].pose = candidate;
                    self.press_onto_supports(i);
                }
            }
        }
        for i in 0..self.objects.len() {
            if let Motion::Falling { exclude } = self.objects[i].motion {
                self.fall(i, exclude, dt);
            }
        }
        self.push_objects();
        self.carry_riders();
        for o in &mut self.objects {
            o.max_tilt_deg = o.max_tilt_deg.max(tilt_deg(&o.pose));
        }
    }

    /// Where held object `i` goes this step: with its grip frame
    /// ([`World::grip_pose`]), except while the holding fingers close on it
    /// (their pads draw together by more than [`CLOSING_M`] in the step):
    /// closing fingers squeeze an object rather than carry it, so it keeps
    /// its place in the palm, and its place in the grip is taken again.
    fn held_candidate(&mut self, i: usize) -> Isometry3<f64> {
        let Motion::Held(mut hold) = self.objects[i].motion else {
            return self.objects[i].pose;
        };
        let (grip, span) = self.grip_of(&self.poses, hold.fingers);
        let (_, span_before) = self.grip_of(&self.prev_poses, hold.fingers);
        if span >= span_before - CLOSING_M {
            return grip * hold.relative;
        }
        let palm = self.poses[self.hand.palm_link];
        let palm_before = self.prev_poses[self.hand.palm_link];
        let candidate = palm * palm_before.inverse() * self.objects[i].pose;
        hold.relative = grip.inverse() * candidate;
        self.objects[i].motion = Motion::Held(hold);
        candidate
    }

    /// A held bulb whose thread still holds: it turns about the socket axis
    /// as far as the hand twisted it this step, and nothing else.
    fn turn_in_socket(&mut self, i: usize, candidate: &Isometry3<f64>) {
        let Motion::Held(held) = self.objects[i].motion else {
            return;
        };
        let grip = self.grip_pose(held.fingers);
        let obj = &mut self.objects[i];
        let (Some(socket), Motion::Held(mut hold)) = (obj.socket.as_mut(), obj.motion) else {
            return;
        };
        let q = (obj.pose.inverse() * candidate).rotation;
        let twist = wrap_pi(2.0 * q.k.atan2(q.w));
        socket.unscrewed_deg = (socket.unscrewed_deg + twist.to_degrees()).max(0.0);
        obj.pose = socket.pose_at(socket.unscrewed_deg);
        // (A turn summed from many steps may miss the mark by rounding.)
        if socket.unscrewed_deg >= socket.free_after_deg - 1e-6 {
            socket.unscrewed_deg = socket.unscrewed_deg.max(socket.free_after_deg);
            socket.engaged = false;
        }
        // The thread resists the turn (and its wind-up stays in the grip
        // after the hand stops); once it lets go, nothing resists.
        if !socket.engaged {
            hold.thread_torque_nm = 0.0;
        } else if twist.abs() > 1e-9 {
            hold.thread_torque_nm = -THREAD_TORQUE_NM * twist.signum();
        }
        // The grip follows the bulb: what the hand did besides twisting
        // slips, so the next step measures only the next twist.
        hold.relative = grip.inverse() * obj.pose;
        obj.motion = Motion::Held(hold);
    }

    /// Whether object `j` stands (directly or through others) on object `i`.
    fn rides_on(&self, mut j: usize, i: usize) -> bool {
        for _ in 0..self.objects.len() {
            match self.objects[j].motion {
                Motion::Resting {
                    on: Support::Object(k),
                    ..
                } if k == i => return true,
                Motion::Resting {
                    on: Support::Object(k),
                    ..
                } => j = k,
                _ => return false,
            }
        }
        false
    }

    /// Whether collider `ci` is something object `i` can stand on or be
    /// pressed onto (`exclude`: an object it just slid off).
    fn is_support(&self, i: usize, exclude: Option<usize>, ci: usize) -> bool {
        match self.colliders[ci].body {
            Body::Table => self.over_table(&self.objects[i].pose.translation.vector.into()),
            Body::Socket(_) => true,
            // Only objects at rest carry others: not held ones, and not
            // ones falling past (a lid sliding off a pitcher being poured).
            Body::Object(j) => {
                j != i
                    && Some(j) != exclude
                    && matches!(self.objects[j].motion, Motion::Resting { .. })
                    && !self.rides_on(j, i)
            }
        }
    }

    /// How far (m, base frame) object `i` must move to leave every support
    /// it penetrates.
    fn push_out(&self, i: usize) -> Vector3<f64> {
        let mut push = Vector3::zeros();
        for _pass in 0..2 {
            let pose = Translation3::from(push) * self.objects[i].pose;
            let mut deepest = Vector3::zeros();
            for solid in &self.objects[i].solids {
                for ci in (0..self.colliders.len()).filter(|&ci| self.is_support(i, None, ci)) {
                    let c = &self.colliders[ci];
                    let other = self.collider_solid(c);
                    if let Some(hit) = contact(solid, &pose, other, &self.body_pose(c.body))
                        && hit.dist < 0.0
                    {
                        let v = -hit.normal1 * -hit.dist;
                        if v.norm() > deepest.norm() {
                            deepest = v;
                        }
                    }
                }
            }
            if deepest.norm() == 0.0 {
                break;
            }
            push += deepest;
        }
        push
    }

    /// Keeps held object `i` out of what is below it; the push back loads
    /// the holding fingers, up to what their grip can carry.
    fn press_onto_supports(&mut self, i: usize) {
        let push = self.push_out(i);
        let grip: f64 = self
            .contacts
            .iter()
            .filter(|c| c.body == Body::Object(i))
            .map(|c| c.force_n)
            .sum();
        let k = self.params.stiffness;
        let max_push = self.params.friction * grip / k;
        let Motion::Held(held) = self.objects[i].motion else {
            return;
        };
        let frame = self.grip_pose(held.fingers);
        let obj = &mut self.objects[i];
        let Motion::Held(mut hold) = obj.motion else {
            return;
        };
        let depth = push.norm();
        obj.pose = Translation3::from(push) * obj.pose;
        hold.reaction = push * k;
        if depth > max_push {
            let dir = push / depth;
            hold.reaction = dir * max_push * k;
            // The grip slips by the excess: the next candidate pose is that
            // much further from the support.
            let slip = Translation3::from(dir * (depth - max_push));
            hold.relative = frame.inverse() * slip * frame * hold.relative;
        }
        obj.motion = Motion::Held(hold);
    }

    /// Objects standing on another object take its motion; they slide off
    /// when it tilts past [`SLIDE_OFF_DEG`].
    fn carry_riders(&mut self) {
        for _ in 0..self.objects.len() {
            for i in 0..self.objects.len() {
                let Motion::Resting {
                    on: Support::Object(j),
                    relative,
                } = self.objects[i].motion
                else {
                    continue;
                };
                let below = self.objects[j].pose;
                if tilt_deg(&below) > SLIDE_OFF_DEG {
                    let obj = &mut self.objects[i];
                    obj.pose = upright(&(below * relative));
                    obj.motion = Motion::Falling { exclude: Some(j) };
                    continue;
                }
                self.objects[i].pose = below * relative;
            }
        }
    }

    /// Moves a just-released object out of anything it was pushed into.
    pub(super) fn lift_out_of_supports(&mut self, i: usize) {
        let push = self.push_out(i);
        let obj = &mut self.objects[i];
        obj.pose = Translation3::from(push) * obj.pose;
    }

    /// One step of free fall for object `i`, landing on the first support
    /// below it.
    fn fall(&mut self, i: usize, exclude: Option<usize>, dt: f64) {
        let g = self.params.gravity;
        let v = self.objects[i].velocity.z - g * dt;
        let drop = -v * dt;
        let down = parry3d::math::Vector::new(0.0, 0.0, -1.0);
        let still = parry3d::math::Vector::zeros();
        let options = ShapeCastOptions {
            max_time_of_impact: mm(drop.max(0.0)),
            stop_at_penetration: true,
            ..ShapeCastOptions::default()
        };
        let mut first: Option<(f64, Body)> = None;
        for solid in &self.objects[i].solids {
            let p1 = solid.parry_pose(&self.objects[i].pose);
            for ci in (0..self.colliders.len()).filter(|&ci| self.is_support(i, exclude, ci)) {
                let c = &self.colliders[ci];
                let other = self.collider_solid(c);
                let p2 = other.parry_pose(&self.body_pose(c.body));
                if let Ok(Some(hit)) = cast_shapes(
                    &p1,
                    &down,
                    solid.shape(),
                    &p2,
                    &still,
                    other.shape(),
                    options,
                ) {
                    let t = metres(hit.time_of_impact);
                    if first.is_none_or(|(best, _)| t < best) {
                        first = Some((t, c.body));
                    }
                }
            }
        }
        // The floor is base_link's plane, or a metre below a table under it.
        let floor = if self.table.top_height >= 0.0 {
            0.0
        } else {
            self.table.top_height - 1.0
        };
        let obj_pose = self.objects[i].pose;
        let (fallen, landed) = match first {
            Some((t, body)) => (t, Some(body)),
            None => (drop.max(0.0), None),
        };
        let mut pose = Translation3::new(0.0, 0.0, -fallen) * obj_pose;
        let mut on = landed.map(|b| match b {
            Body::Table => Support::Table,
            Body::Socket(_) => Support::Socket,
            Body::Object(j) => Support::Object(j),
        });
        if on.is_none() && pose.translation.z <= floor {
            pose.translation.z = floor;
            on = Some(Support::Floor);
        }
        let relative = match on {
            Some(Support::Object(j)) => self.objects[j].pose.inverse() * pose,
            _ => Isometry3::identity(),
        };
        let obj = &mut self.objects[i];
        obj.pose = pose;
        match on {
            Some(on) => {
                obj.velocity = Vector3::zeros();
                obj.motion = Motion::Resting { on, relative };
            }
            None => obj.velocity = Vector3::new(0.0, 0.0, v),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::wrap_pi;
    use std::f64::consts::PI;

    #[test]
    fn wrap_keeps_angles_in_one_turn() {
        assert!((wrap_pi(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_pi(-PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(0.25) - 0.25).abs() < 1e-12);
    }
}
