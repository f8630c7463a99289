//! GUARDED MOVE: a joint trajectory that stops finger by finger on contact
//! (position error of the fingertip, a change of a tendon differential, or
//! the tactile pad), and ends when every finger it drives has stopped or
//! arrived.

use shm_layout::hand::{ContactKind, FingerJoints, HandCommand, Outcome, RequestStatus};
use shm_layout::{FINGERS, FingerMask, JOINTS_PER_FINGER};

use super::{BuildView, Clamp, End, StepView, clamp_targets_noting, with_clamp};
use crate::servo::trajectory::JointTrajectory;
use crate::servo::{Inputs, Msg, REJOIN_SETTLE_S, msg};

/// A guarded move.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Guarded {
    traj: JointTrajectory,
    pub(super) mask: FingerMask,
    kind: ContactKind,
    /// m for position contact, N for force contact (unused for tactile).
    threshold: f64,
    /// Per finger: 0 still moving, else the [`Outcome`] byte.
    done: [u8; FINGERS],
    stop_at: FingerJoints,
    /// Tendon differentials the force contact is judged against (N).
    baseline: FingerJoints,
    clamped: Option<Clamp>,
}

impl Guarded {
    /// The move `cmd` asks for.
    pub(super) fn build(
        v: &BuildView<'_>,
        cmd: &HandCommand,
        inputs: &Inputs,
    ) -> Result<Self, Msg> {
        let kind = ContactKind::try_from(cmd.contact)
            .map_err(|_| msg(format_args!("unknown contact kind {}", cmd.contact)))?;
        let mask = FingerMask::or_all(cmd.finger_mask);
        let (target, clamped) = clamp_targets_noting(&cmd.target_rad, v.limits, mask)?;
        let given = match kind {
            ContactKind::Position => cmd.position_threshold_m,
            ContactKind::Force | ContactKind::Tactile => cmd.force_threshold_n,
        };
        let threshold = if given > 0.0 {
            given
        } else {
            v.default_threshold(kind)
        };
        Ok(Self {
            traj: v.trajectory(&target, mask, cmd.duration_s),
            mask,
            kind,
            threshold,
            done: [0; FINGERS],
            stop_at: *v.desired,
            baseline: differentials(inputs),
            clamped,
        })
    }

    pub(super) fn step(
        &mut self,
        v: &mut StepView<'_>,
        inp: &Inputs,
        status: &mut RequestStatus,
    ) -> Option<End> {
        let motion = v.now.motion;
        for f in self.mask.iter() {
            let frozen = v.frozen.has(f);
            let settling = self.settling(v, inp, f);
            if settling || frozen {
                self.baseline[f] = core::array::from_fn(|j| inp.diff(f, j));
            }
            if self.done[f] == 0 && (settling || frozen) {
                if self.traj.done(motion) {
                    self.arrive(f);
                }
            } else if self.done[f] == 0 {
                if self.touched(v, inp, f) {
                    self.done[f] = Outcome::Contact.as_u8();
                    self.stop_at[f] = inp.joint_rad[f];
                } else if self.traj.done(motion) {
                    self.arrive(f);
                }
            }
            v.desired[f] = if self.done[f] == 0 {
                self.traj.at(f, motion)
            } else {
                self.stop_at[f]
            };
        }
        status.finger_outcome = self.done;
        self.ended()
    }

    fn arrive(&mut self, f: usize) {
        self.done[f] = Outcome::Reached.as_u8();
        self.stop_at[f] = self.traj.end[f];
    }

    /// Whether finger `f` rejoined after its node was out and is still
    /// catching up with the motion: the lag is not a contact, nor is the
    /// force it was held with. It is judged again once it has caught up (or
    /// after [`REJOIN_SETTLE_S`]), against the force it has then.
    fn settling(&self, v: &mut StepView<'_>, inp: &Inputs, f: usize) -> bool {
        let Some(age) = v.settling(f) else {
            return false;
        };
        if self.done[f] != 0 {
            return false;
        }
        let actual = v.tip(f, &inp.joint_rad[f]);
        let want = v.tip(f, &v.lagged[f]);
        let near = if self.kind == ContactKind::Position {
            self.threshold
        } else {
            v.cfg.position_contact_m
        };
        // The lagged target must be one set since the rejoin.
        let caught_up = age > v.cfg.contact_lag_cycles as u64 && (actual - want).norm() <= near;
        let settle = (REJOIN_SETTLE_S * v.cfg.rate_hz) as u64;
        if caught_up || age > settle {
            v.settled(f);
            false
        } else {
            true
        }
    }

    /// Whether finger `f` touched this cycle.
    fn touched(&self, v: &StepView<'_>, inp: &Inputs, f: usize) -> bool {
        match self.kind {
            ContactKind::Tactile => inp.tactile_contact[f],
            ContactKind::Force => (0..JOINTS_PER_FINGER)
                .any(|j| (inp.diff(f, j) - self.baseline[f][j]).abs() > self.threshold),
            ContactKind::Position => {
                let actual = v.tip(f, &inp.joint_rad[f]);
                let want = v.tip(f, &v.lagged[f]);
                (actual - want).norm() > self.threshold
            }
        }
    }

    /// The outcome once every finger it drives has stopped or arrived.
    fn ended(&self) -> Option<End> {
        let all = self.mask.iter().all(|f| self.done[f] != 0);
        all.then(|| {
            let contacts = self
                .done
                .iter()
                .filter(|d| **d == Outcome::Contact.as_u8())
                .count();
            if contacts > 0 {
                let note = msg(format_args!("{contacts} finger(s) stopped on contact"));
                (Outcome::Contact, with_clamp(&note, &self.clamped))
            } else {
                (
                    Outcome::Reached,
                    with_clamp("reached without contact", &self.clamped),
                )
            }
        })
    }
}

/// Every flexor − extensor difference now (N).
fn differentials(inputs: &Inputs) -> FingerJoints {
    core::array::from_fn(|f| core::array::from_fn(|j| inputs.diff(f, j)))
}
