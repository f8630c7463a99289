//! GRASP WITH FORCE: the closing joints step toward their upper limits at
//! the configured speed until the monitored tendon pairs of each finger are
//! over the threshold (with a margin), and the grasp completes once every
//! monitored pair has stayed over it for [`GRASP_SETTLE_S`]. It fails, and
//! stops squeezing, when a finger closes to its limit without contact, a
//! closing joint stalls with no monitored contact, the fingers have all
//! stopped with a monitored pair still under the threshold, or its time
//! limit passes.

use shm_layout::hand::{HandCommand, Outcome};
use shm_layout::{FINGERS, FingerMask, JOINTS_PER_FINGER, JointMask};

use super::{BuildView, End, StepView};
use crate::servo::{Inputs, Msg, msg};

/// GRASP WITH FORCE stops a finger at this multiple of the threshold.
const GRASP_MARGIN: f64 = 1.25;
/// ... and completes once every monitored pair has been over the threshold this long (s).
const GRASP_SETTLE_S: f64 = 0.1;
/// How long every finger may sit stopped on contact with a monitored pair
/// still under threshold, or a closing joint stand short of its target with
/// no contact on the monitored pairs, before the grasp fails (s).
pub const GRASP_STALL_S: f64 = 0.5;
/// A grasp that has not completed after this long fails, unless the request
/// gives its own limit in `duration_s` (s).
pub const GRASP_TIME_LIMIT_S: f64 = 10.0;
/// A closing joint stands still when it gains less than this over
/// [`GRASP_STALL_S`] (rad) ...
const GRASP_PROGRESS_RAD: f64 = 0.01;
/// ... while its target is this far ahead of it (rad).
const GRASP_LAG_RAD: f64 = 0.05;
/// A closing joint is at its limit when its target is there and it is
/// measured this close to it (rad).
const AT_LIMIT_RAD: f64 = 0.05;
/// A finger whose closing joints have all been at their limits this long
/// closed without contact (s).
const AT_LIMIT_S: f64 = 0.2;

/// A grasp.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Grasp {
    closing: JointMask,
    monitored: JointMask,
    /// N.
    threshold: f64,
    /// Per finger: consecutive cycles with every closing joint at its limit.
    at_limit: [u32; FINGERS],
    /// Consecutive cycles with every monitored pair over threshold.
    held: u32,
    /// Consecutive cycles with every closing finger stopped on contact
    /// but some monitored pair still under threshold.
    stalled: u32,
    /// Per finger: the furthest its closing joints have got (sum, rad),
    /// and the cycles since they last gained [`GRASP_PROGRESS_RAD`].
    best: [f64; FINGERS],
    standing: [u32; FINGERS],
    /// Cycle at which the grasp fails if it has not completed.
    deadline: u64,
    limit_s: f64,
}

/// What one finger's closing did this cycle.
enum Closing {
    /// Not closing (no closing joints, or stopped over the threshold).
    Stopped,
    /// Closed a step.
    Moved,
}

impl Grasp {
    /// The grasp `cmd` asks for; refused without masks or a threshold.
    pub(super) fn build(v: &BuildView<'_>, cmd: &HandCommand) -> Result<Self, Msg> {
        if cmd.joint_mask == 0 || cmd.tendon_mask == 0 {
            return Err(msg(format_args!(
                "grasp_force needs a joint mask and a tendon mask (got {:#06x}, {:#06x})",
                cmd.joint_mask, cmd.tendon_mask
            )));
        }
        let threshold = cmd.force_threshold_n;
        if threshold.is_nan() || threshold <= 0.0 {
            return Err(msg(format_args!(
                "grasp_force threshold must be > 0 N (got {threshold})"
            )));
        }
        let limit_s = if cmd.duration_s > 0.0 {
            cmd.duration_s
        } else {
            GRASP_TIME_LIMIT_S
        };
        Ok(Self {
            closing: JointMask::from_bits(cmd.joint_mask),
            monitored: JointMask::from_bits(cmd.tendon_mask),
            threshold,
            at_limit: [0; FINGERS],
            held: 0,
            stalled: 0,
            best: [f64::NEG_INFINITY; FINGERS],
            standing: [0; FINGERS],
            deadline: v.now.cycle + v.cycles(limit_s),
            limit_s,
        })
    }

    pub(super) fn step(&mut self, v: &mut StepView<'_>, inp: &Inputs) -> Option<End> {
        let mut any_closing = false;
        // A finger of the grasp held for its node waits (its pairs do not
        // count as grasped); it rejoins when the node is back.
        let mut waiting = FingerMask::NONE;
        for f in 0..FINGERS {
            let drives = self.closing.of_finger(f) | self.monitored.of_finger(f);
            if drives != 0 && v.frozen.has(f) {
                waiting.insert(f);
                self.standing[f] = 0;
                self.best[f] = f64::NEG_INFINITY;
                continue;
            }
            match self.close_finger(v, inp, f) {
                Ok(Closing::Moved) => any_closing = true,
                Ok(Closing::Stopped) => {}
                Err(end) => return Some(end),
            }
        }
        let all_over = waiting.is_empty()
            && self
                .monitored
                .iter()
                .all(|(f, j)| inp.diff(f, j) > self.threshold);
        self.held = if all_over { self.held + 1 } else { 0 };
        // Every finger has stopped on contact, yet a monitored pair stays
        // under THRESHOLD (its joint is not the one the contact loads):
        // nothing will change, so say which pair instead of waiting for the
        // caller's timeout.
        self.stalled = if !any_closing && !all_over && waiting.is_empty() {
            self.stalled + 1
        } else {
            0
        };
        if let Some(end) = self.stalled_under_threshold(v, inp) {
            return Some(end);
        }
        if f64::from(self.held) >= GRASP_SETTLE_S * v.cfg.rate_hz {
            return Some((
                Outcome::Grasped,
                msg(format_args!(
                    "every monitored tendon pair over {:.2} N",
                    self.threshold
                )),
            ));
        }
        (v.now.cycle >= self.deadline).then(|| self.time_out(v, inp, waiting))
    }

    /// Closes finger `f`'s closing joints a step, unless a monitored pair is
    /// over the threshold; the grasp's end when it fails on it (closed to
    /// its limit without contact, or stalled).
    fn close_finger(
        &mut self,
        v: &mut StepView<'_>,
        inp: &Inputs,
        f: usize,
    ) -> Result<Closing, End> {
        let closing = self.closing.of_finger(f);
        let monitored = self.monitored.of_finger(f);
        if closing == 0 {
            return Ok(Closing::Stopped);
        }
        // Stop with a margin over THRESHOLD: the contact's damping fades once the
        // finger stops, and the force must stay over THRESHOLD after that.
        let stop_at = GRASP_MARGIN * self.threshold;
        let over =
            (0..JOINTS_PER_FINGER).any(|j| monitored & (1 << j) != 0 && inp.diff(f, j) > stop_at);
        if over {
            self.at_limit[f] = 0;
            self.standing[f] = 0;
            return Ok(Closing::Stopped);
        }
        let (all_at_limit, reach, lag) = close_joints(v, inp, f, closing);
        self.at_limit[f] = if all_at_limit {
            self.at_limit[f] + 1
        } else {
            0
        };
        if monitored != 0 && f64::from(self.at_limit[f]) > AT_LIMIT_S * v.cfg.rate_hz {
            return Err((
                Outcome::Failed,
                msg(format_args!(
                    "grasp_force: finger {f} closed to its limit without contact"
                )),
            ));
        }
        // A closing joint that stands short of its target with no monitored
        // pair loaded is blocked by something the grasp does not watch:
        // squeezing on would only load a tendon nobody reads.
        if reach > self.best[f] + GRASP_PROGRESS_RAD {
            self.best[f] = reach;
            self.standing[f] = 0;
        } else {
            self.standing[f] += 1;
        }
        if lag.0 > GRASP_LAG_RAD && f64::from(self.standing[f]) > GRASP_STALL_S * v.cfg.rate_hz {
            let j = lag.1;
            v.release(inp, self.closing);
            return Err((
                Outcome::Failed,
                msg(format_args!(
                    "grasp_force: finger {f} joint {j} stalled {:.1}° short of its target, no monitored contact",
                    lag.0.to_degrees()
                )),
            ));
        }
        Ok(Closing::Moved)
    }

    /// Fails when the fingers have all stopped for [`GRASP_STALL_S`] with a
    /// monitored pair under the threshold, naming the pair.
    fn stalled_under_threshold(&self, v: &StepView<'_>, inp: &Inputs) -> Option<End> {
        if f64::from(self.stalled) <= GRASP_STALL_S * v.cfg.rate_hz {
            return None;
        }
        let (f, j) = self
            .monitored
            .iter()
            .find(|&(f, j)| inp.diff(f, j) <= self.threshold)?;
        Some((
            Outcome::Failed,
            msg(format_args!(
                "grasp_force: fingers stopped on contact; finger {f} joint {j} pair stays at {:.2} N < {:.2} N",
                inp.diff(f, j),
                self.threshold
            )),
        ))
    }

    /// No grasp within the limit: stop squeezing and say why.
    fn time_out(&self, v: &mut StepView<'_>, inp: &Inputs, waiting: FingerMask) -> End {
        v.release(inp, self.closing);
        let limit_s = self.limit_s;
        let note = match waiting.first() {
            Some(f) => msg(format_args!(
                "grasp_force: no grasp within its {limit_s:.1} s limit: finger {f} faulted and held"
            )),
            None => msg(format_args!(
                "grasp_force: no grasp within its {limit_s:.1} s limit"
            )),
        };
        (Outcome::Failed, note)
    }
}

/// Steps finger `f`'s closing joints (bit j) toward their upper limits at
/// the grasp speed. Returns whether every one is at its limit, the sum of
/// their measured angles (rad), and the one furthest behind its target
/// (rad, joint).
fn close_joints(
    v: &mut StepView<'_>,
    inp: &Inputs,
    f: usize,
    closing: u8,
) -> (bool, f64, (f64, usize)) {
    let step = v.cfg.grasp_speed_rad_s / v.cfg.rate_hz;
    let mut all_at_limit = true;
    let mut reach = 0.0;
    let mut lag = (0.0f64, 0usize);
    for j in (0..JOINTS_PER_FINGER).filter(|j| closing & (1 << j) != 0) {
        let hi = v.limits[f][j].1;
        v.desired[f][j] = (v.desired[f][j] + step).min(hi);
        all_at_limit &= v.desired[f][j] >= hi && (inp.joint_rad[f][j] - hi).abs() < AT_LIMIT_RAD;
        reach += inp.joint_rad[f][j];
        let behind = v.desired[f][j] - inp.joint_rad[f][j];
        if behind > lag.0 {
            lag = (behind, j);
        }
    }
    (all_at_limit, reach, lag)
}
