//! The hand's paths, observed on the bus by the emulated finger nodes
//! (`emu/probe` CAN records) and matched exactly:
//!
//! - `stream-can`: the same with the thumb's targets streamed (`stream`)
//!   as the teleoperation drive sends them;
//! - `command-can`: a GOTO of the thumb on `hand/command` (its `sent_ns`) →
//!   the first POSITION_CMD for the thumb carrying its targets. Each probe's
//!   targets differ from the previous one's by ≥ 1 mrad (1e-4 rad on the
//!   wire), so the frame that carries it is unambiguous.
//! - `sync-state`: a SYNC frame (its u16 counter) → the `hand/state` of that
//!   cycle (low 16 bits of `cycle`), at the state's publication time.
//! - `tactile-halt`: a guarded tactile move of thumb and index against an
//!   object; the tactile board's scan that first shows the pad in contact
//!   (its sequence number in `tactile/scan`, its time from the board) →
//!   the POSITION_CMD of that finger after the SYNC of the cycle whose
//!   `hand/state` first reports the finger stopped on contact.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use dex_runtime::ipc::{Ipc, IpcService};
use hand_ctl::bus::CanFrame;
use hand_ctl::protocol::{self, Message};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use shm_layout::emu::{EmuProbe, EmuProbeKind};
use shm_layout::hand::{ContactKind, HandCommand, HandCommandKind, HandState, Outcome};
use shm_layout::tactile::TactileScan;
use shm_layout::{FixedText, monotonic_ns, services};

use super::figure::{Figure, RunClock};
use super::probes::ProbeLog;

/// CAN id of SYNC.
const ID_SYNC: u32 = 0x080;

/// A decoded host frame seen on the bus.
#[derive(Debug, Clone, Copy)]
pub(super) enum BusFrame {
    /// SYNC with its counter.
    Sync(u16),
    /// POSITION_CMD for a finger with its targets (rad).
    Position(u8, [f64; 4]),
    /// Anything else.
    Other,
}

/// Decodes a `CanRx` record.
pub(super) fn bus_frame(p: &EmuProbe) -> BusFrame {
    let len = usize::from(p.len).min(8);
    match protocol::decode(&CanFrame::new(p.tag, &p.data[..len])) {
        Ok(Message::Sync { counter }) => BusFrame::Sync(counter),
        Ok(Message::PositionCmd { finger, target_rad }) => BusFrame::Position(finger, target_rad),
        _ => BusFrame::Other,
    }
}

/// The hand's ports.
pub(super) struct Hand {
    commands: Publisher<IpcService, HandCommand, ()>,
    states: Subscriber<IpcService, HandState, ()>,
    /// The newest state seen.
    pub last: Option<HandState>,
}

impl Hand {
    pub(super) fn open(ipc: &Ipc) -> anyhow::Result<Self> {
        let mut h = Self {
            commands: ipc.publisher::<HandCommand>(&services::HAND_COMMAND)?,
            states: ipc.subscriber::<HandState>(&services::HAND_STATE)?,
            last: None,
        };
        let deadline = Instant::now() + Duration::from_secs(3);
        while h.last.is_none() {
            h.drain(|_| {});
            if Instant::now() > deadline {
                bail!("no hand/state: is hand_ctl running (dexctl up)?");
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok(h)
    }

    /// Every state received since the last call.
    pub(super) fn drain(&mut self, mut f: impl FnMut(&HandState)) {
        while let Ok(Some(s)) = self.states.receive() {
            f(&s);
            self.last = Some(*s);
        }
    }

    /// Sends `cmd` with a fresh id, stamped now; returns the id and the stamp.
    pub(super) fn send(&mut self, mut cmd: HandCommand) -> anyhow::Result<(u64, u64)> {
        cmd.request_id = shm_layout::RequestId::fresh();
        cmd.sent_ns = monotonic_ns();
        self.commands
            .send_copy(cmd)
            .map_err(|e| anyhow::anyhow!("publish on hand/command: {e:?}"))?;
        Ok((cmd.request_id, cmd.sent_ns))
    }

    /// Sends `cmd` and waits until it ends (or `timeout`); the states seen meanwhile go to `f`.
    pub(super) fn run(
        &mut self,
        cmd: HandCommand,
        timeout: Duration,
        mut f: impl FnMut(&HandState),
    ) -> anyhow::Result<(u64, u64, Option<u8>)> {
        let (id, sent) = self.send(cmd)?;
        let deadline = Instant::now() + timeout;
        loop {
            let mut outcome = None;
            self.drain(|s| {
                f(s);
                if s.last_done.request_id == id {
                    outcome = Some(s.last_done.outcome);
                }
            });
            if outcome.is_some() {
                return Ok((id, sent, outcome));
            }
            if Instant::now() > deadline {
                return Ok((id, sent, None));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// Goes to the named pose over `duration_s` and waits for it.
pub(super) fn pose(hand: &mut Hand, name: &str, duration_s: f64) -> anyhow::Result<()> {
    let mut cmd = HandCommand::new(0, HandCommandKind::TrajectoryPose);
    cmd.pose = FixedText::new(name);
    cmd.duration_s = duration_s;
    let (_, _, outcome) = hand.run(cmd, Duration::from_secs_f64(duration_s + 3.0), |_| {})?;
    match outcome {
        Some(o) if o == Outcome::Reached.as_u8() => Ok(()),
        Some(o) => bail!(
            "the hand did not reach pose {name:?} (outcome {})",
            Outcome::try_from(o).map(|o| o.name()).unwrap_or("?")
        ),
        None => bail!("the hand did not reach pose {name:?} in time"),
    }
}

/// `command-can`: `count` thumb GOTOs; `stream-can` (`stream`): `count`
/// thumb targets streamed as the teleoperation drive streams them
/// ([`crate::teleop::drive::stream_command`]).
pub(super) fn command_can(
    hand: &mut Hand,
    log: &ProbeLog,
    count: u64,
    clock: &RunClock,
    tick: &dyn Fn(),
    stream: bool,
) -> anyhow::Result<Figure> {
    let mut fig = if stream {
        Figure::new(
            "stream-can",
            "hand/command stream of the teleoperation drive sent (sent_ns) → first POSITION_CMD on the bus carrying it",
        )
    } else {
        Figure::new(
            "command-can",
            "hand/command sent (sent_ns) → first POSITION_CMD on the bus carrying it",
        )
    };
    let base = hand
        .last
        .map(|s| s.desired_rad[0])
        .context("no hand/state")?;
    for k in 0..count {
        let mut target = base;
        // 8 distinct abduction offsets of ±3.5 mrad round where the thumb stands.
        target[0] += ((k % 8) as f64 - 3.5) * 1e-3;
        let cmd = if stream {
            let mut q = hand.last.map_or([[0.0; 4]; 4], |s| s.desired_rad);
            q[0] = target;
            crate::teleop::drive::stream_command(q, shm_layout::FingerMask::one(0))
        } else {
            let mut cmd = HandCommand::new(0, HandCommandKind::Goto);
            cmd.finger_mask = 1;
            cmd.target_rad[0] = target;
            cmd
        };
        let mark = log.mark();
        let (_, sent) = hand.send(cmd)?;
        let deadline = Instant::now() + Duration::from_millis(300);
        let mut found = None;
        while found.is_none() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(1));
            hand.drain(|_| {});
            found = log
                .kind_since(mark, EmuProbeKind::CanRx)
                .iter()
                .filter(|p| p.t_ns >= sent)
                .find(|p| match bus_frame(p) {
                    BusFrame::Position(0, t) => t
                        .iter()
                        .zip(target.iter())
                        .all(|(a, b)| (a - b).abs() < 0.6e-4),
                    _ => false,
                })
                .map(|p| p.t_ns);
        }
        match found {
            Some(t) => fig.record(t - sent, clock.at(sent)),
            None => fig.lost += 1,
        }
        tick();
    }
    Ok(fig)
}

/// `sync-state`: every cycle for `duration`.
pub(super) fn sync_state(
    hand: &mut Hand,
    log: &ProbeLog,
    duration: Duration,
    clock: &RunClock,
    tick: &dyn Fn(f64),
) -> anyhow::Result<Figure> {
    let mut fig = Figure::new(
        "sync-state",
        "SYNC on the bus → hand/state of that cycle published",
    );
    let mark = log.mark();
    // counter → publication time of the hand/state of that cycle.
    let mut published: Vec<(u16, u64)> = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < duration {
        std::thread::sleep(Duration::from_millis(1));
        hand.drain(|s| published.push((s.cycle as u16, s.time_ns)));
        tick(t0.elapsed().as_secs_f64() / duration.as_secs_f64());
    }
    // Let the last states arrive.
    std::thread::sleep(Duration::from_millis(50));
    hand.drain(|s| published.push((s.cycle as u16, s.time_ns)));
    let syncs: Vec<(u16, u64)> = log
        .kind_since(mark, EmuProbeKind::CanRx)
        .iter()
        .filter(|p| p.tag == ID_SYNC)
        .filter_map(|p| match bus_frame(p) {
            BusFrame::Sync(c) => Some((c, p.t_ns)),
            _ => None,
        })
        .collect();
    let last_state = published.iter().map(|p| p.1).max().unwrap_or(0);
    for (counter, t) in syncs {
        // The counter wraps every 65536 cycles (4 min at 250 Hz): the state
        // of this cycle is the first with the counter published after it, within 1 s.
        let m = published
            .iter()
            .find(|(c, p)| *c == counter && *p >= t && *p - t < 1_000_000_000);
        match m {
            Some((_, p)) => fig.record(p - t, clock.at(t)),
            // A SYNC too late for its state to be seen is not a lost probe.
            None if t + 20_000_000 > last_state => {}
            None => fig.lost += 1,
        }
    }
    Ok(fig)
}

/// The stored location of the arm for `tactile-halt`, and the object the
/// thumb and index close on there, for the emulated worlds that have one.
pub(super) fn pinch_site(objects: &[String]) -> Option<(&'static str, &'static str)> {
    if objects.iter().any(|o| o == "post") {
        Some(("latency_post", "post"))
    } else if objects.iter().any(|o| o == "cylinder") {
        Some(("latency_cylinder", "cylinder"))
    } else {
        None
    }
}

/// Thumb and index closing: MCP flexed 30° from straight.
fn closing_move(duration_s: f64) -> HandCommand {
    let mut cmd = HandCommand::new(0, HandCommandKind::Guarded);
    cmd.contact = ContactKind::Tactile.as_u8();
    cmd.finger_mask = 0b11;
    cmd.duration_s = duration_s;
    for f in 0..2 {
        cmd.target_rad[f] = [0.0, 30f64.to_radians(), 0.0, 0.0];
    }
    cmd
}

/// `tactile-halt`: `count` guarded tactile closings of thumb and index, the
/// hand already open round the object. Samples per finger that touched.
pub(super) fn tactile_halt(
    hand: &mut Hand,
    scans: &Subscriber<IpcService, TactileScan, ()>,
    log: &ProbeLog,
    count: u64,
    clock: &RunClock,
    tick: &dyn Fn(),
) -> anyhow::Result<Figure> {
    let mut fig = Figure::new(
        "tactile-halt",
        "tactile scan first showing contact (board) → the frame on the bus that stops the finger",
    );
    for _ in 0..count {
        pose(hand, "open_hand", 0.4)?;
        while let Ok(Some(_)) = scans.receive() {}
        let mark = log.mark();
        // First contact scan per finger, and first cycle stopped on contact per finger.
        let mut first_scan: [Option<u32>; 2] = [None; 2];
        let mut stop_cycle: [Option<u64>; 2] = [None; 2];
        let contact = Outcome::Contact.as_u8();
        let (id, _) = hand.send(closing_move(1.5))?;
        let deadline = Instant::now() + Duration::from_secs(5);
        let mut ended = false;
        while !ended && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(1));
            hand.drain(|s| {
                for (f, slot) in stop_cycle.iter_mut().enumerate() {
                    let r = if s.active.request_id == id {
                        &s.active
                    } else if s.last_done.request_id == id {
                        &s.last_done
                    } else {
                        continue;
                    };
                    if slot.is_none() && r.finger_outcome[f] == contact {
                        *slot = Some(s.cycle);
                    }
                }
                ended |= s.last_done.request_id == id;
            });
            while let Ok(Some(sc)) = scans.receive() {
                for (f, slot) in first_scan.iter_mut().enumerate() {
                    if slot.is_none() && sc.pads[f].contact != 0 {
                        *slot = Some(sc.seq);
                    }
                }
            }
        }
        std::thread::sleep(Duration::from_millis(30));
        let records = log.since(mark);
        let scan_at: HashMap<u32, u64> = records
            .iter()
            .filter(|p| p.kind == EmuProbeKind::TactileScan.as_u8())
            .map(|p| (p.tag, p.t_ns))
            .collect();
        for f in 0..2 {
            let (Some(seq), Some(cycle)) = (first_scan[f], stop_cycle[f]) else {
                fig.lost += 1;
                continue;
            };
            let Some(&t0) = scan_at.get(&seq) else {
                fig.lost += 1;
                continue;
            };
            // The SYNC of the stopping cycle, then that finger's POSITION_CMD.
            let mut after_sync = false;
            let mut t1 = None;
            for p in records
                .iter()
                .filter(|p| p.kind == EmuProbeKind::CanRx.as_u8())
            {
                match bus_frame(p) {
                    BusFrame::Sync(c) if c == cycle as u16 && p.t_ns >= t0 => after_sync = true,
                    BusFrame::Position(g, _) if after_sync && usize::from(g) == f => {
                        t1 = Some(p.t_ns);
                        break;
                    }
                    _ => {}
                }
            }
            match t1 {
                Some(t1) => fig.record(t1 - t0, clock.at(t0)),
                None => fig.lost += 1,
            }
        }
        tick();
    }
    pose(hand, "open_hand", 0.4)?;
    Ok(fig)
}

/// The hand servo's own figures from `hand/state` (period error, execution time).
pub(super) fn servo_timing(hand: &mut Hand) -> Option<shm_layout::hand::LoopTiming> {
    hand.drain(|_| {});
    hand.last.map(|s| s.timing)
}

/// Expected frame rate check: the probes carry SYNC frames at all.
pub(super) fn bus_listened(log: &ProbeLog, since: usize) -> bool {
    log.kind_since(since, EmuProbeKind::CanRx)
        .iter()
        .any(|p| p.tag == ID_SYNC)
}
