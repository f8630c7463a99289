//! The scheduler (§5): runs a checked program on a logical clock that
//! advances with real time at one tick per period T, starts each occurrence
//! at the beginning of its first tick through a [`Backend`], and at the end
//! of every tick waits — stretches the tick — until each occurrence whose
//! last tick it is has completed. While the clock stands, the backend sees
//! the same logical time (planned motions pause) while devices go on by
//! themselves. A stretch past the limit, or any failure, ends the run: the
//! hand holds, the arm stops, and the error names the event, its
//! definition line, the tick and the cause.
//!
//! Time is injected ([`Clock`]), so tests run the scheduler against a
//! simulated clock and backend ([`super::sim`]); `dexctl run` uses
//! [`RealClock`]. An observer given to [`run_observed`] hears each tick,
//! start, end and stretch as it happens ([`Progress`]); `dexctl run`
//! prints them and publishes the timeline.

use std::collections::HashMap;
use std::time::Duration;

pub use super::backend::{Backend, BackendError, Start, Status, Time};
pub use super::clock::{Clock, RealClock};
use super::instr::describe;
use super::predicate::{Inputs, Outcome, Sensor};
use super::program::{Block, Program, Step};
pub use super::progress::Progress;

/// Run parameters.
#[derive(Debug, Clone)]
pub struct Options {
    /// `--tick-ms`: overrides every `@tick`.
    pub tick_override: Option<Duration>,
    /// The period when neither `--tick-ms` nor `@tick` says (100 ms).
    pub default_tick: Duration,
    /// The stretch limit unless `@stretch_limit` says (30 s).
    pub default_stretch_limit: Duration,
    /// Longest wait between two polls of running occurrences.
    pub poll: Duration,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            tick_override: None,
            default_tick: Duration::from_millis(100),
            default_stretch_limit: Duration::from_secs(30),
            poll: Duration::from_millis(2),
        }
    }
}

/// One occurrence as it ran.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Executed {
    /// The event.
    pub event: String,
    /// Its instruction.
    pub instruction: String,
    /// Request id it was started with.
    pub request_id: u64,
    /// First tick.
    pub start: u64,
    /// Last tick.
    pub end: u64,
    /// How it ended.
    pub outcome: Outcome,
    /// What it drove.
    pub resource: String,
}

/// What a run did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Report {
    /// Occurrences in the order they completed.
    pub executed: Vec<Executed>,
    /// Ticks run.
    pub ticks: u64,
    /// Stretched ticks: (tick, how long the clock stood).
    pub stretches: Vec<(u64, Duration)>,
    /// How late each tick started against the logical clock.
    pub tick_lateness: Vec<Duration>,
}

/// Why a run ended early.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// An occurrence failed or outlasted the stretch limit.
    #[error("{file}:{line}: event `{event}` failed in tick {tick}: {cause}")]
    Occurrence {
        /// The event.
        event: String,
        /// Its script.
        file: String,
        /// Its definition line.
        line: usize,
        /// The tick in which it failed.
        tick: u64,
        /// What went wrong.
        cause: String,
    },
    /// A process of the set died or restarted while the script ran.
    #[error("{file}: the set failed in tick {tick}: {cause}")]
    Set {
        /// The script.
        file: String,
        /// The tick that was running.
        tick: u64,
        /// Which process, and what was seen.
        cause: String,
    },
    /// `@repeat until` did not reach its predicate, or a predicate could not be read.
    #[error("{file}:{line}: {cause} (after tick {tick})")]
    Directive {
        /// Its script.
        file: String,
        /// The directive's line.
        line: usize,
        /// The last tick run.
        tick: u64,
        /// What went wrong.
        cause: String,
    },
}

/// How long a failed occurrence waits for [`Backend::watch`] to name a
/// process of the set that died as its cause.
const CAUSE_GRACE: Duration = Duration::from_millis(200);

/// Runs `program` to the end, or to the first failure. The report holds
/// what ran either way.
pub fn run(
    program: &Program,
    clock: &dyn Clock,
    backend: &mut dyn Backend,
    opts: &Options,
) -> (Report, Result<(), RunError>) {
    run_observed(program, clock, backend, opts, &mut |_| {})
}

/// [`run`], telling `observer` each occurrence's start and end and each
/// stretch as it happens, in that order. The observer runs on the
/// scheduler's thread between polls: a slow one makes ticks start late.
pub fn run_observed(
    program: &Program,
    clock: &dyn Clock,
    backend: &mut dyn Backend,
    opts: &Options,
    observer: &mut dyn FnMut(&Progress<'_>),
) -> (Report, Result<(), RunError>) {
    let now = clock.now();
    let mut e = Engine {
        clock,
        backend,
        observer,
        opts,
        period: opts.tick_override.unwrap_or(opts.default_tick),
        limit: opts.default_stretch_limit,
        next_id: 0,
        done: 0,
        anchor: (0, now),
        outcomes: HashMap::new(),
        report: Report::default(),
    };
    let result = e.program(program);
    if result.is_err() {
        e.backend.hold_hand();
        e.backend.stop_arm();
    }
    e.report.ticks = e.done;
    (e.report, result)
}

struct Active {
    id: u64,
    event: usize,
    end: u64,
    start: u64,
}

struct Engine<'a> {
    clock: &'a dyn Clock,
    backend: &'a mut dyn Backend,
    observer: &'a mut dyn FnMut(&Progress<'_>),
    opts: &'a Options,
    period: Duration,
    limit: Duration,
    next_id: u64,
    /// Ticks completed.
    done: u64,
    /// (tick boundary, real time at it): the logical clock runs from here.
    anchor: (u64, Duration),
    outcomes: HashMap<(usize, usize), Outcome>,
    report: Report,
}

struct PredInputs<'a, 'b> {
    engine: &'a mut Engine<'b>,
    program: usize,
}

impl Inputs for PredInputs<'_, '_> {
    fn outcome(&mut self, event: usize) -> Option<Outcome> {
        self.engine.outcomes.get(&(self.program, event)).copied()
    }
    fn sensor(&mut self, sensor: Sensor) -> Result<f64, String> {
        self.engine
            .backend
            .sensor(sensor)
            .map_err(|e| e.to_string())
    }
}

impl Engine<'_> {
    fn program(&mut self, p: &Program) -> Result<(), RunError> {
        let saved = (self.period, self.limit);
        let result = self.steps(p);
        // Anchor with the period the ticks just ran at, then restore.
        self.reanchor();
        (self.period, self.limit) = saved;
        result
    }

    /// Re-anchors the logical clock at the current tick boundary, where it
    /// would be on time (used when the period changes).
    fn reanchor(&mut self) {
        let at = self.boundary(self.done);
        self.anchor = (self.done, at);
    }

    /// Real time of the boundary after tick `k` (start of tick k+1).
    fn boundary(&self, k: u64) -> Duration {
        self.anchor.1 + self.period * (k - self.anchor.0) as u32
    }

    fn steps(&mut self, p: &Program) -> Result<(), RunError> {
        for step in &p.steps {
            match step {
                Step::Tick(t) => {
                    if self.opts.tick_override.is_none() {
                        self.reanchor();
                        self.period = *t;
                    }
                }
                Step::StretchLimit(t) => self.limit = *t,
                Step::Block { times, block } => {
                    for _ in 0..*times {
                        self.block(p, block)?;
                    }
                }
                Step::RepeatUntil {
                    line,
                    pred,
                    max,
                    block,
                } => {
                    let mut reached = false;
                    for _ in 0..*max {
                        self.block(p, block)?;
                        if self.eval(p, *line, pred)? {
                            reached = true;
                            break;
                        }
                    }
                    if !reached {
                        return Err(self.directive_error(
                            p,
                            *line,
                            format!("`@repeat until` did not reach its condition within {max} iterations"),
                        ));
                    }
                }
                Step::Run { program, .. } => self.program(program)?,
                Step::If {
                    line,
                    pred,
                    then,
                    otherwise,
                } => {
                    if self.eval(p, *line, pred)? {
                        self.program(then)?;
                    } else if let Some(o) = otherwise {
                        self.program(o)?;
                    }
                }
            }
        }
        Ok(())
    }

    fn eval(
        &mut self,
        p: &Program,
        line: usize,
        pred: &super::predicate::Pred,
    ) -> Result<bool, RunError> {
        let mut inputs = PredInputs {
            engine: self,
            program: p.id,
        };
        pred.eval(&mut inputs).map_err(|cause| {
            self.directive_error(p, line, format!("cannot evaluate the condition: {cause}"))
        })
    }

    fn directive_error(&self, p: &Program, line: usize, cause: String) -> RunError {
        RunError::Directive {
            file: p.source.name.clone(),
            line,
            tick: self.done,
            cause,
        }
    }

    fn now(&self) -> Time {
        let real = self.clock.now();
        let since = real.saturating_sub(self.anchor.1).as_secs_f64() / self.period.as_secs_f64();
        Time {
            logical: self.anchor.0 as f64 + since,
            real,
        }
    }

    fn fail(&self, p: &Program, a: &Active, tick: u64, cause: String) -> RunError {
        let e = &p.events[a.event];
        RunError::Occurrence {
            event: e.name.clone(),
            file: p.source.name.clone(),
            line: e.line,
            tick,
            cause,
        }
    }

    /// Polls every active occurrence at `now`, with logical time held at
    /// the end of `tick` from its real end on (the clock stands while the
    /// tick stretches); removes the completed ones and records them.
    fn poll(&mut self, p: &Program, active: &mut Vec<Active>, tick: u64) -> Result<(), RunError> {
        if let Err(cause) = self.backend.watch() {
            return Err(RunError::Set {
                file: p.source.name.clone(),
                tick,
                cause: cause.to_string(),
            });
        }
        let mut now = self.now();
        if now.real >= self.boundary(tick) {
            now.logical = tick as f64;
        }
        now.logical = now.logical.min(tick as f64);
        let mut i = 0;
        while i < active.len() {
            match self.backend.poll(active[i].id, now) {
                Status::Running => i += 1,
                Status::Failed(cause) => {
                    // A process of the set that died is the cause to name,
                    // not what its death did to this occurrence (a device
                    // link can break a moment before the death is seen).
                    let grace = self.clock.now() + CAUSE_GRACE;
                    loop {
                        if let Err(set) = self.backend.watch() {
                            return Err(RunError::Set {
                                file: p.source.name.clone(),
                                tick,
                                cause: format!(
                                    "{set}; event `{}`: {cause}",
                                    p.events[active[i].event].name
                                ),
                            });
                        }
                        let now = self.clock.now();
                        if now >= grace {
                            break;
                        }
                        self.clock.sleep_until((now + self.opts.poll).min(grace));
                    }
                    return Err(self.fail(p, &active[i], tick, cause));
                }
                Status::Done(outcome) => {
                    let a = active.remove(i);
                    let e = &p.events[a.event];
                    (self.observer)(&Progress::End {
                        tick,
                        event: &e.name,
                        outcome,
                    });
                    self.outcomes.insert((p.id, a.event), outcome);
                    self.report.executed.push(Executed {
                        event: e.name.clone(),
                        instruction: e.instr_name.to_string(),
                        request_id: a.id,
                        start: a.start,
                        end: a.end,
                        outcome,
                        resource: describe(e.drives),
                    });
                }
            }
        }
        Ok(())
    }

    fn block(&mut self, p: &Program, b: &Block) -> Result<(), RunError> {
        let t0 = self.done;
        let mut active: Vec<Active> = Vec::new();
        let mut next = 0;
        for rel in 1..=u64::from(b.ticks) {
            let tick = t0 + rel;
            let start_at = self.boundary(tick - 1);
            self.clock.sleep_until(start_at);
            let late = self.clock.now().saturating_sub(start_at);
            self.report.tick_lateness.push(late);
            (self.observer)(&Progress::Tick {
                tick,
                period: self.period,
            });
            while let Some(o) = b.occs.get(next).filter(|o| u64::from(o.start) == rel) {
                next += 1;
                self.next_id += 1;
                let e = &p.events[o.event];
                let req = Start {
                    id: self.next_id,
                    event: &e.name,
                    instr: &e.instr,
                    first_tick: tick,
                    ticks: o.ticks,
                    period: self.period,
                };
                let a = Active {
                    id: self.next_id,
                    event: o.event,
                    end: t0 + u64::from(o.end()),
                    start: tick,
                };
                let mut now = self.now();
                now.logical = (tick - 1) as f64;
                if let Err(cause) = self.backend.start(&req, now) {
                    return Err(self.fail(p, &a, tick, format!("refused: {cause}")));
                }
                (self.observer)(&Progress::Start {
                    tick,
                    event: &e.name,
                    instruction: e.instr_name,
                    resource: &describe(e.drives),
                    last: a.end,
                });
                active.push(a);
            }
            let end_at = self.boundary(tick);
            loop {
                self.poll(p, &mut active, tick)?;
                let now = self.clock.now();
                if now >= end_at {
                    break;
                }
                self.clock.sleep_until(end_at.min(now + self.opts.poll));
            }
            // End of the tick: stretch until every occurrence ending here is done.
            let stretch_from = self.clock.now().max(end_at);
            let mut stretched = false;
            let mut stopped = false;
            while active.iter().any(|a| a.end == tick) {
                if !stopped && active.iter().any(|a| a.end > tick) {
                    // Occurrences that go on past this tick wait for the clock.
                    self.backend.clock_stopped(tick);
                    stopped = true;
                }
                let now = self.clock.now();
                let over = now.saturating_sub(end_at);
                if over > self.limit {
                    let cause = format!(
                        "not complete at the end of tick {tick}: the tick stretched {:.3} s, \
                         past the stretch limit of {:.3} s",
                        over.as_secs_f64(),
                        self.limit.as_secs_f64()
                    );
                    let late = active.iter().find(|a| a.end == tick);
                    if let Some(a) = late {
                        return Err(self.fail(p, a, tick, cause));
                    }
                }
                stretched = true;
                self.clock.sleep_until(now + self.opts.poll);
                self.poll(p, &mut active, tick)?;
            }
            if stopped {
                self.backend.clock_running();
            }
            if stretched {
                let now = self.clock.now();
                let duration = now.saturating_sub(stretch_from);
                (self.observer)(&Progress::Stretch { tick, duration });
                self.report.stretches.push((tick, duration));
                self.anchor = (tick, now);
            }
            self.done = tick;
        }
        Ok(())
    }
}
