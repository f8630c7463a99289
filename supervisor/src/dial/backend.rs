//! The devices as the scheduler sees them: the [`Backend`] trait — start an
//! occurrence with a request id, poll how it stands, hold the hand, stop the
//! arm, read a sensor — and the values that cross it. The simulated
//! backend is [`super::sim::SimBackend`].

use std::time::Duration;

use super::instr::Instr;
use super::predicate::{Outcome, Sensor};

/// The time an occurrence is started or polled at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Time {
    /// Logical time in ticks since the run began: tick k spans `[k-1, k)`.
    pub logical: f64,
    /// Real time ([`Clock::now`]).
    pub real: Duration,
}

/// A request to start one occurrence.
#[derive(Debug, Clone, Copy)]
pub struct Start<'a> {
    /// Unique, increasing request id (never 0).
    pub id: u64,
    /// The event's name.
    pub event: &'a str,
    /// What to do.
    pub instr: &'a Instr,
    /// First tick (1-based, across the run).
    pub first_tick: u64,
    /// Ticks it lasts: planned motions end exactly at logical `first_tick - 1 + ticks`.
    pub ticks: u32,
    /// The tick period.
    pub period: Duration,
}

impl Start<'_> {
    /// Logical time at which the occurrence should have ended.
    pub fn logical_end(&self) -> f64 {
        (self.first_tick - 1 + u64::from(self.ticks)) as f64
    }
}

/// How a started occurrence stands.
#[derive(Debug, Clone, PartialEq)]
pub enum Status {
    /// Still going.
    Running,
    /// Completed with this outcome.
    Done(Outcome),
    /// Failed; the text says why.
    Failed(String),
}

/// Why a backend could not start an occurrence, read a sensor or keep
/// the set: what the scheduler reports as the cause of a failed run.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    /// A device process has published nothing on its state topic.
    #[error("no {topic}: {process} is not running")]
    NotRunning {
        /// The process (`hand_ctl`, `arm_bridge`, `tactile_ctl`).
        process: &'static str,
        /// Its state topic.
        topic: &'static str,
    },
    /// A device process stopped publishing its state.
    #[error("{process} stopped publishing {topic} {ago_ms:.0} ms ago: the process is gone")]
    Stale {
        /// The process.
        process: &'static str,
        /// Its state topic.
        topic: &'static str,
        /// Time since its last sample, ms.
        ago_ms: f64,
    },
    /// The emergency stop is latched: the hand refuses motion.
    #[error("the emergency stop is latched")]
    EStopLatched,
    /// The instruction cannot be put into a request (a text too long for
    /// its field).
    #[error("{0}")]
    Encoding(String),
    /// A request could not be published.
    #[error("cannot publish on {service}: {source}")]
    Publish {
        /// The service.
        service: &'static str,
        /// iceoryx2's error.
        #[source]
        source: iceoryx2::port::SendError,
    },
    /// A watched process of the set came back with another pid.
    #[error(
        "{process} restarted during the run (pid {old} -> {new}): what it was doing is lost{after}"
    )]
    Restarted {
        /// The process.
        process: &'static str,
        /// The pid it had.
        old: u32,
        /// The pid it has now.
        new: u32,
        /// What followed (for arm_bridge: until when the arm went on), "" or "; …".
        after: String,
    },
    /// A watched process of the set is gone.
    #[error("{process} (pid {pid}) died during the run{after}")]
    Died {
        /// The process.
        process: &'static str,
        /// Its pid.
        pid: u32,
        /// What followed (for arm_bridge: until when the arm went on), "" or "; …".
        after: String,
    },
    /// A watched process of the set stopped beating.
    #[error("{process} (pid {pid}) stopped during the run: no heartbeat for {silent_s:.2} s")]
    Silent {
        /// The process.
        process: &'static str,
        /// Its pid.
        pid: u32,
        /// Time since its last heartbeat, s.
        silent_s: f64,
    },
}

/// The devices, as the scheduler drives them.
pub trait Backend {
    /// Starts an occurrence; Err if the device refused it.
    fn start(&mut self, req: &Start<'_>, now: Time) -> Result<(), BackendError>;
    /// How occurrence `id` stands at `now` (planned motions follow `now.logical`).
    fn poll(&mut self, id: u64, now: Time) -> Status;
    /// Whether the devices as a whole are still there: Err says which part
    /// of the set died or restarted, and fails the run at once, whatever
    /// occurrence is waiting. Called before every poll round.
    fn watch(&mut self) -> Result<(), BackendError> {
        Ok(())
    }
    /// Makes the hand hold its measured position.
    fn hold_hand(&mut self);
    /// Stops the arm.
    fn stop_arm(&mut self);
    /// Reads a sensor for a predicate.
    fn sensor(&mut self, sensor: Sensor) -> Result<f64, BackendError>;
    /// The logical clock stops (a tick stretches) while occurrences that
    /// go on past this tick are active: planned motions pause (§5); what a
    /// device runs by itself goes on.
    fn clock_stopped(&mut self, _tick: u64) {}
    /// The logical clock runs again after [`Backend::clock_stopped`].
    fn clock_running(&mut self) {}
}
