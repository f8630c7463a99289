//! A simulated clock and backend for the scheduler: `dexctl run --dry-run`
//! and the engine's tests run on them, with no devices and no waiting.
//!
//! The clock jumps to each deadline at once. The backend completes planned
//! motions exactly when logical time reaches their end (as a device that
//! keeps to the plan would), arm commands likewise, and instructions of
//! indeterminate length at once, unless a [`Behaviour`] given per event says
//! otherwise (take longer, end on contact, fail, never end). Sensors read
//! 0 unless set, and may change when an event completes its nth occurrence.

use std::cell::Cell;
use std::collections::HashMap;
use std::time::Duration;

use super::engine::{Backend, BackendError, Clock, Start, Status, Time};
use super::instr::Instr;
use super::predicate::{Outcome, Sensor};

/// A clock that stands still until someone sleeps.
#[derive(Debug, Default)]
pub struct SimClock {
    now: Cell<Duration>,
}

impl Clock for SimClock {
    fn now(&self) -> Duration {
        self.now.get()
    }
    fn sleep_until(&self, deadline: Duration) {
        if deadline > self.now.get() {
            self.now.set(deadline);
        }
    }
}

/// How a simulated occurrence of an event behaves.
#[derive(Debug, Clone, PartialEq)]
pub enum Behaviour {
    /// As planned (see the module doc).
    Nominal,
    /// Completes `Duration` of real time after it started (a device running by itself).
    Takes(Duration),
    /// Ends on contact after this fraction of its ticks (guarded moves, move-until-touch).
    ContactAt(f64),
    /// Fails with `cause` this long after it started.
    Fails {
        /// Real time after the start.
        after: Duration,
        /// What the device reports.
        cause: String,
    },
    /// Never completes.
    Never,
}

struct Running {
    event: String,
    behaviour: Behaviour,
    indeterminate: bool,
    started: Duration,
    first: f64,
    end: f64,
}

/// The simulated backend; its public fields record what was asked of it.
#[derive(Default)]
pub struct SimBackend {
    behaviours: HashMap<String, Vec<Behaviour>>,
    started: HashMap<String, usize>,
    completed: HashMap<String, usize>,
    sensors: HashMap<Sensor, f64>,
    changes: Vec<(String, usize, Sensor, f64)>,
    running: HashMap<u64, Running>,
    /// Every call, in order: `start <id> <event> tick <t>`, `hold_hand`,
    /// `stop_arm`, `clock_stopped`, `clock_running`.
    pub log: Vec<String>,
    /// True once the hand was told to hold.
    pub hand_holding: bool,
    /// True once the arm was told to stop.
    pub arm_stopped: bool,
}

impl std::fmt::Debug for SimBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimBackend")
            .field("log", &self.log)
            .field("hand_holding", &self.hand_holding)
            .field("arm_stopped", &self.arm_stopped)
            .finish_non_exhaustive()
    }
}

impl SimBackend {
    /// Every occurrence nominal, every sensor 0.
    pub fn new() -> Self {
        Self::default()
    }

    /// The nth occurrences of `event` (1st, 2nd, …) behave as listed; the
    /// last entry holds for the rest.
    pub fn with(mut self, event: &str, behaviours: Vec<Behaviour>) -> Self {
        self.behaviours.insert(event.to_string(), behaviours);
        self
    }

    /// Sets a sensor reading.
    pub fn sensor_value(mut self, sensor: Sensor, value: f64) -> Self {
        self.sensors.insert(sensor, value);
        self
    }

    /// When `event` completes its `nth` occurrence, `sensor` reads `value`.
    pub fn on_completion(mut self, event: &str, nth: usize, sensor: Sensor, value: f64) -> Self {
        self.changes.push((event.to_string(), nth, sensor, value));
        self
    }
}

fn indeterminate(instr: &Instr) -> bool {
    matches!(
        instr,
        Instr::Grasp { .. } | Instr::PumaMutForce { .. } | Instr::PumaMutTact { .. }
    )
}

impl Backend for SimBackend {
    fn start(&mut self, req: &Start<'_>, now: Time) -> Result<(), BackendError> {
        let n = self.started.entry(req.event.to_string()).or_insert(0);
        let behaviour = self
            .behaviours
            .get(req.event)
            .and_then(|list| list.get(*n).or(list.last()))
            .cloned()
            .unwrap_or(Behaviour::Nominal);
        *n += 1;
        self.log.push(format!(
            "start {} {} tick {}",
            req.id, req.event, req.first_tick
        ));
        self.running.insert(
            req.id,
            Running {
                event: req.event.to_string(),
                behaviour,
                indeterminate: indeterminate(req.instr),
                started: now.real,
                first: (req.first_tick - 1) as f64,
                end: req.logical_end(),
            },
        );
        Ok(())
    }

    fn poll(&mut self, id: u64, now: Time) -> Status {
        let Some(r) = self.running.get(&id) else {
            return Status::Failed(format!("request {id} unknown to the backend"));
        };
        let elapsed = now.real.saturating_sub(r.started);
        let status = match &r.behaviour {
            Behaviour::Nominal if r.indeterminate || now.logical >= r.end => {
                Status::Done(Outcome::Reached)
            }
            Behaviour::Takes(d) if elapsed >= *d => Status::Done(Outcome::Reached),
            Behaviour::ContactAt(f) if now.logical >= r.first + f * (r.end - r.first) => {
                Status::Done(Outcome::Contact)
            }
            Behaviour::Fails { after, cause } if elapsed >= *after => Status::Failed(cause.clone()),
            _ => Status::Running,
        };
        if matches!(status, Status::Done(_)) {
            let event = r.event.clone();
            self.running.remove(&id);
            let n = self.completed.entry(event.clone()).or_insert(0);
            *n += 1;
            let n = *n;
            for (e, nth, sensor, value) in &self.changes {
                if *e == event && *nth == n {
                    self.sensors.insert(*sensor, *value);
                }
            }
        }
        status
    }

    fn hold_hand(&mut self) {
        self.hand_holding = true;
        self.log.push("hold_hand".into());
    }

    fn clock_stopped(&mut self, _tick: u64) {
        self.log.push("clock_stopped".into());
    }

    fn clock_running(&mut self) {
        self.log.push("clock_running".into());
    }

    fn stop_arm(&mut self) {
        self.arm_stopped = true;
        self.log.push("stop_arm".into());
    }

    fn sensor(&mut self, sensor: Sensor) -> Result<f64, BackendError> {
        Ok(self.sensors.get(&sensor).copied().unwrap_or(0.0))
    }
}
