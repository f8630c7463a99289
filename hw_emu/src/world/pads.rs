//! Tactile pad images: how deep the environment presses into each taxel.
//!
//! For each of the 16×16 taxel centres a ray starts [`PAD_RANGE_M`] inside
//! the finger and runs out along the pad normal; where it first meets an
//! object, a socket or the table (a parry3d solid ray cast, so a start
//! inside a solid counts as meeting it at once) gives the local penetration
//! of that body's surface through the pad surface. A block's edge pressed
//! into a pad so gives a line of pressed taxels, a cylinder an elongated
//! patch, a corner a point, a face the whole overlap.

use super::World;
use super::geometry::{metres, mm, parry_point};
use super::hand::FINGERS;
use nalgebra::{Point3, Vector3};
use parry3d::bounding_volume::{Aabb, BoundingVolume};
use parry3d::query::Ray;

/// Taxels per pad side.
pub const PAD_TAXELS: usize = shm_layout::tactile::PAD_SIDE;
/// Taxel pitch (m).
pub const TAXEL_PITCH_M: f64 = 0.001;
/// Deepest penetration a taxel measures (m); deeper saturates.
pub const PAD_RANGE_M: f64 = 0.004;

/// Penetration depth (m) at each taxel, `[row][column]`.
pub type PadImage = [[f32; PAD_TAXELS]; PAD_TAXELS];

/// What finger pads see, copied from the world: each pad's pose and the
/// solids near it with their poses. Taking it is cheap (bounding boxes and
/// reference-counted shapes), rendering it is not (a ray per taxel), so the
/// tactile board takes it under the world's lock and renders outside.
#[derive(Clone, Default)]
pub struct PadScene {
    pads: [nalgebra::Isometry3<f64>; FINGERS],
    /// Per pad: (solid, its body's pose, whether it is the table).
    near: [Vec<(super::geometry::Solid, nalgebra::Isometry3<f64>, bool)>; FINGERS],
    table_centre: [f64; 2],
    table_size: [f64; 2],
}

impl std::fmt::Debug for PadScene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PadScene")
            .field("near", &self.near.each_ref().map(Vec::len))
            .finish_non_exhaustive()
    }
}

impl PadScene {
    /// Finger `f`'s pad image: penetration depth (m) at every taxel centre,
    /// `[row][column]`. All zeros for a finger number out of range.
    pub fn pressure_image(&self, f: usize) -> PadImage {
        let mut image = [[0.0; PAD_TAXELS]; PAD_TAXELS];
        if f >= FINGERS || self.near[f].is_empty() {
            return image;
        }
        for (r, row) in image.iter_mut().enumerate() {
            for (c, px) in row.iter_mut().enumerate() {
                *px = self.taxel_depth(f, r, c) as f32;
            }
        }
        image
    }

    fn over_table(&self, p: &Point3<f64>) -> bool {
        (p.x - self.table_centre[0]).abs() <= 0.5 * self.table_size[0]
            && (p.y - self.table_centre[1]).abs() <= 0.5 * self.table_size[1]
    }

    fn taxel_depth(&self, f: usize, r: usize, c: usize) -> f64 {
        let pad = self.pads[f];
        let centre = Point3::new(
            (c as f64 + 0.5) * TAXEL_PITCH_M,
            (r as f64 + 0.5) * TAXEL_PITCH_M,
            -PAD_RANGE_M,
        );
        let origin = parry_point(&(pad * centre));
        let dir = (pad.rotation * Vector3::z()).cast::<f32>();
        let ray = Ray::new(origin, dir);
        let mut first = f64::INFINITY;
        for (solid, body, is_table) in &self.near[f] {
            let pose = solid.parry_pose(body);
            if let Some(t) = solid.shape().cast_ray(&pose, &ray, mm(PAD_RANGE_M), true) {
                let t = metres(t);
                let at = pad * Point3::new(centre.x, centre.y, t - PAD_RANGE_M);
                if !is_table || self.over_table(&at) {
                    first = first.min(t);
                }
            }
        }
        if first.is_finite() {
            (PAD_RANGE_M - first).max(0.0)
        } else {
            0.0
        }
    }
}

impl World {
    /// The pads' view of the world now (see [`PadScene`]).
    pub fn pad_scene(&self) -> PadScene {
        PadScene {
            pads: core::array::from_fn(|f| self.pad_pose(f)),
            near: core::array::from_fn(|f| {
                self.colliders_near_pad(f)
                    .into_iter()
                    .map(|ci| {
                        let c = &self.colliders[ci];
                        (
                            self.collider_solid(c).clone(),
                            self.body_pose(c.body),
                            c.body == super::Body::Table,
                        )
                    })
                    .collect()
            }),
            table_centre: self.table.centre,
            table_size: self.table.size,
        }
    }

    /// Pose of finger `f`'s pad frame (base frame) at the last step.
    ///
    /// # Panics
    /// If `f >= 4`.
    pub fn pad_pose(&self, f: usize) -> nalgebra::Isometry3<f64> {
        let mount = &self.hand.pads[f];
        self.poses[mount.link] * mount.origin
    }

    /// Penetration depth (m) of the environment into finger `f`'s taxel
    /// (`r`, `c`) along the pad normal; 0 when nothing presses on it.
    pub fn pad_penetration(&self, f: usize, r: usize, c: usize) -> f64 {
        if f >= FINGERS || r >= PAD_TAXELS || c >= PAD_TAXELS {
            return 0.0;
        }
        f64::from(self.pad_scene().pressure_image(f)[r][c])
    }

    /// Finger `f`'s pad image: penetration depth (m) at every taxel centre,
    /// `[row][column]`. All zeros for a finger number out of range. (The
    /// [`PadScene`] of the world now, rendered.)
    pub fn pad_pressure_image(&self, f: usize) -> PadImage {
        if f >= FINGERS {
            return [[0.0; PAD_TAXELS]; PAD_TAXELS];
        }
        self.pad_scene().pressure_image(f)
    }

    /// Colliders whose bounding boxes reach the slab the taxel rays sweep.
    fn colliders_near_pad(&self, f: usize) -> Vec<usize> {
        let pad = self.pad_pose(f);
        let side = PAD_TAXELS as f64 * TAXEL_PITCH_M;
        let corners = [0.0, side].into_iter().flat_map(|x| {
            [0.0, side]
                .into_iter()
                .flat_map(move |y| [-PAD_RANGE_M, 0.0].map(|z| pad * Point3::new(x, y, z)))
        });
        let points: Vec<_> = corners.map(|p| parry_point(&p)).collect();
        let slab = Aabb::from_points(points.iter().copied());
        (0..self.colliders.len())
            .filter(|&ci| {
                let c = &self.colliders[ci];
                self.collider_solid(c)
                    .aabb(&self.body_pose(c.body))
                    .intersects(&slab)
            })
            .collect()
    }
}
