//! Every service of the system: its name and its quality of service, in one
//! place, so that whichever process creates a service creates it the same
//! way.

/// A publish-subscribe service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PubSub {
    /// Service name (`hand/state`).
    pub name: &'static str,
    /// Samples kept for subscribers that connect late.
    pub history: usize,
    /// Samples a subscriber can queue (oldest overwritten when full).
    pub buffer: usize,
    /// Most publishers.
    pub max_publishers: usize,
    /// Most subscribers.
    pub max_subscribers: usize,
}

/// An event service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Event {
    /// Service name.
    pub name: &'static str,
    /// Largest event id.
    pub event_id_max: usize,
}

/// Nodes that may open one service: the processes of a set plus a handful of
/// `dexctl` commands and tests at once.
pub const MAX_NODES: usize = 32;

/// `hand/state` ([`crate::hand::HandState`]), published by hand_ctl every servo cycle.
pub const HAND_STATE: PubSub = PubSub {
    name: "hand/state",
    history: 1,
    buffer: 8,
    max_publishers: 1,
    max_subscribers: 16,
};
/// `hand/command` ([`crate::hand::HandCommand`]): DIAL engine, teleoperation, `dexctl hand`.
pub const HAND_COMMAND: PubSub = PubSub {
    name: "hand/command",
    history: 0,
    buffer: 32,
    max_publishers: 8,
    max_subscribers: 4,
};
/// `tactile/scan` ([`crate::tactile::TactileScan`]), published by tactile_ctl every scan.
pub const TACTILE_SCAN: PubSub = PubSub {
    name: "tactile/scan",
    history: 1,
    buffer: 4,
    max_publishers: 1,
    max_subscribers: 16,
};
/// `tactile/contact`: contact onset/offset events ([`crate::tactile::contact_event_id`]).
pub const TACTILE_CONTACT: Event = Event {
    name: "tactile/contact",
    event_id_max: 15,
};
/// `arm/state` ([`crate::arm::ArmState`]), published by arm_bridge.
pub const ARM_STATE: PubSub = PubSub {
    name: "arm/state",
    history: 1,
    buffer: 8,
    max_publishers: 1,
    max_subscribers: 16,
};
/// `arm/command` ([`crate::arm::ArmCommand`]).
pub const ARM_COMMAND: PubSub = PubSub {
    name: "arm/command",
    history: 0,
    buffer: 64,
    max_publishers: 8,
    max_subscribers: 4,
};
/// `arm/reply` ([`crate::arm::ArmReply`]): full output of raw monitor commands.
pub const ARM_REPLY: PubSub = PubSub {
    name: "arm/reply",
    history: 0,
    buffer: 64,
    max_publishers: 1,
    max_subscribers: 16,
};
/// `system/health` ([`crate::health::Health`]): every process's heartbeat.
pub const SYSTEM_HEALTH: PubSub = PubSub {
    name: "system/health",
    history: 16,
    buffer: 64,
    max_publishers: 16,
    max_subscribers: 16,
};
/// `system/estop` ([`crate::health::EStop`]): the emergency-stop latch.
pub const SYSTEM_ESTOP: PubSub = PubSub {
    name: "system/estop",
    history: 4,
    buffer: 16,
    max_publishers: 8,
    max_subscribers: 16,
};
/// `emu/world` ([`crate::emu::WorldState`]), published by hw_emu.
pub const EMU_WORLD: PubSub = PubSub {
    name: "emu/world",
    history: 1,
    buffer: 2,
    max_publishers: 1,
    max_subscribers: 8,
};
/// `emu/control` ([`crate::emu::EmuControl`]): fault injection into hw_emu
/// (and recorders: `dexctl up --record` and a `dexctl record` beside it).
pub const EMU_CONTROL: PubSub = PubSub {
    name: "emu/control",
    history: 0,
    buffer: 16,
    max_publishers: 8,
    max_subscribers: 4,
};

/// `emu/probe` ([`crate::emu::EmuProbe`]): what hw_emu's devices received
/// and sent, time-stamped on the emulated bus and lines (`dexctl latency`).
pub const EMU_PROBE: PubSub = PubSub {
    name: "emu/probe",
    history: 0,
    buffer: 4096,
    max_publishers: 4,
    max_subscribers: 4,
};

/// `teleop/state` ([`crate::teleop::TeleopState`]), published by the
/// teleoperation mapper (`dexctl teleop`) every cycle. Two publishers: the
/// set's mapper and one `dexctl latency` starts beside it.
pub const TELEOP_STATE: PubSub = PubSub {
    name: "teleop/state",
    history: 1,
    buffer: 8,
    max_publishers: 2,
    max_subscribers: 16,
};

/// `dial/timeline` ([`crate::dial::DialTimeline`]), published by `dexctl
/// run` on every change of the run, at most 50 Hz. Several runs may be
/// started at once (each is refused by the devices it conflicts on), so
/// several publishers are allowed; the newest sample is the newest run's.
pub const DIAL_TIMELINE: PubSub = PubSub {
    name: "dial/timeline",
    history: 1,
    buffer: 8,
    max_publishers: 4,
    max_subscribers: 16,
};

/// `latency/ping` ([`crate::latency::LatencyPing`]): `dexctl latency` to its echo process.
pub const LATENCY_PING: PubSub = PubSub {
    name: "latency/ping",
    history: 0,
    buffer: 16,
    max_publishers: 2,
    max_subscribers: 2,
};
/// `latency/pong`: the echo process's answers.
pub const LATENCY_PONG: PubSub = PubSub {
    name: "latency/pong",
    history: 0,
    buffer: 16,
    max_publishers: 2,
    max_subscribers: 2,
};

/// Every publish-subscribe service but the latency tool's own pair, for
/// `dexctl echo` and `dexctl record`.
pub const ALL_PUBSUB: &[PubSub] = &[
    HAND_STATE,
    HAND_COMMAND,
    TACTILE_SCAN,
    ARM_STATE,
    ARM_COMMAND,
    ARM_REPLY,
    SYSTEM_HEALTH,
    SYSTEM_ESTOP,
    EMU_WORLD,
    EMU_CONTROL,
    EMU_PROBE,
    TELEOP_STATE,
    DIAL_TIMELINE,
];

/// The publish-subscribe service called `name`.
pub fn by_name(name: &str) -> Option<PubSub> {
    ALL_PUBSUB.iter().copied().find(|s| s.name == name)
}
