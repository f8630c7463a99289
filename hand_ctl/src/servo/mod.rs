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

mod primitives;
pub mod safety;
pub mod trajectory;

use core::fmt::Write as _;

use kinematics::Robot;
use nalgebra::Point3;
use shm_layout::FixedText;
use shm_layout::hand::{
    ContactKind, FingerJoints, HandCommand, HandCommandKind, Outcome, RequestStatus,
};

use crate::poses::PoseLibrary;
use crate::protocol::{NodeMode, fault_bit};
pub(crate) use primitives::Primitive;
pub use primitives::{GRASP_STALL_S, GRASP_TIME_LIMIT_S};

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
    let t = cmd.threshold;
    let (unit, max) = match kind {
        HandCommandKind::Guarded if cmd.contact == ContactKind::Position.as_u8() => {
            ("m", MAX_POSITION_THRESHOLD_M)
        }
        _ => ("N", MAX_FORCE_THRESHOLD_N),
    };
    if matches!(kind, HandCommandKind::Guarded | HandCommandKind::Grasp) {
        if !t.is_finite() {
            return Err(msg(format_args!(
                "threshold {t} {unit} is not a finite number"
            )));
        }
        if t < 0.0 {
            return Err(msg(format_args!("threshold {t} {unit} is negative")));
        }
        if t > max {
            return Err(msg(format_args!(
                "threshold {t:e} {unit} is over the {max} {unit} limit"
            )));
        }
    }
    let uses_targets = matches!(
        kind,
        HandCommandKind::Goto
            | HandCommandKind::TrajectoryJoint
            | HandCommandKind::Guarded
            | HandCommandKind::Stream
    );
    if uses_targets {
        for f in 0..4 {
            for j in 0..4 {
                if !cmd.target_rad[f][j].is_finite() {
                    return Err(msg(format_args!(
                        "target_rad finger {f} joint {j} is not a finite number"
                    )));
                }
            }
        }
    }
    if kind == HandCommandKind::TrajectoryTip {
        for f in 0..4 {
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
    /// A streamed target older than this many cycles is stale: hold.
    pub stream_stale_cycles: u64,
    /// POSITION CONTACT threshold when the request gives none (m).
    pub position_contact_m: f64,
    /// FORCE CONTACT threshold when the request gives none (N).
    pub force_contact_n: f64,
    /// Cycles between a command and the measurement it shows in (command
    /// applied at the next SYNC, measured at the one after).
    pub contact_lag_cycles: usize,
}

impl Default for ServoConfig {
    fn default() -> Self {
        Self {
            rate_hz: 250.0,
            tendon_limit_n: 120.0,
            goto_tolerance_rad: 0.02,
            goto_timeout_s: 5.0,
            grasp_speed_rad_s: 0.4,
            stream_stale_cycles: 3,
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
    pub faulted: [bool; 4],
    /// The fault bits each node last reported (STATUS).
    pub fault_bits: [u8; 4],
    /// Fingers whose tactile pad reports contact.
    pub tactile_contact: [bool; 4],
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
    fingers: u8,
    /// Cycles this task's planned motion has run (stands while paused).
    motion: u64,
    /// Joints (bit 4f + j) the tendon force limit held during the task.
    tendon_held: u16,
}

/// The hand servo's state.
#[derive(Debug)]
pub struct Servo {
    cfg: ServoConfig,
    robot: Robot,
    poses: PoseLibrary,
    limits: [[(f64, f64); 4]; 4],
    cycle: u64,
    /// The clock of the task being built or stepped: its planned motion's
    /// cycles, which stand while its fingers are paused.
    motion_cycle: u64,
    /// Fingers whose planned motions are paused.
    paused: u8,
    desired: FingerJoints,
    history: [FingerJoints; 8],
    modes: [NodeMode; 4],
    tasks: [Option<Task>; 4],
    newest: usize,
    done: heapless::Deque<RequestStatus, 16>,
    last_done: RequestStatus,
    /// Fingers relaxed (bit f).
    relaxed: u8,
    frozen: u8,
    hold_at: FingerJoints,
    estop: bool,
    /// Fingers whose nodes are in hold mode (CONTROL mode 2) after `hold`.
    held_mode: u8,
    /// Fingers to send CONTROL's clear-fault flag to this cycle.
    clear_out: u8,
    /// Per finger: bits cleared by the last clear, and the cycle until which
    /// they are not reacted to.
    cleared_bits: [u8; 4],
    clear_until: [u64; 4],
    /// Per finger: the fault bits it is held for.
    held_for: [u8; 4],
    /// Per finger: the cycle it rejoined its motion, while it catches up.
    rejoined_at: [Option<u64>; 4],
    /// This cycle's safety flags per finger (bit j): measured beyond a
    /// limit, command clamped, held by the tendon limit.
    beyond: [u8; 4],
    clamped: [u8; 4],
    tendon_held: [u8; 4],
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

/// "finger 2 faulted and held; the others: NOTE", naming the fault bits a
/// finger is held for: "finger 1 faulted and held (over-force (bit 1)); …".
fn faulted_note(faulted: u8, held_for: &[u8; 4], note: &str) -> Msg {
    let mut m = Msg::new();
    let n = faulted.count_ones();
    let _ = m.push_str(if n == 1 { "finger " } else { "fingers " });
    let mut first = true;
    for f in 0..4u8 {
        if faulted & (1 << f) != 0 {
            if !first {
                let _ = m.push_str(", ");
            }
            let _ = m.push(char::from(b'0' + f));
            first = false;
        }
    }
    let _ = m.push_str(" faulted and held");
    if let Some(f) = (0..4).find(|f| faulted & (1 << f) != 0 && held_for[*f] != 0) {
        let bits = bit_names(held_for[f]);
        if faulted.count_ones() == 1 {
            let _ = m.write_fmt(format_args!(" ({bits})"));
        } else {
            let _ = m.write_fmt(format_args!(" ({f}: {bits})"));
        }
    }
    let _ = m.write_fmt(format_args!("; the others: {note}"));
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
            motion_cycle: 0,
            paused: 0,
            desired: *measured,
            history: [*measured; 8],
            modes: [NodeMode::Servo; 4],
            tasks: [None; 4],
            newest: 0,
            done: heapless::Deque::new(),
            last_done: RequestStatus::none(),
            relaxed: 0,
            frozen: 0,
            hold_at: *measured,
            estop: false,
            held_mode: 0,
            clear_out: 0,
            cleared_bits: [0; 4],
            clear_until: [0; 4],
            held_for: [0; 4],
            rejoined_at: [None; 4],
            beyond: [0; 4],
            clamped: [0; 4],
            tendon_held: [0; 4],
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
    pub fn modes(&self) -> &[NodeMode; 4] {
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
    pub fn limits(&self) -> &[[(f64, f64); 4]; 4] {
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
    pub fn take_clear(&mut self) -> u8 {
        core::mem::take(&mut self.clear_out)
    }

    /// This cycle's flags of finger `f`, as `hand/state` carries them.
    pub fn finger_flags(&self, f: usize) -> shm_layout::hand::FingerFlags {
        shm_layout::hand::FingerFlags {
            beyond_limits: self.beyond[f],
            clamped: self.clamped[f],
            tendon_held: self.tendon_held[f],
            held_for: self.held_for[f],
            frozen: u8::from(self.frozen & (1 << f) != 0),
            _pad: [0; 3],
        }
    }

    fn cycles_of(&self, s: f64) -> u64 {
        ((s * self.cfg.rate_hz).round() as u64).max(1)
    }

    /// Asks for the clear-fault flag for the fingers of `fingers` whose nodes
    /// report bits, and stops reacting to those bits until the nodes had time
    /// to report them gone.
    fn clear_faults(&mut self, fingers: u8, inputs: &Inputs) {
        let until = self.cycle + self.cycles_of(CLEAR_GRACE_S);
        for f in 0..4 {
            if fingers & (1 << f) != 0 && inputs.fault_bits[f] != 0 {
                self.clear_out |= 1 << f;
                self.cleared_bits[f] = inputs.fault_bits[f];
                self.clear_until[f] = until;
            }
        }
    }

    /// The bits of finger `f` the servo reacts to now.
    fn live_hold_bits(&self, f: usize, inputs: &Inputs) -> u8 {
        let mut bits = inputs.fault_bits[f] & HOLD_BITS;
        if self.cycle <= self.clear_until[f] {
            bits &= !self.cleared_bits[f];
        }
        bits
    }

    /// Whether finger `f` rejoined its motion and has not caught up yet.
    pub(crate) fn settling(&self, f: usize) -> Option<u64> {
        self.rejoined_at[f].map(|c| self.cycle.saturating_sub(c))
    }

    /// Finger `f` has caught up with its motion after rejoining it.
    pub(crate) fn settled(&mut self, f: usize) {
        self.rejoined_at[f] = None;
    }

    /// Joints of finger `f` the tendon force limit held last cycle.
    pub(crate) fn tendon_held_joints(&self, f: usize) -> u8 {
        self.tendon_held[f]
    }

    fn post(&mut self, status: RequestStatus) {
        if self.done.push_back(status).is_err() {
            // More than the queue holds ended in one cycle: the oldest is shown late, never lost.
            if let Some(old) = self.done.pop_front() {
                self.last_done = old;
            }
            let _ = self.done.push_back(status);
        }
    }

    fn refuse(&mut self, cmd: &HandCommand, why: &str) {
        self.answer(cmd, Outcome::Failed, why);
    }

    /// Ends `cmd` in the cycle it arrived, with `outcome` and `note`.
    fn answer(&mut self, cmd: &HandCommand, outcome: Outcome, note: &str) {
        self.post(RequestStatus {
            request_id: cmd.request_id,
            kind: cmd.kind,
            outcome: outcome.as_u8(),
            finger_outcome: [0; 4],
            _pad: [0; 2],
            accepted_cycle: self.cycle,
            ended_cycle: self.cycle.max(1),
            message: FixedText::new(note),
        });
    }

    /// Ends task `i` with `outcome`.
    fn finish(&mut self, i: usize, outcome: Outcome, note: &str) {
        if let Some(t) = self.tasks[i].take() {
            let mut done = t.status;
            done.outcome = outcome.as_u8();
            done.ended_cycle = self.cycle.max(1);
            done.message.set(note);
            self.post(done);
        }
    }

    /// Ends every task driving a finger of `fingers`.
    fn preempt(&mut self, fingers: u8, outcome: Outcome, note: &str) {
        for i in 0..self.tasks.len() {
            if self.tasks[i]
                .as_ref()
                .is_some_and(|t| t.fingers & fingers != 0)
            {
                self.finish(i, outcome, note);
            }
        }
    }

    fn known(&self, id: u64) -> bool {
        self.last_done.request_id == id
            || self.done.iter().any(|d| d.request_id == id)
            || self
                .tasks
                .iter()
                .flatten()
                .any(|t| t.status.request_id == id)
    }

    /// Takes a request. Duplicates of a running or recent request (same id)
    /// are ignored, so a sender may repeat a request until it sees it.
    /// Requests on disjoint fingers run side by side; a request preempts
    /// those that drive any of its fingers.
    pub fn accept(&mut self, cmd: &HandCommand, inputs: &Inputs) {
        if cmd.request_id == 0 || self.known(cmd.request_id) {
            return;
        }
        let Ok(kind) = HandCommandKind::try_from(cmd.kind) else {
            let m = msg(format_args!("unknown request kind {}", cmd.kind));
            self.refuse(cmd, &m);
            return;
        };
        if let Err(why) = check_request(cmd) {
            self.refuse(cmd, &why);
            return;
        }
        if self.estop {
            self.refuse(
                cmd,
                "emergency stop latched: the hand holds until it is cleared",
            );
            return;
        }
        if matches!(kind, HandCommandKind::Pause | HandCommandKind::Resume) {
            self.paused = match kind {
                HandCommandKind::Pause if cmd.finger_mask == 0 => 0xF,
                HandCommandKind::Pause => cmd.finger_mask & 0xF,
                _ => 0,
            };
            let note = if self.paused != 0 {
                "planned motions paused"
            } else {
                "planned motions resumed"
            };
            self.answer(cmd, Outcome::Reached, note);
            return;
        }
        if kind == HandCommandKind::Clear {
            let mask = if cmd.finger_mask & 0xF == 0 {
                0xF
            } else {
                cmd.finger_mask & 0xF
            };
            // Every finger asked for gets the flag, whatever it reported last.
            self.clear_out |= mask;
            let until = self.cycle + self.cycles_of(CLEAR_GRACE_S);
            for f in 0..4 {
                if mask & (1 << f) != 0 {
                    self.cleared_bits[f] = inputs.fault_bits[f];
                    self.clear_until[f] = until;
                }
            }
            let Some(slot) = self.tasks.iter().position(Option::is_none) else {
                self.refuse(cmd, "no free task slot");
                return;
            };
            self.tasks[slot] = Some(Task {
                prim: Primitive::Clear {
                    mask,
                    deadline: self.cycle + self.cycles_of(CLEAR_WAIT_S),
                    since: self.cycle,
                },
                status: RequestStatus {
                    request_id: cmd.request_id,
                    kind: cmd.kind,
                    outcome: Outcome::Running.as_u8(),
                    finger_outcome: [0; 4],
                    _pad: [0; 2],
                    accepted_cycle: self.cycle,
                    ended_cycle: 0,
                    message: FixedText::empty(),
                },
                fingers: 0,
                motion: 0,
                tendon_held: 0,
            });
            self.newest = slot;
            return;
        }
        // Whoever asks for a new motion wants the hand to move: a pause
        // left by a caller that went away does not outlive it.
        self.paused = 0;
        if kind == HandCommandKind::Stream
            && let Some(t) = self
                .tasks
                .iter_mut()
                .flatten()
                .find(|t| matches!(t.prim, Primitive::Stream { .. }))
        {
            // Newest wins; the stream keeps running under the newest id.
            t.prim.update_stream(cmd, self.cycle, &self.limits);
            t.status.request_id = cmd.request_id;
            return;
        }
        self.motion_cycle = 0;
        let prim = match Primitive::build(self, kind, cmd, inputs) {
            Ok(p) => p,
            Err(why) => {
                self.refuse(cmd, &why);
                return;
            }
        };
        let fingers = prim.fingers(kind, cmd);
        self.preempt(fingers, Outcome::Preempted, "replaced by a newer request");
        let faulted = inputs
            .faulted
            .iter()
            .enumerate()
            .fold(0u8, |m, (f, x)| m | (u8::from(*x) << f));
        self.frozen = (self.frozen & !fingers) | (faulted & fingers);
        self.relaxed &= !fingers;
        self.held_mode &= !fingers;
        // Faults latched by a condition that is gone (a late host, a force
        // since relieved) are cleared as the new request starts; bits that
        // come back are reacted to once the nodes had time to report.
        self.clear_faults(fingers, inputs);
        for f in 0..4 {
            if fingers & (1 << f) != 0 {
                self.rejoined_at[f] = None;
                if self.frozen & (1 << f) == 0 {
                    self.held_for[f] = 0;
                }
            }
        }
        let status = RequestStatus {
            request_id: cmd.request_id,
            kind: cmd.kind,
            outcome: Outcome::Running.as_u8(),
            finger_outcome: [0; 4],
            _pad: [0; 2],
            accepted_cycle: self.cycle,
            ended_cycle: 0,
            message: FixedText::empty(),
        };
        let Some(slot) = self.tasks.iter().position(Option::is_none) else {
            self.refuse(cmd, "no free task slot");
            return;
        };
        self.tasks[slot] = Some(Task {
            prim,
            status,
            fingers,
            motion: 0,
            tendon_held: 0,
        });
        self.newest = slot;
        match kind {
            HandCommandKind::Hold => {
                for f in 0..4 {
                    if self.frozen & (1 << f) == 0 {
                        self.desired[f] = inputs.joint_rad[f];
                    }
                }
                // The nodes hold their measured position themselves (CONTROL
                // mode 2) until the next request.
                self.held_mode = 0xF;
                self.finish(slot, Outcome::Reached, "holding the measured position");
            }
            HandCommandKind::Relax => {
                self.held_mode = 0;
                self.relaxed = 0xF;
                self.finish(slot, Outcome::Reached, "relaxed");
            }
            _ => {}
        }
    }

    /// Runs one cycle; returns the joint targets to send.
    pub fn step(&mut self, inputs: &Inputs) -> &FingerJoints {
        self.cycle += 1;
        for f in 0..4 {
            let bits = self.live_hold_bits(f, inputs);
            let out = inputs.faulted[f] || bits != 0;
            let frozen = self.frozen & (1 << f) != 0;
            if out && !frozen {
                self.frozen |= 1 << f;
                self.hold_at[f] = inputs.joint_rad[f];
                self.rejoined_at[f] = None;
            } else if !out && frozen {
                // The node is back: the finger rejoins whatever drives it,
                // at the point its motion has reached.
                self.frozen &= !(1 << f);
                self.rejoined_at[f] = Some(self.cycle);
                self.desired[f] = self.hold_at[f];
            }
            if out {
                self.held_for[f] |= bits;
            } else {
                self.held_for[f] = 0;
            }
        }
        if inputs.estop && !self.estop {
            self.estop = true;
            self.relaxed = 0;
            self.hold_at = inputs.joint_rad;
            self.preempt(0xF, Outcome::Failed, "emergency stop");
        } else if !inputs.estop {
            self.estop = false;
        }
        if self.estop {
            self.desired = self.hold_at;
            self.modes = [NodeMode::Servo; 4];
        } else {
            for i in 0..self.tasks.len() {
                let Some(mut t) = self.tasks[i].take() else {
                    continue;
                };
                if t.fingers & self.paused == 0 {
                    t.motion += 1;
                }
                for f in 0..4 {
                    if t.fingers & (1 << f) != 0 {
                        t.tendon_held |= u16::from(self.tendon_held[f]) << (4 * f);
                    }
                }
                self.motion_cycle = t.motion;
                let mut end = t.prim.step(self, inputs, &mut t.status);
                // A finger that faulted during the motion held where it was while the
                // others went on; if it is still held when the motion ends, the motion
                // did not do what was asked, so it fails and says which finger held.
                let faulted = t.fingers & self.frozen;
                if faulted != 0
                    && let Some((outcome, note)) = &end
                    && matches!(
                        outcome,
                        Outcome::Reached | Outcome::Contact | Outcome::Grasped
                    )
                {
                    for f in 0..4 {
                        if faulted & (1 << f) != 0 {
                            t.status.finger_outcome[f] = Outcome::Failed.as_u8();
                        }
                    }
                    end = Some((Outcome::Failed, faulted_note(faulted, &self.held_for, note)));
                }
                // A joint the tendon force limit held did not go where it was sent:
                // the outcome says so (a goto that did not arrive says it itself).
                if t.tendon_held != 0
                    && let Some((outcome, note)) = &mut end
                    && *outcome != Outcome::Preempted
                    && !note.contains("tendon force limit")
                {
                    let b = t.tendon_held.trailing_zeros();
                    let (f, j) = (b / 4, b % 4);
                    let long = msg(format_args!(
                        "; held by the tendon force limit at finger {f} joint {j}"
                    ));
                    let short = msg(format_args!("; tendon limit held f{f} j{j}"));
                    let add = if note.len() + long.len() <= note.capacity() {
                        long
                    } else {
                        short
                    };
                    while note.len() + add.len() > note.capacity() {
                        if note.pop().is_none() {
                            break;
                        }
                    }
                    push_cut(note, &add);
                }
                self.tasks[i] = Some(t);
                if let Some((outcome, note)) = end {
                    self.finish(i, outcome, &note);
                }
            }
            for f in 0..4 {
                if self.relaxed & (1 << f) != 0 {
                    self.desired[f] = inputs.joint_rad[f];
                    self.modes[f] = NodeMode::Relaxed;
                } else if self.held_mode & (1 << f) != 0 {
                    self.modes[f] = NodeMode::Hold;
                } else {
                    self.modes[f] = NodeMode::Servo;
                }
            }
        }
        for f in 0..4 {
            if self.frozen & (1 << f) != 0 {
                self.desired[f] = self.hold_at[f];
            }
        }
        safety::apply(self, inputs);
        for f in 0..4 {
            self.beyond[f] = 0;
            for j in 0..4 {
                let (lo, hi) = self.limits[f][j];
                let q = inputs.joint_rad[f][j];
                if q < lo - BEYOND_LIMIT_RAD || q > hi + BEYOND_LIMIT_RAD {
                    self.beyond[f] |= 1 << j;
                }
            }
        }
        self.history.rotate_right(1);
        self.history[0] = self.desired;
        if let Some(d) = self.done.pop_front() {
            self.last_done = d;
        }
        &self.desired
    }

    /// Fingers whose planned motions are paused.
    pub fn paused(&self) -> u8 {
        self.paused
    }

    /// The targets of `lag` cycles ago (0: this cycle's).
    pub(crate) fn desired_ago(&self, lag: usize) -> &FingerJoints {
        &self.history[lag.min(self.history.len() - 1)]
    }

    /// Finger `f`'s fingertip in the palm frame for angles `q`.
    pub fn tip(&self, f: usize, q: &[f64; 4]) -> Point3<f64> {
        self.robot.fingertip_in_palm(f, q)
    }

    /// The default contact threshold of a kind.
    pub(crate) fn default_threshold(&self, kind: ContactKind) -> f64 {
        match kind {
            ContactKind::Position => self.cfg.position_contact_m,
            ContactKind::Force => self.cfg.force_contact_n,
            ContactKind::Tactile => 0.0,
        }
    }
}

#[cfg(test)]
mod tests;
