//! `web-can`: the touch page's way into the mapper, without the browser —
//! a WebSocket client sending the page's packets. Each event is the binary
//! OSC packet `/touch` sends (the same bundle: source, alive, set, fseq,
//! `/dexctl/accel`; the source named as the page names it), written as one
//! WebSocket frame to `/ws` of a `dexctl web` server (its time, monotonic,
//! taken just before the write), which forwards it as a UDP datagram to
//! the mapper → the first POSITION_CMD on the bus carrying the thumb target
//! the mapper made of it.
//!
//! Everything else is `touch-can`'s ([`super::touch`]): the mapper this
//! tool starts, the thumb's probes, one frame every 10 ms, the match by
//! fseq, the losses by cause. The tool also starts the server, this
//! executable as `dexctl web --bind 127.0.0.1:0 --tuio MAPPER` on the
//! set's prefix (a port the kernel chose; a token this tool generates,
//! handed over in the server's environment, `DEX_WEB_TOKEN`), so its
//! packets go to this run's mapper and nowhere else; a server the set runs
//! (`dexctl up --web`) forwards to the set's own TUIO address, not this
//! mapper's, so it is not the one driven.
//!
//! The client does what a page does besides sending: it opens the socket
//! with the page's `Origin`, with `TCP_NODELAY` (as browsers do), and reads
//! the state documents the server pushes (30 a second) between frames. The
//! browser's own input path (touch event → script → `WebSocket.send`) is
//! not in the figure.

use std::net::{SocketAddr, TcpStream};
use std::os::fd::AsRawFd;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use shm_layout::monotonic_ns;
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, Utf8Bytes, WebSocket};

use super::arm::Arm;
use super::figure::{Figure, RunClock};
use super::hand::Hand;
use super::probes::ProbeLog;
use super::touch::{
    FRAME_PERIOD, Link, PathSpec, START_TIMEOUT, THUMB_SESSION, die_with_parent, stop_child,
    through_mapper, wait_for_address,
};
use crate::teleop::builder::{SetArgs, accel_message, bundle, cursor_messages, encode};
use crate::teleop::tilt::gravity_for_pitch;

/// The probes' TUIO source, formed as the page forms its own:
/// `dexctl-web-` + 8 characters of [0-9a-z] kept per browser + `@` + the
/// page's host name.
const SOURCE: &str = "dexctl-web-latency0@127.0.0.1";

const WEB_CAN: PathSpec = PathSpec {
    name: "web-can",
    source: SOURCE,
    description: "the touch page's OSC packet written on the WebSocket to dexctl web → UDP to dexctl teleop → first POSITION_CMD on the bus carrying the thumb target the mapper made of it (a WebSocket client sending the page's packets; the browser's own input path is not in it)",
};

/// How long after the run the server's counts are waited for.
const COUNTS_TIMEOUT: Duration = Duration::from_secs(2);

/// `web-can`: `count` events through a mapper and a web server this tool
/// starts on the set of `prefix`. Returns the figure and the run's note.
pub(super) fn web_can(
    prefix: &str,
    hand: &mut Hand,
    arm: &mut Arm,
    log: &ProbeLog,
    count: u64,
    clock: &RunClock,
    tick: &dyn Fn(),
) -> anyhow::Result<(Figure, String)> {
    let open = |tuio: SocketAddr| PageLink::open(prefix, tuio);
    let (figs, note) = through_mapper(
        &WEB_CAN, prefix, hand, arm, log, count, 1, clock, tick, open,
    )?;
    let fig = figs.into_iter().next().context("web-can: no figure")?;
    Ok((fig, note))
}

/// One frame as the touch page sends it (`OSC.tuioFrame` of osc.js): the
/// thumb's cursor (or none: lifted), and the attitude of a page without
/// DeviceOrientation whose height slider is at rest (level).
fn page_frame(fseq: i32, thumb: Option<SetArgs>) -> Vec<u8> {
    let (alive, sets): (Vec<i32>, Vec<SetArgs>) = match thumb {
        Some(c) => (vec![c.session], vec![c]),
        None => (Vec::new(), Vec::new()),
    };
    let mut elements = cursor_messages(Some(SOURCE), &alive, &sets, fseq);
    elements.push(accel_message(gravity_for_pitch(0.0)));
    encode(&bundle(elements))
}

/// The thumb's cursor at `at` as the page reports it after its cursor
/// `prev` of one frame period earlier (touch.js `down`/`move`): a touch
/// just down is at rest; a move gives the velocity in surface units per
/// second and `a` the change of speed per second; a cursor that did not
/// move keeps what its last move gave.
fn page_cursor(at: [f32; 2], prev: Option<SetArgs>) -> SetArgs {
    let Some(p) = prev else {
        return SetArgs::at(THUMB_SESSION, at[0], at[1]);
    };
    if [p.x, p.y] == at {
        return p;
    }
    let dt = FRAME_PERIOD.as_secs_f32();
    let (vx, vy) = ((at[0] - p.x) / dt, (at[1] - p.y) / dt);
    let mut c = SetArgs::at(THUMB_SESSION, at[0], at[1]).moving(vx, vy);
    c.accel = (vx.hypot(vy) - p.vx.hypot(p.vy)) / dt;
    c
}

/// The `dexctl web` server this path drives.
struct WebProc {
    child: Child,
    addr: SocketAddr,
    /// Its access token (generated here, given to it in its environment,
    /// which other users cannot read, unlike a command line).
    token: String,
    stderr: Arc<Mutex<Vec<String>>>,
}

impl WebProc {
    /// Starts `dexctl web` on `prefix`, forwarding to `tuio`, and waits
    /// until it serves.
    fn start(prefix: &str, tuio: SocketAddr) -> anyhow::Result<Self> {
        let exe = std::env::current_exe().context("web-can: find the dexctl executable")?;
        let token = crate::web::access::generate_token()
            .context("web-can: generate the server's access token")?;
        let mut cmd = Command::new(&exe);
        // A name of its own: the set may run its own server (`web`).
        cmd.args([
            "web",
            "--name",
            "latency_web",
            "--bind",
            "127.0.0.1:0",
            "--tuio",
        ])
        .arg(tuio.to_string())
        .env(dex_runtime::ipc::PREFIX_ENV, prefix)
        .env("DEX_WEB_TOKEN", &token)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
        die_with_parent(&mut cmd);
        let mut child = cmd
            .spawn()
            .with_context(|| format!("web-can: start {} web", exe.display()))?;
        let stderr = Arc::new(Mutex::new(Vec::new()));
        let (addr_tx, addr_rx) = mpsc::channel::<SocketAddr>();
        if let Some(out) = child.stdout.take() {
            std::thread::spawn(move || {
                use std::io::BufRead;
                for line in std::io::BufReader::new(out).lines() {
                    let Ok(line) = line else { break };
                    if let Some(a) = serving_on(&line) {
                        let _ = addr_tx.send(a);
                    }
                }
            });
        }
        if let Some(err) = child.stderr.take() {
            let tail = stderr.clone();
            std::thread::spawn(move || {
                use std::io::BufRead;
                for line in std::io::BufReader::new(err).lines() {
                    let Ok(line) = line else { break };
                    if let Ok(mut t) = tail.lock() {
                        if t.len() == 12 {
                            t.remove(0);
                        }
                        t.push(line);
                    }
                }
            });
        }
        let mut w = Self {
            child,
            addr: SocketAddr::from(([127, 0, 0, 1], 0)),
            token,
            stderr,
        };
        let deadline = Instant::now() + START_TIMEOUT;
        let stderr = w.stderr.clone();
        let tail = || stderr.lock().map(|t| t.join("\n")).unwrap_or_default();
        w.addr = wait_for_address(
            &mut w.child,
            &addr_rx,
            deadline,
            "web-can: dexctl web",
            ["served", "serve"],
            &tail,
        )?;
        Ok(w)
    }

    fn stderr_tail(&self) -> String {
        self.stderr.lock().map(|t| t.join("\n")).unwrap_or_default()
    }
}

impl Drop for WebProc {
    fn drop(&mut self) {
        stop_child(&mut self.child);
    }
}

/// The address in the server's "dexctl web: console http://ADDR/ · …"
/// line.
pub(super) fn serving_on(line: &str) -> Option<SocketAddr> {
    line.strip_prefix("dexctl web: console http://")?
        .split('/')
        .next()?
        .parse()
        .ok()
}

/// What the server's state documents say of it (`server`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct ServerCounts {
    forwarded: u64,
    refused: u64,
    coalesced: u64,
}

impl ServerCounts {
    fn of(doc: &str) -> Option<Self> {
        let v: serde_json::Value = serde_json::from_str(doc).ok()?;
        let s = &v["server"];
        Some(Self {
            forwarded: s["tuio_forwarded"].as_u64()?,
            refused: s["tuio_refused"].as_u64()?,
            coalesced: s["coalesced"].as_u64()?,
        })
    }
}

/// The page's side: a WebSocket on `/ws` of a server this tool started.
struct PageLink {
    ws: WebSocket<TcpStream>,
    web: WebProc,
    /// State documents read, and the newest.
    documents: u64,
    newest: Option<Utf8Bytes>,
    /// Packets written.
    sent: u64,
    /// The thumb's cursor in the last frame, for the page's velocities.
    prev: Option<SetArgs>,
}

impl PageLink {
    /// Starts the server for the mapper on `tuio` and connects as a page.
    fn open(prefix: &str, tuio: SocketAddr) -> anyhow::Result<Self> {
        let web = WebProc::start(prefix, tuio)?;
        let addr = web.addr;
        let url = format!("ws://{addr}/ws");
        let stream = TcpStream::connect_timeout(&addr, Duration::from_secs(5))
            .with_context(|| format!("web-can: connect to dexctl web on {addr}"))?;
        stream
            .set_nodelay(true)
            .context("web-can: set TCP_NODELAY")?;
        stream
            .set_read_timeout(Some(Duration::from_secs(5)))
            .context("web-can: set the handshake's timeout")?;
        let mut req = url
            .as_str()
            .into_client_request()
            .with_context(|| format!("web-can: a WebSocket request for {url}"))?;
        req.headers_mut().insert(
            tungstenite::http::header::ORIGIN,
            format!("http://{addr}")
                .parse()
                .context("web-can: the Origin header")?,
        );
        req.headers_mut().insert(
            tungstenite::http::header::AUTHORIZATION,
            format!("Bearer {}", web.token)
                .parse()
                .context("web-can: the Authorization header")?,
        );
        let (ws, _) = tungstenite::client(req, stream).map_err(|e| match e {
            tungstenite::HandshakeError::Failure(tungstenite::Error::Http(r)) => anyhow::anyhow!(
                "web-can: dexctl web on {addr} refused the WebSocket {url}: HTTP {}",
                r.status()
            ),
            e => anyhow::anyhow!("web-can: WebSocket handshake with {url}: {e}"),
        })?;
        ws.get_ref()
            .set_nonblocking(true)
            .context("web-can: make the WebSocket non-blocking")?;
        Ok(Self {
            ws,
            web,
            documents: 0,
            newest: None,
            sent: 0,
            prev: None,
        })
    }

    /// Reads what the server sent so far (state documents), without waiting.
    fn drain(&mut self) -> anyhow::Result<()> {
        loop {
            match self.ws.read() {
                Ok(Message::Text(doc)) => {
                    self.documents += 1;
                    self.newest = Some(doc);
                }
                Ok(Message::Close(c)) => bail!(
                    "web-can: dexctl web on {} closed the WebSocket ({c:?}):\n{}",
                    self.web.addr,
                    self.web.stderr_tail()
                ),
                Ok(_) => {}
                Err(tungstenite::Error::Io(e)) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    return Ok(());
                }
                Err(e) => bail!(
                    "web-can: read the WebSocket of dexctl web on {}: {e}",
                    self.web.addr
                ),
            }
        }
    }

    /// Finishes writing a frame the socket could not take at once.
    fn flush(&mut self) -> anyhow::Result<()> {
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            match self.ws.flush() {
                Ok(()) => return Ok(()),
                Err(tungstenite::Error::Io(e))
                    if e.kind() == std::io::ErrorKind::WouldBlock && Instant::now() < deadline =>
                {
                    std::thread::sleep(Duration::from_micros(200));
                }
                Err(e) => bail!(
                    "web-can: write to the WebSocket of dexctl web on {}: {e}",
                    self.web.addr
                ),
            }
        }
    }

    /// The server's counts once its documents include every packet sent
    /// (or the newest it sent within [`COUNTS_TIMEOUT`]).
    fn counts(&mut self) -> Option<ServerCounts> {
        let deadline = Instant::now() + COUNTS_TIMEOUT;
        loop {
            let c = self.newest.as_deref().and_then(ServerCounts::of);
            let all = c.is_some_and(|c| c.forwarded + c.refused >= self.sent);
            if all
                || Instant::now() > deadline
                || self.wait_until(Instant::now() + FRAME_PERIOD).is_err()
            {
                return c;
            }
        }
    }
}

impl Link for PageLink {
    fn wait_until(&mut self, t: Instant) -> anyhow::Result<()> {
        loop {
            self.drain()?;
            let now = Instant::now();
            if now >= t {
                return Ok(());
            }
            let left = t - now;
            if left > Duration::from_millis(2) {
                // Until a document comes or 1 ms before `t` (poll's unit).
                let ms = i32::try_from((left - Duration::from_millis(1)).as_millis())
                    .unwrap_or(i32::MAX);
                let mut fd = libc::pollfd {
                    fd: self.ws.get_ref().as_raw_fd(),
                    events: libc::POLLIN,
                    revents: 0,
                };
                // SAFETY: one valid pollfd, the socket's descriptor, which
                // stays open for the call.
                unsafe { libc::poll(&mut fd, 1, ms) };
            } else {
                std::thread::sleep(left);
            }
        }
    }

    fn send(
        &mut self,
        fseq: i32,
        at: Option<[f32; 2]>,
        index: Option<[f32; 2]>,
    ) -> anyhow::Result<u64> {
        if index.is_some() {
            bail!("web-can drives the thumb alone (the page's frames here carry one touch)");
        }
        let thumb = at.map(|at| page_cursor(at, self.prev));
        self.prev = thumb;
        let packet = Message::Binary(page_frame(fseq, thumb).into());
        let written = monotonic_ns();
        match self.ws.send(packet) {
            Ok(()) => {}
            Err(tungstenite::Error::Io(e)) if e.kind() == std::io::ErrorKind::WouldBlock => {
                self.flush()?;
            }
            Err(e) => bail!(
                "web-can: write to the WebSocket of dexctl web on {}: {e}",
                self.web.addr
            ),
        }
        self.sent += 1;
        Ok(written)
    }

    fn describe(&mut self) -> (String, Option<String>) {
        let counts = match self.counts() {
            Some(c) => format!(
                "the server forwarded {} of the {} packets as UDP datagrams and refused {}; the client read {} state documents, the server coalesced {} (skipped for a reader slower than they came)",
                c.forwarded, self.sent, c.refused, self.documents, c.coalesced
            ),
            None => format!(
                "the client read {} state documents; the server's counts were not in them",
                self.documents
            ),
        };
        let how = format!(
            "through a dexctl web server this tool started (pid {}, http://{}/), as a WebSocket client sending the page's packets to /ws (source {SOURCE:?}, TCP_NODELAY; the browser's own input path is not in it)",
            self.web.child.id(),
            self.web.addr,
        );
        (how, Some(counts))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rosc::{OscPacket, OscType};

    fn decode(packet: &[u8]) -> Vec<(String, Vec<OscType>)> {
        let (rest, p) = rosc::decoder::decode_udp(packet).expect("OSC");
        assert!(rest.is_empty());
        let OscPacket::Bundle(b) = p else {
            panic!("not a bundle")
        };
        assert_eq!((b.timetag.seconds, b.timetag.fractional), (0, 1));
        b.content
            .into_iter()
            .map(|e| match e {
                OscPacket::Message(m) => (m.addr, m.args),
                OscPacket::Bundle(_) => panic!("nested bundle"),
            })
            .collect()
    }

    #[test]
    fn a_frame_is_the_pages_bundle_in_the_pages_order() {
        let c = page_cursor([0.25, 0.5], None);
        let m = decode(&page_frame(7, Some(c)));
        let s = |v: &str| OscType::String(v.into());
        let cur = "/tuio/2Dcur".to_string();
        assert_eq!(
            m,
            vec![
                (cur.clone(), vec![s("source"), s(SOURCE)]),
                (cur.clone(), vec![s("alive"), OscType::Int(THUMB_SESSION)]),
                (
                    cur.clone(),
                    vec![
                        s("set"),
                        OscType::Int(THUMB_SESSION),
                        OscType::Float(0.25),
                        OscType::Float(0.5),
                        OscType::Float(0.0),
                        OscType::Float(0.0),
                        OscType::Float(0.0),
                    ]
                ),
                (cur.clone(), vec![s("fseq"), OscType::Int(7)]),
                (
                    "/dexctl/accel".to_string(),
                    vec![
                        OscType::Float(0.0),
                        OscType::Float(-0.0),
                        OscType::Float(-1.0)
                    ]
                ),
            ]
        );
        // Lifted: an empty alive list, no set.
        let m = decode(&page_frame(8, None));
        assert_eq!(m[1], (cur.clone(), vec![s("alive")]));
        assert_eq!(m[2], (cur, vec![s("fseq"), OscType::Int(8)]));
        assert_eq!(m.len(), 4);
    }

    #[test]
    fn the_source_is_formed_as_the_page_forms_it() {
        let (name, host) = SOURCE.split_once('@').expect("@host");
        let id = name.strip_prefix("dexctl-web-").expect("the page's prefix");
        assert_eq!(id.len(), 8);
        assert!(
            id.chars()
                .all(|c| c.is_ascii_digit() || c.is_ascii_lowercase())
        );
        assert_eq!(host, "127.0.0.1");
    }

    #[test]
    fn a_moved_cursor_carries_the_pages_velocity() {
        let down = page_cursor([0.5, 0.5], None);
        assert_eq!((down.vx, down.vy, down.accel), (0.0, 0.0, 0.0));
        let c = page_cursor([0.5, 0.498], Some(down));
        assert!((c.vy + 0.2).abs() < 1e-4 && c.vx == 0.0, "{c:?}");
        assert!((c.accel - 20.0).abs() < 1e-2, "{}", c.accel);
        // Not moved: what the last move gave, as the page keeps it.
        assert_eq!(page_cursor([0.5, 0.498], Some(c)), c);
        // Back at the same speed: no change of speed.
        let back = page_cursor([0.5, 0.5], Some(c));
        assert!((back.vy - 0.2).abs() < 1e-4 && back.accel.abs() < 1e-2);
    }

    #[test]
    fn the_servers_address_and_counts_are_read_from_what_it_says() {
        assert_eq!(
            serving_on(
                "dexctl web: console http://127.0.0.1:41234/?token=(the token) · touch page http://127.0.0.1:41234/touch?token=(the token) · touch input to TUIO 127.0.0.1:3333"
            ),
            Some("127.0.0.1:41234".parse().unwrap())
        );
        assert_eq!(serving_on("dexctl web: something else"), None);
        let doc = r#"{"seq": 3, "server": {"clients": 1, "sent": 9, "coalesced": 2, "tuio_forwarded": 40, "tuio_refused": 1}}"#;
        assert_eq!(
            ServerCounts::of(doc),
            Some(ServerCounts {
                forwarded: 40,
                refused: 1,
                coalesced: 2
            })
        );
        assert_eq!(ServerCounts::of("{}"), None);
    }
}
