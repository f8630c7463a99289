//! `touch-can`: a TUIO bundle sent over UDP to a `dexctl teleop` mapper
//! (its send time, monotonic, taken just before `send_to`) → the first
//! POSITION_CMD on the bus that carries the finger target the mapper made
//! of it.
//!
//! The tool starts its own mapper — this executable as `dexctl teleop
//! --tuio 127.0.0.1:0 --json` on the set's prefix, so the port is one the
//! kernel chose and nothing else listens there, with the default numbers
//! but the control region at the fingertips' height (`height_max_m`
//! raised), so the targets start where the tips are — after it has put
//! the fingers straight and noted where the arm is (it brings the arm back
//! after, so every run starts the same), and reads its per-cycle JSON: each line names the newest fseq applied per TUIO source and the
//! commanded joints `q`. (A mapper the set runs itself, `[teleop]` in the
//! manifest, prints no JSON anyone could read, so it is not the one
//! driven; it idles with its clutch open and sends nothing meanwhile.)
//!
//! The probes come from a source of their own, one bundle every 10 ms as
//! a tracker sends them: the thumb is put down where its tip maps and held
//! still for a settling while, then each event slides it up the surface by
//! a small step, back and forth, so every event's touch differs from the
//! one before. (One finger: with the index down too, the IK's nullspace
//! motion turns the index into the middle finger within a second or two,
//! and the mapper then holds on that collision for good.) Each event is tagged by its fseq: the first mapper cycle
//! whose line shows that fseq applied is the one that made its target (the
//! thumb's four joints of that line's `q`, streamed to the hand by that
//! cycle), and the event's latency runs to the first POSITION_CMD for the
//! thumb on the bus (hw_emu's `emu/probe`) after the send that carries
//! to the wire's 1e-4 rad that target or one a later cycle made (hand_ctl
//! takes the newest command each servo cycle, so a tick cycle's target can
//! supersede the event's own before the servo reads it; every later target
//! is made with the event applied). Targets that read on the wire as the
//! one in force before the event are never taken as its.
//!
//! Unmatched events are lost, counted by cause: no mapper cycle applied the
//! frame, the cycle that did held (and said why), or no frame carried its
//! target within 300 ms. An event whose target is the same on the wire as
//! the target in force before it (the joints moved less than 1e-4 rad)
//! cannot be told apart on the bus; it is counted apart and not measured.
//!
//! How the frames reach the mapper is a [`Link`]: here UDP datagrams from a
//! socket of the tool's own; `web-can` ([`super::web_can`]) writes the
//! touch page's packets on a WebSocket of a `dexctl web` server instead,
//! and everything else — the mapper, the probes, the match, the losses —
//! is this module's.
//!
//! The same run gives the mapper loop's own period error at its 100 Hz
//! rate, from the lines' wake-up times (`woke_ns`) of consecutive tick
//! cycles (`tick`): `mapper-period` while it idles before the first touch
//! (no input, the clutch open). (While the events come, frames drive the
//! loop and their send times are spread on purpose, see [`phase_offset`],
//! so the intervals then say nothing of the mapper's timing.)

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::io::{BufRead, BufReader};
use std::net::{SocketAddr, UdpSocket};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use hand_ctl::protocol::RAD_PER_COUNT;
use kinematics::{ARM_JOINTS, JOINTS_PER_FINGER};
use shm_layout::emu::EmuProbeKind;
use shm_layout::monotonic_ns;

use shm_layout::hand::{HandCommand, HandCommandKind, Outcome};

use super::arm::Arm;
use super::figure::{Figure, RunClock};
use super::hand::{BusFrame, Hand, bus_frame};
use super::probes::ProbeLog;
use crate::teleop::builder::{SetArgs, cursor_bundle};

/// The heartbeat name of the mapper the tool starts.
const MAPPER_NAME: &str = "latency_teleop";
/// The TUIO source name of the probes.
const SOURCE: &str = "dexctl-latency@127.0.0.1";
/// A tracker's frame period.
pub(super) const FRAME_PERIOD: Duration = Duration::from_millis(10);
/// Frames with the thumb down and still before the first event.
const SETTLE_FRAMES: i32 = 150;
/// Session id of the thumb's touch; the index's (`--fingers 2`) is the next.
pub(super) const THUMB_SESSION: i32 = 1;
/// With two fingers, the settling frames that show the thumb alone before
/// the index goes down too (registration names fingers in the order they
/// are placed).
const THUMB_ALONE_FRAMES: i32 = 20;
/// Most fingers this path puts down: thumb and index.
pub(super) const MAX_FINGERS: u8 = 2;
/// The thumb slides by this per event (0.4 mm up the default region's
/// 0.2 m) ...
const STEP: f32 = 0.002;
/// ... this many events one way, then as many back.
const SWEEP: u64 = 30;
/// The finger touched, whose frames are matched: the thumb.
const THUMB: usize = 0;
/// How long after its send an event's frame is looked for.
const MATCH_WINDOW: Duration = Duration::from_millis(300);
/// How long the mapper may take to listen (it loads the model, waits for
/// the devices' first states).
pub(super) const START_TIMEOUT: Duration = Duration::from_secs(20);

/// What the tool keeps of one mapper cycle's JSON line.
#[derive(Debug, Clone)]
struct CycleLine {
    /// When the loop woke for it (monotonic ns), and whether its tick was due.
    woke_ns: u64,
    tick: bool,
    /// Whether the commanded configuration changed (and was streamed).
    moved: bool,
    /// Why it held, if it did.
    hold: Option<String>,
    /// The probes' source's current fseq.
    fseq: Option<i32>,
    /// The thumb's commanded joints, rad.
    finger_q: [f64; JOINTS_PER_FINGER],
    /// When it published its `hand/command` stream request (monotonic ns).
    hand_sent_ns: Option<u64>,
}

impl CycleLine {
    /// The line's fields, with the fseq of TUIO source `source`.
    fn parse(line: &str, source: &str) -> Option<Self> {
        let v: serde_json::Value = serde_json::from_str(line).ok()?;
        let fseq = v["tuio"]["sources"]
            .as_array()?
            .iter()
            .find(|s| s["name"] == source)
            .and_then(|s| s["fseq"].as_i64())
            .and_then(|f| i32::try_from(f).ok());
        let q = v["q"].as_array()?;
        let at = ARM_JOINTS + THUMB * JOINTS_PER_FINGER;
        let mut finger_q = [0.0; JOINTS_PER_FINGER];
        for (j, slot) in finger_q.iter_mut().enumerate() {
            *slot = q.get(at + j)?.as_f64()?;
        }
        Some(Self {
            woke_ns: v["woke_ns"].as_u64()?,
            tick: v["tick"].as_bool()?,
            moved: v["moved"].as_bool()?,
            hold: v["hold"].as_str().map(str::to_string),
            fseq,
            finger_q,
            hand_sent_ns: v["hand_sent_ns"].as_u64(),
        })
    }
}

/// The mapper this path drives: a `dexctl teleop --json` child.
struct MapperProc {
    /// The path it serves, for messages.
    name: &'static str,
    child: Child,
    addr: SocketAddr,
    lines: Arc<Mutex<Vec<CycleLine>>>,
    /// Its first JSON line, whole.
    first: Arc<Mutex<Option<serde_json::Value>>>,
    stderr: Arc<Mutex<VecDeque<String>>>,
}

/// Lines of the mapper's stderr kept for error messages.
const STDERR_TAIL: usize = 12;

impl MapperProc {
    /// Starts the mapper on `prefix` with the `[teleop]` table of manifest
    /// `config` and waits until it listens and cycles.
    fn start(prefix: &str, config: &std::path::Path, spec: &PathSpec) -> anyhow::Result<Self> {
        let name = spec.name;
        let source = spec.source;
        let exe = std::env::current_exe()
            .with_context(|| format!("{name}: find the dexctl executable"))?;
        let mut cmd = Command::new(&exe);
        // A name of its own: the set may run its own mapper (`teleop`).
        cmd.args([
            "teleop",
            "--name",
            MAPPER_NAME,
            "--tuio",
            "127.0.0.1:0",
            "--json",
            "--config",
        ])
        .arg(config)
        .env(dex_runtime::ipc::PREFIX_ENV, prefix)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
        die_with_parent(&mut cmd);
        let mut child = cmd
            .spawn()
            .with_context(|| format!("{name}: start {} teleop", exe.display()))?;
        let lines = Arc::new(Mutex::new(Vec::with_capacity(1 << 15)));
        let first = Arc::new(Mutex::new(None));
        let stderr = Arc::new(Mutex::new(VecDeque::new()));
        let (addr_tx, addr_rx) = mpsc::channel::<SocketAddr>();
        if let Some(out) = child.stdout.take() {
            let (lines, first) = (lines.clone(), first.clone());
            std::thread::spawn(move || {
                for line in BufReader::new(out).lines() {
                    let Ok(line) = line else { break };
                    if let Ok(mut f) = first.lock()
                        && f.is_none()
                    {
                        *f = serde_json::from_str(&line).ok();
                    }
                    if let (Some(c), Ok(mut l)) = (CycleLine::parse(&line, source), lines.lock()) {
                        l.push(c);
                    }
                }
            });
        }
        if let Some(err) = child.stderr.take() {
            let tail = stderr.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(err).lines() {
                    let Ok(line) = line else { break };
                    if let Some(a) = listening_on(&line) {
                        let _ = addr_tx.send(a);
                    }
                    if let Ok(mut t) = tail.lock() {
                        if t.len() == STDERR_TAIL {
                            t.pop_front();
                        }
                        t.push_back(line);
                    }
                }
            });
        }
        let mut m = Self {
            name,
            child,
            addr: SocketAddr::from(([127, 0, 0, 1], 0)),
            lines,
            first,
            stderr,
        };
        let deadline = Instant::now() + START_TIMEOUT;
        let addr = {
            let stderr = m.stderr.clone();
            let tail = || {
                stderr
                    .lock()
                    .map(|t| t.iter().cloned().collect::<Vec<_>>().join("\n"))
                    .unwrap_or_default()
            };
            let what = format!("{name}: dexctl teleop");
            wait_for_address(
                &mut m.child,
                &addr_rx,
                deadline,
                &what,
                ["listened", "listen"],
                &tail,
            )?
        };
        m.addr = addr;
        while m.lines().is_empty() {
            if Instant::now() > deadline {
                bail!(
                    "{name}: dexctl teleop listens on {addr} but runs no cycle:\n{}",
                    m.stderr_tail()
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        Ok(m)
    }

    fn lines(&self) -> Vec<CycleLine> {
        self.lines.lock().map(|l| l.clone()).unwrap_or_default()
    }

    /// The newest fseq of the probes' source any cycle showed.
    fn newest_fseq(&self) -> Option<i32> {
        self.lines
            .lock()
            .ok()
            .and_then(|l| l.iter().rev().find_map(|c| c.fseq))
    }

    /// Where the default control region maps the start configuration's
    /// tip of finger `f` (normalized surface x right, y down), from the
    /// first line's `tips_m` and `origin_xy_m`.
    fn tip_on_surface(&self, f: usize) -> anyhow::Result<[f32; 2]> {
        let first = self.first.lock().ok().and_then(|f| f.clone());
        let name = self.name;
        let first =
            first.with_context(|| format!("{name}: the mapper's first line is not JSON"))?;
        let num = |v: &serde_json::Value| {
            v.as_f64()
                .with_context(|| format!("{name}: the mapper's first line lacks a number: {first}"))
        };
        let origin = [
            num(&first["origin_xy_m"][0])?,
            num(&first["origin_xy_m"][1])?,
        ];
        let t = [num(&first["tips_m"][f][0])?, num(&first["tips_m"][f][1])?];
        Ok(surface_of(t, origin))
    }

    fn stderr_tail(&self) -> String {
        self.stderr
            .lock()
            .map(|t| t.iter().cloned().collect::<Vec<_>>().join("\n"))
            .unwrap_or_default()
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }
}

impl Drop for MapperProc {
    /// SIGTERM (the mapper holds and exits), SIGKILL after 3 s.
    fn drop(&mut self) {
        stop_child(&mut self.child);
    }
}

/// Makes the child `cmd` starts end when this tool dies, so none outlives
/// a killed run.
pub(super) fn die_with_parent(cmd: &mut Command) {
    // SAFETY: prctl is async-signal-safe; it only asks the kernel to
    // send the child SIGTERM when its parent thread exits.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
}

/// Ends a child this tool started: SIGTERM, SIGKILL after 3 s.
/// Waits for the address a child this tool started sends on `rx` once it
/// listens; fails, with `tail` (its last stderr lines), if it exits first
/// or `deadline` passes. `what` names it (`touch-can: dexctl teleop`),
/// `verbs` says what it does, past and infinitive (`listened`, `listen`).
pub(super) fn wait_for_address(
    child: &mut Child,
    rx: &mpsc::Receiver<SocketAddr>,
    deadline: Instant,
    what: &str,
    verbs: [&str; 2],
    tail: &dyn Fn() -> String,
) -> anyhow::Result<SocketAddr> {
    loop {
        if let Ok(a) = rx.recv_timeout(Duration::from_millis(50)) {
            return Ok(a);
        }
        if let Ok(Some(status)) = child.try_wait() {
            bail!(
                "{what} exited ({status}) before it {}:\n{}",
                verbs[0],
                tail()
            );
        }
        if Instant::now() > deadline {
            bail!(
                "{what} did not {} within {} s:\n{}",
                verbs[1],
                START_TIMEOUT.as_secs(),
                tail()
            );
        }
    }
}

pub(super) fn stop_child(child: &mut Child) {
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
    let deadline = Instant::now() + Duration::from_secs(3);
    while Instant::now() < deadline {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// Where base_link point `xy` (m) lies on the surface (normalized, x right,
/// y down) in the default control region centred on `origin` (yaw 0: up
/// is base +x, right is base −y; `teleop::mapping`).
fn surface_of(xy: [f64; 2], origin: [f64; 2]) -> [f32; 2] {
    let size = crate::teleop::config::TeleopConfig::default().region_size_m;
    [
        (0.5 - (xy[1] - origin[1]) / size[0]) as f32,
        (0.5 - (xy[0] - origin[0]) / size[1]) as f32,
    ]
}

/// The address in the mapper's "dexctl teleop: TUIO on ADDR (…)" line.
fn listening_on(line: &str) -> Option<SocketAddr> {
    line.strip_prefix("dexctl teleop: TUIO on ")?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// The thumb's surface position at event `k` from `start`: up the surface
/// (base +x) and back in a triangle wave of [`SWEEP`] steps each way,
/// never the same for two consecutive events.
fn touch_at(start: [f32; 2], k: u64) -> [f32; 2] {
    let p = (k + 1) % (2 * SWEEP);
    let steps = if p <= SWEEP { p } else { 2 * SWEEP - p };
    [start[0], start[1] - STEP * steps as f32]
}

/// The span the events' send times are spread over within their frame
/// period: one servo cycle at the default 250 Hz.
const PHASE_SWEEP: Duration = Duration::from_millis(4);

/// Event `k`'s offset from its place on the frame grid: PHASE_SWEEP times
/// the fractional part of k·φ (golden ratio), a sequence that covers the
/// sweep evenly for any number of events.
fn phase_offset(k: u64) -> Duration {
    const INV_PHI: f64 = 0.618_033_988_749_894_9;
    PHASE_SWEEP.mul_f64((k as f64 * INV_PHI).fract())
}

/// One probe frame: the thumb at `at`, and the index still at `index`
/// when it is down.
fn frame(fseq: i32, at: [f32; 2], index: Option<[f32; 2]>) -> Vec<u8> {
    let mut alive = vec![THUMB_SESSION];
    let mut sets = vec![SetArgs::at(THUMB_SESSION, at[0], at[1])];
    if let Some([x, y]) = index {
        alive.push(THUMB_SESSION + 1);
        sets.push(SetArgs::at(THUMB_SESSION + 1, x, y));
    }
    cursor_bundle(Some(SOURCE), &alive, &sets, fseq)
}

/// The same target on the wire (every joint the same count).
fn same_on_wire(a: &[f64; JOINTS_PER_FINGER], b: &[f64; JOINTS_PER_FINGER]) -> bool {
    a.iter()
        .zip(b)
        .all(|(x, y)| (x / RAD_PER_COUNT).round() == (y / RAD_PER_COUNT).round())
}

/// A frame carries target `q` (to the wire's resolution).
fn carries(frame: &[f64; JOINTS_PER_FINGER], q: &[f64; JOINTS_PER_FINGER]) -> bool {
    frame
        .iter()
        .zip(q)
        .all(|(a, b)| (a - b).abs() < 0.6 * RAD_PER_COUNT)
}

/// What a `touch-can` run found besides the latencies.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub(super) struct TouchTally {
    /// Events sent.
    pub events: u64,
    /// Lost: no mapper cycle showed the event's frame applied.
    pub not_applied: u64,
    /// Lost: the cycle that applied it held (did not move the robot).
    pub held: u64,
    /// ... per reason the mapper gave.
    pub held_why: BTreeMap<String, u64>,
    /// Lost: no frame carried its target within the window.
    pub no_frame: u64,
    /// Not measured: its target was the same on the wire as the one before.
    pub indistinct: u64,
}

impl TouchTally {
    fn lost(&self) -> u64 {
        self.not_applied + self.held + self.no_frame
    }
}

/// Where a measured event's time went: sent → the mapper woke with it
/// (`udp`), → its cycle published the `hand/command` request (`mapper`),
/// → the SYNC on the bus of the servo cycle that sent the frame (`wait`,
/// from the publish of the target the frame carries — the event's cycle's,
/// or a later one's, so the parts need not add up to the total when a later
/// cycle's target went first; 0 when the request came after that SYNC but
/// before the servo read it) → the frame on the bus (`cycle`: the servo's
/// gather and compute, and the device's receipt).
struct Parts {
    udp: Figure,
    mapper: Figure,
    wait: Figure,
    cycle: Figure,
}

impl Parts {
    fn new() -> Self {
        Self {
            udp: Figure::new(
                "touch-udp",
                "touch-can's first part: bundle sent → the mapper's loop woke with it",
            ),
            mapper: Figure::new(
                "touch-mapper",
                "touch-can's second part: the mapper woke → its hand/command stream request published",
            ),
            wait: Figure::new(
                "touch-wait",
                "touch-can's third part: hand/command published → SYNC on the bus of the servo cycle that sent it",
            ),
            cycle: Figure::new(
                "touch-cycle",
                "touch-can's fourth part: that SYNC on the bus → the POSITION_CMD carrying the target on the bus",
            ),
        }
    }

    fn into_vec(self) -> Vec<Figure> {
        vec![self.udp, self.mapper, self.wait, self.cycle]
    }
}

/// Matches events (fseq, send time ns) with the mapper's cycle lines and
/// the thumb's POSITION_CMDs on the bus ((time ns, targets), time order)
/// into `fig`, and their parts into `parts` (`syncs`: the SYNCs' times on
/// the bus, in order). Pure, so it is tested without a set.
fn match_events(
    events: &[(i32, u64)],
    lines: &[CycleLine],
    thumb_frames: &[(u64, [f64; JOINTS_PER_FINGER])],
    syncs: &[u64],
    clock: &RunClock,
    fig: &mut Figure,
    parts: &mut Parts,
) -> TouchTally {
    let mut tally = TouchTally {
        events: events.len() as u64,
        ..TouchTally::default()
    };
    // The first line showing each fseq, and the target in force before each line.
    let mut first_line: HashMap<i32, usize> = HashMap::new();
    let mut before: Vec<Option<[f64; JOINTS_PER_FINGER]>> = Vec::with_capacity(lines.len());
    let mut in_force = None;
    for (i, l) in lines.iter().enumerate() {
        if let Some(f) = l.fseq {
            first_line.entry(f).or_insert(i);
        }
        before.push(in_force);
        if l.moved {
            in_force = Some(l.finger_q);
        }
    }
    let window = MATCH_WINDOW.as_nanos() as u64;
    for &(fseq, sent) in events {
        let Some(&i) = first_line.get(&fseq) else {
            tally.not_applied += 1;
            continue;
        };
        let line = &lines[i];
        if !line.moved {
            tally.held += 1;
            let why = line.hold.clone().unwrap_or_else(|| "no step".into());
            *tally.held_why.entry(why).or_default() += 1;
            continue;
        }
        let old = before[i];
        if old.is_some_and(|b| same_on_wire(&b, &line.finger_q)) {
            tally.indistinct += 1;
            continue;
        }
        // The targets made with the event applied: its cycle's and the later
        // ones' (hand_ctl takes the newest command each servo cycle, so a
        // later cycle's may be the first to reach the bus), each from when
        // its cycle woke, leaving out any that reads on the wire as the
        // target in force before the event.
        let made: Vec<&CycleLine> = lines[i..]
            .iter()
            .filter(|l| l.moved)
            .take_while(|l| l.woke_ns <= sent + window)
            .filter(|l| !old.is_some_and(|b| same_on_wire(&b, &l.finger_q)))
            .collect();
        let from = thumb_frames.partition_point(|(t, _)| *t < sent);
        let hit = thumb_frames[from..]
            .iter()
            .take_while(|(t, _)| *t <= sent + window)
            .find_map(|(t, q)| {
                let m = made
                    .iter()
                    .find(|m| m.woke_ns <= *t && carries(q, &m.finger_q))?;
                Some((*t, *m))
            });
        match hit {
            Some((t, m)) => {
                let at = clock.at(sent);
                fig.record(t - sent, at);
                parts.udp.record(line.woke_ns.saturating_sub(sent), at);
                if let Some(p) = line.hand_sent_ns {
                    parts.mapper.record(p.saturating_sub(line.woke_ns), at);
                }
                let sync = syncs[..syncs.partition_point(|&s| s <= t)].last();
                if let Some(&sync) = sync {
                    if let Some(p) = m.hand_sent_ns {
                        parts.wait.record(sync.saturating_sub(p), at);
                    }
                    parts.cycle.record(t - sync, at);
                }
            }
            None => tally.no_frame += 1,
        }
    }
    fig.lost = tally.lost();
    tally
}

/// The mapper loop's period error: |interval between consecutive tick
/// cycles − `period`| (when the loop woke for each), over the runs of
/// consecutive lines that `keep` selects.
fn period_error(
    fig: &mut Figure,
    lines: &[CycleLine],
    keep: impl Fn(&CycleLine) -> bool,
    period: Duration,
    clock: &RunClock,
) {
    let period_ns = period.as_nanos() as u64;
    let mut prev: Option<u64> = None;
    for l in lines {
        if !keep(l) {
            prev = None;
            continue;
        }
        if !l.tick {
            continue;
        }
        if let Some(p) = prev {
            let d = l.woke_ns.saturating_sub(p);
            fig.record(d.abs_diff(period_ns), clock.at(l.woke_ns));
        }
        prev = Some(l.woke_ns);
    }
}

/// The mapper's period at its default rate (`teleop.rate_hz` = 100).
const MAPPER_PERIOD: Duration = Duration::from_millis(10);

/// Which path a run through a mapper measures.
#[derive(Debug, Clone, Copy)]
pub(super) struct PathSpec {
    /// The path's name (`touch-can`), its figure's too.
    pub name: &'static str,
    /// The TUIO source name of its probes.
    pub source: &'static str,
    /// The figure's description.
    pub description: &'static str,
}

/// `touch-can`'s.
const TOUCH_CAN: PathSpec = PathSpec {
    name: "touch-can",
    source: SOURCE,
    description: "TUIO bundle sent to dexctl teleop (UDP) → first POSITION_CMD on the bus carrying the thumb target the mapper made of it",
};

/// How the probes reach the mapper: the frames' layout and their way.
pub(super) trait Link {
    /// Waits until `t`, doing meanwhile what the sender does between frames.
    fn wait_until(&mut self, t: Instant) -> anyhow::Result<()>;
    /// Sends frame `fseq`, the thumb at `at` (`None`: every finger
    /// lifted) and the index at `index` when it is down; returns when it
    /// was written (monotonic ns, taken just before the write).
    fn send(
        &mut self,
        fseq: i32,
        at: Option<[f32; 2]>,
        index: Option<[f32; 2]>,
    ) -> anyhow::Result<u64>;
    /// How the frames went, for the run's note: how they were sent ("with
    /// TUIO bundles over UDP …"), and what else the link saw, if anything.
    fn describe(&mut self) -> (String, Option<String>);
}

/// `touch-can`'s link: a tracker's bundles as UDP datagrams.
struct UdpLink {
    tx: UdpSocket,
    to: SocketAddr,
}

impl Link for UdpLink {
    fn wait_until(&mut self, t: Instant) -> anyhow::Result<()> {
        std::thread::sleep(t.saturating_duration_since(Instant::now()));
        Ok(())
    }

    fn send(
        &mut self,
        fseq: i32,
        at: Option<[f32; 2]>,
        index: Option<[f32; 2]>,
    ) -> anyhow::Result<u64> {
        let datagram = match at {
            Some(at) => frame(fseq, at, index),
            None => cursor_bundle(Some(SOURCE), &[], &[], fseq),
        };
        let sent = monotonic_ns();
        self.tx
            .send_to(&datagram, self.to)
            .with_context(|| format!("touch-can: send to the mapper on {}", self.to))?;
        Ok(sent)
    }

    fn describe(&mut self) -> (String, Option<String>) {
        (
            format!("with TUIO bundles over UDP (source {SOURCE:?})"),
            None,
        )
    }
}

/// `touch-can`: `count` events through a mapper this tool starts on the
/// set of `prefix`, after it idled (no input) for a tenth as many periods
/// (at least 100). Returns the touch-can figure, the mapper's idle period
/// error, the path's parts, and a line saying what was driven and how the
/// events ended.
pub(super) fn touch_can(
    prefix: &str,
    hand: &mut Hand,
    arm: &mut Arm,
    log: &ProbeLog,
    count: u64,
    fingers: u8,
    clock: &RunClock,
    tick: &dyn Fn(),
) -> anyhow::Result<(Vec<Figure>, String)> {
    if !(1..=MAX_FINGERS).contains(&fingers) {
        bail!("touch-can: --fingers {fingers}: 1 (the thumb) or 2 (thumb and index)");
    }
    let open = |to: SocketAddr| -> anyhow::Result<UdpLink> {
        let tx = UdpSocket::bind("127.0.0.1:0").context("touch-can: bind a UDP socket")?;
        Ok(UdpLink { tx, to })
    };
    through_mapper(
        &TOUCH_CAN, prefix, hand, arm, log, count, fingers, clock, tick, open,
    )
}

/// A path through a mapper this tool starts: `count` events, each frame
/// sent through the link `open` makes for the mapper's TUIO address, with
/// `fingers` down (the thumb slides; a second, the index, stays still).
/// Returns the path's figure, the mapper's idle period error, the parts of
/// the path, and the run's note.
#[allow(clippy::too_many_arguments)]
pub(super) fn through_mapper<L: Link>(
    spec: &PathSpec,
    prefix: &str,
    hand: &mut Hand,
    arm: &mut Arm,
    log: &ProbeLog,
    count: u64,
    fingers: u8,
    clock: &RunClock,
    tick: &dyn Fn(),
    open: impl FnOnce(SocketAddr) -> anyhow::Result<L>,
) -> anyhow::Result<(Vec<Figure>, String)> {
    let name = spec.name;
    // The same start every run: the arm where it is (kept, and brought
    // back after), the fingers straight.
    // A mapper that ended with the arm in the real-time path mode (its
    // last stream not stopped) would leave monitor commands unanswered.
    arm.leave_path_mode()?;
    arm.monitor("HERE latency_touch", Duration::from_secs(3))?;
    straighten(hand, name)?;
    let result = drive_mapper(spec, prefix, log, count, fingers, clock, tick, open);
    let back = arm
        .leave_path_mode()
        .and_then(|()| arm.monitor("DO MOVE latency_touch", Duration::from_secs(30)));
    let out = result?;
    back.with_context(|| format!("{name}: bring the arm back where it was"))?;
    Ok(out)
}

/// Every finger to 0 rad (straight) in 0.5 s.
fn straighten(hand: &mut Hand, name: &str) -> anyhow::Result<()> {
    let mut cmd = HandCommand::new(0, HandCommandKind::TrajectoryJoint);
    cmd.finger_mask = shm_layout::FingerMask::ALL.bits();
    cmd.duration_s = 0.5;
    let (_, _, outcome) = hand.run(cmd, Duration::from_secs(4), |_| {})?;
    match outcome {
        Some(o) if o == Outcome::Reached.as_u8() => Ok(()),
        o => bail!(
            "{name}: the fingers did not straighten (outcome {})",
            o.and_then(|o| Outcome::try_from(o).ok())
                .map_or("none in time", |o| o.name())
        ),
    }
}

/// The events through a mapper started for them, after it idled.
fn drive_mapper<L: Link>(
    spec: &PathSpec,
    prefix: &str,
    log: &ProbeLog,
    count: u64,
    fingers: u8,
    clock: &RunClock,
    tick: &dyn Fn(),
    open: impl FnOnce(SocketAddr) -> anyhow::Result<L>,
) -> anyhow::Result<(Vec<Figure>, String)> {
    let name = spec.name;
    // The mapper's numbers: the defaults, but the control region at the
    // fingertips' own height (the default keeps it at most 0.25 m above
    // the table, which would first pull every fingertip down).
    let config =
        std::env::temp_dir().join(format!("dexctl-latency-{name}-{}.toml", std::process::id()));
    std::fs::write(&config, "[teleop]\nheight_max_m = 2.0\n")
        .with_context(|| format!("{name}: write {}", config.display()))?;
    let mapper = MapperProc::start(prefix, &config, spec);
    let _ = std::fs::remove_file(&config);
    let mapper = mapper?;
    let start = mapper.tip_on_surface(THUMB)?;
    let index = if fingers > 1 {
        Some(mapper.tip_on_surface(THUMB + 1)?)
    } else {
        None
    };
    let mut link = open(mapper.addr)?;
    link.wait_until(Instant::now() + MAPPER_PERIOD * (count / 10).max(100) as u32)?;
    let mark = log.mark();
    let mut next = Instant::now();
    let mut fseq = 0i32;
    // Event k is sent PHASE_SWEEP·frac(k·φ) after its place on the 10 ms
    // grid: the servo's 4 ms cycle would otherwise meet the 10 ms frames
    // at two phases only, and the wait for the cycle would be sampled at
    // two points instead of over the whole period.
    let mut send = |link: &mut L, at: [f32; 2], k: Option<u64>| -> anyhow::Result<(i32, u64)> {
        link.wait_until(next + k.map_or(Duration::ZERO, phase_offset))?;
        next += FRAME_PERIOD;
        fseq += 1;
        let index = index.filter(|_| fseq > THUMB_ALONE_FRAMES);
        Ok((fseq, link.send(fseq, Some(at), index)?))
    };
    for _ in 0..SETTLE_FRAMES {
        send(&mut link, start, None)?;
    }
    let mut events = Vec::with_capacity(count as usize);
    for k in 0..count {
        events.push(send(&mut link, touch_at(start, k), Some(k))?);
        tick();
    }
    let last = fseq;
    // Let the last event's cycles and frames come, then lift the thumb (the
    // clutch opens, the mapper holds): a lift sent at once would hold the
    // hand before the servo took the last event's target.
    let deadline = Instant::now() + Duration::from_secs(5);
    while mapper.newest_fseq().is_none_or(|f| f < last) && Instant::now() < deadline {
        link.wait_until(Instant::now() + Duration::from_millis(10))?;
    }
    link.wait_until(Instant::now() + MATCH_WINDOW)?;
    link.send(last + 1, None, None)?;
    let lines = mapper.lines();
    let mut thumb_frames: Vec<(u64, [f64; JOINTS_PER_FINGER])> = log
        .kind_since(mark, EmuProbeKind::CanRx)
        .iter()
        .filter_map(|p| match bus_frame(p) {
            BusFrame::Position(g, t) if usize::from(g) == THUMB => Some((p.t_ns, t)),
            _ => None,
        })
        .collect();
    thumb_frames.sort_by_key(|f| f.0);
    let mut syncs: Vec<u64> = log
        .kind_since(mark, EmuProbeKind::CanRx)
        .iter()
        .filter(|p| matches!(bus_frame(p), BusFrame::Sync(_)))
        .map(|p| p.t_ns)
        .collect();
    syncs.sort_unstable();
    let mut fig = Figure::new(name, spec.description);
    let mut parts = Parts::new();
    let t = match_events(
        &events,
        &lines,
        &thumb_frames,
        &syncs,
        clock,
        &mut fig,
        &mut parts,
    );
    let mut idle = Figure::new(
        "mapper-period",
        "dexctl teleop loop, no input: |interval between tick cycles − 10 ms|",
    );
    period_error(
        &mut idle,
        &lines,
        |l| l.fseq.is_none(),
        MAPPER_PERIOD,
        clock,
    );
    let (how, seen) = link.describe();
    if lines.is_empty() || (t.events > 0 && t.not_applied == t.events) {
        bail!(
            "{name}: the mapper (pid {}, {}) applied none of the {} events sent {how}:\n{}",
            mapper.pid(),
            mapper.addr,
            t.events,
            mapper.stderr_tail()
        );
    }
    let why: Vec<String> = t
        .held_why
        .iter()
        .map(|(w, n)| format!("{n}× {w}"))
        .collect();
    let note = format!(
        "{name}: drove a dexctl teleop mapper this tool started (pid {}, TUIO on {}) {how}, a bundle every {} ms (each event spread over a {} ms servo cycle), {}; {} events, lost {} (not applied {}, held {}{}, no frame within {} ms {}); {} not distinguishable on the wire from the target before them (not measured){}",
        mapper.pid(),
        mapper.addr,
        FRAME_PERIOD.as_millis(),
        PHASE_SWEEP.as_millis(),
        if fingers > 1 {
            "thumb sliding, index down and still"
        } else {
            "the thumb alone"
        },
        t.events,
        t.lost(),
        t.not_applied,
        t.held,
        if why.is_empty() {
            String::new()
        } else {
            format!(": {}", why.join(", "))
        },
        MATCH_WINDOW.as_millis(),
        t.no_frame,
        t.indistinct,
        seen.map_or(String::new(), |s| format!("; {s}")),
    );
    drop(link);
    drop(mapper);
    let mut figs = vec![fig, idle];
    figs.extend(parts.into_vec());
    Ok((figs, note))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn consecutive_events_always_move_the_thumb() {
        let start = [0.46, 0.61];
        for k in 0..500 {
            assert_ne!(touch_at(start, k), touch_at(start, k + 1), "event {k}");
            let [x, y] = touch_at(start, k);
            assert_eq!(x, start[0]);
            assert!((start[1] - STEP * SWEEP as f32..=start[1]).contains(&y));
        }
    }

    #[test]
    fn the_region_centre_is_the_surface_centre_and_up_is_base_x() {
        let o = [0.5, -0.1];
        assert_eq!(surface_of(o, o), [0.5, 0.5]);
        // 2 cm along base +x is a tenth of the region's 0.2 m up (y down).
        let [x, y] = surface_of([0.52, -0.1], o);
        assert!((x - 0.5).abs() < 1e-6 && (y - 0.4).abs() < 1e-6, "{x} {y}");
        // 3 cm along base −y is a tenth of its 0.3 m to the right.
        let [x, y] = surface_of([0.5, -0.13], o);
        assert!((x - 0.6).abs() < 1e-6 && (y - 0.5).abs() < 1e-6, "{x} {y}");
    }

    #[test]
    fn the_address_is_read_from_the_mappers_first_line() {
        assert_eq!(
            listening_on("dexctl teleop: TUIO on 127.0.0.1:40123 (100 Hz); place the thumb first"),
            Some("127.0.0.1:40123".parse().unwrap())
        );
        assert_eq!(listening_on("something else"), None);
    }

    #[test]
    fn a_cycle_line_gives_the_sources_fseq_and_the_thumb_joints() {
        let mut q = vec![0.0; 22];
        q[ARM_JOINTS..ARM_JOINTS + JOINTS_PER_FINGER].copy_from_slice(&[0.5, 0.6, 0.7, 0.8]);
        let v = serde_json::json!({
            "woke_ns": 7,
            "tick": false,
            "moved": true,
            "q": q,
            "tuio": {"sources": [{"name": "", "fseq": null}, {"name": SOURCE, "fseq": 42}]},
        });
        let c = CycleLine::parse(&v.to_string(), SOURCE).expect("parsed");
        assert!(c.moved);
        assert_eq!(c.fseq, Some(42));
        assert_eq!(c.finger_q, [0.5, 0.6, 0.7, 0.8]);
    }

    #[test]
    fn the_events_are_spread_evenly_over_a_servo_cycle() {
        let n = 10_000u64;
        let mut bins = [0u32; 8];
        for k in 0..n {
            let o = phase_offset(k);
            assert!(o < PHASE_SWEEP, "{o:?}");
            bins[(o.as_secs_f64() / PHASE_SWEEP.as_secs_f64() * 8.0) as usize] += 1;
        }
        for b in bins {
            assert!(
                (b as f64 - n as f64 / 8.0).abs() < 0.01 * n as f64,
                "{bins:?}"
            );
        }
    }

    #[test]
    fn the_period_error_is_taken_between_consecutive_cycles_of_a_phase() {
        let at = |ms: f64, tick: bool, fseq: Option<i32>| CycleLine {
            woke_ns: (ms * 1e6) as u64,
            tick,
            moved: false,
            hold: None,
            fseq,
            finger_q: [0.0; 4],
            hand_sent_ns: None,
        };
        let lines = [
            at(0.0, true, None),
            at(10.2, true, None),
            // A frame's cycle between two ticks is not a tick.
            at(15.0, false, None),
            at(19.9, true, None),
            at(30.0, true, Some(1)),
            at(41.0, false, Some(2)),
            at(50.5, false, Some(3)),
        ];
        let clock = RunClock { start_ns: 0 };
        let mut idle = Figure::new("idle", "test");
        period_error(
            &mut idle,
            &lines,
            |l| l.fseq.is_none(),
            MAPPER_PERIOD,
            &clock,
        );
        assert_eq!(idle.samples(), 2);
        assert!((idle.max_us() - 300.0).abs() < 1.0, "{}", idle.max_us());
    }

    #[test]
    fn events_match_the_first_frame_carrying_a_target_made_after_them() {
        let clock = RunClock { start_ns: 0 };
        let line = |woke_ns: u64, moved: bool, fseq: i32, q0: f64| CycleLine {
            woke_ns,
            tick: false,
            moved,
            hold: (!moved).then(|| "collision: a–b".to_string()),
            fseq: Some(fseq),
            finger_q: [q0, 0.1, 0.2, 0.3],
            hand_sent_ns: moved.then_some(woke_ns + 100),
        };
        let lines = [
            line(500, true, 1, 0.10),
            // A tick cycle after event 1.
            line(5_500, true, 1, 0.11),
            line(10_500, true, 2, 0.12),
            // Event 3 held.
            line(20_500, false, 3, 0.12),
            // Event 4's target is event 2's on the wire.
            line(30_500, true, 4, 0.12 + 0.2 * RAD_PER_COUNT),
            // Event 5's own target is superseded before the servo reads
            // it: the tick cycle's, made after it, is the first on the bus.
            line(40_500, true, 5, 0.14),
            line(41_000, true, 5, 0.15),
            // Event 6's target never reaches the bus.
            line(50_500, true, 6, 0.17),
        ];
        let f = |t: u64, q0: f64| (t, [q0, 0.1, 0.2, 0.3]);
        let frames = [
            f(1_000, 0.10),
            f(5_000, 0.10),
            f(9_000, 0.11),
            // Event 2 sent at 10_000: the old target first, then its own.
            f(13_000, 0.11),
            f(17_000, 0.12),
            f(43_000, 0.12),
            f(45_000, 0.15),
            // A target of before event 6, not its own.
            f(52_000, 0.15),
        ];
        let events = [
            (1, 0),
            (2, 10_000),
            (3, 20_000),
            (4, 30_000),
            (5, 40_000),
            (6, 50_000),
            (7, 60_000),
        ];
        let mut fig = Figure::new("touch-can", "test");
        let mut parts = Parts::new();
        // SYNCs on the bus, each 1 µs before the frames at 5, 17 and 45 µs.
        let syncs = [4_000, 16_000, 44_000];
        let t = match_events(
            &events, &lines, &frames, &syncs, &clock, &mut fig, &mut parts,
        );
        assert_eq!(
            t,
            TouchTally {
                events: 7,
                not_applied: 1,
                held: 1,
                held_why: [("collision: a–b".to_string(), 1)].into(),
                no_frame: 1,
                indistinct: 1,
            }
        );
        assert_eq!(fig.samples(), 3);
        assert_eq!(fig.lost, 3);
        // Event 1 → the frame at 1 µs; event 2 → 7 µs (not the stale one
        // at 3 µs); event 5 → 5 µs (the tick cycle's target).
        assert!((fig.quantile_us(0.0) - 1.0).abs() < 0.01);
        assert!((fig.quantile_us(0.5) - 5.0).abs() < 0.01);
        assert!((fig.max_us() - 7.0).abs() < 0.01);
        // The parts: each event's cycle woke 0.5 µs after the send and
        // published 0.1 µs later; event 5's frame carries the tick cycle's
        // target, published at 41.1 µs, so its servo part is 3.9 µs.
        assert_eq!(parts.udp.samples(), 3);
        assert!((parts.udp.max_us() - 0.5).abs() < 0.01);
        assert!((parts.mapper.max_us() - 0.1).abs() < 0.01);
        // Event 1's frame at 1 µs comes before any SYNC: no wait, no cycle.
        // Event 2: published at 10.6, SYNC at 16, frame at 17 µs; event 5:
        // published at 41.1, SYNC at 44, frame at 45 µs.
        assert_eq!(parts.wait.samples(), 2);
        assert!((parts.wait.quantile_us(0.0) - 2.9).abs() < 0.01);
        assert!((parts.wait.max_us() - 5.4).abs() < 0.01);
        assert_eq!(parts.cycle.samples(), 2);
        assert!((parts.cycle.max_us() - 1.0).abs() < 0.01);
    }
}
