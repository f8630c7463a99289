//! The UDP socket TUIO arrives on. It binds loopback by default
//! ([`super::config::DEFAULT_TUIO_ADDR`]); another address only when the
//! caller passes one (`--tuio`, the manifest's `teleop.tuio`) together with
//! an allow-list of the trackers' addresses (`teleop.tuio_allow`).
//!
//! Who may drive: a datagram from a loopback address is taken only when
//! the socket that sent it belongs to this user (the kernel's socket table,
//! [`dex_runtime::peer`]; the web server forwarding a touch page runs as
//! this user); one from any other address only when the allow-list holds
//! it. Everything else is dropped before it is decoded and counted
//! ([`TuioListener::strangers`], `stranger` in `teleop/state` and
//! `dexctl teleop`).
//!
//! The mapper loop waits on "a datagram arrived or the next tick is due":
//! [`TuioListener::recv_until`] returns the next datagram, or `None` once the
//! deadline passes, so the loop steps on a frame at once and on its tick
//! otherwise. One socket, one thread, nothing to multiplex: the socket is
//! non-blocking and the wait is `ppoll(2)` on it with the time left to the
//! deadline in nanoseconds, a high-resolution timer. (A read timeout,
//! `SO_RCVTIMEO`, would serve too, but the kernel rounds it up to whole
//! jiffies — 4 ms at `CONFIG_HZ=250` — so 10 ms ticks came 12 or 16 ms
//! apart.)

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::{AsRawFd, RawFd};
use std::time::{Duration, Instant};

use dex_runtime::peer::{self, PeerCheck, Transport};

use super::config::AllowNet;

/// Largest datagram accepted (the UDP maximum); longer ones are truncated
/// by the kernel and then fail to decode, which the decoder counts.
pub const MAX_DATAGRAM: usize = 65_536;

/// A bound TUIO socket.
#[derive(Debug)]
pub struct TuioListener {
    socket: UdpSocket,
    local: SocketAddr,
    /// Who sent each loopback datagram.
    check: PeerCheck,
    /// The non-loopback senders admitted (empty on a loopback bind).
    allow: Vec<AllowNet>,
    strangers: u64,
    buf: Vec<u8>,
}

/// A datagram from [`TuioListener::recv_until`].
#[derive(Debug)]
pub struct Datagram<'a> {
    pub bytes: &'a [u8],
    pub from: SocketAddr,
    /// When `recv` returned it (monotonic).
    pub at: Instant,
}

impl TuioListener {
    /// Binds `addr` (port 0: an ephemeral port, see [`Self::local_addr`]),
    /// admitting non-loopback senders in `allow`. A non-loopback `addr`
    /// without an allow-list is refused: any host of the network could
    /// drive the robot.
    pub fn bind(addr: SocketAddr, allow: &[AllowNet]) -> io::Result<Self> {
        if !peer::is_loopback(addr.ip()) && allow.is_empty() {
            return Err(io::Error::new(
                io::ErrorKind::PermissionDenied,
                format!(
                    "refusing to listen for TUIO on {addr} with no allow-list: any host that reaches it could drive the robot; name the tablets that may, e.g. `[teleop] tuio_allow = [\"192.0.2.7\", \"192.0.2.0/24\"]` in the manifest (or --tuio-allow 192.0.2.7), or listen on loopback"
                ),
            ));
        }
        let socket = UdpSocket::bind(addr)
            .map_err(|e| peer::bind_error(Transport::Udp, addr, "the TUIO socket", e))?;
        socket.set_nonblocking(true)?;
        let local = socket.local_addr()?;
        let check = PeerCheck::new().map_err(|e| io::Error::other(e.to_string()))?;
        Ok(Self {
            socket,
            local,
            check,
            allow: allow.to_vec(),
            strangers: 0,
            buf: vec![0; MAX_DATAGRAM],
        })
    }

    /// Datagrams dropped unread: sent by another user's socket (or one
    /// already closed) on loopback, or from an address not allowed.
    pub fn strangers(&self) -> u64 {
        self.strangers
    }

    /// Whether a datagram from `from` may be decoded.
    fn admitted(&mut self, from: SocketAddr) -> io::Result<bool> {
        if !peer::is_loopback(from.ip()) {
            return Ok(self.allow.iter().any(|n| n.contains(from.ip())));
        }
        self.check
            .udp_sender(from, self.local)
            .map(|p| p.admitted())
            .map_err(|e| io::Error::other(e.to_string()))
    }

    /// The address actually bound.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// The next datagram, waiting at most until `deadline`; `Ok(None)` when
    /// it passed first (a deadline already past still takes a datagram
    /// that is waiting). Errors are the socket's, not the sender's.
    pub fn recv_until(&mut self, deadline: Instant) -> io::Result<Option<Datagram<'_>>> {
        loop {
            match self.socket.recv_from(&mut self.buf) {
                Ok((_, from)) if !self.admitted(from)? => {
                    self.strangers += 1;
                    continue;
                }
                Ok((n, from)) => {
                    return Ok(Some(Datagram {
                        bytes: &self.buf[..n],
                        from,
                        at: Instant::now(),
                    }));
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
                Err(e) if e.kind() == io::ErrorKind::Interrupted => return Ok(None),
                // A previous send_to on this socket that bounced; not ours to act on.
                Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => return Ok(None),
                Err(e) => return Err(e),
            }
            let left = deadline.saturating_duration_since(Instant::now());
            // Nothing waiting: past the deadline, or a signal (Ctrl-C)
            // interrupted the wait, the loop gets its tick.
            if left.is_zero() || !readable(self.socket.as_raw_fd(), left)? {
                return Ok(None);
            }
        }
    }
}

/// Waits until `fd` is readable or `timeout` passes (`ppoll`, nanosecond
/// timeout). False when the time passed or a signal interrupted the wait.
fn readable(fd: RawFd, timeout: Duration) -> io::Result<bool> {
    let ts = libc::timespec {
        tv_sec: libc::time_t::try_from(timeout.as_secs()).unwrap_or(libc::time_t::MAX),
        tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
    };
    let mut p = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one valid pollfd, count 1, a valid timespec, no signal mask.
    let r = unsafe { libc::ppoll(&mut p, 1, &ts, std::ptr::null()) };
    match r {
        0 => Ok(false),
        r if r > 0 => Ok(true),
        _ => {
            let e = io::Error::last_os_error();
            if e.kind() == io::ErrorKind::Interrupted {
                Ok(false)
            } else {
                Err(e)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;
    use crate::teleop::builder::{SetArgs, cursor_bundle};
    use crate::teleop::tuio::{CursorEvent, TuioDecoder};

    fn loopback() -> TuioListener {
        TuioListener::bind(SocketAddr::from(([127, 0, 0, 1], 0)), &[]).unwrap()
    }

    #[test]
    fn real_udp_datagrams_decode_into_cursors() {
        let mut l = loopback();
        let to = l.local_addr().unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let sets = [
            SetArgs::at(7, 0.25, 0.5),
            SetArgs::at(9, 0.75, 0.5).moving(0.1, 0.0),
        ];
        tx.send_to(&cursor_bundle(Some("pad@127.0.0.1"), &[7, 9], &sets, 1), to)
            .unwrap();
        tx.send_to(
            &cursor_bundle(Some("pad@127.0.0.1"), &[9], &sets[1..], 2),
            to,
        )
        .unwrap();
        let mut dec = TuioDecoder::new();
        let mut frames = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(5);
        while frames.len() < 2 {
            let d = l
                .recv_until(deadline)
                .unwrap()
                .expect("datagrams within 5 s");
            assert_eq!(d.from, tx.local_addr().unwrap());
            dec.feed(d.bytes, 0, &mut frames);
        }
        assert_eq!(frames[0].events.len(), 2);
        assert!(matches!(frames[1].events[0], CursorEvent::Removed(c) if c.key.session == 7));
        let live: Vec<_> = dec.cursors().collect();
        assert_eq!(live.len(), 1);
        assert_eq!((live[0].x, live[0].vx), (0.75, 0.1));
        assert_eq!(dec.source_name(live[0].key.source), Some("pad@127.0.0.1"));
    }

    #[test]
    fn recv_until_returns_none_when_the_deadline_passes() {
        let mut l = loopback();
        let deadline = Instant::now() + Duration::from_millis(20);
        assert!(l.recv_until(deadline).unwrap().is_none());
        assert!(Instant::now() >= deadline);
        // A deadline in the past polls.
        assert!(l.recv_until(deadline).unwrap().is_none());
    }

    #[test]
    fn the_wait_ends_at_the_deadline_not_at_a_jiffy() {
        // A socket read timeout is rounded up to whole jiffies (4 ms at
        // HZ=250, 10 ms at HZ=100): a 10 ms wait would end ≥ 2 ms late every
        // time. The median of 21 waits tells the wait's own timer from a
        // loaded machine's occasional late wake-up.
        let mut l = loopback();
        let mut late_us: Vec<u128> = (0..21)
            .map(|_| {
                let deadline = Instant::now() + Duration::from_millis(10);
                assert!(l.recv_until(deadline).unwrap().is_none());
                Instant::now().duration_since(deadline).as_micros()
            })
            .collect();
        late_us.sort_unstable();
        let median = late_us[late_us.len() / 2];
        assert!(
            median < 1_500,
            "a 10 ms wait ends {median} µs late at the median (all: {late_us:?})"
        );
    }

    #[test]
    fn a_waiting_datagram_is_taken_even_past_the_deadline() {
        let mut l = loopback();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        tx.send_to(b"x", l.local_addr().unwrap()).unwrap();
        // Wait for it to be queued, then poll with a past deadline.
        let until = Instant::now() + Duration::from_secs(5);
        let got = loop {
            if let Some(d) = l.recv_until(Instant::now()).unwrap() {
                break d.bytes.to_vec();
            }
            assert!(Instant::now() < until, "datagram never arrived");
            std::thread::yield_now();
        };
        assert_eq!(got, b"x");
    }
}
