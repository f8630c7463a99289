//! The backend of `dexctl run` on a running set: occurrences become
//! requests on `hand/command` (hand_ctl) and `arm/command` (arm_bridge)
//! with ids of their own, and complete when the ring of recent outcomes of
//! `hand/state` or `arm/state` (`recent`) reports how they ended.
//! Sensors for predicates come from `hand/state`, `arm/state` and
//! `tactile/scan`.
//!
//! A device that stops publishing is a failure, not a wait: a state older
//! than [`STALE`] fails the occurrence that needs it, and opening the
//! backend fails at once when hand_ctl or arm_bridge does not answer. A
//! device process that restarts (its state's `epoch` changes) has lost the
//! requests it was running: each pending one fails at once, naming the
//! restart.
//!
//! The whole set is watched while a script runs, not only the device it
//! is waiting on: every process that published a heartbeat on
//! `system/health` when the run began (hw_emu, tactile_ctl, hand_ctl,
//! arm_bridge) must go on doing so from the same pid. One that falls
//! silent for [`SET_SILENCE`] or comes back as another process fails the
//! run at once, naming it ([`Backend::watch`]), and the engine then holds
//! the hand and stops the arm.
//!
//! On the devices, planned motions are run by hand_ctl over their ticks'
//! real duration (TRAJECTORY MOVE with `duration_s`); while a tick
//! stretches, the hand's motions that go on past it are paused (`Pause`
//! on the fingers they drive) and resumed when the clock runs again.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use dex_runtime::ipc::{Ipc, IpcService};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use shm_layout::arm::{ArmCommand, ArmCommandKind, ArmOutcome, ArmState};
use shm_layout::hand::{
    FingerJoints, HandCommand, HandCommandKind, HandState, Outcome as HandOutcome,
};
use shm_layout::health::Health;
use shm_layout::services;
use shm_layout::tactile::TactileScan;
use shm_layout::{FINGERS, FingerMask, JOINTS_PER_FINGER, JointMask, monotonic_ns};

use super::backend::{Backend, BackendError, Start, Status, Time};
use super::instr::{Instr, Length};
use super::predicate::{Outcome, Sensor};
use super::wire::{self, Wire};

/// A device state older than this means its process is gone.
pub const STALE: Duration = Duration::from_millis(500);

/// A set process whose heartbeat (10 Hz) is older than this hangs: the run
/// fails naming it. Twice the supervisor's heartbeat deadline, so a process
/// the supervisor restarts for silence is reported as restarted (another
/// pid); a death is seen at once in `/proc`, whatever this says.
pub const SET_SILENCE: Duration = Duration::from_millis(2000);

/// How long a run that saw arm_bridge die waits for a restarted bridge's
/// ABORT before it reports the death.
const ARM_ABORT_WAIT: Duration = Duration::from_secs(2);

/// How long [`DeviceBackend::open`] waits for the heartbeats of the set:
/// two heartbeat periods and some.
const SET_WAIT: Duration = Duration::from_millis(250);

/// The processes of a set whose heartbeats a run watches.
const WATCHED: [&str; 4] = ["hw_emu", "tactile_ctl", "hand_ctl", "arm_bridge"];

/// A watched process as its heartbeats last showed it.
#[derive(Debug, Clone, Copy)]
struct Beat {
    pid: u32,
    /// Monotonic time of its newest heartbeat, ns.
    time_ns: u64,
}

/// Whether process `pid` of this host is alive: it exists and is not a
/// zombie waiting to be reaped (a killed child of `dexctl up` is one for
/// a moment). Read from `/proc/PID/stat`, whose state follows the name in
/// parentheses.
fn alive(pid: u32) -> bool {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    let state = stat
        .rfind(')')
        .and_then(|i| stat[i + 1..].split_whitespace().next());
    !matches!(state, Some("Z" | "X" | "x"))
}

/// How long [`DeviceBackend::open`] waits for the first states.
pub const OPEN_TIMEOUT: Duration = Duration::from_millis(1500);

enum Device {
    Hand,
    Arm,
    Local,
}

struct Pending {
    device: Device,
    wire_id: u64,
    /// Its outcome must also wait for the end of its ticks.
    full_length: bool,
    end: f64,
    /// The fingers a hand request drives (bit f for finger f).
    fingers: u8,
    /// The device process's epoch when the request was sent.
    epoch: u64,
}

/// The devices of a running set, reached over shared memory.
pub struct DeviceBackend {
    _ipc: Ipc,
    hand_cmd: Publisher<IpcService, HandCommand, ()>,
    arm_cmd: Publisher<IpcService, ArmCommand, ()>,
    hand_state: Subscriber<IpcService, HandState, ()>,
    arm_state: Subscriber<IpcService, ArmState, ()>,
    tactile: Subscriber<IpcService, TactileScan, ()>,
    health: Subscriber<IpcService, Health, ()>,
    /// The set's processes seen at open, by [`WATCHED`] index.
    set: [Option<Beat>; WATCHED.len()],
    hand: Option<(HandState, Instant)>,
    arm: Option<(ArmState, Instant)>,
    scan: Option<TactileScan>,
    hand_done: HashMap<u64, (u8, String)>,
    arm_done: HashMap<u64, (ArmOutcome, String)>,
    pending: HashMap<u64, Pending>,
    saved: HashMap<String, FingerJoints>,
    /// The last request id sent: unique per sender (time and pid in the high bits).
    /// A `Pause` is out (the clock stands) and wants its `Resume`.
    paused: bool,
    /// Requests that could not be published where no caller takes the error.
    dropped_publishes: u64,
    /// The last such error.
    last_drop: Option<iceoryx2::port::SendError>,
}

impl std::fmt::Debug for DeviceBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DeviceBackend")
            .field("pending", &self.pending.len())
            .finish_non_exhaustive()
    }
}

impl DeviceBackend {
    /// Connects to the set under `prefix`; fails at once (within
    /// [`OPEN_TIMEOUT`]) if hand_ctl or arm_bridge publishes no state.
    pub fn open(prefix: &str) -> anyhow::Result<Self> {
        let ipc = Ipc::open("dexctl", prefix)?;
        let mut b = Self {
            hand_cmd: ipc.publisher::<HandCommand>(&services::HAND_COMMAND)?,
            arm_cmd: ipc.publisher::<ArmCommand>(&services::ARM_COMMAND)?,
            hand_state: ipc.subscriber::<HandState>(&services::HAND_STATE)?,
            arm_state: ipc.subscriber::<ArmState>(&services::ARM_STATE)?,
            tactile: ipc.subscriber::<TactileScan>(&services::TACTILE_SCAN)?,
            health: ipc.subscriber::<Health>(&services::SYSTEM_HEALTH)?,
            set: [None; WATCHED.len()],
            _ipc: ipc,
            hand: None,
            arm: None,
            scan: None,
            hand_done: HashMap::new(),
            arm_done: HashMap::new(),
            pending: HashMap::new(),
            saved: HashMap::new(),
            paused: false,
            dropped_publishes: 0,
            last_drop: None,
        };
        crate::launch::wait_for_devices(prefix, OPEN_TIMEOUT, || {
            b.drain();
            (b.hand.is_some(), b.arm.is_some())
        })?;
        // The set as it stands: every live process's heartbeat, for up to
        // SET_WAIT (a publisher hands a new subscriber its samples at its
        // next beat, 10 Hz). A dead one's last samples are older than
        // SET_SILENCE and not taken; a set without hw_emu (real hardware)
        // just waits the SET_WAIT out.
        let t0 = Instant::now();
        while b.set.iter().any(Option::is_none) && t0.elapsed() < SET_WAIT {
            b.take_beats();
            std::thread::sleep(Duration::from_millis(5));
        }
        Ok(b)
    }

    /// Takes the heartbeats waiting from processes not yet watched.
    fn take_beats(&mut self) {
        let now = shm_layout::monotonic_ns();
        while let Ok(Some(h)) = self.health.receive() {
            let fresh = now.saturating_sub(h.time_ns) < SET_SILENCE.as_nanos() as u64;
            if let Some(i) = WATCHED.iter().position(|w| *w == h.process.as_str())
                && fresh
                && alive(h.pid)
                && self.set[i].is_none_or(|s| s.time_ns < h.time_ns && s.pid == h.pid)
            {
                self.set[i] = Some(Beat {
                    pid: h.pid,
                    time_ns: h.time_ns,
                });
            }
        }
    }

    /// Takes the heartbeats waiting; Err names a watched process that
    /// restarted (another pid) or fell silent for [`SET_SILENCE`].
    fn watch_set(&mut self) -> Result<(), BackendError> {
        while let Ok(Some(h)) = self.health.receive() {
            let Some(i) = WATCHED.iter().position(|w| *w == h.process.as_str()) else {
                continue;
            };
            let Some(seen) = self.set[i].as_mut() else {
                // A process whose first beat came after the open's wait is
                // watched from now on.
                let fresh = shm_layout::monotonic_ns().saturating_sub(h.time_ns)
                    < SET_SILENCE.as_nanos() as u64;
                if fresh && alive(h.pid) {
                    self.set[i] = Some(Beat {
                        pid: h.pid,
                        time_ns: h.time_ns,
                    });
                }
                continue;
            };
            if h.time_ns <= seen.time_ns {
                continue;
            }
            if h.pid != seen.pid {
                let (process, old, new) = (WATCHED[i], seen.pid, h.pid);
                let after = self.after_death(process, monotonic_ns());
                return Err(BackendError::Restarted {
                    process,
                    old,
                    new,
                    after,
                });
            }
            seen.time_ns = h.time_ns;
        }
        let now = shm_layout::monotonic_ns();
        for (i, seen) in self.set.iter().enumerate() {
            if let Some(seen) = seen {
                if !alive(seen.pid) {
                    let (process, pid) = (WATCHED[i], seen.pid);
                    let after = self.after_death(process, now);
                    return Err(BackendError::Died {
                        process,
                        pid,
                        after,
                    });
                }
                let silent = now.saturating_sub(seen.time_ns);
                if silent > SET_SILENCE.as_nanos() as u64 {
                    return Err(BackendError::Silent {
                        process: WATCHED[i],
                        pid: seen.pid,
                        silent_s: silent as f64 / 1e9,
                    });
                }
            }
        }
        Ok(())
    }

    /// What followed the death of `process`, seen at `seen_ns`: for
    /// arm_bridge, the controller went on with whatever it ran (a program,
    /// a motion) until a restarted bridge's ABORT, which that bridge sends
    /// first and records in `arm/state.recent` (request id 0, kind abort):
    /// waits up to [`ARM_ABORT_WAIT`] for it and says when it came. "" for
    /// the other processes.
    fn after_death(&mut self, process: &str, seen_ns: u64) -> String {
        if process != "arm_bridge" {
            return String::new();
        }
        let old_epoch = self.arm.as_ref().map(|(s, _)| s.epoch);
        let deadline = Instant::now() + ARM_ABORT_WAIT;
        loop {
            while let Ok(Some(s)) = self.arm_state.receive() {
                if Some(s.epoch) == old_epoch {
                    continue;
                }
                let abort = s.recent.iter().find(|d| {
                    d.request_id == 0
                        && d.kind == ArmCommandKind::Abort.as_u8()
                        && d.message.as_str() == arm_bridge::process::CONNECT_ABORT_MESSAGE
                });
                if let Some(d) = abort {
                    let ms = |a: u64, b: u64| a.saturating_sub(b) as f64 / 1e6;
                    let when = if d.ended_ns >= seen_ns {
                        format!("{:.0} ms after the death was seen", ms(d.ended_ns, seen_ns))
                    } else {
                        format!(
                            "{:.0} ms before the death was seen",
                            ms(seen_ns, d.ended_ns)
                        )
                    };
                    return format!(
                        "; the arm went on with what the controller was running until the restarted arm_bridge's ABORT, {when} (at {:.3} s CLOCK_MONOTONIC)",
                        d.ended_ns as f64 / 1e9
                    );
                }
            }
            if Instant::now() >= deadline {
                return format!(
                    "; no restarted arm_bridge sent ABORT within {:.0} s: the controller may still be running what it was given (latch the stop: `dexctl stop`)",
                    ARM_ABORT_WAIT.as_secs_f64()
                );
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Takes every state sample waiting, remembering each ended request.
    fn drain(&mut self) {
        while let Ok(Some(s)) = self.hand_state.receive() {
            for d in s.recent.iter() {
                if self.pending_wire(d.request_id) {
                    self.hand_done
                        .entry(d.request_id)
                        .or_insert_with(|| (d.outcome, d.message.as_str().to_string()));
                }
            }
            self.hand = Some((*s, Instant::now()));
        }
        while let Ok(Some(s)) = self.arm_state.receive() {
            for d in s.recent.iter() {
                let outcome = ArmOutcome::try_from(d.outcome).unwrap_or(ArmOutcome::None);
                if self.pending_wire(d.request_id)
                    && !matches!(outcome, ArmOutcome::Running | ArmOutcome::None)
                {
                    self.arm_done
                        .entry(d.request_id)
                        .or_insert_with(|| (outcome, d.message.as_str().to_string()));
                }
            }
            self.arm = Some((*s, Instant::now()));
        }
        while let Ok(Some(s)) = self.tactile.receive() {
            self.scan = Some(*s);
        }
    }

    /// Whether `wire_id` is a request of ours still waited for.
    fn pending_wire(&self, wire_id: u64) -> bool {
        wire_id != 0 && self.pending.values().any(|p| p.wire_id == wire_id)
    }

    /// The pending request `p` was lost if its device process restarted.
    fn restarted(&self, p: &Pending) -> Option<String> {
        let (process, now) = match p.device {
            Device::Hand => ("hand_ctl", self.hand.as_ref()?.0.epoch),
            Device::Arm => ("arm_bridge", self.arm.as_ref()?.0.epoch),
            Device::Local => return None,
        };
        (now != p.epoch).then(|| {
            format!(
                "{process} restarted (epoch {:#x} -> {now:#x}) while request {:#x} was pending: the request is lost",
                p.epoch, p.wire_id
            )
        })
    }

    /// A new request id, never 0.
    fn next_id(&mut self) -> u64 {
        shm_layout::RequestId::fresh()
    }

    fn fresh_hand(&self) -> Result<&HandState, BackendError> {
        fresh(self.hand.as_ref(), "hand_ctl", "hand/state")
    }

    fn fresh_arm(&self) -> Result<&ArmState, BackendError> {
        fresh(self.arm.as_ref(), "arm_bridge", "arm/state")
    }

    /// Counts a request that could not be published where no caller can
    /// take the error (holding, stopping, pausing): shown with the run's
    /// report by [`DeviceBackend::dropped_publishes`].
    fn count_dropped<T>(&mut self, sent: Result<T, iceoryx2::port::SendError>) -> bool {
        match sent {
            Ok(_) => true,
            Err(e) => {
                self.dropped_publishes += 1;
                self.last_drop = Some(e);
                false
            }
        }
    }

    /// Requests (hold, abort, pause, resume) that could not be published,
    /// and the last error.
    pub fn dropped_publishes(&self) -> (u64, Option<iceoryx2::port::SendError>) {
        (self.dropped_publishes, self.last_drop)
    }
}

/// The newest state sample of `process`, if recent enough.
fn fresh<'a, T>(
    sample: Option<&'a (T, Instant)>,
    process: &'static str,
    topic: &'static str,
) -> Result<&'a T, BackendError> {
    match sample {
        Some((s, t)) if t.elapsed() <= STALE => Ok(s),
        Some((_, t)) => Err(BackendError::Stale {
            process,
            topic,
            ago_ms: t.elapsed().as_secs_f64() * 1e3,
        }),
        None => Err(BackendError::NotRunning { process, topic }),
    }
}

impl Backend for DeviceBackend {
    fn start(&mut self, req: &Start<'_>, _now: Time) -> Result<(), BackendError> {
        self.drain();
        let wire_id = self.next_id();
        let duration = req.period * req.ticks;
        let full_length = !matches!(
            length_of(req.instr),
            Length::TicksOrLess | Length::Indeterminate
        );
        let mut fingers = 0u8;
        let mut epoch = 0;
        let device = match wire::request(wire_id, req.instr, duration, &self.saved)
            .map_err(BackendError::Encoding)?
        {
            Wire::Hand(mut c) => {
                fingers = hand_fingers(&c);
                let s = self.fresh_hand()?;
                if s.estop != 0 {
                    return Err(BackendError::EStopLatched);
                }
                epoch = s.epoch;
                c.sent_ns = shm_layout::monotonic_ns();
                self.hand_cmd
                    .send_copy(c)
                    .map_err(|source| BackendError::Publish {
                        service: "hand/command",
                        source,
                    })?;
                Device::Hand
            }
            Wire::Arm(mut c) => {
                epoch = self.fresh_arm()?.epoch;
                c.sent_ns = shm_layout::monotonic_ns();
                self.arm_cmd
                    .send_copy(c)
                    .map_err(|source| BackendError::Publish {
                        service: "arm/command",
                        source,
                    })?;
                Device::Arm
            }
            Wire::SavePose => {
                let q = self.fresh_hand()?.joint_rad;
                if let Instr::SavePose { pose } = req.instr {
                    self.saved.insert(pose.clone(), q);
                }
                Device::Local
            }
            Wire::Nothing => Device::Local,
        };
        self.pending.insert(
            req.id,
            Pending {
                device,
                wire_id,
                full_length,
                end: req.logical_end(),
                fingers,
                epoch,
            },
        );
        Ok(())
    }

    fn poll(&mut self, id: u64, now: Time) -> Status {
        self.drain();
        let Some(p) = self.pending.get(&id) else {
            return Status::Failed(format!("request {id} was never started"));
        };
        let ended = now.logical >= p.end;
        let lost = self.restarted(p);
        let status = match p.device {
            Device::Local if ended => Status::Done(Outcome::Reached),
            Device::Local => Status::Running,
            Device::Hand => match self.hand_done.get(&p.wire_id) {
                Some((o, msg)) => match HandOutcome::try_from(*o) {
                    Ok(HandOutcome::Contact) => Status::Done(Outcome::Contact),
                    Ok(HandOutcome::Reached | HandOutcome::Grasped) if ended || !p.full_length => {
                        Status::Done(Outcome::Reached)
                    }
                    Ok(HandOutcome::Reached | HandOutcome::Grasped) => Status::Running,
                    Ok(HandOutcome::Preempted) => {
                        Status::Failed(format!("hand_ctl: preempted: {msg}"))
                    }
                    _ => Status::Failed(format!("hand_ctl: {msg}")),
                },
                None => match (self.fresh_hand(), lost) {
                    (Err(e), _) => Status::Failed(e.to_string()),
                    (Ok(_), Some(why)) => Status::Failed(why),
                    (Ok(s), None) if s.estop != 0 => {
                        Status::Failed("the emergency stop is latched".into())
                    }
                    (Ok(_), None) => Status::Running,
                },
            },
            Device::Arm => match self.arm_done.get(&p.wire_id) {
                Some((ArmOutcome::Done, _)) if ended || !p.full_length => {
                    Status::Done(Outcome::Reached)
                }
                Some((ArmOutcome::Done, _)) => Status::Running,
                Some((ArmOutcome::Touched, _)) => Status::Done(Outcome::Contact),
                Some((_, msg)) => Status::Failed(format!("arm_bridge: {msg}")),
                None => match (self.fresh_arm(), lost) {
                    (Err(e), _) => Status::Failed(e.to_string()),
                    (Ok(_), Some(why)) => Status::Failed(why),
                    (Ok(_), None) => Status::Running,
                },
            },
        };
        if matches!(status, Status::Done(_) | Status::Failed(_)) {
            self.pending.remove(&id);
        }
        status
    }

    fn clock_stopped(&mut self, tick: u64) {
        // The hand's planned motions that go on past this tick pause; an
        // arm program or a grasp runs by itself, and a motion that ends in
        // this tick must be let finish.
        let fingers = self
            .pending
            .values()
            .filter(|p| matches!(p.device, Device::Hand) && p.end > tick as f64)
            .fold(0u8, |m, p| m | p.fingers);
        if fingers != 0 && !self.paused {
            let mut c = HandCommand::new(self.next_id(), HandCommandKind::Pause);
            c.finger_mask = fingers;
            c.sent_ns = shm_layout::monotonic_ns();
            let sent = self.hand_cmd.send_copy(c);
            self.paused = self.count_dropped(sent);
        }
    }

    fn clock_running(&mut self) {
        if self.paused {
            let mut c = HandCommand::new(self.next_id(), HandCommandKind::Resume);
            c.sent_ns = shm_layout::monotonic_ns();
            let sent = self.hand_cmd.send_copy(c);
            self.count_dropped(sent);
            self.paused = false;
        }
    }

    fn watch(&mut self) -> Result<(), BackendError> {
        self.watch_set()
    }

    fn hold_hand(&mut self) {
        let c = HandCommand::new(self.next_id(), HandCommandKind::Hold);
        let sent = self.hand_cmd.send_copy(c);
        self.count_dropped(sent);
    }

    fn stop_arm(&mut self) {
        let c = ArmCommand::new(self.next_id(), ArmCommandKind::Abort);
        let sent = self.arm_cmd.send_copy(c);
        self.count_dropped(sent);
    }

    fn sensor(&mut self, sensor: Sensor) -> Result<f64, BackendError> {
        self.drain();
        let pad = |s: &Self, f: u8| {
            s.scan
                .as_ref()
                .map(|t| t.pads[usize::from(f)])
                .ok_or(BackendError::NotRunning {
                    process: "tactile_ctl",
                    topic: "tactile/scan",
                })
        };
        Ok(match sensor {
            Sensor::Joint(f, j) => {
                self.fresh_hand()?.joint_rad[usize::from(f)][usize::from(j)].to_degrees() * 100.0
            }
            Sensor::TendonDiff(f, j) => {
                let s = self.fresh_hand()?;
                let (f, j) = (usize::from(f), usize::from(j));
                (s.flexor_n[f][j] - s.extensor_n[f][j]) * 100.0
            }
            Sensor::TactileArea(f) => f64::from(pad(self, f)?.area_taxels),
            Sensor::TactileForce(f) => f64::from(pad(self, f)?.total_force),
            Sensor::WristX => self.fresh_arm()?.wrist_m[0] * 1000.0,
            Sensor::WristY => self.fresh_arm()?.wrist_m[1] * 1000.0,
            Sensor::WristZ => self.fresh_arm()?.wrist_m[2] * 1000.0,
            Sensor::ObjectHeld => {
                // The thumb and another finger in contact, each pressing (a
                // flexor load over 0.5 N on one of its joints).
                let s = self.fresh_hand()?;
                let pressing = |f: usize| {
                    (0..JOINTS_PER_FINGER).any(|j| s.flexor_n[f][j] - s.extensor_n[f][j] > 0.5)
                };
                let touching =
                    |f: usize| self.scan.as_ref().is_some_and(|t| t.pads[f].contact != 0);
                let held =
                    touching(0) && pressing(0) && (1..FINGERS).any(|f| touching(f) && pressing(f));
                f64::from(u8::from(held))
            }
        })
    }
}

/// The fingers a hand request drives: a whole-hand pose or hold drives all,
/// a grasp the fingers of its masks, the rest those of `finger_mask`.
fn hand_fingers(c: &HandCommand) -> u8 {
    let fingers_of = |m: u16| JointMask::from_bits(m).fingers().bits();
    match HandCommandKind::try_from(c.kind) {
        Ok(HandCommandKind::Grasp) => fingers_of(c.joint_mask | c.tendon_mask),
        Ok(HandCommandKind::Limp) => fingers_of(c.joint_mask),
        Ok(
            HandCommandKind::TrajectoryJoint
            | HandCommandKind::TrajectoryTip
            | HandCommandKind::Goto
            | HandCommandKind::Guarded
            | HandCommandKind::Stream,
        ) if c.finger_mask != 0 => FingerMask::from_bits(c.finger_mask).bits(),
        _ => FingerMask::ALL.bits(),
    }
}

fn length_of(instr: &Instr) -> Length {
    match instr {
        Instr::Guarded { .. } => Length::TicksOrLess,
        Instr::Grasp { .. } | Instr::PumaMutForce { .. } | Instr::PumaMutTact { .. } => {
            Length::Indeterminate
        }
        Instr::PumaCommand { .. } | Instr::MoveArm { .. } => Length::Device,
        _ => Length::Ticks,
    }
}
