//! `dial/timeline`: the timeline of the DIAL script `dexctl run` is running
//! — every occurrence with its ticks and outcome, the current tick, the
//! stretched ticks and the tick period — published on every change (at
//! most 50 Hz), for consoles that draw the run as bars on their ticks.
//!
//! Limits: [`TIMELINE_EVENTS`] occurrences and the last
//! [`TIMELINE_STRETCHES`] stretches. A script with more occurrences (a long
//! `@repeat`) keeps the newest: when the table is full, the oldest
//! occurrence that has ended makes room (counted in
//! [`DialTimeline::dropped_events`]); with none ended, a new row of the
//! nominal schedule is left out (counted too) and a started occurrence
//! replaces the oldest pending row. Older stretches leave the list but stay
//! in the totals ([`DialTimeline::stretch_count`], `stretched_s`).

use iceoryx2::prelude::ZeroCopySend;

use crate::{FixedText, wire_enum};

/// Occurrences a timeline holds.
pub const TIMELINE_EVENTS: usize = 96;
/// Stretches a timeline lists (the newest).
pub const TIMELINE_STRETCHES: usize = 32;

wire_enum! {
    /// Where an occurrence stands.
    pub enum EventOutcome {
        /// In the nominal schedule, not started yet.
        Pending = 0 => "pending",
        /// Started, not complete.
        Running = 1 => "running",
        /// Completed (`ended` says how: reached or contact).
        Ok = 2 => "ok",
        /// Failed: the run stopped on it (`failing` is 1).
        Failed = 3 => "failed",
        /// Running when the run stopped on another cause; the hand held, the arm stopped.
        Aborted = 4 => "aborted",
        /// Never started: the run ended without it (the branch of an `@if` not taken, a repeat not needed, a failure before it).
        Skipped = 5 => "skipped",
    }
}

wire_enum! {
    /// How a completed occurrence ended (DIAL's `reached` / `contact`).
    pub enum EventEnd {
        /// Not ended.
        None = 0 => "none",
        /// Ended normally: target reached, program done, grasp complete.
        Reached = 1 => "reached",
        /// Ended early on contact (guarded moves, move until touch).
        Contact = 2 => "contact",
    }
}

wire_enum! {
    /// Where the whole run stands.
    pub enum RunState {
        /// Ticks are running.
        Running = 0 => "running",
        /// It ran to the end.
        Ok = 1 => "ok",
        /// It stopped on a failure; `error` says which.
        Failed = 2 => "failed",
    }
}

/// One occurrence of an event on the timeline.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
pub struct TimelineEvent {
    /// The event's name.
    pub name: FixedText<28>,
    /// Its instruction (`hand_pose`, `grasp_force`, `puma_ex`, …).
    pub instruction: FixedText<20>,
    /// What it drives (`hand`, `arm`, `finger 2`, `joints 0x0222`).
    pub resource: FixedText<16>,
    /// Its first tick, 1-based across the run.
    pub start_tick: u32,
    /// Its length in ticks (last tick = start_tick + ticks − 1).
    pub ticks: u32,
    /// The execution line of its script (0 when not known).
    pub line: u32,
    /// [`EventOutcome`] byte.
    pub outcome: u8,
    /// [`EventEnd`] byte.
    pub ended: u8,
    /// 1 on the occurrence the run failed on.
    pub failing: u8,
    #[cfg_attr(feature = "serde", serde(skip))]
    pub _pad: [u8; 5],
    /// When it started, s since the run began (real time; 0 while pending).
    pub started_s: f64,
    /// When it ended, s since the run began (0 while not ended).
    pub ended_s: f64,
}
const _: () = assert!(core::mem::size_of::<TimelineEvent>() == 32 + 24 + 20 + 12 + 8 + 16);

/// One stretched tick.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
pub struct TimelineStretch {
    /// The tick whose end waited.
    pub tick: u64,
    /// How long the logical clock stood, s.
    pub duration_s: f64,
}

/// `dial/timeline`: the run as it stands. Serialized (JSON) with only the
/// valid `events` and `stretches`, and without padding.
#[repr(C)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dex.DialTimeline.v1")]
pub struct DialTimeline {
    /// Increases with every publish of this run.
    pub seq: u64,
    /// Monotonic time of the publish, ns.
    pub time_ns: u64,
    /// Monotonic time the run began, ns (`started_s` etc. count from here).
    pub run_start_ns: u64,
    /// The script (its file name as given).
    pub script: FixedText<60>,
    /// [`RunState`] byte.
    pub state: u8,
    #[cfg_attr(feature = "schema", schemars(skip))]
    pub _pad: [u8; 3],
    /// Valid entries of `events`.
    pub n_events: u32,
    /// The tick running now (1-based; 0 before the first).
    pub current_tick: u64,
    /// Ticks of the nominal schedule (no repeat-until beyond the first
    /// iteration, the longer branch of each `@if`).
    pub nominal_ticks: u64,
    /// The tick period now, s: tick k starts (k − 1) × `tick_s` after the
    /// run began plus the stretches before it (`@tick` may change it).
    pub tick_s: f64,
    /// Seconds since the run began.
    pub elapsed_s: f64,
    /// The occurrences, ordered by start tick ([`TIMELINE_EVENTS`] at most).
    #[cfg_attr(feature = "schema", schemars(with = "Vec<TimelineEvent>"))]
    pub events: [TimelineEvent; TIMELINE_EVENTS],
    /// Occurrences left out or dropped for room (see the module doc).
    pub dropped_events: u32,
    /// Valid entries of `stretches`.
    pub n_stretches: u32,
    /// Stretched ticks in the whole run.
    pub stretch_count: u64,
    /// Time the clock stood in the whole run, s.
    pub stretched_s: f64,
    /// The newest stretches, oldest first.
    #[cfg_attr(feature = "schema", schemars(with = "Vec<TimelineStretch>"))]
    pub stretches: [TimelineStretch; TIMELINE_STRETCHES],
    /// Why the run failed (empty unless `state` is failed).
    pub error: FixedText<156>,
}
const _: () = assert!(
    core::mem::size_of::<DialTimeline>()
        == 24
            + 64
            + 8
            + 8
            + 8
            + 8
            + 8
            + 112 * TIMELINE_EVENTS
            + 8
            + 8
            + 8
            + 16 * TIMELINE_STRETCHES
            + 160
);

impl Default for DialTimeline {
    fn default() -> Self {
        Self {
            seq: 0,
            time_ns: 0,
            run_start_ns: 0,
            script: FixedText::empty(),
            state: RunState::Running.as_u8(),
            _pad: [0; 3],
            n_events: 0,
            current_tick: 0,
            nominal_ticks: 0,
            tick_s: 0.0,
            elapsed_s: 0.0,
            events: [TimelineEvent::default(); TIMELINE_EVENTS],
            dropped_events: 0,
            n_stretches: 0,
            stretch_count: 0,
            stretched_s: 0.0,
            stretches: [TimelineStretch::default(); TIMELINE_STRETCHES],
            error: FixedText::empty(),
        }
    }
}

impl DialTimeline {
    /// The valid occurrences.
    pub fn events(&self) -> &[TimelineEvent] {
        &self.events[..(self.n_events as usize).min(TIMELINE_EVENTS)]
    }

    /// The listed stretches.
    pub fn stretches(&self) -> &[TimelineStretch] {
        &self.stretches[..(self.n_stretches as usize).min(TIMELINE_STRETCHES)]
    }
}

#[cfg(feature = "serde")]
impl serde::Serialize for DialTimeline {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut m = s.serialize_struct("DialTimeline", 17)?;
        m.serialize_field("seq", &self.seq)?;
        m.serialize_field("time_ns", &self.time_ns)?;
        m.serialize_field("run_start_ns", &self.run_start_ns)?;
        m.serialize_field("script", &self.script)?;
        m.serialize_field("state", &self.state)?;
        m.serialize_field("n_events", &self.n_events)?;
        m.serialize_field("current_tick", &self.current_tick)?;
        m.serialize_field("nominal_ticks", &self.nominal_ticks)?;
        m.serialize_field("tick_s", &self.tick_s)?;
        m.serialize_field("elapsed_s", &self.elapsed_s)?;
        m.serialize_field("events", self.events())?;
        m.serialize_field("dropped_events", &self.dropped_events)?;
        m.serialize_field("n_stretches", &self.n_stretches)?;
        m.serialize_field("stretch_count", &self.stretch_count)?;
        m.serialize_field("stretched_s", &self.stretched_s)?;
        m.serialize_field("stretches", self.stretches())?;
        m.serialize_field("error", &self.error)?;
        m.end()
    }
}
