//! The mapper's collision check: for a configuration `q`, the first pair of
//! model links, or of a link and the known scene (table, boxes, cylinders),
//! that come closer than a clearance margin. The teleoperation mapper runs
//! it on every IK step it is about to take and holds instead of taking one
//! that collides, so it is built once and allocates nothing per check.
//!
//! Which pairs are checked, decided when the checker is built:
//! - link–link: every pair of collision shapes on different links, except
//!   links that are adjacent (one is the other's nearest ancestor that
//!   carries a shape, so a joint connects them) and pairs already within
//!   the margin at the zero pose or at any of
//!   [`CheckerOptions::reference_poses`] — touching there by construction
//!   (a knuckle block against the palm), they would hold every step. This
//!   is the allowed collision matrix; [`CheckerOptions::allowed_pairs`] adds
//!   pairs by link name (say, fingertips that may touch each other in a
//!   pinch);
//! - link–scene: every link that moves with a joint (the fixed base stands
//!   where the table was set up around it), except the links in
//!   [`CheckerOptions::scene_contact_links`]. Fingertips are meant to touch
//!   objects and the table in teleoperation (pinning, pushing, grasping),
//!   so by default the distal link of every finger (the nearest link with a
//!   shape above each `f{F}_tip`) may touch the scene and nothing else may:
//!   a proximal or middle phalanx, the palm or an arm link near the table
//!   or an object is a collision.
//!
//! Shapes are parry3d primitives queried in millimetres (parry's `f32`
//! tolerances are made for unit-sized shapes; as in the emulator's world,
//! centimetre shapes in metres would be off by tenths of a millimetre), with
//! an axis-aligned bounding-box test first. The table is a box (its top at
//! `top_height`, [`TABLE_THICKNESS_M`] thick) of its given extent, so the
//! arm may pass below its edge.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use parry3d::bounding_volume::{Aabb, BoundingVolume};
use parry3d::shape::SharedShape;
use serde::Deserialize;
use std::f64::consts::FRAC_PI_2;
use std::fmt;

use crate::fk::Frames;
use crate::model::Robot;
use crate::shape::Shape;

/// Parry lengths per metre: every parry shape, pose and query is in mm.
const PARRY_SCALE: f64 = 1000.0;

/// Thickness of the table slab below its top (m).
pub const TABLE_THICKNESS_M: f64 = 0.05;

/// Why a scene description or checker option is refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CollisionError {
    /// A scene item has a size or pose that is not finite, or a size ≤ 0.
    #[error("scene {item}: {key} must be {expected}, found {found}")]
    BadScene {
        /// `table` or `object "name"`.
        item: String,
        /// The offending value's key.
        key: &'static str,
        /// What it must be.
        expected: &'static str,
        /// What it was.
        found: String,
    },
    /// A scene object's name is empty, `table`, or an earlier object's.
    #[error("scene object #{index}: {message}")]
    BadName {
        /// Which object (0-based, as in [`SceneDesc::objects`]).
        index: usize,
        /// What is wrong with its name.
        message: String,
    },
    /// An option names a link the model does not have.
    #[error("collision check option {option}: the model has no link {link:?}")]
    UnknownLink {
        /// The option (`scene_contact_links`, `allowed_pairs`).
        option: &'static str,
        /// The name given.
        link: String,
    },
    /// A reference pose has the wrong number of joints.
    #[error("collision check reference pose #{index} has {found} joints; the model has {dof}")]
    BadPose {
        /// Which pose (0-based).
        index: usize,
        /// Its length.
        found: usize,
        /// The model's joint count.
        dof: usize,
    },
}

// ---------------------------------------------------------------- scene

/// The table in a scene description: a slab whose top is the plane objects
/// stand on. Every value is checked as it is read (finite, in range), so a
/// TOML reader reports a bad one at its line and column.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableDesc {
    /// Height of the top above `base_link` (m, within ±[`MAX_REACH_M`]).
    #[serde(deserialize_with = "de::coordinate")]
    pub top_height: f64,
    /// Extent along x and y (m, each above 0 up to [`MAX_SIZE_M`]).
    #[serde(deserialize_with = "de::size2")]
    pub size: [f64; 2],
    /// Centre of the top in x and y (m).
    #[serde(default = "default_centre", deserialize_with = "de::point2")]
    pub centre: [f64; 2],
}

fn default_centre() -> [f64; 2] {
    [0.5, 0.0]
}

/// The largest size a scene item may have along any axis (m).
pub const MAX_SIZE_M: f64 = 10.0;
/// How far from `base_link` a scene item may stand along any axis (m).
pub const MAX_REACH_M: f64 = 10.0;

/// One object in a scene description. Positions are of the bottom-face
/// centre (m, base frame), as in the emulator's world files and
/// `emu/world`; `yaw_deg` turns it about the vertical. A fixed obstacle of
/// a lab is one of these too: a wall or a shelf is a block (it may stand
/// below the table top, on the floor, or hang in the air: `position` is
/// where its bottom face is), a camera post an upright cylinder.
///
/// Read from TOML as a table with `kind = "block"` (`size`) or
/// `kind = "cylinder"` (`radius`, `height`), `name`, `position` and
/// optionally `yaw_deg`; each value is checked as it is read, a key the
/// kind does not take or one it lacks is refused by name.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(try_from = "de::RawObject")]
pub enum ObjectDesc {
    /// A box standing on one face.
    Block {
        /// Name, for reports.
        name: String,
        /// Edge lengths along its x, y, z (m).
        size: [f64; 3],
        /// Bottom-face centre (m).
        position: [f64; 3],
        /// Yaw (degrees).
        yaw_deg: f64,
    },
    /// An upright cylinder.
    Cylinder {
        /// Name, for reports.
        name: String,
        /// Radius (m).
        radius: f64,
        /// Height (m).
        height: f64,
        /// Bottom-face centre (m).
        position: [f64; 3],
        /// Yaw (degrees; a cylinder does not care).
        yaw_deg: f64,
    },
}

impl ObjectDesc {
    /// The object's name.
    pub fn name(&self) -> &str {
        match self {
            ObjectDesc::Block { name, .. } | ObjectDesc::Cylinder { name, .. } => name,
        }
    }
}

/// A scene as a manifest or a tool writes it (m, `base_link` frame: z up):
/// ```toml
/// [table]
/// top_height = 0.10
/// size = [0.9, 1.2]
/// centre = [0.55, 0.0]
/// [[objects]]
/// kind = "block"
/// name = "block"
/// size = [0.04, 0.04, 0.04]
/// position = [0.5, 0.1, 0.10]
/// ```
/// Object names are unique and none is `table` (the table's name in a
/// collision report): [`SceneDesc::check_names`].
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneDesc {
    /// The table, if there is one.
    #[serde(default)]
    pub table: Option<TableDesc>,
    /// The objects.
    #[serde(default)]
    pub objects: Vec<ObjectDesc>,
}

impl SceneDesc {
    /// Refuses an object name that is empty, `table`, or an earlier
    /// object's: reports name what they hit, so each must say one thing.
    pub fn check_names(&self) -> Result<(), CollisionError> {
        for (index, o) in self.objects.iter().enumerate() {
            let name = o.name();
            let why = if name.is_empty() {
                Some("an object needs a name".to_string())
            } else if name == "table" {
                Some("`table` is the table's name; give the object another".to_string())
            } else {
                self.objects[..index]
                    .iter()
                    .position(|p| p.name() == name)
                    .map(|first| format!("object #{first} already has the name {name:?}"))
            };
            if let Some(message) = why {
                return Err(CollisionError::BadName { index, message });
            }
        }
        Ok(())
    }
}

/// What the TOML reader of a scene checks as it reads.
mod de {
    use serde::{Deserialize, Deserializer};

    use super::{MAX_REACH_M, MAX_SIZE_M, ObjectDesc};

    fn check<E: serde::de::Error>(
        v: &[f64],
        ok: impl Fn(f64) -> bool,
        what: &str,
    ) -> Result<(), E> {
        if v.iter().all(|&x| x.is_finite() && ok(x)) {
            return Ok(());
        }
        let found = match v {
            [x] => format!("{x}"),
            _ => format!("{v:?}"),
        };
        Err(E::custom(format!("expected {what}, found {found}")))
    }

    fn size_ok(x: f64) -> bool {
        x > 0.0 && x <= MAX_SIZE_M
    }

    fn reach_ok(x: f64) -> bool {
        x.abs() <= MAX_REACH_M
    }

    pub(super) fn coordinate<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        let v = f64::deserialize(d)?;
        check(
            &[v],
            reach_ok,
            &format!("a height in metres within ±{MAX_REACH_M}"),
        )?;
        Ok(v)
    }

    pub(super) fn size2<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
        let v = <[f64; 2]>::deserialize(d)?;
        check(
            &v,
            size_ok,
            &format!("[x, y] in metres, each above 0 up to {MAX_SIZE_M}"),
        )?;
        Ok(v)
    }

    pub(super) fn point2<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
        let v = <[f64; 2]>::deserialize(d)?;
        check(
            &v,
            reach_ok,
            &format!("[x, y] in metres, each within ±{MAX_REACH_M}"),
        )?;
        Ok(v)
    }

    fn point3<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 3], D::Error> {
        let v = <[f64; 3]>::deserialize(d)?;
        check(
            &v,
            reach_ok,
            &format!("[x, y, z] in metres, each within ±{MAX_REACH_M}"),
        )?;
        Ok(v)
    }

    fn size3<'de, D: Deserializer<'de>>(d: D) -> Result<Option<[f64; 3]>, D::Error> {
        let v = <[f64; 3]>::deserialize(d)?;
        check(
            &v,
            size_ok,
            &format!("[x, y, z] in metres, each above 0 up to {MAX_SIZE_M}"),
        )?;
        Ok(Some(v))
    }

    fn length<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        let v = f64::deserialize(d)?;
        check(
            &[v],
            size_ok,
            &format!("a length in metres above 0 up to {MAX_SIZE_M}"),
        )?;
        Ok(Some(v))
    }

    fn yaw<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        let v = f64::deserialize(d)?;
        check(&[v], |x| x.abs() <= 360.0, "degrees within ±360")?;
        Ok(v)
    }

    /// The kinds of object.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
    #[serde(rename_all = "lowercase")]
    pub(super) enum Kind {
        Block,
        Cylinder,
    }

    /// An object as written, before its kind's keys are checked.
    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub(super) struct RawObject {
        kind: Kind,
        name: String,
        #[serde(default, deserialize_with = "size3")]
        size: Option<[f64; 3]>,
        #[serde(default, deserialize_with = "length")]
        radius: Option<f64>,
        #[serde(default, deserialize_with = "length")]
        height: Option<f64>,
        #[serde(deserialize_with = "point3")]
        position: [f64; 3],
        #[serde(default, deserialize_with = "yaw")]
        yaw_deg: f64,
    }

    impl TryFrom<RawObject> for ObjectDesc {
        type Error = String;

        fn try_from(o: RawObject) -> Result<Self, String> {
            let RawObject {
                kind,
                name,
                size,
                radius,
                height,
                position,
                yaw_deg,
            } = o;
            match (kind, size, radius, height) {
                (Kind::Block, Some(size), None, None) => Ok(ObjectDesc::Block {
                    name,
                    size,
                    position,
                    yaw_deg,
                }),
                (Kind::Block, None, _, _) => Err(format!(
                    "object {name:?}: a block needs `size` = [x, y, z] in metres"
                )),
                (Kind::Block, Some(_), _, _) => Err(format!(
                    "object {name:?}: a block takes `size`, not `radius` or `height` (those are a cylinder's)"
                )),
                (Kind::Cylinder, None, Some(radius), Some(height)) => Ok(ObjectDesc::Cylinder {
                    name,
                    radius,
                    height,
                    position,
                    yaw_deg,
                }),
                (Kind::Cylinder, Some(_), _, _) => Err(format!(
                    "object {name:?}: a cylinder takes `radius` and `height`, not `size` (a block's)"
                )),
                (Kind::Cylinder, None, _, _) => Err(format!(
                    "object {name:?}: a cylinder needs `radius` and `height` in metres"
                )),
            }
        }
    }
}

/// A solid of the scene or of the robot, ready for parry.
#[derive(Clone)]
struct Solid {
    shape: SharedShape,
    /// Pose of the parry shape in its body frame (m).
    origin: Isometry3<f64>,
}

impl fmt::Debug for Solid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Solid")
            .field("origin", &self.origin)
            .finish_non_exhaustive()
    }
}

impl Solid {
    fn from_shape(shape: &Shape, origin: Isometry3<f64>) -> Solid {
        match *shape {
            Shape::Box { half_extents: h } => Solid {
                shape: SharedShape::cuboid(mm(h.x), mm(h.y), mm(h.z)),
                origin,
            },
            Shape::Cylinder {
                radius,
                half_length,
            } => Solid {
                shape: SharedShape::cylinder(mm(half_length), mm(radius)),
                // parry's cylinder runs along y; turn y onto z.
                origin: origin * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2),
            },
            Shape::Sphere { radius } => Solid {
                shape: SharedShape::ball(mm(radius)),
                origin,
            },
        }
    }
}

/// One object of a [`Scene`].
#[derive(Debug, Clone)]
struct SceneItem {
    name: String,
    solid: Solid,
    /// Bounding box (parry units), computed when the item is added.
    aabb: Aabb,
    pose: parry3d::math::Isometry<f32>,
}

/// The known surroundings the robot must stay clear of: the table and
/// boxes and cylinders with poses (m, base frame).
#[derive(Debug, Clone, Default)]
pub struct Scene {
    items: Vec<SceneItem>,
}

impl Scene {
    /// An empty scene.
    pub fn new() -> Scene {
        Scene::default()
    }

    /// The scene a description gives, checked.
    pub fn from_desc(desc: &SceneDesc) -> Result<Scene, CollisionError> {
        desc.check_names()?;
        let mut scene = Scene::new();
        if let Some(t) = &desc.table {
            finite("table", "top_height", &[t.top_height], false)?;
            finite("table", "size", &t.size, true)?;
            finite("table", "centre", &t.centre, false)?;
            scene.add_table(t.top_height, t.centre, t.size);
        }
        for o in &desc.objects {
            match o {
                ObjectDesc::Block {
                    name,
                    size,
                    position,
                    yaw_deg,
                } => {
                    let item = format!("object {name:?}");
                    finite(&item, "size", size, true)?;
                    finite(&item, "position", position, false)?;
                    finite(&item, "yaw_deg", &[*yaw_deg], false)?;
                    let h = Vector3::new(size[0], size[1], size[2]) * 0.5;
                    scene.add_box(name, h, bottom_centred(position, *yaw_deg, h.z));
                }
                ObjectDesc::Cylinder {
                    name,
                    radius,
                    height,
                    position,
                    yaw_deg,
                } => {
                    let item = format!("object {name:?}");
                    finite(&item, "radius", &[*radius], true)?;
                    finite(&item, "height", &[*height], true)?;
                    finite(&item, "position", position, false)?;
                    finite(&item, "yaw_deg", &[*yaw_deg], false)?;
                    let pose = bottom_centred(position, *yaw_deg, 0.5 * height);
                    scene.add_cylinder(name, *radius, 0.5 * height, pose);
                }
            }
        }
        Ok(scene)
    }

    /// Adds the table: its top at `top_height` (m), centred at `centre`,
    /// `size` along x and y, [`TABLE_THICKNESS_M`] thick. Named `table`.
    pub fn add_table(&mut self, top_height: f64, centre: [f64; 2], size: [f64; 2]) {
        let h = Vector3::new(0.5 * size[0], 0.5 * size[1], 0.5 * TABLE_THICKNESS_M);
        let pose = Isometry3::translation(centre[0], centre[1], top_height - h.z);
        self.add_box("table", h, pose);
    }

    /// Adds a box of half extents `half_extents` (m) centred at `pose`.
    pub fn add_box(&mut self, name: &str, half_extents: Vector3<f64>, pose: Isometry3<f64>) {
        let solid = Solid::from_shape(&Shape::Box { half_extents }, Isometry3::identity());
        self.push(name, solid, &pose);
    }

    /// Adds a cylinder of `radius` whose axis is `pose`'s z, `half_length`
    /// either side of its origin (m).
    pub fn add_cylinder(
        &mut self,
        name: &str,
        radius: f64,
        half_length: f64,
        pose: Isometry3<f64>,
    ) {
        let shape = Shape::Cylinder {
            radius,
            half_length,
        };
        let solid = Solid::from_shape(&shape, Isometry3::identity());
        self.push(name, solid, &pose);
    }

    fn push(&mut self, name: &str, solid: Solid, pose: &Isometry3<f64>) {
        let pose = parry_iso(&(pose * solid.origin));
        let aabb = solid.shape.compute_aabb(&pose);
        self.items.push(SceneItem {
            name: name.to_string(),
            solid,
            aabb,
            pose,
        });
    }

    /// Removes every item (to refill the scene from a newer sample without
    /// reallocating names' storage for the list itself).
    pub fn clear(&mut self) {
        self.items.clear();
    }

    /// Adds every item of `other` (say, a lab's fixed obstacles to a scene
    /// refilled from a newer sample of what moves).
    pub fn extend_from(&mut self, other: &Scene) {
        self.items.extend(other.items.iter().cloned());
    }

    /// Number of items (the table counts as one).
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// Whether the scene has no items.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// The name of item `i`.
    ///
    /// # Panics
    /// If `i >= len()`.
    pub fn name(&self, i: usize) -> &str {
        &self.items[i].name
    }
}

/// The pose of a body centred `half_height` above a bottom-face centre.
fn bottom_centred(position: &[f64; 3], yaw_deg: f64, half_height: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(position[0], position[1], position[2] + half_height),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_deg.to_radians()),
    )
}

fn finite(item: &str, key: &'static str, v: &[f64], positive: bool) -> Result<(), CollisionError> {
    let ok = v.iter().all(|x| x.is_finite() && (!positive || *x > 0.0));
    if ok {
        return Ok(());
    }
    Err(CollisionError::BadScene {
        item: item.to_string(),
        key,
        expected: if positive { "finite and > 0" } else { "finite" },
        found: format!("{v:?}"),
    })
}

// ---------------------------------------------------------------- checker

/// How the checker is built.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckerOptions {
    /// Clearance (m): two solids closer than this count as colliding.
    pub margin_m: f64,
    /// Links that may touch the scene (by name). `None`: the distal link
    /// of every finger (see the module documentation).
    pub scene_contact_links: Option<Vec<String>>,
    /// Link pairs (by name) that may touch each other, besides the ones
    /// the checker allows itself.
    pub allowed_pairs: Vec<(String, String)>,
    /// Configurations (full `q`) in which every pair within the margin is
    /// allowed, as at the zero pose: the hand's rest pose, say.
    pub reference_poses: Vec<Vec<f64>>,
}

impl Default for CheckerOptions {
    fn default() -> Self {
        CheckerOptions {
            margin_m: 0.002,
            scene_contact_links: None,
            allowed_pairs: Vec::new(),
            reference_poses: Vec::new(),
        }
    }
}

/// What a link collides with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Obstacle {
    /// Another link of the model (index as in [`Robot::link_name`]).
    Link(usize),
    /// Item `i` of the scene ([`Scene::name`]).
    Scene(usize),
}

/// The first colliding pair found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Collision {
    /// The link (index as in [`Robot::link_name`]).
    pub link: usize,
    /// What it collides with.
    pub with: Obstacle,
    /// Signed distance between the two solids (m): negative when they
    /// penetrate, up to the margin when merely too close.
    pub distance_m: f64,
}

impl Collision {
    /// `"f0_middle–palm"`, `"palm–table"`: for a hold reason.
    pub fn describe(&self, robot: &Robot, scene: &Scene) -> String {
        let other = match self.with {
            Obstacle::Link(l) => robot.link_name(l),
            Obstacle::Scene(i) => scene.name(i),
        };
        format!("{}–{}", robot.link_name(self.link), other)
    }
}

/// One robot collision solid.
#[derive(Debug, Clone)]
struct LinkSolid {
    link: usize,
    solid: Solid,
    /// Checked against the scene.
    vs_scene: bool,
}

/// Answers, for a configuration, the first colliding pair (see the module
/// documentation for which pairs count).
#[derive(Debug, Clone)]
pub struct CollisionChecker {
    solids: Vec<LinkSolid>,
    /// Pairs of indices into `solids` that are checked.
    pairs: Vec<(usize, usize)>,
    margin_m: f64,
    frames: Frames,
    /// Scratch: each solid's parry pose and bounding box (margin included).
    poses: Vec<parry3d::math::Isometry<f32>>,
    aabbs: Vec<Aabb>,
}

impl CollisionChecker {
    /// A checker for `robot`'s collision shapes.
    pub fn new(robot: &Robot, options: &CheckerOptions) -> Result<Self, CollisionError> {
        let link_of = |option: &'static str, name: &str| {
            robot
                .link_index(name)
                .ok_or_else(|| CollisionError::UnknownLink {
                    option,
                    link: name.to_string(),
                })
        };
        let scene_ok: Vec<usize> = match &options.scene_contact_links {
            Some(names) => names
                .iter()
                .map(|n| link_of("scene_contact_links", n))
                .collect::<Result<_, _>>()?,
            None => (0..crate::FINGERS)
                .filter_map(|f| shaped_ancestor(robot, robot.tip_link(f)))
                .collect(),
        };
        let allowed: Vec<(usize, usize)> = options
            .allowed_pairs
            .iter()
            .map(|(a, b)| Ok((link_of("allowed_pairs", a)?, link_of("allowed_pairs", b)?)))
            .collect::<Result<_, CollisionError>>()?;
        let solids: Vec<LinkSolid> = robot
            .collision_shapes()
            .iter()
            .map(|s| LinkSolid {
                link: s.link,
                solid: Solid::from_shape(&s.shape, s.origin),
                vs_scene: moves(robot, s.link) && !scene_ok.contains(&s.link),
            })
            .collect();
        let n = solids.len();
        let mut checker = CollisionChecker {
            pairs: Vec::new(),
            margin_m: options.margin_m.max(0.0),
            frames: robot.new_frames(),
            poses: vec![parry3d::math::Isometry::identity(); n],
            aabbs: vec![Aabb::new_invalid(); n],
            solids,
        };
        let mut candidates = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                let (a, b) = (checker.solids[i].link, checker.solids[j].link);
                let adjacent = a == b
                    || shaped_ancestor_above(robot, a) == Some(b)
                    || shaped_ancestor_above(robot, b) == Some(a)
                    || (!moves(robot, a) && !moves(robot, b));
                let listed = allowed
                    .iter()
                    .any(|&(x, y)| (x, y) == (a, b) || (x, y) == (b, a));
                if !adjacent && !listed {
                    candidates.push((i, j));
                }
            }
        }
        let zero = vec![0.0; robot.dof()];
        let mut references = vec![zero];
        for (index, q) in options.reference_poses.iter().enumerate() {
            if q.len() != robot.dof() {
                return Err(CollisionError::BadPose {
                    index,
                    found: q.len(),
                    dof: robot.dof(),
                });
            }
            references.push(q.clone());
        }
        for q in &references {
            robot.forward_into(q, &mut checker.frames);
            checker.place_solids();
            candidates.retain(|&(i, j)| checker.pair_distance(i, j).is_none());
        }
        checker.pairs = candidates;
        Ok(checker)
    }

    /// The clearance margin (m).
    pub fn margin_m(&self) -> f64 {
        self.margin_m
    }

    /// Number of link–link pairs checked (the rest are allowed).
    pub fn checked_pairs(&self) -> usize {
        self.pairs.len()
    }

    /// Whether links `a` and `b` are checked against each other.
    pub fn checks_pair(&self, a: usize, b: usize) -> bool {
        self.pairs.iter().any(|&(i, j)| {
            let (x, y) = (self.solids[i].link, self.solids[j].link);
            (x, y) == (a, b) || (x, y) == (b, a)
        })
    }

    /// Whether link `link` is checked against the scene.
    pub fn checks_scene(&self, link: usize) -> bool {
        self.solids.iter().any(|s| s.link == link && s.vs_scene)
    }

    /// The first colliding pair at configuration `q` (full joint vector, as
    /// [`Robot::forward`] takes), link–link pairs first, or `None`.
    pub fn check(&mut self, robot: &Robot, q: &[f64], scene: &Scene) -> Option<Collision> {
        robot.forward_into(q, &mut self.frames);
        self.place_solids();
        self.first_collision(scene)
    }

    /// As [`CollisionChecker::check`], from link poses already computed
    /// (by [`Robot::forward_into`] on the same model).
    pub fn check_frames(&mut self, frames: &Frames, scene: &Scene) -> Option<Collision> {
        self.place_solids_at(Some(frames));
        self.first_collision(scene)
    }

    /// Places every robot solid at `frames` (or, with `None`, at the
    /// checker's own frames).
    fn place_solids_at(&mut self, frames: Option<&Frames>) {
        let loosen = mm(self.margin_m);
        let frames = frames.unwrap_or(&self.frames);
        for (k, s) in self.solids.iter().enumerate() {
            let pose = parry_iso(&(frames.link(s.link) * s.solid.origin));
            self.aabbs[k] = s.solid.shape.compute_aabb(&pose).loosened(loosen);
            self.poses[k] = pose;
        }
    }

    fn place_solids(&mut self) {
        self.place_solids_at(None);
    }

    /// Distance (m) of solids `i` and `j` if within the margin.
    fn pair_distance(&self, i: usize, j: usize) -> Option<f64> {
        if !self.aabbs[i].intersects(&self.aabbs[j]) {
            return None;
        }
        let c = parry3d::query::contact(
            &self.poses[i],
            self.solids[i].solid.shape.as_ref(),
            &self.poses[j],
            self.solids[j].solid.shape.as_ref(),
            mm(self.margin_m),
        )
        .ok()??;
        Some(f64::from(c.dist) / PARRY_SCALE)
    }

    /// Every colliding pair at configuration `q` into `out` (cleared
    /// first), in the order [`CollisionChecker::check`] looks: for showing
    /// all of them, not for the loop.
    pub fn check_all(&mut self, robot: &Robot, q: &[f64], scene: &Scene, out: &mut Vec<Collision>) {
        robot.forward_into(q, &mut self.frames);
        self.place_solids();
        out.clear();
        self.collisions(scene, |c| {
            out.push(c);
            true
        });
    }

    fn first_collision(&self, scene: &Scene) -> Option<Collision> {
        let mut first = None;
        self.collisions(scene, |c| {
            first = Some(c);
            false
        });
        first
    }

    /// Calls `found` with each colliding pair until it returns false.
    fn collisions(&self, scene: &Scene, mut found: impl FnMut(Collision) -> bool) {
        for &(i, j) in &self.pairs {
            if let Some(d) = self.pair_distance(i, j) {
                let c = Collision {
                    link: self.solids[i].link,
                    with: Obstacle::Link(self.solids[j].link),
                    distance_m: d,
                };
                if !found(c) {
                    return;
                }
            }
        }
        let margin = mm(self.margin_m);
        for (k, s) in self.solids.iter().enumerate().filter(|(_, s)| s.vs_scene) {
            for (t, item) in scene.items.iter().enumerate() {
                if !self.aabbs[k].intersects(&item.aabb) {
                    continue;
                }
                let hit = parry3d::query::contact(
                    &self.poses[k],
                    s.solid.shape.as_ref(),
                    &item.pose,
                    item.solid.shape.as_ref(),
                    margin,
                );
                if let Ok(Some(c)) = hit {
                    let c = Collision {
                        link: s.link,
                        with: Obstacle::Scene(t),
                        distance_m: f64::from(c.dist) / PARRY_SCALE,
                    };
                    if !found(c) {
                        return;
                    }
                }
            }
        }
    }
}

/// Whether `link` moves with some joint (the fixed base does not).
fn moves(robot: &Robot, link: usize) -> bool {
    let mut node = Some(link);
    while let Some(n) = node {
        if (0..robot.dof()).any(|j| robot.joint_link(j) == n) {
            return true;
        }
        node = robot.parent_link(n);
    }
    false
}

/// The nearest of `link` and its ancestors that carries a collision shape.
fn shaped_ancestor(robot: &Robot, link: usize) -> Option<usize> {
    let mut node = Some(link);
    while let Some(n) = node {
        if robot.collision_shapes().iter().any(|s| s.link == n) {
            return Some(n);
        }
        node = robot.parent_link(n);
    }
    None
}

/// The nearest strict ancestor of `link` that carries a collision shape:
/// the link a joint (through shapeless frames) connects it to.
fn shaped_ancestor_above(robot: &Robot, link: usize) -> Option<usize> {
    robot
        .parent_link(link)
        .and_then(|p| shaped_ancestor(robot, p))
}

fn mm(metres: f64) -> f32 {
    (metres * PARRY_SCALE) as f32
}

fn parry_iso(iso: &Isometry3<f64>) -> parry3d::math::Isometry<f32> {
    let mut p = iso.cast::<f32>();
    p.translation.vector = (iso.translation.vector * PARRY_SCALE).cast::<f32>();
    p
}
