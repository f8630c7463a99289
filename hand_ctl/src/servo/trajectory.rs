//! Minimum-jerk interpolation: s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ for τ = t / T in
//! [0, 1], zero velocity and acceleration at both ends. Joint trajectories
//! blend joint angles with it; fingertip trajectories move along the straight
//! line in the palm frame with it.

use shm_layout::JOINTS_PER_FINGER;
use shm_layout::hand::FingerJoints;

/// Progress 0..1 of a minimum-jerk motion at fraction `tau` of its duration.
pub fn min_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

/// A joint-space minimum-jerk motion counted in servo cycles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointTrajectory {
    /// Start angles (rad).
    pub start: FingerJoints,
    /// End angles (rad).
    pub end: FingerJoints,
    /// Cycle at which the motion starts.
    pub start_cycle: u64,
    /// Cycles it lasts (≥ 1).
    pub cycles: u64,
}

impl JointTrajectory {
    /// Progress (0..1) at `cycle`.
    pub fn progress(&self, cycle: u64) -> f64 {
        let k = cycle.saturating_sub(self.start_cycle) as f64;
        min_jerk(k / self.cycles.max(1) as f64)
    }

    /// Finger `f`'s angles at `cycle`.
    pub fn at(&self, f: usize, cycle: u64) -> [f64; JOINTS_PER_FINGER] {
        let s = self.progress(cycle);
        core::array::from_fn(|j| self.start[f][j] + s * (self.end[f][j] - self.start[f][j]))
    }

    /// Whether `cycle` is at or past the end.
    pub fn done(&self, cycle: u64) -> bool {
        cycle >= self.start_cycle + self.cycles.max(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_jerk_ends_are_flat_and_the_middle_is_half() {
        assert_eq!(min_jerk(0.0), 0.0);
        assert_eq!(min_jerk(1.0), 1.0);
        assert!((min_jerk(0.5) - 0.5).abs() < 1e-12);
        let h = 1e-4;
        assert!((min_jerk(h) - min_jerk(0.0)) / h < 1e-3);
        assert!((min_jerk(1.0) - min_jerk(1.0 - h)) / h < 1e-3);
        let mut last = 0.0;
        for i in 0..=100 {
            let s = min_jerk(f64::from(i) / 100.0);
            assert!(s >= last);
            last = s;
        }
    }
}
