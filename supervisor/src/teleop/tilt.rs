//! Tilt for height: the device's gravity vector (`/dexctl/accel`),
//! low-pass filtered, read as a pitch angle outside a dead zone.
//!
//! Convention of `/dexctl/accel fx fy fz`: the gravity vector in g in the
//! device's axes (x to the right of the screen, y towards its top edge, z
//! out of the screen), as iOS reports it: a device lying face up sends
//! `0 0 -1`. Raising the top edge by an angle a gives `0 -sin(a) -cos(a)`,
//! a pitch of +a, which raises the fingertips; lowering it lowers them. The
//! pitch is `atan2(-fy, hypot(fx, fz))`, so rolling the device sideways
//! does not read as pitch.
//!
//! The filter runs once per received sample, `g ← α·sample + (1−α)·g`
//! (the first sample initializes it), so its time constant is in samples,
//! as on the tablet that produced them. A filtered vector shorter than
//! [`MIN_GRAVITY_G`] (free fall, garbage) reads as no tilt.

use super::tuio::Attitude;

/// Below this filtered magnitude, g, the attitude is not trusted.
pub const MIN_GRAVITY_G: f64 = 0.3;

/// The tilt rule's numbers (manifest keys `tilt_alpha`, `tilt_dead_zone_deg`,
/// `tilt_speed_m_s`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltParams {
    /// Low-pass weight of a new sample, 0 < α ≤ 1.
    pub alpha: f64,
    /// No vertical motion within ± this pitch, degrees.
    pub dead_zone_deg: f64,
    /// Vertical speed outside the dead zone, m/s.
    pub speed_m_s: f64,
}

impl Default for TiltParams {
    fn default() -> Self {
        Self {
            alpha: 0.1,
            dead_zone_deg: 15.0,
            speed_m_s: 0.03,
        }
    }
}

/// The low-pass filtered gravity vector.
#[derive(Debug, Clone, Default)]
pub struct TiltFilter {
    g: Option<[f64; 3]>,
    last_received_ns: Option<u64>,
}

impl TiltFilter {
    /// Folds in `attitude` if it is a sample not seen before (the decoder's
    /// latest attitude can be passed on every cycle).
    pub fn update(&mut self, attitude: Option<Attitude>, alpha: f64) {
        let Some(a) = attitude else { return };
        if self.last_received_ns == Some(a.received_ns) {
            return;
        }
        self.last_received_ns = Some(a.received_ns);
        let s = a.g.map(f64::from);
        self.g = Some(match self.g {
            None => s,
            Some(g) => [0, 1, 2].map(|i| alpha * s[i] + (1.0 - alpha) * g[i]),
        });
    }

    /// When the last sample arrived, ns.
    pub fn last_received_ns(&self) -> Option<u64> {
        self.last_received_ns
    }

    /// The filtered pitch, degrees (positive: top edge raised).
    pub fn pitch_deg(&self) -> Option<f64> {
        let [fx, fy, fz] = self.g?;
        if (fx * fx + fy * fy + fz * fz).sqrt() < MIN_GRAVITY_G {
            return None;
        }
        Some((-fy).atan2(fx.hypot(fz)).to_degrees())
    }

    /// −1 (down), 0 (within the dead zone or no attitude) or +1 (up).
    pub fn vertical(&self, dead_zone_deg: f64) -> i8 {
        match self.pitch_deg() {
            Some(p) if p > dead_zone_deg => 1,
            Some(p) if p < -dead_zone_deg => -1,
            _ => 0,
        }
    }
}

/// The `/dexctl/accel` vector of a device pitched by `pitch_deg` (top edge
/// up positive), for traces and tests.
pub fn gravity_for_pitch(pitch_deg: f64) -> [f32; 3] {
    let a = pitch_deg.to_radians();
    [0.0, -a.sin() as f32, -a.cos() as f32]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(pitch_deg: f64, t: u64) -> Option<Attitude> {
        Some(Attitude {
            g: gravity_for_pitch(pitch_deg),
            received_ns: t,
        })
    }

    #[test]
    fn a_raised_top_edge_reads_as_positive_pitch() {
        let mut f = TiltFilter::default();
        f.update(sample(30.0, 1), 0.1);
        let p = f.pitch_deg().unwrap();
        assert!((p - 30.0).abs() < 1e-4, "{p}");
        assert_eq!(f.vertical(15.0), 1);
    }

    #[test]
    fn the_filter_converges_with_alpha_per_sample() {
        let mut f = TiltFilter::default();
        f.update(sample(0.0, 1), 0.1);
        f.update(sample(40.0, 2), 0.1);
        // One sample moves the vector a tenth of the way: about 4 degrees.
        let p1 = f.pitch_deg().unwrap();
        assert!((3.0..5.0).contains(&p1), "{p1}");
        assert_eq!(f.vertical(15.0), 0, "still inside the dead zone");
        for t in 3..60 {
            f.update(sample(40.0, t), 0.1);
        }
        let p = f.pitch_deg().unwrap();
        assert!((p - 40.0).abs() < 0.5, "{p}");
        assert_eq!(f.vertical(15.0), 1);
    }

    #[test]
    fn the_same_sample_passed_twice_is_filtered_once() {
        let mut f = TiltFilter::default();
        f.update(sample(0.0, 1), 0.1);
        f.update(sample(40.0, 2), 0.1);
        let once = f.pitch_deg();
        f.update(sample(40.0, 2), 0.1);
        assert_eq!(f.pitch_deg(), once);
    }

    #[test]
    fn the_dead_zone_holds_both_ways_and_negative_pitch_lowers() {
        let mut f = TiltFilter::default();
        f.update(sample(14.0, 1), 1.0);
        assert_eq!(f.vertical(15.0), 0);
        f.update(sample(-14.0, 2), 1.0);
        assert_eq!(f.vertical(15.0), 0);
        f.update(sample(-16.0, 3), 1.0);
        assert_eq!(f.vertical(15.0), -1);
    }

    #[test]
    fn rolling_sideways_is_not_pitch_and_free_fall_is_no_tilt() {
        let mut f = TiltFilter::default();
        let roll = 50f32.to_radians();
        f.update(
            Some(Attitude {
                g: [roll.sin(), 0.0, -roll.cos()],
                received_ns: 1,
            }),
            1.0,
        );
        assert!(f.pitch_deg().unwrap().abs() < 1e-4);
        f.update(
            Some(Attitude {
                g: [0.0, 0.05, 0.0],
                received_ns: 2,
            }),
            1.0,
        );
        assert_eq!(f.pitch_deg(), None);
        assert_eq!(f.vertical(15.0), 0);
    }
}
