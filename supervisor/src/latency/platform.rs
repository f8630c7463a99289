//! The platform itself, in the same run: a cyclictest-style thread that
//! sleeps to absolute 1 ms deadlines on `CLOCK_MONOTONIC` (at SCHED_FIFO 90
//! when permitted) and records how late it wakes, so each path's figures can
//! be read against what this machine allows a real-time thread.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use super::figure::{Figure, RunClock};

/// Wake-up period, ns.
const PERIOD_NS: i64 = 1_000_000;

/// The running measurement.
#[derive(Debug)]
pub struct WakeUp {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<(Figure, bool)>,
}

fn now() -> libc::timespec {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime only writes the timespec behind the valid pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts
}

fn ns(ts: &libc::timespec) -> i64 {
    ts.tv_sec * 1_000_000_000 + ts.tv_nsec
}

fn ts(ns: i64) -> libc::timespec {
    libc::timespec {
        tv_sec: ns / 1_000_000_000,
        tv_nsec: ns % 1_000_000_000,
    }
}

impl WakeUp {
    /// Starts the thread.
    pub fn start(clock: RunClock) -> std::io::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let thread = std::thread::Builder::new()
            .name("latency-wakeup".into())
            .spawn(move || {
                let param = libc::sched_param { sched_priority: 90 };
                // SAFETY: plain system call on the calling thread with a valid sched_param.
                let fifo = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0;
                let mut fig = Figure::new(
                    "wake-up",
                    "a sleeping thread's wake-up past its absolute 1 ms deadline",
                );
                let mut next = ns(&now()) + PERIOD_NS;
                while !s.load(Ordering::Relaxed) {
                    let deadline = ts(next);
                    // SAFETY: absolute sleep on a valid timespec; no remainder is asked for.
                    unsafe {
                        libc::clock_nanosleep(
                            libc::CLOCK_MONOTONIC,
                            libc::TIMER_ABSTIME,
                            &deadline,
                            std::ptr::null_mut(),
                        )
                    };
                    let woke = ns(&now());
                    let late = (woke - next).max(0) as u64;
                    fig.record(late, clock.at(woke as u64));
                    next += PERIOD_NS;
                    if woke > next + 10 * PERIOD_NS {
                        // Stalled for many periods: start afresh, as cyclictest does.
                        next = woke + PERIOD_NS;
                    }
                }
                (fig, fifo)
            })?;
        Ok(Self { stop, thread })
    }

    /// Stops it; the figure and whether it ran at SCHED_FIFO.
    pub fn finish(self) -> Option<(Figure, bool)> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().ok()
    }
}
