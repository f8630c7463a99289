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
//! the loop is the bus's `recv_timeout`. The cycle's steps are named
//! functions in `process/cycle.rs`; the measurements and the accounting of
//! silent nodes in `process/measured.rs`.

use std::time::Duration;

use dex_runtime::ipc::{Ipc, IpcError, IpcService};
use dex_runtime::runner::RunContext;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use shm_layout::hand::{HandCommand, HandState};
use shm_layout::health::ProcessState;
use shm_layout::tactile::TactileScan;
use shm_layout::{FINGERS, FingerMask, JOINTS_PER_FINGER, monotonic_ns, services};

use crate::bus::{BusError, CanBus};
use crate::protocol::{self, Message, NodeMode, StateFrames};
use crate::servo::Servo;
use crate::timing::LoopStats;

mod cycle;
mod measured;
use measured::Measured;

/// Consecutive cycles without any state frame of a node before it is faulted.
pub const MISSING_CYCLES_FAULT: u32 = 3;
/// Consecutive complete cycles before a faulted node is taken back.
pub const RECOVERY_CYCLES: u32 = 25;
/// The warm-up runs this long before a period starts (ns).
pub(crate) const WARM_NS: u64 = 40_000;
/// A tactile scan older than this no longer counts (ns).
pub(crate) const TACTILE_STALE_NS: u64 = 200_000_000;
/// CONTROL frames are repeated at this period (cycles are counted at the
/// configured rate), so a lost one is made good.
const CONTROL_REFRESH_S: f64 = 0.1;
/// The published loop figures are computed from the histograms once every
/// this many cycles (10 Hz at 250 Hz), in the cycle after a multiple.
const FIGURES_EVERY_CYCLES: u64 = 25;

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

/// The shared-memory ports of the loop.
#[derive(Debug)]
pub struct Ports {
    state: Publisher<IpcService, HandState, ()>,
    commands: Subscriber<IpcService, HandCommand, ()>,
    tactile: Subscriber<IpcService, TactileScan, ()>,
}

impl Ports {
    /// Opens every port hand_ctl uses, as process `hand_ctl`.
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
    tactile: [bool; FINGERS],
    tactile_ns: u64,
    sent_modes: [Option<NodeMode>; FINGERS],
    clear_sent: bool,
    control_refresh: u64,
    stats: LoopStats,
    state: HandState,
    fault_text: heapless::String<92>,
}

/// The state before the first cycle, stamped with this instance's epoch.
fn empty_state() -> HandState {
    HandState {
        epoch: dex_runtime::process::start_epoch(),
        ..HandState::EMPTY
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
        make_servo: impl FnOnce(&[[f64; JOINTS_PER_FINGER]; FINGERS]) -> Servo,
    ) -> Result<Self, LoopError> {
        let mut m = Measured::new();
        let t0 = monotonic_ns();
        let period = Duration::from_secs_f64(1.0 / cfg.rate_hz);
        let mut answered = FingerMask::NONE;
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
            answered = answered.union(m.answered());
            let waited = Duration::from_nanos(monotonic_ns() - t0);
            if answered == FingerMask::ALL || (waited >= wait && !answered.is_empty()) {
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
        for f in FingerMask::ALL.minus(answered).iter() {
            m.node[f].host_faulted = 1;
            m.node[f].missing_cycles = MISSING_CYCLES_FAULT;
        }
        m.got = StateFrames::none();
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
            tactile: [false; FINGERS],
            tactile_ns: 0,
            sent_modes: [None; FINGERS],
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

    fn publish(&mut self, estop: bool) {
        let s = &mut self.state;
        s.cycle = self.servo.cycle();
        s.time_ns = monotonic_ns();
        s.joint_rad = self.m.joint;
        s.desired_rad = *self.servo.desired();
        s.flexor_n = self.m.flexor;
        s.extensor_n = self.m.extensor;
        for f in 0..FINGERS {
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
        for f in 0..FINGERS {
            s.fingers[f] = self.servo.finger_flags(f);
        }
        if self.ports.state.send_copy(*s).is_err() {
            self.m.ipc_errors += 1;
        }
    }

    /// What the cycle owes the rest of the system but no finger waits for,
    /// done after `hand/state` is out: the loop figures (walking the
    /// histograms, a few times a second; the next `hand/state` carries
    /// them) and the heartbeat (10 Hz), through the runner's `cx`.
    fn housekeeping(&mut self, cx: &mut RunContext) {
        if self.servo.cycle() % FIGURES_EVERY_CYCLES == 1 {
            self.state.timing = self.stats.refresh();
        }
        let ps = self.health();
        cx.report(ps, &self.fault_text);
        let missed: u64 = self.m.node.iter().map(|n| n.frames_missed).sum();
        let bus = self.bus.stats();
        let s = &self.state;
        cx.measured_rate(s.timing.rate_hz);
        cx.figures(
            s.cycle,
            missed
                + bus.corrupt
                + bus.lost
                + bus.foreign
                + self.m.decode_errors
                + self.m.ipc_errors,
        );
        cx.beat();
    }

    /// The process state the nodes leave the hand in, with its fault text
    /// (in `fault_text`; bounded, so a long one is cut): which nodes are
    /// faulted and why, and the live fault bits per finger as the nodes
    /// report them ("fault bits 1:0x2 3:0x8").
    fn health(&mut self) -> ProcessState {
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
            if n_faulted == FINGERS {
                ProcessState::Faulted
            } else {
                ProcessState::Degraded
            }
        };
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
        ps
    }

    /// Leaves the nodes safe: every finger holds its measured position.
    /// (The runner has sent the `Stopping` heartbeat before.)
    pub fn shut_down(&mut self) -> Result<(), BusError> {
        for f in 0..FINGERS as u8 {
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
