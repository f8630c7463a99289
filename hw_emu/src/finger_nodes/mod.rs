//! The four emulated finger joint controllers on the hand bus
//! (docs/protocols.md §1), over the shared world.
//!
//! [`serve`] answers the host's frames with [`node::Node`]s, using hand_ctl's
//! own codec. Once per SYNC it sets the finger joints in the world, steps the
//! world with dt = 1 / servo rate, and reads the world's contact torques back
//! into the joints' physics ([`joint`]): a finger pressing on an object stops
//! there with its servo torque saturated and its flexor loaded.
//!
//! Faults can be injected through a [`Handle`] (tests in-process) or the
//! `emu/control` service (`shm_layout::emu::EmuControl`): drop a fraction of
//! frames, silence a node, fault a node, push a joint, block a joint,
//! corrupt datagrams (on cannelloni UDP, through [`NodeBus`]).
//!
//! The bus is the same backend hand_ctl uses: on cannelloni UDP only the
//! configured peer (hand_ctl's address and port) is heard; datagrams from
//! anyone else are dropped and counted ([`Handle::foreign_datagrams`]).
//!
//! Time is injected: the nodes take `now` ([`Config::clock`], the monotonic
//! clock unless a test drives it) and the world steps by a fixed dt per
//! SYNC. The world is stepped only when its lock is free at a SYNC; a step
//! owed while another emulator held it is taken at the next SYNC (with the
//! newer finger angles), so a run repeats its world exactly only when
//! [`Handle::world_steps_owed`] stays 0.

pub mod bus;
pub mod joint;
pub mod node;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use hand_ctl::bus::{BusError, CanBus, CanFrame};
use hand_ctl::protocol::{self, Message};
use shm_layout::emu::{EmuControl, EmuControlKind};
use shm_layout::{FINGERS, JOINTS_PER_FINGER};

use crate::world::World;
pub use bus::NodeBus;
pub use joint::JointParams;
pub use node::Node;

/// What the finger-node emulator needs from the world.
pub trait HandWorld: Send {
    /// Sets finger `f`'s four joint angles (rad) for the next step.
    fn set_finger_joints(&mut self, f: usize, q: &[f64; JOINTS_PER_FINGER]);
    /// Advances the world by `dt` (s).
    fn step(&mut self, dt: f64);
    /// Contact torques on the finger joints (N·m, positive resists flexion).
    fn joint_contact_torques(&self) -> [[f64; JOINTS_PER_FINGER]; FINGERS];
}

impl HandWorld for World {
    fn set_finger_joints(&mut self, f: usize, q: &[f64; JOINTS_PER_FINGER]) {
        World::set_finger_joints(self, f, q);
    }
    fn step(&mut self, dt: f64) {
        World::step(self, dt);
    }
    fn joint_contact_torques(&self) -> [[f64; JOINTS_PER_FINGER]; FINGERS] {
        World::joint_contact_torques(self)
    }
}

/// A node as the emulator last saw it, for tests and the emulator's report.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct NodeReport {
    /// STATUS state byte.
    pub state: u8,
    /// STATUS fault bits.
    pub fault_bits: u8,
    /// Joint angles (rad).
    pub q_rad: [f64; JOINTS_PER_FINGER],
    /// Target applied at the last SYNC (rad).
    pub target_rad: [f64; JOINTS_PER_FINGER],
    /// Flexor and extensor tensions (N).
    pub flexor_n: [f64; JOINTS_PER_FINGER],
    pub extensor_n: [f64; JOINTS_PER_FINGER],
    /// Servo torques (N·m).
    pub servo_nm: [f64; JOINTS_PER_FINGER],
    /// Monotonic time of the newest POSITION_CMD, ns.
    pub last_cmd_ns: u64,
    /// Monotonic time the watchdog tripped, ns (0: not tripped).
    pub tripped_ns: u64,
    /// SYNCs seen.
    pub syncs: u64,
}

#[derive(Debug, Default)]
struct Injected {
    drop_fraction: f64,
    silent: [bool; FINGERS],
    fault_bits: [Option<u8>; FINGERS],
    pushes: Vec<(usize, usize, f64)>,
    blocks: Vec<(usize, usize, bool)>,
    corrupt: u32,
}

#[derive(Debug, Default)]
struct Shared {
    injected: Mutex<Injected>,
    reports: Mutex<[NodeReport; FINGERS]>,
    frames_dropped: std::sync::atomic::AtomicU64,
    commands_seen: std::sync::atomic::AtomicU64,
    foreign: std::sync::atomic::AtomicU64,
    world_owed: std::sync::atomic::AtomicU64,
    world_dropped: std::sync::atomic::AtomicU64,
}

/// Fault injection into, and observation of, a running [`serve`].
#[derive(Debug, Clone, Default)]
pub struct Handle(Arc<Shared>);

impl Handle {
    /// Applies an `emu/control` request.
    pub fn apply(&self, c: &EmuControl) {
        let mut i = self.0.injected.lock().unwrap_or_else(|p| p.into_inner());
        let f = usize::from(c.finger);
        match EmuControlKind::try_from(c.kind) {
            Ok(EmuControlKind::DropFraction) => i.drop_fraction = c.value.clamp(0.0, 1.0),
            Ok(EmuControlKind::SilenceNode) if f < FINGERS => i.silent[f] = c.value != 0.0,
            Ok(EmuControlKind::FaultNode) if f < FINGERS => {
                i.fault_bits[f] = Some(c.value.clamp(0.0, 255.0) as u8)
            }
            Ok(EmuControlKind::PushJoint) if f < FINGERS => {
                i.pushes.push((f, usize::from(c.joint), c.value))
            }
            Ok(EmuControlKind::CorruptDatagrams) => i.corrupt += c.value.max(0.0) as u32,
            Ok(EmuControlKind::BlockJoint) if f < FINGERS => {
                i.blocks.push((f, usize::from(c.joint), c.value != 0.0))
            }
            _ => {}
        }
    }

    /// A control request of `kind` (convenience for tests).
    pub fn control(&self, kind: EmuControlKind, finger: u8, joint: u8, value: f64) {
        self.apply(&EmuControl {
            request_id: 0,
            kind: kind.as_u8(),
            finger,
            joint,
            _pad: [0; 5],
            value,
        });
    }

    /// The nodes as of the last frame handled.
    pub fn reports(&self) -> [NodeReport; FINGERS] {
        *self.0.reports.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Frames dropped on purpose (drop fraction, silent nodes).
    pub fn frames_dropped(&self) -> u64 {
        self.0.frames_dropped.load(Ordering::Relaxed)
    }

    /// POSITION_CMD frames received.
    pub fn commands_seen(&self) -> u64 {
        self.0.commands_seen.load(Ordering::Relaxed)
    }

    /// SYNCs whose world step was owed because another emulator held the
    /// world (taken at a later SYNC, with the newer finger angles): a run
    /// with none followed its SYNCs exactly.
    pub fn world_steps_owed(&self) -> u64 {
        self.0.world_owed.load(Ordering::Relaxed)
    }

    /// Owed world steps dropped past the catch-up limit.
    pub fn world_steps_dropped(&self) -> u64 {
        self.0.world_dropped.load(Ordering::Relaxed)
    }

    /// Datagrams (or connections) from someone other than the configured
    /// peer, dropped unread by the bus.
    pub fn foreign_datagrams(&self) -> u64 {
        self.0.foreign.load(Ordering::Relaxed)
    }
}

/// How [`serve`] runs.
#[derive(Debug, Clone)]
pub struct Config {
    /// Servo rate of the host, Hz: every SYNC steps the world by 1 / rate.
    pub servo_rate_hz: f64,
    /// Joint parameters per finger.
    pub params: [JointParams; FINGERS],
    /// Angles the joints start at (rad).
    pub initial_rad: [[f64; JOINTS_PER_FINGER]; FINGERS],
    /// Seed of the frame-drop generator (runs are repeatable).
    pub seed: u64,
    /// When set, follow `emu/control` of this iceoryx2 prefix (opens a node `hw_emu`).
    pub emu_control_prefix: Option<String>,
    /// Fault injection and observation.
    pub handle: Handle,
    /// The nodes' clock, monotonic ns: the watchdog and STATUS timing and
    /// the command stamps ([`shm_layout::monotonic_ns`] unless a test drives it).
    pub clock: fn() -> u64,
}

impl Config {
    /// Nominal nodes at `servo_rate_hz`, joint limits from `robot`.
    pub fn new(servo_rate_hz: f64, robot: Option<&kinematics::Robot>) -> Self {
        let params = core::array::from_fn(|f| match robot {
            Some(r) => JointParams::from_robot(r, f),
            None => JointParams::nominal(),
        });
        Self {
            servo_rate_hz,
            params,
            initial_rad: [[0.0, 0.0, 0.0, 0.0]; 4],
            seed: 0x5EED_F1A9,
            emu_control_prefix: None,
            handle: Handle::default(),
            clock: shm_layout::monotonic_ns,
        }
    }
}

/// Why the finger-node emulator stopped.
#[derive(Debug, thiserror::Error)]
pub enum FingerNodeError {
    /// The bus failed.
    #[error("finger nodes: hand bus: {0}")]
    Bus(#[from] BusError),
    /// `emu/control` could not be opened.
    #[error("finger nodes: emu/control: {0}")]
    Ipc(#[from] dex_runtime::ipc::IpcError),
    /// Another thread panicked while holding the world.
    #[error("finger nodes: the world's lock is poisoned (another emulator panicked)")]
    WorldPoisoned,
    /// A configuration value is unusable.
    #[error("finger nodes: servo rate {0} Hz must be positive")]
    BadRate(f64),
}

/// xorshift64*: repeatable frame drops without a dependency.
#[derive(Debug)]
struct Rng(u64);
impl Rng {
    fn unit(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// World steps taken at once after the world was busy (100 ms at 250 Hz);
/// more are dropped rather than stall the nodes catching up.
const MAX_WORLD_CATCH_UP: u32 = 25;

/// Frames handled back to back before the watchdog is judged anyway.
const BACKLOG_WATCHDOG: u64 = 64;

/// The guard of `m` if it is free now (a poisoned lock is still usable:
/// the data are plain values).
fn try_lock<T>(m: &Mutex<T>) -> Option<std::sync::MutexGuard<'_, T>> {
    match m.try_lock() {
        Ok(g) => Some(g),
        Err(std::sync::TryLockError::Poisoned(p)) => Some(p.into_inner()),
        Err(std::sync::TryLockError::WouldBlock) => None,
    }
}

/// Runs the four finger nodes on `bus` over `world` until `stop` is set.
///
/// One pass: take fault injections, wait up to [`RECV_WAIT`] for a frame
/// and handle it (a SYNC answers, steps the nodes and the world), then the
/// watchdogs and STATUS frames, then the report. Time comes from
/// [`Config::clock`], read once before the wait and once after the frame.
pub fn serve<W: HandWorld + ?Sized>(
    bus: impl Into<NodeBus>,
    world: Arc<Mutex<W>>,
    config: Config,
    stop: &AtomicBool,
) -> Result<(), FingerNodeError> {
    let mut e = Emulator::open(bus.into(), world, &config)?;
    while !stop.load(Ordering::Relaxed) {
        e.pass((config.clock)(), config.clock)?;
    }
    Ok(())
}

/// How long one pass waits on the bus for a frame.
const RECV_WAIT: Duration = Duration::from_millis(2);

/// The finger-node emulator's state between passes.
struct Emulator<W: HandWorld + ?Sized> {
    bus: NodeBus,
    world: Arc<Mutex<W>>,
    nodes: [Node; FINGERS],
    /// World step per SYNC (s).
    dt: f64,
    /// Follows `emu/control` when configured.
    control: Option<ControlFollower>,
    /// "On the bus": every host frame, time-stamped as the nodes receive it.
    probe: Option<crate::probe::ProbePub>,
    handle: Handle,
    rng: Rng,
    /// The world's contact torques of its last step (N·m).
    tau: [[f64; JOINTS_PER_FINGER]; FINGERS],
    syncs: u64,
    out: Vec<CanFrame>,
    injected: Injected,
    /// Frames handled back to back.
    backlog: u64,
    /// SYNCs whose world step is still owed (the world was busy).
    world_due: u32,
    /// Frames dropped on purpose this pass.
    dropped: u64,
}

/// Drains `emu/control` into the handle.
type ControlFollower = Box<dyn FnMut(&Handle)>;

impl<W: HandWorld + ?Sized> Emulator<W> {
    fn open(bus: NodeBus, world: Arc<Mutex<W>>, config: &Config) -> Result<Self, FingerNodeError> {
        if config.servo_rate_hz.is_nan() || config.servo_rate_hz <= 0.0 {
            return Err(FingerNodeError::BadRate(config.servo_rate_hz));
        }
        let nodes: [Node; FINGERS] =
            core::array::from_fn(|f| Node::new(f as u8, config.params[f], config.initial_rad[f]));
        let (control, probe) = match &config.emu_control_prefix {
            Some(prefix) => {
                let ipc = dex_runtime::ipc::Ipc::open("hw_emu", prefix)?;
                let sub = ipc.subscriber::<EmuControl>(&shm_layout::services::EMU_CONTROL)?;
                let probe =
                    crate::probe::ProbePub::open(prefix, crate::probe::Source::FingerNodes)?;
                let follow: ControlFollower = Box::new(move |handle: &Handle| {
                    // The node stays open as long as its subscriber is used.
                    let _ = &ipc;
                    while let Ok(Some(s)) = sub.receive() {
                        handle.apply(&s);
                    }
                });
                (Some(follow), Some(probe))
            }
            None => (None, None),
        };
        let e = Self {
            bus,
            world,
            nodes,
            dt: 1.0 / config.servo_rate_hz,
            control,
            probe,
            handle: config.handle.clone(),
            rng: Rng(config.seed | 1),
            tau: [[0.0; JOINTS_PER_FINGER]; FINGERS],
            syncs: 0,
            out: Vec::with_capacity(16),
            injected: Injected::default(),
            backlog: 0,
            world_due: 0,
            dropped: 0,
        };
        e.place_fingers_blocking()?;
        Ok(e)
    }

    /// One pass from `now_ns`; `clock` reads the time after the frame.
    fn pass(&mut self, now_ns: u64, clock: fn() -> u64) -> Result<(), FingerNodeError> {
        self.take_control();
        self.apply_injected()?;
        self.dropped = 0;
        let received = self.bus.recv_timeout(RECV_WAIT)?;
        // Frames queued while this thread was not running (a loaded machine) are
        // commands the host did send in time: the watchdog is judged once the queue
        // is drained (a pass that waited and got nothing), or every
        // `BACKLOG_WATCHDOG` frames so a busy bus cannot keep it from running.
        self.backlog = if received.is_some() {
            self.backlog + 1
        } else {
            0
        };
        let judge_watchdog = received.is_none() || self.backlog.is_multiple_of(BACKLOG_WATCHDOG);
        if let Some(frame) = received
            && !self.on_frame(&frame, now_ns, clock)?
        {
            // An undecodable frame: nothing else this pass.
            return Ok(());
        }
        self.watch_and_report_status(clock(), judge_watchdog)?;
        self.count();
        self.report();
        Ok(())
    }

    /// `emu/control` requests into the handle.
    fn take_control(&mut self) {
        if let Some(follow) = &mut self.control {
            follow(&self.handle);
        }
    }

    /// Takes what was injected through the handle and applies what acts
    /// once (fault bits, pushes, blocks, corrupted datagrams).
    ///
    /// The handle's locks are shared with observers (tests, the control
    /// subscriber); the nodes never wait on them: an observer preempted while
    /// holding one must not stall the bus (a finger would miss its SYNCs).
    /// What is not taken now is taken next pass.
    fn apply_injected(&mut self) -> Result<(), FingerNodeError> {
        let injected = &mut self.injected;
        if let Some(mut i) = try_lock(&self.handle.0.injected) {
            injected.drop_fraction = i.drop_fraction;
            injected.silent = i.silent;
            injected.fault_bits = core::mem::take(&mut i.fault_bits);
            injected.pushes.append(&mut i.pushes);
            injected.blocks.append(&mut i.blocks);
            injected.corrupt = core::mem::take(&mut i.corrupt);
        }
        let corrupt = core::mem::take(&mut injected.corrupt);
        if corrupt > 0 && !self.bus.corrupt_next(corrupt) {
            eprintln!(
                "hw_emu: finger nodes: {corrupt} corrupt datagram(s) asked for, but this bus backend's bytes are not the emulator's; nothing injected"
            );
        }
        for (f, bits) in core::mem::take(&mut injected.fault_bits).iter().enumerate() {
            if let Some(b) = bits {
                self.nodes[f].inject(*b);
            }
        }
        for (f, j, on) in core::mem::take(&mut injected.blocks) {
            self.nodes[f].block(j, on);
        }
        let pushes = core::mem::take(&mut injected.pushes);
        let pushed = !pushes.is_empty();
        for (f, j, d) in pushes {
            self.nodes[f].push(j, d);
        }
        if pushed {
            self.place_fingers_blocking()?;
        }
        Ok(())
    }

    /// Sets the fingers in the world where the nodes have them, waiting for
    /// the world (start-up and pushes, not the SYNC path).
    fn place_fingers_blocking(&self) -> Result<(), FingerNodeError> {
        let mut w = self
            .world
            .lock()
            .map_err(|_| FingerNodeError::WorldPoisoned)?;
        for (f, n) in self.nodes.iter().enumerate() {
            w.set_finger_joints(f, &n.joints.q);
        }
        Ok(())
    }

    /// Handles one host frame received at `now_ns`; false when it does not decode.
    fn on_frame(
        &mut self,
        frame: &CanFrame,
        now_ns: u64,
        clock: fn() -> u64,
    ) -> Result<bool, FingerNodeError> {
        if let Some(p) = &mut self.probe {
            let kind = shm_layout::emu::EmuProbeKind::CanRx;
            p.publish(kind, frame.id, clock(), frame.data());
        }
        let Ok(msg) = protocol::decode(frame) else {
            return Ok(false);
        };
        match msg {
            Message::Sync { .. } => self.on_sync()?,
            Message::PositionCmd { finger, .. } | Message::Control { finger, .. } => {
                if matches!(msg, Message::PositionCmd { .. }) {
                    self.handle.0.commands_seen.fetch_add(1, Ordering::Relaxed);
                }
                if self.drops_frame() {
                    self.dropped += 1;
                } else if let Some(n) = self.nodes.get_mut(usize::from(finger)) {
                    n.on_message(&msg, now_ns);
                }
            }
            _ => {}
        }
        Ok(true)
    }

    /// Whether the injected frame loss takes this frame.
    fn drops_frame(&mut self) -> bool {
        let p = self.injected.drop_fraction;
        p > 0.0 && self.rng.unit() < p
    }

    /// A SYNC: every node answers with its state frames, then the nodes and
    /// the world step by one servo period.
    fn on_sync(&mut self) -> Result<(), FingerNodeError> {
        self.syncs += 1;
        self.answer_sync()?;
        for (f, n) in self.nodes.iter_mut().enumerate() {
            n.step(&self.tau[f], self.dt);
        }
        self.step_world()?;
        for (f, n) in self.nodes.iter_mut().enumerate() {
            let p = n.params;
            n.joints.update_tendons(&p, &self.tau[f]);
        }
        Ok(())
    }

    /// The nodes' state frames, in one batch. Frame loss applies to each
    /// frame on the wire, not to the SYNC: a lost SYNC would cost a node all
    /// three of its answers at once.
    fn answer_sync(&mut self) -> Result<(), FingerNodeError> {
        self.out.clear();
        for f in 0..FINGERS {
            for m in self.nodes[f].on_sync() {
                if self.injected.silent[f] || self.drops_frame() {
                    self.dropped += 1;
                } else {
                    self.out.push(protocol::encode(&m).frame);
                }
            }
        }
        if !self.out.is_empty() {
            self.bus.send_batch(&self.out)?;
        }
        Ok(())
    }

    /// Steps the world for this SYNC (and those it owes), and reads its
    /// contact torques back.
    ///
    /// The world is shared with the other device emulators and the outcome
    /// report, which run at normal priority: one preempted while holding it
    /// must not keep the nodes from the next SYNCs. When it is taken, the
    /// world's time waits (contacts use the torques of the last step) and
    /// catches up at the next SYNC, at most [`MAX_WORLD_CATCH_UP`] steps.
    fn step_world(&mut self) -> Result<(), FingerNodeError> {
        self.world_due += 1;
        let mut w = match self.world.try_lock() {
            Ok(w) => w,
            Err(std::sync::TryLockError::WouldBlock) => {
                self.handle.0.world_owed.fetch_add(1, Ordering::Relaxed);
                return Ok(());
            }
            Err(std::sync::TryLockError::Poisoned(_)) => {
                return Err(FingerNodeError::WorldPoisoned);
            }
        };
        for (f, n) in self.nodes.iter().enumerate() {
            w.set_finger_joints(f, &n.joints.q);
        }
        for _ in 0..self.world_due.min(MAX_WORLD_CATCH_UP) {
            w.step(self.dt);
        }
        let dropped = self.world_due.saturating_sub(MAX_WORLD_CATCH_UP);
        if dropped > 0 {
            self.handle
                .0
                .world_dropped
                .fetch_add(u64::from(dropped), Ordering::Relaxed);
        }
        self.world_due = 0;
        self.tau = w.joint_contact_torques();
        Ok(())
    }

    /// The watchdogs (when judged this pass) and the STATUS frames due at `now_ns`.
    fn watch_and_report_status(
        &mut self,
        now_ns: u64,
        judge_watchdog: bool,
    ) -> Result<(), FingerNodeError> {
        for (f, n) in self.nodes.iter_mut().enumerate() {
            if judge_watchdog {
                n.watchdog(now_ns);
            }
            if let Some(s) = n.status_due(now_ns)
                && !self.injected.silent[f]
            {
                self.bus.send(&protocol::encode(&s).frame)?;
            }
        }
        Ok(())
    }

    /// The pass's counters into the handle.
    fn count(&self) {
        let shared = &self.handle.0;
        shared
            .foreign
            .store(self.bus.stats().foreign, Ordering::Relaxed);
        if self.dropped > 0 {
            shared
                .frames_dropped
                .fetch_add(self.dropped, Ordering::Relaxed);
        }
    }

    /// The nodes as they are now into the handle's report (skipped when an
    /// observer holds it).
    fn report(&self) {
        let Some(mut r) = try_lock(&self.handle.0.reports) else {
            return;
        };
        for (f, n) in self.nodes.iter().enumerate() {
            r[f] = NodeReport {
                state: n.state(),
                fault_bits: n.fault_bits(),
                q_rad: n.joints.q,
                target_rad: n.target,
                flexor_n: n.joints.flexor_n,
                extensor_n: n.joints.extensor_n,
                servo_nm: n.joints.servo_nm,
                last_cmd_ns: n.last_cmd_ns,
                tripped_ns: n.tripped_ns.unwrap_or(0),
                syncs: self.syncs,
            };
        }
    }
}
