//! The one shape every process of the set has: a [`Lifecycle`] (start, step
//! with the time passed in, stop) that supplies the process's own work, and
//! [`run`], which owns everything the processes share:
//!
//! 1. SIGINT/SIGTERM handling, installed before anything else, so a signal
//!    that comes during start-up still ends the process in order;
//! 2. the iceoryx2 node (named [`Lifecycle::NAME`]) and the heartbeat on
//!    `system/health`, which beats `Starting` before the process starts;
//! 3. the e-stop watch on `system/estop`, for a process that acts on the
//!    stop ([`Lifecycle::ACTS_ON_ESTOP`]); it polls the latch through
//!    [`RunContext::estop`] at the point of its step where it acts on it, and
//!    its heartbeat confirms the latch it has seen;
//! 4. the loop: one [`Lifecycle::step`] after another until a signal
//!    arrives or the step returns [`Flow::Stop`]; after each step the loop
//!    figures (the rate over one-second windows of the work the process
//!    counts, or the rate the process measures itself) and the heartbeat,
//!    at most once per heartbeat period;
//! 5. the shutdown order: a `Stopping` heartbeat, then [`Lifecycle::stop`]
//!    (which leaves the device safe), then the process's ports, then the
//!    node.
//!
//! A step that fails ends the process at once with that error and without
//! `stop`: the failure is almost always the device that `stop` would talk
//! to. A start that fails ends it the same way.
//!
//! The lifecycle follows copper-rs' task lifecycle (`new`/`start` →
//! `process` each cycle → `stop`, with the clock passed in), with the
//! runner in the place of copper's runtime. A step may block for as long as
//! its own loop needs (a serial read with a timeout, the hand's wait for its
//! period): the runner adds no sleep of its own.

use std::time::{Duration, Instant};

use shm_layout::health::ProcessState;

use crate::ipc::{Ipc, IpcError};
use crate::process::{EStopWatch, Heartbeat, install_termination_handler, terminate_requested};

/// One process's own work, run by [`run`].
pub trait Lifecycle: Sized {
    /// What [`Lifecycle::start`] needs: the parsed arguments, the backends.
    type Config;
    /// The process's error; the runner's own failures (shared memory) convert into it.
    type Error: From<IpcError>;
    /// The process's name: its iceoryx2 node and the `process` of its heartbeat.
    const NAME: &'static str;
    /// Whether the process acts on the emergency stop. If so the runner
    /// watches `system/estop` for it ([`RunContext::estop`]) and its heartbeat
    /// reports the latch it saw last, which `dexctl stop` takes as its
    /// confirmation; otherwise the heartbeat never reports the stop.
    const ACTS_ON_ESTOP: bool = false;

    /// Opens the process's ports on `ipc` and brings its devices up. The
    /// heartbeat says `Starting` meanwhile (a long start may report through
    /// `cx` and [`RunContext::beat`]).
    fn start(config: Self::Config, ipc: &Ipc, cx: &mut RunContext) -> Result<Self, Self::Error>;

    /// One iteration of the process's loop, entered at `now`. Reports the
    /// process's state and figures through `cx`.
    fn step(&mut self, now: Instant, cx: &mut RunContext) -> Result<Flow, Self::Error>;

    /// Leaves the devices safe, after the `Stopping` heartbeat went out.
    fn stop(self, cx: &mut RunContext) -> Result<(), Self::Error>;
}

/// Whether the loop goes on after a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Run another step (unless a signal arrived).
    Continue,
    /// The process is done (e.g. a cycle limit was reached): shut down in order.
    Stop,
}

/// How long the window is over which the runner measures a process's rate.
pub const RATE_WINDOW: Duration = Duration::from_secs(1);

/// The rate of a count over consecutive windows of [`RATE_WINDOW`].
#[derive(Debug, Clone, Copy)]
pub struct RateWindow {
    start: Instant,
    count: u64,
    rate_hz: f64,
}

impl RateWindow {
    /// A window starting at `now` with the count at `count`; the rate is 0
    /// until the first window has passed.
    pub fn new(now: Instant, count: u64) -> Self {
        Self {
            start: now,
            count,
            rate_hz: 0.0,
        }
    }

    /// Takes the count at `now`; returns the rate of the last full window, Hz.
    pub fn update(&mut self, now: Instant, count: u64) -> f64 {
        let elapsed = now.saturating_duration_since(self.start);
        if elapsed >= RATE_WINDOW {
            self.rate_hz = count.saturating_sub(self.count) as f64 / elapsed.as_secs_f64();
            self.count = count;
            self.start = now;
        }
        self.rate_hz
    }

    /// The rate of the last full window, Hz.
    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }
}

/// What the runner lends a process: the heartbeat it reports through, the
/// e-stop watch, and the loop figures. Nothing in it allocates after it is
/// made, so a hard loop may report through it every cycle.
#[derive(Debug)]
pub struct RunContext {
    heartbeat: Heartbeat,
    estop: Option<EStopWatch>,
    estop_seen: bool,
    /// The latch changed since the last heartbeat: the next one goes at once.
    estop_changed: bool,
    count: u64,
    faults: u64,
    measured_rate_hz: Option<f64>,
    window: RateWindow,
    failed_beats: u64,
}

impl RunContext {
    /// The context of process `name` on `ipc`, with an e-stop watch if it
    /// acts on the stop. [`run`] makes it; a benchmark or test that drives a
    /// process's loop by hand makes its own.
    pub fn new(ipc: &Ipc, name: &str, acts_on_estop: bool) -> Result<Self, IpcError> {
        let heartbeat = Heartbeat::new(ipc, name)?;
        let estop = if acts_on_estop {
            Some(EStopWatch::new(ipc)?)
        } else {
            None
        };
        Ok(Self {
            heartbeat,
            estop,
            estop_seen: false,
            estop_changed: false,
            count: 0,
            faults: 0,
            measured_rate_hz: None,
            window: RateWindow::new(Instant::now(), 0),
            failed_beats: 0,
        })
    }

    /// Polls the emergency-stop latch (never blocks); returns whether it is
    /// latched. The heartbeat reports what this saw last; when that
    /// changes, the next heartbeat ([`RunContext::beat`], or the runner's
    /// after the step) goes out at once rather than at its period, so
    /// `dexctl stop` has its confirmation within the cycle that acted on
    /// the change. Always `false` for a process that does not act on the stop.
    pub fn estop(&mut self) -> bool {
        if let Some(w) = self.estop.as_mut() {
            let latched = w.poll();
            self.estop_changed |= latched != self.estop_seen;
            self.estop_seen = latched;
        }
        self.estop_seen
    }

    /// The latch as of the last [`RunContext::estop`].
    pub fn estop_latched(&self) -> bool {
        self.estop_seen
    }

    /// Sets the state and fault text the next heartbeat reports.
    pub fn report(&mut self, state: ProcessState, fault_text: &str) {
        self.heartbeat.update(state, fault_text);
    }

    /// Sets the loop figures: the work done so far (cycles, scans,
    /// publications; the runner measures its rate unless the process
    /// measures its own) and the faults counted so far.
    pub fn figures(&mut self, count: u64, faults: u64) {
        self.count = count;
        self.faults = faults;
    }

    /// Sets the loop rate the process measures itself (the hand's period
    /// statistics), Hz, in place of the runner's rate window.
    pub fn measured_rate(&mut self, rate_hz: f64) {
        self.measured_rate_hz = Some(rate_hz);
    }

    /// Heartbeats that could not be published (counted into the faults, as
    /// are failed receives of the emergency-stop latch).
    pub fn failed_beats(&self) -> u64 {
        self.failed_beats
    }

    /// Publishes the heartbeat if its period has passed. The runner calls
    /// it after every step; a process whose step is long (or that wants
    /// the beat at a set point of its cycle) calls it too. A failed publish
    /// is counted into the faults the heartbeat reports.
    pub fn beat(&mut self) {
        self.publish(false);
    }

    fn publish(&mut self, force: bool) {
        let rate_hz = self
            .measured_rate_hz
            .unwrap_or_else(|| self.window.rate_hz());
        let estop_errors = self.estop.as_ref().map_or(0, |w| w.receive_errors());
        self.heartbeat.loop_figures(
            rate_hz,
            self.count,
            self.faults
                .saturating_add(self.failed_beats)
                .saturating_add(estop_errors),
        );
        self.heartbeat.estop(self.estop_seen);
        let force = force || std::mem::take(&mut self.estop_changed);
        if self.heartbeat.beat_if_due(force).is_err() {
            self.failed_beats += 1;
        }
    }

    /// Takes the figures at the end of a step entered at `now` and beats if due.
    fn after_step(&mut self, now: Instant) {
        if self.measured_rate_hz.is_none() {
            self.window.update(now, self.count);
        }
        self.publish(false);
    }

    /// Publishes `state` now, whatever the period.
    fn beat_now(&mut self, state: ProcessState) {
        self.heartbeat.update(state, "");
        self.publish(true);
    }
}

/// Runs process `P` in system `prefix` until SIGINT/SIGTERM or until a step
/// returns [`Flow::Stop`], in the order described at the top of this module.
pub fn run<P: Lifecycle>(prefix: &str, config: P::Config) -> Result<(), P::Error> {
    install_termination_handler();
    let ipc = Ipc::open(P::NAME, prefix)?;
    let mut cx = RunContext::new(&ipc, P::NAME, P::ACTS_ON_ESTOP)?;
    cx.beat_now(ProcessState::Starting);
    let mut process = P::start(config, &ipc, &mut cx)?;
    cx.window = RateWindow::new(Instant::now(), cx.count);
    while !terminate_requested() {
        let now = Instant::now();
        let flow = process.step(now, &mut cx)?;
        cx.after_step(now);
        if flow == Flow::Stop {
            break;
        }
    }
    cx.beat_now(ProcessState::Stopping);
    process.stop(&mut cx)?;
    drop(cx);
    drop(ipc);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_window_reports_zero_until_a_window_has_passed_then_the_windows_rate() {
        let t0 = Instant::now();
        let mut w = RateWindow::new(t0, 10);
        assert_eq!(w.update(t0 + Duration::from_millis(500), 60), 0.0);
        let hz = w.update(t0 + Duration::from_secs(2), 210);
        assert!((hz - 100.0).abs() < 1e-9, "{hz}");
        // The next window starts where the last ended.
        let hz = w.update(t0 + Duration::from_secs(3), 260);
        assert!((hz - 50.0).abs() < 1e-9, "{hz}");
        assert_eq!(w.rate_hz(), hz);
    }

    #[test]
    fn rate_window_counts_a_reset_count_as_no_work() {
        let t0 = Instant::now();
        let mut w = RateWindow::new(t0, 100);
        assert_eq!(w.update(t0 + Duration::from_secs(1), 5), 0.0);
    }
}
