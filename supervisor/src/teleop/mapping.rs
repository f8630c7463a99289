//! Touch positions → fingertip targets: metres in `base_link`, z = the
//! region's height (plus the finger's anchoring offset), in a control region
//! on the workspace plane.
//!
//! **The region.** The whole surface maps onto a rectangle of
//! `region_size_m` × `scale` centred on `origin` (default: the hand's start
//! pose) at height `z` (a plane parallel to the table). At `yaw_deg = 0` the
//! surface's top points along base +x (away from the arm's base) and its
//! right along base −y, as for an operator standing behind the robot;
//! `yaw_rad` turns the surface about z (the mapper takes it from the start
//! pose by default, [`super::config::TeleopConfig::mapping_for`]: the
//! surface's top along the hand's thumb → fingers direction).
//!
//! **Clutch-aware anchoring.** Each finger has an offset (x, y and height)
//! added to its mapped position. When a finger goes down and it has a held
//! target (its target when it last lifted, or when the clutch opened, or —
//! with [`Placement::start_targets`], the mapper's default — where its
//! fingertip stands at the start), the offset is set so that its target
//! starts exactly there: placing a finger, and re-anchoring after the clutch
//! (or after a re-identified lift), never makes a target jump. A finger
//! that never had a target takes the mean offset of the fingers touching,
//! so it lands in the same shifted frame. Without start targets the first
//! touches of a session map absolutely into the region.
//!
//! **Edge scrolling.** A finger that stays within `margin` (normalized) of
//! an edge longer than `scroll_dwell_s` moves the region at
//! `scroll_speed_m_s` in the direction of that finger's last non-zero
//! velocity, until it leaves the margin or lifts; the targets of every
//! touching finger move with the region. With several fingers lingering the
//! region moves along the mean of their directions, still at that speed.
//!
//! **Tilt for height** ([`super::tilt`]): outside the dead zone the height
//! moves at the tilt speed, clamped to the table surface + `height_min_m` ..
//! + `height_max_m`; an attitude older than `stale_s` reads as level.
//!
//! While the clutch is open nothing moves: the robot holds. Pure: time is
//! the `now_ns` argument of [`TouchMapping::step`].

use super::registration::{FINGER_COUNT, Finger, RegEvent, Registration, Touch, secs_to_ns};
use super::tilt::{TiltFilter, TiltParams};
use super::tuio::Attitude;

/// The mapping's numbers (manifest keys of the same names).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MappingParams {
    /// Workspace rectangle the whole surface covers at scale 1, m
    /// (along the surface's width, along its height).
    pub region_size_m: [f64; 2],
    /// Multiplies `region_size_m` (below 1: finer motion).
    pub scale: f64,
    /// Surface orientation about base z, rad.
    pub yaw_rad: f64,
    /// Edge band of the surface for scrolling, normalized units.
    pub margin: f32,
    /// How long a finger lingers in the margin before scrolling, s.
    pub scroll_dwell_s: f64,
    /// Region scrolling speed, m/s.
    pub scroll_speed_m_s: f64,
    pub tilt: TiltParams,
    /// Height range above the table surface, m.
    pub height_min_m: f64,
    pub height_max_m: f64,
    /// An attitude older than this is ignored, s.
    pub stale_s: f64,
}

impl Default for MappingParams {
    fn default() -> Self {
        Self {
            region_size_m: [0.30, 0.20],
            scale: 1.0,
            yaw_rad: 0.0,
            margin: 0.05,
            scroll_dwell_s: 0.5,
            scroll_speed_m_s: 0.05,
            tilt: TiltParams::default(),
            height_min_m: 0.0,
            height_max_m: 0.25,
            stale_s: 0.1,
        }
    }
}

/// Where the region starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// Region centre on the workspace plane, base_link x, y, m.
    pub origin_xy_m: [f64; 2],
    /// The table surface, base_link z, m.
    pub table_z_m: f64,
    /// Initial height above the table, m (clamped to the height range).
    pub height_m: f64,
    /// Where each finger's target starts (base_link, m): its first touch is
    /// anchored there instead of mapping absolutely (the fingertips of the
    /// start pose, so placing fingers never moves the hand).
    pub start_targets: Option<[[f64; 3]; FINGER_COUNT]>,
}

/// One cycle's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Targets {
    /// Targets of the touching fingers, base_link m, by [`Finger::index`].
    pub active: [Option<[f64; 3]>; FINGER_COUNT],
    /// Last targets of the lifted fingers (what the robot holds when the
    /// clutch is open).
    pub held: [Option<[f64; 3]>; FINGER_COUNT],
    /// No finger touches: hold.
    pub clutch_open: bool,
    /// Region centre, base_link x, y, m.
    pub origin_xy_m: [f64; 2],
    /// Height of the region's plane, base_link z, m.
    pub z_m: f64,
    /// Unit direction the region scrolls in this cycle (base_link x, y).
    pub scrolling: Option<[f64; 2]>,
    /// Filtered device pitch, degrees, if an attitude is fresh.
    pub pitch_deg: Option<f64>,
    /// −1, 0 or +1: the vertical motion tilt asked for.
    pub vertical: i8,
}

/// The mapping state.
#[derive(Debug, Clone)]
pub struct TouchMapping {
    params: MappingParams,
    origin: [f64; 2],
    table_z: f64,
    height: f64,
    offsets: [[f64; 3]; FINGER_COUNT],
    anchored: [bool; FINGER_COUNT],
    last_target: [Option<[f64; 3]>; FINGER_COUNT],
    held: [Option<[f64; 3]>; FINGER_COUNT],
    /// Since when each finger has been in the margin, ns.
    margin_since: [Option<u64>; FINGER_COUNT],
    tilt: TiltFilter,
    last_step_ns: Option<u64>,
}

impl TouchMapping {
    /// The surface's orientation about base z in use (rad): the manifest's
    /// `yaw_deg`, or the one taken from the start pose.
    pub fn yaw_rad(&self) -> f64 {
        self.params.yaw_rad
    }

    pub fn new(params: MappingParams, placement: Placement) -> Self {
        let mut m = Self {
            params,
            origin: placement.origin_xy_m,
            table_z: placement.table_z_m,
            height: 0.0,
            offsets: [[0.0; 3]; FINGER_COUNT],
            anchored: [false; FINGER_COUNT],
            last_target: [None; FINGER_COUNT],
            held: placement
                .start_targets
                .map_or([None; FINGER_COUNT], |t| t.map(Some)),
            margin_since: [None; FINGER_COUNT],
            tilt: TiltFilter::default(),
            last_step_ns: None,
        };
        m.height = m.clamp_height(placement.table_z_m + placement.height_m);
        m
    }

    fn clamp_height(&self, z: f64) -> f64 {
        let p = &self.params;
        z.clamp(self.table_z + p.height_min_m, self.table_z + p.height_max_m)
    }

    /// A surface displacement (normalized units, y down) as base_link metres.
    fn surface_to_base(&self, dx: f64, dy: f64) -> [f64; 2] {
        let p = &self.params;
        let right = dx * p.region_size_m[0] * p.scale;
        let up = -dy * p.region_size_m[1] * p.scale;
        // yaw 0: up → +x, right → −y.
        let (bx, by) = (up, -right);
        let (s, c) = p.yaw_rad.sin_cos();
        [c * bx - s * by, s * bx + c * by]
    }

    /// Where a touch maps without its offset.
    fn map(&self, t: &Touch) -> [f64; 2] {
        let d = self.surface_to_base(f64::from(t.x) - 0.5, f64::from(t.y) - 0.5);
        [self.origin[0] + d[0], self.origin[1] + d[1]]
    }

    /// One cycle: call after every applied frame (with the registration
    /// events it produced) and on every tick (with none). `attitude` is the
    /// decoder's latest; a sample seen before is not filtered again.
    pub fn step(
        &mut self,
        reg: &Registration,
        events: &[RegEvent],
        attitude: Option<Attitude>,
        now_ns: u64,
    ) -> Targets {
        let prev = self.last_step_ns.unwrap_or(now_ns).min(now_ns);
        self.last_step_ns = Some(now_ns);
        self.tilt.update(attitude, self.params.tilt.alpha);
        for ev in events {
            match *ev {
                RegEvent::Down { finger, .. } => self.anchor(reg, finger),
                RegEvent::Up { finger } => {
                    let i = finger.index();
                    self.held[i] = self.last_target[i].take();
                    self.margin_since[i] = None;
                }
                RegEvent::ClutchClosed | RegEvent::ClutchOpened => {}
            }
        }
        let dt = (now_ns - prev) as f64 * 1e-9;
        let mut scrolling = None;
        let mut vertical = 0;
        let fresh = self
            .tilt
            .last_received_ns()
            .is_some_and(|t| now_ns.saturating_sub(t) <= secs_to_ns(self.params.stale_s));
        if !reg.clutch_open() {
            scrolling = self.scroll(reg, prev, now_ns);
            if fresh {
                vertical = self.tilt.vertical(self.params.tilt.dead_zone_deg);
            }
            let dz = f64::from(vertical) * self.params.tilt.speed_m_s * dt;
            self.height = self.clamp_height(self.height + dz);
        }
        let mut active = [None; FINGER_COUNT];
        for t in reg.touching() {
            let i = t.finger.index();
            let xy = self.map(t);
            let target = [
                xy[0] + self.offsets[i][0],
                xy[1] + self.offsets[i][1],
                self.clamp_height(self.height + self.offsets[i][2]),
            ];
            active[i] = Some(target);
            self.last_target[i] = Some(target);
        }
        Targets {
            active,
            held: self.held,
            clutch_open: reg.clutch_open(),
            origin_xy_m: self.origin,
            z_m: self.height,
            scrolling,
            pitch_deg: if fresh { self.tilt.pitch_deg() } else { None },
            vertical,
        }
    }

    /// Sets a finger's offset as it goes down (see the module doc).
    fn anchor(&mut self, reg: &Registration, finger: Finger) {
        let Some(t) = reg.touch(finger) else { return };
        let i = finger.index();
        self.margin_since[i] = None;
        self.offsets[i] = match self.held[i].take() {
            Some(h) => {
                let xy = self.map(t);
                [h[0] - xy[0], h[1] - xy[1], h[2] - self.height]
            }
            None => {
                let others: Vec<[f64; 3]> = reg
                    .touching()
                    .map(|o| o.finger.index())
                    .filter(|&j| j != i && self.anchored[j])
                    .map(|j| self.offsets[j])
                    .collect();
                if others.is_empty() {
                    [0.0; 3]
                } else {
                    let n = others.len() as f64;
                    let sum = others
                        .iter()
                        .fold([0.0; 3], |a, o| [a[0] + o[0], a[1] + o[1], a[2] + o[2]]);
                    sum.map(|v| v / n)
                }
            }
        };
        self.anchored[i] = true;
    }

    /// Moves the region for the fingers lingering in the margin; returns the
    /// direction it moved in.
    fn scroll(&mut self, reg: &Registration, prev: u64, now: u64) -> Option<[f64; 2]> {
        let p = self.params;
        let dwell = secs_to_ns(p.scroll_dwell_s);
        let mut dir = [0.0, 0.0];
        let mut lingering = 0u32;
        let mut scroll_ns = 0u64;
        for i in 0..FINGER_COUNT {
            let Some(t) = reg.touch(Finger::ALL[i]) else {
                self.margin_since[i] = None;
                continue;
            };
            let m = p.margin;
            let in_margin = t.x < m || t.x > 1.0 - m || t.y < m || t.y > 1.0 - m;
            if !in_margin {
                self.margin_since[i] = None;
                continue;
            }
            let since = *self.margin_since[i].get_or_insert(t.updated_ns);
            let start = since.saturating_add(dwell).max(prev);
            let Some([vx, vy]) = t.last_motion else {
                continue;
            };
            if now <= since.saturating_add(dwell) {
                continue;
            }
            let d = self.surface_to_base(f64::from(vx), f64::from(vy));
            let n = d[0].hypot(d[1]);
            if n > 0.0 {
                dir = [dir[0] + d[0] / n, dir[1] + d[1] / n];
                lingering += 1;
                scroll_ns = scroll_ns.max(now.saturating_sub(start));
            }
        }
        let n = dir[0].hypot(dir[1]);
        if lingering == 0 || n < 1e-9 {
            return None;
        }
        let unit = [dir[0] / n, dir[1] / n];
        let dist = p.scroll_speed_m_s * scroll_ns as f64 * 1e-9;
        self.origin = [
            self.origin[0] + unit[0] * dist,
            self.origin[1] + unit[1] * dist,
        ];
        Some(unit)
    }
}

#[cfg(test)]
#[path = "mapping_tests.rs"]
mod tests;
