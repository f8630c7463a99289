//! The arm's paths, observed on the serial line by the emulated PUMA
//! controller (`emu/probe` line and packet records):
//!
//! - `arm-command`: an `arm/command` (its `sent_ns`) → the first byte of the
//!   line it became on the serial line. Each probe is a `DO DRIVE 6,±d,100`
//!   with its own `d`, so the line that carries it is matched by its text.
//! - `arm-motion`: the same command → the first `arm/state` whose joints show
//!   the arm moved, as the controller reported them (`WHERE`).
//! - `arm-rt`: in the real-time path mode, each status packet the
//!   controller sent (its sequence byte) → the first byte of the correction
//!   echoing that sequence; `arm-rt-jitter`: how far each interval between
//!   corrections is from the 28 ms cycle.

use std::time::{Duration, Instant};

use anyhow::bail;
use dex_runtime::ipc::{Ipc, IpcService};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use shm_layout::arm::{ArmCommand, ArmCommandKind, ArmOutcome, ArmState};
use shm_layout::emu::EmuProbeKind;
use shm_layout::{FixedText, monotonic_ns, services};

use super::figure::{Figure, RunClock};
use super::probes::ProbeLog;

/// The real-time path cycle, ns (docs/protocols.md §3: a status packet every 28 ms).
const ALTER_CYCLE_NS: u64 = 28_000_000;

/// The arm's ports.
pub(super) struct Arm {
    commands: Publisher<IpcService, ArmCommand, ()>,
    states: Subscriber<IpcService, ArmState, ()>,
    /// The newest state.
    pub last: Option<ArmState>,
}

impl Arm {
    pub(super) fn open(ipc: &Ipc) -> anyhow::Result<Self> {
        let mut a = Self {
            commands: ipc.publisher::<ArmCommand>(&services::ARM_COMMAND)?,
            states: ipc.subscriber::<ArmState>(&services::ARM_STATE)?,
            last: None,
        };
        let deadline = Instant::now() + Duration::from_secs(3);
        while a.last.is_none() {
            a.drain(|_| {});
            if Instant::now() > deadline {
                bail!("no arm/state: is arm_bridge running (dexctl up)?");
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok(a)
    }

    fn drain(&mut self, mut f: impl FnMut(&ArmState)) {
        while let Ok(Some(s)) = self.states.receive() {
            f(&s);
            self.last = Some(*s);
        }
    }

    /// Sends `cmd` and waits until it is done or failed; states go to `f`.
    fn run(
        &mut self,
        mut cmd: ArmCommand,
        timeout: Duration,
        mut f: impl FnMut(&ArmState),
    ) -> anyhow::Result<(u64, Result<(), String>)> {
        cmd.request_id = shm_layout::RequestId::fresh();
        cmd.sent_ns = monotonic_ns();
        let id = cmd.request_id;
        self.commands
            .send_copy(cmd)
            .map_err(|e| anyhow::anyhow!("publish on arm/command: {e:?}"))?;
        let deadline = Instant::now() + timeout;
        loop {
            let mut end = None;
            self.drain(|s| {
                f(s);
                if s.last_request_id == id {
                    if s.outcome == ArmOutcome::Done.as_u8()
                        || s.outcome == ArmOutcome::Touched.as_u8()
                    {
                        end = Some(Ok(()));
                    } else if s.outcome == ArmOutcome::Failed.as_u8() {
                        end = Some(Err(s.message.as_str().to_string()));
                    }
                }
            });
            if let Some(e) = end {
                return Ok((cmd.sent_ns, e));
            }
            if Instant::now() > deadline {
                return Ok((cmd.sent_ns, Err(format!("no answer within {timeout:?}"))));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Ends a real-time path stream if `arm/state` shows one (a mapper that
    /// left it running), so monitor commands are answered again: ABORT,
    /// which also cancels the requests queued behind the path mode (a
    /// `stream_stop` that arrived while its start was still entering the
    /// mode waits there, and so does a later `stream_start`).
    pub(super) fn leave_path_mode(&mut self) -> anyhow::Result<()> {
        self.drain(|_| {});
        if self.last.is_none_or(|s| s.alter_mode != 1) {
            return Ok(());
        }
        let cmd = ArmCommand::new(0, ArmCommandKind::Abort);
        match self.run(cmd, Duration::from_secs(3), |_| {})?.1 {
            Ok(()) => Ok(()),
            Err(e) => bail!("arm: ABORT to leave the real-time path mode: {e}"),
        }
    }

    /// Sends a raw monitor line and waits for it.
    pub(super) fn monitor(&mut self, line: &str, timeout: Duration) -> anyhow::Result<()> {
        let mut cmd = ArmCommand::new(0, ArmCommandKind::Monitor);
        cmd.text = FixedText::new(line);
        match self.run(cmd, timeout, |_| {})?.1 {
            Ok(()) => Ok(()),
            Err(e) => bail!("arm: {line:?}: {e}"),
        }
    }
}

/// `arm-command` and `arm-motion`: `count` small drives of joint 6 (there and back).
pub(super) fn arm_command(
    arm: &mut Arm,
    log: &ProbeLog,
    count: u64,
    clock: &RunClock,
    tick: &dyn Fn(),
) -> anyhow::Result<(Figure, Figure)> {
    let mut line_fig = Figure::new(
        "arm-command",
        "arm/command sent → its first byte on the serial line",
    );
    let mut motion = Figure::new(
        "arm-motion",
        "arm/command sent → arm/state shows the motion (as the controller reports it)",
    );
    for k in 0..count {
        // Pairs there and back, each pair with its own angle: the line's
        // text is the probe's tag.
        let d = 0.5 + (k / 2 % 50) as f64 * 0.01;
        let d = if k % 2 == 0 { d } else { -d };
        let line = format!("DO DRIVE 6,{d:.2},100");
        let before = arm.last.map(|s| s.joint_rad[5]).unwrap_or(f64::NAN);
        let mark = log.mark();
        let mut cmd = ArmCommand::new(0, ArmCommandKind::Monitor);
        cmd.text = FixedText::new(&line);
        let mut moved_at = None;
        let (sent, result) = arm.run(cmd, Duration::from_secs(5), |s| {
            if moved_at.is_none() && (s.joint_rad[5] - before).abs() > 1e-4 {
                moved_at = Some(s.time_ns);
            }
        })?;
        // The WHERE after the motion may come just after the outcome.
        let t = Instant::now();
        while moved_at.is_none() && result.is_ok() && t.elapsed() < Duration::from_millis(500) {
            std::thread::sleep(Duration::from_millis(2));
            arm.drain(|s| {
                if moved_at.is_none() && (s.joint_rad[5] - before).abs() > 1e-4 {
                    moved_at = Some(s.time_ns);
                }
            });
        }
        let first_byte = log
            .kind_since(mark, EmuProbeKind::ArmLine)
            .iter()
            .find(|p| {
                let want = &line.as_bytes()[..line.len().min(p.data.len())];
                p.t_ns >= sent && &p.data[..usize::from(p.len)] == want
            })
            .map(|p| p.t_ns);
        match first_byte {
            Some(t) => line_fig.record(t - sent, clock.at(sent)),
            None => line_fig.lost += 1,
        }
        match moved_at {
            Some(t) if t >= sent => motion.record(t - sent, clock.at(sent)),
            _ => motion.lost += 1,
        }
        tick();
    }
    Ok((line_fig, motion))
}

/// `arm-rt` and `arm-rt-jitter`: the real-time path mode for `duration`.
pub(super) fn arm_rt(
    arm: &mut Arm,
    log: &ProbeLog,
    duration: Duration,
    clock: &RunClock,
    tick: &dyn Fn(f64),
) -> anyhow::Result<(Figure, Figure)> {
    let mut rt = Figure::new(
        "arm-rt",
        "ALTER status packet sent by the controller → first byte of the correction echoing it",
    );
    let mut jitter = Figure::new(
        "arm-rt-jitter",
        "|interval between corrections − 28 ms| at the controller",
    );
    let mark = log.mark();
    if let (_, Err(e)) = arm.run(
        ArmCommand::new(0, ArmCommandKind::StreamStart),
        Duration::from_secs(3),
        |_| {},
    )? {
        bail!("arm: stream_start (ALTER ON): {e}");
    }
    let t0 = Instant::now();
    while t0.elapsed() < duration {
        std::thread::sleep(Duration::from_millis(5));
        arm.drain(|_| {});
        tick(t0.elapsed().as_secs_f64() / duration.as_secs_f64());
    }
    let stop_at = monotonic_ns();
    // ABORT leaves the path mode at once (arm_bridge takes a stream_stop
    // only from its queue, which waits while the mode runs).
    if let (_, Err(e)) = arm.run(
        ArmCommand::new(0, ArmCommandKind::Abort),
        Duration::from_secs(3),
        |_| {},
    )? {
        bail!("arm: abort (leaving the real-time path mode): {e}");
    }
    let records = log.since(mark);
    let of = |k: EmuProbeKind| -> Vec<(u32, u64)> {
        records
            .iter()
            .filter(|p| p.kind == k.as_u8())
            .map(|p| (p.tag, p.t_ns))
            .collect()
    };
    let (statuses, corrections) = (
        of(EmuProbeKind::AlterStatus),
        of(EmuProbeKind::AlterCorrection),
    );
    for &(seq, t) in statuses.iter().filter(|(_, t)| *t < stop_at) {
        // The sequence byte wraps every 256 cycles (7 s): the answer is the
        // first correction with it after the status, within two cycles.
        let answer = corrections
            .iter()
            .find(|(s, c)| *s == seq && *c >= t && *c - t < 2 * ALTER_CYCLE_NS);
        match answer {
            Some((_, c)) => rt.record(c - t, clock.at(t)),
            None => rt.lost += 1,
        }
    }
    for w in corrections.windows(2) {
        let interval = w[1].1.saturating_sub(w[0].1);
        jitter.record(interval.abs_diff(ALTER_CYCLE_NS), clock.at(w[1].1));
    }
    Ok((rt, jitter))
}
