//! The primitives (low-level and composite) as per-cycle state machines:
//! each is a type with its own `build` (from a request, or refused with a
//! reason) and `step` (once per servo cycle: it writes the desired joint
//! angles of the fingers it drives and, when it ends, returns its outcome).
//!
//! A primitive never sees the servo itself: it is built from a [`BuildView`]
//! (the configuration, the model, the pose library and where the hand is
//! commanded now) and stepped with a [`StepView`] (what it may read this
//! cycle, and the few things it may set: the desired angles, a rejoined
//! finger's catch-up, the IK counters). Time is passed in as a [`Tick`]: the
//! servo's cycle and the task's motion clock; nothing here reads a clock.

mod clear;
mod goto;
mod grasp;
mod guarded;
mod limp;
mod stream;
mod trajectory_moves;

use kinematics::Robot;
use nalgebra::Point3;
use shm_layout::hand::RequestStatus;
use shm_layout::hand::{ContactKind, FingerJoints, HandCommand, HandCommandKind, Outcome};
use shm_layout::{FINGERS, FingerMask, JOINTS_PER_FINGER, JointMask};

use super::trajectory::JointTrajectory;
use super::{Inputs, Msg, ServoConfig, msg, push_cut};
use crate::poses::PoseLibrary;

pub(crate) use clear::ClearWait;
pub(crate) use goto::Goto;
pub(crate) use grasp::Grasp;
pub use grasp::{GRASP_STALL_S, GRASP_TIME_LIMIT_S};
pub(crate) use guarded::Guarded;
pub(crate) use limp::Limp;
pub(crate) use stream::Stream;
pub(crate) use trajectory_moves::{JointMove, TipMove};

/// Joint limits `[f][j]` (lower, upper) in rad.
pub type Limits = [[(f64, f64); JOINTS_PER_FINGER]; FINGERS];

/// How a primitive ends: its outcome and the note that goes with it.
pub(crate) type End = (Outcome, Msg);

/// The time a primitive is built or stepped at, in servo cycles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Tick {
    /// Cycles the servo has run.
    pub cycle: u64,
    /// Cycles the task's planned motion has run: it stands while the task's
    /// fingers are paused (0 when a primitive is built).
    pub motion: u64,
}

/// What a primitive is built from.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BuildView<'a> {
    pub cfg: &'a ServoConfig,
    pub robot: &'a Robot,
    pub poses: &'a PoseLibrary,
    pub limits: &'a Limits,
    /// The desired angles now (rad): where a new motion starts from.
    pub desired: &'a FingerJoints,
    pub now: Tick,
}

impl BuildView<'_> {
    /// `d` seconds in servo cycles (at least one).
    pub fn cycles(&self, d: f64) -> u64 {
        ((d.max(0.0) * self.cfg.rate_hz).round() as u64).max(1)
    }

    /// Finger `f`'s fingertip in the palm frame for angles `q`.
    pub fn tip(&self, f: usize, q: &[f64; JOINTS_PER_FINGER]) -> Point3<f64> {
        self.robot.fingertip_in_palm(f, q)
    }

    /// A minimum-jerk motion from the desired angles to `end` for the
    /// fingers of `mask`, over the request's duration, on the motion clock.
    pub fn trajectory(
        &self,
        end: &FingerJoints,
        mask: FingerMask,
        duration_s: f64,
    ) -> JointTrajectory {
        JointTrajectory {
            start: *self.desired,
            end: merge(self.desired, end, mask),
            start_cycle: self.now.motion,
            cycles: self.cycles(duration_s),
        }
    }

    /// The angles of the pose the request names, or why there is none.
    pub fn pose_target(&self, cmd: &HandCommand) -> Result<FingerJoints, Msg> {
        let name = cmd.pose.as_str();
        self.poses.get(name).copied().ok_or_else(|| {
            let mut m = msg(format_args!("unknown pose {name:?}; the library has"));
            let names: heapless::Vec<&str, 64> = self.poses.names().take(64).collect();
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
    }

    /// A pose's angles for every finger, or the request's clamped joint
    /// targets for the fingers of its `finger_mask`.
    pub fn targets(
        &self,
        kind: HandCommandKind,
        cmd: &HandCommand,
    ) -> Result<(FingerJoints, FingerMask, Option<Clamp>), Msg> {
        if matches!(
            kind,
            HandCommandKind::GotoPose | HandCommandKind::TrajectoryPose
        ) {
            return Ok((self.pose_target(cmd)?, FingerMask::ALL, None));
        }
        let mask = FingerMask::or_all(cmd.finger_mask);
        let (t, c) = clamp_targets_noting(&cmd.target_rad, self.limits, mask)?;
        Ok((t, mask, c))
    }

    /// The default contact threshold of a kind (m for position, N for force).
    pub fn default_threshold(&self, kind: ContactKind) -> f64 {
        match kind {
            ContactKind::Position => self.cfg.position_contact_m,
            ContactKind::Force => self.cfg.force_contact_n,
            ContactKind::Tactile => 0.0,
        }
    }
}

/// What a primitive reads and may set in one cycle.
#[derive(Debug)]
pub(crate) struct StepView<'a> {
    pub cfg: &'a ServoConfig,
    pub robot: &'a Robot,
    pub limits: &'a Limits,
    pub now: Tick,
    /// Fingers held where they are measured while their node is faulted.
    pub frozen: FingerMask,
    /// The desired angles of `cfg.contact_lag_cycles` ago: what the
    /// measurement of this cycle shows the result of.
    pub lagged: &'a FingerJoints,
    /// Per finger, the joints (bit j) the tendon force limit held last cycle.
    pub tendon_held: &'a [u8; FINGERS],
    /// The desired angles (rad): the primitive writes its fingers'.
    pub desired: &'a mut FingerJoints,
    /// Per finger: the cycle it rejoined its motion, while it catches up.
    pub rejoined_at: &'a mut [Option<u64>; FINGERS],
    /// Fingertip-trajectory cycles whose IK missed its tolerance.
    pub ik_misses: &'a mut u64,
    /// Fingertip-trajectory solves that needed the full solve.
    pub ik_full_solves: &'a mut u64,
}

impl StepView<'_> {
    /// Finger `f`'s fingertip in the palm frame for angles `q`.
    pub fn tip(&self, f: usize, q: &[f64; JOINTS_PER_FINGER]) -> Point3<f64> {
        self.robot.fingertip_in_palm(f, q)
    }
    /// Cycles since finger `f` rejoined its motion, while it catches up.
    pub fn settling(&self, f: usize) -> Option<u64> {
        self.rejoined_at[f].map(|c| self.now.cycle.saturating_sub(c))
    }
    /// Finger `f` has caught up with its motion after rejoining it.
    pub fn settled(&mut self, f: usize) {
        self.rejoined_at[f] = None;
    }
    /// A failed grasp stops squeezing: the joints of `closing` hold where
    /// they are measured (fingers held for their node stay where they are).
    pub fn release(&mut self, inp: &Inputs, closing: shm_layout::JointMask) {
        for (f, j) in closing.iter() {
            if !self.frozen.has(f) {
                self.desired[f][j] = inp.joint_rad[f][j];
            }
        }
    }
}

/// What the servo is doing. Variants are held inline, not boxed: the loop
/// never allocates.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy)]
pub(crate) enum Primitive {
    /// Holding the desired position of the last primitive.
    Idle,
    /// GOTO MOVE.
    Goto(Goto),
    /// TRAJECTORY MOVE in joint space.
    Joint(JointMove),
    /// TRAJECTORY MOVE of fingertips along straight lines in the palm frame.
    Tip(TipMove),
    /// GUARDED MOVE.
    Guarded(Guarded),
    /// GRASP WITH FORCE.
    Grasp(Grasp),
    /// `clear`: waits for the nodes to report no fault bits.
    Clear(ClearWait),
    /// LIMP.
    Limp(Limp),
    /// Streamed joint targets.
    Stream(Stream),
}

impl Primitive {
    /// The primitive a request asks for, or why it is refused.
    pub(crate) fn build(
        v: &BuildView<'_>,
        kind: HandCommandKind,
        cmd: &HandCommand,
        inputs: &Inputs,
    ) -> Result<Self, Msg> {
        use HandCommandKind as K;
        Ok(match kind {
            // (Pause, Resume and Clear are taken before a primitive is built.)
            K::Hold | K::Relax | K::Pause | K::Resume | K::Clear => Primitive::Idle,
            K::Goto | K::GotoPose => Primitive::Goto(Goto::build(v, kind, cmd)?),
            K::TrajectoryJoint | K::TrajectoryPose => {
                Primitive::Joint(JointMove::build(v, kind, cmd)?)
            }
            K::TrajectoryTip => Primitive::Tip(TipMove::build(v, cmd)?),
            K::Guarded => Primitive::Guarded(Guarded::build(v, cmd, inputs)?),
            K::Grasp => Primitive::Grasp(Grasp::build(v, cmd)?),
            K::Limp => Primitive::Limp(Limp::build(v, cmd)),
            K::Stream => Primitive::Stream(Stream::build(v, cmd)?),
        })
    }

    /// The fingers a primitive of `kind` built from `cmd` drives.
    pub(crate) fn fingers(&self, kind: HandCommandKind, cmd: &HandCommand) -> FingerMask {
        match kind {
            HandCommandKind::Hold
            | HandCommandKind::Relax
            | HandCommandKind::GotoPose
            | HandCommandKind::TrajectoryPose => FingerMask::ALL,
            HandCommandKind::Grasp => {
                JointMask::from_bits(cmd.joint_mask | cmd.tendon_mask).fingers()
            }
            HandCommandKind::Clear => FingerMask::NONE,
            HandCommandKind::Limp => JointMask::from_bits(cmd.joint_mask).fingers(),
            _ => match self {
                Primitive::Goto(p) => p.mask,
                Primitive::Joint(p) => p.mask,
                Primitive::Tip(p) => p.mask,
                Primitive::Guarded(p) => p.mask,
                Primitive::Stream(p) => p.mask,
                _ => FingerMask::ALL,
            },
        }
    }

    /// Whether this is a stream (a newer streamed target updates it).
    pub(crate) fn is_stream(&self) -> bool {
        matches!(self, Primitive::Stream(_))
    }

    /// A newer streamed target, taken at `cycle`.
    pub(crate) fn update_stream(&mut self, cmd: &HandCommand, cycle: u64, limits: &Limits) {
        if let Primitive::Stream(s) = self {
            s.update(cmd, cycle, limits);
        }
    }

    /// One cycle: writes `v.desired` for the fingers it drives; returns the
    /// outcome when it ends.
    pub(crate) fn step(
        &mut self,
        v: &mut StepView<'_>,
        inp: &Inputs,
        status: &mut RequestStatus,
    ) -> Option<End> {
        match self {
            Primitive::Idle => None,
            Primitive::Goto(p) => p.step(v, inp),
            Primitive::Joint(p) => p.step(v),
            Primitive::Tip(p) => p.step(v),
            Primitive::Guarded(p) => p.step(v, inp, status),
            Primitive::Grasp(p) => p.step(v, inp),
            Primitive::Clear(p) => p.step(v, inp),
            Primitive::Limp(p) => p.step(v, inp),
            Primitive::Stream(p) => p.step(v, inp),
        }
    }
}

/// The targets a request gave beyond the joint limits, moved inside them:
/// every such joint, and the first one's limit (rad) for the one-joint note.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Clamp {
    joints: JointMask,
    first_to_rad: f64,
}

impl Clamp {
    /// One joint: "finger 1 joint 2 target clamped to its limit 100.0°";
    /// several, each named by finger and joint digits (all sixteen fit
    /// after any note): "clamped to limits: f1 j23, f2 j0".
    fn note(&self) -> Msg {
        let mut joints = self.joints.iter();
        if let (Some((f, j)), None) = (joints.next(), joints.next()) {
            return msg(format_args!(
                "finger {f} joint {j} target clamped to its limit {:.1}°",
                self.first_to_rad.to_degrees()
            ));
        }
        let mut m = msg(format_args!("clamped to limits:"));
        let mut last_finger = None;
        for (f, j) in self.joints.iter() {
            if last_finger != Some(f) {
                let sep = if last_finger.is_some() { "," } else { "" };
                push_cut(&mut m, &msg(format_args!("{sep} f{f} j")));
                last_finger = Some(f);
            }
            push_cut(&mut m, &msg(format_args!("{j}")));
        }
        m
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

/// A target this far from where it was clamped to was moved (rad): the
/// wire's resolution, so a target at its limit is not counted as clamped.
const CLAMP_RESOLUTION_RAD: f64 = 1e-4;

fn clamp_targets(t: &FingerJoints, limits: &Limits) -> Result<FingerJoints, Msg> {
    clamp_targets_noting(t, limits, FingerMask::ALL).map(|(t, _)| t)
}

/// The targets inside the joint limits, and every target of the fingers of
/// `mask` that had to be moved there.
fn clamp_targets_noting(
    t: &FingerJoints,
    limits: &Limits,
    mask: FingerMask,
) -> Result<(FingerJoints, Option<Clamp>), Msg> {
    let mut out = *t;
    let mut clamp: Option<Clamp> = None;
    for f in 0..FINGERS {
        for j in 0..JOINTS_PER_FINGER {
            let x = t[f][j];
            if !x.is_finite() {
                return Err(msg(format_args!(
                    "finger {f} joint {j} target is not a number"
                )));
            }
            out[f][j] = x.clamp(limits[f][j].0, limits[f][j].1);
            if mask.has(f) && (out[f][j] - x).abs() > CLAMP_RESOLUTION_RAD {
                let c = clamp.get_or_insert(Clamp {
                    joints: JointMask::NONE,
                    first_to_rad: out[f][j],
                });
                c.joints = c.joints.union(JointMask::one(f, j));
            }
        }
    }
    Ok((out, clamp))
}

/// `base` with the fingers of `mask` taken from `over`.
fn merge(base: &FingerJoints, over: &FingerJoints, mask: FingerMask) -> FingerJoints {
    core::array::from_fn(|f| if mask.has(f) { over[f] } else { base[f] })
}
