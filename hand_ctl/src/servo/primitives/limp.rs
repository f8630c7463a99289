//! LIMP: the joints of its mask follow an outside push (their desired angle
//! is where they are measured), for a duration or until replaced.

use shm_layout::JointMask;
use shm_layout::hand::{HandCommand, Outcome};

use super::{BuildView, End, StepView};
use crate::servo::{Inputs, msg};

/// Limp joints.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Limp {
    joints: JointMask,
    /// Cycle it ends at (none: until replaced).
    end: Option<u64>,
}

impl Limp {
    pub(super) fn build(v: &BuildView<'_>, cmd: &HandCommand) -> Self {
        Self {
            joints: JointMask::from_bits(cmd.joint_mask),
            end: (cmd.duration_s > 0.0).then(|| v.now.cycle + v.cycles(cmd.duration_s)),
        }
    }

    pub(super) fn step(&mut self, v: &mut StepView<'_>, inp: &Inputs) -> Option<End> {
        for (f, j) in self.joints.iter() {
            v.desired[f][j] = inp.joint_rad[f][j];
        }
        self.end
            .is_some_and(|e| v.now.cycle >= e)
            .then(|| (Outcome::Reached, msg(format_args!("limp ended"))))
    }
}
