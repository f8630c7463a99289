//! Streamed joint targets (teleoperation): the newest target wins; a
//! stream not refreshed for more than `stream_stale_cycles` (30 ms by
//! default, `hand_ctl --stream-stale-ms`) holds where the fingers are
//! measured and ends.

use shm_layout::FingerMask;
use shm_layout::hand::{FingerJoints, HandCommand, Outcome};

use super::{BuildView, End, Limits, StepView, clamp_targets, merge};
use crate::servo::{Inputs, Msg, msg};

/// A stream of joint targets.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Stream {
    target: FingerJoints,
    pub(super) mask: FingerMask,
    /// Cycle of the newest target.
    last: u64,
}

impl Stream {
    pub(super) fn build(v: &BuildView<'_>, cmd: &HandCommand) -> Result<Self, Msg> {
        let mask = FingerMask::or_all(cmd.finger_mask);
        Ok(Self {
            target: merge(v.desired, &clamp_targets(&cmd.target_rad, v.limits)?, mask),
            mask,
            last: v.now.cycle,
        })
    }

    /// A newer target, taken at `cycle` (an unusable one is ignored).
    pub(super) fn update(&mut self, cmd: &HandCommand, cycle: u64, limits: &Limits) {
        if let Ok(t) = clamp_targets(&cmd.target_rad, limits) {
            self.mask = FingerMask::or_all(cmd.finger_mask);
            self.target = merge(&self.target, &t, self.mask);
            self.last = cycle;
        }
    }

    pub(super) fn step(&mut self, v: &mut StepView<'_>, inp: &Inputs) -> Option<End> {
        let stale = v.cfg.stream_stale_cycles;
        if v.now.cycle.saturating_sub(self.last) > stale {
            for f in self.mask.iter() {
                v.desired[f] = inp.joint_rad[f];
            }
            return Some((
                Outcome::Reached,
                msg(format_args!(
                    "stream stale for more than {stale} cycles: holding"
                )),
            ));
        }
        for f in self.mask.iter() {
            v.desired[f] = self.target[f];
        }
        None
    }
}
