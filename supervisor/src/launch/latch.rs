//! The emergency-stop latch kept ready before anyone asks: a thread that
//! holds its own iceoryx2 node, a publisher on `system/estop` and a board of
//! the heartbeats from the moment it starts, so a stop only publishes and
//! waits for the devices' confirmation (hand_ctl and arm_bridge beat at once
//! when they act on a change). Opening a node and its services takes tens of
//! milliseconds; it is done here at start, not when the button is pressed.
//!
//! Who uses it: `dexctl up`, which also serves it on the control socket of
//! the run directory ([`ControlServer`], `/tmp/dex-<prefix>/control`, for
//! `dexctl stop`) and latches through it the moment SIGINT or SIGTERM
//! arrives; and `dexctl web`, whose E-STOP button asks it.
//!
//! The control socket speaks one line each way: the client sends `latch
//! ORIGIN` or `clear ORIGIN`, the server answers `ok SENTENCE` or `error
//! SENTENCE` once the devices confirmed (or did not within 2 s). The socket
//! is mode 0600 in the private run directory, and the server refuses a peer
//! of another uid (`SO_PEERCRED`); the client checks the server's uid too.

use std::io::{BufRead, BufReader, Write};
use std::os::fd::{AsFd, AsRawFd, OwnedFd};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use dex_runtime::ipc::Ipc;
use dex_runtime::process::{EStopPublisher, SHUTDOWN_ORIGIN};
use shm_layout::monotonic_ns;

use crate::launch::health_board::HealthBoard;

/// Processes that must act on the latch.
pub const ACTORS: &[&str] = &["hand_ctl", "arm_bridge"];

/// Name of the control socket in the run directory.
pub const CONTROL_SOCKET: &str = "control";

/// How long the devices get to confirm a change.
pub const CONFIRM_WITHIN: Duration = Duration::from_secs(2);

/// A process whose newest heartbeat is older than this is not counted as
/// present (the supervisor restarts a process silent for 1 s).
const PRESENT_WITHIN_NS: u64 = 1_000_000_000;

/// How long a board must have listened before it knows who is present:
/// three heartbeat periods.
const DISCOVER: Duration = Duration::from_millis(3 * shm_layout::health::HEARTBEAT_PERIOD_MS);

/// The control socket of `prefix`.
pub fn socket_path(prefix: &str) -> PathBuf {
    dex_runtime::rundir::run_dir(prefix).join(CONTROL_SOCKET)
}

/// A change asked of the latch thread.
enum Ask {
    /// Latch (`clear == false`) or clear, in the name of `origin`; the
    /// sentence (or the error) goes to `reply`.
    Change {
        clear: bool,
        origin: String,
        reply: Sender<anyhow::Result<String>>,
    },
    /// SIGINT/SIGTERM reached `dexctl up`: latch for the shutdown (not persisted).
    Shutdown,
    /// End the thread.
    Quit,
}

/// A change published and waiting for the devices' confirmation.
struct Pending {
    want: bool,
    since: Instant,
    reply: Sender<anyhow::Result<String>>,
}

/// The ports the latch thread holds (the node last, so it goes last).
struct Latcher {
    board: HealthBoard,
    publisher: EStopPublisher,
    opened: Instant,
    prefix: String,
    _ipc: Ipc,
}

impl Latcher {
    fn open(prefix: &str, node: &str) -> anyhow::Result<Self> {
        let ipc = Ipc::open(node, prefix)?;
        Ok(Self {
            board: HealthBoard::new(&ipc)?,
            publisher: EStopPublisher::new(&ipc)?,
            opened: Instant::now(),
            prefix: prefix.to_string(),
            _ipc: ipc,
        })
    }

    /// The answer to `p`, once there is one: every process present
    /// confirmed, or none is present, or the time is up.
    fn judge(&self, p: &Pending) -> Option<anyhow::Result<String>> {
        judge(
            &self.board,
            p.want,
            self.opened.elapsed() >= DISCOVER,
            p.since.elapsed() >= CONFIRM_WITHIN,
            &self.prefix,
        )
    }
}

/// Whether the processes on `board` confirm the latch `want`: `None` while
/// waiting. `settled` says the board has listened long enough to know who
/// is present; `expired` that the confirmation's time is up.
fn judge(
    board: &HealthBoard,
    want: bool,
    settled: bool,
    expired: bool,
    prefix: &str,
) -> Option<anyhow::Result<String>> {
    let now = monotonic_ns();
    let present: Vec<&str> = ACTORS
        .iter()
        .copied()
        .filter(|a| {
            board
                .get(a)
                .is_some_and(|h| now.saturating_sub(h.time_ns) <= PRESENT_WITHIN_NS)
        })
        .collect();
    let confirmed: Vec<&str> = present
        .iter()
        .copied()
        .filter(|a| board.get(a).is_some_and(|h| (h.estop != 0) == want))
        .collect();
    let what = if want { "latched" } else { "cleared" };
    if !settled && !expired {
        return None;
    }
    if present.is_empty() {
        return Some(Ok(format!(
            "emergency stop {what}; no hand_ctl or arm_bridge is running on prefix {prefix:?} to confirm it"
        )));
    }
    if confirmed.len() == present.len() {
        return Some(Ok(format!(
            "emergency stop {what}; confirmed by {}",
            confirmed.join(", ")
        )));
    }
    if !expired {
        return None;
    }
    let missing: Vec<&str> = present
        .iter()
        .copied()
        .filter(|p| !confirmed.contains(p))
        .collect();
    Some(Err(anyhow::anyhow!(
        "emergency stop {what}, but {} did not confirm within {} s",
        missing.join(", "),
        CONFIRM_WITHIN.as_secs()
    )))
}

/// Publishes a change through a fresh node (no latch thread to ask), and
/// waits for the confirmation as the thread does; the sentence.
pub(crate) fn change_once(
    mut board: HealthBoard,
    mut publisher: EStopPublisher,
    prefix: &str,
    clear: bool,
    origin: &str,
) -> anyhow::Result<String> {
    publisher.send(!clear, origin)?;
    let since = Instant::now();
    loop {
        board.poll();
        let settled = since.elapsed() >= DISCOVER;
        if let Some(answer) = judge(
            &board,
            !clear,
            settled,
            since.elapsed() >= CONFIRM_WITHIN,
            prefix,
        ) {
            return answer;
        }
        std::thread::sleep(Duration::from_millis(20));
        let _ = publisher.resend();
    }
}

/// The latch thread and a way to ask it.
#[derive(Debug)]
pub struct LatchService {
    handle: LatchHandle,
    thread: Option<JoinHandle<()>>,
}

/// Asks the latch thread for changes; cheap to clone, any thread.
#[derive(Debug, Clone)]
pub struct LatchHandle {
    tx: Sender<Ask>,
}

impl std::fmt::Debug for Ask {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Ask::Change { clear, origin, .. } => f
                .debug_struct("Change")
                .field("clear", clear)
                .field("origin", origin)
                .finish(),
            Ask::Shutdown => f.write_str("Shutdown"),
            Ask::Quit => f.write_str("Quit"),
        }
    }
}

impl LatchService {
    /// Starts the latch thread on `prefix` under iceoryx2 node `node`, and
    /// waits until its ports are open.
    pub fn start(prefix: &str, node: &str) -> anyhow::Result<Self> {
        let (tx, rx) = channel();
        let (ready_tx, ready_rx) = channel::<anyhow::Result<()>>();
        let (prefix, node) = (prefix.to_string(), node.to_string());
        let thread = std::thread::Builder::new()
            .name("estop-latch".into())
            .spawn(move || match Latcher::open(&prefix, &node) {
                Ok(l) => {
                    let _ = ready_tx.send(Ok(()));
                    serve(l, &rx);
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                }
            })
            .context("start the e-stop latch thread")?;
        match ready_rx.recv_timeout(Duration::from_secs(10)) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                let _ = thread.join();
                return Err(e.context("open the e-stop latch's ports"));
            }
            Err(_) => bail!("the e-stop latch thread did not open its ports within 10 s"),
        }
        Ok(Self {
            handle: LatchHandle { tx },
            thread: Some(thread),
        })
    }

    /// A handle to ask the thread.
    pub fn handle(&self) -> LatchHandle {
        self.handle.clone()
    }
}

impl Drop for LatchService {
    fn drop(&mut self) {
        let _ = self.handle.tx.send(Ask::Quit);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl LatchHandle {
    /// Latches (`clear == false`) or clears the stop in the name of
    /// `origin` (at most 20 bytes are kept), and waits for the devices'
    /// confirmation; the sentence saying what happened.
    pub fn change(&self, clear: bool, origin: &str) -> anyhow::Result<String> {
        let (reply, answer) = channel();
        self.tx
            .send(Ask::Change {
                clear,
                origin: origin.to_string(),
                reply,
            })
            .map_err(|_| anyhow::anyhow!("the e-stop latch thread is gone"))?;
        match answer.recv_timeout(CONFIRM_WITHIN + Duration::from_secs(3)) {
            Ok(r) => r,
            Err(_) => bail!("the e-stop latch thread did not answer within 5 s"),
        }
    }

    /// Latches the stop for the shutdown of the set, not persisted (the
    /// next `dexctl up` does not come up stopped because this one stopped).
    pub fn shutdown(&self) {
        let _ = self.tx.send(Ask::Shutdown);
    }
}

/// The latch thread: publishes each change at once, then follows the
/// confirmations of every change waiting for one (polling the board every
/// 2 ms while any waits, every 100 ms otherwise, so it stays current).
fn serve(mut l: Latcher, rx: &Receiver<Ask>) {
    let mut pending: Vec<Pending> = Vec::new();
    let mut last_resend = Instant::now();
    loop {
        if pending.is_empty() {
            // Connected to every subscriber before the stop comes (a
            // restarted hand_ctl has a new one): the stop only publishes.
            let _ = l.publisher.connect();
        }
        let wait = if pending.is_empty() {
            Duration::from_millis(100)
        } else {
            Duration::from_millis(2)
        };
        match rx.recv_timeout(wait) {
            Ok(Ask::Change {
                clear,
                origin,
                reply,
            }) => {
                let want = !clear;
                match l.publisher.send(want, &origin) {
                    Ok(_) => {
                        // A change supersedes those of the other way still waiting.
                        for p in std::mem::take(&mut pending) {
                            if p.want == want {
                                pending.push(p);
                            } else {
                                let _ = p.reply.send(Err(anyhow::anyhow!(
                                    "emergency stop {}, then {} by {origin} before every device confirmed",
                                    if p.want { "latched" } else { "cleared" },
                                    if want { "latched" } else { "cleared" },
                                )));
                            }
                        }
                        pending.push(Pending {
                            want,
                            since: Instant::now(),
                            reply,
                        });
                        last_resend = Instant::now();
                    }
                    Err(e) => {
                        let _ = reply.send(Err(anyhow::Error::from(e)));
                    }
                }
            }
            Ok(Ask::Shutdown) => {
                if let Err(e) = l.publisher.send_unpersisted(true, SHUTDOWN_ORIGIN) {
                    eprintln!("dexctl: latch the emergency stop for the shutdown: {e}");
                }
            }
            Ok(Ask::Quit) | Err(RecvTimeoutError::Disconnected) => return,
            Err(RecvTimeoutError::Timeout) => {}
        }
        l.board.poll();
        if pending.is_empty() {
            continue;
        }
        let mut i = 0;
        while i < pending.len() {
            match l.judge(&pending[i]) {
                Some(answer) => {
                    let _ = pending.swap_remove(i).reply.send(answer);
                }
                None => i += 1,
            }
        }
        // Offered again for a subscriber that connects late (same change).
        if last_resend.elapsed() >= Duration::from_millis(20) {
            last_resend = Instant::now();
            let _ = l.publisher.resend();
        }
    }
}

/// The control socket of `dexctl up`: `dexctl stop` hands its request to
/// the running set here. One thread waits for connections and for
/// SIGINT/SIGTERM (which latches at once); each connection is read and
/// answered by a thread of its own, so a client that connects and says
/// nothing holds up nobody.
#[derive(Debug)]
pub struct ControlServer {
    path: PathBuf,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl ControlServer {
    /// Binds the control socket of `prefix` (a stale one is replaced: the
    /// caller has claimed the prefix) and serves `latch` on it; with
    /// `signals`, the pipe of `dex_runtime::process::termination_wakeup`,
    /// SIGINT/SIGTERM latch through `latch` the moment they arrive.
    pub fn start(
        prefix: &str,
        latch: LatchHandle,
        signals: Option<OwnedFd>,
    ) -> anyhow::Result<Self> {
        let dir = dex_runtime::rundir::ensure_run_dir(prefix)
            .with_context(|| format!("create the run directory of prefix {prefix:?}"))?;
        let path = dir.join(CONTROL_SOCKET);
        match std::fs::remove_file(&path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => {
                return Err(e).with_context(|| format!("remove the stale {}", path.display()));
            }
        }
        let listener =
            UnixListener::bind(&path).with_context(|| format!("bind {}", path.display()))?;
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))
            .with_context(|| format!("chmod 0600 {}", path.display()))?;
        listener
            .set_nonblocking(true)
            .context("control socket: non-blocking")?;
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let thread = std::thread::Builder::new()
            .name("control-socket".into())
            .spawn(move || accept_loop(&listener, signals.as_ref(), &latch, &s))
            .context("start the control socket thread")?;
        Ok(Self {
            path,
            stop,
            thread: Some(thread),
        })
    }
}

impl Drop for ControlServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let _ = std::fs::remove_file(&self.path);
    }
}

fn accept_loop(
    listener: &UnixListener,
    signals: Option<&OwnedFd>,
    latch: &LatchHandle,
    stop: &AtomicBool,
) {
    use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
    while !stop.load(Ordering::SeqCst) {
        let mut fds = vec![PollFd::new(listener.as_fd(), PollFlags::POLLIN)];
        if let Some(s) = signals {
            fds.push(PollFd::new(s.as_fd(), PollFlags::POLLIN));
        }
        if poll(&mut fds, PollTimeout::from(100u16)).is_err() {
            continue;
        }
        let signalled = fds
            .get(1)
            .and_then(|f| f.revents())
            .is_some_and(|r| r.contains(PollFlags::POLLIN));
        if signalled && let Some(s) = signals {
            let mut buf = [0u8; 16];
            // SAFETY: reads into `buf`, which has room for 16 bytes.
            while unsafe { libc::read(s.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len()) } > 0 {}
            latch.shutdown();
        }
        while let Ok((conn, _)) = listener.accept() {
            let latch = latch.clone();
            let spawned = std::thread::Builder::new()
                .name("control-client".into())
                .spawn(move || answer(conn, &latch));
            if let Err(e) = spawned {
                eprintln!("dexctl: control socket: cannot start a thread for a client: {e}");
            }
        }
    }
}

/// The uid of the process at the other end of `s`.
fn peer_uid(s: &UnixStream) -> std::io::Result<u32> {
    nix::sys::socket::getsockopt(s, nix::sys::socket::sockopt::PeerCredentials)
        .map(|c| c.uid())
        .map_err(std::io::Error::from)
}

fn euid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// Reads one request from `conn` and answers it (a peer of another uid
/// is refused, after its line is read, so it gets the answer).
fn answer(conn: UnixStream, latch: &LatchHandle) {
    let reply = |mut c: &UnixStream, line: String| {
        let _ = c.write_all(format!("{}\n", line.replace('\n', " ")).as_bytes());
    };
    let _ = conn.set_nonblocking(false);
    let _ = conn.set_read_timeout(Some(Duration::from_secs(2)));
    let line = read_line(&conn);
    match peer_uid(&conn) {
        Ok(uid) if uid == euid() => {}
        Ok(uid) => {
            eprintln!("dexctl: control socket: refused a client of uid {uid}");
            return reply(
                &conn,
                format!(
                    "error refused: the control socket serves uid {} only, not uid {uid}",
                    euid()
                ),
            );
        }
        Err(e) => return reply(&conn, format!("error cannot tell the client's uid: {e}")),
    }
    let answer = match line {
        Err(e) => Err(anyhow::anyhow!("no request line within 2 s: {e}")),
        Ok(line) => match parse_request(&line) {
            Ok((clear, origin)) => latch.change(clear, origin),
            Err(e) => Err(e),
        },
    };
    match answer {
        Ok(sentence) => reply(&conn, format!("ok {sentence}")),
        Err(e) => reply(&conn, format!("error {e:#}")),
    }
}

/// Reads one line of at most 256 bytes from `r` ("" at end of stream).
fn read_line(r: impl std::io::Read) -> std::io::Result<String> {
    let mut line = String::new();
    BufReader::new(r.take(256)).read_line(&mut line)?;
    Ok(line)
}

/// A request line: `latch ORIGIN` or `clear ORIGIN` → (clear, origin).
fn parse_request(line: &str) -> anyhow::Result<(bool, &str)> {
    let line = line.trim_end_matches(['\r', '\n']);
    let (verb, origin) = line.split_once(' ').unwrap_or((line, ""));
    let clear = match verb {
        "latch" => false,
        "clear" => true,
        _ => bail!("expected `latch ORIGIN` or `clear ORIGIN`, got {line:?}"),
    };
    if origin.trim().is_empty() {
        bail!("request {line:?} names no origin (`{verb} ORIGIN`)");
    }
    Ok((clear, origin.trim()))
}

/// What became of a request handed to `dexctl up`.
#[derive(Debug)]
pub enum Handed {
    /// `dexctl up` did it and answered with this sentence.
    Done(String),
    /// No `dexctl up` took it (why): the caller latches by itself.
    NotTaken(String),
}

/// Hands a change to the `dexctl up` of `prefix` over its control socket.
/// `Err` is `dexctl up`'s answer that the change failed.
pub fn hand_to_up(prefix: &str, clear: bool, origin: &str) -> anyhow::Result<Handed> {
    let path = socket_path(prefix);
    if let Err(e) = dex_runtime::rundir::check_private_dir(&dex_runtime::rundir::run_dir(prefix)) {
        return Ok(Handed::NotTaken(e.to_string()));
    }
    let conn = match UnixStream::connect(&path) {
        Ok(c) => c,
        Err(e) => return Ok(Handed::NotTaken(format!("{}: {e}", path.display()))),
    };
    match peer_uid(&conn) {
        Ok(uid) if uid == euid() => {}
        Ok(uid) => {
            return Ok(Handed::NotTaken(format!(
                "{} is served by uid {uid}, not by this user",
                path.display()
            )));
        }
        Err(e) => return Ok(Handed::NotTaken(format!("{}: {e}", path.display()))),
    }
    let verb = if clear { "clear" } else { "latch" };
    if let Err(e) = (&conn).write_all(format!("{verb} {origin}\n").as_bytes()) {
        return Ok(Handed::NotTaken(format!("{}: {e}", path.display())));
    }
    let _ = conn.set_read_timeout(Some(CONFIRM_WITHIN + Duration::from_secs(2)));
    let line = match read_line(&conn) {
        Ok(line) if !line.is_empty() => line,
        Ok(_) => {
            return Ok(Handed::NotTaken(format!(
                "{}: closed without an answer",
                path.display()
            )));
        }
        Err(e) => {
            return Ok(Handed::NotTaken(format!(
                "{}: no answer within {} s: {e}",
                path.display(),
                (CONFIRM_WITHIN + Duration::from_secs(2)).as_secs()
            )));
        }
    };
    let line = line.trim_end();
    if let Some(s) = line.strip_prefix("ok ") {
        Ok(Handed::Done(s.to_string()))
    } else if let Some(e) = line.strip_prefix("error ") {
        bail!("dexctl up: {e}")
    } else {
        bail!("dexctl up answered {line:?} on {}", path.display())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_parse_and_bad_ones_say_what_was_expected() {
        assert_eq!(
            parse_request("latch dexctl stop\n").unwrap(),
            (false, "dexctl stop")
        );
        assert_eq!(parse_request("clear x").unwrap(), (true, "x"));
        let e = parse_request("halt now\n").unwrap_err().to_string();
        assert!(
            e.contains("expected `latch ORIGIN`") && e.contains("halt now"),
            "{e}"
        );
        let e = parse_request("latch \n").unwrap_err().to_string();
        assert!(e.contains("names no origin"), "{e}");
    }
}
