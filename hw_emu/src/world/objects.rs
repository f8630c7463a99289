//! The things on the table: what kind each object is, the solids it is made
//! of, and its state (pose, velocity, what holds or supports it, the light
//! bulb's socket).
//!
//! Every object has a frame at the centre of its bottom face with z along
//! its axis, so a pose with z at the table top is an object standing on the
//! table, and its tilt is the angle of that axis from the vertical.

use super::geometry::Solid;
use nalgebra::{Isometry3, Vector3};

/// The shape of an object, in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ObjectKind {
    /// A box standing on one face.
    Block {
        /// Edge lengths along the object's x, y, z (m).
        size: Vector3<f64>,
    },
    /// A solid upright cylinder.
    Cylinder {
        /// Radius (m).
        radius: f64,
        /// Height (m).
        height: f64,
    },
    /// A pitcher body (a cylinder that can be poured by tilting it).
    Pitcher {
        /// Radius (m).
        radius: f64,
        /// Height (m).
        height: f64,
    },
    /// A pitcher's lid: a disc with a knob on top to grasp.
    Lid {
        /// Disc radius (m).
        radius: f64,
        /// Disc thickness (m).
        thickness: f64,
        /// Knob radius (m).
        knob_radius: f64,
        /// Knob height above the disc (m).
        knob_height: f64,
    },
    /// A light bulb: a screw base with a glass sphere on it.
    Bulb {
        /// Radius of the glass sphere (m).
        radius: f64,
        /// Total height above the socket (m).
        height: f64,
        /// Radius of the screw base (m).
        base_radius: f64,
    },
}

impl ObjectKind {
    /// The solids the object is made of, in its frame.
    pub fn solids(&self) -> Vec<Solid> {
        match *self {
            ObjectKind::Block { size } => vec![Solid::cuboid(
                size * 0.5,
                Vector3::new(0.0, 0.0, 0.5 * size.z),
            )],
            ObjectKind::Cylinder { radius, height } | ObjectKind::Pitcher { radius, height } => {
                vec![Solid::cylinder_z(radius, 0.0, height)]
            }
            ObjectKind::Lid {
                radius,
                thickness,
                knob_radius,
                knob_height,
            } => vec![
                Solid::cylinder_z(radius, 0.0, thickness),
                Solid::cylinder_z(knob_radius, thickness, thickness + knob_height),
            ],
            ObjectKind::Bulb {
                radius,
                height,
                base_radius,
            } => vec![
                Solid::cylinder_z(base_radius, 0.0, height - radius),
                Solid::sphere_z(radius, height - radius),
            ],
        }
    }

    /// Extent along the object's x, y, z (m): a round object's diameter
    /// twice, then its height.
    pub fn extent(&self) -> [f64; 3] {
        match *self {
            ObjectKind::Block { size } => [size.x, size.y, size.z],
            ObjectKind::Cylinder { radius, height }
            | ObjectKind::Pitcher { radius, height }
            | ObjectKind::Bulb { radius, height, .. } => [2.0 * radius, 2.0 * radius, height],
            ObjectKind::Lid {
                radius,
                thickness,
                knob_height,
                ..
            } => [2.0 * radius, 2.0 * radius, thickness + knob_height],
        }
    }

    /// The kind's name as written in world files.
    pub fn name(&self) -> &'static str {
        match self {
            ObjectKind::Block { .. } => "block",
            ObjectKind::Cylinder { .. } => "cylinder",
            ObjectKind::Pitcher { .. } => "pitcher",
            ObjectKind::Lid { .. } => "lid",
            ObjectKind::Bulb { .. } => "bulb",
        }
    }
}

/// What an object at rest is standing on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Support {
    /// The table top.
    Table,
    /// Its own socket (a light bulb).
    Socket,
    /// Another object, by index; the object rides along when that one moves.
    Object(usize),
    /// The floor (z = the world's floor height), off the table.
    Floor,
}

/// How an object moves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Motion {
    /// At rest on a support; `relative` is the object's pose in the support
    /// object's frame when the support is an object.
    Resting {
        /// What it stands on.
        on: Support,
        /// Pose in the supporting object's frame (identity otherwise).
        relative: Isometry3<f64>,
    },
    /// Falling under gravity.
    Falling {
        /// An object it slid off and must not land on again at once.
        exclude: Option<usize>,
    },
    /// Held by the hand.
    Held(Hold),
}

/// A grasp: which fingers hold the object and where it sits in the palm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hold {
    /// Fingers whose contacts make the grasp (bit f for finger f).
    pub fingers: u8,
    /// The object's pose in the palm frame, captured at the grasp.
    pub relative: Isometry3<f64>,
    /// The force the support (table, another object) last pushed back on the
    /// held object with (N, base frame); it loads the holding fingers.
    pub reaction: Vector3<f64>,
    /// Torque the socket's thread exerts on a held bulb about its axis (N·m,
    /// signed about the bulb's z): set against the last twist while the
    /// thread holds, and kept (static friction holds the wind-up in the
    /// grip) until the grip or the thread lets go; it loads the holding
    /// fingers tangentially.
    pub thread_torque_nm: f64,
}

/// A light bulb's socket: a fixture on the table that lets the bulb only
/// turn about its axis until it has been unscrewed far enough.
#[derive(Debug, Clone)]
pub struct Socket {
    /// The bulb's pose when fully screwed in.
    pub seated: Isometry3<f64>,
    /// Counter-clockwise turning (seen from above, degrees) after which the
    /// bulb comes free.
    pub free_after_deg: f64,
    /// How far the bulb rises per turn (m).
    pub thread_pitch_m: f64,
    /// Counter-clockwise turning so far (degrees, ≥ 0).
    pub unscrewed_deg: f64,
    /// Whether the thread still holds the bulb.
    pub engaged: bool,
    /// The socket's solid, in the seated bulb's frame (below its z = 0).
    pub solid: Solid,
}

impl Socket {
    /// The bulb's pose after turning `deg` degrees out of the seated pose.
    pub fn pose_at(&self, deg: f64) -> Isometry3<f64> {
        let rise = self.thread_pitch_m * deg / 360.0;
        self.seated
            * Isometry3::new(
                Vector3::new(0.0, 0.0, rise),
                Vector3::z() * deg.to_radians(),
            )
    }
}

/// An object and its state.
#[derive(Debug, Clone)]
pub struct Object {
    /// Unique name from the world file.
    pub name: String,
    /// Shape.
    pub kind: ObjectKind,
    /// Mass (kg).
    pub mass_kg: f64,
    /// Pose of the object frame (bottom-face centre) in the base frame.
    pub pose: Isometry3<f64>,
    /// Velocity (m/s, base frame); non-zero only while falling.
    pub velocity: Vector3<f64>,
    /// How it moves now.
    pub motion: Motion,
    /// The socket of a light bulb.
    pub socket: Option<Socket>,
    /// Largest tilt of its axis from the vertical seen so far (degrees).
    pub max_tilt_deg: f64,
    /// Friction coefficient against the table, if the world file gives the
    /// object its own (else [`super::ContactParams::table_friction`]; with
    /// neither it is never pushed).
    pub table_friction: Option<f64>,
    /// The solids it is made of, in its frame.
    pub solids: Vec<Solid>,
}

impl Object {
    /// Fingers holding it (bit f for finger f), 0 when not held.
    pub fn held_by(&self) -> u8 {
        match self.motion {
            Motion::Held(h) => h.fingers,
            _ => 0,
        }
    }

    /// Whether the thread of its socket still holds it.
    pub fn in_socket(&self) -> bool {
        self.socket.as_ref().is_some_and(|s| s.engaged)
    }

    /// Height of its top above its frame origin (m).
    pub fn height(&self) -> f64 {
        self.solids.iter().map(Solid::top_z).fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::geometry::{ShapeSpec, tilt_deg};

    #[test]
    fn lid_is_a_disc_with_a_knob_on_top() {
        let lid = ObjectKind::Lid {
            radius: 0.05,
            thickness: 0.01,
            knob_radius: 0.01,
            knob_height: 0.03,
        };
        let s = lid.solids();
        assert_eq!(s.len(), 2);
        assert!((s[1].top_z() - 0.04).abs() < 1e-12);
        assert!(matches!(s[1].spec, ShapeSpec::Cylinder { radius, .. } if radius == 0.01));
    }

    #[test]
    fn unscrewing_turns_counter_clockwise_and_rises() {
        let socket = Socket {
            seated: Isometry3::translation(0.5, 0.0, 0.13),
            free_after_deg: 720.0,
            thread_pitch_m: 0.0036,
            unscrewed_deg: 0.0,
            engaged: true,
            solid: Solid::cylinder_z(0.02, -0.03, 0.0),
        };
        let p = socket.pose_at(90.0);
        assert!((p.translation.z - (0.13 + 0.0009)).abs() < 1e-12);
        // +90° about +z takes x onto y: counter-clockwise seen from above.
        let x = p.rotation * Vector3::x();
        assert!((x - Vector3::y()).norm() < 1e-12, "{x}");
        assert!(tilt_deg(&p) < 1e-9);
    }
}
