//! The primitives (low-level and composite) as per-cycle state machines:
//! each is built from a request (or refused with a reason) and then stepped
//! once per servo cycle, writing the desired joint angles of the fingers it
//! drives and, when it ends, returning its outcome.

use nalgebra::Point3;
use shm_layout::hand::{
    ContactKind, FingerJoints, HandCommand, HandCommandKind, Outcome, RequestStatus,
};

use super::trajectory::{JointTrajectory, min_jerk};
use super::{Inputs, Msg, Servo, msg};

/// All fingers.
const ALL: u8 = 0xF;
/// Per-cycle fingertip IK along a Cartesian path.
const TRACKING: kinematics::IkOptions = kinematics::IkOptions::tracking();
/// GRASP WITH FORCE stops a finger at this multiple of the threshold.
const GRASP_MARGIN: f64 = 1.25;
/// ... and completes once every monitored pair has been over the threshold this long (s).
const GRASP_SETTLE_S: f64 = 0.1;
/// How long every finger may sit stopped on contact with a monitored pair
/// still under threshold before the grasp fails (s).
const GRASP_STALL_S: f64 = 0.5;

/// What the servo is doing. Variants are held inline, not boxed: the loop
/// never allocates.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy)]
pub(crate) enum Primitive {
    /// Holding the desired position of the last primitive.
    Idle,
    /// GOTO MOVE: the desired position jumped to `target`; ends on arrival.
    Goto {
        target: FingerJoints,
        mask: u8,
        deadline: u64,
    },
    /// TRAJECTORY MOVE in joint space.
    Joint { traj: JointTrajectory, mask: u8 },
    /// TRAJECTORY MOVE of fingertips along straight lines in the palm frame.
    Tip {
        from: [Point3<f64>; 4],
        to: [Point3<f64>; 4],
        mask: u8,
        start_cycle: u64,
        cycles: u64,
    },
    /// GUARDED MOVE: a joint trajectory that stops finger by finger on contact.
    Guarded {
        traj: JointTrajectory,
        mask: u8,
        kind: ContactKind,
        threshold: f64,
        /// Per finger: 0 still moving, else the [`Outcome`] byte.
        done: [u8; 4],
        stop_at: FingerJoints,
        baseline: FingerJoints,
    },
    /// GRASP WITH FORCE (DIAL.md §7).
    Grasp {
        jmask: u16,
        tmask: u16,
        threshold: f64,
        at_limit: [u32; 4],
        /// Consecutive cycles with every monitored pair over threshold.
        held: u32,
        /// Consecutive cycles with every closing finger stopped on contact
        /// but some monitored pair still under threshold.
        stalled: u32,
    },
    /// LIMP: the joints in `jmask` follow an outside push.
    Limp { jmask: u16, end: Option<u64> },
    /// Streamed joint targets.
    Stream {
        target: FingerJoints,
        mask: u8,
        last: u64,
    },
}

fn fingers(mask: u8) -> u8 {
    if mask & ALL == 0 { ALL } else { mask & ALL }
}

fn nibble(mask: u16, f: usize) -> u16 {
    (mask >> (4 * f)) & 0xF
}

fn clamp_targets(t: &FingerJoints, limits: &[[(f64, f64); 4]; 4]) -> Result<FingerJoints, Msg> {
    let mut out = *t;
    for f in 0..4 {
        for j in 0..4 {
            let x = t[f][j];
            if !x.is_finite() {
                return Err(msg(format_args!(
                    "finger {f} joint {j} target is not a number"
                )));
            }
            out[f][j] = x.clamp(limits[f][j].0, limits[f][j].1);
        }
    }
    Ok(out)
}

impl Primitive {
    /// The primitive a request asks for, or why it is refused.
    pub(crate) fn build(
        s: &Servo,
        kind: HandCommandKind,
        cmd: &HandCommand,
        inputs: &Inputs,
    ) -> Result<Self, Msg> {
        let rate = s.cfg.rate_hz;
        let cycles = |d: f64| ((d.max(0.0) * rate).round() as u64).max(1);
        let pose_target = || -> Result<FingerJoints, Msg> {
            let name = cmd.pose.as_str();
            s.poses.get(name).copied().ok_or_else(|| {
                let mut m = msg(format_args!("unknown pose {name:?}; the library has"));
                let names: heapless::Vec<&str, 64> = s.poses.names().take(64).collect();
                for (i, n) in names.iter().enumerate() {
                    // Whole names only: when the rest does not fit, say how many are left.
                    let left = names.len() - i;
                    let room = m.capacity() - m.len();
                    let need = 1 + n.len() + if left > 1 { 10 } else { 0 };
                    if need > room {
                        let _ = core::fmt::Write::write_fmt(&mut m, format_args!(" +{left} more"));
                        break;
                    }
                    let _ = m.push(' ');
                    let _ = m.push_str(n);
                }
                m
            })
        };
        // Planned motions run on the motion clock, which stands while paused.
        let traj = |end: FingerJoints, mask: u8| JointTrajectory {
            start: *s.desired(),
            end: merge(s.desired(), &end, mask),
            start_cycle: s.motion_cycle,
            cycles: cycles(cmd.duration_s),
        };
        Ok(match kind {
            // (Pause and Resume are taken before a primitive is built.)
            HandCommandKind::Hold
            | HandCommandKind::Relax
            | HandCommandKind::Pause
            | HandCommandKind::Resume => Primitive::Idle,
            HandCommandKind::Goto | HandCommandKind::GotoPose => {
                let (target, mask) = if kind == HandCommandKind::GotoPose {
                    (pose_target()?, ALL)
                } else {
                    (
                        clamp_targets(&cmd.target_rad, &s.limits)?,
                        fingers(cmd.finger_mask),
                    )
                };
                let timeout = if cmd.duration_s > 0.0 {
                    cmd.duration_s
                } else {
                    s.cfg.goto_timeout_s
                };
                Primitive::Goto {
                    target: merge(s.desired(), &target, mask),
                    mask,
                    deadline: s.cycle + cycles(timeout),
                }
            }
            HandCommandKind::TrajectoryJoint | HandCommandKind::TrajectoryPose => {
                let (target, mask) = if kind == HandCommandKind::TrajectoryPose {
                    (pose_target()?, ALL)
                } else {
                    (
                        clamp_targets(&cmd.target_rad, &s.limits)?,
                        fingers(cmd.finger_mask),
                    )
                };
                Primitive::Joint {
                    traj: traj(target, mask),
                    mask,
                }
            }
            HandCommandKind::TrajectoryTip => {
                let mask = fingers(cmd.finger_mask);
                let mut from = [Point3::origin(); 4];
                let mut to = [Point3::origin(); 4];
                for f in 0..4 {
                    from[f] = s.tip(f, &s.desired()[f]);
                    to[f] = from[f];
                    if mask & (1 << f) == 0 {
                        continue;
                    }
                    let p = cmd.tip_m[f];
                    let target = Point3::new(p[0], p[1], p[2]);
                    if let Err(e) = s.robot.fingertip_ik(f, &target, &s.desired()[f]) {
                        return Err(match e {
                            kinematics::IkError::Unreachable { residual_m, .. } => {
                                msg(format_args!(
                                    "finger {f}: fingertip target ({:.1}, {:.1}, {:.1}) mm is out of reach by {:.1} mm",
                                    p[0] * 1e3,
                                    p[1] * 1e3,
                                    p[2] * 1e3,
                                    residual_m * 1e3
                                ))
                            }
                            other => msg(format_args!("finger {f}: {other}")),
                        });
                    }
                    to[f] = target;
                }
                Primitive::Tip {
                    from,
                    to,
                    mask,
                    start_cycle: s.motion_cycle,
                    cycles: cycles(cmd.duration_s),
                }
            }
            HandCommandKind::Guarded => {
                let kind = ContactKind::try_from(cmd.contact)
                    .map_err(|_| msg(format_args!("unknown contact kind {}", cmd.contact)))?;
                let target = clamp_targets(&cmd.target_rad, &s.limits)?;
                let mask = fingers(cmd.finger_mask);
                let threshold = if cmd.threshold > 0.0 {
                    cmd.threshold
                } else {
                    s.default_threshold(kind)
                };
                Primitive::Guarded {
                    traj: traj(target, mask),
                    mask,
                    kind,
                    threshold,
                    done: [0; 4],
                    stop_at: *s.desired(),
                    baseline: core::array::from_fn(|f| core::array::from_fn(|j| inputs.diff(f, j))),
                }
            }
            HandCommandKind::Grasp => {
                if cmd.joint_mask == 0 || cmd.tendon_mask == 0 {
                    return Err(msg(format_args!(
                        "grasp_force needs a joint mask and a tendon mask (got {:#06x}, {:#06x})",
                        cmd.joint_mask, cmd.tendon_mask
                    )));
                }
                if cmd.threshold.is_nan() || cmd.threshold <= 0.0 {
                    return Err(msg(format_args!(
                        "grasp_force threshold must be > 0 N (got {})",
                        cmd.threshold
                    )));
                }
                Primitive::Grasp {
                    jmask: cmd.joint_mask,
                    tmask: cmd.tendon_mask,
                    threshold: cmd.threshold,
                    at_limit: [0; 4],
                    held: 0,
                    stalled: 0,
                }
            }
            HandCommandKind::Limp => Primitive::Limp {
                jmask: cmd.joint_mask,
                end: (cmd.duration_s > 0.0).then(|| s.cycle + cycles(cmd.duration_s)),
            },
            HandCommandKind::Stream => Primitive::Stream {
                target: merge(
                    s.desired(),
                    &clamp_targets(&cmd.target_rad, &s.limits)?,
                    fingers(cmd.finger_mask),
                ),
                mask: fingers(cmd.finger_mask),
                last: s.cycle,
            },
        })
    }

    /// The fingers a primitive of `kind` built from `cmd` drives.
    pub(crate) fn fingers(&self, kind: HandCommandKind, cmd: &HandCommand) -> u8 {
        let of_mask = |m: u16| (0..4).fold(0u8, |acc, f| acc | (u8::from(nibble(m, f) != 0) << f));
        match kind {
            HandCommandKind::Hold
            | HandCommandKind::Relax
            | HandCommandKind::GotoPose
            | HandCommandKind::TrajectoryPose => ALL,
            HandCommandKind::Grasp => of_mask(cmd.joint_mask | cmd.tendon_mask),
            HandCommandKind::Limp => of_mask(cmd.joint_mask),
            _ => match self {
                Primitive::Goto { mask, .. }
                | Primitive::Joint { mask, .. }
                | Primitive::Tip { mask, .. }
                | Primitive::Guarded { mask, .. }
                | Primitive::Stream { mask, .. } => *mask,
                _ => ALL,
            },
        }
    }

    /// A newer streamed target.
    pub(crate) fn update_stream(
        &mut self,
        cmd: &HandCommand,
        cycle: u64,
        limits: &[[(f64, f64); 4]; 4],
    ) {
        if let Primitive::Stream { target, mask, last } = self
            && let Ok(t) = clamp_targets(&cmd.target_rad, limits)
        {
            *mask = fingers(cmd.finger_mask);
            *target = merge(target, &t, *mask);
            *last = cycle;
        }
    }

    /// One cycle: writes `s.desired` for the fingers it drives; returns the
    /// outcome when it ends.
    pub(crate) fn step(
        &mut self,
        s: &mut Servo,
        inp: &Inputs,
        status: &mut RequestStatus,
    ) -> Option<(Outcome, Msg)> {
        let cycle = s.cycle;
        let motion = s.motion_cycle;
        match self {
            Primitive::Idle => None,
            Primitive::Goto {
                target,
                mask,
                deadline,
            } => {
                let mut worst = (0.0f64, 0usize, 0usize);
                for f in 0..4 {
                    if *mask & (1 << f) == 0 || s.frozen & (1 << f) != 0 {
                        continue;
                    }
                    s.desired[f] = target[f];
                    for j in 0..4 {
                        let e = (inp.joint_rad[f][j] - target[f][j]).abs();
                        if e > worst.0 {
                            worst = (e, f, j);
                        }
                    }
                }
                if worst.0 <= s.cfg.goto_tolerance_rad {
                    Some((Outcome::Reached, msg(format_args!("arrived"))))
                } else if cycle >= *deadline {
                    Some((
                        Outcome::Failed,
                        msg(format_args!(
                            "goto did not arrive: finger {} joint {} is {:.1}° from its target",
                            worst.1,
                            worst.2,
                            worst.0.to_degrees()
                        )),
                    ))
                } else {
                    None
                }
            }
            Primitive::Joint { traj, mask } => {
                for f in 0..4 {
                    if *mask & (1 << f) != 0 {
                        s.desired[f] = traj.at(f, motion);
                    }
                }
                traj.done(motion)
                    .then(|| (Outcome::Reached, msg(format_args!("trajectory ended"))))
            }
            Primitive::Tip {
                from,
                to,
                mask,
                start_cycle,
                cycles,
            } => {
                let k = motion.saturating_sub(*start_cycle);
                let sprog = min_jerk(k as f64 / (*cycles).max(1) as f64);
                for f in 0..4 {
                    if *mask & (1 << f) == 0 {
                        continue;
                    }
                    let p = from[f] + (to[f] - from[f]) * sprog;
                    let seed = s.desired[f];
                    // A few light iterations from last cycle's answer track
                    // the path; the full solve (fallback seeds) only if they
                    // do not converge.
                    let solved = match s.robot.fingertip_ik_with(f, &p, &seed, &TRACKING) {
                        Ok(q) => Ok(q),
                        Err(_) => {
                            s.ik_full_solves += 1;
                            s.robot.fingertip_ik(f, &p, &seed)
                        }
                    };
                    s.desired[f] = match solved {
                        Ok(q) => q,
                        Err(kinematics::IkError::Unreachable { best, .. }) => {
                            s.ik_misses += 1;
                            best
                        }
                        Err(_) => seed,
                    };
                }
                (k >= *cycles).then(|| (Outcome::Reached, msg(format_args!("fingertips arrived"))))
            }
            Primitive::Guarded {
                traj,
                mask,
                kind,
                threshold,
                done,
                stop_at,
                baseline,
            } => {
                let lagged = *s.desired_ago(s.cfg.contact_lag_cycles);
                for f in 0..4 {
                    if *mask & (1 << f) == 0 {
                        continue;
                    }
                    if done[f] == 0 {
                        let touched = match kind {
                            ContactKind::Tactile => inp.tactile_contact[f],
                            ContactKind::Force => {
                                (0..4).any(|j| (inp.diff(f, j) - baseline[f][j]).abs() > *threshold)
                            }
                            ContactKind::Position => {
                                let actual = s.tip(f, &inp.joint_rad[f]);
                                let want = s.tip(f, &lagged[f]);
                                (actual - want).norm() > *threshold
                            }
                        };
                        if touched {
                            done[f] = Outcome::Contact.as_u8();
                            stop_at[f] = inp.joint_rad[f];
                        } else if traj.done(motion) {
                            done[f] = Outcome::Reached.as_u8();
                            stop_at[f] = traj.end[f];
                        }
                    }
                    s.desired[f] = if done[f] == 0 {
                        traj.at(f, motion)
                    } else {
                        stop_at[f]
                    };
                }
                status.finger_outcome = *done;
                let all = (0..4).all(|f| *mask & (1 << f) == 0 || done[f] != 0);
                all.then(|| {
                    let contacts = done
                        .iter()
                        .filter(|d| **d == Outcome::Contact.as_u8())
                        .count();
                    if contacts > 0 {
                        (
                            Outcome::Contact,
                            msg(format_args!("{contacts} finger(s) stopped on contact")),
                        )
                    } else {
                        (
                            Outcome::Reached,
                            msg(format_args!("reached without contact")),
                        )
                    }
                })
            }
            Primitive::Grasp {
                jmask,
                tmask,
                threshold,
                at_limit,
                held,
                stalled,
            } => {
                let step = s.cfg.grasp_speed_rad_s / s.cfg.rate_hz;
                let mut any_closing = false;
                for f in 0..4 {
                    let closing = nibble(*jmask, f);
                    let monitored = nibble(*tmask, f);
                    if monitored != 0 && s.frozen & (1 << f) != 0 {
                        return Some((
                            Outcome::Failed,
                            msg(format_args!("grasp_force: finger {f} is faulted")),
                        ));
                    }
                    if closing == 0 || s.frozen & (1 << f) != 0 {
                        continue;
                    }
                    // Stop with a margin over THRESHOLD: the contact's damping fades once the
                    // finger stops, and the force must stay over THRESHOLD after that.
                    let stop_at = GRASP_MARGIN * *threshold;
                    let over =
                        (0..4).any(|j| monitored & (1 << j) != 0 && inp.diff(f, j) > stop_at);
                    if over {
                        at_limit[f] = 0;
                        continue;
                    }
                    any_closing = true;
                    let mut all_at_limit = true;
                    for j in 0..4 {
                        if closing & (1 << j) == 0 {
                            continue;
                        }
                        let hi = s.limits[f][j].1;
                        s.desired[f][j] = (s.desired[f][j] + step).min(hi);
                        all_at_limit &=
                            s.desired[f][j] >= hi && (inp.joint_rad[f][j] - hi).abs() < 0.05;
                    }
                    at_limit[f] = if all_at_limit { at_limit[f] + 1 } else { 0 };
                    if monitored != 0 && f64::from(at_limit[f]) > 0.2 * s.cfg.rate_hz {
                        return Some((
                            Outcome::Failed,
                            msg(format_args!(
                                "grasp_force: finger {f} closed to its limit without contact"
                            )),
                        ));
                    }
                }
                let all_over = (0..4).all(|f| {
                    let m = nibble(*tmask, f);
                    (0..4).all(|j| m & (1 << j) == 0 || inp.diff(f, j) > *threshold)
                });
                *held = if all_over { *held + 1 } else { 0 };
                // Every finger has stopped on contact, yet a monitored pair
                // stays under THRESHOLD (its joint is not the one the contact
                // loads): nothing will change, so say which pair instead of
                // waiting for the caller's timeout.
                *stalled = if !any_closing && !all_over {
                    *stalled + 1
                } else {
                    0
                };
                if f64::from(*stalled) > GRASP_STALL_S * s.cfg.rate_hz {
                    let under = (0..4)
                        .flat_map(|f| (0..4).map(move |j| (f, j)))
                        .find(|&(f, j)| {
                            nibble(*tmask, f) & (1 << j) != 0 && inp.diff(f, j) <= *threshold
                        });
                    if let Some((f, j)) = under {
                        return Some((
                            Outcome::Failed,
                            msg(format_args!(
                                "grasp_force: fingers stopped on contact; finger {f} joint {j} pair stays at {:.2} N < {threshold:.2} N",
                                inp.diff(f, j)
                            )),
                        ));
                    }
                }
                (f64::from(*held) >= GRASP_SETTLE_S * s.cfg.rate_hz).then(|| {
                    (
                        Outcome::Grasped,
                        msg(format_args!(
                            "every monitored tendon pair over {threshold:.2} N"
                        )),
                    )
                })
            }
            Primitive::Limp { jmask, end } => {
                for f in 0..4 {
                    for j in 0..4 {
                        if nibble(*jmask, f) & (1 << j) != 0 {
                            s.desired[f][j] = inp.joint_rad[f][j];
                        }
                    }
                }
                end.is_some_and(|e| cycle >= e)
                    .then(|| (Outcome::Reached, msg(format_args!("limp ended"))))
            }
            Primitive::Stream { target, mask, last } => {
                if cycle.saturating_sub(*last) > s.cfg.stream_stale_cycles {
                    for f in 0..4 {
                        if *mask & (1 << f) != 0 {
                            s.desired[f] = inp.joint_rad[f];
                        }
                    }
                    return Some((
                        Outcome::Reached,
                        msg(format_args!(
                            "stream stale for more than {} cycles: holding",
                            s.cfg.stream_stale_cycles
                        )),
                    ));
                }
                for f in 0..4 {
                    if *mask & (1 << f) != 0 {
                        s.desired[f] = target[f];
                    }
                }
                None
            }
        }
    }
}

/// `base` with the fingers of `mask` taken from `over`.
fn merge(base: &FingerJoints, over: &FingerJoints, mask: u8) -> FingerJoints {
    core::array::from_fn(|f| {
        if mask & (1 << f) != 0 {
            over[f]
        } else {
            base[f]
        }
    })
}
