//! `cannelloni-tcp:HOST:PORT` (client) and `cannelloni-tcp-listen:HOST:PORT`
//! (server, one peer at a time): the cannelloni TCP protocol. After
//! connecting, each side sends the 12-byte banner `CANNELLONIv1`; then frame
//! records ([`super::codec`]) follow back to back with no header.
//!
//! A peer whose banner is wrong, or whose stream stops parsing, is
//! disconnected and counted as corrupt. The server then takes the next peer;
//! the client reconnects (at most every [`RECONNECT`]). Frames sent while no
//! peer is connected are dropped and counted, as on a bus with nobody on it.
//!
//! The server cannot be held by a peer that says nothing: a peer that has
//! not sent its banner within [`BANNER_TIMEOUT`] of connecting, or that has
//! sent nothing for [`SILENT_PEER`] since, is disconnected (counted in
//! [`BusStats::foreign`]) and the next one taken. While a peer is connected,
//! a second connection is accepted and closed at once (counted the same
//! way) rather than left waiting in the listen queue: the bus has one peer.
//!
//! On loopback, the other end of every connection is looked up in the
//! kernel's socket table ([`dex_runtime::peer`]) before a byte of it is
//! read: a connection another user's socket holds (a stranger connecting
//! to the server, or a stranger's server on the port the client dials) is
//! closed and counted in [`BusStats::foreign`]; a client's first connection
//! reaching one fails, naming its owner. A socket's owner cannot change, so
//! one lookup per connection covers all of its bytes. A server whose port
//! another user holds fails to start, naming the holder.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, ToSocketAddrs};
use std::os::fd::AsRawFd;
use std::time::{Duration, Instant};

use dex_runtime::peer::{self, Peer as PeerKind, PeerCheck, Transport};

use super::codec::{self, Record};
use super::{BusError, BusStats, CanBus, CanFrame, wait};

/// The banner both sides send first.
pub const BANNER: &[u8; 12] = b"CANNELLONIv1";
/// Least time between two connection attempts of a client.
pub const RECONNECT: Duration = Duration::from_millis(500);
/// Longest wait for a full socket buffer before the peer is given up.
const WRITE_STALL: Duration = Duration::from_millis(20);
/// A server's peer must send its banner this soon after connecting.
pub const BANNER_TIMEOUT: Duration = Duration::from_secs(1);
/// A server's peer that sends nothing for this long is disconnected (a
/// hand's nodes answer every SYNC, a host sends one every cycle).
pub const SILENT_PEER: Duration = Duration::from_secs(5);
/// How often a server with a peer looks for further connections to refuse.
const REFUSE_EVERY: Duration = Duration::from_millis(50);

#[derive(Debug)]
enum Role {
    Client {
        addr: String,
        last_try: Option<Instant>,
    },
    Server {
        listener: TcpListener,
    },
}

#[derive(Debug)]
struct Peer {
    stream: TcpStream,
    banner_ok: bool,
    /// When it connected, and when its last bytes came.
    since: Instant,
    last_rx: Instant,
    buf: [u8; 4096],
    start: usize,
    end: usize,
}

/// The cannelloni TCP backend, client or server.
#[derive(Debug)]
pub struct CannelloniTcp {
    uri: String,
    role: Role,
    peer: Option<Box<Peer>>,
    stats: BusStats,
    /// When the server last looked for connections to refuse.
    refused_at: Option<Instant>,
    /// Who holds the other end of each new connection.
    check: PeerCheck,
}

/// The owner of the other end of `stream` (`Remote` off loopback).
fn other_end(check: &mut PeerCheck, uri: &str, stream: &TcpStream) -> Result<PeerKind, BusError> {
    let (remote, local) = stream
        .peer_addr()
        .and_then(|r| stream.local_addr().map(|l| (r, l)))
        .map_err(|e| BusError::io(uri, "read the connection's addresses", e))?;
    check
        .tcp_peer(remote, local)
        .map_err(|source| BusError::Peer {
            uri: uri.to_string(),
            source,
        })
}

fn peer_check(uri: &str) -> Result<PeerCheck, BusError> {
    PeerCheck::new().map_err(|source| BusError::Peer {
        uri: uri.to_string(),
        source,
    })
}

fn prepare(uri: &str, stream: TcpStream) -> Result<Box<Peer>, BusError> {
    stream
        .set_nodelay(true)
        .map_err(|e| BusError::io(uri, "set TCP_NODELAY", e))?;
    stream
        .set_nonblocking(true)
        .map_err(|e| BusError::io(uri, "set non-blocking", e))?;
    let now = Instant::now();
    let mut peer = Box::new(Peer {
        stream,
        banner_ok: false,
        since: now,
        last_rx: now,
        buf: [0; 4096],
        start: 0,
        end: 0,
    });
    write_all(&mut peer.stream, BANNER).map_err(|e| BusError::io(uri, "send banner", e))?;
    Ok(peer)
}

/// The error of a client whose first connection reached another user's server.
fn stranger_server(uri: &str, target: SocketAddr) -> BusError {
    let who = peer::holder(Transport::Tcp, target)
        .map(|h| h.to_string())
        .unwrap_or_else(|| "a socket already closed".into());
    BusError::io(
        uri,
        "connect",
        std::io::Error::new(
            ErrorKind::PermissionDenied,
            format!(
                "the server at TCP {target} is not this user's: it is held by {who}; refusing to talk to it"
            ),
        ),
    )
}

fn write_all(stream: &mut TcpStream, mut bytes: &[u8]) -> std::io::Result<()> {
    while !bytes.is_empty() {
        match stream.write(bytes) {
            Ok(0) => return Err(ErrorKind::WriteZero.into()),
            Ok(n) => bytes = &bytes[n..],
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                if !wait::writable(stream.as_raw_fd(), WRITE_STALL)? {
                    return Err(ErrorKind::TimedOut.into());
                }
            }
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

impl CannelloniTcp {
    /// Connects to a cannelloni TCP server at `addr` (`HOST:PORT`).
    pub fn connect(uri: &str, addr: &str) -> Result<Self, BusError> {
        let mut bus = Self {
            uri: uri.to_string(),
            role: Role::Client {
                addr: addr.to_string(),
                last_try: None,
            },
            peer: None,
            stats: BusStats::default(),
            refused_at: None,
            check: peer_check(uri)?,
        };
        bus.try_connect()?;
        Ok(bus)
    }

    /// Listens on `addr` (`HOST:PORT`) for one peer at a time.
    pub fn listen(uri: &str, addr: &str) -> Result<Self, BusError> {
        let at = addr
            .to_socket_addrs()
            .map_err(|e| BusError::io(uri, "resolve the listen address", e))?
            .next()
            .ok_or_else(|| BusError::BadUri {
                uri: uri.to_string(),
                why: "the listen address resolves to nothing".into(),
            })?;
        let listener = TcpListener::bind(at).map_err(|e| {
            BusError::io(
                uri,
                "listen",
                peer::bind_error(Transport::Tcp, at, "the CAN bus", e),
            )
        })?;
        listener
            .set_nonblocking(true)
            .map_err(|e| BusError::io(uri, "set non-blocking", e))?;
        Ok(Self {
            uri: uri.to_string(),
            role: Role::Server { listener },
            peer: None,
            stats: BusStats::default(),
            refused_at: None,
            check: peer_check(uri)?,
        })
    }

    /// The address the server listens on.
    pub fn local_addr(&self) -> Option<std::net::SocketAddr> {
        match &self.role {
            Role::Server { listener } => listener.local_addr().ok(),
            Role::Client { .. } => self.peer.as_ref().and_then(|p| p.stream.local_addr().ok()),
        }
    }

    /// Whether a peer is connected (its banner may still be on the way).
    pub fn connected(&self) -> bool {
        self.peer.is_some()
    }

    /// Peers taken so far.
    pub fn connects(&self) -> u64 {
        self.stats.connects
    }

    fn try_connect(&mut self) -> Result<(), BusError> {
        let Role::Client { addr, last_try } = &mut self.role else {
            return Ok(());
        };
        let now = Instant::now();
        if last_try.is_some_and(|t| now.duration_since(t) < RECONNECT) {
            return Ok(());
        }
        *last_try = Some(now);
        let target = addr
            .to_socket_addrs()
            .map_err(|e| BusError::io(&self.uri, "resolve server address", e))?
            .next()
            .ok_or_else(|| BusError::BadUri {
                uri: self.uri.clone(),
                why: "the server address resolves to nothing".into(),
            })?;
        match TcpStream::connect_timeout(&target, Duration::from_millis(200)) {
            Ok(s) => {
                if let PeerKind::Stranger { .. } | PeerKind::Gone =
                    other_end(&mut self.check, &self.uri, &s)?
                {
                    drop(s);
                    self.stats.foreign += 1;
                    if self.stats.connects == 0 {
                        return Err(stranger_server(&self.uri, target));
                    }
                    return Ok(());
                }
                self.peer = Some(prepare(&self.uri, s)?);
                self.stats.connects += 1;
                Ok(())
            }
            // The first attempt must work; later ones are retried.
            Err(e) if self.stats.connects == 0 => Err(BusError::io(&self.uri, "connect", e)),
            Err(_) => Ok(()),
        }
    }

    fn try_accept(&mut self) -> Result<bool, BusError> {
        let Role::Server { listener } = &self.role else {
            return Ok(false);
        };
        match listener.accept() {
            Ok((s, _)) => {
                if !other_end(&mut self.check, &self.uri, &s)?.admitted() {
                    // Closed before a byte of it is read.
                    drop(s);
                    self.stats.foreign += 1;
                    return Ok(false);
                }
                self.peer = Some(prepare(&self.uri, s)?);
                self.stats.connects += 1;
                Ok(true)
            }
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::Interrupted) => {
                Ok(false)
            }
            Err(e) => Err(BusError::io(&self.uri, "accept", e)),
        }
    }

    /// A server with a peer: closes connections waiting in the listen
    /// queue, and drops its peer if it has been silent too long.
    fn police(&mut self) {
        let Role::Server { listener } = &self.role else {
            return;
        };
        let Some(peer) = &self.peer else {
            return;
        };
        let now = Instant::now();
        let silent = if peer.banner_ok {
            now.duration_since(peer.last_rx) > SILENT_PEER
        } else {
            now.duration_since(peer.since) > BANNER_TIMEOUT
        };
        if silent {
            self.stats.foreign += 1;
            self.peer = None;
            return;
        }
        if self
            .refused_at
            .is_some_and(|t| now.duration_since(t) < REFUSE_EVERY)
        {
            return;
        }
        self.refused_at = Some(now);
        // Closing the accepted stream at once tells its client to go away.
        while let Ok((s, _)) = listener.accept() {
            drop(s);
            self.stats.foreign += 1;
        }
    }

    fn drop_peer(&mut self, corrupt: bool) {
        self.peer = None;
        if corrupt {
            self.stats.corrupt += 1;
        }
    }

    /// A complete frame from the peer's buffer, if one is there.
    fn parse(&mut self) -> Option<CanFrame> {
        let peer = self.peer.as_mut()?;
        loop {
            let avail = &peer.buf[peer.start..peer.end];
            if !peer.banner_ok {
                if avail.len() < BANNER.len() {
                    return None;
                }
                if &avail[..BANNER.len()] != BANNER {
                    self.drop_peer(true);
                    return None;
                }
                peer.banner_ok = true;
                peer.start += BANNER.len();
                continue;
            }
            match codec::take(avail) {
                Record::Frame { frame, used } => {
                    peer.start += used;
                    return Some(frame);
                }
                Record::Fd { used } => peer.start += used,
                Record::Incomplete => {
                    // Keep the partial record at the front of the buffer.
                    let n = peer.end - peer.start;
                    peer.buf.copy_within(peer.start..peer.end, 0);
                    peer.start = 0;
                    peer.end = n;
                    return None;
                }
                Record::Corrupt => {
                    self.drop_peer(true);
                    return None;
                }
            }
        }
    }

    /// Reads what the socket has; false when nothing was there.
    fn fill(&mut self) -> Result<bool, BusError> {
        let Some(peer) = self.peer.as_mut() else {
            return Ok(false);
        };
        let end = peer.end;
        match peer.stream.read(&mut peer.buf[end..]) {
            Ok(0) => {
                self.drop_peer(false);
                Ok(false)
            }
            Ok(n) => {
                peer.end += n;
                peer.last_rx = Instant::now();
                Ok(true)
            }
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::Interrupted) => {
                Ok(false)
            }
            Err(_) => {
                self.drop_peer(false);
                Ok(false)
            }
        }
    }
}

impl CanBus for CannelloniTcp {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        self.send_batch(core::slice::from_ref(frame))
    }

    fn send_batch(&mut self, frames: &[CanFrame]) -> Result<(), BusError> {
        if self.peer.is_none() {
            self.try_connect()?;
        }
        let Some(peer) = self.peer.as_mut() else {
            self.stats.tx_dropped += frames.len() as u64;
            return Ok(());
        };
        let mut out = [0u8; 13 * 32];
        for chunk in frames.chunks(32) {
            let mut n = 0;
            for f in chunk {
                n += codec::put(f, &mut out[n..]);
            }
            if write_all(&mut peer.stream, &out[..n]).is_err() {
                self.stats.tx_dropped += frames.len() as u64;
                self.drop_peer(false);
                return Ok(());
            }
        }
        self.stats.tx_frames += frames.len() as u64;
        Ok(())
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(f) = self.parse() {
                self.stats.rx_frames += 1;
                return Ok(Some(f));
            }
            self.police();
            if self.peer.is_none() {
                match self.role {
                    Role::Server { .. } => {
                        if self.try_accept()? {
                            continue;
                        }
                    }
                    Role::Client { .. } => self.try_connect()?,
                }
            } else if self.fill()? {
                continue;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            let fd = match (&self.peer, &self.role) {
                (Some(p), _) => p.stream.as_raw_fd(),
                (None, Role::Server { listener }) => listener.as_raw_fd(),
                (None, Role::Client { .. }) => {
                    // Nothing to wait on until the next reconnection attempt.
                    std::thread::sleep(left.min(Duration::from_millis(50)));
                    continue;
                }
            };
            // A server with a peer wakes at least every REFUSE_EVERY to police it.
            let left = match (&self.peer, &self.role) {
                (Some(_), Role::Server { .. }) => left.min(REFUSE_EVERY),
                _ => left,
            };
            if !wait::readable(fd, left).map_err(|e| BusError::io(&self.uri, "wait for data", e))?
                && Instant::now() >= deadline
            {
                return Ok(None);
            }
        }
    }

    fn stats(&self) -> BusStats {
        self.stats
    }

    fn batches(&self) -> bool {
        true
    }

    fn never_connected(&self) -> bool {
        matches!(self.role, Role::Server { .. }) && self.stats.connects == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn server() -> (CannelloniTcp, String) {
        let s = CannelloniTcp::listen("srv", "127.0.0.1:0").expect("listen");
        let addr = s.local_addr().expect("addr").to_string();
        (s, addr)
    }

    #[test]
    fn client_and_server_exchange_frames_both_ways() {
        let (mut srv, addr) = server();
        let mut cli = CannelloniTcp::connect("cli", &addr).expect("connect");
        cli.send_batch(&[CanFrame::new(0x80, &[1, 2]), CanFrame::new(0x101, &[9; 8])])
            .expect("send");
        assert_eq!(
            srv.recv_timeout(Duration::from_secs(2)).expect("rx"),
            Some(CanFrame::new(0x80, &[1, 2]))
        );
        assert_eq!(
            srv.recv_timeout(Duration::from_secs(2)).expect("rx"),
            Some(CanFrame::new(0x101, &[9; 8]))
        );
        srv.send(&CanFrame::new(0x701, &[1, 0, 30, 4]))
            .expect("send");
        assert_eq!(
            cli.recv_timeout(Duration::from_secs(2)).expect("rx"),
            Some(CanFrame::new(0x701, &[1, 0, 30, 4]))
        );
    }

    /// Runs `script` as another user (uid nobody) with `args`; `None` where
    /// this process cannot (only root can).
    fn as_stranger(script: &str, args: &[String]) -> Option<std::process::Child> {
        if dex_runtime::peer::my_uid() != 0 {
            eprintln!("skipped: playing another user (setpriv) needs root");
            return None;
        }
        let child = std::process::Command::new("setpriv")
            .args([
                "--reuid=65534",
                "--regid=65534",
                "--clear-groups",
                "/usr/bin/python3",
                "-c",
                script,
            ])
            .args(args)
            .stdout(std::process::Stdio::piped())
            .spawn()
            .expect("setpriv");
        Some(child)
    }

    #[test]
    fn another_users_connection_is_closed_unread_and_ours_is_served() {
        let (mut srv, addr) = server();
        let port = srv.local_addr().expect("addr").port();
        // A stranger connects, sends a valid banner and frame, and waits.
        let mut frame = [0u8; 16];
        let n = codec::put(&CanFrame::new(0x80, &[3, 0]), &mut frame);
        let bytes: String = BANNER
            .iter()
            .chain(&frame[..n])
            .map(|b| format!("{b:02x}"))
            .collect();
        let script = "import socket,sys,time\ns=socket.create_connection(('127.0.0.1',int(sys.argv[1])))\ns.sendall(bytes.fromhex(sys.argv[2]))\ntime.sleep(1.0)";
        let Some(mut stranger) = as_stranger(script, &[port.to_string(), bytes]) else {
            return;
        };
        let t0 = Instant::now();
        while srv.stats().foreign == 0 && t0.elapsed() < Duration::from_secs(5) {
            assert_eq!(
                srv.recv_timeout(Duration::from_millis(20)).expect("rx"),
                None
            );
        }
        let _ = stranger.wait();
        assert_eq!(
            srv.stats().foreign,
            1,
            "the stranger's connection was not refused"
        );
        assert_eq!((srv.stats().connects, srv.stats().rx_frames), (0, 0));
        let mut ours = CannelloniTcp::connect("cli", &addr).expect("connect");
        ours.send(&CanFrame::new(0x80, &[4, 0])).expect("send");
        assert_eq!(
            srv.recv_timeout(Duration::from_secs(2)).expect("rx"),
            Some(CanFrame::new(0x80, &[4, 0]))
        );
    }

    #[test]
    fn a_client_whose_server_port_another_user_holds_refuses_naming_it() {
        let port = TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .expect("a free port")
            .port();
        let script = "import socket,sys,time\nl=socket.socket()\nl.bind(('127.0.0.1',int(sys.argv[1])))\nl.listen()\nprint('up',flush=True)\nc,_=l.accept()\nc.sendall(b'CANNELLONIv1')\ntime.sleep(1.0)";
        let Some(mut stranger) = as_stranger(script, &[port.to_string()]) else {
            return;
        };
        let addr = format!("127.0.0.1:{port}");
        let mut up = [0u8; 3];
        let said = stranger.stdout.as_mut().map(|o| o.read_exact(&mut up));
        assert!(
            matches!(said, Some(Ok(()))),
            "the stranger's server did not start"
        );
        let e = CannelloniTcp::connect("cli", &addr).expect_err("a stranger's server");
        let _ = stranger.kill();
        let _ = stranger.wait();
        let text = e.to_string();
        assert!(text.contains("uid 65534") && text.contains(&addr), "{text}");
    }

    #[test]
    fn wrong_banner_is_disconnected_and_the_next_peer_served() {
        let (mut srv, addr) = server();
        let mut bad = TcpStream::connect(&addr).expect("connect");
        bad.write_all(b"HELLOWORLD!!").expect("write");
        assert_eq!(
            srv.recv_timeout(Duration::from_millis(300)).expect("rx"),
            None
        );
        assert_eq!(srv.stats().corrupt, 1);
        assert!(!srv.connected());
        let mut good = CannelloniTcp::connect("cli", &addr).expect("connect");
        good.send(&CanFrame::new(0x80, &[7, 0])).expect("send");
        assert_eq!(
            srv.recv_timeout(Duration::from_secs(2)).expect("rx"),
            Some(CanFrame::new(0x80, &[7, 0]))
        );
        assert_eq!(srv.stats().connects, 2);
    }

    #[test]
    fn a_client_that_never_sends_its_banner_is_dropped_and_the_next_served() {
        let (mut srv, addr) = server();
        assert!(srv.never_connected());
        let _idle = TcpStream::connect(&addr).expect("connect idle");
        // The idle client is taken, then dropped after the banner timeout.
        let t0 = Instant::now();
        while srv.connects() == 0 || srv.connected() {
            assert_eq!(
                srv.recv_timeout(Duration::from_millis(50)).expect("rx"),
                None
            );
            assert!(t0.elapsed() < BANNER_TIMEOUT * 3, "idle peer kept");
        }
        assert!(t0.elapsed() >= BANNER_TIMEOUT, "{:?}", t0.elapsed());
        assert!(!srv.never_connected());
        assert_eq!(srv.stats().foreign, 1);
        let mut good = CannelloniTcp::connect("cli", &addr).expect("connect");
        good.send(&CanFrame::new(0x80, &[7, 0])).expect("send");
        assert_eq!(
            srv.recv_timeout(Duration::from_secs(2)).expect("rx"),
            Some(CanFrame::new(0x80, &[7, 0]))
        );
    }

    #[test]
    fn a_second_connection_is_closed_not_queued() {
        let (mut srv, addr) = server();
        let mut first = CannelloniTcp::connect("cli", &addr).expect("connect");
        first.send(&CanFrame::new(0x80, &[1, 0])).expect("send");
        assert!(
            srv.recv_timeout(Duration::from_secs(2))
                .expect("rx")
                .is_some()
        );
        let mut second = TcpStream::connect(&addr).expect("connect second");
        second
            .set_read_timeout(Some(Duration::from_secs(2)))
            .expect("timeout");
        let reader = std::thread::spawn(move || {
            let mut buf = [0u8; 64];
            // The server closes it without a banner: end of stream.
            second.read(&mut buf)
        });
        let t0 = Instant::now();
        while srv.stats().foreign == 0 && t0.elapsed() < Duration::from_secs(2) {
            first.send(&CanFrame::new(0x80, &[2, 0])).expect("send");
            let _ = srv.recv_timeout(Duration::from_millis(20)).expect("rx");
        }
        assert_eq!(srv.stats().foreign, 1);
        let read = reader.join().expect("reader");
        assert!(
            matches!(read, Ok(0)),
            "the second client was not closed: {read:?}"
        );
        // The first peer is still served.
        first.send(&CanFrame::new(0x80, &[3, 0])).expect("send");
        let mut got = None;
        while let Some(f) = srv.recv_timeout(Duration::from_millis(200)).expect("rx") {
            got = Some(f);
        }
        assert_eq!(got, Some(CanFrame::new(0x80, &[3, 0])));
        assert_eq!(srv.stats().connects, 1);
    }

    #[test]
    fn split_records_are_reassembled() {
        let (mut srv, addr) = server();
        let mut raw = TcpStream::connect(&addr).expect("connect");
        raw.set_nodelay(true).expect("nodelay");
        raw.write_all(BANNER).expect("banner");
        let bytes = [0u8, 0, 0x01, 0x80, 8, 1, 2, 3, 4, 5, 6, 7, 8];
        raw.write_all(&bytes[..3]).expect("part 1");
        assert_eq!(
            srv.recv_timeout(Duration::from_millis(50)).expect("rx"),
            None
        );
        raw.write_all(&bytes[3..]).expect("part 2");
        assert_eq!(
            srv.recv_timeout(Duration::from_secs(2)).expect("rx"),
            Some(CanFrame::new(0x180, &[1, 2, 3, 4, 5, 6, 7, 8]))
        );
    }
}
