//! The bridge process: `arm/command` requests become VAL-II dialogue or
//! real-time path corrections; `arm/state` is published at a steady rate
//! with the wrist pose and joints (from `WHERE` polling when idle, from the
//! status packets in path mode), motion and link health, the bridge's start
//! epoch, and the outcome of every request that ends, in a ring of recent
//! outcomes (an `ABORT` ends the program it stops and itself at once: both
//! are there).
//!
//! One loop, never blocked for more than a few milliseconds: commands queue
//! and run one at a time; `ABORT` and the e-stop preempt at once (ABORT
//! interjected into a running program, or the path mode left). A link that
//! fails is dropped and reopened every 0.5 s; while it is down, requests fail
//! with "link down" rather than waiting.
//!
//! On every connection the bridge sends `ABORT` (after `0x04`, which leaves a
//! path mode) before anything else, unless it knows the controller idle: it
//! left it idle itself on the link before. So a bridge that was killed and
//! restarted stops whatever its predecessor started, and a latched e-stop
//! is enforced at once however it was latched while the bridge was gone.
//! At start that ABORT is the process's very first act ([`early_abort`]),
//! before its shared memory and ports, and it is recorded in `recent`
//! ([`CONNECT_ABORT_MESSAGE`]). A latch of the e-stop sends ABORT too,
//! whatever the bridge believes runs; the loop polls the latch every
//! millisecond at least.
//!
//! Streaming: `stream_start` enters the real-time path mode (and ends
//! `done` at once); each `stream_increment` is the pose change of the next
//! 28 ms cycle (newest wins; a cycle without one gets zero, so a stream
//! that stops sending stops the arm). `stream_stop` and a second
//! `stream_start` act at once, not through the queue (which waits while
//! the path mode runs): the stop leaves the mode, the arm holds, and the
//! stop ends `done` with the final pose; the second start is answered
//! `done`, naming the stream that goes on. ABORT and the e-stop leave the
//! mode too, failing the stream start's id. In the path mode the joints in
//! `arm/state` are solved from the status packets' poses.
//!
//! Text for the controller (raw lines, program and location names) must be
//! printable ASCII, move-until-touch fields sane, and stream increments
//! finite and within one cycle's reach ([`check_increment`]): checked on
//! receipt, refused with the reason.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use dex_runtime::ipc::{Ipc, IpcService};
use dex_runtime::runner::{Flow, Lifecycle, RunContext};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use shm_layout::arm::{
    ARM_REPLY_MAX_PARTS, ARM_REPLY_PART_BYTES, ArmCommand, ArmCommandKind, ArmOutcome, ArmReply,
    ArmRequestOutcome, ArmState, TouchSense,
};
use shm_layout::hand::HandState;
use shm_layout::health::ProcessState;
use shm_layout::tactile::TactileScan;
use shm_layout::{FixedText, monotonic_ns, services};

use crate::alter::AlterSession;
use crate::link::{Link, SerialLink};
use crate::protocol::{LEAVE, WhereReply};
use crate::puma560;
use crate::touch::{DEFAULT_DEPTH_M, TouchSpec, TouchWatch};
use crate::val2::{Val2, Val2Error};

/// A touch sense older than this stops a move until touch, ns.
const SENSE_STALE_NS: u64 = 250_000_000;

/// Most requests waiting behind the running one.
const QUEUE_LIMIT: usize = 32;

/// The bridge's tunables (from the command line).
#[derive(Debug, Clone)]
pub struct BridgeConfig {
    /// Serial device path.
    pub port: String,
    /// Line rate.
    pub baud: u32,
    /// `arm/state` rate, Hz.
    pub state_hz: f64,
    /// `WHERE` polling period when idle.
    pub where_period: Duration,
    /// Longest a motion or program may take.
    pub motion_timeout: Duration,
    /// Longest any other monitor command may take.
    pub command_timeout: Duration,
}

enum Active {
    Idle,
    /// A request in VAL-II dialogue.
    Monitor {
        id: u64,
        kind: ArmCommandKind,
        /// The line sent.
        line: String,
    },
    /// The bridge's own WHERE poll; `then` is a request's outcome, reported
    /// once the pose is fresh (so "done" always comes with the final pose).
    Where {
        then: Option<(u64, ArmOutcome, String)>,
    },
    /// Path mode: streaming increments (`id` of the StreamStart) or a touch.
    Alter {
        id: u64,
        session: Box<AlterSession>,
        touch: Option<TouchWatch>,
        floor_m: f64,
    },
}

struct Bridge {
    cfg: BridgeConfig,
    client: Option<Val2<SerialLink>>,
    next_connect: Instant,
    link_error: String,
    active: Active,
    queue: VecDeque<ArmCommand>,
    state: ArmState,
    abort_request: Option<u64>,
    next_where: Instant,
    estop: bool,
    hand: Option<HandState>,
    tactile: Option<TactileScan>,
    /// Publication times of the newest hand state and tactile scan, ns.
    hand_ns: u64,
    tactile_ns: u64,
    faults: u64,
    /// Kinds of the requests taken lately (newest last), for their outcomes.
    kinds: VecDeque<(u64, u8)>,
    /// Whether the controller is known idle: the bridge left it so itself
    /// on the last link (false at start: a predecessor may have left
    /// anything running).
    idle_known: bool,
    /// ABORTs sent on connection.
    connect_aborts: u64,
    /// Full output of raw monitor commands, to go out on `arm/reply`.
    replies: VecDeque<(u64, String)>,
    /// The link opened (and ABORT sent on) before anything else, for the
    /// first connection.
    early_link: Option<SerialLink>,
}

/// The message of the `recent` entry (request id 0, kind `abort`) that
/// records an ABORT the bridge sent on connecting; its `ended_ns` is when
/// the ABORT was written. A client that saw the bridge die reads from it
/// when the arm was stopped.
pub const CONNECT_ABORT_MESSAGE: &str = "ABORT sent on connecting";

/// What the bridge process starts with: its configuration, and the link
/// on which [`early_abort`] already sent ABORT, if it could.
#[derive(Debug)]
pub struct Launch {
    /// The bridge's tunables.
    pub cfg: BridgeConfig,
    /// The controller's link, ABORT sent, and when (monotonic ns).
    pub early_link: Option<(SerialLink, u64)>,
}

/// Leaves a path mode (`0x04`), ends whatever a predecessor left half typed
/// (CR), and ABORTs a program or motion (on an idle controller each is a
/// no-op).
fn send_connect_abort(link: &mut SerialLink) -> std::io::Result<()> {
    link.write_all(&[LEAVE, b'\r'])?;
    link.write_all(b"ABORT\r")
}

/// The bridge's first act, before its shared memory and ports: open the
/// controller's link and send ABORT. At start the bridge never knows the
/// controller idle (a predecessor that was killed may have left a program
/// or motion running), and whatever runs goes on until this ABORT, so it
/// goes before the slower set-up (the iceoryx2 node, the ports, the
/// prompt, STATUS, WHERE). `None` (said on stderr) when the port cannot be
/// opened now: the loop's connection sends it then.
pub fn early_abort(cfg: &BridgeConfig) -> Option<(SerialLink, u64)> {
    let opened = SerialLink::open(&cfg.port, cfg.baud).and_then(|mut l| {
        let at = monotonic_ns();
        send_connect_abort(&mut l)?;
        Ok((l, at))
    });
    match opened {
        Ok(l) => {
            eprintln!(
                "arm_bridge: sent ABORT on {} first thing: the controller's state is unknown at start",
                cfg.port
            );
            Some(l)
        }
        Err(e) => {
            eprintln!(
                "arm_bridge: could not send ABORT at start ({}: {e}); it goes when the link opens",
                cfg.port
            );
            None
        }
    }
}

/// Requests whose kind is remembered for their outcome: the queue, the
/// running one and some to spare.
const KINDS_KEPT: usize = QUEUE_LIMIT * 2;

/// The state before the first cycle, stamped with this instance's epoch.
fn empty_state() -> ArmState {
    ArmState {
        epoch: dex_runtime::process::start_epoch(),
        ..ArmState::EMPTY
    }
}

impl Bridge {
    fn new(cfg: BridgeConfig, early_link: Option<(SerialLink, u64)>) -> Self {
        let aborted_at = early_link.as_ref().map(|(_, at)| *at);
        let mut b = Self {
            early_link: early_link.map(|(l, _)| l),
            client: None,
            next_connect: Instant::now(),
            link_error: "not connected yet".into(),
            active: Active::Idle,
            queue: VecDeque::new(),
            state: empty_state(),
            abort_request: None,
            next_where: Instant::now(),
            estop: false,
            hand: None,
            tactile: None,
            hand_ns: 0,
            tactile_ns: 0,
            faults: 0,
            kinds: VecDeque::with_capacity(KINDS_KEPT),
            idle_known: false,
            connect_aborts: 0,
            replies: VecDeque::new(),
            cfg,
        };
        if let Some(at) = aborted_at {
            b.record_connect_abort(at);
        }
        b
    }

    /// Puts the ABORT sent on connecting at `at_ns` into `recent`
    /// (request id 0: no client's request; [`CONNECT_ABORT_MESSAGE`]).
    fn record_connect_abort(&mut self, at_ns: u64) {
        let mut done = ArmRequestOutcome::none();
        done.kind = ArmCommandKind::Abort.as_u8();
        done.outcome = ArmOutcome::Done.as_u8();
        done.ended_ns = at_ns;
        done.message.set(CONNECT_ABORT_MESSAGE);
        self.state.recent.push(done);
        self.connect_aborts += 1;
    }

    fn finish(&mut self, id: u64, outcome: ArmOutcome, message: &str) {
        if id == 0 {
            return;
        }
        self.state.last_request_id = id;
        self.state.outcome = outcome.as_u8();
        self.state.message.set(message);
        if matches!(outcome, ArmOutcome::Running | ArmOutcome::None) {
            return;
        }
        let kind = self
            .kinds
            .iter()
            .rev()
            .find(|(k, _)| *k == id)
            .map_or(ArmCommandKind::StreamIncrement.as_u8(), |(_, kind)| *kind);
        let mut done = ArmRequestOutcome::none();
        done.request_id = id;
        done.kind = kind;
        done.outcome = outcome.as_u8();
        done.ended_ns = monotonic_ns();
        if outcome == ArmOutcome::Touched {
            done.touch_height_m = self.state.touch_height_m;
        }
        done.message.set(message);
        self.state.recent.push(done);
    }

    fn apply_where(&mut self, w: &WhereReply) {
        let pose = w.location.to_pose();
        let t = pose.translation.vector;
        self.state.wrist_m = [t.x, t.y, t.z];
        self.state.wrist_oat_rad = w.location.oat_deg.map(f64::to_radians);
        self.state.joint_rad = w.joints_deg.map(f64::to_radians);
    }

    fn link_down(&mut self, why: &str) {
        // Only a link lost while nothing ran leaves the controller known idle.
        self.idle_known &= matches!(self.active, Active::Idle | Active::Where { .. });
        self.client = None;
        self.link_error = why.to_string();
        self.state.link_ok = 0;
        self.state.alter_mode = 0;
        self.state.moving = 0;
        self.state.program_running = 0;
        self.faults += 1;
        let active = std::mem::replace(&mut self.active, Active::Idle);
        match active {
            Active::Monitor { id, .. } | Active::Alter { id, .. } => {
                self.finish(id, ArmOutcome::Failed, &format!("serial link lost: {why}"));
            }
            Active::Where { .. } | Active::Idle => {}
        }
        self.next_connect = Instant::now() + Duration::from_millis(500);
    }

    fn connect(&mut self) {
        if Instant::now() < self.next_connect {
            return;
        }
        self.next_connect = Instant::now() + Duration::from_millis(500);
        // The link the process opened first thing has had its ABORT.
        let (link, aborted) = match self.early_link.take() {
            Some(l) => (l, true),
            None => match SerialLink::open(&self.cfg.port, self.cfg.baud) {
                Ok(l) => (l, false),
                Err(e) => {
                    self.link_error = format!("cannot open {}: {e}", self.cfg.port);
                    return;
                }
            },
        };
        let mut v = Val2::new(link, self.cfg.baud);
        if !aborted && (self.estop || !self.idle_known) {
            // Stop whatever runs before anything else: leave a path mode,
            // abort a program or motion (on an idle controller both are no-ops).
            let why = if self.estop {
                "the e-stop is latched"
            } else {
                "the controller's state is unknown (not left idle by this bridge)"
            };
            let at = monotonic_ns();
            if let Err(e) = send_connect_abort(v.link_mut()) {
                self.link_error = format!("{}: send ABORT: {e}", self.cfg.port);
                return;
            }
            self.record_connect_abort(at);
            eprintln!(
                "arm_bridge: connected to {}: sent ABORT because {why}",
                self.cfg.port
            );
        }
        let r = v.sync(Duration::from_millis(600)).and_then(|_| {
            let s = v.status()?;
            let w = v.where_now()?;
            Ok((s, w))
        });
        match r {
            Ok((s, w)) => {
                self.state.speed_percent = s.speed_percent;
                self.apply_where(&w);
                self.state.link_ok = 1;
                self.idle_known = true;
                self.link_error.clear();
                self.client = Some(v);
                self.next_where = Instant::now() + self.cfg.where_period;
            }
            Err(e) => self.link_error = format!("{}: {e}", self.cfg.port),
        }
    }

    fn command(&mut self, c: ArmCommand) {
        // (Increments stream at the path rate and end only when refused:
        // their kind is known without remembering it.)
        if c.kind != ArmCommandKind::StreamIncrement.as_u8() {
            if self.kinds.len() >= KINDS_KEPT {
                self.kinds.pop_front();
            }
            self.kinds.push_back((c.request_id, c.kind));
        }
        let Ok(kind) = ArmCommandKind::try_from(c.kind) else {
            self.finish(c.request_id, ArmOutcome::Failed, "unknown arm command kind");
            return;
        };
        if let Err(e) = check_request(kind, &c) {
            self.finish(c.request_id, ArmOutcome::Failed, &format!("refused: {e}"));
            return;
        }
        let raw_abort =
            kind == ArmCommandKind::Monitor && c.text.as_str().trim().eq_ignore_ascii_case("ABORT");
        match kind {
            ArmCommandKind::Abort => self.abort(c.request_id, "abort requested"),
            // A raw "ABORT" line preempts like the ABORT request, never queues.
            ArmCommandKind::Monitor if raw_abort => self.abort(c.request_id, "ABORT requested"),
            ArmCommandKind::StreamIncrement => {
                if let Active::Alter {
                    session,
                    touch: None,
                    ..
                } = &mut self.active
                {
                    let i = c.increment;
                    let a_rad = session
                        .last
                        .map_or(0.0, |p| p.location().oat_deg[1].to_radians());
                    if let Err(e) = check_turn(&i, a_rad) {
                        let m = format!("refused: {e}");
                        self.finish(c.request_id, ArmOutcome::Failed, &m);
                        return;
                    }
                    let mm_deg = [
                        i[0] * 1000.0,
                        i[1] * 1000.0,
                        i[2] * 1000.0,
                        i[3].to_degrees(),
                        i[4].to_degrees(),
                        i[5].to_degrees(),
                    ];
                    session.set_increment(mm_deg, false);
                } else {
                    self.finish(
                        c.request_id,
                        ArmOutcome::Failed,
                        "stream increment outside the real-time path mode (send stream_start first)",
                    );
                }
            }
            // The stream's own controls act on the path mode at once: the
            // queue is not served while it runs.
            ArmCommandKind::StreamStop if self.stream_id().is_some() => {
                self.stop_stream(c.request_id);
            }
            ArmCommandKind::StreamStart if let Some(running) = self.stream_id() => self.finish(
                c.request_id,
                ArmOutcome::Done,
                &format!(
                    "already streaming (the real-time path mode of request {running} goes on; send stream_stop to end it)"
                ),
            ),
            // Not streaming: a stop never waits in the queue (the queue is
            // not served while a stream runs, so a stop queued behind its
            // start would leave the arm in the path mode for good). It
            // cancels every stream start still waiting there instead.
            ArmCommandKind::StreamStop => self.cancel_queued_streams(c.request_id),
            _ if self.estop => self.finish(
                c.request_id,
                ArmOutcome::Failed,
                "e-stop latched: arm commands refused",
            ),
            _ if self.queue.len() >= QUEUE_LIMIT => {
                self.finish(c.request_id, ArmOutcome::Failed, "arm command queue full")
            }
            _ => self.queue.push_back(c),
        }
    }

    /// `stream_stop` `id` while no stream runs: the stream starts waiting
    /// in the queue are taken out (failed: cancelled) and the stop is done.
    fn cancel_queued_streams(&mut self, id: u64) {
        let start = ArmCommandKind::StreamStart.as_u8();
        let mut cancelled = Vec::new();
        self.queue.retain(|q| {
            let hit = q.kind == start;
            if hit {
                cancelled.push(q.request_id);
            }
            !hit
        });
        for &s in &cancelled {
            let m =
                format!("cancelled by stream_stop (request {id}) before the path mode was entered");
            self.finish(s, ArmOutcome::Failed, &m);
        }
        let m = match cancelled.as_slice() {
            [] => "not in the real-time path mode".to_string(),
            ids => format!(
                "not in the real-time path mode; cancelled the queued stream_start {}",
                ids.iter()
                    .map(u64::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
        self.finish(id, ArmOutcome::Done, &m);
    }

    /// The id of the stream start whose path mode runs (not a descent).
    fn stream_id(&self) -> Option<u64> {
        match &self.active {
            Active::Alter {
                id, touch: None, ..
            } => Some(*id),
            _ => None,
        }
    }

    /// `stream_stop` of the running stream: the path mode left at once
    /// (the arm holds where the last cycle put it); the request ends once a
    /// WHERE has the final pose and joints. Requests queued behind the
    /// stream run after it.
    fn stop_stream(&mut self, id: u64) {
        let Active::Alter {
            id: start, session, ..
        } = std::mem::replace(&mut self.active, Active::Idle)
        else {
            return;
        };
        self.state.alter_mode = 0;
        self.state.moving = 0;
        let Some(v) = self.client.as_mut() else {
            self.finish(
                id,
                ArmOutcome::Failed,
                "serial link down: no stream to stop",
            );
            return;
        };
        if let Err(e) = session.leave(v, Duration::from_millis(500)) {
            let m = format!("stream_stop: {e}");
            self.finish(id, ArmOutcome::Failed, &m);
            self.idle_known = false;
            self.link_down(&m);
            return;
        }
        let msg = format!("stream of request {start} stopped: path mode left, arm holds");
        match v.start("WHERE", Duration::from_millis(500)) {
            Ok(()) => {
                self.active = Active::Where {
                    then: Some((id, ArmOutcome::Done, msg)),
                }
            }
            Err(e) => {
                self.finish(id, ArmOutcome::Done, &msg);
                self.link_down(&e.to_string());
            }
        }
    }

    /// ABORT: the queue is dropped, a running program or motion stopped, the
    /// path mode left.
    fn abort(&mut self, id: u64, why: &str) {
        for c in std::mem::take(&mut self.queue) {
            self.finish(
                c.request_id,
                ArmOutcome::Failed,
                &format!("cancelled: {why}"),
            );
        }
        let Some(v) = self.client.as_mut() else {
            self.finish(id, ArmOutcome::Failed, "serial link down: nothing to abort");
            return;
        };
        match std::mem::replace(&mut self.active, Active::Idle) {
            Active::Alter {
                id: running,
                session,
                ..
            } => {
                let r = session.leave(v, Duration::from_millis(500));
                self.state.alter_mode = 0;
                self.state.moving = 0;
                self.finish(running, ArmOutcome::Failed, &format!("aborted: {why}"));
                match r {
                    Ok(()) => self.finish(id, ArmOutcome::Done, "path mode left, arm stopped"),
                    Err(e) => {
                        let m = e.to_string();
                        self.finish(id, ArmOutcome::Failed, &m);
                        self.idle_known = false;
                        self.link_down(&m);
                    }
                }
            }
            Active::Monitor {
                id: running,
                kind,
                line,
            } => {
                self.active = Active::Monitor {
                    id: running,
                    kind,
                    line,
                };
                if let Err(e) = v.abort() {
                    self.link_down(&e.to_string());
                    return;
                }
                self.abort_request = Some(id);
            }
            idle @ (Active::Where { .. } | Active::Idle) => {
                // A WHERE in flight goes on (the ABORT is written beside it
                // and its echo skipped): it stays the active dialogue until
                // its reply, so nothing else is started on the line before
                // (that was refused as "already running: WHERE" and took the
                // link down). With nothing on the line, ABORT goes as a
                // hidden request.
                self.active = idle;
                if let Err(e) = v.abort() {
                    self.link_down(&e.to_string());
                    return;
                }
                self.finish(id, ArmOutcome::Done, "ABORT sent (nothing was running)");
            }
        }
    }

    /// Starts the next queued request: a monitor line, or the path mode.
    fn start_next(&mut self) {
        let Some(c) = self.queue.pop_front() else {
            return;
        };
        let id = c.request_id;
        if self.client.is_none() {
            self.finish(
                id,
                ArmOutcome::Failed,
                &format!("serial link down: {}", self.link_error),
            );
            return;
        }
        let Ok(kind) = ArmCommandKind::try_from(c.kind) else {
            return;
        };
        let text = c.text.as_str().trim().to_string();
        let (line, timeout) = match kind {
            ArmCommandKind::Monitor => match self.monitor_line(id, text) {
                Some(line) => line,
                None => return,
            },
            ArmCommandKind::MoveTo => (format!("DO MOVE {text}"), self.cfg.motion_timeout),
            ArmCommandKind::Execute => (format!("EX {text}"), self.cfg.motion_timeout),
            ArmCommandKind::MoveUntilTouch | ArmCommandKind::StreamStart => {
                self.start_alter(id, kind, &c);
                return;
            }
            ArmCommandKind::StreamStop => {
                self.finish(id, ArmOutcome::Done, "not in the real-time path mode");
                return;
            }
            ArmCommandKind::Abort | ArmCommandKind::StreamIncrement => return,
        };
        self.start_monitor(id, kind, &c, line, timeout);
    }

    /// The line and time limit of raw monitor request `id`, or `None` (the
    /// request refused) for a raw ALTER, which would leave the bridge
    /// blind to the path mode it starts.
    fn monitor_line(&mut self, id: u64, text: String) -> Option<(String, Duration)> {
        let upper = text.to_ascii_uppercase();
        if upper.starts_with("ALTER") {
            self.finish(
                id,
                ArmOutcome::Failed,
                "use stream_start/stream_stop for the path mode, not a raw ALTER",
            );
            return None;
        }
        let long = ["EX", "EXECUTE", "DO"]
            .iter()
            .any(|w| upper.split_whitespace().next() == Some(w));
        let timeout = if long {
            self.cfg.motion_timeout
        } else {
            self.cfg.command_timeout
        };
        Some((text, timeout))
    }

    /// Sends monitor line `line` of request `id` and makes it the running one.
    fn start_monitor(
        &mut self,
        id: u64,
        kind: ArmCommandKind,
        c: &ArmCommand,
        line: String,
        timeout: Duration,
    ) {
        let Some(v) = self.client.as_mut() else {
            return;
        };
        match v.start(&line, timeout) {
            Ok(()) => {
                self.finish(id, ArmOutcome::Running, &line);
                if kind == ArmCommandKind::Execute {
                    self.state.program.set(c.text.as_str());
                    self.state.program_running = 1;
                }
                self.state.moving = u8::from(matches!(
                    kind,
                    ArmCommandKind::MoveTo | ArmCommandKind::Execute
                ));
                self.active = Active::Monitor { id, kind, line };
            }
            Err(e) => self.fail_request(id, e),
        }
    }

    /// Enters the path mode for request `id`: streaming (StreamStart) or a
    /// descent until touch (MoveUntilTouch).
    fn start_alter(&mut self, id: u64, kind: ArmCommandKind, c: &ArmCommand) {
        let touch = if kind == ArmCommandKind::MoveUntilTouch {
            match TouchSpec::from_command(c) {
                Ok(s) => Some(TouchWatch::new(s)),
                Err(e) => {
                    self.finish(id, ArmOutcome::Failed, &e);
                    return;
                }
            }
        } else {
            None
        };
        let Some(v) = self.client.as_mut() else {
            return;
        };
        match AlterSession::start(v, Duration::from_millis(500)) {
            Ok(session) => self.enter_alter(id, session, touch),
            Err(e) => self.fail_request(id, e),
        }
    }

    /// The path mode is on: a descent gets its increment and floor, the
    /// request its outcome so far (a stream start is done at once).
    fn enter_alter(&mut self, id: u64, mut session: AlterSession, touch: Option<TouchWatch>) {
        let z0 = session
            .last
            .map_or(f64::NAN, |p| p.location().pos_mm[2] / 1000.0);
        let floor_m = match &touch {
            Some(t) => {
                session.set_increment(t.spec().increment_mm(), true);
                if t.spec().floor_m.is_nan() {
                    z0 - DEFAULT_DEPTH_M
                } else {
                    t.spec().floor_m
                }
            }
            None => f64::NAN,
        };
        self.state.alter_mode = 1;
        self.state.moving = u8::from(touch.is_some());
        self.state.touch_height_m = f64::NAN;
        if touch.is_some() {
            self.finish(id, ArmOutcome::Running, "descending until touch");
        } else {
            self.finish(id, ArmOutcome::Running, "real-time path mode on");
            self.finish(id, ArmOutcome::Done, "real-time path mode on");
        }
        self.active = Active::Alter {
            id,
            session: Box::new(session),
            touch,
            floor_m,
        };
    }

    fn fail_request(&mut self, id: u64, e: Val2Error) {
        let m = e.to_string();
        self.finish(id, ArmOutcome::Failed, &m);
        if e.breaks_link() {
            self.link_down(&m);
        }
    }

    /// Advances whatever runs, for at most about `wait`.
    fn step(&mut self, wait: Duration) {
        if self.client.is_none() {
            // Link down: requests fail at once rather than wait.
            for c in std::mem::take(&mut self.queue) {
                let m = format!("serial link down: {}", self.link_error);
                self.finish(c.request_id, ArmOutcome::Failed, &m);
            }
            std::thread::sleep(wait);
            return;
        }
        match &self.active {
            Active::Idle => self.step_idle(wait),
            Active::Where { .. } => self.step_where(wait),
            Active::Monitor { .. } => {
                if let Some((id, outcome, msg)) = self.poll_monitor(wait) {
                    self.monitor_ended(id, outcome, msg);
                }
            }
            Active::Alter { .. } => self.step_alter(wait),
        }
    }

    /// Nothing runs: the next request, else a WHERE poll when due, else
    /// the line drained (which notices a dead port).
    fn step_idle(&mut self, wait: Duration) {
        if !self.queue.is_empty() {
            self.start_next();
            return;
        }
        let Some(v) = self.client.as_mut() else {
            return;
        };
        if Instant::now() >= self.next_where {
            match v.start("WHERE", Duration::from_millis(500)) {
                Ok(()) => self.active = Active::Where { then: None },
                Err(e) => self.link_down(&e.to_string()),
            }
        } else if let Err(e) = v.poll(wait) {
            self.link_down(&e.to_string());
        }
    }

    /// The bridge's WHERE: once answered, the pose is applied and the
    /// outcome waiting for it reported (and a pending ABORT's).
    fn step_where(&mut self, wait: Duration) {
        let Some(v) = self.client.as_mut() else {
            return;
        };
        let r = v.poll(wait);
        if matches!(r, Ok(None)) {
            return;
        }
        let then = match &mut self.active {
            Active::Where { then } => then.take(),
            _ => None,
        };
        self.active = Active::Idle;
        self.next_where = Instant::now() + self.cfg.where_period;
        match r {
            Ok(Some(reply)) => {
                if let Ok(w) = crate::protocol::parse_where(&reply.lines) {
                    self.apply_where(&w);
                }
            }
            Ok(None) => {}
            Err(e) => {
                if e.breaks_link() {
                    self.link_down(&e.to_string());
                }
            }
        }
        if let Some((id, outcome, msg)) = then {
            self.finish(id, outcome, &msg);
        }
        if let Some(a) = self.abort_request.take() {
            self.finish(a, ArmOutcome::Done, "aborted the running command");
        }
    }

    /// Polls the running monitor request: `Some` with its outcome once it
    /// ended, `None` while it runs (or when it broke the link, which is
    /// then handled).
    fn poll_monitor(&mut self, wait: Duration) -> Option<(u64, ArmOutcome, String)> {
        let (Some(v), Active::Monitor { id, kind, line }) = (self.client.as_mut(), &self.active)
        else {
            return None;
        };
        let (id, kind) = (*id, *kind);
        match v.poll(wait) {
            Ok(None) => None,
            Ok(Some(reply)) => {
                if kind == ArmCommandKind::Monitor {
                    // arm/state keeps the monitor speed true after a raw SPEED.
                    if let Some(sp) = speed_set_by(line) {
                        self.state.speed_percent = sp;
                    }
                    self.replies.push_back((id, reply.lines.join("\n")));
                }
                let msg = if reply.lines.is_empty() {
                    "done".to_string()
                } else {
                    reply.lines.join(" | ")
                };
                Some((id, ArmOutcome::Done, msg))
            }
            Err(e) => {
                let m = e.to_string();
                if e.breaks_link() {
                    self.finish(id, ArmOutcome::Failed, &m);
                    self.link_down(&m);
                    return None;
                }
                Some((id, ArmOutcome::Failed, m))
            }
        }
    }

    /// A monitor request ended: its outcome goes out with a fresh pose, so
    /// a WHERE first.
    fn monitor_ended(&mut self, id: u64, outcome: ArmOutcome, msg: String) {
        self.active = Active::Idle;
        self.state.moving = 0;
        self.state.program_running = 0;
        self.state.program.set("");
        let Some(v) = self.client.as_mut() else {
            return;
        };
        match v.start("WHERE", Duration::from_millis(500)) {
            Ok(()) => {
                self.active = Active::Where {
                    then: Some((id, outcome, msg)),
                }
            }
            Err(e) => {
                self.finish(id, outcome, &msg);
                if let Some(a) = self.abort_request.take() {
                    self.finish(a, ArmOutcome::Done, "aborted the running command");
                }
                self.link_down(&e.to_string());
            }
        }
    }

    /// The path mode: the touch check first (a contact seen now stops the
    /// next answer), then the controller's answer, then the end of a descent.
    fn step_alter(&mut self, wait: Duration) {
        let Active::Alter { id, floor_m, .. } = &self.active else {
            return;
        };
        let (id, floor_m) = (*id, *floor_m);
        let (touched, blind) = self.check_touch();
        if !self.poll_alter(id, wait) {
            return;
        }
        let Active::Alter { session, touch, .. } = &self.active else {
            return;
        };
        let below_floor = touch.is_some()
            && session
                .last
                .is_some_and(|p| p.location().pos_mm[2] / 1000.0 <= floor_m);
        if touched.is_none() && !below_floor && blind.is_none() {
            return;
        }
        self.end_descent(id, floor_m, touched, blind);
    }

    /// A descent's sense: `(touched, blind)`, each the reason to stop if
    /// any. Never descends blind: the sense must be published and fresh.
    /// Either stops the motion at once.
    fn check_touch(&mut self) -> (Option<String>, Option<String>) {
        let Active::Alter {
            session,
            touch: Some(t),
            ..
        } = &mut self.active
        else {
            return (None, None);
        };
        let mut touched = None;
        let mut blind = None;
        let (when, what) = match t.spec().sense {
            TouchSense::Force => (self.hand_ns, "hand/state (is hand_ctl running?)"),
            TouchSense::Tactile => (self.tactile_ns, "tactile/scan (is tactile_ctl running?)"),
        };
        if monotonic_ns().saturating_sub(when) > SENSE_STALE_NS {
            session.stop_motion();
            blind = Some(format!(
                "move until touch stopped: no {what} in the last {} ms",
                SENSE_STALE_NS / 1_000_000
            ));
        }
        if let Some(h) = &self.hand
            && let Some((f, j, change)) = t.hand(h)
        {
            touched = Some(format!(
                "tendon contact: finger {f} joint {j} changed {change:+.2} N"
            ));
        }
        if let Some(s) = &self.tactile
            && let Some(f) = t.tactile(s)
        {
            touched = Some(format!("tactile contact on finger {f}'s pad"));
        }
        self.hand = None;
        self.tactile = None;
        if touched.is_some() {
            session.stop_motion();
        }
        (touched, blind)
    }

    /// Takes the controller's answer in the path mode of request `id`;
    /// false when the mode ended with an error (handled: the request
    /// failed, the link resynchronised or dropped).
    fn poll_alter(&mut self, id: u64, wait: Duration) -> bool {
        let (Some(v), Active::Alter { session, .. }) = (self.client.as_mut(), &mut self.active)
        else {
            return false;
        };
        match session.poll(v, wait) {
            Ok(fresh) => {
                if fresh && let Some(p) = session.last {
                    let loc = p.location();
                    let pose = loc.to_pose();
                    let t = pose.translation.vector;
                    self.state.wrist_m = [t.x, t.y, t.z];
                    self.state.wrist_oat_rad = loc.oat_deg.map(f64::to_radians);
                    // The packets carry the pose only: the joints are the
                    // controller's own solution, in the configuration and
                    // nearest the joints it had (as the controller moves).
                    let near = self.state.joint_rad;
                    if let Ok(q) = puma560::inverse(&pose, puma560::config_of(&near), &near) {
                        self.state.joint_rad = q;
                    }
                }
                true
            }
            Err(e) => {
                let m = e.to_string();
                self.state.alter_mode = 0;
                self.state.moving = 0;
                // The controller left the mode by itself: drop whatever
                // backlog is left on the line and find the prompt again.
                let resynced = !e.breaks_link() && v.sync(Duration::from_millis(600)).is_ok();
                self.active = Active::Idle;
                self.finish(id, ArmOutcome::Failed, &m);
                if !resynced {
                    // Whether the controller left the path mode is unknown.
                    self.idle_known = false;
                    self.link_down(&m);
                }
                false
            }
        }
    }

    /// Ends descent `id`: the path mode left, the exact stop height from
    /// WHERE, the outcome (touched, blind, or the floor reached).
    fn end_descent(
        &mut self,
        id: u64,
        floor_m: f64,
        touched: Option<String>,
        blind: Option<String>,
    ) {
        let Active::Alter { session, .. } = std::mem::replace(&mut self.active, Active::Idle)
        else {
            return;
        };
        let Some(v) = self.client.as_mut() else {
            return;
        };
        let left = session.leave(v, Duration::from_millis(500));
        self.state.alter_mode = 0;
        self.state.moving = 0;
        let z = match left.and_then(|_| v.where_now()) {
            Ok(w) => {
                self.apply_where(&w);
                w.location.pos_mm[2] / 1000.0
            }
            Err(e) => {
                let m = e.to_string();
                self.finish(id, ArmOutcome::Failed, &m);
                self.idle_known = false;
                self.link_down(&m);
                return;
            }
        };
        self.next_where = Instant::now() + self.cfg.where_period;
        if let Some(why) = blind {
            self.finish(id, ArmOutcome::Failed, &why);
            return;
        }
        match touched {
            Some(why) => {
                self.state.touch_height_m = z;
                self.finish(
                    id,
                    ArmOutcome::Touched,
                    &format!("{why}; wrist stopped at z = {:.1} mm", z * 1000.0),
                );
            }
            None => self.finish(
                id,
                ArmOutcome::Failed,
                &format!(
                    "reached the floor limit z = {:.1} mm without contact",
                    floor_m * 1000.0
                ),
            ),
        }
    }
    /// At the e-stop: ABORT on the line now, whatever the bridge believes
    /// runs (on an idle controller it is a no-op; a WHERE in flight gets it
    /// beside it), the queue dropped, a path mode left. No waiting for the
    /// aborted command's prompt: the loop takes it, and the heartbeat that
    /// confirms the latch goes out after this step.
    fn estop_now(&mut self, why: &str) {
        self.abort(0, why);
    }

    /// Leaves the arm safe at shutdown: path mode left, motion aborted.
    fn make_safe(&mut self, why: &str) {
        match &self.active {
            Active::Idle | Active::Where { .. } => {
                self.abort_all_queued(why);
            }
            _ => self.abort(0, why),
        }
        // Wait briefly for an aborted command's prompt.
        let deadline = Instant::now() + Duration::from_millis(500);
        while matches!(self.active, Active::Monitor { .. }) && Instant::now() < deadline {
            self.step(Duration::from_millis(5));
        }
    }

    fn abort_all_queued(&mut self, why: &str) {
        for c in std::mem::take(&mut self.queue) {
            self.finish(
                c.request_id,
                ArmOutcome::Failed,
                &format!("cancelled: {why}"),
            );
        }
    }
}

/// The monitor speed a raw line sets, if it is `SPEED n` (the controller
/// accepted it when this is asked).
fn speed_set_by(line: &str) -> Option<f64> {
    let mut w = line.split_whitespace();
    let first = w.next()?;
    if !first.eq_ignore_ascii_case("SPEED") {
        return None;
    }
    w.next()?
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite() && *v > 0.0)
}

/// Checks a request on receipt: text for the controller is printable
/// ASCII, a move until touch has sane fields, an increment is finite and
/// bounded ([`check_increment`]).
pub fn check_request(kind: ArmCommandKind, c: &ArmCommand) -> Result<(), String> {
    match kind {
        ArmCommandKind::Monitor => {
            crate::protocol::check_line_text("monitor line", c.text.as_str())
        }
        ArmCommandKind::MoveTo => crate::protocol::check_line_text("location", c.text.as_str()),
        ArmCommandKind::Execute => crate::protocol::check_line_text("program", c.text.as_str()),
        ArmCommandKind::MoveUntilTouch => TouchSpec::from_command(c).map(|_| ()),
        ArmCommandKind::StreamIncrement => check_increment(&c.increment),
        ArmCommandKind::Abort | ArmCommandKind::StreamStart | ArmCommandKind::StreamStop => Ok(()),
    }
}

/// Largest translation of one stream increment (one 28 ms path cycle), m:
/// 0.36 m/s, about the PUMA 560's top tool speed.
pub const MAX_INCREMENT_M: f64 = 0.010;

/// Largest turn of the tool in one stream increment, rad (2°: 71°/s,
/// within the wrist joints' speed), as [`increment_turn_rad`] measures it.
pub const MAX_INCREMENT_TURN_RAD: f64 = 2.0 * std::f64::consts::PI / 180.0;

/// Largest change of any one of O, A, T in an increment, rad: what the
/// correction packet carries (±32.7°, saturated beyond). Near A = 180°
/// (the tool pointing down) O and T change together by large amounts for
/// a small turn, so this bounds the packet, not the motion.
pub const MAX_INCREMENT_ANGLE_RAD: f64 = 30.0 * std::f64::consts::PI / 180.0;

/// The angle the tool turns through for an O, A, T increment `i[3..6]`
/// (rad) at tool angle `a_rad` (to first order: for Z–Y–Z angles the turn
/// is √(dO² + dA² + dT² + 2·dO·dT·cos A)).
pub fn increment_turn_rad(i: &[f64; 6], a_rad: f64) -> f64 {
    let (o, a, t) = (i[3], i[4], i[5]);
    (o * o + a * a + t * t + 2.0 * o * t * a_rad.cos())
        .max(0.0)
        .sqrt()
}

/// Checks a stream increment on receipt: finite, its translation at most
/// [`MAX_INCREMENT_M`] long, each angle at most [`MAX_INCREMENT_ANGLE_RAD`]
/// (the turn is checked against the controller's pose in the path mode:
/// [`check_turn`]). A larger one is refused, not cut: a sender that asks
/// for it is wrong about the units or the rate, and moving part of the way
/// would hide that.
pub fn check_increment(i: &[f64; 6]) -> Result<(), String> {
    if !i.iter().all(|v| v.is_finite()) {
        return Err(format!("stream increment {i:?} is not finite"));
    }
    let d = (i[0] * i[0] + i[1] * i[1] + i[2] * i[2]).sqrt();
    if d > MAX_INCREMENT_M {
        return Err(format!(
            "stream increment moves {:.1} mm in one 28 ms cycle; at most {:.1} mm (x, y, z are in m)",
            d * 1000.0,
            MAX_INCREMENT_M * 1000.0
        ));
    }
    if let Some(a) = i[3..].iter().find(|a| a.abs() > MAX_INCREMENT_ANGLE_RAD) {
        return Err(format!(
            "stream increment changes an angle by {:.1}° in one 28 ms cycle; at most {:.0}° for each of O, A, T (they are in rad)",
            a.to_degrees(),
            MAX_INCREMENT_ANGLE_RAD.to_degrees()
        ));
    }
    Ok(())
}

/// Checks the turn of increment `i` at tool angle `a_rad` (the newest
/// status packet's A): at most [`MAX_INCREMENT_TURN_RAD`].
pub fn check_turn(i: &[f64; 6], a_rad: f64) -> Result<(), String> {
    let turn = increment_turn_rad(i, a_rad);
    if turn > MAX_INCREMENT_TURN_RAD {
        return Err(format!(
            "stream increment turns the tool {:.2}° in one 28 ms cycle; at most {:.1}°",
            turn.to_degrees(),
            MAX_INCREMENT_TURN_RAD.to_degrees()
        ));
    }
    Ok(())
}

/// The parts of a raw command's output for `arm/reply` (cut, and marked
/// so, beyond [`ARM_REPLY_MAX_PARTS`] parts).
pub fn reply_parts(id: u64, output: &str) -> Vec<ArmReply> {
    let max = ARM_REPLY_PART_BYTES * usize::from(ARM_REPLY_MAX_PARTS);
    let mut text = output.to_string();
    if text.len() > max {
        // Room for the marker line at the end of the last part.
        let mut end = max - 80;
        while !output.is_char_boundary(end) {
            end -= 1;
        }
        text = format!(
            "{}\n… output cut: the last {} of {} bytes are not shown",
            &output[..end],
            output.len() - end,
            output.len()
        );
    }
    let mut chunks = Vec::new();
    let mut rest = text.as_str();
    loop {
        let mut end = rest.len().min(ARM_REPLY_PART_BYTES);
        while !rest.is_char_boundary(end) {
            end -= 1;
        }
        chunks.push(&rest[..end]);
        rest = &rest[end..];
        if rest.is_empty() {
            break;
        }
    }
    let parts = chunks.len() as u16;
    chunks
        .iter()
        .enumerate()
        .map(|(i, t)| ArmReply {
            request_id: id,
            time_ns: monotonic_ns(),
            total_bytes: text.len() as u32,
            part: i as u16,
            parts,
            text: FixedText::new(t),
        })
        .collect()
}

/// The services the bridge uses.
struct Ports {
    commands: Subscriber<IpcService, ArmCommand, ()>,
    state: Publisher<IpcService, ArmState, ()>,
    hand: Subscriber<IpcService, HandState, ()>,
    tactile: Subscriber<IpcService, TactileScan, ()>,
    replies: Publisher<IpcService, ArmReply, ()>,
}

/// Runs the bridge until SIGINT/SIGTERM: ABORT on the line first
/// ([`early_abort`]), then the runner.
pub fn run(cfg: BridgeConfig, prefix: &str) -> anyhow::Result<()> {
    let early_link = early_abort(&cfg);
    dex_runtime::runner::run::<ArmProcess>(prefix, Launch { cfg, early_link })
}

/// The bridge process, as the runner drives it: one step takes the latch
/// and the inputs, advances the running request, sends raw output and
/// publishes `arm/state` at its rate.
pub struct ArmProcess {
    bridge: Bridge,
    ports: Ports,
    period: Duration,
    next_pub: Instant,
    published: u64,
}

impl std::fmt::Debug for ArmProcess {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ArmProcess")
            .field("port", &self.bridge.cfg.port)
            .field("published", &self.published)
            .finish_non_exhaustive()
    }
}

impl Lifecycle for ArmProcess {
    type Config = Launch;
    type Error = anyhow::Error;
    const NAME: &'static str = "arm_bridge";
    const ACTS_ON_ESTOP: bool = true;

    fn start(launch: Launch, ipc: &Ipc, _cx: &mut RunContext) -> anyhow::Result<Self> {
        let Launch { cfg, early_link } = launch;
        let ports = Ports {
            commands: ipc.subscriber::<ArmCommand>(&services::ARM_COMMAND)?,
            state: ipc.publisher::<ArmState>(&services::ARM_STATE)?,
            hand: ipc.subscriber::<HandState>(&services::HAND_STATE)?,
            tactile: ipc.subscriber::<TactileScan>(&services::TACTILE_SCAN)?,
            replies: ipc.publisher::<ArmReply>(&services::ARM_REPLY)?,
        };
        let period = Duration::from_secs_f64(1.0 / cfg.state_hz.clamp(1.0, 1000.0));
        Ok(Self {
            bridge: Bridge::new(cfg, early_link),
            ports,
            period,
            next_pub: Instant::now(),
            published: 0,
        })
    }

    fn step(&mut self, _now: Instant, cx: &mut RunContext) -> anyhow::Result<Flow> {
        let b = &mut self.bridge;
        let latched = cx.estop();
        if latched && !b.estop {
            b.estop = true;
            b.estop_now("e-stop latched");
        }
        b.estop = latched;
        self.take_inputs();
        let b = &mut self.bridge;
        if b.client.is_none() {
            b.connect();
        }
        // The latch is polled once per step: a step waits 1 ms at most on
        // the line, so a latch meets the line within about a millisecond.
        let wait = Duration::from_millis(1);
        b.step(wait);
        self.send_replies();
        self.publish_state_if_due();
        let b = &self.bridge;
        if b.client.is_some() {
            cx.report(ProcessState::Healthy, "");
        } else {
            let text = format!("VAL-II link down: {}", b.link_error);
            cx.report(ProcessState::Degraded, &text);
        }
        cx.figures(self.published, b.faults);
        Ok(Flow::Continue)
    }

    fn stop(mut self, _cx: &mut RunContext) -> anyhow::Result<()> {
        self.bridge.make_safe("arm_bridge shutting down");
        drop(self.ports);
        Ok(())
    }
}

impl ArmProcess {
    /// Takes the requests, and the newest hand state and tactile scan (the
    /// senses of a move until touch).
    fn take_inputs(&mut self) {
        let (b, ports) = (&mut self.bridge, &self.ports);
        // A receive that fails ends that service's drain for this step and
        // is counted into the faults (dexctl status shows them).
        loop {
            match ports.commands.receive() {
                Ok(Some(s)) => b.command(*s),
                Ok(None) => break,
                Err(_) => {
                    b.faults += 1;
                    break;
                }
            }
        }
        loop {
            match ports.hand.receive() {
                Ok(Some(h)) => {
                    b.hand_ns = h.time_ns;
                    b.hand = Some(*h);
                }
                Ok(None) => break,
                Err(_) => {
                    b.faults += 1;
                    break;
                }
            }
        }
        loop {
            match ports.tactile.receive() {
                Ok(Some(t)) => {
                    b.tactile_ns = t.publish_ns;
                    b.tactile = Some(*t);
                }
                Ok(None) => break,
                Err(_) => {
                    b.faults += 1;
                    break;
                }
            }
        }
    }

    /// A raw command's full output goes out before the outcome that
    /// arm/state reports next, so a client that sees the outcome has it.
    fn send_replies(&mut self) {
        let (b, ports) = (&mut self.bridge, &self.ports);
        while let Some((id, out)) = b.replies.pop_front() {
            for r in reply_parts(id, &out) {
                if ports.replies.send_copy(r).is_err() {
                    b.faults += 1;
                }
            }
        }
    }

    /// Publishes `arm/state` when its period has come.
    fn publish_state_if_due(&mut self) {
        let now = Instant::now();
        if now < self.next_pub {
            return;
        }
        self.next_pub = (self.next_pub + self.period).max(now);
        let b = &mut self.bridge;
        b.state.time_ns = monotonic_ns();
        if b.state.outcome == ArmOutcome::Touched.as_u8() && b.state.touch_height_m.is_nan() {
            b.state.touch_height_m = b.state.wrist_m[2];
        }
        if self.ports.state.send_copy(b.state).is_err() {
            b.faults += 1;
        }
        self.published += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn increments_beyond_one_cycles_reach_or_not_finite_are_refused() {
        assert_eq!(
            check_increment(&[0.005, -0.005, 0.005, 0.01, -0.03, 0.0]),
            Ok(())
        );
        let e = check_increment(&[0.0, 0.0, 0.02, 0.0, 0.0, 0.0]).unwrap_err();
        assert!(e.contains("20.0 mm") && e.contains("in m"), "{e}");
        // 8 mm on each axis: each within the bound, 13.9 mm together.
        assert!(check_increment(&[0.008, 0.008, 0.008, 0.0, 0.0, 0.0]).is_err());
        let e = check_increment(&[0.0, 0.0, 0.0, 0.0, 0.0, -0.6]).unwrap_err();
        assert!(e.contains("-34.4°") && e.contains("in rad"), "{e}");
        let e = check_increment(&[f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap_err();
        assert!(e.contains("not finite"), "{e}");
        assert!(check_increment(&[0.0, 0.0, 0.0, f64::INFINITY, 0.0, 0.0]).is_err());
    }

    #[test]
    fn a_turn_is_measured_at_the_tools_angle() {
        let d = 10f64.to_radians();
        // O and T together, the tool pointing down (A = 180°): they cancel.
        let i = [0.0, 0.0, 0.0, d, 0.0, d];
        assert!(increment_turn_rad(&i, std::f64::consts::PI) < 1e-9);
        assert_eq!(check_turn(&i, std::f64::consts::PI), Ok(()));
        // The same at A = 90°: a real 14° turn, refused.
        assert!(
            (increment_turn_rad(&i, std::f64::consts::FRAC_PI_2) - 2f64.sqrt() * d).abs() < 1e-12
        );
        let e = check_turn(&i, std::f64::consts::FRAC_PI_2).unwrap_err();
        assert!(e.contains("14.14°"), "{e}");
        assert_eq!(check_turn(&[0.0, 0.0, 0.0, 0.0, 0.03, 0.0], 1.0), Ok(()));
    }
}
