//! The primitives (low-level and composite) as per-cycle state machines:
//! each is built from a request (or refused with a reason) and then stepped
//! once per servo cycle, writing the desired joint angles of the fingers it
//! drives and, when it ends, returning its outcome.

use nalgebra::Point3;
use shm_layout::hand::{
    ContactKind, FingerJoints, HandCommand, HandCommandKind, Outcome, RequestStatus,
};

use super::trajectory::{JointTrajectory, min_jerk};
use super::{Inputs, Msg, REJOIN_SETTLE_S, Servo, msg, push_cut};

/// All fingers.
const ALL: u8 = 0xF;
/// Per-cycle fingertip IK along a Cartesian path.
const TRACKING: kinematics::IkOptions = kinematics::IkOptions::tracking();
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
        clamped: Option<Clamp>,
        /// Joints (bit 4f + j) the tendon force limit held so far.
        tendon: u16,
    },
    /// TRAJECTORY MOVE in joint space.
    Joint {
        traj: JointTrajectory,
        mask: u8,
        clamped: Option<Clamp>,
    },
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
        clamped: Option<Clamp>,
    },
    /// GRASP WITH FORCE (docs/dial.md §7).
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
        /// Per finger: the furthest its closing joints have got (sum, rad),
        /// and the cycles since they last gained [`GRASP_PROGRESS_RAD`].
        best: [f64; 4],
        standing: [u32; 4],
        /// Cycle at which the grasp fails if it has not completed.
        deadline: u64,
        limit_s: f64,
    },
    /// `clear`: waits for the nodes of `mask` to report no fault bits.
    Clear { mask: u8, deadline: u64, since: u64 },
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

/// A target moved inside a joint limit: finger, joint, the limit (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Clamp {
    finger: u8,
    joint: u8,
    to_rad: f64,
}

impl Clamp {
    /// "finger 1 joint 2 target clamped to 100.0°".
    fn note(&self) -> Msg {
        msg(format_args!(
            "finger {} joint {} target clamped to its limit {:.1}°",
            self.finger,
            self.joint,
            self.to_rad.to_degrees()
        ))
    }
}

/// `note`, then "; CLAMP" when a target was clamped (cut to fit).
fn with_clamp(note: &str, c: &Option<Clamp>) -> Msg {
    let mut m = msg(format_args!("{note}"));
    if let Some(c) = c {
        push_cut(&mut m, "; ");
        push_cut(&mut m, &c.note());
    }
    m
}

fn clamp_targets(t: &FingerJoints, limits: &[[(f64, f64); 4]; 4]) -> Result<FingerJoints, Msg> {
    clamp_targets_noting(t, limits, ALL).map(|(t, _)| t)
}

/// The targets inside the joint limits, and the first target of the fingers
/// of `mask` that had to be moved there.
fn clamp_targets_noting(
    t: &FingerJoints,
    limits: &[[(f64, f64); 4]; 4],
    mask: u8,
) -> Result<(FingerJoints, Option<Clamp>), Msg> {
    let mut out = *t;
    let mut first = None;
    for f in 0..4 {
        for j in 0..4 {
            let x = t[f][j];
            if !x.is_finite() {
                return Err(msg(format_args!(
                    "finger {f} joint {j} target is not a number"
                )));
            }
            out[f][j] = x.clamp(limits[f][j].0, limits[f][j].1);
            // Beyond the wire's resolution: a target at its limit is not clamped.
            if first.is_none() && mask & (1 << f) != 0 && (out[f][j] - x).abs() > 1e-4 {
                first = Some(Clamp {
                    finger: f as u8,
                    joint: j as u8,
                    to_rad: out[f][j],
                });
            }
        }
    }
    Ok((out, first))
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
            | HandCommandKind::Resume
            | HandCommandKind::Clear => Primitive::Idle,
            HandCommandKind::Goto | HandCommandKind::GotoPose => {
                let (target, mask, clamped) = if kind == HandCommandKind::GotoPose {
                    (pose_target()?, ALL, None)
                } else {
                    let mask = fingers(cmd.finger_mask);
                    let (t, c) = clamp_targets_noting(&cmd.target_rad, &s.limits, mask)?;
                    (t, mask, c)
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
                    clamped,
                    tendon: 0,
                }
            }
            HandCommandKind::TrajectoryJoint | HandCommandKind::TrajectoryPose => {
                let (target, mask, clamped) = if kind == HandCommandKind::TrajectoryPose {
                    (pose_target()?, ALL, None)
                } else {
                    let mask = fingers(cmd.finger_mask);
                    let (t, c) = clamp_targets_noting(&cmd.target_rad, &s.limits, mask)?;
                    (t, mask, c)
                };
                Primitive::Joint {
                    traj: traj(target, mask),
                    mask,
                    clamped,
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
                let mask = fingers(cmd.finger_mask);
                let (target, clamped) = clamp_targets_noting(&cmd.target_rad, &s.limits, mask)?;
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
                    clamped,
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
                let limit_s = if cmd.duration_s > 0.0 {
                    cmd.duration_s
                } else {
                    GRASP_TIME_LIMIT_S
                };
                Primitive::Grasp {
                    jmask: cmd.joint_mask,
                    tmask: cmd.tendon_mask,
                    threshold: cmd.threshold,
                    at_limit: [0; 4],
                    held: 0,
                    stalled: 0,
                    best: [f64::NEG_INFINITY; 4],
                    standing: [0; 4],
                    deadline: s.cycle + cycles(limit_s),
                    limit_s,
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
            HandCommandKind::Clear => 0,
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
                clamped,
                tendon,
            } => {
                let mut worst = (0.0f64, 0usize, 0usize);
                for f in 0..4 {
                    if *mask & (1 << f) == 0 || s.frozen & (1 << f) != 0 {
                        continue;
                    }
                    *tendon |= u16::from(s.tendon_held_joints(f)) << (4 * f);
                    s.desired[f] = target[f];
                    for j in 0..4 {
                        let e = (inp.joint_rad[f][j] - target[f][j]).abs();
                        if e > worst.0 {
                            worst = (e, f, j);
                        }
                    }
                }
                if worst.0 <= s.cfg.goto_tolerance_rad {
                    Some((Outcome::Reached, with_clamp("arrived", clamped)))
                } else if cycle >= *deadline {
                    let (f, j) = (worst.1, worst.2);
                    let note = if *tendon & (1 << (4 * f + j)) != 0 {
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
                } else {
                    None
                }
            }
            Primitive::Joint {
                traj,
                mask,
                clamped,
            } => {
                for f in 0..4 {
                    if *mask & (1 << f) != 0 {
                        s.desired[f] = traj.at(f, motion);
                    }
                }
                traj.done(motion)
                    .then(|| (Outcome::Reached, with_clamp("trajectory ended", clamped)))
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
                clamped,
            } => {
                let lagged = *s.desired_ago(s.cfg.contact_lag_cycles);
                let settle = (REJOIN_SETTLE_S * s.cfg.rate_hz) as u64;
                for f in 0..4 {
                    if *mask & (1 << f) == 0 {
                        continue;
                    }
                    let frozen = s.frozen & (1 << f) != 0;
                    // A finger that rejoined after its node was out is catching up
                    // with the motion: the lag is not a contact, nor is the force
                    // it was held with. It is judged again once it has caught up
                    // (or after REJOIN_SETTLE_S), against the force it has then.
                    let settling = match s.settling(f) {
                        Some(age) if done[f] == 0 => {
                            let actual = s.tip(f, &inp.joint_rad[f]);
                            let want = s.tip(f, &lagged[f]);
                            let near = if *kind == ContactKind::Position {
                                *threshold
                            } else {
                                s.cfg.position_contact_m
                            };
                            // The lagged target must be one set since the rejoin.
                            let caught_up = age > s.cfg.contact_lag_cycles as u64
                                && (actual - want).norm() <= near;
                            if caught_up || age > settle {
                                s.settled(f);
                                false
                            } else {
                                true
                            }
                        }
                        _ => false,
                    };
                    if settling || frozen {
                        for j in 0..4 {
                            baseline[f][j] = inp.diff(f, j);
                        }
                    }
                    if done[f] == 0 && (settling || frozen) {
                        if traj.done(motion) {
                            done[f] = Outcome::Reached.as_u8();
                            stop_at[f] = traj.end[f];
                        }
                    } else if done[f] == 0 {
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
                        let note = msg(format_args!("{contacts} finger(s) stopped on contact"));
                        (Outcome::Contact, with_clamp(&note, clamped))
                    } else {
                        (
                            Outcome::Reached,
                            with_clamp("reached without contact", clamped),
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
                best,
                standing,
                deadline,
                limit_s,
            } => {
                let step = s.cfg.grasp_speed_rad_s / s.cfg.rate_hz;
                let stall_cycles = GRASP_STALL_S * s.cfg.rate_hz;
                let mut any_closing = false;
                // A finger of the grasp held for its node waits (its pairs do not
                // count as grasped); it rejoins when the node is back.
                let mut waiting = 0u8;
                for f in 0..4 {
                    let closing = nibble(*jmask, f);
                    let monitored = nibble(*tmask, f);
                    if (closing | monitored) != 0 && s.frozen & (1 << f) != 0 {
                        waiting |= 1 << f;
                        standing[f] = 0;
                        best[f] = f64::NEG_INFINITY;
                        continue;
                    }
                    if closing == 0 {
                        continue;
                    }
                    // Stop with a margin over THRESHOLD: the contact's damping fades once the
                    // finger stops, and the force must stay over THRESHOLD after that.
                    let stop_at = GRASP_MARGIN * *threshold;
                    let over =
                        (0..4).any(|j| monitored & (1 << j) != 0 && inp.diff(f, j) > stop_at);
                    if over {
                        at_limit[f] = 0;
                        standing[f] = 0;
                        continue;
                    }
                    any_closing = true;
                    let mut all_at_limit = true;
                    let mut reach = 0.0;
                    let mut lag = (0.0f64, 0usize);
                    for j in 0..4 {
                        if closing & (1 << j) == 0 {
                            continue;
                        }
                        let hi = s.limits[f][j].1;
                        s.desired[f][j] = (s.desired[f][j] + step).min(hi);
                        all_at_limit &=
                            s.desired[f][j] >= hi && (inp.joint_rad[f][j] - hi).abs() < 0.05;
                        reach += inp.joint_rad[f][j];
                        let behind = s.desired[f][j] - inp.joint_rad[f][j];
                        if behind > lag.0 {
                            lag = (behind, j);
                        }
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
                    // A closing joint that stands short of its target with no
                    // monitored pair loaded is blocked by something the grasp does
                    // not watch: squeezing on would only load a tendon nobody reads.
                    if reach > best[f] + GRASP_PROGRESS_RAD {
                        best[f] = reach;
                        standing[f] = 0;
                    } else {
                        standing[f] += 1;
                    }
                    if lag.0 > GRASP_LAG_RAD && f64::from(standing[f]) > stall_cycles {
                        let j = lag.1;
                        release(s, inp, *jmask);
                        return Some((
                            Outcome::Failed,
                            msg(format_args!(
                                "grasp_force: finger {f} joint {j} stalled {:.1}° short of its target, no monitored contact",
                                lag.0.to_degrees()
                            )),
                        ));
                    }
                }
                let all_over = waiting == 0
                    && (0..4).all(|f| {
                        let m = nibble(*tmask, f);
                        (0..4).all(|j| m & (1 << j) == 0 || inp.diff(f, j) > *threshold)
                    });
                *held = if all_over { *held + 1 } else { 0 };
                // Every finger has stopped on contact, yet a monitored pair
                // stays under THRESHOLD (its joint is not the one the contact
                // loads): nothing will change, so say which pair instead of
                // waiting for the caller's timeout.
                *stalled = if !any_closing && !all_over && waiting == 0 {
                    *stalled + 1
                } else {
                    0
                };
                if f64::from(*stalled) > stall_cycles {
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
                if f64::from(*held) >= GRASP_SETTLE_S * s.cfg.rate_hz {
                    return Some((
                        Outcome::Grasped,
                        msg(format_args!(
                            "every monitored tendon pair over {threshold:.2} N"
                        )),
                    ));
                }
                (cycle >= *deadline).then(|| {
                    release(s, inp, *jmask);
                    let note = if waiting != 0 {
                        let f = waiting.trailing_zeros();
                        msg(format_args!(
                            "grasp_force: no grasp within its {limit_s:.1} s limit: finger {f} faulted and held"
                        ))
                    } else {
                        msg(format_args!(
                            "grasp_force: no grasp within its {limit_s:.1} s limit"
                        ))
                    };
                    (Outcome::Failed, note)
                })
            }
            Primitive::Clear {
                mask,
                deadline,
                since,
            } => {
                // The flag went out with this request's cycle; the nodes answer
                // with STATUS on the change (or at 10 Hz).
                let left = (0..4).find(|&f| {
                    *mask & (1 << f) != 0
                        && (inp.fault_bits[f] != 0 || (inp.faulted[f] && s.frozen & (1 << f) != 0))
                });
                let waited = cycle.saturating_sub(*since);
                match left {
                    None if waited > s.cfg.contact_lag_cycles as u64 => {
                        Some((Outcome::Reached, msg(format_args!("fault bits cleared"))))
                    }
                    Some(f) if cycle >= *deadline => {
                        let bits = inp.fault_bits[f];
                        let note = if bits != 0 {
                            msg(format_args!(
                                "finger {f} still reports {}",
                                super::bit_names(bits)
                            ))
                        } else {
                            msg(format_args!(
                                "finger {f}: its node is still faulted (silent or in fault state)"
                            ))
                        };
                        Some((Outcome::Failed, note))
                    }
                    _ => None,
                }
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

/// A grasp that failed stops squeezing: its closing joints hold where they
/// are measured (fingers held for their node stay where they are held).
fn release(s: &mut Servo, inp: &Inputs, jmask: u16) {
    for f in 0..4 {
        if s.frozen & (1 << f) != 0 {
            continue;
        }
        for j in 0..4 {
            if nibble(jmask, f) & (1 << j) != 0 {
                s.desired[f][j] = inp.joint_rad[f][j];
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
