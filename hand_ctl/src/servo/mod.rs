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
use crate::protocol::NodeMode;
pub(crate) use primitives::Primitive;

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
    /// Fingers whose node is faulted (by the host or by its own STATUS).
    pub faulted: [bool; 4],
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

pub(crate) fn msg(args: core::fmt::Arguments<'_>) -> Msg {
    let mut m = Msg::new();
    // A message longer than the buffer is cut; that is all write_fmt can fail on.
    let _ = m.write_fmt(args);
    m
}

/// "finger 2 faulted and held; the others: NOTE".
fn faulted_note(faulted: u8, note: &str) -> Msg {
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
    let _ = m.write_fmt(format_args!(" faulted and held; the others: {note}"));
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
        });
        self.newest = slot;
        match kind {
            HandCommandKind::Hold => {
                for f in 0..4 {
                    if self.frozen & (1 << f) == 0 {
                        self.desired[f] = inputs.joint_rad[f];
                    }
                }
                self.finish(slot, Outcome::Reached, "holding the measured position");
            }
            HandCommandKind::Relax => {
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
            if inputs.faulted[f] && self.frozen & (1 << f) == 0 {
                self.frozen |= 1 << f;
                self.hold_at[f] = inputs.joint_rad[f];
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
                self.motion_cycle = t.motion;
                let mut end = t.prim.step(self, inputs, &mut t.status);
                // A finger that faulted during the motion held where it was while the
                // others went on; the motion did not do what was asked, so it fails and
                // says which finger held.
                let faulted = t.fingers & self.frozen;
                if faulted != 0
                    && let Some((outcome, note)) = &end
                    && matches!(outcome, Outcome::Reached | Outcome::Contact)
                {
                    for f in 0..4 {
                        if faulted & (1 << f) != 0 {
                            t.status.finger_outcome[f] = Outcome::Failed.as_u8();
                        }
                    }
                    end = Some((Outcome::Failed, faulted_note(faulted, note)));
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
