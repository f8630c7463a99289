//! `estop`: how fast a stop stops, per trigger (`--via`):
//!
//! - `stop`: `dexctl stop` spawned as a user would (t0 just before the
//!   spawn); also `estop-stop-exit`, t0 → the command's exit;
//! - `web`: `POST /api/estop` to a `dexctl web --token` the tool starts (t0
//!   just before the request's bytes are written on a connection opened
//!   beforehand); also `estop-web-reply`, t0 → the whole answer read;
//! - `sigint`: SIGINT to a `dexctl up` the tool starts for each sample on
//!   a prefix where no set runs (t0 just before `kill`).
//!
//! Two figures each: t0 → the hand's first hold POSITION_CMD on the bus
//! (`estop-<via>-hold`: the first `hand/state` that reports the latch names
//! its cycle; the POSITION_CMD of the thumb after that cycle's SYNC on the
//! bus, whose targets must be that state's desired hold), and t0 → the
//! first byte of the `ABORT` line at the arm controller (`estop-<via>-abort`,
//! hw_emu's time stamp on `emu/probe`). The arm is idle meanwhile. Between
//! samples the latch is cleared (the tool's own change, confirmed by both
//! devices' heartbeats; for `sigint` the set is started afresh) and the next
//! stop comes after a pause that varies, so the stops fall at every phase
//! of the servo cycle and of the bridge's loop.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::ValueEnum;
use dex_runtime::ipc::Ipc;
use dex_runtime::process::{EStopPublisher, EStopWatch};
use shm_layout::emu::EmuProbeKind;
use shm_layout::monotonic_ns;

use super::figure::{Figure, RunClock};
use super::hand::{BusFrame, Hand, bus_frame};
use super::probes::ProbeLog;
use super::touch::{die_with_parent, stop_child, wait_for_address};
use crate::launch::health_board::HealthBoard;

/// What triggers the stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Via {
    /// `dexctl stop`, spawned as a user would.
    Stop,
    /// The console's button: `POST /api/estop` to a `dexctl web` the tool starts.
    Web,
    /// Ctrl-C of `dexctl up`: SIGINT to a `dexctl up` the tool starts per sample.
    Sigint,
}

impl Via {
    fn name(self) -> &'static str {
        match self {
            Via::Stop => "stop",
            Via::Web => "web",
            Via::Sigint => "sigint",
        }
    }
}

/// How long a stop may take to reach the bus and the line before its probe
/// counts as lost.
const REACH_WITHIN: Duration = Duration::from_secs(2);

/// The figures of one trigger.
struct Figures {
    hold: Figure,
    abort: Figure,
    exit: Option<Figure>,
}

impl Figures {
    fn new(via: Via) -> Self {
        let n = via.name();
        let what = match via {
            Via::Stop => "`dexctl stop` spawned",
            Via::Web => "POST /api/estop sent",
            Via::Sigint => "SIGINT sent to dexctl up",
        };
        let exit = match via {
            Via::Stop => Some(Figure::new(
                "estop-stop-exit",
                "`dexctl stop` spawned → it exited (confirmed by the devices)",
            )),
            Via::Web => Some(Figure::new(
                "estop-web-reply",
                "POST /api/estop sent → its answer read (confirmed by the devices)",
            )),
            Via::Sigint => None,
        };
        Self {
            hold: Figure::new(
                &format!("estop-{n}-hold"),
                &format!("{what} → the hand's first hold POSITION_CMD on the bus"),
            ),
            abort: Figure::new(
                &format!("estop-{n}-abort"),
                &format!("{what} → the first byte of ABORT at the arm controller"),
            ),
            exit,
        }
    }

    fn into_vec(self) -> Vec<Figure> {
        let mut v = vec![self.hold, self.abort];
        v.extend(self.exit);
        v
    }
}

/// The pause before sample `k`: 80–180 ms, spread (golden ratio) so the
/// stops fall at every phase of the 4 ms servo cycle and the bridge's loop.
fn pause(k: u64) -> Duration {
    let frac = (k as f64 * 0.618_033_988_75).fract();
    Duration::from_micros(80_000 + (frac * 100_000.0) as u64)
}

/// Where a stop showed: the hold frame's and the ABORT's time stamps.
#[derive(Debug, Default, Clone, Copy)]
struct Reached {
    hold_ns: Option<u64>,
    abort_ns: Option<u64>,
    /// The cycle's frame did not carry the hold (counted as lost).
    hold_mismatch: bool,
}

/// Waits (up to [`REACH_WITHIN`]) for the stop sent at `t0` to show on the
/// bus and the line, reading records logged since `mark`.
fn reached(hand: &mut Hand, log: &ProbeLog, mark: usize, t0: u64) -> Reached {
    let deadline = Instant::now() + REACH_WITHIN;
    let mut held: Option<(u64, [f64; 4])> = None;
    let mut r = Reached::default();
    loop {
        if held.is_none() {
            hand.drain(|s| {
                if held.is_none() && s.estop != 0 && s.time_ns >= t0 {
                    held = Some((s.cycle, s.desired_rad[0]));
                }
            });
        }
        let records = log.since(mark);
        if r.hold_ns.is_none()
            && !r.hold_mismatch
            && let Some((cycle, want)) = held
        {
            let counter = cycle as u16;
            let sync = records.iter().position(|p| {
                p.kind == EmuProbeKind::CanRx.as_u8()
                    && p.t_ns >= t0
                    && matches!(bus_frame(p), BusFrame::Sync(c) if c == counter)
            });
            if let Some(i) = sync {
                // That cycle's POSITION_CMD of the thumb: the hold (its
                // targets the state's desired, to the wire's 1e-4 rad), or
                // the probe is lost.
                let frame = records[i..].iter().find_map(|p| {
                    if p.kind != EmuProbeKind::CanRx.as_u8() {
                        return None;
                    }
                    match bus_frame(p) {
                        BusFrame::Position(0, q) => Some((p.t_ns, q)),
                        _ => None,
                    }
                });
                if let Some((t, q)) = frame {
                    if q.iter().zip(want).all(|(a, b)| (a - b).abs() <= 1.5e-4) {
                        r.hold_ns = Some(t);
                    } else {
                        r.hold_mismatch = true;
                    }
                }
            }
        }
        if r.abort_ns.is_none() {
            r.abort_ns = records
                .iter()
                .find(|p| {
                    p.kind == EmuProbeKind::ArmLine.as_u8()
                        && p.t_ns >= t0
                        && &p.data[..usize::from(p.len)] == b"ABORT"
                })
                .map(|p| p.t_ns);
        }
        let hold_known = r.hold_ns.is_some() || r.hold_mismatch;
        if (hold_known && r.abort_ns.is_some()) || Instant::now() >= deadline {
            return r;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

fn record(figs: &mut Figures, r: Reached, t0: u64, clock: &RunClock) {
    match r.hold_ns {
        Some(t) => figs.hold.record(t - t0, clock.at(t0)),
        None => figs.hold.lost += 1,
    }
    match r.abort_ns {
        Some(t) => figs.abort.record(t - t0, clock.at(t0)),
        None => figs.abort.lost += 1,
    }
}

/// The latch of the set, cleared by the tool between samples.
struct Latch {
    publisher: EStopPublisher,
    board: HealthBoard,
}

impl Latch {
    fn open(ipc: &Ipc) -> anyhow::Result<Self> {
        let latched = EStopWatch::new(ipc)?.latched();
        if latched {
            bail!(
                "the emergency stop is latched on prefix {:?}: this path latches and clears it, so clear it first (`dexctl stop --clear`) if the set may move",
                ipc.prefix()
            );
        }
        Ok(Self {
            publisher: EStopPublisher::new(ipc)?,
            board: HealthBoard::new(ipc)?,
        })
    }

    /// Clears the stop and waits until hand_ctl and arm_bridge beat with it cleared.
    fn clear(&mut self) -> anyhow::Result<()> {
        self.publisher.send(false, "dexctl latency")?;
        let deadline = Instant::now() + Duration::from_secs(3);
        loop {
            self.board.poll();
            let cleared = |p: &str| self.board.get(p).is_some_and(|h| h.estop == 0);
            if cleared("hand_ctl") && cleared("arm_bridge") {
                return Ok(());
            }
            if Instant::now() >= deadline {
                bail!(
                    "the stop did not clear within 3 s: hand_ctl or arm_bridge does not confirm it"
                );
            }
            std::thread::sleep(Duration::from_millis(2));
            let _ = self.publisher.resend();
        }
    }
}

/// `estop --via stop` and `--via web` on the running set of `prefix`.
pub(super) fn on_the_set(
    prefix: &str,
    ipc: &Ipc,
    hand: &mut Hand,
    log: &ProbeLog,
    via: Via,
    count: u64,
    clock: &RunClock,
    tick: &dyn Fn(),
) -> anyhow::Result<(Vec<Figure>, String)> {
    let mut latch = Latch::open(ipc)?;
    let exe = std::env::current_exe().context("estop: find the dexctl executable")?;
    let web = match via {
        Via::Web => {
            let w = Web::start(prefix, &exe)?;
            // A console is open long before its button is pressed: the
            // server's first second (its ports and threads coming up) is
            // not what a press meets.
            std::thread::sleep(Duration::from_secs(1));
            Some(w)
        }
        _ => None,
    };
    let mut figs = Figures::new(via);
    let result = (|| -> anyhow::Result<()> {
        for k in 0..count {
            std::thread::sleep(pause(k));
            let mut conn = match &web {
                Some(w) => Some(w.connect()?),
                None => None,
            };
            hand.drain(|_| {});
            let mark = log.mark();
            let t0 = monotonic_ns();
            let done_ns = match via {
                Via::Stop => run_stop(&exe, prefix)?,
                Via::Web => {
                    let (w, c) = (web.as_ref().context("web")?, conn.as_mut().context("conn")?);
                    w.post_estop(c)?
                }
                Via::Sigint => bail!("estop --via sigint runs on a set of its own"),
            };
            let r = reached(hand, log, mark, t0);
            record(&mut figs, r, t0, clock);
            if let Some(f) = figs.exit.as_mut() {
                f.record(done_ns.saturating_sub(t0), clock.at(t0));
            }
            latch.clear()?;
            tick();
        }
        Ok(())
    })();
    // Whatever happened, the set is left as it was found: not latched.
    let cleared = latch.clear();
    result?;
    cleared?;
    let note = format!(
        "estop --via {}: {} stops, each cleared before the next; the arm idle",
        via.name(),
        count
    );
    Ok((figs.into_vec(), note))
}

/// Runs `dexctl stop` on `prefix`; the monotonic time it exited.
fn run_stop(exe: &std::path::Path, prefix: &str) -> anyhow::Result<u64> {
    let out = Command::new(exe)
        .arg("stop")
        .env(dex_runtime::ipc::PREFIX_ENV, prefix)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .context("estop: run dexctl stop")?;
    let done = monotonic_ns();
    if !out.status.success() {
        bail!(
            "dexctl stop failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    Ok(done)
}

/// The `dexctl web` server this path presses the button of.
struct Web {
    child: Child,
    addr: SocketAddr,
    token: String,
}

impl Web {
    fn start(prefix: &str, exe: &std::path::Path) -> anyhow::Result<Self> {
        let token = format!("latency-{:x}{:x}", monotonic_ns(), std::process::id());
        let mut cmd = Command::new(exe);
        cmd.args([
            "web",
            "--name",
            "latency_estop_web",
            "--bind",
            "127.0.0.1:0",
        ])
        .args(["--token", &token])
        .env(dex_runtime::ipc::PREFIX_ENV, prefix)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::null());
        die_with_parent(&mut cmd);
        let mut child = cmd.spawn().context("estop: start dexctl web")?;
        let (tx, rx) = mpsc::channel::<SocketAddr>();
        if let Some(out) = child.stdout.take() {
            std::thread::spawn(move || {
                use std::io::BufRead;
                for line in std::io::BufReader::new(out).lines() {
                    let Ok(line) = line else { break };
                    if let Some(a) = super::web_can::serving_on(&line) {
                        let _ = tx.send(a);
                    }
                }
            });
        }
        let deadline = Instant::now() + Duration::from_secs(20);
        let addr = wait_for_address(
            &mut child,
            &rx,
            deadline,
            "estop: dexctl web",
            ["served", "serve"],
            &String::new,
        );
        let addr = match addr {
            Ok(a) => a,
            Err(e) => {
                stop_child(&mut child);
                return Err(e);
            }
        };
        Ok(Self { child, addr, token })
    }

    /// A connection opened before the press (what is costly goes before t0).
    fn connect(&self) -> anyhow::Result<TcpStream> {
        let c = TcpStream::connect(self.addr).context("estop: connect to dexctl web")?;
        c.set_nodelay(true)?;
        c.set_read_timeout(Some(Duration::from_secs(5)))?;
        Ok(c)
    }

    /// Presses the button on `c`; the monotonic time the whole answer was read.
    fn post_estop(&self, c: &mut TcpStream) -> anyhow::Result<u64> {
        let req = format!(
            "POST /api/estop HTTP/1.1\r\nHost: {}\r\nAuthorization: Bearer {}\r\nContent-Length: 0\r\nConnection: close\r\n\r\n",
            self.addr, self.token
        );
        c.write_all(req.as_bytes())?;
        let mut answer = Vec::new();
        c.read_to_end(&mut answer)
            .context("estop: read the answer of POST /api/estop")?;
        let done = monotonic_ns();
        let text = String::from_utf8_lossy(&answer);
        if !text.starts_with("HTTP/1.1 200") {
            bail!(
                "POST /api/estop answered {:?}",
                text.lines().last().unwrap_or_default()
            );
        }
        Ok(done)
    }
}

impl Drop for Web {
    fn drop(&mut self) {
        stop_child(&mut self.child);
    }
}

/// `estop --via sigint`: for each sample a `dexctl up` of the built-in set
/// on `prefix` (where no set may run), SIGINT once it watches.
pub(super) fn sigint(
    prefix: &str,
    count: u64,
    clock: &RunClock,
    tick: &dyn Fn(),
) -> anyhow::Result<(Vec<Figure>, String)> {
    let exe = std::env::current_exe().context("estop: find the dexctl executable")?;
    let mut figs = Figures::new(Via::Sigint);
    for k in 0..count {
        let mut up = Up::start(&exe, prefix)?;
        let sample = (|| -> anyhow::Result<(Reached, u64)> {
            let ipc = Ipc::open("dexctl_latency", prefix)?;
            let log = ProbeLog::start(prefix, None)?;
            let mut hand = Hand::open(&ipc)?;
            std::thread::sleep(pause(k));
            hand.drain(|_| {});
            let mark = log.mark();
            let t0 = monotonic_ns();
            nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(up.child.id() as i32),
                nix::sys::signal::Signal::SIGINT,
            )?;
            Ok((reached(&mut hand, &log, mark, t0), t0))
        })();
        let ended = up.wait(Duration::from_secs(30));
        let (r, t0) = sample?;
        record(&mut figs, r, t0, clock);
        ended?;
        tick();
    }
    let note = format!(
        "estop --via sigint: {count} starts of `dexctl up` (built-in set), each stopped by SIGINT"
    );
    Ok((figs.into_vec(), note))
}

/// A `dexctl up` this path starts.
struct Up {
    child: Child,
}

impl Up {
    fn start(exe: &std::path::Path, prefix: &str) -> anyhow::Result<Self> {
        let mut cmd = Command::new(exe);
        cmd.arg("up")
            .env(dex_runtime::ipc::PREFIX_ENV, prefix)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null());
        die_with_parent(&mut cmd);
        let mut child = cmd.spawn().context("estop: start dexctl up")?;
        let (tx, rx) = mpsc::channel::<()>();
        if let Some(out) = child.stdout.take() {
            std::thread::spawn(move || {
                use std::io::BufRead;
                for line in std::io::BufReader::new(out).lines() {
                    let Ok(line) = line else { break };
                    if line.starts_with("dexctl: watching") {
                        let _ = tx.send(());
                    }
                }
            });
        }
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            if rx.recv_timeout(Duration::from_millis(50)).is_ok() {
                return Ok(Self { child });
            }
            if let Ok(Some(status)) = child.try_wait() {
                bail!(
                    "estop --via sigint: dexctl up on prefix {prefix:?} ended during its start ({status}); is a set running there already?"
                );
            }
            if Instant::now() >= deadline {
                stop_child(&mut child);
                bail!("estop --via sigint: dexctl up did not start the set within 30 s");
            }
        }
    }

    /// Waits for `dexctl up` to end (after the SIGINT), killing it after `within`.
    fn wait(&mut self, within: Duration) -> anyhow::Result<()> {
        let deadline = Instant::now() + within;
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        stop_child(&mut self.child);
        bail!("estop --via sigint: dexctl up did not end within {within:?} of SIGINT")
    }
}

impl Drop for Up {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            stop_child(&mut self.child);
        }
    }
}
