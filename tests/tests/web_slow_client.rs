//! A WebSocket client that stops reading cannot slow the set or the other
//! pages (`dexctl up --web` on the emulated set): one client completes the
//! upgrade on a socket with a small receive buffer and never reads again,
//! held for several seconds, while a second, normal client keeps reading.
//! Judged: the normal client still gets about 30 documents a second; every
//! process's rate (the status table the server itself publishes) stays at
//! its rate of a control window before the stall, with no new faults (none
//! of the server's; of the others none beyond what the machine's load makes
//! in the control window); the web server's CPU time stays as in the
//! control window (no busy wait on the blocked send) and its RSS does not
//! grow beyond a generous margin; the server counts the documents the
//! stalled client missed and shows its send blocked. Then the stalled
//! client is closed and the server goes on: it drops the client, the
//! normal one keeps receiving, a new one connects.

use std::collections::BTreeMap;
use std::net::{SocketAddr, TcpStream};
use std::os::fd::FromRawFd;
use std::time::{Duration, Instant};

use dex_tests::wait_until;
use dex_tests::web::{WebSet, next_document, ws_connect};
use serde_json::Value;
use tungstenite::WebSocket;
use tungstenite::stream::MaybeTlsStream;

/// How long the stalled client is held (the set's server closes it after
/// `--stall-timeout-s`, 15 s by default: longer than the settling and this
/// hold).
const HOLD: Duration = Duration::from_secs(8);

type Client = WebSocket<MaybeTlsStream<TcpStream>>;

/// The token of the server the second test starts.
const TOKEN: &str = "slow-client-test-0";

fn normal_client(addr: SocketAddr, token: &str) -> Client {
    let bearer = format!("Bearer {token}");
    let ws =
        ws_connect(addr, "/ws", &[("Authorization", &bearer)]).expect("connect the normal client");
    if let MaybeTlsStream::Plain(s) = ws.get_ref() {
        s.set_read_timeout(Some(Duration::from_secs(2)))
            .expect("read timeout");
    }
    ws
}

/// A client that completes the upgrade and then never reads: a receive
/// buffer of 4 kB, set before it connects (so the window it offers is
/// small from the start), so the server's sends back up within a few
/// documents.
fn stalled_client(addr: SocketAddr, token: &str) -> WebSocket<TcpStream> {
    let SocketAddr::V4(v4) = addr else {
        panic!("the test's server is on IPv4 loopback, not {addr}")
    };
    let small: libc::c_int = 4096;
    let sa = libc::sockaddr_in {
        sin_family: libc::AF_INET as libc::sa_family_t,
        sin_port: v4.port().to_be(),
        sin_addr: libc::in_addr {
            s_addr: u32::from(*v4.ip()).to_be(),
        },
        sin_zero: [0; 8],
    };
    // SAFETY: plain socket calls on a socket this function owns: setsockopt
    // reads a c_int behind a valid pointer, connect a valid sockaddr_in of
    // the size given; the fd goes into the TcpStream that closes it.
    let tcp = unsafe {
        let fd = libc::socket(libc::AF_INET, libc::SOCK_STREAM | libc::SOCK_CLOEXEC, 0);
        assert!(fd >= 0, "socket: {}", std::io::Error::last_os_error());
        let tcp = TcpStream::from_raw_fd(fd);
        let rc = libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&raw const small).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        );
        assert_eq!(rc, 0, "SO_RCVBUF: {}", std::io::Error::last_os_error());
        let rc = libc::connect(
            fd,
            (&raw const sa).cast(),
            std::mem::size_of::<libc::sockaddr_in>() as libc::socklen_t,
        );
        assert_eq!(rc, 0, "connect {addr}: {}", std::io::Error::last_os_error());
        tcp
    };
    let (ws, resp) = tungstenite::client(format!("ws://{addr}/ws?token={token}"), tcp)
        .expect("the stalled client's upgrade");
    assert_eq!(resp.status().as_u16(), 101);
    ws
}

/// What a stretch of reading the normal client saw.
#[derive(Debug, Default)]
struct Seen {
    documents: u64,
    /// Each process's rate summed over the stretch's documents, Hz, and
    /// the documents that had it.
    rates: BTreeMap<String, (f64, u64)>,
    /// The newest document.
    last: Value,
}

/// Reads the normal client for `span`.
fn read_for(ws: &mut Client, span: Duration) -> Seen {
    let mut seen = Seen::default();
    let end = Instant::now() + span;
    while Instant::now() < end {
        let Some(doc) = next_document(ws) else {
            panic!("the normal client got no document within 2 s")
        };
        seen.documents += 1;
        for row in doc["health"].as_array().into_iter().flatten() {
            let (Some(p), Some(hz)) = (row["process"].as_str(), row["loop_rate_hz"].as_f64())
            else {
                continue;
            };
            let e = seen.rates.entry(p.to_string()).or_insert((0.0, 0));
            *e = (e.0 + hz, e.1 + 1);
        }
        seen.last = doc;
    }
    seen
}

impl Seen {
    /// Process `p`'s mean rate over the stretch, Hz.
    fn mean_rate(&self, p: &str) -> f64 {
        self.rates
            .get(p)
            .map_or(0.0, |&(sum, n)| sum / n.max(1) as f64)
    }
}

/// Each process's rate and faults in a document.
fn table(doc: &Value) -> BTreeMap<String, (f64, u64)> {
    doc["health"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|r| {
            Some((
                r["process"].as_str()?.to_string(),
                (r["loop_rate_hz"].as_f64()?, r["faults"].as_u64()?),
            ))
        })
        .collect()
}

/// The server's figures of client `peer` in a document.
fn client_figures(doc: &Value, peer: &str) -> Option<Value> {
    doc["server"]["per_client"]
        .as_array()?
        .iter()
        .find(|c| c["peer"] == peer)
        .cloned()
}

/// The web server's pid in a document's status table.
fn web_pid_in(doc: &Value) -> u64 {
    doc["health"]
        .as_array()
        .into_iter()
        .flatten()
        .find(|r| r["process"] == "web")
        .and_then(|r| r["pid"].as_u64())
        .expect("the web server's pid in the status table")
}

/// CPU time `pid` has used (user + system), in clock ticks.
fn cpu_ticks(pid: u64) -> u64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).expect("/proc stat");
    let after_comm = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<u64> = after_comm
        .split_whitespace()
        .map(|v| v.parse().unwrap_or(0))
        .collect();
    // Fields 14 and 15 of stat (utime, stime): 12 and 13 after the name.
    f[11] + f[12]
}

/// VmRSS of `pid`, kB.
fn rss_kb(pid: u64) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).expect("/proc status");
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .expect("VmRSS")
}

#[test]
fn a_client_that_stops_reading_only_misses_documents_and_slows_nothing() {
    let set = WebSet::up("webslow", "models/worlds/default.toml", &[]);
    let mut normal = normal_client(set.web, &set.token);
    // Settle, then the control window: rates and faults without a stall.
    let first_doc = read_for(&mut normal, Duration::from_secs(2)).last;
    let first = table(&first_doc);
    let web_pid0 = web_pid_in(&first_doc);
    let cpu0 = cpu_ticks(web_pid0);
    let base = read_for(&mut normal, HOLD);
    let cpu_control = cpu_ticks(web_pid0) - cpu0;
    let before = table(&base.last);
    let web_pid = web_pid_in(&base.last);
    assert!(
        base.documents as f64 >= 20.0 * HOLD.as_secs_f64(),
        "before any stall the normal client got {} documents in {HOLD:?}",
        base.documents
    );

    let stalled = stalled_client(set.web, &set.token);
    let peer = stalled.get_ref().local_addr().expect("addr").to_string();
    // Let the buffers fill, then take the memory and hold.
    let settle = read_for(&mut normal, Duration::from_secs(1));
    let start = table(&settle.last);
    let rss_start = rss_kb(web_pid);
    let cpu1 = cpu_ticks(web_pid);
    let seq_start = settle.last["seq"].as_u64().unwrap_or(0);
    let held = read_for(&mut normal, HOLD);
    let rss_end = rss_kb(web_pid);
    let cpu_held = cpu_ticks(web_pid) - cpu1;
    eprintln!("web CPU ticks: control {cpu_control}, stalled {cpu_held}");
    let after = table(&held.last);
    let stalled_fig = client_figures(&held.last, &peer).unwrap_or_else(|| {
        panic!(
            "the server does not list client {peer}: {}",
            held.last["server"]
        )
    });
    eprintln!(
        "normal client {} documents in {HOLD:?}; web RSS {rss_start} -> {rss_end} kB; \
         stalled client {stalled_fig}; document {} bytes; tables: settled {first:?}, \
         after the control window {before:?}, stall start {start:?}, end {after:?}",
        held.documents,
        held.last.to_string().len(),
    );

    // The normal client: still about 30 documents a second.
    let rate = held.documents as f64 / HOLD.as_secs_f64();
    assert!(
        rate >= 20.0,
        "the normal client got {rate:.1} documents/s while another stalled"
    );
    // The set: every process at its rate from before (means over the
    // documents of each window), and no new faults beyond what the
    // machine's load causes anyway (a loaded machine makes the emulated CAN
    // nodes miss frames either way, at times none in one window and dozens
    // in the next): at most twice the control window's plus 5 % of the
    // process's cycles; none of the server's own.
    for (p, (_, faults)) in &before {
        let (hz, now_hz) = (base.mean_rate(p), held.mean_rate(p));
        assert!(
            now_hz >= 0.9 * hz,
            "{p}: {now_hz:.1} Hz while a client stalled, {hz:.1} Hz before"
        );
        let control = faults.saturating_sub(first.get(p).map_or(0, |f| f.1));
        let during = after
            .get(p)
            .map_or(u64::MAX, |a| a.1)
            .saturating_sub(start.get(p).map_or(0, |f| f.1));
        let allowed = if p == "web" {
            0
        } else {
            2 * control + (0.05 * hz * HOLD.as_secs_f64()).ceil() as u64
        };
        assert!(
            during <= allowed,
            "{p}: {during} faults while a client stalled, {control} in the control window"
        );
    }
    // The server: no busy wait on the blocked send (its CPU time as in the
    // control window, with a margin for the machine's noise), bounded
    // memory, the stalled client's send blocked and
    // its documents counted as missed (all but the few that filled the
    // buffers).
    assert!(
        cpu_held <= 2 * cpu_control + 20,
        "the web server used {cpu_held} CPU ticks while a client stalled, {cpu_control} before"
    );
    assert!(
        rss_end <= rss_start + 16 * 1024,
        "the web server grew from {rss_start} to {rss_end} kB while a client stalled"
    );
    let published = held.last["seq"].as_u64().unwrap_or(0) - seq_start;
    let missed = stalled_fig["missed"].as_u64().unwrap_or(0);
    let sent = stalled_fig["sent"].as_u64().unwrap_or(u64::MAX);
    assert!(
        missed >= published / 2 && sent < published / 2,
        "the stalled client: {sent} sent, {missed} missed of {published} published: {stalled_fig}"
    );
    assert!(
        stalled_fig["blocked_ms"].as_u64().unwrap_or(0) >= 2000,
        "the stalled client's send is not shown blocked: {stalled_fig}"
    );
    assert!(
        held.last["server"]["coalesced"].as_u64().unwrap_or(0) >= missed,
        "{}",
        held.last["server"]
    );

    // Closed, the stalled client leaves; the server goes on.
    drop(stalled);
    let mut gone = Value::Null;
    assert!(
        wait_until(Duration::from_secs(10), || {
            let doc = next_document(&mut normal).unwrap_or(Value::Null);
            let left = client_figures(&doc, &peer).is_none() && doc["server"]["clients"] == 1;
            gone = doc;
            left
        }),
        "the server did not drop the closed client: {}",
        gone["server"]
    );
    let later = read_for(&mut normal, Duration::from_secs(2));
    assert!(
        later.documents >= 40,
        "after the close the normal client got {} documents in 2 s",
        later.documents
    );
    let mut fresh = normal_client(set.web, &set.token);
    let mut doc = Value::Null;
    assert!(
        wait_until(Duration::from_secs(5), || {
            doc = next_document(&mut fresh).expect("a new client gets documents");
            doc["server"]["clients"] == 2
        }),
        "the server does not count the new client: {}",
        doc["server"]
    );
}

/// A page that stops reading for longer than `--stall-timeout-s` is closed
/// by the server, counted as `stalled` and named on its stderr; a page
/// that reads stays. `dexctl web` alone (no set: it serves documents all
/// the same), a timeout of 1.5 s.
#[test]
fn a_client_stalled_past_the_stall_timeout_is_closed_and_a_reading_one_stays() {
    let prefix = dex_tests::unique_prefix("webstall");
    let _guard = dex_tests::PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("tmp");
    let port = dex_tests::free_tcp_port();
    let web = dex_tests::Proc::spawn(
        "dexctl",
        &[
            "web",
            "--bind",
            &format!("127.0.0.1:{port}"),
            "--stall-timeout-s",
            "1.5",
            "--token",
            TOKEN,
        ],
        &prefix,
        dir.path(),
    );
    let addr: SocketAddr = format!("127.0.0.1:{port}").parse().expect("addr");
    let bearer = format!("Bearer {TOKEN}");
    assert!(
        wait_until(Duration::from_secs(20), || ws_connect(
            addr,
            "/ws",
            &[("Authorization", &bearer)]
        )
        .is_ok()),
        "dexctl web did not serve: {}",
        web.stderr()
    );
    let mut normal = normal_client(addr, TOKEN);
    let stalled = stalled_client(addr, TOKEN);
    let peer = stalled.get_ref().local_addr().expect("addr").to_string();
    // Its send blocks once the buffers are full (about a second of
    // documents), then 1.5 s later the server gives up on it.
    let mut doc = Value::Null;
    let started = Instant::now();
    assert!(
        wait_until(Duration::from_secs(20), || {
            doc = next_document(&mut normal).unwrap_or(Value::Null);
            doc["server"]["stalled"] == 1 && client_figures(&doc, &peer).is_none()
        }),
        "the stalled client was not closed: {}\n{}",
        doc["server"],
        web.stderr()
    );
    let took = started.elapsed();
    // Not before its send had waited the timeout.
    assert!(
        took >= Duration::from_millis(1500),
        "closed after {took:?}, before the 1.5 s timeout"
    );
    assert!(
        web.stderr()
            .contains(&format!("closed the connection of {peer}")),
        "{}",
        web.stderr()
    );
    // The reading client was never blocked for long and stays.
    assert_eq!(doc["server"]["clients"], 1, "{}", doc["server"]);
    let later = read_for(&mut normal, Duration::from_secs(2));
    assert!(
        later.documents >= 40 && later.last["server"]["stalled"] == 1,
        "after the close the normal client got {} documents in 2 s: {}",
        later.documents,
        later.last["server"]
    );
    // The stalled socket sees the close once it reads: what was buffered,
    // then the end.
    let mut s = stalled;
    s.get_mut()
        .set_read_timeout(Some(Duration::from_secs(2)))
        .expect("read timeout");
    let mut ended = false;
    for _ in 0..10_000 {
        match s.read() {
            Ok(tungstenite::Message::Close(_)) | Err(_) => {
                ended = true;
                break;
            }
            Ok(_) => {}
        }
    }
    assert!(ended, "the stalled socket was not closed by the server");
}
