//! `dial/timeline`: the run as a console draws it — the occurrences as bars
//! on their ticks with their outcomes, the current tick, the stretched
//! ticks (shm_layout::dial). [`Timeline`] builds the sample from the nominal
//! [`Schedule`] and the scheduler's [`Progress`] (pure: time is an
//! argument); [`TimelinePublisher`] publishes it from a thread of its own,
//! on every change and at most [`MAX_RATE_HZ`], so the scheduler never
//! waits on shared memory.
//!
//! How the rows follow the run: every row of the schedule starts pending.
//! An occurrence that starts takes the pending row of its event at its
//! tick; one the schedule did not foresee there (a further iteration of
//! `@repeat until`, what follows it) gets a row of its own. A pending row
//! whose tick began without it is skipped (the `@if` branch not taken, a
//! schedule shifted by a repeat). At the end, an occurrence still running is
//! failed when the run failed on it and aborted otherwise; what is still
//! pending is skipped.

use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use shm_layout::dial::{
    DialTimeline, EventEnd, EventOutcome, RunState, TIMELINE_EVENTS, TIMELINE_STRETCHES,
    TimelineEvent, TimelineStretch,
};
use shm_layout::{FixedText, monotonic_ns, services};

use super::engine::{Progress, RunError};
use super::predicate::Outcome;
use super::schedule::Schedule;

/// The most samples per second the publisher sends.
pub const MAX_RATE_HZ: u32 = 50;
/// The iceoryx2 node the publisher runs in (a console that sees a run
/// still `running` without this node knows the run died unreported).
pub const NODE: &str = "dexctl_timeline";

/// The timeline of one run.
#[derive(Debug, Clone)]
pub struct Timeline {
    sample: Box<DialTimeline>,
}

fn outcome_of(e: &TimelineEvent) -> EventOutcome {
    EventOutcome::try_from(e.outcome).unwrap_or(EventOutcome::Pending)
}

fn has_ended(e: &TimelineEvent) -> bool {
    !matches!(outcome_of(e), EventOutcome::Pending | EventOutcome::Running)
}

impl Timeline {
    /// The timeline of `script` before its first tick, every row of
    /// `schedule` pending, the run beginning at `now_ns`.
    pub fn new(script: &str, schedule: &Schedule, now_ns: u64) -> Self {
        let mut sample = Box::<DialTimeline>::default();
        sample.script = FixedText::new(script);
        sample.run_start_ns = now_ns;
        sample.time_ns = now_ns;
        sample.nominal_ticks = schedule.ticks;
        let mut t = Self { sample };
        for r in &schedule.rows {
            let row = TimelineEvent {
                name: FixedText::new(&r.event),
                instruction: FixedText::new(&r.instruction),
                resource: FixedText::new(&r.resource),
                start_tick: r.start as u32,
                ticks: (r.end + 1).saturating_sub(r.start) as u32,
                line: r.line as u32,
                outcome: EventOutcome::Pending.as_u8(),
                ..TimelineEvent::default()
            };
            t.insert(row, false);
        }
        t
    }

    /// The sample as it stands.
    pub fn sample(&self) -> &DialTimeline {
        &self.sample
    }

    fn seconds(&self, now_ns: u64) -> f64 {
        now_ns.saturating_sub(self.sample.run_start_ns) as f64 * 1e-9
    }

    fn rows_mut(&mut self) -> &mut [TimelineEvent] {
        let n = (self.sample.n_events as usize).min(TIMELINE_EVENTS);
        &mut self.sample.events[..n]
    }

    /// Adds `row` in start-tick order. When the table is full the oldest
    /// ended row makes room; with none, a `started` row replaces the oldest
    /// pending one, and anything else is left out. Either way it counts.
    fn insert(&mut self, row: TimelineEvent, started: bool) -> Option<usize> {
        let s = &mut *self.sample;
        let mut n = (s.n_events as usize).min(TIMELINE_EVENTS);
        if n == TIMELINE_EVENTS {
            s.dropped_events += 1;
            let victim = s.events[..n].iter().position(has_ended).or_else(|| {
                started
                    .then(|| {
                        s.events[..n]
                            .iter()
                            .position(|e| outcome_of(e) == EventOutcome::Pending)
                    })
                    .flatten()
            })?;
            s.events.copy_within(victim + 1..n, victim);
            n -= 1;
        }
        // After the last row that starts no later (stable for equal ticks).
        let at = s.events[..n]
            .iter()
            .rposition(|e| e.start_tick <= row.start_tick)
            .map_or(0, |i| i + 1);
        s.events.copy_within(at..n, at + 1);
        s.events[at] = row;
        s.n_events = (n + 1) as u32;
        Some(at)
    }

    /// Applies one progress report seen at `now_ns`.
    pub fn observe(&mut self, p: &Progress<'_>, now_ns: u64) {
        let secs = self.seconds(now_ns);
        self.sample.time_ns = now_ns;
        self.sample.elapsed_s = secs;
        match *p {
            Progress::Tick { tick, period } => {
                self.sample.current_tick = tick;
                self.sample.tick_s = period.as_secs_f64();
                for e in self.rows_mut() {
                    if outcome_of(e) == EventOutcome::Pending && u64::from(e.start_tick) < tick {
                        e.outcome = EventOutcome::Skipped.as_u8();
                    }
                }
            }
            Progress::Start {
                tick,
                event,
                instruction,
                resource,
                last,
            } => {
                let found = self.rows_mut().iter_mut().find(|e| {
                    outcome_of(e) == EventOutcome::Pending
                        && u64::from(e.start_tick) == tick
                        && e.name.as_str() == event
                });
                let ticks = (last + 1).saturating_sub(tick) as u32;
                match found {
                    Some(e) => {
                        e.outcome = EventOutcome::Running.as_u8();
                        e.ticks = ticks;
                        e.started_s = secs;
                    }
                    None => {
                        let row = TimelineEvent {
                            name: FixedText::new(event),
                            instruction: FixedText::new(instruction),
                            resource: FixedText::new(resource),
                            start_tick: tick as u32,
                            ticks,
                            outcome: EventOutcome::Running.as_u8(),
                            started_s: secs,
                            ..TimelineEvent::default()
                        };
                        self.insert(row, true);
                    }
                }
            }
            Progress::End { event, outcome, .. } => {
                if let Some(e) = self.running(event) {
                    e.outcome = EventOutcome::Ok.as_u8();
                    e.ended = match outcome {
                        Outcome::Reached => EventEnd::Reached,
                        Outcome::Contact => EventEnd::Contact,
                    }
                    .as_u8();
                    e.ended_s = secs;
                }
            }
            Progress::Stretch { tick, duration } => {
                let s = &mut *self.sample;
                let mut n = (s.n_stretches as usize).min(TIMELINE_STRETCHES);
                if n == TIMELINE_STRETCHES {
                    s.stretches.copy_within(1..n, 0);
                    n -= 1;
                }
                s.stretches[n] = TimelineStretch {
                    tick,
                    duration_s: duration.as_secs_f64(),
                };
                s.n_stretches = (n + 1) as u32;
                s.stretch_count += 1;
                s.stretched_s += duration.as_secs_f64();
            }
        }
    }

    /// The earliest running occurrence of `event`.
    fn running(&mut self, event: &str) -> Option<&mut TimelineEvent> {
        self.rows_mut()
            .iter_mut()
            .find(|e| outcome_of(e) == EventOutcome::Running && e.name.as_str() == event)
    }

    /// Closes the timeline at `now_ns` with the run's result.
    pub fn finish(&mut self, result: &Result<(), RunError>, now_ns: u64) {
        let secs = self.seconds(now_ns);
        self.sample.time_ns = now_ns;
        self.sample.elapsed_s = secs;
        if let Err(RunError::Occurrence { event, tick, .. }) = result {
            // Failed while running, or refused as it started (still pending).
            let rows = self.rows_mut();
            let named = |e: &TimelineEvent| e.name.as_str() == event;
            let at = rows
                .iter()
                .position(|e| named(e) && outcome_of(e) == EventOutcome::Running)
                .or_else(|| {
                    rows.iter().position(|e| {
                        named(e)
                            && outcome_of(e) == EventOutcome::Pending
                            && u64::from(e.start_tick) == *tick
                    })
                });
            if let Some(e) = at.map(|i| &mut rows[i]) {
                e.outcome = EventOutcome::Failed.as_u8();
                e.failing = 1;
                e.ended_s = secs;
            }
        }
        for e in self.rows_mut() {
            match outcome_of(e) {
                EventOutcome::Running => {
                    e.outcome = EventOutcome::Aborted.as_u8();
                    e.ended_s = secs;
                }
                EventOutcome::Pending => e.outcome = EventOutcome::Skipped.as_u8(),
                _ => {}
            }
        }
        match result {
            Ok(()) => self.sample.state = RunState::Ok.as_u8(),
            Err(e) => {
                self.sample.state = RunState::Failed.as_u8();
                self.sample.error.set(&e.to_string());
            }
        }
    }
}

/// What the run's thread hands the publishing thread.
#[derive(Debug)]
struct Shared {
    sample: Box<DialTimeline>,
    dirty: bool,
    done: bool,
}

/// Publishes a [`Timeline`] on `dial/timeline` from its own thread (its own
/// iceoryx2 node): every [`TimelinePublisher::update`] marks it changed,
/// and the thread sends the newest at most [`MAX_RATE_HZ`] times a second.
#[derive(Debug)]
pub struct TimelinePublisher {
    shared: Arc<(Mutex<Shared>, Condvar)>,
    thread: Option<JoinHandle<u64>>,
}

impl TimelinePublisher {
    /// Starts the publishing thread on the set of `prefix`; `Err` says why
    /// the service could not be opened (the run goes on without it).
    pub fn start(prefix: &str, first: &Timeline) -> anyhow::Result<Self> {
        let shared = Arc::new((
            Mutex::new(Shared {
                sample: first.sample.clone(),
                dirty: true,
                done: false,
            }),
            Condvar::new(),
        ));
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), String>>();
        let prefix = prefix.to_string();
        let theirs = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("dial-timeline".into())
            .spawn(move || publish_loop(&prefix, &theirs, &ready_tx))?;
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(Self {
                shared,
                thread: Some(thread),
            }),
            Ok(Err(e)) => {
                let _ = thread.join();
                anyhow::bail!("{e}")
            }
            Err(_) => {
                let _ = thread.join();
                anyhow::bail!("the timeline thread ended before it opened the service")
            }
        }
    }

    /// Hands over the timeline as it stands now.
    pub fn update(&self, t: &Timeline) {
        let (lock, cv) = &*self.shared;
        if let Ok(mut s) = lock.lock() {
            *s.sample = *t.sample;
            s.dirty = true;
            cv.notify_one();
        }
    }

    /// Publishes the final timeline and stops the thread; returns the
    /// publishes that failed.
    pub fn finish(mut self, t: &Timeline) -> u64 {
        {
            let (lock, cv) = &*self.shared;
            if let Ok(mut s) = lock.lock() {
                *s.sample = *t.sample;
                s.dirty = true;
                s.done = true;
                cv.notify_one();
            }
        }
        self.thread.take().and_then(|h| h.join().ok()).unwrap_or(0)
    }
}

impl Drop for TimelinePublisher {
    fn drop(&mut self) {
        if let Some(h) = self.thread.take() {
            let (lock, cv) = &*self.shared;
            if let Ok(mut s) = lock.lock() {
                s.done = true;
                cv.notify_one();
            }
            let _ = h.join();
        }
    }
}

/// The publishing thread: waits for a change, sends the newest sample,
/// then rests for one period. Returns the publishes that failed.
fn publish_loop(
    prefix: &str,
    shared: &(Mutex<Shared>, Condvar),
    ready: &std::sync::mpsc::Sender<Result<(), String>>,
) -> u64 {
    let opened = dex_runtime::ipc::Ipc::open(NODE, prefix).and_then(|ipc| {
        let p = ipc.publisher::<DialTimeline>(&services::DIAL_TIMELINE)?;
        Ok((ipc, p))
    });
    let (_ipc, publisher) = match opened {
        Ok(o) => {
            let _ = ready.send(Ok(()));
            o
        }
        Err(e) => {
            let _ = ready.send(Err(format!("{}: {e}", services::DIAL_TIMELINE.name)));
            return 0;
        }
    };
    let period = Duration::from_secs(1) / MAX_RATE_HZ;
    let mut local = Box::<DialTimeline>::default();
    let mut seq = 0u64;
    let mut failed = 0u64;
    let (lock, cv) = shared;
    loop {
        let done = {
            let Ok(mut s) = lock.lock() else {
                return failed;
            };
            while !s.dirty && !s.done {
                s = match cv.wait(s) {
                    Ok(s) => s,
                    Err(_) => return failed,
                };
            }
            let had = s.dirty;
            if had {
                *local = *s.sample;
                s.dirty = false;
            }
            if !had {
                return failed;
            }
            s.done
        };
        seq += 1;
        local.seq = seq;
        local.time_ns = monotonic_ns();
        let sent = publisher
            .loan_uninit()
            .map(|s| s.write_payload(*local))
            .map_err(|_| ())
            .and_then(|s| s.send().map_err(|_| ()));
        if sent.is_err() {
            failed += 1;
        }
        if done {
            return failed;
        }
        std::thread::sleep(period);
    }
}

#[cfg(test)]
#[path = "timeline_tests.rs"]
mod tests;
