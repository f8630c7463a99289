//! One servo cycle, in the order the rules apply: faulted fingers are held
//! (and rejoin when their node is back), the emergency stop preempts
//! everything, each task's primitive runs on its own motion clock, node
//! modes follow relax and hold, then [`super::safety`] has the last word and
//! the cycle's flags and history are kept.

use core::fmt::Write as _;

use shm_layout::hand::{FingerJoints, Outcome};
use shm_layout::{FINGERS, FingerMask, JOINTS_PER_FINGER};

use super::primitives::{End, StepView, Tick};
use super::{BEYOND_LIMIT_RAD, Inputs, Msg, Servo, Task, bit_names, msg, push_cut, safety};
use crate::protocol::NodeMode;

impl Servo {
    /// Runs one cycle; returns the joint targets to send.
    pub fn step(&mut self, inputs: &Inputs) -> &FingerJoints {
        self.cycle += 1;
        self.track_faulted(inputs);
        self.track_estop(inputs);
        if self.estop {
            self.desired = self.hold_at;
            self.modes = [NodeMode::Servo; FINGERS];
        } else {
            self.step_tasks(inputs);
            self.set_modes(inputs);
        }
        for f in self.frozen.iter() {
            self.desired[f] = self.hold_at[f];
        }
        safety::apply(self, inputs);
        self.flag_beyond_limits(inputs);
        self.history.rotate_right(1);
        self.history[0] = self.desired;
        if let Some(d) = self.done.pop_front() {
            self.last_done = d;
        }
        &self.desired
    }

    /// A finger whose node is faulted (or reports bits it is held for) is
    /// frozen where it is measured; when the node is back it rejoins
    /// whatever drives it, at the point its motion has reached.
    fn track_faulted(&mut self, inputs: &Inputs) {
        for f in 0..FINGERS {
            let bits = self.live_hold_bits(f, inputs);
            let out = inputs.faulted[f] || bits != 0;
            let frozen = self.frozen.has(f);
            if out && !frozen {
                self.frozen.insert(f);
                self.hold_at[f] = inputs.joint_rad[f];
                self.rejoined_at[f] = None;
            } else if !out && frozen {
                self.frozen.remove(f);
                self.rejoined_at[f] = Some(self.cycle);
                self.desired[f] = self.hold_at[f];
            }
            if out {
                self.held_for[f] |= bits;
            } else {
                self.held_for[f] = 0;
            }
        }
    }

    /// The emergency stop, as it latches, ends every task and holds the
    /// hand where it is measured; it lets go when the latch is released.
    fn track_estop(&mut self, inputs: &Inputs) {
        if inputs.estop && !self.estop {
            self.estop = true;
            self.relaxed = FingerMask::NONE;
            self.hold_at = inputs.joint_rad;
            self.preempt(FingerMask::ALL, Outcome::Failed, "emergency stop");
        } else if !inputs.estop {
            self.estop = false;
        }
    }

    /// Steps every running task and ends those whose primitive ended.
    fn step_tasks(&mut self, inputs: &Inputs) {
        for i in 0..self.tasks.len() {
            let Some(mut t) = self.tasks[i].take() else {
                continue;
            };
            let end = self.step_task(&mut t, inputs);
            self.tasks[i] = Some(t);
            if let Some((outcome, note)) = end {
                self.finish(i, outcome, &note);
            }
        }
    }

    /// One cycle of task `t`: its motion clock runs unless its fingers are
    /// paused; its primitive sees only a [`StepView`].
    fn step_task(&mut self, t: &mut Task, inputs: &Inputs) -> Option<End> {
        if !t.fingers.meets(self.paused) {
            t.motion += 1;
        }
        for f in t.fingers.iter() {
            t.tendon_held.insert_finger(f, self.tendon_held[f]);
        }
        let lag = self.cfg.contact_lag_cycles.min(self.history.len() - 1);
        let mut view = StepView {
            cfg: &self.cfg,
            robot: &self.robot,
            limits: &self.limits,
            now: Tick {
                cycle: self.cycle,
                motion: t.motion,
            },
            frozen: self.frozen,
            lagged: &self.history[lag],
            tendon_held: &self.tendon_held,
            desired: &mut self.desired,
            rejoined_at: &mut self.rejoined_at,
            ik_misses: &mut self.ik_misses,
            ik_full_solves: &mut self.ik_full_solves,
        };
        let end = t.prim.step(&mut view, inputs, &mut t.status);
        self.judge_end(t, end, inputs)
    }

    /// The outcome a task ends with, as its primitive's, unless a finger of
    /// it held for its node is still held (the motion did not do what was
    /// asked: it fails and says which finger held), and noting a joint the
    /// tendon force limit held (a goto that did not arrive says it itself).
    ///
    /// A motion that arrives while a finger of it still reports the bits
    /// its clear went out for (inside [`super::CLEAR_GRACE_S`]: the node has
    /// not yet shown the condition gone) does not end: it waits for the
    /// grace to pass, when bits still reported hold the finger and the
    /// motion fails naming them, as a longer motion does.
    fn judge_end(&self, t: &mut Task, mut end: Option<End>, inputs: &Inputs) -> Option<End> {
        if matches!(end, Some((Outcome::Reached, _)))
            && t.fingers.iter().any(|f| self.clear_unconfirmed(f, inputs))
        {
            return None;
        }
        let faulted = t.fingers.and(self.frozen);
        if !faulted.is_empty()
            && let Some((outcome, note)) = &end
            && matches!(
                outcome,
                Outcome::Reached | Outcome::Contact | Outcome::Grasped
            )
        {
            for f in faulted.iter() {
                t.status.finger_outcome[f] = Outcome::Failed.as_u8();
            }
            end = Some((Outcome::Failed, faulted_note(faulted, &self.held_for, note)));
        }
        if let Some((f, j)) = t.tendon_held.first()
            && let Some((outcome, note)) = &mut end
            && *outcome != Outcome::Preempted
            && !note.contains("tendon force limit")
        {
            note_tendon_limit(note, f, j);
        }
        end
    }

    /// Node modes: relaxed fingers follow where they are measured, fingers
    /// after `hold` are held by their nodes, the others servo.
    fn set_modes(&mut self, inputs: &Inputs) {
        for f in 0..FINGERS {
            if self.relaxed.has(f) {
                self.desired[f] = inputs.joint_rad[f];
                self.modes[f] = NodeMode::Relaxed;
            } else if self.held_mode.has(f) {
                self.modes[f] = NodeMode::Hold;
            } else {
                self.modes[f] = NodeMode::Servo;
            }
        }
    }

    /// Flags the joints measured beyond a limit by more than [`BEYOND_LIMIT_RAD`].
    fn flag_beyond_limits(&mut self, inputs: &Inputs) {
        for f in 0..FINGERS {
            self.beyond[f] = 0;
            for j in 0..JOINTS_PER_FINGER {
                let (lo, hi) = self.limits[f][j];
                let q = inputs.joint_rad[f][j];
                if q < lo - BEYOND_LIMIT_RAD || q > hi + BEYOND_LIMIT_RAD {
                    self.beyond[f] |= 1 << j;
                }
            }
        }
    }
}

/// Appends "held by the tendon force limit at finger F joint J" to `note`
/// (the short form, and `note` cut, when it does not fit).
fn note_tendon_limit(note: &mut Msg, f: usize, j: usize) {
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

/// "finger 2 faulted and held; the others: NOTE", naming the fault bits a
/// finger is held for: "finger 1 faulted and held (over-force (bit 1)); …".
fn faulted_note(faulted: FingerMask, held_for: &[u8; FINGERS], note: &str) -> Msg {
    let mut m = Msg::new();
    let _ = m.push_str(if faulted.count() == 1 {
        "finger "
    } else {
        "fingers "
    });
    for (i, f) in faulted.iter().enumerate() {
        if i > 0 {
            let _ = m.push_str(", ");
        }
        let _ = write!(m, "{f}");
    }
    let _ = m.push_str(" faulted and held");
    if let Some(f) = faulted.iter().find(|f| held_for[*f] != 0) {
        let bits = bit_names(held_for[f]);
        if faulted.count() == 1 {
            let _ = write!(m, " ({bits})");
        } else {
            let _ = write!(m, " ({f}: {bits})");
        }
    }
    let _ = write!(m, "; the others: {note}");
    m
}
