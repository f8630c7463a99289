//! The `[[object]]` entries of a world file: each object's kind and
//! dimensions, its initial pose and support, a pitcher's lid and a bulb's
//! socket, checked against the table they stand on.

use super::{Parser, TableSpec, WorldError};
use crate::world::geometry::Solid;
use crate::world::objects::{Motion, Object, ObjectKind, Socket, Support};
use nalgebra::{Isometry3, Vector3};
use toml::{Table, Value};

/// What `kind` may be.
const KINDS: &str = "block, cylinder, pitcher or bulb";
/// Keys every object has.
const COMMON: [&str; 7] = ["name", "kind", "position", "yaw", "mass", "on", "friction"];

impl Parser<'_> {
    /// Parses one `[[object]]` (and its lid) onto `out`.
    pub(super) fn object(
        &self,
        t: &Table,
        place: &str,
        table: &TableSpec,
        out: &mut Vec<Object>,
    ) -> Result<(), WorldError> {
        let name = self.name(t, place, out, None)?;
        let place = format!("{place} {name:?}");
        let place = place.as_str();
        let (kind, extra) = self.kind(t, place)?;
        let known: Vec<&str> = COMMON.iter().chain(extra).copied().collect();
        self.keys(t, place, &known)?;
        let mass_kg = self.positive(t, "mass", place, "kg")?;
        let table_friction = match self.num(t, "friction", place)? {
            None => None,
            Some(x) if x >= 0.0 && x.is_finite() => Some(x),
            Some(x) => return Err(self.err(place, "friction", "a number ≥ 0", x.to_string())),
        };
        let socket_table = self.sub(t, "socket", place)?;
        let socket_place = format!("{place} socket");
        let socket_height = match &socket_table {
            Some(s) => self.positive_or(s, "height", &socket_place, "m", 0.03)?,
            None if matches!(kind, ObjectKind::Bulb { .. }) => {
                let what = "a [object.socket] table";
                return Err(self.err(place, "socket", what, "nothing".into()));
            }
            None => 0.0,
        };
        let (pose, motion) = self.placement(t, place, table, out, socket_height)?;
        let socket = match (&kind, socket_table) {
            (ObjectKind::Bulb { base_radius, .. }, Some(s)) => {
                Some(self.socket(&s, &socket_place, pose, *base_radius, socket_height)?)
            }
            _ => None,
        };
        let lid = self.sub(t, "lid", place)?;
        let index = out.len();
        let mut object = new_object(name.clone(), kind, mass_kg, pose, motion, socket);
        object.table_friction = table_friction;
        out.push(object);
        if let (Some(lid), ObjectKind::Pitcher { radius, height }) = (lid, kind) {
            self.lid(
                &lid,
                &format!("{place} lid"),
                &name,
                index,
                radius,
                height,
                out,
            )?;
        }
        Ok(())
    }

    /// A `name` no earlier object has (`default` when it may be left out).
    fn name(
        &self,
        t: &Table,
        place: &str,
        out: &[Object],
        default: Option<String>,
    ) -> Result<String, WorldError> {
        let what = "a non-empty string";
        let name = match (t.get("name"), default) {
            (Some(Value::String(s)), _) if !s.is_empty() => s.clone(),
            (Some(v), _) => return Err(self.value(place, "name", what, v)),
            (None, Some(d)) => d,
            (None, None) => return Err(self.err(place, "name", what, "nothing".into())),
        };
        if out.iter().any(|o| o.name == name) {
            let what = "a name no other object has";
            return Err(self.err(place, "name", what, format!("{name:?} again")));
        }
        Ok(name)
    }

    /// The kind and its dimensions, with the keys that kind adds.
    fn kind(
        &self,
        t: &Table,
        place: &str,
    ) -> Result<(ObjectKind, &'static [&'static str]), WorldError> {
        let kind_name = match t.get("kind") {
            Some(Value::String(s)) => s.as_str(),
            Some(v) => return Err(self.value(place, "kind", KINDS, v)),
            None => return Err(self.err(place, "kind", KINDS, "nothing".into())),
        };
        match kind_name {
            "block" => {
                let what = "[x, y, z] (m)";
                let s = self
                    .numbers(t, "size", place, &[3], what)?
                    .ok_or_else(|| self.err(place, "size", what, "nothing".into()))?;
                if s.iter().any(|v| *v <= 0.0) {
                    let what = "positive edge lengths (m)";
                    return Err(self.err(place, "size", what, format!("{s:?}")));
                }
                let size = Vector3::new(s[0], s[1], s[2]);
                Ok((ObjectKind::Block { size }, &["size"]))
            }
            "cylinder" | "pitcher" => {
                let radius = self.positive(t, "radius", place, "m")?;
                let height = self.positive(t, "height", place, "m")?;
                if kind_name == "cylinder" {
                    Ok((
                        ObjectKind::Cylinder { radius, height },
                        &["radius", "height"],
                    ))
                } else {
                    let keys: &[&str] = &["radius", "height", "lid"];
                    Ok((ObjectKind::Pitcher { radius, height }, keys))
                }
            }
            "bulb" => {
                let radius = self.positive(t, "radius", place, "m")?;
                let height = self.positive(t, "height", place, "m")?;
                if height <= radius {
                    let what = "more than the radius (m)";
                    return Err(self.err(place, "height", what, height.to_string()));
                }
                let base_radius = self.positive_or(t, "base_radius", place, "m", 0.45 * radius)?;
                let kind = ObjectKind::Bulb {
                    radius,
                    height,
                    base_radius,
                };
                Ok((kind, &["radius", "height", "base_radius", "socket"]))
            }
            _ => Err(self.value(place, "kind", KINDS, &t["kind"])),
        }
    }

    /// The initial pose and how the object starts: standing on the table,
    /// its socket or the object named by `on`, or falling from a height.
    fn placement(
        &self,
        t: &Table,
        place: &str,
        table: &TableSpec,
        out: &[Object],
        socket_height: f64,
    ) -> Result<(Isometry3<f64>, Motion), WorldError> {
        let yaw = self.num(t, "yaw", place)?.unwrap_or(0.0);
        let what = "[x, y] or [x, y, z] (m)";
        let pos = self
            .numbers(t, "position", place, &[2, 3], what)?
            .ok_or_else(|| self.err(place, "position", what, "nothing".into()))?;
        let half = [0.5 * table.size[0], 0.5 * table.size[1]];
        if (pos[0] - table.centre[0]).abs() > half[0] || (pos[1] - table.centre[1]).abs() > half[1]
        {
            let what = "a point over the table";
            return Err(self.err(place, "position", what, format!("{pos:?}")));
        }
        let on = match t.get("on") {
            None => None,
            Some(Value::String(s)) => match out.iter().position(|o| &o.name == s) {
                Some(i) => Some(i),
                None => {
                    let what = "the name of an object listed before it";
                    return Err(self.err(place, "on", what, format!("{s:?}")));
                }
            },
            Some(v) => return Err(self.value(place, "on", "an object's name", v)),
        };
        let ground = match on {
            Some(i) => out[i].pose.translation.z + out[i].height(),
            None => table.top_height + socket_height,
        };
        let z = match pos.get(2) {
            Some(&z) if z < ground - 1e-6 => {
                let what = "a bottom height at or above what it stands on";
                return Err(self.err(
                    place,
                    "position",
                    what,
                    format!("z = {z} m below {ground} m"),
                ));
            }
            Some(&z) => z,
            None => ground,
        };
        let pose = Isometry3::new(
            Vector3::new(pos[0], pos[1], z),
            Vector3::z() * yaw.to_radians(),
        );
        let motion = match on {
            _ if z > ground + 1e-6 => Motion::Falling { exclude: None },
            Some(i) => Motion::Resting {
                on: Support::Object(i),
                relative: out[i].pose.inverse() * pose,
            },
            None => Motion::Resting {
                on: if socket_height > 0.0 {
                    Support::Socket
                } else {
                    Support::Table
                },
                relative: Isometry3::identity(),
            },
        };
        Ok((pose, motion))
    }

    /// A bulb's socket, standing on the table under the seated bulb.
    fn socket(
        &self,
        s: &Table,
        place: &str,
        seated: Isometry3<f64>,
        base_radius: f64,
        height: f64,
    ) -> Result<Socket, WorldError> {
        self.keys(
            s,
            place,
            &["free_after_deg", "height", "radius", "thread_pitch"],
        )?;
        let radius = self.positive_or(s, "radius", place, "m", base_radius + 0.008)?;
        Ok(Socket {
            seated,
            free_after_deg: self.positive(s, "free_after_deg", place, "degrees")?,
            thread_pitch_m: self.positive_or(s, "thread_pitch", place, "m", 0.0036)?,
            unscrewed_deg: 0.0,
            engaged: true,
            solid: Solid::cylinder_z(radius, -height, 0.0),
        })
    }

    /// A pitcher's lid: an object of its own, standing on pitcher `index`.
    fn lid(
        &self,
        lid: &Table,
        place: &str,
        pitcher: &str,
        index: usize,
        radius: f64,
        height: f64,
        out: &mut Vec<Object>,
    ) -> Result<(), WorldError> {
        let keys = [
            "name",
            "radius",
            "thickness",
            "knob_radius",
            "knob_height",
            "mass",
        ];
        self.keys(lid, place, &keys)?;
        let name = self.name(lid, place, out, Some(format!("{pitcher}_lid")))?;
        let kind = ObjectKind::Lid {
            radius: self.positive_or(lid, "radius", place, "m", radius + 0.005)?,
            thickness: self.positive_or(lid, "thickness", place, "m", 0.01)?,
            knob_radius: self.positive_or(lid, "knob_radius", place, "m", 0.012)?,
            knob_height: self.positive_or(lid, "knob_height", place, "m", 0.03)?,
        };
        let mass = self.positive_or(lid, "mass", place, "kg", 0.1)?;
        let relative = Isometry3::translation(0.0, 0.0, height);
        let motion = Motion::Resting {
            on: Support::Object(index),
            relative,
        };
        let pose = out[index].pose * relative;
        out.push(new_object(name, kind, mass, pose, motion, None));
        Ok(())
    }
}

fn new_object(
    name: String,
    kind: ObjectKind,
    mass_kg: f64,
    pose: Isometry3<f64>,
    motion: Motion,
    socket: Option<Socket>,
) -> Object {
    Object {
        name,
        kind,
        mass_kg,
        pose,
        velocity: Vector3::zeros(),
        motion,
        socket,
        max_tilt_deg: 0.0,
        table_friction: None,
        solids: kind.solids(),
    }
}
