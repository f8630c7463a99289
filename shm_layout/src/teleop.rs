//! `teleop/state`: what the teleoperation mapper (`dexctl teleop`) did in
//! its last cycle — the registered fingers and their targets, why the robot
//! holds, the control region and its edge-scroll margins, the IK's figures
//! and the input counters — published every mapper cycle, for consoles and
//! touch pages that show the operator what the mapper sees.

use iceoryx2::prelude::ZeroCopySend;

use crate::{FINGERS, FixedText, wire_enum};

wire_enum! {
    /// Why a mapper cycle did not move the robot.
    pub enum TeleopHold {
        /// It did not hold (it moved, or there was nothing to integrate yet).
        None = 0 => "none",
        /// The emergency-stop latch is set.
        EStop = 1 => "estop",
        /// No finger is down: the lift-and-replace clutch is open.
        Clutch = 2 => "clutch",
        /// Fingers are down but no TUIO frame came for the stale time.
        StaleInput = 3 => "stale_input",
        /// The whole-body IK held (singularity, joint limit, no descent).
        Ik = 4 => "ik",
        /// The step would collide; `hold_text` names the pair.
        Collision = 5 => "collision",
    }
}

/// Edge-scroll margin bits of [`TeleopState::margins`]: a touching finger
/// is in the band of that edge of the surface.
pub mod margin {
    /// The left edge (surface x < margin).
    pub const LEFT: u8 = 1 << 0;
    /// The right edge (x > 1 − margin).
    pub const RIGHT: u8 = 1 << 1;
    /// The top edge (y < margin; TUIO's y points down).
    pub const TOP: u8 = 1 << 2;
    /// The bottom edge (y > 1 − margin).
    pub const BOTTOM: u8 = 1 << 3;
}

/// One finger of the registration, by index (0 thumb, 1 index, 2 middle,
/// 3 ring: the order the operator places them in).
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
pub struct TeleopFinger {
    /// `thumb`, `index`, `middle`, `ring`.
    pub name: FixedText<12>,
    /// 1 while a touch is registered to this finger.
    pub down: u8,
    /// 1 while it is in an edge-scroll margin.
    pub in_margin: u8,
    #[cfg_attr(feature = "serde", serde(skip))]
    pub _pad: [u8; 2],
    /// TUIO session id of its touch (0 when up).
    pub session: i32,
    /// Touch position on the surface, normalized 0..1 (x right, y down);
    /// the last one while up.
    pub touch_xy: [f32; 2],
    /// 1 when `target_m` holds a target: the touch's while down, the one the
    /// robot holds after it lifted.
    pub has_target: u8,
    /// 1 when `residual_m` was computed this cycle (the IK ran with this
    /// finger's target).
    pub has_residual: u8,
    #[cfg_attr(feature = "serde", serde(skip))]
    pub _pad2: [u8; 6],
    /// Fingertip target, base_link x, y, z, m.
    pub target_m: [f64; 3],
    /// Distance of the fingertip from its target after the IK step, m.
    pub residual_m: f64,
}
const _: () = assert!(core::mem::size_of::<TeleopFinger>() == 16 + 4 + 4 + 8 + 8 + 24 + 8);

/// `teleop/state`: one mapper cycle.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dex.TeleopState.v2")]
pub struct TeleopState {
    /// Mapper cycles since the mapper started (1 for the first).
    pub cycle: u64,
    /// Monotonic time of the cycle, ns.
    pub time_ns: u64,
    /// The mapper's start instance (as in its heartbeat).
    pub epoch: u64,
    /// The four fingers.
    pub fingers: [TeleopFinger; FINGERS],
    /// [`TeleopHold`] byte.
    pub hold: u8,
    /// 1 when this cycle moved the commanded configuration.
    pub moved: u8,
    /// Margins a touching finger is in ([`margin`] bits).
    pub margins: u8,
    /// 1 while the region scrolls (a finger lingered in a margin past the dwell).
    pub scrolling: u8,
    /// 1 when the IK ran this cycle (`condition_number`, `manipulability` valid).
    pub has_ik: u8,
    #[cfg_attr(feature = "serde", serde(skip))]
    pub _pad: [u8; 1],
    /// Why it holds, as `dexctl teleop` says it (with the collision pair or
    /// the IK's reason); empty when it does not.
    pub hold_text: FixedText<90>,
    /// Width of the edge-scroll margin band, normalized surface units.
    pub margin_width: f32,
    /// The control region's centre, base_link x, y, m.
    pub region_origin_xy_m: [f64; 2],
    /// The region's size on the workspace plane (size × scale), m: along
    /// the surface's width, along its height.
    pub region_size_m: [f64; 2],
    /// The region plane's height, base_link z, m.
    pub region_z_m: f64,
    /// The region's yaw about base z, rad (0: the surface's top along +x).
    pub region_yaw_rad: f64,
    /// Unit direction the region scrolls in (base_link x, y); 0, 0 when not.
    pub scroll_dir_xy: [f64; 2],
    /// Condition number κ of the whole-body Jacobian at the step.
    pub condition_number: f64,
    /// Manipulability at the step.
    pub manipulability: f64,
    /// TUIO frames applied since start.
    pub frames: u64,
    /// Datagrams or messages dropped as bad since start.
    pub bad_packets: u64,
    /// `hand/command` and `arm/command` publishes that failed since start.
    pub publish_failures: u64,
    /// TUIO datagrams dropped unread since start: sent by another user's
    /// socket on loopback, or from an address `teleop.tuio_allow` lacks.
    pub stranger: u64,
}
const _: () = assert!(
    core::mem::size_of::<TeleopState>()
        == 24 + 4 * 72 + 6 + 94 + 4 + 16 + 16 + 8 + 8 + 16 + 16 + 24 + 8
);

impl Default for TeleopState {
    fn default() -> Self {
        Self {
            cycle: 0,
            time_ns: 0,
            epoch: 0,
            fingers: [TeleopFinger::default(); FINGERS],
            hold: TeleopHold::None.as_u8(),
            moved: 0,
            margins: 0,
            scrolling: 0,
            has_ik: 0,
            _pad: [0; 1],
            hold_text: FixedText::empty(),
            margin_width: 0.0,
            region_origin_xy_m: [0.0; 2],
            region_size_m: [0.0; 2],
            region_z_m: 0.0,
            region_yaw_rad: 0.0,
            scroll_dir_xy: [0.0; 2],
            condition_number: 0.0,
            manipulability: 0.0,
            frames: 0,
            bad_packets: 0,
            publish_failures: 0,
            stranger: 0,
        }
    }
}
