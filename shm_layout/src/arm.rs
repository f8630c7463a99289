//! `arm/state` and `arm/command`: the arm bridge's published state and the
//! requests it turns into VAL-II dialogue or real-time path corrections.
//!
//! Every request ends with an [`ArmRequestOutcome`] in [`ArmState::recent`],
//! a ring of the last [`ARM_RECENT`] outcomes: an `ABORT` ends the program
//! it stops and itself at once, and each client finds its own id there.
//! [`ArmState::epoch`] names the arm_bridge instance: a reader that sees it
//! change knows that a request pending before was lost in a restart.

use iceoryx2::prelude::ZeroCopySend;

use crate::ring::{OutcomeRing, RingEntry};
use crate::{ARM_JOINTS, FixedText, wire_enum};

wire_enum! {
    /// What an [`ArmCommand`] asks for.
    pub enum ArmCommandKind {
        /// Send `text` as one VAL-II monitor command and wait for the prompt.
        Monitor = 0 => "monitor",
        /// MOVE to the stored location named `text`.
        MoveTo = 1 => "move_to",
        /// EXECUTE the stored program named `text`.
        Execute = 2 => "execute",
        /// ABORT the running program and any motion at once.
        Abort = 3 => "abort",
        /// Move down along tool −Z until touch (`touch_*` fields).
        MoveUntilTouch = 4 => "move_until_touch",
        /// A pose increment for the next real-time path cycle (`increment`).
        StreamIncrement = 5 => "stream_increment",
        /// Enter the real-time path mode (ALTER ON).
        StreamStart = 6 => "stream_start",
        /// Leave the real-time path mode (ALTER OFF).
        StreamStop = 7 => "stream_stop",
    }
}

wire_enum! {
    /// What senses the touch of a move-until-touch.
    pub enum TouchSense {
        /// A tendon differential over `touch_threshold_n` on a tendon in `touch_tendon_mask`.
        Force = 0 => "force",
        /// A tactile pad in contact with at least `touch_area_taxels` taxels.
        Tactile = 1 => "tactile",
    }
}

/// A request on `arm/command`.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dex.ArmCommand.v1")]
pub struct ArmCommand {
    /// Non-zero id chosen by the sender, echoed by `arm/state`.
    pub request_id: u64,
    /// Sender's monotonic time, ns.
    pub sent_ns: u64,
    /// [`ArmCommandKind`] byte.
    pub kind: u8,
    /// [`TouchSense`] byte.
    pub touch_sense: u8,
    /// Tendon mask watched by a force touch (docs/dial.md §7 mask layout).
    pub touch_tendon_mask: u16,
    /// Pad area that counts as a tactile touch, taxels.
    pub touch_area_taxels: u16,
    #[cfg_attr(feature = "serde", serde(skip))]
    pub _pad: u16,
    /// Force touch threshold, N.
    pub touch_threshold_n: f64,
    /// Descent speed of a move-until-touch, m/s.
    pub touch_speed_m_s: f64,
    /// Lowest wrist height a move-until-touch may reach, m (base frame).
    pub touch_floor_m: f64,
    /// Real-time path increment: x, y, z in m and O, A, T in rad, for one 28 ms cycle.
    pub increment: [f64; 6],
    /// Location, program or raw monitor line.
    pub text: FixedText<92>,
}
const _: () = assert!(core::mem::size_of::<ArmCommand>() == 24 + 24 + 48 + 96);

impl ArmCommand {
    /// A request of `kind` stamped now, with every other field zero and no text.
    pub fn new(request_id: u64, kind: ArmCommandKind) -> Self {
        Self {
            request_id,
            sent_ns: crate::monotonic_ns(),
            kind: kind.as_u8(),
            touch_sense: 0,
            touch_tendon_mask: 0,
            touch_area_taxels: 0,
            _pad: 0,
            touch_threshold_n: 0.0,
            touch_speed_m_s: 0.0,
            touch_floor_m: 0.0,
            increment: [0.0; 6],
            text: FixedText::empty(),
        }
    }
}

wire_enum! {
    /// How the last arm request ended.
    pub enum ArmOutcome {
        /// No request yet.
        None = 0 => "none",
        /// Running.
        Running = 1 => "running",
        /// Completed.
        Done = 2 => "done",
        /// Move until touch stopped on contact.
        Touched = 3 => "touched",
        /// Failed; `message` says why (VAL-II error text, timeout, link down).
        Failed = 4 => "failed",
    }
}

/// How one arm request ended: an entry of [`ArmState::recent`].
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
pub struct ArmRequestOutcome {
    /// The request's id (0: an empty slot).
    pub request_id: u64,
    /// [`ArmCommandKind`] byte.
    pub kind: u8,
    /// [`ArmOutcome`] byte (never `running`: only ended requests are here).
    pub outcome: u8,
    #[cfg_attr(feature = "serde", serde(skip))]
    pub _pad: [u8; 6],
    /// Monotonic time at which it ended, ns.
    pub ended_ns: u64,
    /// Wrist height where a move until touch stopped, m (NaN otherwise).
    pub touch_height_m: f64,
    /// Error text or output of the request.
    pub message: FixedText<92>,
}
const _: () = assert!(core::mem::size_of::<ArmRequestOutcome>() == 128);

impl ArmRequestOutcome {
    /// An empty slot.
    pub const fn none() -> Self {
        Self {
            request_id: 0,
            kind: 0,
            outcome: 0,
            _pad: [0; 6],
            ended_ns: 0,
            touch_height_m: f64::NAN,
            message: FixedText::empty(),
        }
    }
}

impl RingEntry for ArmRequestOutcome {
    fn request_id(&self) -> u64 {
        self.request_id
    }
}

/// Outcomes kept in [`ArmState::recent`].
pub const ARM_RECENT: usize = 8;

/// The ring of recent outcomes in `arm/state`.
pub type ArmOutcomes = OutcomeRing<ArmRequestOutcome, ARM_RECENT>;

/// `arm/state`: published by arm_bridge at a steady rate.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dex.ArmState.v2")]
pub struct ArmState {
    /// Monotonic time of the reading, ns.
    pub time_ns: u64,
    /// The arm_bridge instance (`dex_runtime::process::start_epoch`): changes
    /// when arm_bridge restarts, and with it every pending request is lost.
    pub epoch: u64,
    /// Wrist (flange) position in the base frame, m.
    pub wrist_m: [f64; 3],
    /// Wrist orientation as VAL O, A, T Euler angles, rad.
    pub wrist_oat_rad: [f64; 3],
    /// Joint angles, rad.
    pub joint_rad: [f64; ARM_JOINTS],
    /// 1 while the arm moves.
    pub moving: u8,
    /// 1 while a stored program runs.
    pub program_running: u8,
    /// 1 while the serial link answers.
    pub link_ok: u8,
    /// 1 in real-time path mode.
    pub alter_mode: u8,
    /// [`ArmOutcome`] byte of `last_request_id` (the newest outcome; look
    /// a request up in `recent`, which the next outcome does not overwrite).
    pub outcome: u8,
    #[cfg_attr(feature = "serde", serde(skip))]
    pub _pad: [u8; 3],
    /// The last request accepted.
    pub last_request_id: u64,
    /// Wrist height where the last move until touch stopped, m (NaN if none).
    pub touch_height_m: f64,
    /// Monitor speed, percent.
    pub speed_percent: f64,
    /// Error text or output of the last request.
    pub message: FixedText<92>,
    /// Name of the running program.
    pub program: FixedText<28>,
    /// The last [`ARM_RECENT`] requests that ended, with their outcomes.
    pub recent: ArmOutcomes,
}
const _: () = assert!(
    core::mem::size_of::<ArmState>() == 8 + 8 + 96 + 8 + 24 + 96 + 32 + 8 + ARM_RECENT * 128
);

/// Text bytes of one [`ArmReply`] part.
pub const ARM_REPLY_PART_BYTES: usize = 1004;
/// Most parts of one reply (the bridge cuts longer output, and says so).
pub const ARM_REPLY_MAX_PARTS: u16 = 16;

/// `arm/reply`: the complete output of a raw monitor command
/// ([`ArmCommandKind::Monitor`]), which `arm/state`'s `message` can only
/// show the start of. Lines are joined by `\n`; output longer than one
/// part comes in `parts` samples with the same `request_id`, published
/// together just before `arm/state` reports the outcome.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dex.ArmReply.v1")]
pub struct ArmReply {
    /// The request this is the output of.
    pub request_id: u64,
    /// Monotonic time of publication, ns.
    pub time_ns: u64,
    /// Bytes of the whole output (all parts).
    pub total_bytes: u32,
    /// This part, 0-based.
    pub part: u16,
    /// Parts of this reply.
    pub parts: u16,
    /// This part's slice of the output.
    pub text: FixedText<ARM_REPLY_PART_BYTES>,
}

const _: () = assert!(core::mem::size_of::<ArmReply>() == 24 + 4 + ARM_REPLY_PART_BYTES);
