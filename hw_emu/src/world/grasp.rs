//! The grasp rule: when an object is held by the hand and when it is let go.
//!
//! An object is held while at least two finger links press on it from
//! opposing sides with a normal force of at least
//! [`super::ContactParams::grasp_force`]. Two contacts oppose when their
//! normals are more than [`OPPOSING_DEG`] apart, or when one is on the thumb
//! and the other on another finger and their normals are more than
//! [`THUMB_OPPOSING_DEG`] apart (the thumb opposes the fingers; a looser
//! angle, but not two fingertips pressing down side by side). The object is
//! released at the first step the rule stops holding; while it is held, the
//! force needed is [`RELEASE_FRACTION`] of the grasp force, so a grip right
//! at the threshold does not flicker between held and let go from one step
//! to the next. At the grasp the
//! object's pose in the grip frame ([`World::grip_pose`]: the palm's
//! orientation at the centre of the holding fingers' pads) is captured, and
//! it then rides on that frame (see the motion rules in `motion.rs`); when
//! the holding fingers change, it is captured again in the new one.

use super::World;
use super::contact::{Body, Contact};
use super::geometry::upright;
use super::objects::{Hold, Motion, Support};
use nalgebra::Vector3;

/// Least angle between two contact normals that oppose each other (deg).
pub const OPPOSING_DEG: f64 = 120.0;
/// Least angle between a thumb contact and another finger's (deg).
pub const THUMB_OPPOSING_DEG: f64 = 90.0;
/// Fraction of the grasp force that keeps a held object held.
pub const RELEASE_FRACTION: f64 = 0.5;

/// Whether two contacts (on different links) oppose each other.
pub fn opposing(a: &Contact, b: &Contact) -> bool {
    if a.link == b.link {
        return false;
    }
    let cos = a.normal.dot(&b.normal).clamp(-1.0, 1.0);
    let angle = cos.acos().to_degrees();
    let thumb_pair = (a.finger == 0) != (b.finger == 0);
    angle > OPPOSING_DEG || (thumb_pair && angle > THUMB_OPPOSING_DEG)
}

/// The fingers (bit f for finger f) taking part in an opposing pair among
/// `contacts` whose force is at least `min_force` (N); 0 when none oppose.
pub fn grasping_fingers<'a>(
    contacts: impl Iterator<Item = &'a Contact> + Clone,
    min_force: f64,
) -> u8 {
    let strong = contacts.filter(|c| c.force_n >= min_force);
    let mut mask = 0u8;
    for (i, a) in strong.clone().enumerate() {
        for b in strong.clone().skip(i + 1) {
            if opposing(a, b) {
                mask |= (1 << a.finger) | (1 << b.finger);
            }
        }
    }
    mask
}

impl World {
    /// Starts and ends grasps from the contacts of this step.
    pub(super) fn update_grasps(&mut self) {
        for i in 0..self.objects.len() {
            let on_i = self.contacts.iter().filter(|c| c.body == Body::Object(i));
            let held = matches!(self.objects[i].motion, Motion::Held(_));
            let fraction = if held { RELEASE_FRACTION } else { 1.0 };
            let fingers = grasping_fingers(on_i, fraction * self.params.grasp_force);
            let grip = self.grip_pose(fingers);
            let obj = &mut self.objects[i];
            match (obj.motion, fingers) {
                (Motion::Held(_), 0) => self.release(i),
                (Motion::Held(mut hold), f) => {
                    if hold.fingers != f {
                        hold.relative = grip.inverse() * obj.pose;
                    }
                    hold.fingers = f;
                    obj.motion = Motion::Held(hold);
                }
                (_, 0) => {}
                (_, f) => {
                    obj.velocity = Vector3::zeros();
                    obj.motion = Motion::Held(Hold {
                        fingers: f,
                        relative: grip.inverse() * obj.pose,
                        reaction: Vector3::zeros(),
                        thread_torque_nm: 0.0,
                    });
                }
            }
        }
    }

    /// Lets go of object `i`: a bulb still in its socket stays there,
    /// anything else is set upright and falls.
    pub(super) fn release(&mut self, i: usize) {
        let obj = &mut self.objects[i];
        if obj.in_socket() {
            obj.motion = Motion::Resting {
                on: Support::Socket,
                relative: nalgebra::Isometry3::identity(),
            };
            return;
        }
        obj.pose = upright(&obj.pose);
        obj.velocity = Vector3::zeros();
        obj.motion = Motion::Falling { exclude: None };
        self.lift_out_of_supports(i);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    fn touch(finger: usize, link: usize, normal: Vector3<f64>, force_n: f64) -> Contact {
        Contact {
            finger,
            link,
            body: Body::Object(0),
            solid: 0,
            point: Point3::origin(),
            normal: normal.normalize(),
            depth_m: force_n / 2000.0,
            force_n,
        }
    }

    #[test]
    fn opposite_fingertips_grasp_and_side_by_side_do_not() {
        let x = Vector3::x();
        let pinch = [touch(1, 2, x, 1.0), touch(2, 4, -x, 1.0)];
        assert_eq!(grasping_fingers(pinch.iter(), 0.2), 0b110);
        let side_by_side = [touch(1, 2, x, 1.0), touch(2, 4, x, 1.0)];
        assert_eq!(grasping_fingers(side_by_side.iter(), 0.2), 0);
    }

    #[test]
    fn weak_contacts_do_not_grasp() {
        let x = Vector3::x();
        let light = [touch(0, 0, x, 0.1), touch(1, 2, -x, 1.0)];
        assert_eq!(grasping_fingers(light.iter(), 0.2), 0);
    }

    #[test]
    fn thumb_opposes_at_a_looser_angle_than_two_fingers() {
        let a = Vector3::x();
        let b = Vector3::new(-0.5, 0.0, 0.866); // 120° from a, minus a little
        let b = (b + Vector3::new(0.0, 0.0, 0.3)).normalize(); // ≈ 105°
        assert_eq!(
            grasping_fingers([touch(0, 0, a, 1.0), touch(1, 2, b, 1.0)].iter(), 0.2),
            0b11
        );
        assert_eq!(
            grasping_fingers([touch(2, 4, a, 1.0), touch(1, 2, b, 1.0)].iter(), 0.2),
            0
        );
    }
}
