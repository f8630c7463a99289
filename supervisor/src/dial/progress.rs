//! What the scheduler tells an observer while a run goes: each tick as it
//! begins, each occurrence as it starts and as it ends (with its outcome),
//! and each stretched tick. `dexctl run` prints these live, one line each
//! ([`Progress`]'s `Display`; not the ticks), and publishes them as
//! `dial/timeline` ([`super::timeline`]);
//! tests collect them. The report at the end holds the same facts after the
//! event; this is for watching a run that takes minutes.

use std::fmt;
use std::time::Duration;

use serde::Serialize;

use super::predicate::Outcome;

/// One thing that happened in a run, in the order it happened. Borrowed from
/// the program, so observing costs the engine nothing it does not have.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Progress<'a> {
    /// An occurrence was started, at the beginning of `tick`.
    Start {
        /// Its first tick (1-based, across the run).
        tick: u64,
        /// The event.
        event: &'a str,
        /// Its instruction.
        instruction: &'a str,
        /// What it drives (`hand`, `arm`, `finger 2`, …).
        resource: &'a str,
        /// The tick it must have completed by.
        last: u64,
    },
    /// An occurrence completed, seen in `tick` (before its last tick when a
    /// guarded move ends on contact; its last tick, or that tick's stretch,
    /// otherwise).
    End {
        /// The tick in which it was seen complete.
        tick: u64,
        /// The event.
        event: &'a str,
        /// How it ended.
        outcome: Outcome,
    },
    /// Tick `tick` began (before its occurrences start), at `period` per
    /// tick. Not printed by `dexctl run`; the timeline follows it.
    Tick {
        /// The tick (1-based, across the run).
        tick: u64,
        /// The tick period now.
        period: Duration,
    },
    /// `tick` stretched: the logical clock stood this long at its end.
    Stretch {
        /// The stretched tick.
        tick: u64,
        /// How long the clock stood.
        duration: Duration,
    },
}

impl fmt::Display for Progress<'_> {
    /// One line, no newline: `tick  15  start  grasp (grasp_force, hand)`,
    /// `tick  15  end    grasp: reached`, `tick  15  stretched 0.199 s`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Progress::Start {
                tick,
                event,
                instruction,
                resource,
                ..
            } => write!(
                f,
                "tick {tick:>3}  start  {event} ({instruction}, {resource})"
            ),
            Progress::End {
                tick,
                event,
                outcome,
            } => write!(f, "tick {tick:>3}  end    {event}: {}", outcome.as_str()),
            Progress::Tick { tick, period } => {
                write!(f, "tick {tick:>3}  begins ({:.3} s)", period.as_secs_f64())
            }
            Progress::Stretch { tick, duration } => write!(
                f,
                "tick {tick:>3}  stretched {:.3} s",
                duration.as_secs_f64()
            ),
        }
    }
}
