//! The set as the pages see it: one thread reads shared memory, keeps the
//! newest sample of every service the pages show, and at [`STATE_RATE_HZ`]
//! serializes them into one JSON document, put in a `watch` channel — a
//! single slot that each WebSocket sends from. A newer document replaces
//! an unsent one, so a slow client only ever misses documents: nothing
//! queues for it, and nothing it does reaches this thread or the set.
//!
//! Each document also carries the server's own figures (`server`): the
//! clients, and per client the documents sent and those it missed (replaced
//! before it took them) — counted live, also while a send is blocked on a
//! client that stopped reading.
//!
//! The thread is also the server's heartbeat (`web` on `system/health`):
//! its rate is the documents built per second, its faults the failed
//! receives.
//!
//! The document never claims more than it knows: the stop is `estop:
//! null` (unknown) unless a process of the set has beaten within
//! [`STALE_MS`] (`set.up`), a row whose process no longer exists is
//! `gone` rather than `stale`, and the restarts column takes `dexctl up`'s
//! own count (its heartbeat's note) over the restarts this server saw.

use std::collections::BTreeMap;
use std::fmt::Debug;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use dex_runtime::ipc::{Ipc, IpcService};
use dex_runtime::runner::{RateWindow, RunContext};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ZeroCopySend;
use serde::Serialize;
use serde_json::{Value, json};
use shm_layout::dial::DialTimeline;
use shm_layout::health::ProcessState;
use shm_layout::services::{self, PubSub};
use shm_layout::teleop::{TeleopState, margin};
use shm_layout::{arm, emu, hand, monotonic_ns, tactile};
use tokio::sync::watch;

use super::timeline::TimelineView;
use crate::launch::health_board::{HealthBoard, restarts_in_note, row_of};

/// Documents per second sent to each page, at most.
pub const STATE_RATE_HZ: u32 = 30;
/// The process name of the server's heartbeat.
pub const WEB: &str = "web";
/// A heartbeat older than this shows as stale in the status table, ms.
pub const STALE_MS: u64 = 2000;
/// The processes whose heartbeat says the set is there: `dexctl up` and
/// the device processes, which act on the stop (another web server or a
/// tool beside the set does not make it one).
const SET_PROCESSES: [&str; 5] = ["dexctl", "hw_emu", "hand_ctl", "tactile_ctl", "arm_bridge"];

/// Whether process `pid` still runs (not gone, not a zombie waiting to be
/// reaped), from /proc.
fn process_alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|stat| {
        // The state follows the command name in parentheses.
        stat.rsplit_once(") ")
            .and_then(|(_, rest)| rest.chars().next())
            .is_some_and(|c| !matches!(c, 'Z' | 'X'))
    })
}
/// How often a run that says it runs is checked for its publisher, ns.
const RUN_ALIVE_CHECK_NS: u64 = 1_000_000_000;

/// The newest sample of one service.
struct Latest<T: Debug + ZeroCopySend + Copy + 'static> {
    sub: Subscriber<IpcService, T, ()>,
    value: Option<T>,
    /// Samples taken since start.
    count: u64,
}

impl<T: Debug + ZeroCopySend + Copy + Serialize + 'static> Latest<T> {
    fn new(ipc: &Ipc, spec: &PubSub) -> anyhow::Result<Self> {
        Ok(Self {
            sub: ipc.subscriber::<T>(spec)?,
            value: None,
            count: 0,
        })
    }

    /// Takes every pending sample; returns the failed receives.
    fn poll(&mut self) -> u64 {
        loop {
            match self.sub.receive() {
                Ok(Some(s)) => {
                    self.value = Some(*s);
                    self.count += 1;
                }
                Ok(None) => return 0,
                Err(_) => return 1,
            }
        }
    }

    fn json(&self) -> Value {
        self.value
            .as_ref()
            .and_then(|v| serde_json::to_value(v).ok())
            .unwrap_or(Value::Null)
    }
}

/// Restarts seen per process: a new start epoch under the same name.
#[derive(Debug, Default)]
struct Restarts {
    epochs: BTreeMap<String, (u64, u32)>,
}

impl Restarts {
    fn see(&mut self, process: &str, epoch: u64) -> u32 {
        let e = self.epochs.entry(process.to_string()).or_insert((epoch, 0));
        if e.0 != epoch {
            *e = (epoch, e.1 + 1);
        }
        e.1
    }
}

/// Every service the pages show.
struct Sources {
    board: HealthBoard,
    hand: Latest<hand::HandState>,
    tactile: Latest<tactile::TactileScan>,
    arm: Latest<arm::ArmState>,
    world: Latest<emu::WorldState>,
    teleop: Latest<TeleopState>,
    dial: Latest<DialTimeline>,
    timeline: TimelineView,
    /// When the timeline's publisher was last looked for, monotonic ns.
    run_checked_ns: u64,
    restarts: Restarts,
}

/// A `teleop/state` older than this is no mapper state (the mapper
/// publishes every cycle, at least at its rate).
const TELEOP_FRESH_NS: u64 = 500_000_000;

/// What the touch page draws of the mapper's cycle: the registered fingers
/// by TUIO session, the margin width, the edge-scroll direction on the
/// surface (x right, y down: −1, 0 or +1 each, while it scrolls), the
/// region's height (z of base_link, m) and the hold reason (`null` while it
/// moves). `null` when no mapper published for 0.5 s.
fn teleop_view(t: Option<&TeleopState>, now_ns: u64) -> Value {
    let Some(t) = t.filter(|t| now_ns.saturating_sub(t.time_ns) < TELEOP_FRESH_NS) else {
        return Value::Null;
    };
    let fingers: Vec<Value> = t
        .fingers
        .iter()
        .enumerate()
        .filter(|(_, f)| f.down != 0)
        .map(|(i, f)| json!({"finger": i, "name": f.name.as_str(), "session": f.session}))
        .collect();
    let on = |bit: u8| t.scrolling != 0 && t.margins & bit != 0;
    let dir = |neg: u8, pos: u8| i8::from(on(pos)) - i8::from(on(neg));
    json!({
        "fingers": fingers,
        "margin": t.margin_width,
        "scroll": [dir(margin::LEFT, margin::RIGHT), dir(margin::TOP, margin::BOTTOM)],
        "height_m": t.region_z_m,
        "hold": (t.hold != 0).then(|| t.hold_text.as_str().to_string()),
    })
}

impl Sources {
    fn new(ipc: &Ipc) -> anyhow::Result<Self> {
        Ok(Self {
            board: HealthBoard::new(ipc)?,
            hand: Latest::new(ipc, &services::HAND_STATE)?,
            tactile: Latest::new(ipc, &services::TACTILE_SCAN)?,
            arm: Latest::new(ipc, &services::ARM_STATE)?,
            world: Latest::new(ipc, &services::EMU_WORLD)?,
            teleop: Latest::new(ipc, &services::TELEOP_STATE)?,
            dial: Latest::new(ipc, &services::DIAL_TIMELINE)?,
            timeline: TimelineView::default(),
            run_checked_ns: 0,
            restarts: Restarts::default(),
        })
    }

    fn poll(&mut self, ipc: &Ipc) -> u64 {
        self.board.poll();
        // Whether a run that says it runs still has its publisher, looked
        // at before its samples are taken: a final sample sent before the
        // node went away is then in this poll.
        let now = monotonic_ns();
        if self.timeline.running() && now.saturating_sub(self.run_checked_ns) >= RUN_ALIVE_CHECK_NS
        {
            self.run_checked_ns = now;
            let alive = ipc
                .alive_nodes()
                .iter()
                .any(|n| n == crate::dial::timeline::NODE);
            self.timeline.publisher_alive(alive);
        }
        let before = self.dial.count;
        let failed = self.hand.poll()
            + self.tactile.poll()
            + self.arm.poll()
            + self.world.poll()
            + self.teleop.poll()
            + self.dial.poll();
        if self.dial.count != before
            && let Some(t) = &self.dial.value
        {
            self.timeline.see(t, monotonic_ns());
        }
        failed
    }

    /// The document of this moment: `watched` is the latch as this
    /// server's own watch of `system/estop` sees it.
    fn document(&mut self, watched: bool, seq: u64, extra: &Value) -> String {
        let up_note = self
            .board
            .get("dexctl")
            .map(|h| row_of(h, STALE_MS))
            .filter(|r| r.state != "stale")
            .and_then(|r| restarts_in_note(&r.note));
        let mut set_age_ms: Option<u64> = None;
        let mut set_up = false;
        let mut latched = watched;
        let rows: Vec<Value> = self
            .board
            .all()
            .map(|h| {
                let mut row = row_of(h, STALE_MS);
                if row.state == "stale" && !process_alive(h.pid) {
                    row.state = "gone".into();
                }
                let fresh = row.state != "stale" && row.state != "gone";
                latched |= fresh && row.estop;
                if SET_PROCESSES.contains(&row.process.as_str()) {
                    set_up |= fresh;
                    let age = row.heartbeat_age_ms.unwrap_or(u64::MAX);
                    set_age_ms = Some(set_age_ms.map_or(age, |a| a.min(age)));
                }
                let seen = self.restarts.see(&row.process, h.epoch);
                let counted = up_note
                    .as_ref()
                    .and_then(|m| m.get(&row.process))
                    .copied()
                    .unwrap_or(0);
                row.restarts = Some(seen.max(counted));
                serde_json::to_value(row).unwrap_or(Value::Null)
            })
            .collect();
        json!({
            "type": "state",
            "seq": seq,
            "time_ns": monotonic_ns(),
            "estop": set_up.then_some(latched),
            "set": { "up": set_up, "newest_beat_ms": set_age_ms },
            "health": rows,
            "hand": self.hand.json(),
            "tactile": self.tactile.json(),
            "arm": self.arm.json(),
            "world": self.world.json(),
            "teleop": teleop_view(self.teleop.value.as_ref(), monotonic_ns()),
            "timeline": self.timeline.json(monotonic_ns()),
            "server": extra,
        })
        .to_string()
    }
}

/// One WebSocket client's figures, updated by its task, read by the state
/// thread.
#[derive(Debug)]
pub struct ClientFigures {
    /// Its number, counting from 1 since the server started.
    pub id: u64,
    /// Its address.
    pub peer: String,
    /// The sequence number of the last document it took for sending.
    pub last_taken: AtomicU64,
    /// Documents it skipped when it took a newer one.
    pub skipped: AtomicU64,
    /// Documents sent to it (the send completed).
    pub sent: AtomicU64,
    /// When the send in flight began, monotonic ns (0: none in flight).
    pub sending_since_ns: AtomicU64,
}

impl ClientFigures {
    /// The documents it missed when `newest` is the newest one published:
    /// those it skipped, and those between its last taken and the newest
    /// (replaced already: it can only ever get the newest).
    pub fn missed(&self, newest: u64) -> u64 {
        let last = self.last_taken.load(Ordering::Relaxed);
        self.skipped.load(Ordering::Relaxed) + newest.saturating_sub(last).saturating_sub(1)
    }
}

/// Figures of the server that the state thread publishes with each
/// document (the WebSocket tasks update them).
#[derive(Debug, Default)]
pub struct ServerFigures {
    /// Clients connected now.
    pub clients: AtomicU64,
    /// Documents sent, all clients.
    pub sent: AtomicU64,
    /// Documents missed by clients that have gone.
    missed_by_gone: AtomicU64,
    /// Connections closed because a document waited too long to be sent.
    pub stalled: AtomicU64,
    /// TUIO packets forwarded to the mapper.
    pub tuio_forwarded: AtomicU64,
    /// TUIO packets refused (not OSC, too large).
    pub tuio_refused: AtomicU64,
    /// The clients connected now.
    connected: Mutex<Vec<Arc<ClientFigures>>>,
    /// The last client number given.
    last_id: AtomicU64,
}

impl ServerFigures {
    /// Registers a client from `peer` whose first document is `first`.
    pub fn join(&self, peer: String, first: u64) -> Arc<ClientFigures> {
        let c = Arc::new(ClientFigures {
            id: self.last_id.fetch_add(1, Ordering::Relaxed) + 1,
            peer,
            last_taken: AtomicU64::new(first.saturating_sub(1)),
            skipped: AtomicU64::new(0),
            sent: AtomicU64::new(0),
            sending_since_ns: AtomicU64::new(0),
        });
        if let Ok(mut v) = self.connected.lock() {
            v.push(c.clone());
        }
        self.clients.fetch_add(1, Ordering::Relaxed);
        c
    }

    /// Unregisters `c` (gone), keeping what it missed with `newest` the
    /// newest document.
    pub fn leave(&self, c: &Arc<ClientFigures>, newest: u64) {
        if let Ok(mut v) = self.connected.lock() {
            v.retain(|x| !Arc::ptr_eq(x, c));
        }
        self.missed_by_gone
            .fetch_add(c.missed(newest), Ordering::Relaxed);
        self.clients.fetch_sub(1, Ordering::Relaxed);
    }

    /// The figures as JSON, `newest` the newest document published:
    /// `coalesced` counts every client's missed documents, `per_client`
    /// each connected one's (`blocked_ms`: how long its send in flight has
    /// waited, 0 when none).
    pub fn json(&self, newest: u64, now_ns: u64) -> Value {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        let connected = self.connected.lock().map(|v| v.clone()).unwrap_or_default();
        let per_client: Vec<Value> = connected
            .iter()
            .map(|c| {
                let since = g(&c.sending_since_ns);
                let blocked_ms = if since == 0 {
                    0
                } else {
                    now_ns.saturating_sub(since) / 1_000_000
                };
                json!({
                    "id": c.id,
                    "peer": c.peer,
                    "sent": g(&c.sent),
                    "missed": c.missed(newest),
                    "blocked_ms": blocked_ms,
                })
            })
            .collect();
        let missed: u64 =
            g(&self.missed_by_gone) + connected.iter().map(|c| c.missed(newest)).sum::<u64>();
        json!({
            "clients": g(&self.clients),
            "sent": g(&self.sent),
            "stalled": g(&self.stalled),
            "coalesced": missed,
            "tuio_forwarded": g(&self.tuio_forwarded),
            "tuio_refused": g(&self.tuio_refused),
            "per_client": per_client,
        })
    }
}

/// Runs the state thread until `stop`: opens `prefix`'s shared memory,
/// reports healthy, and puts a document into `tx` every 1/[`STATE_RATE_HZ`]
/// s. `ready` gets the first error, or `Ok` once it beats.
pub fn run(
    prefix: &str,
    name: &str,
    tx: watch::Sender<(u64, Arc<str>)>,
    figures: Arc<ServerFigures>,
    stop: Arc<AtomicBool>,
    ready: std::sync::mpsc::Sender<anyhow::Result<()>>,
) {
    let opened = Ipc::open(name, prefix)
        .map_err(anyhow::Error::from)
        .and_then(|ipc| {
            let sources = Sources::new(&ipc)?;
            let cx = RunContext::new(&ipc, name, true)?;
            Ok((ipc, sources, cx))
        });
    let (ipc, mut sources, mut cx) = match opened {
        Ok(o) => o,
        Err(e) => {
            let _ = ready.send(Err(e.context(format!(
                "open the shared memory of prefix {prefix:?} (is the set up?)"
            ))));
            return;
        }
    };
    cx.report(ProcessState::Healthy, "");
    cx.beat();
    let _ = ready.send(Ok(()));
    let period = Duration::from_secs_f64(1.0 / f64::from(STATE_RATE_HZ));
    let mut next = Instant::now() + period;
    let mut seq: u64 = 0;
    let mut failed: u64 = 0;
    let mut window = RateWindow::new(Instant::now(), 0);
    while !stop.load(Ordering::Relaxed) {
        failed += sources.poll(&ipc);
        // The latch as this thread's watch sees it, or as any live process
        // of the set confirms it in its heartbeat (the status table's
        // column); unknown without the set.
        seq += 1;
        let doc = sources.document(cx.estop(), seq, &figures.json(seq - 1, monotonic_ns()));
        tx.send_replace((seq, Arc::from(doc)));
        cx.figures(seq, failed);
        cx.measured_rate(window.update(Instant::now(), seq));
        cx.beat();
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
        next += period;
        if next < Instant::now() {
            next = Instant::now() + period;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{Ordering, Restarts, ServerFigures, process_alive};

    #[test]
    fn a_process_is_alive_until_it_exits_and_is_reaped() {
        assert!(process_alive(std::process::id()));
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        let pid = child.id();
        assert!(process_alive(pid));
        child.kill().unwrap();
        // Killed, not reaped: a zombie is gone too.
        let end = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while process_alive(pid) && std::time::Instant::now() < end {
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        assert!(!process_alive(pid), "a killed child still counts as alive");
        child.wait().unwrap();
        assert!(!process_alive(pid));
    }

    #[test]
    fn a_client_misses_what_was_replaced_before_it_took_it_also_while_its_send_blocks() {
        let f = ServerFigures::default();
        let c = f.join("127.0.0.1:5000".into(), 10);
        // Nothing taken yet, 10 the newest: nothing missed (10 is still there).
        assert_eq!(c.missed(10), 0);
        // It takes 10 and blocks; 11..=40 come: all but the newest are gone.
        c.last_taken.store(10, Ordering::Relaxed);
        assert_eq!(c.missed(10), 0);
        assert_eq!(c.missed(40), 29);
        // The send completes; it takes 40 (skipping 11..=39).
        c.last_taken.store(40, Ordering::Relaxed);
        c.skipped.fetch_add(29, Ordering::Relaxed);
        assert_eq!(c.missed(40), 29);
        assert_eq!(c.missed(41), 29);
        let j = f.json(42, 0);
        assert_eq!(j["clients"], 1);
        assert_eq!(j["per_client"][0]["missed"], 30);
        assert_eq!(j["per_client"][0]["peer"], "127.0.0.1:5000");
        assert_eq!(j["coalesced"], 30);
        // Gone, it keeps counting in the total.
        f.leave(&c, 42);
        let j = f.json(50, 0);
        assert_eq!(j["clients"], 0);
        assert_eq!(j["per_client"].as_array().map(Vec::len), Some(0));
        assert_eq!(j["coalesced"], 30);
    }

    #[test]
    fn a_new_epoch_under_the_same_name_counts_as_a_restart() {
        let mut r = Restarts::default();
        assert_eq!(r.see("hand_ctl", 7), 0);
        assert_eq!(r.see("hand_ctl", 7), 0);
        assert_eq!(r.see("arm_bridge", 9), 0);
        assert_eq!(r.see("hand_ctl", 8), 1);
        assert_eq!(r.see("hand_ctl", 8), 1);
        assert_eq!(r.see("hand_ctl", 11), 2);
    }
}
