//! Move until touch (the paper's `puma_mut_force` / `puma_mut_tact`): what
//! counts as a touch, and the descent it drives in the real-time path mode.
//!
//! The arm descends vertically (base −z; with the hand pointing down that is
//! the tool's approach direction, the paper's "tool −Z" in its tool frame)
//! at a slow constant speed, one increment per 28 ms cycle, until
//! - force: a monitored tendon pair's flexor − extensor differential has
//!   changed by more than the threshold since the descent began (the
//!   change, not the absolute value, so servo preload and gravity do not
//!   count as contact), or
//! - tactile: a pad reports contact with at least the required area,
//!
//! or the wrist reaches the floor height, which fails the request. A sense
//! that is not being published (no sample in the last 250 ms) stops the
//! descent and fails it too: the arm never descends blind.

use shm_layout::arm::{ArmCommand, TouchSense};
use shm_layout::hand::HandState;
use shm_layout::tactile::TactileScan;
use shm_layout::{FINGERS, JOINTS_PER_FINGER};

/// Descent speed when the request gives none, m/s.
pub const DEFAULT_SPEED_M_S: f64 = 0.01;
/// Fastest descent accepted, m/s (stopping within a cycle must stay gentle).
pub const MAX_SPEED_M_S: f64 = 0.05;
/// Force threshold when the request gives none, N (DIAL's 200 cN).
pub const DEFAULT_THRESHOLD_N: f64 = 2.0;
/// Floor below the start when the request gives none, m.
pub const DEFAULT_DEPTH_M: f64 = 0.1;
/// Largest force threshold accepted, N (well above any tendon's working
/// range: a larger one could never trigger, so the descent would go blind
/// to the floor).
pub const MAX_THRESHOLD_N: f64 = 100.0;
/// Taxels of one tactile pad: the largest pad area a touch can ask for.
pub const PAD_TAXELS: u16 = (shm_layout::tactile::PAD_SIDE * shm_layout::tactile::PAD_SIDE) as u16;
/// Wrist heights a floor may be given at, m (base frame): the PUMA 560's
/// flange cannot reach outside this band (shoulder 0.672 m up, reach < 0.9 m).
pub const FLOOR_RANGE_M: (f64, f64) = (-0.3, 1.6);

/// A move-until-touch request with its defaults filled in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TouchSpec {
    /// What senses the touch.
    pub sense: TouchSense,
    /// Tendon mask (docs/dial.md §7 layout).
    pub mask: u16,
    /// Force threshold, N.
    pub threshold_n: f64,
    /// Least pad area, taxels.
    pub area_taxels: u16,
    /// Descent speed, m/s.
    pub speed_m_s: f64,
    /// Lowest wrist height, m (NaN: [`DEFAULT_DEPTH_M`] below the start).
    pub floor_m: f64,
}

/// Checks one field: finite, not negative, at most `max` (`unit` for the message).
fn check_field(name: &str, v: f64, max: f64, unit: &str) -> Result<(), String> {
    if !v.is_finite() {
        return Err(format!(
            "{name}: {v} is not a finite number (expected 0 … {max} {unit})"
        ));
    }
    if v < 0.0 {
        return Err(format!(
            "{name}: {v} {unit} is negative (expected 0 … {max} {unit})"
        ));
    }
    if v > max {
        return Err(format!(
            "{name}: {v} {unit} is above the largest accepted, {max} {unit}"
        ));
    }
    Ok(())
}

impl TouchSpec {
    /// The request's parameters, defaults for zero fields. Fails, naming the
    /// field, on an unknown sense byte and on NaN, infinite, negative or
    /// absurd values (a threshold above [`MAX_THRESHOLD_N`], a speed above
    /// [`MAX_SPEED_M_S`], an area above a pad's [`PAD_TAXELS`], a floor
    /// outside [`FLOOR_RANGE_M`]): the CLI and the bridge check with it.
    pub fn from_command(c: &ArmCommand) -> Result<Self, String> {
        let sense = TouchSense::try_from(c.touch_sense).map_err(|e| format!("touch sense: {e}"))?;
        check_field("touch threshold", c.touch_threshold_n, MAX_THRESHOLD_N, "N")?;
        check_field("touch speed", c.touch_speed_m_s, MAX_SPEED_M_S, "m/s")?;
        if c.touch_area_taxels > PAD_TAXELS {
            return Err(format!(
                "touch area: {} taxels is more than a pad has ({PAD_TAXELS})",
                c.touch_area_taxels
            ));
        }
        let f = c.touch_floor_m;
        let (lo, hi) = FLOOR_RANGE_M;
        if !f.is_finite() {
            return Err(format!(
                "touch floor: {f} is not a finite height (expected {lo} … {hi} m, or 0 for {DEFAULT_DEPTH_M} m below the start)"
            ));
        }
        if f != 0.0 && !(lo..=hi).contains(&f) {
            return Err(format!(
                "touch floor: z = {f} m is outside the arm's reach ({lo} … {hi} m)"
            ));
        }
        let or = |v: f64, d: f64| if v > 0.0 { v } else { d };
        Ok(Self {
            sense,
            mask: if c.touch_tendon_mask == 0 {
                0xFFFF
            } else {
                c.touch_tendon_mask
            },
            threshold_n: or(c.touch_threshold_n, DEFAULT_THRESHOLD_N),
            area_taxels: c.touch_area_taxels.max(1),
            speed_m_s: or(c.touch_speed_m_s, DEFAULT_SPEED_M_S),
            floor_m: if f != 0.0 { f } else { f64::NAN },
        })
    }

    /// The increment for one 28 ms cycle (mm), straight down.
    pub fn increment_mm(&self) -> [f64; 6] {
        [0.0, 0.0, -self.speed_m_s * 28.0, 0.0, 0.0, 0.0]
    }
}

/// Watches the sensors for the touch.
#[derive(Debug, Clone)]
pub struct TouchWatch {
    spec: TouchSpec,
    baseline: Option<[[f64; JOINTS_PER_FINGER]; FINGERS]>,
}

fn diffs(h: &HandState) -> [[f64; JOINTS_PER_FINGER]; FINGERS] {
    let mut d = [[0.0; JOINTS_PER_FINGER]; FINGERS];
    for (f, row) in d.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = h.flexor_n[f][j] - h.extensor_n[f][j];
        }
    }
    d
}

impl TouchWatch {
    /// A watch for `spec`.
    pub fn new(spec: TouchSpec) -> Self {
        Self {
            spec,
            baseline: None,
        }
    }

    /// The spec.
    pub fn spec(&self) -> &TouchSpec {
        &self.spec
    }

    /// A new hand state: returns the touching (finger, joint, change in N)
    /// if a monitored tendon differential moved past the threshold. The
    /// first sample is the baseline.
    pub fn hand(&mut self, h: &HandState) -> Option<(usize, usize, f64)> {
        if self.spec.sense != TouchSense::Force {
            return None;
        }
        let d = diffs(h);
        let Some(base) = self.baseline else {
            self.baseline = Some(d);
            return None;
        };
        for f in 0..FINGERS {
            for j in 0..JOINTS_PER_FINGER {
                let change = d[f][j] - base[f][j];
                if self.spec.mask & (1 << (4 * f + j)) != 0 && change.abs() > self.spec.threshold_n
                {
                    return Some((f, j, change));
                }
            }
        }
        None
    }

    /// A new tactile scan: returns the finger whose pad is in contact.
    pub fn tactile(&self, s: &TactileScan) -> Option<usize> {
        if self.spec.sense != TouchSense::Tactile {
            return None;
        }
        s.pads
            .iter()
            .position(|p| p.contact != 0 && p.area_taxels >= self.spec.area_taxels)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd() -> ArmCommand {
        ArmCommand {
            request_id: 1,
            sent_ns: 0,
            kind: shm_layout::arm::ArmCommandKind::MoveUntilTouch.as_u8(),
            touch_sense: TouchSense::Force.as_u8(),
            touch_tendon_mask: 0x0010,
            touch_area_taxels: 0,
            _pad: 0,
            touch_threshold_n: 1.5,
            touch_speed_m_s: 0.0,
            touch_floor_m: 0.0,
            increment: [0.0; 6],
            text: shm_layout::FixedText::empty(),
        }
    }

    #[test]
    fn defaults_fill_zero_fields() {
        let s = TouchSpec::from_command(&cmd()).unwrap();
        assert_eq!(s.speed_m_s, DEFAULT_SPEED_M_S);
        assert!(s.floor_m.is_nan());
        assert_eq!(s.threshold_n, 1.5);
        assert!((s.increment_mm()[2] + 0.28).abs() < 1e-12);
        let mut bad = cmd();
        bad.touch_sense = 9;
        assert!(TouchSpec::from_command(&bad).is_err());
    }

    #[test]
    fn nan_infinite_negative_and_absurd_fields_are_refused_by_name() {
        type Set = fn(&mut ArmCommand);
        let cases: [(&str, Set); 10] = [
            ("touch threshold", |c| c.touch_threshold_n = f64::NAN),
            ("touch threshold", |c| c.touch_threshold_n = f64::INFINITY),
            ("touch threshold", |c| c.touch_threshold_n = -1.0),
            ("touch threshold", |c| c.touch_threshold_n = 1e300),
            ("touch speed", |c| c.touch_speed_m_s = f64::NAN),
            ("touch speed", |c| c.touch_speed_m_s = -0.01),
            ("touch speed", |c| c.touch_speed_m_s = 0.5),
            ("touch floor", |c| c.touch_floor_m = f64::NAN),
            ("touch floor", |c| c.touch_floor_m = -1e9),
            ("touch area", |c| c.touch_area_taxels = 257),
        ];
        for (field, set) in cases {
            let mut c = cmd();
            set(&mut c);
            let e = TouchSpec::from_command(&c).expect_err(field);
            assert!(e.starts_with(field), "{field}: {e}");
        }
        let mut ok = cmd();
        ok.touch_speed_m_s = MAX_SPEED_M_S;
        ok.touch_floor_m = 0.2;
        ok.touch_area_taxels = PAD_TAXELS;
        let s = TouchSpec::from_command(&ok).unwrap();
        assert_eq!(s.floor_m, 0.2);
    }

    #[test]
    fn only_a_change_on_a_monitored_tendon_counts() {
        let mut w = TouchWatch::new(TouchSpec::from_command(&cmd()).unwrap());
        let mut h = HandState::EMPTY;
        h.flexor_n[1][0] = 3.0; // preload on the monitored tendon (finger 1, joint 0)
        assert_eq!(w.hand(&h), None, "the first sample is the baseline");
        h.flexor_n[2][1] = 10.0; // not monitored
        assert_eq!(w.hand(&h), None);
        h.extensor_n[1][0] = 1.0; // change −1 N: under the threshold
        assert_eq!(w.hand(&h), None);
        h.extensor_n[1][0] = 2.0;
        assert_eq!(w.hand(&h), Some((1, 0, -2.0)));
    }
}
