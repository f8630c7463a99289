//! The loop's own measurements: period error (actual − scheduled start of a
//! cycle) and execution time per cycle in fixed histograms (allocated once,
//! never resized), the achieved rate over the last second, and overruns.

use hdrhistogram::Histogram;
use shm_layout::hand::LoopTiming;

/// Loop statistics; `record` never allocates.
#[derive(Debug)]
pub struct LoopStats {
    period_err: Histogram<u64>,
    exec: Histogram<u64>,
    round_trip: Histogram<u64>,
    write: Histogram<u64>,
    busy: Histogram<u64>,
    exec_cpu: Histogram<u64>,
    housekeeping: Histogram<u64>,
    period_ns: u64,
    overruns: u64,
    last_exec: u64,
    window_start_ns: u64,
    window_cycles: u64,
    rate_hz: f64,
    cached: LoopTiming,
}

/// Largest value the histograms hold (10 s in ns); larger ones saturate.
const MAX_NS: u64 = 10_000_000_000;

impl LoopStats {
    /// Statistics of a loop with period `period_ns`.
    pub fn new(period_ns: u64) -> Self {
        let h = || {
            Histogram::new_with_bounds(1, MAX_NS, 3)
                .unwrap_or_else(|_| Histogram::new(3).unwrap_or_else(|_| unreachable!()))
        };
        Self {
            period_err: h(),
            exec: h(),
            round_trip: h(),
            write: h(),
            busy: h(),
            exec_cpu: h(),
            housekeeping: h(),
            period_ns,
            overruns: 0,
            last_exec: 0,
            window_start_ns: 0,
            window_cycles: 0,
            rate_hz: 0.0,
            cached: LoopTiming::default(),
        }
    }

    /// One cycle: it started `period_err_ns` after its scheduled time, at
    /// `start_ns`, and its work took `exec_ns`.
    pub fn record(&mut self, start_ns: u64, period_err_ns: u64, exec_ns: u64) {
        let _ = self.period_err.record(period_err_ns.clamp(1, MAX_NS));
        let _ = self.exec.record(exec_ns.clamp(1, MAX_NS));
        self.last_exec = exec_ns;
        if exec_ns > self.period_ns {
            self.overruns += 1;
        }
        if self.window_start_ns == 0 {
            self.window_start_ns = start_ns;
        }
        self.window_cycles += 1;
        let span = start_ns.saturating_sub(self.window_start_ns);
        if span >= 1_000_000_000 {
            self.rate_hz = (self.window_cycles - 1) as f64 * 1e9 / span as f64;
            self.window_start_ns = start_ns;
            self.window_cycles = 1;
        }
    }

    /// One cycle's time in the bus, ns: `round_trip` from SYNC to the last
    /// state frame (the bus and the nodes), `write` inside the SYNC and
    /// command writes (the transport: on loopback UDP this includes waking
    /// the receiver).
    /// Call it after [`LoopStats::record`] of the same cycle.
    pub fn record_bus(&mut self, round_trip: u64, write: u64) {
        let _ = self.round_trip.record(round_trip.clamp(1, MAX_NS));
        let _ = self.write.record(write.clamp(1, MAX_NS));
        let _ = self.busy.record((self.last_exec + write).clamp(1, MAX_NS));
    }

    /// Busy time percentile (ns): execution plus bus writes, the cycle's
    /// time but for the wait for the nodes.
    pub fn busy_quantile_ns(&self, q: f64) -> u64 {
        self.busy.value_at_quantile(q)
    }

    /// Bus write time percentile (ns).
    pub fn write_quantile_ns(&self, q: f64) -> u64 {
        self.write.value_at_quantile(q)
    }

    /// SYNC-to-state round trip percentile (ns).
    pub fn round_trip_quantile_ns(&self, q: f64) -> u64 {
        self.round_trip.value_at_quantile(q)
    }

    /// Counts an overrun of the schedule (a cycle started a period late).
    /// One cycle's execution in the loop thread's own CPU time (ns): the
    /// same stretches as the execution, on `CLOCK_THREAD_CPUTIME_ID`, which
    /// does not run while the thread is preempted or its virtual CPU is not
    /// scheduled by the host (steal time). Recorded only with
    /// `LoopConfig::cpu_time`.
    pub fn record_exec_cpu(&mut self, ns: u64) {
        let _ = self.exec_cpu.record(ns.clamp(1, MAX_NS));
    }

    /// The time after `hand/state` is published spent on the heartbeat and
    /// the published figures (ns).
    pub fn record_housekeeping(&mut self, ns: u64) {
        let _ = self.housekeeping.record(ns.clamp(1, MAX_NS));
    }

    /// Housekeeping time percentile (ns).
    pub fn housekeeping_quantile_ns(&self, q: f64) -> u64 {
        self.housekeeping.value_at_quantile(q)
    }

    /// Largest housekeeping time (ns).
    pub fn housekeeping_max_ns(&self) -> u64 {
        self.housekeeping.max()
    }

    /// Execution CPU time percentile (ns); 0 when not measured.
    pub fn exec_cpu_quantile_ns(&self, q: f64) -> u64 {
        if self.exec_cpu.is_empty() {
            0
        } else {
            self.exec_cpu.value_at_quantile(q)
        }
    }

    /// Largest execution CPU time (ns).
    pub fn exec_cpu_max_ns(&self) -> u64 {
        self.exec_cpu.max()
    }

    pub fn overrun(&mut self) {
        self.overruns += 1;
    }

    /// Recomputes the published figures (walks the histograms: call it a
    /// few times a second, not every cycle).
    pub fn refresh(&mut self) -> LoopTiming {
        let us = |v: u64| v as f64 / 1000.0;
        self.cached = LoopTiming {
            rate_hz: self.rate_hz,
            period_err_p50_us: us(self.period_err.value_at_quantile(0.5)),
            period_err_p99_us: us(self.period_err.value_at_quantile(0.99)),
            period_err_max_us: us(self.period_err.max()),
            exec_p99_us: us(self.exec.value_at_quantile(0.99)),
            overruns: self.overruns,
        };
        self.cached
    }

    /// The figures as of the last [`LoopStats::refresh`].
    pub fn figures(&self) -> LoopTiming {
        self.cached
    }

    /// Execution time percentile (ns).
    pub fn exec_quantile_ns(&self, q: f64) -> u64 {
        self.exec.value_at_quantile(q)
    }
    /// Largest execution time (ns).
    pub fn exec_max_ns(&self) -> u64 {
        self.exec.max()
    }
    /// Period error percentile (ns).
    pub fn period_err_quantile_ns(&self, q: f64) -> u64 {
        self.period_err.value_at_quantile(q)
    }
    /// Largest period error (ns).
    pub fn period_err_max_ns(&self) -> u64 {
        self.period_err.max()
    }
    /// Cycles recorded.
    pub fn count(&self) -> u64 {
        self.exec.len()
    }
}

/// Worst-case bus load at `rate_hz` cycles per second: 17 frames per cycle
/// (1 SYNC of 2 bytes, 4 commands and 12 state frames of 8 bytes) with
/// worst-case bit stuffing, over `bitrate` bit/s. 1.0 = the bus is full.
pub fn bus_load(rate_hz: f64, bitrate: f64) -> f64 {
    let sync = crate::bus::CanFrame::new(0x80, &[0, 0]).worst_case_bits();
    let full = crate::bus::CanFrame::new(0x100, &[0; 8]).worst_case_bits();
    f64::from(sync + 16 * full) * rate_hz / bitrate
}

/// The highest cycle rate the bus carries at `bitrate` (worst case).
pub fn max_rate_hz(bitrate: f64) -> f64 {
    1.0 / bus_load(1.0, bitrate)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bus_load_matches_the_protocol_figures() {
        let load = bus_load(250.0, 1e6);
        assert!(load > 0.5 && load < 0.6, "{load}");
        let max = max_rate_hz(1e6);
        assert!((430.0..450.0).contains(&max), "{max}");
    }

    #[test]
    fn rate_and_percentiles() {
        let mut s = LoopStats::new(4_000_000);
        for i in 0..600u64 {
            s.record(i * 4_000_000, 10_000 + i, 20_000);
        }
        let t = s.refresh();
        assert!((t.rate_hz - 250.0).abs() < 0.5, "{}", t.rate_hz);
        assert!(t.period_err_p50_us > 9.0 && t.period_err_p50_us < 11.0);
        assert!((t.exec_p99_us - 20.0).abs() < 0.1);
        assert_eq!(t.overruns, 0);
    }
}
