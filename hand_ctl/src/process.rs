//! The hand_ctl process: opens the bus and shared memory, brings the finger
//! nodes up, and runs the hard loop, one cycle per period:
//!
//! 1. wait for the period's start on the bus (handling STATUS frames):
//!    sleep, then poll the last stretch (`LoopConfig::spin_ns`);
//! 2. SYNC, then gather the 12 state frames until the per-cycle deadline,
//!    polling for the first `gather_spin_ns` — a missing frame is counted
//!    and the last value kept; a node missing entirely 3 cycles in a row is
//!    faulted (and taken back after 25 full cycles);
//! 3. the e-stop latch, new requests, the newest tactile scan;
//! 4. the active primitive and the safety rules ([`crate::servo`]);
//! 5. CONTROL frames on mode changes, with the clear-fault flag when the
//!    servo asks for it (and at 10 Hz), the four POSITION_CMDs;
//! 6. `hand/state`, with the ring of recent outcomes and the start epoch;
//! 7. housekeeping no finger waits for: the published loop figures and the
//!    heartbeat.
//!
//! Everything is allocated before the first cycle; the only blocking call in
//! the loop is the bus's `recv_timeout`.

use std::time::Duration;

use dex_runtime::ipc::{Ipc, IpcError, IpcService};
use dex_runtime::runner::RunContext;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use shm_layout::hand::{HandCommand, HandState, NodeStatus};
use shm_layout::health::ProcessState;
use shm_layout::tactile::TactileScan;
use shm_layout::{monotonic_ns, services};

use crate::bus::{BusError, CanBus};
use crate::protocol::{self, Message, NodeMode, node_state};
use crate::servo::{Inputs, Servo};
use crate::timing::LoopStats;

/// Consecutive cycles without any state frame of a node before it is faulted.
pub const MISSING_CYCLES_FAULT: u32 = 3;
/// Consecutive complete cycles before a faulted node is taken back.
pub const RECOVERY_CYCLES: u32 = 25;
/// The warm-up runs this long before a period starts (ns).
const WARM_NS: u64 = 40_000;
/// A tactile scan older than this no longer counts (ns).
const TACTILE_STALE_NS: u64 = 200_000_000;
/// CONTROL frames are repeated at this period (cycles are counted at the
/// configured rate), so a lost one is made good.
const CONTROL_REFRESH_S: f64 = 0.1;

/// Why the loop stopped.
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// Shared memory failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// No finger node answered SYNC during start-up.
    #[error(
        "no finger node answered on the hand bus within {0:?}: is hw_emu (or the hand) running on the other end of the bus URI?"
    )]
    NoNodes(Duration),
    /// The bus is a listener no peer has connected to during start-up.
    #[error(
        "no peer connected to the hand bus listener within {0:?}: start hw_emu (or the cannelloni client of the hand's bus) with its bus URI pointing at this one"
    )]
    NoPeer(Duration),
}

/// The shared-memory ports of the loop. The heartbeat and the e-stop
/// watch are the runner's: the loop reaches them through the
/// [`RunContext`] each cycle is given.
#[derive(Debug)]
pub struct Ports {
    state: Publisher<IpcService, HandState, ()>,
    commands: Subscriber<IpcService, HandCommand, ()>,
    tactile: Subscriber<IpcService, TactileScan, ()>,
}

impl Ports {
    /// Opens every port of hand_ctl's own.
    pub fn open(ipc: &Ipc) -> Result<Self, IpcError> {
        Ok(Self {
            state: ipc.publisher::<HandState>(&services::HAND_STATE)?,
            commands: ipc.subscriber::<HandCommand>(&services::HAND_COMMAND)?,
            tactile: ipc.subscriber::<TactileScan>(&services::TACTILE_SCAN)?,
        })
    }
}

/// Timing of the loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopConfig {
    /// Servo rate, Hz.
    pub rate_hz: f64,
    /// How long after SYNC state frames are waited for, ns.
    pub gather_ns: u64,
    /// How long before each period the loop stops sleeping on the bus and
    /// polls it, ns: a timed wake-up can be late by hundreds of µs, a poll
    /// is not.
    pub spin_ns: u64,
    /// How long after SYNC the loop polls for the state frames before it
    /// sleeps on the bus for the rest of `gather_ns`, ns.
    pub gather_spin_ns: u64,
    /// Also measure each cycle's execution in the thread's CPU time (four
    /// `clock_gettime(CLOCK_THREAD_CPUTIME_ID)` system calls per cycle; for
    /// benchmarks, off by default).
    pub cpu_time: bool,
}

impl LoopConfig {
    /// `rate_hz` with the gather deadline at 40% of the period, the poll
    /// 1 ms (at most a quarter of the period) before each period and the
    /// poll for the answers 400 µs (at most a tenth of the period).
    pub fn at(rate_hz: f64) -> Self {
        Self {
            rate_hz,
            gather_ns: (0.4e9 / rate_hz) as u64,
            spin_ns: ((0.25e9 / rate_hz) as u64).min(1_000_000),
            gather_spin_ns: ((0.1e9 / rate_hz) as u64).min(400_000),
            cpu_time: false,
        }
    }
}

/// What the loop has measured, the hard loop's own state.
#[derive(Debug, Clone, Copy)]
struct Measured {
    joint: [[f64; 4]; 4],
    flexor: [[f64; 4]; 4],
    extensor: [[f64; 4]; 4],
    got: [u8; 4],
    node: [NodeStatus; 4],
    streak: [u32; 4],
    decode_errors: u64,
}

/// The hard loop over a bus `B`.
#[derive(Debug)]
pub struct ServoLoop<B: CanBus> {
    bus: B,
    ports: Ports,
    servo: Servo,
    cfg: LoopConfig,
    period_ns: u64,
    next_ns: u64,
    sync: u16,
    m: Measured,
    tactile: [bool; 4],
    tactile_ns: u64,
    sent_modes: [Option<NodeMode>; 4],
    clear_sent: bool,
    control_refresh: u64,
    stats: LoopStats,
    state: HandState,
    fault_text: heapless::String<92>,
}

fn empty_state() -> HandState {
    HandState {
        cycle: 0,
        time_ns: 0,
        epoch: dex_runtime::process::start_epoch(),
        joint_rad: [[0.0; 4]; 4],
        desired_rad: [[0.0; 4]; 4],
        flexor_n: [[0.0; 4]; 4],
        extensor_n: [[0.0; 4]; 4],
        tip_m: [[0.0; 3]; 4],
        node: [NodeStatus::default(); 4],
        active: shm_layout::hand::RequestStatus::none(),
        last_done: shm_layout::hand::RequestStatus::none(),
        recent: shm_layout::hand::HandOutcomes::new(shm_layout::hand::RequestStatus::none()),
        timing: Default::default(),
        estop: 0,
        _pad: [0; 7],
        fingers: Default::default(),
    }
}

impl Measured {
    fn new() -> Self {
        Self {
            joint: [[0.0; 4]; 4],
            flexor: [[0.0; 4]; 4],
            extensor: [[0.0; 4]; 4],
            got: [0; 4],
            node: [NodeStatus::default(); 4],
            streak: [0; 4],
            decode_errors: 0,
        }
    }

    fn take(&mut self, frame: &crate::bus::CanFrame) {
        match protocol::decode(frame) {
            Ok(Message::JointState { finger, angle_rad }) => {
                let f = usize::from(finger);
                self.joint[f] = angle_rad;
                self.got[f] |= 1;
            }
            Ok(Message::FlexorForce { finger, force_n }) => {
                let f = usize::from(finger);
                self.flexor[f] = force_n;
                self.got[f] |= 2;
            }
            Ok(Message::ExtensorForce { finger, force_n }) => {
                let f = usize::from(finger);
                self.extensor[f] = force_n;
                self.got[f] |= 4;
            }
            Ok(Message::Status {
                finger,
                state,
                fault_bits,
                temperature_c,
                ..
            }) => {
                let n = &mut self.node[usize::from(finger)];
                n.state = state;
                n.fault_bits = fault_bits;
                n.temperature_c = temperature_c;
            }
            // Frames of other nodes (our own echoes on a real bus): not ours to read.
            Ok(_) => {}
            Err(_) => self.decode_errors += 1,
        }
    }

    /// Whether every node but those faulted for silence has answered this
    /// cycle (a silent node is still waited for, asleep, until the deadline).
    fn complete_but_faulted(&self) -> bool {
        (0..4).all(|f| self.got[f] == 7 || self.node[f].host_faulted != 0)
    }

    /// Accounts the cycle's frames per node.
    fn account(&mut self) {
        for f in 0..4 {
            let got = self.got[f];
            let n = &mut self.node[f];
            n.frames_missed += u64::from(3 - got.count_ones());
            if got == 0 {
                n.missing_cycles += 1;
                self.streak[f] = 0;
                if n.missing_cycles >= MISSING_CYCLES_FAULT {
                    n.host_faulted = 1;
                }
            } else {
                n.missing_cycles = 0;
                self.streak[f] = if got == 7 { self.streak[f] + 1 } else { 0 };
                if n.host_faulted != 0 && self.streak[f] >= RECOVERY_CYCLES {
                    n.host_faulted = 0;
                }
            }
        }
    }

    fn faulted(&self) -> [bool; 4] {
        core::array::from_fn(|f| {
            self.node[f].host_faulted != 0 || self.node[f].state == node_state::FAULT
        })
    }
}

impl<B: CanBus> ServoLoop<B> {
    /// Brings the nodes up: SYNC until every node has answered (or
    /// `wait` has passed and at least one has), then a servo at the
    /// measured position. `make_servo` builds the servo from it.
    pub fn start(
        mut bus: B,
        ports: Ports,
        cfg: LoopConfig,
        wait: Duration,
        make_servo: impl FnOnce(&[[f64; 4]; 4]) -> Servo,
    ) -> Result<Self, LoopError> {
        let mut m = Measured::new();
        let t0 = monotonic_ns();
        let period = Duration::from_secs_f64(1.0 / cfg.rate_hz);
        let mut answered = 0u8;
        let mut sync = 0u16;
        loop {
            bus.send(&protocol::encode(&Message::Sync { counter: sync }).frame)?;
            sync = sync.wrapping_add(1);
            let until = monotonic_ns() + period.as_nanos() as u64;
            loop {
                let now = monotonic_ns();
                if now >= until {
                    break;
                }
                if let Some(f) = bus.recv_timeout(Duration::from_nanos(until - now))? {
                    m.take(&f);
                }
            }
            for f in 0..4 {
                if m.got[f] & 1 != 0 {
                    answered |= 1 << f;
                }
            }
            let waited = Duration::from_nanos(monotonic_ns() - t0);
            if answered == 0xF || (waited >= wait && answered != 0) {
                break;
            }
            if waited >= wait * 4 {
                return Err(if bus.never_connected() {
                    LoopError::NoPeer(waited)
                } else {
                    LoopError::NoNodes(waited)
                });
            }
        }
        for f in 0..4 {
            if answered & (1 << f) == 0 {
                m.node[f].host_faulted = 1;
                m.node[f].missing_cycles = MISSING_CYCLES_FAULT;
            }
        }
        m.got = [0; 4];
        let servo = make_servo(&m.joint);
        let period_ns = (1e9 / cfg.rate_hz) as u64;
        Ok(Self {
            bus,
            ports,
            servo,
            cfg,
            period_ns,
            next_ns: monotonic_ns() + period_ns,
            sync,
            m,
            tactile: [false; 4],
            tactile_ns: 0,
            sent_modes: [None; 4],
            clear_sent: false,
            control_refresh: ((CONTROL_REFRESH_S * cfg.rate_hz) as u64).max(1),
            stats: LoopStats::new(period_ns),
            state: empty_state(),
            fault_text: heapless::String::new(),
        })
    }

    /// The servo.
    pub fn servo(&self) -> &Servo {
        &self.servo
    }
    /// The loop statistics.
    pub fn stats(&self) -> &LoopStats {
        &self.stats
    }
    /// Starts the statistics afresh (benchmarks: after a warm-up). Allocates.
    pub fn reset_stats(&mut self) {
        self.stats = LoopStats::new(self.period_ns);
    }

    /// The loop thread's CPU clock (ns) when `cpu_time` is set, else 0.
    fn thread_cpu_ns(&self) -> u64 {
        if !self.cfg.cpu_time {
            return 0;
        }
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid timespec to write; the clock id is a constant.
        if unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) } != 0 {
            return 0;
        }
        ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
    }

    /// How long before each period the loop stops sleeping and polls, and
    /// how long after SYNC it polls for the answers (ns).
    pub fn set_spin_ns(&mut self, before_period: u64, after_sync: u64) {
        self.cfg.spin_ns = before_period;
        self.cfg.gather_spin_ns = after_sync;
    }

    /// The bus.
    pub fn bus(&self) -> &B {
        &self.bus
    }
    /// The last published state.
    pub fn state(&self) -> &HandState {
        &self.state
    }

    /// Handles frames until `until_ns` (monotonic). Frames already waiting
    /// are taken even when the deadline has passed (a loop that was
    /// descheduled must not count frames sitting in its socket as missing).
    fn pump_until(&mut self, until_ns: u64, stop_when_complete: bool) -> Result<(), BusError> {
        loop {
            if stop_when_complete && self.m.got == [7; 4] {
                return Ok(());
            }
            let left = until_ns.saturating_sub(monotonic_ns());
            match self.bus.recv_timeout(Duration::from_nanos(left))? {
                Some(f) => self.m.take(&f),
                None => return Ok(()),
            }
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

    /// One servo cycle, starting with the wait for its scheduled time. The
    /// e-stop latch and the heartbeat are reached through `cx` (the
    /// runner's, or one made by a benchmark).
    pub fn cycle(&mut self, cx: &mut RunContext) -> Result<(), LoopError> {
        // Sleep on the bus until just before the period starts, then poll the
        // last stretch: a timed wake-up is late by tens of µs, a poll is not.
        self.pump_until(self.next_ns.saturating_sub(self.cfg.spin_ns), false)?;
        let mut warmed = false;
        while monotonic_ns() < self.next_ns {
            self.poll_once()?;
            if !warmed && monotonic_ns() + WARM_NS >= self.next_ns {
                self.warm_up(cx);
                warmed = true;
            }
        }
        let start = monotonic_ns();
        let err = start.saturating_sub(self.next_ns);
        self.next_ns += self.period_ns;
        if start > self.next_ns {
            // More than a period late: start the schedule afresh rather than race to catch up.
            self.stats.overrun();
            self.next_ns = start + self.period_ns;
        }
        self.m.got = [0; 4];
        self.bus
            .send(&protocol::encode(&Message::Sync { counter: self.sync }).frame)?;
        self.sync = self.sync.wrapping_add(1);
        let sync_sent = monotonic_ns();
        // The nodes answer within ~100 µs: poll for that long rather than
        // sleep, so the thread is on its CPU with its caches warm when the
        // last frame comes; then sleep out the rest of the deadline.
        let spin_until = (sync_sent + self.cfg.gather_spin_ns).min(start + self.cfg.gather_ns);
        while !self.m.complete_but_faulted() && monotonic_ns() < spin_until {
            self.poll_once()?;
        }
        self.pump_until(start + self.cfg.gather_ns, true)?;
        let gathered = monotonic_ns();
        let cpu_gathered = self.thread_cpu_ns();
        self.m.account();

        let estop = cx.estop();
        while let Ok(Some(s)) = self.ports.tactile.receive() {
            for f in 0..4 {
                self.tactile[f] = s.pads[f].contact != 0;
            }
            self.tactile_ns = start;
        }
        if start.saturating_sub(self.tactile_ns) > TACTILE_STALE_NS {
            self.tactile = [false; 4];
        }
        let inputs = Inputs {
            joint_rad: self.m.joint,
            flexor_n: self.m.flexor,
            extensor_n: self.m.extensor,
            faulted: self.m.faulted(),
            fault_bits: core::array::from_fn(|f| self.m.node[f].fault_bits),
            tactile_contact: self.tactile,
            estop,
        };
        while let Ok(Some(c)) = self.ports.commands.receive() {
            self.servo.accept(&c, &inputs);
        }
        let desired = *self.servo.step(&inputs);
        let modes = *self.servo.modes();
        let refresh = self.servo.cycle().is_multiple_of(self.control_refresh);
        // Mode changes and the four commands go out together: one datagram
        // on cannelloni, one write per frame on SocketCAN.
        let mut out: heapless::Vec<crate::bus::CanFrame, 8> = heapless::Vec::new();
        let clear = if self.clear_sent {
            self.servo.take_clear()
        } else {
            let _ = self.servo.take_clear();
            0xF
        };
        for f in 0..4 {
            let clear_f = clear & (1 << f) != 0;
            if refresh || clear_f || self.sent_modes[f] != Some(modes[f]) {
                let m = Message::Control {
                    finger: f as u8,
                    mode: modes[f],
                    clear_faults: clear_f,
                };
                let _ = out.push(protocol::encode(&m).frame);
                self.sent_modes[f] = Some(modes[f]);
            }
        }
        self.clear_sent = true;
        for (f, target_rad) in desired.iter().enumerate() {
            let m = Message::PositionCmd {
                finger: f as u8,
                target_rad: *target_rad,
            };
            let _ = out.push(protocol::encode(&m).frame);
        }
        let cpu_computed = self.thread_cpu_ns();
        let computed = monotonic_ns();
        self.bus.send_batch(&out)?;
        let written = monotonic_ns();
        let cpu_written = self.thread_cpu_ns();

        self.publish(estop);
        // Execution is the loop's own work; the time inside the bus (the
        // SYNC and command writes, the wait for the nodes' answers) is the
        // transport's and is measured apart.
        let end = monotonic_ns();
        let write = sync_sent.saturating_sub(start) + written.saturating_sub(computed);
        let exec = end
            .saturating_sub(start)
            .saturating_sub(write)
            .saturating_sub(gathered.saturating_sub(sync_sent));
        self.stats.record(start, err, exec);
        if self.cfg.cpu_time {
            // The stretch from the cycle's start to the SYNC write is a few
            // stores; it is left out rather than cost a fifth system call.
            let cpu = self.thread_cpu_ns();
            self.stats.record_exec_cpu(
                cpu_computed.saturating_sub(cpu_gathered) + cpu.saturating_sub(cpu_written),
            );
        }
        self.stats
            .record_bus(gathered.saturating_sub(sync_sent), write);
        self.housekeeping(cx);
        self.stats
            .record_housekeeping(monotonic_ns().saturating_sub(end));
        Ok(())
    }

    fn publish(&mut self, estop: bool) {
        let s = &mut self.state;
        s.cycle = self.servo.cycle();
        s.time_ns = monotonic_ns();
        s.joint_rad = self.m.joint;
        s.desired_rad = *self.servo.desired();
        s.flexor_n = self.m.flexor;
        s.extensor_n = self.m.extensor;
        for f in 0..4 {
            let p = self.servo.tip(f, &self.m.joint[f]);
            s.tip_m[f] = [p.x, p.y, p.z];
        }
        s.node = self.m.node;
        s.active = self.servo.active();
        s.last_done = *self.servo.last_done();
        // Every ended request passes through the servo's `last_done` for at
        // least one cycle; each goes into the ring once, where the next
        // outcomes do not hide it from a reader.
        let d = s.last_done;
        if d.request_id != 0
            && s.recent.newest().is_none_or(|n| {
                (n.request_id, n.ended_cycle, n.outcome) != (d.request_id, d.ended_cycle, d.outcome)
            })
        {
            s.recent.push(d);
        }
        s.estop = u8::from(estop);
        for f in 0..4 {
            s.fingers[f] = self.servo.finger_flags(f);
        }
        let _ = self.ports.state.send_copy(*s);
    }

    /// What the cycle owes the rest of the system but no finger waits for,
    /// done after `hand/state` is out: the loop figures (walking the
    /// histograms, a few times a second; the next `hand/state` carries
    /// them) and the heartbeat (10 Hz), through the runner's `cx`.
    fn housekeeping(&mut self, cx: &mut RunContext) {
        if self.servo.cycle() % 25 == 1 {
            self.state.timing = self.stats.refresh();
        }
        let s = &self.state;
        let faulted = self.m.faulted();
        let n_faulted = faulted.iter().filter(|x| **x).count();
        self.fault_text.clear();
        use core::fmt::Write as _;
        let mut ps = if n_faulted == 0 {
            ProcessState::Healthy
        } else {
            let _ = write!(self.fault_text, "finger node(s) faulted:");
            for (f, x) in faulted.iter().enumerate() {
                if *x {
                    let why = if self.m.node[f].host_faulted != 0 {
                        "silent"
                    } else {
                        "fault"
                    };
                    let _ = write!(self.fault_text, " {f} ({why})");
                }
            }
            if n_faulted == 4 {
                ProcessState::Faulted
            } else {
                ProcessState::Degraded
            }
        };
        // Live fault bits per finger, as the nodes report them: "bits 1:0x2 3:0x8".
        // Bits the servo holds a finger for degrade the process; bit 0 alone
        // (a late host) does not.
        if self.m.node.iter().any(|n| n.fault_bits != 0) {
            if !self.fault_text.is_empty() {
                let _ = self.fault_text.push_str("; ");
            }
            let _ = self.fault_text.push_str("fault bits");
            for (f, n) in self.m.node.iter().enumerate() {
                if n.fault_bits != 0 {
                    let _ = write!(self.fault_text, " {f}:{:#x}", n.fault_bits);
                }
            }
            let held = self
                .m
                .node
                .iter()
                .any(|n| n.fault_bits & crate::servo::HOLD_BITS != 0);
            if held && ps == ProcessState::Healthy {
                ps = ProcessState::Degraded;
            }
        }
        cx.report(ps, &self.fault_text);
        let missed: u64 = self.m.node.iter().map(|n| n.frames_missed).sum();
        let bus = self.bus.stats();
        cx.measured_rate(s.timing.rate_hz);
        cx.figures(
            s.cycle,
            missed + bus.corrupt + bus.lost + bus.foreign + self.m.decode_errors,
        );
        cx.beat();
    }

    /// Leaves the nodes safe: every finger holds its measured position.
    /// (The runner has sent the `Stopping` heartbeat before.)
    pub fn shut_down(&mut self) -> Result<(), BusError> {
        for f in 0..4u8 {
            let m = Message::Control {
                finger: f,
                mode: NodeMode::Hold,
                clear_faults: false,
            };
            self.bus.send(&protocol::encode(&m).frame)?;
        }
        Ok(())
    }
}
