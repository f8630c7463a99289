//! One measured quantity of a path: its histogram (ns, hdrhistogram, three
//! significant digits), the samples in time order for the time-series plot,
//! and the probes that got no answer.

use hdrhistogram::Histogram;

/// Percentiles every table, JSON document and baseline comparison shows.
pub const QUANTILES: [(&str, f64); 4] = [
    ("p50", 0.50),
    ("p90", 0.90),
    ("p99", 0.99),
    ("p99.9", 0.999),
];

/// A measured figure.
#[derive(Debug, Clone)]
pub struct Figure {
    /// Figure name (`command-can`, `arm-rt-jitter` …).
    pub name: String,
    /// What was measured, from what to what.
    pub what: String,
    /// Latencies, ns.
    pub hist: Histogram<u64>,
    /// (seconds since the run started, latency µs), in measurement order.
    pub series: Vec<(f64, f64)>,
    /// Probes sent that were never matched (lost or timed out).
    pub lost: u64,
}

impl Figure {
    /// An empty figure.
    pub fn new(name: &str, what: &str) -> Self {
        Self {
            name: name.to_string(),
            what: what.to_string(),
            // 1 ns .. 1 h: sigfig 3 keeps 0.1 % resolution over that range.
            hist: Histogram::new_with_bounds(1, 3_600_000_000_000, 3)
                .unwrap_or_else(|_| Histogram::new(3).unwrap_or_else(|_| unreachable!())),
            series: Vec::new(),
            lost: 0,
        }
    }

    /// Records one latency of `ns` nanoseconds, measured `at_s` into the run.
    pub fn record(&mut self, ns: u64, at_s: f64) {
        let v = ns.clamp(1, self.hist.high());
        // Within the bounds, so saturating_record never drops it.
        self.hist.saturating_record(v);
        self.series.push((at_s, ns as f64 / 1e3));
    }

    /// Samples recorded.
    pub fn samples(&self) -> u64 {
        self.hist.len()
    }

    /// The quantile `q` in µs (NaN when empty).
    pub fn quantile_us(&self, q: f64) -> f64 {
        if self.hist.is_empty() {
            f64::NAN
        } else {
            self.hist.value_at_quantile(q) as f64 / 1e3
        }
    }

    /// The largest sample, µs (NaN when empty).
    pub fn max_us(&self) -> f64 {
        if self.hist.is_empty() {
            f64::NAN
        } else {
            self.hist.max() as f64 / 1e3
        }
    }

    /// The figures of the table: p50, p90, p99, p99.9, max (µs).
    pub fn summary_us(&self) -> [(&'static str, f64); 5] {
        let q = QUANTILES.map(|(n, q)| (n, self.quantile_us(q)));
        [q[0], q[1], q[2], q[3], ("max", self.max_us())]
    }
}

/// A run's clock: seconds since it started, on `CLOCK_MONOTONIC`.
#[derive(Debug, Clone, Copy)]
pub struct RunClock {
    /// Start, ns.
    pub start_ns: u64,
}

impl RunClock {
    /// A clock started now.
    pub fn start() -> Self {
        Self {
            start_ns: shm_layout::monotonic_ns(),
        }
    }

    /// Seconds from the start to monotonic time `ns`.
    pub fn at(&self, ns: u64) -> f64 {
        ns.saturating_sub(self.start_ns) as f64 / 1e9
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_a_known_distribution() {
        let mut f = Figure::new("t", "test");
        for i in 1..=1000u64 {
            f.record(i * 1000, 0.0);
        }
        assert_eq!(f.samples(), 1000);
        assert!((f.quantile_us(0.5) - 500.0).abs() < 1.0);
        assert!((f.quantile_us(0.99) - 990.0).abs() < 1.0);
        assert!((f.max_us() - 1000.0).abs() < 1.0);
    }

    #[test]
    fn empty_figure_reports_nan() {
        let f = Figure::new("t", "test");
        assert!(f.quantile_us(0.5).is_nan());
        assert_eq!(f.samples(), 0);
    }
}
