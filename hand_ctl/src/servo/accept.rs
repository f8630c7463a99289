//! How the servo takes a request: duplicates are ignored, unusable or
//! unknown ones refused, `pause`/`resume` and `clear` answered by the servo
//! itself, a newer streamed target folded into the running stream, and any
//! other request built into a primitive that preempts the tasks driving its
//! fingers. Every request ends through [`Servo::post`], so it is shown in
//! `last_done` for at least one cycle.

use shm_layout::hand::{HandCommand, HandCommandKind, Outcome, RequestStatus};
use shm_layout::{FINGERS, FingerMask, FixedText, JointMask};

use super::primitives::{BuildView, ClearWait, Primitive, Tick};
use super::{CLEAR_GRACE_S, CLEAR_WAIT_S, Inputs, Servo, Task, check_request, msg};

impl Servo {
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
        match kind {
            HandCommandKind::Pause | HandCommandKind::Resume => self.accept_pause(kind, cmd),
            HandCommandKind::Clear => self.accept_clear(cmd, inputs),
            _ => {
                // Whoever asks for a new motion wants the hand to move: a pause
                // left by a caller that went away does not outlive it.
                self.paused = FingerMask::NONE;
                if kind == HandCommandKind::Stream && self.update_stream(cmd) {
                    return;
                }
                self.accept_motion(kind, cmd, inputs);
            }
        }
    }

    /// `pause` (of the fingers of its mask, or all) and `resume`: answered at once.
    fn accept_pause(&mut self, kind: HandCommandKind, cmd: &HandCommand) {
        self.paused = match kind {
            HandCommandKind::Pause if cmd.finger_mask == 0 => FingerMask::ALL,
            HandCommandKind::Pause => FingerMask::from_bits(cmd.finger_mask),
            _ => FingerMask::NONE,
        };
        let note = if self.paused.is_empty() {
            "planned motions resumed"
        } else {
            "planned motions paused"
        };
        self.answer(cmd, Outcome::Reached, note);
    }

    /// `clear`: the flag goes out to every finger asked for, whatever it
    /// reported last, and a task waits for the nodes to report no bits.
    fn accept_clear(&mut self, cmd: &HandCommand, inputs: &Inputs) {
        let mask = FingerMask::or_all(cmd.finger_mask);
        self.clear_out = self.clear_out.union(mask);
        let until = self.cycle + self.cycles_of(CLEAR_GRACE_S);
        for f in mask.iter() {
            self.cleared_bits[f] = inputs.fault_bits[f];
            self.clear_until[f] = until;
        }
        let prim = Primitive::Clear(ClearWait {
            mask,
            deadline: self.cycle + self.cycles_of(CLEAR_WAIT_S),
            since: self.cycle,
        });
        // A clear drives no finger.
        self.start_task(cmd, prim, FingerMask::NONE);
    }

    /// Folds a newer streamed target into the running stream (newest wins;
    /// the stream keeps running under the newest id); false when none runs.
    fn update_stream(&mut self, cmd: &HandCommand) -> bool {
        let (cycle, limits) = (self.cycle, &self.limits);
        let Some(t) = self.tasks.iter_mut().flatten().find(|t| t.prim.is_stream()) else {
            return false;
        };
        t.prim.update_stream(cmd, cycle, limits);
        t.status.request_id = cmd.request_id;
        true
    }

    /// Any request that drives fingers: built into a primitive that
    /// preempts the tasks on its fingers; `hold` and `relax` end at once.
    fn accept_motion(&mut self, kind: HandCommandKind, cmd: &HandCommand, inputs: &Inputs) {
        let view = BuildView {
            cfg: &self.cfg,
            robot: &self.robot,
            poses: &self.poses,
            limits: &self.limits,
            desired: &self.desired,
            now: Tick {
                cycle: self.cycle,
                motion: 0,
            },
        };
        let prim = match Primitive::build(&view, kind, cmd, inputs) {
            Ok(p) => p,
            Err(why) => {
                self.refuse(cmd, &why);
                return;
            }
        };
        let fingers = prim.fingers(kind, cmd);
        self.preempt(fingers, Outcome::Preempted, "replaced by a newer request");
        self.take_fingers(fingers, inputs);
        let Some(slot) = self.start_task(cmd, prim, fingers) else {
            return;
        };
        match kind {
            HandCommandKind::Hold => {
                for f in (0..FINGERS).filter(|f| !self.frozen.has(*f)) {
                    self.desired[f] = inputs.joint_rad[f];
                }
                // The nodes hold their measured position themselves (CONTROL
                // mode 2) until the next request.
                self.held_mode = FingerMask::ALL;
                self.finish(slot, Outcome::Reached, "holding the measured position");
            }
            HandCommandKind::Relax => {
                self.held_mode = FingerMask::NONE;
                self.relaxed = FingerMask::ALL;
                self.finish(slot, Outcome::Reached, "relaxed");
            }
            _ => {}
        }
    }

    /// A new request takes `fingers`: they are no longer relaxed or held in
    /// node hold mode, are frozen only if faulted now, and their latched
    /// fault bits are cleared.
    fn take_fingers(&mut self, fingers: FingerMask, inputs: &Inputs) {
        let faulted = FingerMask::from_fn(|f| inputs.faulted[f]);
        self.frozen = self.frozen.minus(fingers).union(faulted.and(fingers));
        self.relaxed = self.relaxed.minus(fingers);
        self.held_mode = self.held_mode.minus(fingers);
        // Faults latched by a condition that is gone (a late host, a force
        // since relieved) are cleared as the new request starts; bits that
        // come back are reacted to once the nodes had time to report.
        self.clear_faults(fingers, inputs);
        for f in fingers.iter() {
            self.rejoined_at[f] = None;
            if !self.frozen.has(f) {
                self.held_for[f] = 0;
            }
        }
    }

    /// Runs `prim` for `cmd` in a free task slot (refused when there is
    /// none); returns the slot.
    fn start_task(
        &mut self,
        cmd: &HandCommand,
        prim: Primitive,
        fingers: FingerMask,
    ) -> Option<usize> {
        let Some(slot) = self.tasks.iter().position(Option::is_none) else {
            self.refuse(cmd, "no free task slot");
            return None;
        };
        self.tasks[slot] = Some(Task {
            prim,
            status: self.status(cmd, Outcome::Running, 0),
            fingers,
            motion: 0,
            tendon_held: JointMask::NONE,
        });
        self.newest = slot;
        Some(slot)
    }

    /// The status of `cmd` accepted this cycle.
    fn status(&self, cmd: &HandCommand, outcome: Outcome, ended_cycle: u64) -> RequestStatus {
        RequestStatus {
            request_id: cmd.request_id,
            kind: cmd.kind,
            outcome: outcome.as_u8(),
            finger_outcome: [0; FINGERS],
            _pad: [0; 2],
            accepted_cycle: self.cycle,
            ended_cycle,
            message: FixedText::empty(),
        }
    }

    /// Asks for the clear-fault flag for the fingers of `fingers` whose nodes
    /// report bits, and stops reacting to those bits until the nodes had time
    /// to report them gone.
    fn clear_faults(&mut self, fingers: FingerMask, inputs: &Inputs) {
        let until = self.cycle + self.cycles_of(CLEAR_GRACE_S);
        for f in fingers.iter().filter(|f| inputs.fault_bits[*f] != 0) {
            self.clear_out.insert(f);
            self.cleared_bits[f] = inputs.fault_bits[f];
            self.clear_until[f] = until;
        }
    }

    pub(super) fn post(&mut self, status: RequestStatus) {
        // More than the queue holds ended in one cycle: the oldest is shown
        // as the last finished one (late, never lost) to make room.
        if self.done.is_full()
            && let Some(old) = self.done.pop_front()
        {
            self.last_done = old;
        }
        if let Err(status) = self.done.push_back(status) {
            // Unreachable with a non-zero queue; still, nothing is dropped.
            self.last_done = status;
        }
    }

    fn refuse(&mut self, cmd: &HandCommand, why: &str) {
        self.answer(cmd, Outcome::Failed, why);
    }

    /// Ends `cmd` in the cycle it arrived, with `outcome` and `note`.
    fn answer(&mut self, cmd: &HandCommand, outcome: Outcome, note: &str) {
        let mut s = self.status(cmd, outcome, self.cycle.max(1));
        s.message = FixedText::new(note);
        self.post(s);
    }

    /// Ends task `i` with `outcome`.
    pub(super) fn finish(&mut self, i: usize, outcome: Outcome, note: &str) {
        if let Some(t) = self.tasks[i].take() {
            let mut done = t.status;
            done.outcome = outcome.as_u8();
            done.ended_cycle = self.cycle.max(1);
            done.message.set(note);
            self.post(done);
        }
    }

    /// Ends every task driving a finger of `fingers`.
    pub(super) fn preempt(&mut self, fingers: FingerMask, outcome: Outcome, note: &str) {
        for i in 0..self.tasks.len() {
            if self.tasks[i]
                .as_ref()
                .is_some_and(|t| t.fingers.meets(fingers))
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
}
