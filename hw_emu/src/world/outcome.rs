//! The task outcome: where every object ended up, who holds it, whether it
//! stands on the table, which other objects it touches, how far a bulb was
//! unscrewed and how far anything was tilted, and every robot link that
//! touched something during the run — what a script's success is checked
//! against, printed by `dexctl world --json` or as a table for people.

use super::World;
use super::contact::Body;
use super::geometry::{rpy_deg, within};
use super::objects::{Motion, Support};
use serde::Serialize;
use std::fmt::Write as _;

/// One object's outcome.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectOutcome {
    /// Name from the world file.
    pub name: String,
    /// Kind (`block`, `cylinder`, `pitcher`, `lid`, `bulb`).
    pub kind: String,
    /// Extent along its own x, y, z (m; round objects: diameter, diameter,
    /// height).
    pub size_m: [f64; 3],
    /// Position of the bottom-face centre (m, base frame).
    pub position_m: [f64; 3],
    /// Roll, pitch, yaw (degrees; rotation Rz(yaw) Ry(pitch) Rx(roll)).
    pub rpy_deg: [f64; 3],
    /// Fingers holding it (0 thumb … 3 ring); empty when not held.
    pub held_by: Vec<usize>,
    /// At rest directly on the table top.
    pub on_table: bool,
    /// What it rests on: `table`, `socket`, `floor`, another object's name,
    /// `held` or `falling`.
    pub resting_on: String,
    /// Still held by its socket's thread (bulbs; false for the others).
    pub in_socket: bool,
    /// Counter-clockwise turning out of its socket so far (degrees).
    pub unscrewed_deg: f64,
    /// Largest tilt from the vertical seen during the run (degrees).
    pub max_tilt_deg: f64,
    /// The other objects it touches now (within the world's
    /// `touch_distance`), by name, in world-file order.
    pub touching: Vec<String>,
}

/// A robot link that touched something during the run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CollisionOutcome {
    /// The link's name in the model (`f1_distal`, `palm`, `puma_link3`).
    pub link: String,
    /// What it touched: `table`, an object's name, or `<bulb> socket`.
    pub with: String,
    /// World time of the first contact (s).
    pub first_s: f64,
    /// World time of the last contact (s).
    pub last_s: f64,
    /// Steps in contact.
    pub steps: u64,
    /// Deepest penetration (mm).
    pub max_depth_mm: f64,
}

/// Every object's outcome, in world-file order.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outcome {
    /// World time at the report (s).
    pub time_s: f64,
    /// The objects.
    pub objects: Vec<ObjectOutcome>,
    /// Every (robot link, body) pair that touched during the run, in the
    /// order of first contact: fingertips pinning or pushing an object show
    /// here too, so a task that must not touch something checks `with`.
    pub collisions: Vec<CollisionOutcome>,
}

impl Outcome {
    /// The object with this name.
    pub fn object(&self, name: &str) -> Option<&ObjectOutcome> {
        self.objects.iter().find(|o| o.name == name)
    }

    /// The collisions of robot links with the body named `with` (an object's
    /// name, `table`).
    pub fn collisions_with<'a>(
        &'a self,
        with: &'a str,
    ) -> impl Iterator<Item = &'a CollisionOutcome> + 'a {
        self.collisions.iter().filter(move |c| c.with == with)
    }

    /// A table for people, one object per line.
    pub fn report(&self) -> String {
        let mut s = format!("world at t = {:.3} s\n", self.time_s);
        let _ = writeln!(
            s,
            "{:<12} {:<8} {:>8} {:>8} {:>8} {:>7} {:>7} {:>7}  {:<10} {:>9} {:>8}",
            "object",
            "kind",
            "x mm",
            "y mm",
            "z mm",
            "roll",
            "pitch",
            "yaw",
            "state",
            "unscrew°",
            "tilt°max"
        );
        for o in &self.objects {
            let state = if o.held_by.is_empty() {
                format!("on {}", o.resting_on)
            } else {
                let f: Vec<String> = o.held_by.iter().map(|f| f.to_string()).collect();
                format!("held {}", f.join("+"))
            };
            let _ = writeln!(
                s,
                "{:<12} {:<8} {:>8.1} {:>8.1} {:>8.1} {:>7.1} {:>7.1} {:>7.1}  {:<10} {:>9.1} {:>8.1}",
                o.name,
                o.kind,
                o.position_m[0] * 1e3,
                o.position_m[1] * 1e3,
                o.position_m[2] * 1e3,
                o.rpy_deg[0],
                o.rpy_deg[1],
                o.rpy_deg[2],
                state,
                o.unscrewed_deg,
                o.max_tilt_deg
            );
        }
        for o in self.objects.iter().filter(|o| !o.touching.is_empty()) {
            let _ = writeln!(s, "{} touches {}", o.name, o.touching.join(", "));
        }
        for c in &self.collisions {
            let _ = writeln!(
                s,
                "{} touched {} ({:.3}–{:.3} s, {} steps, {:.1} mm deep)",
                c.link, c.with, c.first_s, c.last_s, c.steps, c.max_depth_mm
            );
        }
        s
    }
}

impl World {
    /// Where every object is now.
    pub fn outcome(&self) -> Outcome {
        let objects = self
            .objects
            .iter()
            .enumerate()
            .map(|(i, o)| {
                let t = o.pose.translation.vector;
                let resting_on = match o.motion {
                    Motion::Held(_) => "held".to_string(),
                    Motion::Falling { .. } => "falling".to_string(),
                    Motion::Resting { on, .. } => match on {
                        Support::Table => "table".to_string(),
                        Support::Socket => "socket".to_string(),
                        Support::Floor => "floor".to_string(),
                        Support::Object(j) => self.objects[j].name.clone(),
                    },
                };
                ObjectOutcome {
                    name: o.name.clone(),
                    kind: o.kind.name().to_string(),
                    size_m: o.kind.extent(),
                    position_m: [t.x, t.y, t.z],
                    rpy_deg: rpy_deg(&o.pose),
                    held_by: (0..4).filter(|f| o.held_by() & (1 << f) != 0).collect(),
                    on_table: matches!(
                        o.motion,
                        Motion::Resting {
                            on: Support::Table,
                            ..
                        }
                    ),
                    resting_on,
                    in_socket: o.in_socket(),
                    unscrewed_deg: o.socket.as_ref().map_or(0.0, |s| s.unscrewed_deg),
                    max_tilt_deg: o.max_tilt_deg,
                    touching: self.touching(i),
                }
            })
            .collect();
        let collisions = self
            .collisions
            .iter()
            .map(|c| CollisionOutcome {
                link: c.link.clone(),
                with: self.body_name(c.body),
                first_s: c.first_s,
                last_s: c.last_s,
                steps: c.steps,
                max_depth_mm: c.max_depth_m * 1e3,
            })
            .collect();
        Outcome {
            time_s: self.time_s,
            objects,
            collisions,
        }
    }

    /// The names of the objects that object `i` touches.
    fn touching(&self, i: usize) -> Vec<String> {
        let gap = self.params.touch_distance;
        let a = &self.objects[i];
        self.objects
            .iter()
            .enumerate()
            .filter(|&(j, b)| {
                j != i
                    && a.solids.iter().any(|sa| {
                        b.solids
                            .iter()
                            .any(|sb| within(sa, &a.pose, sb, &b.pose, gap))
                    })
            })
            .map(|(_, b)| b.name.clone())
            .collect()
    }

    /// A body's name in reports.
    fn body_name(&self, body: Body) -> String {
        match body {
            Body::Table => "table".to_string(),
            Body::Object(i) => self.objects[i].name.clone(),
            Body::Socket(i) => format!("{} socket", self.objects[i].name),
        }
    }

    /// [`World::outcome`] as a table for people.
    pub fn report(&self) -> String {
        self.outcome().report()
    }
}
