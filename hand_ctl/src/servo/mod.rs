//! The servo's logic, free of I/O: it takes each cycle's measurements, runs
//! the active primitive, and produces the joint targets and node modes to
//! send. The process ([`crate::process`]) ties it to the bus and shared
//! memory; tests drive it directly, cycle by cycle.
//!
//! Requests arrive as [`HandCommand`]s. Each is accepted (shown in
//! [`Servo::active`]) or refused, and ends with an outcome in
//! [`Servo::last_done`] (every ended request is shown there for at least one
//! cycle). Requests on disjoint fingers run side by side (DIAL runs two
//! fingers' guarded moves at once); a request preempts those that drive any
//! of its fingers. Whatever
//! a primitive asks for, [`safety`] has the last word every cycle: joint
//! limits, the tendon force limit, faulted fingers and the emergency stop.
//! Nothing here allocates after [`Servo::new`].
//!
//! # Faulted fingers
//! A finger is held where it is measured (frozen) while its node is faulted
//! — silent for the host, in fault state (0x80), or reporting fault bit 1
//! (over-force), 2 (joint limit) or 3 (over-temperature). Bit 0 (command
//! timeout) only says the host was late once; it is cleared, not reacted to.
//! When the condition is gone the finger rejoins the motion it belongs to,
//! stepping to where that motion now is; a motion fails, naming the finger
//! and the bits, only if a finger of it is still held when it ends.
//!
//! Latched fault bits are cleared (CONTROL's clear-fault flag, sent by the
//! process for the fingers [`Servo::take_clear`] names) when a motion request
//! starts on fingers whose nodes report any, and on a `clear` request. The
//! bits present when the flag went out are not reacted to for
//! [`CLEAR_GRACE_S`], the time the node takes to report them gone (STATUS
//! comes on every change and at 10 Hz); a condition that persists reports
//! them again and the finger is held.

mod accept;
mod primitives;
pub mod safety;
mod step;
pub mod trajectory;

use core::fmt::Write as _;

use kinematics::Robot;
use nalgebra::Point3;
use shm_layout::hand::{ContactKind, FingerJoints, HandCommand, HandCommandKind, RequestStatus};
use shm_layout::{FINGERS, FingerMask, JOINTS_PER_FINGER, JointMask};

use crate::poses::PoseLibrary;
use crate::protocol::{NodeMode, fault_bit};
pub(crate) use primitives::Primitive;
pub use primitives::{GRASP_STALL_S, GRASP_TIME_LIMIT_S, Limits};

/// Fault bits a finger is held for (over-force, joint limit, over-temperature).
pub const HOLD_BITS: u8 =
    fault_bit::OVER_FORCE | fault_bit::JOINT_LIMIT | fault_bit::OVER_TEMPERATURE;
/// After a clear, the bits it cleared are not reacted to for this long (s).
pub const CLEAR_GRACE_S: f64 = 0.15;
/// A `clear` request waits this long for the nodes to report no bits (s).
pub const CLEAR_WAIT_S: f64 = 0.3;
/// A finger that rejoined a guarded move is not judged for position contact
/// until it has caught up with the motion, or this long (s).
pub const REJOIN_SETTLE_S: f64 = 0.5;
/// Longest duration (trajectories, LIMP, GOTO timeout, grasp time limit) a
/// request may give (s).
pub const MAX_DURATION_S: f64 = 600.0;
/// Largest position-contact threshold (m): more is no contact at all.
pub const MAX_POSITION_THRESHOLD_M: f64 = 0.1;
/// Largest force threshold (guarded force contact, grasp) (N).
pub const MAX_FORCE_THRESHOLD_N: f64 = 1000.0;
/// A measured angle this far beyond a joint limit is flagged (rad): the
/// wire's resolution is 1e-4 rad, a node at its limit reads within it.
pub const BEYOND_LIMIT_RAD: f64 = 0.01;

/// The names of fault bits, e.g. "over-force (bit 1), joint limit (bit 2)".
pub fn bit_names(bits: u8) -> Msg {
    let mut m = Msg::new();
    let names = [
        "command timeout (bit 0)",
        "over-force (bit 1)",
        "joint limit (bit 2)",
        "over-temperature (bit 3)",
    ];
    for (b, n) in names.iter().enumerate() {
        if bits & (1 << b) != 0 {
            if !m.is_empty() {
                let _ = m.push_str(", ");
            }
            let _ = m.push_str(n);
        }
    }
    for b in 4..8 {
        if bits & (1 << b) != 0 {
            let _ = m.write_fmt(format_args!(
                "{}bit {b}",
                if m.is_empty() { "" } else { ", " }
            ));
        }
    }
    m
}

/// Whether a request's numbers are usable: every duration, threshold and
/// target finite, not negative, and under its bound. The same check runs at
/// the command line and in the servo when a request arrives.
pub fn check_request(cmd: &HandCommand) -> Result<(), Msg> {
    let kind = HandCommandKind::try_from(cmd.kind)
        .map_err(|_| msg(format_args!("unknown request kind {}", cmd.kind)))?;
    let d = cmd.duration_s;
    if !d.is_finite() {
        return Err(msg(format_args!("duration_s {d} s is not a finite number")));
    }
    if d < 0.0 {
        return Err(msg(format_args!("duration_s {d} s is negative")));
    }
    if d > MAX_DURATION_S {
        return Err(msg(format_args!(
            "duration_s {d:e} s is over the {MAX_DURATION_S} s limit"
        )));
    }
    // The threshold the request's kind uses, by its field's name and unit.
    let threshold = match kind {
        HandCommandKind::Guarded if cmd.contact == ContactKind::Position.as_u8() => Some((
            "position_threshold_m",
            cmd.position_threshold_m,
            "m",
            MAX_POSITION_THRESHOLD_M,
        )),
        HandCommandKind::Guarded | HandCommandKind::Grasp => Some((
            "force_threshold_n",
            cmd.force_threshold_n,
            "N",
            MAX_FORCE_THRESHOLD_N,
        )),
        _ => None,
    };
    if let Some((name, t, unit, max)) = threshold {
        if !t.is_finite() {
            return Err(msg(format_args!(
                "{name} {t} {unit} is not a finite number"
            )));
        }
        if t < 0.0 {
            return Err(msg(format_args!("{name} {t} {unit} is negative")));
        }
        if t > max {
            return Err(msg(format_args!(
                "{name} {t:e} {unit} is over the {max} {unit} limit"
            )));
        }
    }
    check_targets(kind, cmd)
}

/// Whether the joint or fingertip targets a request of `kind` uses are finite.
fn check_targets(kind: HandCommandKind, cmd: &HandCommand) -> Result<(), Msg> {
    let uses_targets = matches!(
        kind,
        HandCommandKind::Goto
            | HandCommandKind::TrajectoryJoint
            | HandCommandKind::Guarded
            | HandCommandKind::Stream
    );
    if uses_targets {
        for f in 0..FINGERS {
            for j in 0..JOINTS_PER_FINGER {
                if !cmd.target_rad[f][j].is_finite() {
                    return Err(msg(format_args!(
                        "target_rad finger {f} joint {j} is not a finite number"
                    )));
                }
            }
        }
    }
    if kind == HandCommandKind::TrajectoryTip {
        for f in 0..FINGERS {
            if cmd.tip_m[f].iter().any(|x| !x.is_finite()) {
                return Err(msg(format_args!("tip_m finger {f} is not a finite point")));
            }
        }
    }
    Ok(())
}

/// Tuning of the servo's primitives and safety rules.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoConfig {
    /// Servo rate, Hz.
    pub rate_hz: f64,
    /// Largest tendon tension a command may load further (N).
    pub tendon_limit_n: f64,
    /// A GOTO MOVE has arrived when every joint is this close (rad).
    pub goto_tolerance_rad: f64,
    /// A GOTO MOVE that has not arrived after this long fails (s), unless
    /// the request gives a duration.
    pub goto_timeout_s: f64,
    /// Closing speed of GRASP WITH FORCE (rad/s).
    pub grasp_speed_rad_s: f64,
    /// A streamed target older than this many cycles is stale: hold
    /// ([`stream_stale_cycles`] of [`STREAM_STALE_S`] by default).
    pub stream_stale_cycles: u64,
    /// POSITION CONTACT threshold when the request gives none (m).
    pub position_contact_m: f64,
    /// FORCE CONTACT threshold when the request gives none (N).
    pub force_contact_n: f64,
    /// Cycles between a command and the measurement it shows in (command
    /// applied at the next SYNC, measured at the one after).
    pub contact_lag_cycles: usize,
}

/// How long a streamed target lasts without a newer one, s. The
/// teleoperation mapper refreshes at 100 Hz (10 ms) and may be a few
/// milliseconds late on a loaded machine: 3 of its periods, so one or two
/// late or lost refreshes do not end the stream, and a mapper that stopped
/// is held within 30 ms. (Counted in servo cycles, 3 cycles at 250 Hz were
/// 12 ms, which a 100 Hz mapper's 10 ms period with any jitter overran.)
pub const STREAM_STALE_S: f64 = 0.030;

/// Servo cycles at `rate_hz` that cover `stale_s` (at least one).
pub fn stream_stale_cycles(rate_hz: f64, stale_s: f64) -> u64 {
    ((rate_hz * stale_s).ceil() as u64).max(1)
}

impl Default for ServoConfig {
    fn default() -> Self {
        Self {
            rate_hz: 250.0,
            tendon_limit_n: 120.0,
            goto_tolerance_rad: 0.02,
            goto_timeout_s: 5.0,
            grasp_speed_rad_s: 0.4,
            stream_stale_cycles: stream_stale_cycles(250.0, STREAM_STALE_S),
            position_contact_m: 0.008,
            force_contact_n: 1.5,
            contact_lag_cycles: 2,
        }
    }
}

/// One cycle's measurements and conditions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inputs {
    /// Measured joint angles (rad); the last value kept for missing frames.
    pub joint_rad: FingerJoints,
    /// Flexor tendon tensions (N).
    pub flexor_n: FingerJoints,
    /// Extensor tendon tensions (N).
    pub extensor_n: FingerJoints,
    /// Fingers whose node is faulted (silent for the host, or in fault state).
    pub faulted: [bool; FINGERS],
    /// The fault bits each node last reported (STATUS).
    pub fault_bits: [u8; FINGERS],
    /// Fingers whose tactile pad reports contact.
    pub tactile_contact: [bool; FINGERS],
    /// The emergency stop is latched.
    pub estop: bool,
}

impl Inputs {
    /// Flexor − extensor difference (N).
    pub fn diff(&self, f: usize, j: usize) -> f64 {
        self.flexor_n[f][j] - self.extensor_n[f][j]
    }
}

/// A running request and the fingers it drives.
#[derive(Debug, Clone, Copy)]
struct Task {
    prim: Primitive,
    status: RequestStatus,
    fingers: FingerMask,
    /// Cycles this task's planned motion has run (stands while paused).
    motion: u64,
    /// Joints the tendon force limit held during the task.
    tendon_held: JointMask,
}

/// Targets of this many recent cycles are kept (the contact lag looks back
/// into them).
const HISTORY: usize = 8;
/// Tasks that can run side by side (requests on disjoint fingers).
const TASKS: usize = FINGERS;
/// Requests that can end in one cycle and still each be shown in
/// `last_done` (more are shown late, never lost).
const ENDED_QUEUE: usize = 16;

/// The hand servo's state.
#[derive(Debug)]
pub struct Servo {
    cfg: ServoConfig,
    robot: Robot,
    poses: PoseLibrary,
    limits: Limits,
    cycle: u64,
    /// Fingers whose planned motions are paused.
    paused: FingerMask,
    desired: FingerJoints,
    history: [FingerJoints; HISTORY],
    modes: [NodeMode; FINGERS],
    tasks: [Option<Task>; TASKS],
    newest: usize,
    done: heapless::Deque<RequestStatus, ENDED_QUEUE>,
    last_done: RequestStatus,
    /// Fingers relaxed.
    relaxed: FingerMask,
    /// Fingers held where they are measured while their node is faulted.
    frozen: FingerMask,
    hold_at: FingerJoints,
    estop: bool,
    /// Fingers whose nodes are in hold mode (CONTROL mode 2) after `hold`.
    held_mode: FingerMask,
    /// Fingers to send CONTROL's clear-fault flag to this cycle.
    clear_out: FingerMask,
    /// Per finger: bits cleared by the last clear, and the cycle until which
    /// they are not reacted to.
    cleared_bits: [u8; FINGERS],
    clear_until: [u64; FINGERS],
    /// Per finger: the fault bits it is held for.
    held_for: [u8; FINGERS],
    /// Per finger: the cycle it rejoined its motion, while it catches up.
    rejoined_at: [Option<u64>; FINGERS],
    /// This cycle's safety flags per finger (bit j): measured beyond a
    /// limit, command clamped, held by the tendon limit.
    beyond: [u8; FINGERS],
    clamped: [u8; FINGERS],
    tendon_held: [u8; FINGERS],
    /// Commands moved back inside a joint limit.
    pub limit_clamps: u64,
    /// Commands held back by the tendon force limit.
    pub tendon_limit_hits: u64,
    /// Fingertip-trajectory cycles whose IK missed its tolerance.
    pub ik_misses: u64,
    /// Fingertip-trajectory solves the light per-cycle iterations did not
    /// settle, so the full solve ran.
    pub ik_full_solves: u64,
}

/// A short message without allocation.
pub(crate) type Msg = heapless::String<92>;

/// Appends as much of `text` as fits, whole characters only.
pub(crate) fn push_cut(m: &mut Msg, text: &str) {
    for c in text.chars() {
        if m.push(c).is_err() {
            break;
        }
    }
}

pub(crate) fn msg(args: core::fmt::Arguments<'_>) -> Msg {
    let mut m = Msg::new();
    // A message longer than the buffer is cut; that is all write_fmt can fail on.
    let _ = m.write_fmt(args);
    m
}

impl Servo {
    /// A servo for `robot` with pose library `poses`, starting at `measured`.
    pub fn new(
        cfg: ServoConfig,
        robot: Robot,
        poses: PoseLibrary,
        measured: &FingerJoints,
    ) -> Self {
        let limits = core::array::from_fn(|f| {
            core::array::from_fn(|j| {
                let l = robot.limits(Robot::finger_joint(f, j));
                (l.lower, l.upper)
            })
        });
        Self {
            cfg,
            robot,
            poses,
            limits,
            cycle: 0,
            paused: FingerMask::NONE,
            desired: *measured,
            history: [*measured; HISTORY],
            modes: [NodeMode::Servo; FINGERS],
            tasks: [None; TASKS],
            newest: 0,
            done: heapless::Deque::new(),
            last_done: RequestStatus::none(),
            relaxed: FingerMask::NONE,
            frozen: FingerMask::NONE,
            hold_at: *measured,
            estop: false,
            held_mode: FingerMask::NONE,
            clear_out: FingerMask::NONE,
            cleared_bits: [0; FINGERS],
            clear_until: [0; FINGERS],
            held_for: [0; FINGERS],
            rejoined_at: [None; FINGERS],
            beyond: [0; FINGERS],
            clamped: [0; FINGERS],
            tendon_held: [0; FINGERS],
            limit_clamps: 0,
            tendon_limit_hits: 0,
            ik_misses: 0,
            ik_full_solves: 0,
        }
    }

    /// Cycles run.
    pub fn cycle(&self) -> u64 {
        self.cycle
    }
    /// The joint targets of the last cycle (rad), after the safety rules.
    pub fn desired(&self) -> &FingerJoints {
        &self.desired
    }
    /// The node modes of the last cycle.
    pub fn modes(&self) -> &[NodeMode; FINGERS] {
        &self.modes
    }
    /// The newest request being run (none when idle).
    pub fn active(&self) -> RequestStatus {
        match &self.tasks[self.newest] {
            Some(t) => t.status,
            None => self
                .tasks
                .iter()
                .flatten()
                .max_by_key(|t| t.status.accepted_cycle)
                .map_or(RequestStatus::none(), |t| t.status),
        }
    }

    /// Every request being run.
    pub fn running(&self) -> impl Iterator<Item = &RequestStatus> {
        self.tasks.iter().flatten().map(|t| &t.status)
    }
    /// The last request that ended.
    pub fn last_done(&self) -> &RequestStatus {
        &self.last_done
    }
    /// The robot model.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }
    /// Joint limits `[f][j]` (lower, upper) in rad.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }
    /// Whether the emergency stop holds the hand.
    pub fn estopped(&self) -> bool {
        self.estop
    }
    /// The configuration.
    pub fn config(&self) -> &ServoConfig {
        &self.cfg
    }

    /// The fingers whose nodes are to get CONTROL's clear-fault flag now
    /// (the process sends it with the next CONTROL frames); taking them
    /// resets the request.
    pub fn take_clear(&mut self) -> FingerMask {
        core::mem::take(&mut self.clear_out)
    }

    /// This cycle's flags of finger `f`, as `hand/state` carries them.
    pub fn finger_flags(&self, f: usize) -> shm_layout::hand::FingerFlags {
        shm_layout::hand::FingerFlags {
            beyond_limits: self.beyond[f],
            clamped: self.clamped[f],
            tendon_held: self.tendon_held[f],
            held_for: self.held_for[f],
            frozen: u8::from(self.frozen.has(f)),
            _pad: [0; 3],
        }
    }

    fn cycles_of(&self, s: f64) -> u64 {
        ((s * self.cfg.rate_hz).round() as u64).max(1)
    }

    /// The bits of finger `f` the servo reacts to now.
    fn live_hold_bits(&self, f: usize, inputs: &Inputs) -> u8 {
        let mut bits = inputs.fault_bits[f] & HOLD_BITS;
        if self.cycle <= self.clear_until[f] {
            bits &= !self.cleared_bits[f];
        }
        bits
    }

    /// Whether finger `f` is inside the grace of a clear and its node still
    /// reports a bit it is held for that the clear went out for.
    fn clear_unconfirmed(&self, f: usize, inputs: &Inputs) -> bool {
        self.cycle <= self.clear_until[f]
            && inputs.fault_bits[f] & self.cleared_bits[f] & HOLD_BITS != 0
    }

    /// Fingers whose planned motions are paused.
    pub fn paused(&self) -> FingerMask {
        self.paused
    }

    /// Finger `f`'s fingertip in the palm frame for angles `q`.
    pub fn tip(&self, f: usize, q: &[f64; JOINTS_PER_FINGER]) -> Point3<f64> {
        self.robot.fingertip_in_palm(f, q)
    }
}

#[cfg(test)]
mod tests;
