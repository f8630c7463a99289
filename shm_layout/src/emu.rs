//! `emu/world` and `emu/control`: the emulated world's objects and outcome,
//! published by hw_emu, and fault-injection requests to the emulated devices
//! (only hw_emu listens; real hardware has no such service).

use iceoryx2::prelude::ZeroCopySend;

use crate::{FixedText, wire_enum};

/// Objects an emulated world can hold.
pub const MAX_OBJECTS: usize = 16;

/// One object of the emulated world.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
pub struct ObjectState {
    /// Name from the world file.
    pub name: FixedText<28>,
    /// Kind (`block`, `cylinder`, `pitcher`, `lid`, `bulb`).
    pub kind: FixedText<12>,
    /// Position in the arm base frame, m.
    pub position_m: [f64; 3],
    /// Orientation as roll, pitch, yaw, degrees.
    pub rpy_deg: [f64; 3],
    /// Fingers holding it: bit f = finger f.
    pub held_by: u8,
    /// 1 when it rests on the table.
    pub on_table: u8,
    /// 1 while a bulb is still in its socket.
    pub in_socket: u8,
    /// 1 once any robot link (finger, palm, arm) has touched it in the run.
    pub touched_by_robot: u8,
    /// The other objects it touches now: bit j = `objects[j]`.
    pub touching: u16,
    #[cfg_attr(feature = "serde", serde(skip))]
    pub _pad: [u8; 2],
    /// Unscrewing so far (bulbs), degrees.
    pub unscrewed_deg: f64,
    /// Largest tilt from upright seen during the run, degrees.
    pub max_tilt_deg: f64,
    /// Extent along its own x, y, z, m (a round object: diameter,
    /// diameter, height): with the pose, what a collision check needs.
    pub size_m: [f64; 3],
}
const _: () = assert!(core::mem::size_of::<ObjectState>() == 32 + 16 + 48 + 8 + 16 + 24);

/// `emu/world`: the world as hw_emu last stepped it.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dex.WorldState.v3")]
pub struct WorldState {
    /// World steps since start.
    pub step: u64,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// Table top height in the base frame, m.
    pub table_top_m: f64,
    /// Number of valid entries in `objects`.
    pub n_objects: u32,
    /// Robot links that have touched the table during the run (each link
    /// solid counted once; fingertips pressing on it count too).
    pub table_touches: u32,
    /// The table top's centre in x and y, base frame, m.
    pub table_centre_m: [f64; 2],
    /// The table top's extent along x and y, m.
    pub table_size_m: [f64; 2],
    /// The world file it was loaded from.
    pub world_file: FixedText<60>,
    /// The objects.
    pub objects: [ObjectState; MAX_OBJECTS],
    /// The robot's joints as the emulated devices last set them, rad: the
    /// arm's six (as the PUMA controller drives them), then finger f joint
    /// j at `ARM_JOINTS + 4f + j` (as the finger nodes drive them). This is
    /// where the robot really is, whatever its controllers report.
    pub joint_rad: [f64; ROBOT_JOINTS],
}
const _: () =
    assert!(core::mem::size_of::<WorldState>() == 64 + 64 + MAX_OBJECTS * 144 + ROBOT_JOINTS * 8);

/// Joints of the whole robot in [`WorldState::joint_rad`]: the arm's, then the hand's.
pub const ROBOT_JOINTS: usize = crate::ARM_JOINTS + crate::FINGERS * crate::JOINTS_PER_FINGER;

wire_enum! {
    /// A fault to inject into the emulated devices.
    pub enum EmuControlKind {
        /// Drop `value` (0..1) of the hand-bus frames at random.
        DropFraction = 0 => "drop_fraction",
        /// Finger node `finger` stops answering (value 1) or answers again (0).
        SilenceNode = 1 => "silence_node",
        /// Finger node `finger` reports fault bits `value` (0 clears).
        FaultNode = 2 => "fault_node",
        /// Push finger `finger` joint `joint` by `value` rad (a person moving a limp finger).
        PushJoint = 3 => "push_joint",
        /// Corrupt the next `value` hand-bus datagrams.
        CorruptDatagrams = 4 => "corrupt_datagrams",
        /// Block finger `finger` joint `joint` where it is (value 1: something
        /// in its way; its servo torque then loads the tendons) or free it (0).
        BlockJoint = 5 => "block_joint",
    }
}

/// `emu/control`: a fault-injection request.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dex.EmuControl.v1")]
pub struct EmuControl {
    /// Sender's id for the request.
    pub request_id: u64,
    /// [`EmuControlKind`] byte.
    pub kind: u8,
    /// Finger the request names.
    pub finger: u8,
    /// Joint the request names.
    pub joint: u8,
    #[cfg_attr(feature = "serde", serde(skip))]
    pub _pad: [u8; 5],
    /// The kind's value (see [`EmuControlKind`]).
    pub value: f64,
}
const _: () = assert!(core::mem::size_of::<EmuControl>() == 24);

wire_enum! {
    /// What an `emu/probe` record observed.
    pub enum EmuProbeKind {
        /// A host frame the finger nodes received: `tag` the CAN id, `data` its payload.
        CanRx = 0 => "can_rx",
        /// A command line the PUMA controller received: `t_ns` when its first
        /// byte arrived, `data` the line's first bytes.
        ArmLine = 1 => "arm_line",
        /// A real-time path status packet the PUMA controller sent: `tag` its sequence byte.
        AlterStatus = 2 => "alter_status",
        /// A correction packet the PUMA controller received: `t_ns` when its
        /// first byte arrived, `tag` its (echoed) sequence byte.
        AlterCorrection = 3 => "alter_correction",
        /// A scan the tactile board took and sent: `tag` its sequence number.
        TactileScan = 4 => "tactile_scan",
    }
}

/// Bytes of payload an `emu/probe` record keeps.
pub const PROBE_DATA: usize = 24;

/// `emu/probe`: what an emulated device received or sent, time-stamped by
/// the device itself ("on the bus"), for `dexctl latency`. Each device
/// thread of hw_emu publishes with its own `source` and a gap-free `seq`, so
/// a reader counts what it missed.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dex.EmuProbe.v1")]
pub struct EmuProbe {
    /// Records published by this `source` before this one.
    pub seq: u64,
    /// Monotonic time of the observation, ns ([`crate::monotonic_ns`]).
    pub t_ns: u64,
    /// CAN id, packet or scan sequence number (see [`EmuProbeKind`]).
    pub tag: u32,
    /// [`EmuProbeKind`] byte.
    pub kind: u8,
    /// Valid bytes in `data`.
    pub len: u8,
    /// The publishing device: 0 finger nodes, 1 PUMA controller, 2 tactile board.
    pub source: u8,
    #[cfg_attr(feature = "serde", serde(skip))]
    pub _pad: u8,
    /// Frame payload or the first bytes of a line.
    pub data: [u8; PROBE_DATA],
}
const _: () = assert!(core::mem::size_of::<EmuProbe>() == 48);
