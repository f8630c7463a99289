//! `hand/state` and `hand/command`: the hand servo's published state and the
//! primitive requests it accepts.
//!
//! Every request carries a `request_id` (non-zero, unique per sender); the
//! servo echoes it in [`HandState::active`] when it accepts the request and,
//! with the outcome, in [`HandState::recent`] (a ring of the last
//! [`HAND_RECENT`] outcomes) when it ends, so no command is lost silently and
//! none is missed by a reader when several end close together.
//! [`HandState::epoch`] names the hand_ctl instance: a reader that sees it
//! change knows that a request pending before was lost in a restart.

use iceoryx2::prelude::ZeroCopySend;

use crate::ring::{OutcomeRing, RingEntry};
use crate::{FINGERS, FixedText, JOINTS_PER_FINGER, wire_enum};

/// Per-finger, per-joint values: `[finger][joint]`.
pub type FingerJoints = [[f64; JOINTS_PER_FINGER]; FINGERS];

wire_enum! {
    /// What a [`HandCommand`] asks for.
    pub enum HandCommandKind {
        /// Hold the measured position of every joint.
        Hold = 0 => "hold",
        /// GOTO MOVE: the desired position jumps to `target_rad` of the fingers in `finger_mask`.
        Goto = 1 => "goto",
        /// GOTO MOVE to the named pose `pose` (pose library) for every finger.
        GotoPose = 2 => "goto_pose",
        /// TRAJECTORY MOVE in joint space (minimum jerk over `duration_s`) to `target_rad`.
        TrajectoryJoint = 3 => "trajectory_joint",
        /// TRAJECTORY MOVE of the named pose `pose` over `duration_s`.
        TrajectoryPose = 4 => "trajectory_pose",
        /// TRAJECTORY MOVE of each fingertip in `finger_mask` along a straight line in the palm frame to `tip_m`.
        TrajectoryTip = 5 => "trajectory_tip",
        /// GUARDED MOVE: joint trajectory to `target_rad` that stops finger by finger on `contact`.
        Guarded = 6 => "guarded",
        /// GRASP WITH FORCE (docs/dial.md §7) with `joint_mask`, `tendon_mask`, `force_threshold_n`.
        Grasp = 7 => "grasp",
        /// LIMP: joints in `joint_mask` follow an outside push; the others hold.
        Limp = 8 => "limp",
        /// RELAX: the finger nodes go to relaxed mode (no servo torque).
        Relax = 9 => "relax",
        /// Streamed joint targets (teleoperation): newest wins; not refreshed for 30 ms (hand_ctl's `--stream-stale-ms`) → hold.
        Stream = 10 => "stream",
        /// Planned motions (joint, pose and fingertip trajectories, guarded
        /// moves) of requests driving a finger in `finger_mask` (0: any)
        /// stand where they are until `Resume` or any new motion request;
        /// everything else (grasps, LIMP, streams) goes on. DIAL sends it
        /// while a tick stretches (docs/dial.md §5).
        Pause = 11 => "pause",
        /// Planned motions go on from where `Pause` stopped them.
        Resume = 12 => "resume",
        /// Send CONTROL's clear-fault flag to the nodes of `finger_mask` (0:
        /// all); ends `reached` once they report no fault bits, `failed`
        /// naming the bits a node still reports. Drives no finger.
        Clear = 13 => "clear",
    }
}

wire_enum! {
    /// The contact kind a guarded move stops on.
    pub enum ContactKind {
        /// Actual and desired fingertip positions apart by more than `position_threshold_m`.
        Position = 0 => "position",
        /// A tendon flexor−extensor differential changed by more than `force_threshold_n`.
        Force = 1 => "force",
        /// The finger's tactile pad reports contact in `tactile/scan`.
        Tactile = 2 => "tactile",
    }
}

/// A primitive request on `hand/command`.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dex.HandCommand.v2")]
pub struct HandCommand {
    /// Non-zero id chosen by the sender, echoed by `hand/state`.
    pub request_id: u64,
    /// Sender's monotonic time when it was sent, ns ([`crate::monotonic_ns`]).
    pub sent_ns: u64,
    /// [`HandCommandKind`] as a byte.
    pub kind: u8,
    /// [`ContactKind`] for guarded moves, as a byte.
    pub contact: u8,
    /// Fingers the request drives: bit f = finger f.
    pub finger_mask: u8,
    #[cfg_attr(feature = "serde", serde(skip))]
    pub _pad: u8,
    /// Joint mask (docs/dial.md §7): bit 4f + j = finger f joint j.
    pub joint_mask: u16,
    /// Tendon mask: the tendon pairs monitored by GRASP WITH FORCE.
    pub tendon_mask: u16,
    /// Joint targets, rad.
    pub target_rad: FingerJoints,
    /// Fingertip targets in the palm frame, m (`TrajectoryTip`).
    pub tip_m: [[f64; 3]; FINGERS],
    /// Duration of a trajectory, s.
    pub duration_s: f64,
    /// Force threshold, N: the change of a tendon differential a guarded
    /// move on [`ContactKind::Force`] stops at, and the tension every
    /// monitored pair of a grasp must exceed (0: the servo's default).
    pub force_threshold_n: f64,
    /// Position threshold, m: how far actual and desired fingertips may be
    /// apart before a guarded move on [`ContactKind::Position`] stops (0:
    /// the servo's default).
    pub position_threshold_m: f64,
    /// Name of a pose from the pose library (`GotoPose`, `TrajectoryPose`).
    pub pose: FixedText<28>,
}
const _: () = assert!(core::mem::size_of::<HandCommand>() == 304);

impl HandCommand {
    /// A request of `kind` with every other field zero.
    pub fn new(request_id: u64, kind: HandCommandKind) -> Self {
        Self {
            request_id,
            sent_ns: crate::monotonic_ns(),
            kind: kind.as_u8(),
            contact: 0,
            finger_mask: 0,
            _pad: 0,
            joint_mask: 0,
            tendon_mask: 0,
            target_rad: [[0.0; JOINTS_PER_FINGER]; FINGERS],
            tip_m: [[0.0; 3]; FINGERS],
            duration_s: 0.0,
            force_threshold_n: 0.0,
            position_threshold_m: 0.0,
            pose: FixedText::empty(),
        }
    }
}

wire_enum! {
    /// How a request stands.
    pub enum Outcome {
        /// No request yet.
        None = 0 => "none",
        /// Accepted and running.
        Running = 1 => "running",
        /// Ended normally: the target was reached.
        Reached = 2 => "reached",
        /// Ended early on contact (guarded moves; per finger in `finger_outcome`).
        Contact = 3 => "contact",
        /// A grasp completed with every monitored tendon pair over threshold.
        Grasped = 4 => "grasped",
        /// Replaced by a newer request before it ended.
        Preempted = 5 => "preempted",
        /// Refused or failed; `message` says why.
        Failed = 6 => "failed",
    }
}

/// One request as the servo sees it.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
pub struct RequestStatus {
    /// The request's id (0: none).
    pub request_id: u64,
    /// [`HandCommandKind`] byte.
    pub kind: u8,
    /// [`Outcome`] byte.
    pub outcome: u8,
    /// Per finger [`Outcome`] bytes (guarded moves: `contact` or `reached`).
    pub finger_outcome: [u8; FINGERS],
    #[cfg_attr(feature = "serde", serde(skip))]
    pub _pad: [u8; 2],
    /// Servo cycle at which it was accepted.
    pub accepted_cycle: u64,
    /// Servo cycle at which it ended (0 while running).
    pub ended_cycle: u64,
    /// Why it failed, or a note on how it ended.
    pub message: FixedText<92>,
}
const _: () = assert!(core::mem::size_of::<RequestStatus>() == 128);

impl RingEntry for RequestStatus {
    fn request_id(&self) -> u64 {
        self.request_id
    }
}

/// Outcomes kept in [`HandState::recent`].
pub const HAND_RECENT: usize = 8;

/// The ring of recent outcomes in `hand/state`.
pub type HandOutcomes = OutcomeRing<RequestStatus, HAND_RECENT>;

impl RequestStatus {
    /// No request.
    pub const fn none() -> Self {
        Self {
            request_id: 0,
            kind: 0,
            outcome: 0,
            finger_outcome: [0; FINGERS],
            _pad: [0; 2],
            accepted_cycle: 0,
            ended_cycle: 0,
            message: FixedText::empty(),
        }
    }
}

/// One finger node as the servo sees it (docs/protocols.md §1 STATUS, plus the
/// host's own bookkeeping).
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
pub struct NodeStatus {
    /// Node state byte from STATUS (0 boot, 1 relaxed, 2 servo, 3 hold, 0x80 fault).
    pub state: u8,
    /// Fault bits from STATUS (0 command timeout, 1 over-force, 2 joint limit, 3 over-temperature).
    pub fault_bits: u8,
    /// Temperature, °C.
    pub temperature_c: u8,
    /// 1 when the host has faulted this node (3 cycles in a row in which none of
    /// its three state frames arrived).
    pub host_faulted: u8,
    /// Consecutive cycles in which none of its state frames arrived (a single
    /// missing frame is counted in `frames_missed` and the last value kept).
    pub missing_cycles: u32,
    /// State frames missed since start.
    pub frames_missed: u64,
}
const _: () = assert!(core::mem::size_of::<NodeStatus>() == 16);

/// Servo loop timing, measured by the loop itself.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
pub struct LoopTiming {
    /// Achieved loop rate over the last second, Hz.
    pub rate_hz: f64,
    /// Period error percentiles since start, µs.
    pub period_err_p50_us: f64,
    pub period_err_p99_us: f64,
    pub period_err_max_us: f64,
    /// Execution time per cycle, 99th percentile since start, µs.
    pub exec_p99_us: f64,
    /// Cycles whose execution overran the period.
    pub overruns: u64,
}
const _: () = assert!(core::mem::size_of::<LoopTiming>() == 48);

/// `hand/state`: published by hand_ctl once per servo cycle.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dex.HandState.v2")]
pub struct HandState {
    /// Servo cycle counter (the SYNC counter is its low 16 bits).
    pub cycle: u64,
    /// Monotonic time at publication, ns.
    pub time_ns: u64,
    /// The hand_ctl instance (`dex_runtime::process::start_epoch`): changes when
    /// hand_ctl restarts, and with it every pending request is lost.
    pub epoch: u64,
    /// Measured joint angles (GET JOINTS), rad.
    pub joint_rad: FingerJoints,
    /// Desired joint angles the servo is commanding, rad.
    pub desired_rad: FingerJoints,
    /// Flexor tendon forces (GET FORCES), N.
    pub flexor_n: FingerJoints,
    /// Extensor tendon forces, N.
    pub extensor_n: FingerJoints,
    /// Measured fingertip positions in the palm frame, m.
    pub tip_m: [[f64; 3]; FINGERS],
    /// Finger nodes.
    pub node: [NodeStatus; FINGERS],
    /// The request being run.
    pub active: RequestStatus,
    /// The last request that ended, with its outcome (the newest of
    /// `recent`; look a request up in `recent`, which the next outcome does
    /// not overwrite).
    pub last_done: RequestStatus,
    /// The last [`HAND_RECENT`] requests that ended, with their outcomes.
    pub recent: HandOutcomes,
    /// Loop timing.
    pub timing: LoopTiming,
    /// 1 while the emergency stop is latched (the hand holds).
    pub estop: u8,
    #[cfg_attr(feature = "serde", serde(skip))]
    pub _pad: [u8; 7],
    /// Per finger: what the safety rules and the fault reactions did this cycle.
    pub fingers: [FingerFlags; FINGERS],
}
const _: () =
    assert!(core::mem::size_of::<HandState>() == 1000 + 8 + 8 + HAND_RECENT * 128 + FINGERS * 8);

/// One finger as the servo's safety rules saw it this cycle (bit j = joint j).
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
pub struct FingerFlags {
    /// Joints whose measured angle is beyond the robot model's limits.
    pub beyond_limits: u8,
    /// Joints whose command was moved back inside a joint limit.
    pub clamped: u8,
    /// Joints the tendon force limit kept from being driven further.
    pub tendon_held: u8,
    /// The node's live fault bits (STATUS) for which the servo holds this
    /// finger: 1 over-force, 2 joint limit, 3 over-temperature (0: none).
    pub held_for: u8,
    /// 1 while the servo holds this finger for its node: silent, in fault
    /// state (0x80) or reporting a fault bit of `held_for`.
    pub frozen: u8,
    #[cfg_attr(feature = "serde", serde(skip))]
    pub _pad: [u8; 3],
}
const _: () = assert!(core::mem::size_of::<FingerFlags>() == 8);
