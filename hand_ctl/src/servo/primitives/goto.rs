//! GOTO MOVE: the desired position of the fingers it drives jumps to the
//! target; it ends when every joint is within the configured tolerance, or
//! fails at its deadline naming the joint furthest off (and whether the
//! tendon force limit held it there).

use shm_layout::hand::{FingerJoints, HandCommand, HandCommandKind, Outcome};
use shm_layout::{FINGERS, FingerMask, JOINTS_PER_FINGER, JointMask};

use super::{BuildView, Clamp, End, StepView, merge, with_clamp};
use crate::servo::{Inputs, Msg, msg};

/// A GOTO MOVE to `target`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Goto {
    target: FingerJoints,
    pub(super) mask: FingerMask,
    /// Cycle at which it fails if it has not arrived.
    deadline: u64,
    clamped: Option<Clamp>,
    /// Joints the tendon force limit held so far.
    tendon: JointMask,
}

impl Goto {
    /// The move `cmd` asks for (a pose's or the request's own targets).
    pub(super) fn build(
        v: &BuildView<'_>,
        kind: HandCommandKind,
        cmd: &HandCommand,
    ) -> Result<Self, Msg> {
        let (target, mask, clamped) = v.targets(kind, cmd)?;
        let timeout = if cmd.duration_s > 0.0 {
            cmd.duration_s
        } else {
            v.cfg.goto_timeout_s
        };
        Ok(Self {
            target: merge(v.desired, &target, mask),
            mask,
            deadline: v.now.cycle + v.cycles(timeout),
            clamped,
            tendon: JointMask::NONE,
        })
    }

    pub(super) fn step(&mut self, v: &mut StepView<'_>, inp: &Inputs) -> Option<End> {
        // The joint furthest from its target: error (rad), finger, joint.
        let mut worst = (0.0f64, 0usize, 0usize);
        for f in 0..FINGERS {
            if !self.mask.has(f) || v.frozen.has(f) {
                continue;
            }
            self.tendon.insert_finger(f, v.tendon_held[f]);
            v.desired[f] = self.target[f];
            for j in 0..JOINTS_PER_FINGER {
                let e = (inp.joint_rad[f][j] - self.target[f][j]).abs();
                if e > worst.0 {
                    worst = (e, f, j);
                }
            }
        }
        if worst.0 <= v.cfg.goto_tolerance_rad {
            return Some((Outcome::Reached, with_clamp("arrived", &self.clamped)));
        }
        if v.now.cycle < self.deadline {
            return None;
        }
        let (f, j) = (worst.1, worst.2);
        let note = if self.tendon.has(f, j) {
            msg(format_args!(
                "goto held by the tendon force limit: finger {f} joint {j} stopped {:.1}° from its target",
                worst.0.to_degrees()
            ))
        } else {
            msg(format_args!(
                "goto did not arrive: finger {f} joint {j} is {:.1}° from its target",
                worst.0.to_degrees()
            ))
        };
        Some((Outcome::Failed, note))
    }
}
