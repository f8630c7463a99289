//! Solid shapes shared by the hand links, the objects and the fixtures, and
//! the bridge between the world's `f64` poses and parry3d's `f32` queries.
//!
//! Every contact, ray and shape cast in the world goes through parry3d; this
//! file only builds parry shapes from the three primitive kinds the robot
//! model and the world files use (box, cylinder along local z, sphere) and
//! converts poses, so no other file has to remember that parry's cylinders
//! run along y, or that parry works here in millimetres: its `f32` queries
//! use absolute tolerances made for shapes about a unit in size, and on
//! curved shapes a few centimetres across, in metres, its GJK-based ray
//! casts and contacts are off by tenths of a millimetre (more than a pad's
//! whole signal). In millimetres they are exact to well under a micrometre.

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use parry3d::bounding_volume::Aabb;
use parry3d::shape::SharedShape;
use std::f64::consts::FRAC_PI_2;
use std::fmt;

/// Parry lengths per metre: every parry shape, pose and result is in mm.
pub const PARRY_SCALE: f64 = 1000.0;

/// A primitive solid in its own frame (metres). Cylinders run along the
/// frame's z axis, centred on its origin, as in URDF.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ShapeSpec {
    /// A box with the given half extents along x, y, z (m).
    Box {
        /// Half extents (m).
        half_extents: Vector3<f64>,
    },
    /// A cylinder along z.
    Cylinder {
        /// Radius (m).
        radius: f64,
        /// Half of the length along z (m).
        half_length: f64,
    },
    /// A sphere.
    Sphere {
        /// Radius (m).
        radius: f64,
    },
    /// Everything below the frame's xy plane (the table top); its normal is
    /// the frame's +z.
    HalfSpace,
}

/// A contact between two solids, in metres and the base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Signed distance (m): negative when they penetrate.
    pub dist: f64,
    /// Deepest point of the first solid (m).
    pub point1: Point3<f64>,
    /// Unit normal out of the first solid, towards the second.
    pub normal1: Vector3<f64>,
}

/// The contact between solid `a` of a body at `pa` and solid `b` of a body
/// at `pb`, if they touch or penetrate. Half-spaces go first in the parry
/// call: parry 0.25 mis-measures (shape, half-space) penetrations.
pub fn contact(a: &Solid, pa: &Isometry3<f64>, b: &Solid, pb: &Isometry3<f64>) -> Option<Hit> {
    use parry3d::query::contact as parry_contact;
    if matches!(b.spec, ShapeSpec::HalfSpace) && !matches!(a.spec, ShapeSpec::HalfSpace) {
        let c = parry_contact(
            &b.parry_pose(pb),
            b.shape(),
            &a.parry_pose(pa),
            a.shape(),
            0.0,
        )
        .ok()??;
        return Some(Hit {
            dist: metres(c.dist),
            point1: point_metres(&c.point2),
            normal1: direction(&c.normal2),
        });
    }
    let c = parry_contact(
        &a.parry_pose(pa),
        a.shape(),
        &b.parry_pose(pb),
        b.shape(),
        0.0,
    )
    .ok()??;
    Some(Hit {
        dist: metres(c.dist),
        point1: point_metres(&c.point1),
        normal1: direction(&c.normal1),
    })
}

/// Whether solid `a` of a body at `pa` and solid `b` of a body at `pb`
/// are no further apart than `gap` (m), touching or penetrating.
pub fn within(a: &Solid, pa: &Isometry3<f64>, b: &Solid, pb: &Isometry3<f64>, gap: f64) -> bool {
    parry3d::query::contact(
        &a.parry_pose(pa),
        a.shape(),
        &b.parry_pose(pb),
        b.shape(),
        mm(gap.max(0.0)),
    )
    .ok()
    .flatten()
    .is_some()
}

/// A primitive solid placed in some body frame: what parry3d queries run on.
#[derive(Clone)]
pub struct Solid {
    /// The primitive, for reports and tests.
    pub spec: ShapeSpec,
    /// Pose of the primitive's frame in the body frame.
    pub origin: Isometry3<f64>,
    /// The parry shape (its own axis conventions folded into `parry_origin`).
    shape: SharedShape,
    /// Pose of the parry shape in the body frame.
    parry_origin: Isometry3<f64>,
}

impl fmt::Debug for Solid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Solid")
            .field("spec", &self.spec)
            .field("origin", &self.origin)
            .finish()
    }
}

impl Solid {
    /// A solid of the given kind at `origin` in its body frame.
    pub fn new(spec: ShapeSpec, origin: Isometry3<f64>) -> Self {
        let (shape, correction) = match spec {
            ShapeSpec::Box { half_extents: h } => (
                SharedShape::cuboid(mm(h.x), mm(h.y), mm(h.z)),
                Isometry3::identity(),
            ),
            ShapeSpec::Cylinder {
                radius,
                half_length,
            } => (
                SharedShape::cylinder(mm(half_length), mm(radius)),
                // parry's cylinder runs along y; turn y onto z.
                Isometry3::from_parts(
                    Default::default(),
                    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2),
                ),
            ),
            ShapeSpec::Sphere { radius } => (SharedShape::ball(mm(radius)), Isometry3::identity()),
            ShapeSpec::HalfSpace => (
                SharedShape::halfspace(parry3d::math::Vector::z_axis()),
                Isometry3::identity(),
            ),
        };
        Solid {
            spec,
            origin,
            shape,
            parry_origin: origin * correction,
        }
    }

    /// A box of half extents `h` centred at `centre` in the body frame.
    pub fn cuboid(h: Vector3<f64>, centre: Vector3<f64>) -> Self {
        Self::new(
            ShapeSpec::Box { half_extents: h },
            Isometry3::translation(centre.x, centre.y, centre.z),
        )
    }

    /// A cylinder along the body z axis, from `z0` to `z1` (m).
    pub fn cylinder_z(radius: f64, z0: f64, z1: f64) -> Self {
        Self::new(
            ShapeSpec::Cylinder {
                radius,
                half_length: 0.5 * (z1 - z0),
            },
            Isometry3::translation(0.0, 0.0, 0.5 * (z0 + z1)),
        )
    }

    /// A sphere of `radius` centred at height `z` on the body axis.
    pub fn sphere_z(radius: f64, z: f64) -> Self {
        Self::new(
            ShapeSpec::Sphere { radius },
            Isometry3::translation(0.0, 0.0, z),
        )
    }

    /// The parry shape.
    pub fn shape(&self) -> &dyn parry3d::shape::Shape {
        self.shape.as_ref()
    }

    /// The pose (parry units) of the parry shape when its body is at `body`.
    pub fn parry_pose(&self, body: &Isometry3<f64>) -> parry3d::math::Isometry<f32> {
        parry_iso(&(body * self.parry_origin))
    }

    /// World-space bounding box (parry units) when the body is at `body`.
    pub fn aabb(&self, body: &Isometry3<f64>) -> Aabb {
        self.shape.compute_aabb(&self.parry_pose(body))
    }

    /// Height of the solid's highest point above its body frame origin,
    /// along the body z axis (m); used to stack objects in world files.
    pub fn top_z(&self) -> f64 {
        let z = self.origin.translation.vector.z;
        match self.spec {
            ShapeSpec::Box { half_extents } => z + half_extents.z,
            ShapeSpec::Cylinder { half_length, .. } => z + half_length,
            ShapeSpec::Sphere { radius } => z + radius,
            ShapeSpec::HalfSpace => z,
        }
    }
}

/// A length (m) in parry units.
pub fn mm(metres: f64) -> f32 {
    (metres * PARRY_SCALE) as f32
}

/// A parry length in metres.
pub fn metres(parry: f32) -> f64 {
    f64::from(parry) / PARRY_SCALE
}

/// A pose (m) in parry units.
pub fn parry_iso(iso: &Isometry3<f64>) -> parry3d::math::Isometry<f32> {
    let mut p = iso.cast::<f32>();
    p.translation.vector = (iso.translation.vector * PARRY_SCALE).cast::<f32>();
    p
}

/// A point (m) in parry units.
pub fn parry_point(p: &Point3<f64>) -> parry3d::math::Point<f32> {
    (p * PARRY_SCALE).cast::<f32>()
}

/// A parry point in metres.
pub fn point_metres(p: &parry3d::math::Point<f32>) -> Point3<f64> {
    p.cast::<f64>() / PARRY_SCALE
}

/// A parry direction (unitless) as `f64`.
pub fn direction(v: &parry3d::math::Vector<f32>) -> Vector3<f64> {
    v.cast::<f64>()
}

/// Angle of the body z axis from the world vertical (degrees).
pub fn tilt_deg(pose: &Isometry3<f64>) -> f64 {
    let z = pose.rotation * Vector3::z();
    z.z.clamp(-1.0, 1.0).acos().to_degrees()
}

/// Roll, pitch, yaw (degrees; rotation = Rz(yaw) Ry(pitch) Rx(roll)).
pub fn rpy_deg(pose: &Isometry3<f64>) -> [f64; 3] {
    let (r, p, y) = pose.rotation.euler_angles();
    [r.to_degrees(), p.to_degrees(), y.to_degrees()]
}

/// The pose with its roll and pitch removed, keeping position and yaw.
pub fn upright(pose: &Isometry3<f64>) -> Isometry3<f64> {
    let (_, _, yaw) = pose.rotation.euler_angles();
    Isometry3::from_parts(
        pose.translation,
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cylinder_runs_along_body_z() {
        let c = Solid::cylinder_z(0.02, 0.0, 0.1);
        let aabb = c.aabb(&Isometry3::identity());
        assert!((metres(aabb.maxs.z) - 0.1).abs() < 1e-6, "{aabb:?}");
        assert!(metres(aabb.mins.z).abs() < 1e-6, "{aabb:?}");
        assert!((metres(aabb.maxs.x) - 0.02).abs() < 1e-6, "{aabb:?}");
        assert!((c.top_z() - 0.1).abs() < 1e-12);
    }

    #[test]
    fn contact_depth_comes_from_parry() {
        let a = Solid::cuboid(Vector3::new(0.01, 0.01, 0.01), Vector3::zeros());
        let b = Solid::sphere_z(0.01, 0.0);
        let c = contact(
            &a,
            &Isometry3::identity(),
            &b,
            &Isometry3::translation(0.0, 0.0, 0.019),
        );
        let d = c.map_or(1.0, |c| c.dist);
        assert!((d + 0.001).abs() < 1e-7, "depth {d}");
    }

    #[test]
    fn contact_with_a_cylinder_is_exact_to_a_micrometre() {
        // The case that is off by 5 mm when parry works in metres.
        let cyl = Solid::new(
            ShapeSpec::Cylinder {
                radius: 0.01,
                half_length: 0.015,
            },
            Isometry3::from_parts(
                Default::default(),
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -FRAC_PI_2),
            ),
        );
        let cube = Solid::cuboid(Vector3::new(0.005, 0.005, 0.005), Vector3::zeros());
        let at = Isometry3::translation(0.0, 0.0, -0.0145);
        let d = contact(&cube, &at, &cyl, &Isometry3::identity()).map_or(1.0, |c| c.dist);
        assert!((d + 0.0005).abs() < 1e-6, "depth {d}");
    }

    #[test]
    fn shallow_penetration_of_the_table_is_measured_either_way_round() {
        let table = Solid::new(ShapeSpec::HalfSpace, Isometry3::translation(0.0, 0.0, 0.1));
        let block = Solid::cuboid(Vector3::new(0.02, 0.02, 0.02), Vector3::new(0.0, 0.0, 0.02));
        let at = Isometry3::translation(0.5, 0.0, 0.1 - 0.0002);
        let a = contact(&block, &at, &table, &Isometry3::identity());
        let b = contact(&table, &Isometry3::identity(), &block, &at);
        assert!(
            a.is_some_and(|h| (h.dist + 0.0002).abs() < 1e-7 && h.normal1.z < -0.999),
            "{a:?}"
        );
        assert!(
            b.is_some_and(|h| (h.dist + 0.0002).abs() < 1e-7 && h.normal1.z > 0.999),
            "{b:?}"
        );
        assert!(
            a.is_some_and(|h| (h.point1.z - 0.0998).abs() < 1e-7),
            "{a:?}"
        );
    }

    #[test]
    fn upright_keeps_yaw_and_position() {
        let p = Isometry3::from_parts(
            nalgebra::Translation3::new(0.1, 0.2, 0.3),
            UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0),
        );
        let u = upright(&p);
        assert!(tilt_deg(&u) < 1e-9);
        assert!((rpy_deg(&u)[2] - 1.0f64.to_degrees()).abs() < 1e-9);
        assert_eq!(u.translation, p.translation);
        assert!(tilt_deg(&p) > 10.0);
    }
}
