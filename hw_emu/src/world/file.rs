//! World files (TOML) and their errors: the table, the contact parameters
//! and the objects with their initial poses.
//!
//! ```toml
//! [table]
//! top_height = 0.10          # m above base_link
//! size = [1.2, 1.0]          # m, extent along x and y
//! centre = [0.5, 0.0]        # m, optional (default [0.5, 0.0])
//!
//! [arm]                      # optional: where the arm starts in this world
//! start_deg = [0, 30, -150, 0, -30, 0]   # the six PUMA joints, degrees
//!
//! [hand]                     # optional: where the fingers start (default straight)
//! thumb = [0, -10, 0, 0]     # degrees, joints 0..3; also index, middle, ring
//!
//! [contact]                  # optional; defaults shown
//! stiffness = 2000.0         # N/m, finger and pad contacts
//! damping = 5.0              # N·s/m
//! grasp_force = 0.2          # N, least normal force that counts for a grasp
//! friction = 0.8             # finger–object friction (grip, pinning)
//! table_friction = 0.5       # object–table friction; default: none, see below
//! touch_distance = 0.001     # m: objects this close count as touching
//! gravity = 9.81             # m/s²
//!
//! [[object]]
//! name = "block"
//! kind = "block"             # block | cylinder | pitcher | bulb
//! size = [0.05, 0.05, 0.05]  # block: m
//! position = [0.5, 0.0]      # m; a third number gives the bottom's height,
//!                            # otherwise it stands on the table (or `on`)
//! yaw = 0.0                  # degrees, optional
//! mass = 0.1                 # kg
//! on = "other"               # optional: stands on an earlier object
//! friction = 0.5             # optional: this object's table friction
//! ```
//! A cylinder and a pitcher have `radius` and `height`; a pitcher may have a
//! `[object.lid]` table (`name`, `radius`, `thickness`, `knob_radius`,
//! `knob_height`, `mass`) that becomes an object of its own standing on it.
//! A bulb has `radius` (glass), `height`, optional `base_radius`, and a
//! `[object.socket]` table (`free_after_deg`, optional `height`, `radius`,
//! `thread_pitch`); the socket stands on the table under the bulb.
//! Defaults: lid radius the pitcher's + 5 mm, thickness 10 mm, knob 12 mm
//! radius × 30 mm, 0.1 kg, named `<pitcher>_lid`; bulb base radius 0.45 ×
//! the glass radius; socket 30 mm tall, radius the base's + 8 mm, thread
//! pitch 3.6 mm per turn. Every pose is of the object's bottom-face centre
//! (a bulb's: where it leaves the socket).
//!
//! Pushing and sliding ([`super::World`] step 2) are for the worlds that ask
//! for them: an object is pushed by the links, slid by pinning and pushed by
//! other objects only if it has a table friction, its own `friction` or the
//! `[contact]` `table_friction`. Without either (every world written before
//! pushing existed) it stays where it is unless held, as it always did, and
//! is an obstacle the pushed ones stop at.
//!
//! Errors name the file, the object (by number and name) or table, the key,
//! what was expected and what was found.

use super::objects::Object;
use std::path::Path;
use toml::{Table, Value};

mod object;

/// Why a world file could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// The file could not be read.
    #[error("{file}: cannot read the world file: {source}")]
    Io {
        /// The file.
        file: String,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The text is not TOML.
    #[error("{file}: not a valid TOML world file: {message}")]
    Syntax {
        /// The file.
        file: String,
        /// The parser's message, with line and column.
        message: String,
    },
    /// A key is missing or has a value of the wrong kind or range.
    #[error("{file}: {place}: key `{key}`: expected {expected}, found {found}")]
    Value {
        /// The file.
        file: String,
        /// Where: `[table]`, `object #2 "lid"`, …
        place: String,
        /// The key.
        key: String,
        /// What it must be.
        expected: String,
        /// What it was.
        found: String,
    },
    /// A key the format does not have (often a typo).
    #[error("{file}: {place}: unknown key `{key}`; expected one of: {known}")]
    UnknownKey {
        /// The file.
        file: String,
        /// Where.
        place: String,
        /// The key.
        key: String,
        /// The keys allowed there.
        known: String,
    },
}

/// The table: a horizontal slab whose top is the plane objects stand on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableSpec {
    /// Height of the top above base_link (m).
    pub top_height: f64,
    /// Extent along x and y (m).
    pub size: [f64; 2],
    /// Centre of the top in x and y (m).
    pub centre: [f64; 2],
}

/// Contact and motion parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactParams {
    /// Normal stiffness of every contact (N/m).
    pub stiffness: f64,
    /// Normal damping (N·s/m).
    pub damping: f64,
    /// Least normal force for a contact to take part in a grasp (N).
    pub grasp_force: f64,
    /// Friction coefficient between the fingers and an object: what a grip
    /// holds and what a fingertip pinning an object drags it with.
    pub friction: f64,
    /// Friction coefficient between an object and the table top: what
    /// resists pushing and sliding (an object's own `friction` overrides
    /// it). `None`: objects without their own are never pushed.
    pub table_friction: Option<f64>,
    /// Objects closer than this (m) count as touching in the outcome.
    pub touch_distance: f64,
    /// Gravity (m/s², downwards).
    pub gravity: f64,
}

impl Default for ContactParams {
    fn default() -> Self {
        ContactParams {
            stiffness: 2000.0,
            damping: 5.0,
            grasp_force: 0.2,
            friction: 0.8,
            table_friction: None,
            touch_distance: 0.001,
            gravity: 9.81,
        }
    }
}

/// A parsed world file: what [`super::World::new`] starts from.
#[derive(Debug, Clone)]
pub struct WorldSpec {
    /// The table.
    pub table: TableSpec,
    /// Contact parameters.
    pub contact: ContactParams,
    /// The objects in their initial state.
    pub objects: Vec<Object>,
    /// Where the arm starts in this world, if the file says (rad).
    pub arm_start: Option<[f64; 6]>,
    /// Where the fingers start, if the file says (rad, `[finger][joint]`).
    pub hand_start: Option<[[f64; 4]; 4]>,
}

impl WorldSpec {
    /// Reads and parses a world file.
    pub fn from_file(path: &Path) -> Result<Self, WorldError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| WorldError::Io {
            file: file.clone(),
            source,
        })?;
        Self::parse(&text, &file)
    }

    /// Parses world-file text; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, WorldError> {
        let root: Table = text
            .parse()
            .map_err(|e: toml::de::Error| WorldError::Syntax {
                file: file.to_string(),
                message: e.to_string(),
            })?;
        let p = Parser { file };
        p.keys(
            &root,
            "the file",
            &["table", "arm", "hand", "contact", "object"],
        )?;
        let arm_start = match p.sub(&root, "arm", "the file")? {
            None => None,
            Some(arm) => {
                p.keys(&arm, "[arm]", &["start_deg"])?;
                let what = "six joint angles (degrees)";
                let deg = p
                    .numbers(&arm, "start_deg", "[arm]", &[6], what)?
                    .ok_or_else(|| p.err("[arm]", "start_deg", what, "nothing".into()))?;
                Some(std::array::from_fn(|i| deg[i].to_radians()))
            }
        };
        let hand_start = match p.sub(&root, "hand", "the file")? {
            None => None,
            Some(hand) => {
                const FINGERS: [&str; 4] = ["thumb", "index", "middle", "ring"];
                p.keys(&hand, "[hand]", &FINGERS)?;
                let what = "four joint angles (degrees)";
                let mut q = [[0.0; 4]; 4];
                for (f, name) in FINGERS.iter().enumerate() {
                    if let Some(deg) = p.numbers(&hand, name, "[hand]", &[4], what)? {
                        q[f] = std::array::from_fn(|j| deg[j].to_radians());
                    }
                }
                Some(q)
            }
        };
        let table = p.table(p.sub(&root, "table", "the file")?.as_ref())?;
        let contact = match root.get("contact") {
            None => ContactParams::default(),
            Some(_) => p.contact(&p.sub(&root, "contact", "the file")?.unwrap_or_default())?,
        };
        let mut objects = Vec::new();
        match root.get("object") {
            None => {}
            Some(Value::Array(items)) => {
                for (i, item) in items.iter().enumerate() {
                    let place = format!("object #{}", i + 1);
                    let Value::Table(t) = item else {
                        return Err(p.value(&place, "object", "a table", item));
                    };
                    p.object(t, &place, &table, &mut objects)?;
                }
            }
            Some(v) => return Err(p.value("the file", "object", "an array [[object]]", v)),
        }
        Ok(WorldSpec {
            table,
            contact,
            objects,
            arm_start,
            hand_start,
        })
    }
}

struct Parser<'a> {
    file: &'a str,
}

fn describe(v: &Value) -> String {
    match v {
        Value::String(s) => format!("the string {s:?}"),
        Value::Table(_) => "a table".into(),
        Value::Array(a) => format!("an array of {}", a.len()),
        other => format!("{} {other}", other.type_str()),
    }
}

impl Parser<'_> {
    fn value(&self, place: &str, key: &str, expected: &str, found: &Value) -> WorldError {
        self.err(place, key, expected, describe(found))
    }

    fn err(&self, place: &str, key: &str, expected: &str, found: String) -> WorldError {
        WorldError::Value {
            file: self.file.into(),
            place: place.into(),
            key: key.into(),
            expected: expected.into(),
            found,
        }
    }

    fn keys(&self, t: &Table, place: &str, known: &[&str]) -> Result<(), WorldError> {
        match t.keys().find(|k| !known.contains(&k.as_str())) {
            None => Ok(()),
            Some(key) => Err(WorldError::UnknownKey {
                file: self.file.into(),
                place: place.into(),
                key: key.clone(),
                known: known.join(", "),
            }),
        }
    }

    fn sub(&self, t: &Table, key: &str, place: &str) -> Result<Option<Table>, WorldError> {
        match t.get(key) {
            None => Ok(None),
            Some(Value::Table(s)) => Ok(Some(s.clone())),
            Some(v) => Err(self.value(place, key, "a table", v)),
        }
    }

    fn num(&self, t: &Table, key: &str, place: &str) -> Result<Option<f64>, WorldError> {
        match t.get(key) {
            None => Ok(None),
            Some(Value::Float(x)) => Ok(Some(*x)),
            Some(Value::Integer(i)) => Ok(Some(*i as f64)),
            Some(v) => Err(self.value(place, key, "a number", v)),
        }
    }

    /// A number that must be present and positive.
    fn positive(&self, t: &Table, key: &str, place: &str, unit: &str) -> Result<f64, WorldError> {
        let expected = format!("a positive number ({unit})");
        match self.num(t, key, place)? {
            Some(x) if x > 0.0 && x.is_finite() => Ok(x),
            Some(x) => Err(self.err(place, key, &expected, x.to_string())),
            None => Err(self.err(place, key, &expected, "nothing".into())),
        }
    }

    fn positive_or(
        &self,
        t: &Table,
        key: &str,
        place: &str,
        unit: &str,
        default: f64,
    ) -> Result<f64, WorldError> {
        match t.get(key) {
            None => Ok(default),
            Some(_) => self.positive(t, key, place, unit),
        }
    }

    fn numbers(
        &self,
        t: &Table,
        key: &str,
        place: &str,
        lens: &[usize],
        what: &str,
    ) -> Result<Option<Vec<f64>>, WorldError> {
        let Some(v) = t.get(key) else { return Ok(None) };
        let bad = || self.value(place, key, what, v);
        let Value::Array(items) = v else {
            return Err(bad());
        };
        if !lens.contains(&items.len()) {
            return Err(bad());
        }
        items
            .iter()
            .map(|x| match x {
                Value::Float(f) => Ok(*f),
                Value::Integer(i) => Ok(*i as f64),
                _ => Err(bad()),
            })
            .collect::<Result<Vec<_>, _>>()
            .map(Some)
    }

    fn table(&self, t: Option<&Table>) -> Result<TableSpec, WorldError> {
        let place = "[table]";
        let Some(t) = t else {
            return Err(self.err("the file", "table", "a [table] section", "nothing".into()));
        };
        self.keys(t, place, &["top_height", "size", "centre"])?;
        let top_height = match self.num(t, "top_height", place)? {
            Some(h) if h.is_finite() => h,
            _ => return Err(self.err(place, "top_height", "a number (m)", "nothing".into())),
        };
        let size = self
            .numbers(t, "size", place, &[2], "[x, y] (m)")?
            .ok_or_else(|| self.err(place, "size", "[x, y] (m)", "nothing".into()))?;
        if size.iter().any(|s| *s <= 0.0) {
            return Err(self.err(place, "size", "positive extents (m)", format!("{size:?}")));
        }
        let centre = self
            .numbers(t, "centre", place, &[2], "[x, y] (m)")?
            .unwrap_or(vec![0.5, 0.0]);
        Ok(TableSpec {
            top_height,
            size: [size[0], size[1]],
            centre: [centre[0], centre[1]],
        })
    }

    fn contact(&self, t: &Table) -> Result<ContactParams, WorldError> {
        let place = "[contact]";
        self.keys(
            t,
            place,
            &[
                "stiffness",
                "damping",
                "grasp_force",
                "friction",
                "table_friction",
                "touch_distance",
                "gravity",
            ],
        )?;
        let d = ContactParams::default();
        let non_negative = |key: &str, default: f64| -> Result<f64, WorldError> {
            match self.num(t, key, place)? {
                None => Ok(default),
                Some(x) if x >= 0.0 && x.is_finite() => Ok(x),
                Some(x) => Err(self.err(place, key, "a number ≥ 0", x.to_string())),
            }
        };
        Ok(ContactParams {
            stiffness: self.positive_or(t, "stiffness", place, "N/m", d.stiffness)?,
            damping: non_negative("damping", d.damping)?,
            grasp_force: non_negative("grasp_force", d.grasp_force)?,
            friction: non_negative("friction", d.friction)?,
            table_friction: match t.get("table_friction") {
                None => d.table_friction,
                Some(_) => Some(non_negative("table_friction", 0.0)?),
            },
            touch_distance: non_negative("touch_distance", d.touch_distance)?,
            gravity: non_negative("gravity", d.gravity)?,
        })
    }
}
