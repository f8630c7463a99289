//! One cycle of the hard loop, as its steps: [`ServoLoop::wait`] for the
//! period → [`ServoLoop::gather`] the nodes' answers to SYNC →
//! [`ServoLoop::inputs`] of the servo → [`ServoLoop::compute`] the frames
//! to send → [`ServoLoop::outputs`] on the bus and `hand/state` →
//! [`ServoLoop::record`] the cycle's timing. The time is passed in: the
//! caller's `now` starts the wait, the period's start flows from the wait
//! into every later step, and the steps that compute read no clock (the
//! bus steps read it to keep their deadlines, the record step to measure).

use std::time::Duration;

use dex_runtime::runner::RunContext;
use shm_layout::FINGERS;
use shm_layout::FingerMask;
use shm_layout::monotonic_ns;

use super::{LoopError, ServoLoop, TACTILE_STALE_NS, WARM_NS};
use crate::bus::{BusError, CanBus, CanFrame};
use crate::protocol::{self, Message, StateFrames};
use crate::servo::Inputs;

/// Frames a cycle sends after computing: a CONTROL and a POSITION_CMD per finger.
const OUT_FRAMES: usize = 2 * FINGERS;

/// The frames one cycle sends after computing.
pub(super) type OutFrames = heapless::Vec<CanFrame, OUT_FRAMES>;

/// When a cycle's steps happened (monotonic and thread CPU time, ns).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct CycleTimes {
    /// The period's start as the loop woke up for it.
    pub start: u64,
    /// How late that was.
    pub late: u64,
    pub sync_sent: u64,
    pub gathered: u64,
    pub cpu_gathered: u64,
    pub computed: u64,
    pub cpu_computed: u64,
    pub written: u64,
    pub cpu_written: u64,
}

impl<B: CanBus> ServoLoop<B> {
    /// One servo cycle, starting with the wait for its scheduled time from
    /// `now_ns` (the caller's monotonic time, [`shm_layout::monotonic_ns`]).
    /// The e-stop latch and the heartbeat are reached through `cx` (the
    /// runner's, or one made by a benchmark).
    pub fn cycle(&mut self, cx: &mut RunContext, now_ns: u64) -> Result<(), LoopError> {
        let mut t = self.wait(cx, now_ns)?;
        self.gather(&mut t)?;
        let inputs = self.inputs(cx, t.start);
        let frames = self.compute(&inputs);
        t.cpu_computed = self.thread_cpu_ns();
        t.computed = monotonic_ns();
        self.outputs(&frames, inputs.estop, &mut t)?;
        self.record(cx, &t);
        Ok(())
    }

    /// Sleeps on the bus (handling STATUS frames) until just before the
    /// period starts, then polls the last stretch: a timed wake-up is late
    /// by tens of µs, a poll is not. Moves the schedule on (afresh after an
    /// overrun of more than a period).
    fn wait(&mut self, cx: &mut RunContext, now_ns: u64) -> Result<CycleTimes, LoopError> {
        self.pump_from(now_ns, self.next_ns.saturating_sub(self.cfg.spin_ns), false)?;
        let mut warmed = false;
        while monotonic_ns() < self.next_ns {
            self.poll_once()?;
            if !warmed && monotonic_ns() + WARM_NS >= self.next_ns {
                self.warm_up(cx);
                warmed = true;
            }
        }
        let start = monotonic_ns();
        let late = start.saturating_sub(self.next_ns);
        self.next_ns += self.period_ns;
        if start > self.next_ns {
            // More than a period late: start the schedule afresh rather than race to catch up.
            self.stats.overrun();
            self.next_ns = start + self.period_ns;
        }
        Ok(CycleTimes {
            start,
            late,
            ..CycleTimes::default()
        })
    }

    /// SYNC, then the nodes' state frames until every node that is not
    /// faulted has answered or the gather deadline passes; accounts them.
    fn gather(&mut self, t: &mut CycleTimes) -> Result<(), BusError> {
        self.m.got = StateFrames::none();
        self.bus
            .send(&protocol::encode(&Message::Sync { counter: self.sync }).frame)?;
        self.sync = self.sync.wrapping_add(1);
        t.sync_sent = monotonic_ns();
        // The nodes answer within ~100 µs: poll for that long rather than
        // sleep, so the thread is on its CPU with its caches warm when the
        // last frame comes; then sleep out the rest of the deadline.
        let deadline = t.start + self.cfg.gather_ns;
        let spin_until = (t.sync_sent + self.cfg.gather_spin_ns).min(deadline);
        while !self.m.complete_but_faulted() && monotonic_ns() < spin_until {
            self.poll_once()?;
        }
        self.pump_until(deadline, true)?;
        t.gathered = monotonic_ns();
        t.cpu_gathered = self.thread_cpu_ns();
        self.m.account();
        Ok(())
    }

    /// The servo's inputs for the cycle that started at `start_ns`: the
    /// measurements, the e-stop latch and the newest tactile scan (no
    /// contact once it is older than [`TACTILE_STALE_NS`]).
    fn inputs(&mut self, cx: &mut RunContext, start_ns: u64) -> Inputs {
        let estop = cx.estop();
        loop {
            match self.ports.tactile.receive() {
                Ok(Some(s)) => {
                    self.tactile = core::array::from_fn(|f| s.pads[f].contact != 0);
                    self.tactile_ns = start_ns;
                }
                Ok(None) => break,
                Err(_) => {
                    self.m.ipc_errors += 1;
                    break;
                }
            }
        }
        if start_ns.saturating_sub(self.tactile_ns) > TACTILE_STALE_NS {
            self.tactile = [false; FINGERS];
        }
        Inputs {
            joint_rad: self.m.joint,
            flexor_n: self.m.flexor,
            extensor_n: self.m.extensor,
            faulted: self.m.faulted(),
            fault_bits: core::array::from_fn(|f| self.m.node[f].fault_bits),
            tactile_contact: self.tactile,
            estop,
        }
    }

    /// New requests, the servo's step, and the frames that carry its
    /// result: CONTROL on mode changes (and every [`super::CONTROL_REFRESH_S`],
    /// or with the clear-fault flag), the four POSITION_CMDs.
    fn compute(&mut self, inputs: &Inputs) -> OutFrames {
        loop {
            match self.ports.commands.receive() {
                Ok(Some(c)) => self.servo.accept(&c, inputs),
                Ok(None) => break,
                Err(_) => {
                    self.m.ipc_errors += 1;
                    break;
                }
            }
        }
        let desired = *self.servo.step(inputs);
        // Mode changes and the four commands go out together: one datagram
        // on cannelloni, one write per frame on SocketCAN.
        let mut out = OutFrames::new();
        self.control_frames(&mut out);
        for (f, target_rad) in desired.iter().enumerate() {
            let m = Message::PositionCmd {
                finger: f as u8,
                target_rad: *target_rad,
            };
            let _ = out.push(protocol::encode(&m).frame);
        }
        out
    }

    /// CONTROL frames for the fingers whose mode changed, that are due a
    /// refresh, or that get the clear-fault flag (every finger the first
    /// time: latched bits of a previous host are cleared).
    fn control_frames(&mut self, out: &mut OutFrames) {
        let modes = *self.servo.modes();
        let refresh = self.servo.cycle().is_multiple_of(self.control_refresh);
        let asked = self.servo.take_clear();
        let clear = if self.clear_sent {
            asked
        } else {
            FingerMask::ALL
        };
        for (f, mode) in modes.iter().enumerate() {
            let clear_f = clear.has(f);
            if refresh || clear_f || self.sent_modes[f] != Some(*mode) {
                let m = Message::Control {
                    finger: f as u8,
                    mode: *mode,
                    clear_faults: clear_f,
                };
                let _ = out.push(protocol::encode(&m).frame);
                self.sent_modes[f] = Some(*mode);
            }
        }
        self.clear_sent = true;
    }

    /// The frames on the bus, then `hand/state`.
    fn outputs(
        &mut self,
        frames: &OutFrames,
        estop: bool,
        t: &mut CycleTimes,
    ) -> Result<(), BusError> {
        self.bus.send_batch(frames)?;
        t.written = monotonic_ns();
        t.cpu_written = self.thread_cpu_ns();
        self.publish(estop);
        Ok(())
    }

    /// The cycle's timing into the loop statistics, then the housekeeping
    /// (its own duration recorded too). Execution is the loop's own work;
    /// the time inside the bus (the SYNC and command writes, the wait for
    /// the nodes' answers) is the transport's and is measured apart.
    fn record(&mut self, cx: &mut RunContext, t: &CycleTimes) {
        let end = monotonic_ns();
        let write = t.sync_sent.saturating_sub(t.start) + t.written.saturating_sub(t.computed);
        let exec = end
            .saturating_sub(t.start)
            .saturating_sub(write)
            .saturating_sub(t.gathered.saturating_sub(t.sync_sent));
        self.stats.record(t.start, t.late, exec);
        if self.cfg.cpu_time {
            // The stretch from the cycle's start to the SYNC write is a few
            // stores; it is left out rather than cost a fifth system call.
            let cpu = self.thread_cpu_ns();
            self.stats.record_exec_cpu(
                t.cpu_computed.saturating_sub(t.cpu_gathered) + cpu.saturating_sub(t.cpu_written),
            );
        }
        self.stats
            .record_bus(t.gathered.saturating_sub(t.sync_sent), write);
        self.housekeeping(cx);
        self.stats
            .record_housekeeping(monotonic_ns().saturating_sub(end));
    }

    /// Handles frames until `until_ns` (monotonic). Frames already waiting
    /// are taken even when the deadline has passed (a loop that was
    /// descheduled must not count frames sitting in its socket as missing).
    fn pump_until(&mut self, until_ns: u64, stop_when_complete: bool) -> Result<(), BusError> {
        self.pump_from(monotonic_ns(), until_ns, stop_when_complete)
    }

    /// [`Self::pump_until`] from `now_ns`, the time as the caller read it.
    fn pump_from(
        &mut self,
        now_ns: u64,
        until_ns: u64,
        stop_when_complete: bool,
    ) -> Result<(), BusError> {
        let mut now = now_ns;
        loop {
            if stop_when_complete && self.m.got.all_complete() {
                return Ok(());
            }
            match self
                .bus
                .recv_timeout(Duration::from_nanos(until_ns.saturating_sub(now)))?
            {
                Some(f) => self.m.take(&f),
                None => return Ok(()),
            }
            now = monotonic_ns();
        }
    }

    /// Takes a frame if one is waiting, without blocking (the polls before
    /// the period and for the answers).
    fn poll_once(&mut self) -> Result<(), BusError> {
        if let Some(f) = self.bus.recv_timeout(Duration::ZERO)? {
            self.m.take(&f);
        }
        Ok(())
    }

    /// Just before a cycle, touches what the cycle will use that has no
    /// effect but to bring it into the caches: on a shared VM a few hundred
    /// µs of idle leave the shared-memory ports cold and the first touch
    /// costs tens of µs. Loaning a `hand/state` sample and dropping it
    /// unsent returns it to the pool; polling the stop latch is what the
    /// cycle does first anyway.
    fn warm_up(&mut self, cx: &mut RunContext) {
        let _ = cx.estop();
        drop(self.ports.state.loan_uninit());
    }
}
