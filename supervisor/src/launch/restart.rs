//! The restart policy of `dexctl up`: the first restart at once, then
//! exponential back-off, and at most
//! `max_restarts` restarts of one process within a sliding window, after
//! which the whole set stops. Pure logic with time passed in, so tests drive
//! it deterministically.

use std::collections::VecDeque;
use std::time::Duration;

/// What to do about a process that died.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    /// Restart it after this delay.
    RestartAfter(Duration),
    /// Too many restarts in the window: stop the set.
    GiveUp { restarts_in_window: usize },
}

/// Restart bookkeeping for one process.
#[derive(Debug, Clone)]
pub struct RestartPolicy {
    max_restarts: usize,
    window: Duration,
    initial: Duration,
    max: Duration,
    /// Times (since an arbitrary epoch) of the restarts inside the window.
    history: VecDeque<Duration>,
}

impl RestartPolicy {
    /// At most `max_restarts` in `window`; the first restart in the window
    /// at once, then after `initial`, 2·`initial`, … up to `max`.
    pub fn new(max_restarts: u32, window: Duration, initial: Duration, max: Duration) -> Self {
        Self {
            max_restarts: max_restarts as usize,
            window,
            initial,
            max,
            history: VecDeque::new(),
        }
    }

    /// The process died at `now`: restart (after how long) or give up.
    pub fn on_death(&mut self, now: Duration) -> Decision {
        while let Some(&t) = self.history.front() {
            if now.saturating_sub(t) > self.window {
                self.history.pop_front();
            } else {
                break;
            }
        }
        if self.history.len() >= self.max_restarts {
            return Decision::GiveUp {
                restarts_in_window: self.history.len(),
            };
        }
        let n = self.history.len() as u32;
        self.history.push_back(now);
        // The first death within the window restarts at once: what the
        // process left running on its device (a program on the arm) goes on
        // until its successor stops it. A process that dies again backs off.
        let delay = match n {
            0 => Duration::ZERO,
            n => self
                .initial
                .saturating_mul(1u32 << (n - 1).min(16))
                .min(self.max),
        };
        Decision::RestartAfter(delay)
    }

    /// The sliding window.
    pub fn window(&self) -> Duration {
        self.window
    }

    /// Restarts inside the window as of the last death.
    pub fn recent_restarts(&self) -> usize {
        self.history.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(x: u64) -> Duration {
        Duration::from_secs(x)
    }

    #[test]
    fn restarts_at_once_then_backs_off_exponentially_then_gives_up_after_five_in_a_minute() {
        let mut p = RestartPolicy::new(5, s(60), Duration::from_millis(250), s(8));
        let delays: Vec<_> = (0..5).map(|i| p.on_death(s(i))).collect();
        assert_eq!(
            delays,
            [0, 250, 500, 1000, 2000]
                .map(|ms| Decision::RestartAfter(Duration::from_millis(ms)))
                .to_vec()
        );
        assert_eq!(
            p.on_death(s(5)),
            Decision::GiveUp {
                restarts_in_window: 5
            }
        );
    }

    #[test]
    fn restarts_older_than_the_window_are_forgotten() {
        let mut p = RestartPolicy::new(2, s(60), s(1), s(8));
        assert_eq!(p.on_death(s(0)), Decision::RestartAfter(s(0)));
        assert_eq!(p.on_death(s(10)), Decision::RestartAfter(s(1)));
        assert!(matches!(p.on_death(s(20)), Decision::GiveUp { .. }));
        // 71 s: both earlier restarts have left the window.
        assert_eq!(p.on_death(s(71)), Decision::RestartAfter(s(0)));
    }

    #[test]
    fn delay_is_capped() {
        let mut p = RestartPolicy::new(100, s(1000), s(1), s(8));
        let last = (0..10).map(|i| p.on_death(s(i))).last();
        assert_eq!(last, Some(Decision::RestartAfter(s(8))));
    }
}
