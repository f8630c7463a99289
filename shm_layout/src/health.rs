//! `system/health` heartbeats, which every process publishes, and the
//! `system/estop` latch.

use iceoryx2::prelude::ZeroCopySend;

use crate::{FixedText, wire_enum};

wire_enum! {
    /// A process's own view of its state.
    pub enum ProcessState {
        /// Opening devices and services.
        Starting = 0 => "starting",
        /// Running normally.
        Healthy = 1 => "healthy",
        /// Running with a fault (a node missing, a link down); `fault_text` says which.
        Degraded = 2 => "degraded",
        /// Cannot do its job; `fault_text` says why.
        Faulted = 3 => "faulted",
        /// Shutting down.
        Stopping = 4 => "stopping",
    }
}

/// Heartbeat period every process publishes at.
pub const HEARTBEAT_PERIOD_MS: u64 = 100;

/// `system/health`: one process's heartbeat.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dex.Health.v2")]
pub struct Health {
    /// [`crate::LAYOUT_VERSION`] of the publishing binary.
    pub layout_version: u32,
    /// Operating-system process id.
    pub pid: u32,
    /// Heartbeat counter.
    pub seq: u64,
    /// Monotonic time of the heartbeat, ns.
    pub time_ns: u64,
    /// Process name (`hand_ctl`, `tactile_ctl`, `arm_bridge`, `hw_emu`, `dexctl`).
    pub process: FixedText<20>,
    /// [`ProcessState`] byte.
    pub state: u8,
    /// 1 while the process sees the emergency stop latched.
    pub estop: u8,
    #[cfg_attr(feature = "serde", serde(skip))]
    pub _pad: [u8; 6],
    /// Faults counted since start (missed frames, dropped frames, link errors…).
    pub faults: u64,
    /// Main loop rate, Hz (0 for processes without a fixed-rate loop).
    pub loop_rate_hz: f64,
    /// Main loop iterations since start.
    pub loop_count: u64,
    /// This process instance (`dex_runtime::process::start_epoch`): a new value
    /// means the process restarted and what it was doing is lost.
    pub epoch: u64,
    /// The current fault, or empty.
    pub fault_text: FixedText<92>,
}
const _: () = assert!(core::mem::size_of::<Health>() == 184);

/// `system/estop`: the emergency-stop latch. Receivers keep the sample with
/// the highest `seq`; `dexctl up` republishes the current latch so that a
/// process started later learns it.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dex.EStop.v1")]
pub struct EStop {
    /// Increases with every change of the latch.
    pub seq: u64,
    /// Monotonic time of the change, ns.
    pub time_ns: u64,
    /// 1 latched, 0 cleared.
    pub latched: u8,
    #[cfg_attr(feature = "serde", serde(skip))]
    pub _pad: [u8; 7],
    /// Who changed it (`dexctl stop`, `dexctl up`, `console`).
    pub origin: FixedText<20>,
}
const _: () = assert!(core::mem::size_of::<EStop>() == 48);
