//! TRAJECTORY MOVE, in joint space (minimum jerk from the desired angles to
//! the targets) and of fingertips (minimum jerk along the straight line in
//! the palm frame, solved by IK every cycle). Both run on the task's motion
//! clock, which stands while their fingers are paused.

use nalgebra::Point3;
use shm_layout::hand::{HandCommand, HandCommandKind, Outcome};
use shm_layout::{FINGERS, FingerMask};

use super::{BuildView, Clamp, End, StepView, with_clamp};
use crate::servo::trajectory::{JointTrajectory, min_jerk};
use crate::servo::{Msg, msg};

/// Per-cycle fingertip IK along a Cartesian path.
const TRACKING: kinematics::IkOptions = kinematics::IkOptions::tracking();

/// A joint-space trajectory.
#[derive(Debug, Clone, Copy)]
pub(crate) struct JointMove {
    traj: JointTrajectory,
    pub(super) mask: FingerMask,
    clamped: Option<Clamp>,
}

impl JointMove {
    /// The move `cmd` asks for (a pose's or the request's own targets).
    pub(super) fn build(
        v: &BuildView<'_>,
        kind: HandCommandKind,
        cmd: &HandCommand,
    ) -> Result<Self, Msg> {
        let (target, mask, clamped) = v.targets(kind, cmd)?;
        Ok(Self {
            traj: v.trajectory(&target, mask, cmd.duration_s),
            mask,
            clamped,
        })
    }

    pub(super) fn step(&mut self, v: &mut StepView<'_>) -> Option<End> {
        let motion = v.now.motion;
        for f in self.mask.iter() {
            v.desired[f] = self.traj.at(f, motion);
        }
        self.traj.done(motion).then(|| {
            (
                Outcome::Reached,
                with_clamp("trajectory ended", &self.clamped),
            )
        })
    }
}

/// Fingertips along straight lines in the palm frame.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TipMove {
    from: [Point3<f64>; FINGERS],
    to: [Point3<f64>; FINGERS],
    pub(super) mask: FingerMask,
    start_cycle: u64,
    cycles: u64,
}

impl TipMove {
    /// The move `cmd` asks for; refused when a target is out of reach.
    pub(super) fn build(v: &BuildView<'_>, cmd: &HandCommand) -> Result<Self, Msg> {
        let mask = FingerMask::or_all(cmd.finger_mask);
        let mut from = [Point3::origin(); FINGERS];
        let mut to = [Point3::origin(); FINGERS];
        for f in 0..FINGERS {
            from[f] = v.tip(f, &v.desired[f]);
            to[f] = from[f];
            if !mask.has(f) {
                continue;
            }
            let p = cmd.tip_m[f];
            let target = Point3::new(p[0], p[1], p[2]);
            if let Err(e) = v.robot.fingertip_ik(f, &target, &v.desired[f]) {
                return Err(match e {
                    kinematics::IkError::Unreachable { residual_m, .. } => msg(format_args!(
                        "finger {f}: fingertip target ({:.1}, {:.1}, {:.1}) mm is out of reach by {:.1} mm",
                        p[0] * 1e3,
                        p[1] * 1e3,
                        p[2] * 1e3,
                        residual_m * 1e3
                    )),
                    other => msg(format_args!("finger {f}: {other}")),
                });
            }
            to[f] = target;
        }
        Ok(Self {
            from,
            to,
            mask,
            start_cycle: v.now.motion,
            cycles: v.cycles(cmd.duration_s),
        })
    }

    pub(super) fn step(&mut self, v: &mut StepView<'_>) -> Option<End> {
        let k = v.now.motion.saturating_sub(self.start_cycle);
        let progress = min_jerk(k as f64 / self.cycles.max(1) as f64);
        for f in self.mask.iter() {
            let p = self.from[f] + (self.to[f] - self.from[f]) * progress;
            let seed = v.desired[f];
            // A few light iterations from last cycle's answer track the path;
            // the full solve (fallback seeds) only if they do not converge.
            let solved = match v.robot.fingertip_ik_with(f, &p, &seed, &TRACKING) {
                Ok(q) => Ok(q),
                Err(_) => {
                    *v.ik_full_solves += 1;
                    v.robot.fingertip_ik(f, &p, &seed)
                }
            };
            v.desired[f] = match solved {
                Ok(q) => q,
                Err(kinematics::IkError::Unreachable { best, .. }) => {
                    *v.ik_misses += 1;
                    best
                }
                Err(_) => seed,
            };
        }
        (k >= self.cycles).then(|| (Outcome::Reached, msg(format_args!("fingertips arrived"))))
    }
}
