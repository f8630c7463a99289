//! Who is at the other end of a loopback socket: the one place the set asks
//! the kernel which user owns a local UDP sender or TCP peer.
//!
//! Any local user can send to a loopback port, and a port a process of the
//! set gave up (hand_ctl restarting) can be bound by anyone. An address
//! says nothing about who sent; the kernel's socket table does. Every
//! loopback transport of the set (the hand bus on both ends, the TUIO
//! listener) asks [`PeerCheck`] about each datagram's sender and each
//! stream's peer, and drops what another user's socket sent.
//!
//! How: one `NETLINK_SOCK_DIAG` socket per transport and an `inet_diag`
//! exact lookup (`SOCK_DIAG_BY_FAMILY`, one socket id, no dump) per
//! question; the reply's `idiag_uid` is the owner of the socket that sends
//! from that address (UDP), or that holds that end of the connection
//! (TCP). The request and the reply are fixed-size and live in the
//! [`PeerCheck`]: a lookup does not allocate, and costs two system calls
//! (measured: `cargo bench -p dex_runtime --bench peer_lookup`, a few µs;
//! docs/architecture.md has the figures), so the hand bus checks every
//! datagram, including in the servo's hard loop. The field's crates
//! (`netlink-packet-sock-diag` over `netlink-sys`) build each message as an
//! owned value with vectors of attributes: an allocation per datagram in
//! that loop, for a request of 72 bytes whose layout the kernel fixed.
//!
//! What this cannot see: a non-loopback sender (a CAN gateway or a tablet
//! on the LAN) is on another machine, so its transport is governed by its
//! configured address (or allow-list) alone; and a datagram still queued
//! from a socket that was closed is judged by whoever holds its port at the
//! moment it is read (the kernel keeps no sender identity with a datagram).
//! Sockets sharing a port with `SO_REUSEPORT` must all belong to one user
//! (the kernel enforces it), so a stranger cannot hide behind ours.

use std::io;
use std::net::{IpAddr, SocketAddr};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};

/// `<linux/sock_diag.h>`: `SOCK_DIAG_BY_FAMILY`.
const SOCK_DIAG_BY_FAMILY: u16 = 20;
/// `<linux/netlink.h>`: `NETLINK_SOCK_DIAG`.
const NETLINK_SOCK_DIAG: libc::c_int = 4;
/// `<linux/inet_diag.h>`: `INET_DIAG_NOCOOKIE` (both words).
const NO_COOKIE: u32 = u32::MAX;
/// `nlmsghdr` (16) + `inet_diag_req_v2` (8 + 48-byte `inet_diag_sockid`).
const REQUEST_LEN: usize = 16 + 8 + 48;
/// Offset of `idiag_uid` in a reply: `nlmsghdr` (16), then
/// `inet_diag_msg`'s family/state/timer/retrans (4), its socket id (48),
/// expires, rqueue, wqueue (12).
const UID_AT: usize = 16 + 4 + 48 + 12;
/// Offset of `idiag_inode`, right after the uid.
const INODE_AT: usize = UID_AT + 4;
/// Room for one reply (`inet_diag_msg` is 72 bytes; no attributes are asked for).
const REPLY_ROOM: usize = 512;

/// The transport a socket is of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// A UDP socket.
    Udp,
    /// A TCP socket.
    Tcp,
}

impl Transport {
    fn protocol(self) -> u8 {
        match self {
            Transport::Udp => libc::IPPROTO_UDP as u8,
            Transport::Tcp => libc::IPPROTO_TCP as u8,
        }
    }

    /// `udp` or `tcp`, for messages.
    pub fn name(self) -> &'static str {
        match self {
            Transport::Udp => "UDP",
            Transport::Tcp => "TCP",
        }
    }
}

/// The kernel's answer about one socket.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SocketOwner {
    /// The user owning the socket (the uid that created it).
    pub uid: u32,
    /// The socket's inode (`socket:[N]` in `/proc/PID/fd`).
    pub inode: u32,
}

/// Who sent a datagram or holds the other end of a connection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Peer {
    /// A socket of this user.
    Ours,
    /// A socket of another user: never obeyed.
    Stranger {
        /// Its owner.
        uid: u32,
    },
    /// No socket holds that address any more (the sender closed it):
    /// nobody vouches for the datagram, so it is dropped like a stranger's.
    Gone,
    /// Not a loopback address: the kernel cannot say, so the transport's
    /// configured address or allow-list governs it.
    Remote,
}

impl Peer {
    /// Whether the peer may be heard, given that a remote peer has already
    /// passed its transport's address check.
    pub fn admitted(self) -> bool {
        matches!(self, Peer::Ours | Peer::Remote)
    }
}

/// Failures of the lookup itself (not of the peer).
#[derive(Debug, thiserror::Error)]
pub enum PeerError {
    /// The netlink socket could not be made or used.
    #[error(
        "ask the kernel who owns a socket (NETLINK_SOCK_DIAG): {what}: {source}; the set needs the kernel's socket diagnostics (inet_diag, udp_diag, tcp_diag) to refuse other users' datagrams on loopback"
    )]
    Netlink {
        /// What was being done.
        what: &'static str,
        /// The OS error.
        source: io::Error,
    },
    /// The kernel answered something that is not a socket.
    #[error("the kernel's socket diagnostics answered a malformed message ({0})")]
    Malformed(&'static str),
    /// Socket ids of two families in one question.
    #[error("cannot look up a socket between {0} and {1}: one is IPv4, the other IPv6")]
    MixedFamilies(SocketAddr, SocketAddr),
}

/// Whether `ip` is a loopback address (127.0.0.0/8, ::1, or ::ffff:127.x):
/// a sender the kernel's socket table knows.
pub fn is_loopback(ip: IpAddr) -> bool {
    match ip {
        IpAddr::V4(v4) => v4.is_loopback(),
        IpAddr::V6(v6) => {
            v6.is_loopback() || v6.to_ipv4_mapped().is_some_and(|v4| v4.is_loopback())
        }
    }
}

/// This process's effective uid.
pub fn my_uid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// A netlink socket for owner lookups, with its request and reply buffers.
#[derive(Debug)]
pub struct PeerCheck {
    fd: OwnedFd,
    seq: u32,
    me: u32,
    request: [u8; REQUEST_LEN],
    reply: [u8; REPLY_ROOM],
}

impl PeerCheck {
    /// Opens the netlink socket and proves it answers (a lookup of a socket
    /// of its own), so a kernel without socket diagnostics is refused at
    /// start-up rather than at the first datagram.
    pub fn new() -> Result<Self, PeerError> {
        let nl = |what, source| PeerError::Netlink { what, source };
        // SAFETY: plain socket(2) call; the result is checked.
        let fd = unsafe {
            libc::socket(
                libc::AF_NETLINK,
                libc::SOCK_DGRAM | libc::SOCK_CLOEXEC,
                NETLINK_SOCK_DIAG,
            )
        };
        if fd < 0 {
            return Err(nl("open the socket", io::Error::last_os_error()));
        }
        // SAFETY: fd is a fresh descriptor that nothing else owns.
        let fd = unsafe { OwnedFd::from_raw_fd(fd) };
        // The kernel answers while the request is sent; the timeout only
        // bounds a kernel that does not.
        let tv = libc::timeval {
            tv_sec: 1,
            tv_usec: 0,
        };
        // SAFETY: a valid timeval of the size passed.
        let r = unsafe {
            libc::setsockopt(
                fd.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_RCVTIMEO,
                (&raw const tv).cast(),
                size_of::<libc::timeval>() as libc::socklen_t,
            )
        };
        if r != 0 {
            return Err(nl("set its receive timeout", io::Error::last_os_error()));
        }
        let mut check = Self {
            fd,
            seq: 0,
            me: my_uid(),
            request: [0; REQUEST_LEN],
            reply: [0; REPLY_ROOM],
        };
        check.self_test()?;
        Ok(check)
    }

    fn self_test(&mut self) -> Result<(), PeerError> {
        let nl = |what, source| PeerError::Netlink { what, source };
        let probe = std::net::UdpSocket::bind("127.0.0.1:0")
            .and_then(|s| s.local_addr().map(|a| (s, a)))
            .map_err(|e| nl("bind a probe socket", e));
        let (_probe, at) = probe?;
        match self.lookup(Transport::Udp, at, SocketAddr::from(([0, 0, 0, 0], 0)))? {
            Some(o) if o.uid == self.me => Ok(()),
            Some(_) | None => Err(nl(
                "find a socket of its own",
                io::Error::new(io::ErrorKind::NotFound, "the lookup did not find it"),
            )),
        }
    }

    /// This process's effective uid.
    pub fn me(&self) -> u32 {
        self.me
    }

    /// The sender of a UDP datagram from `from` that arrived on our
    /// socket at `to` (a lookup for a loopback `from`; no system call for
    /// any other).
    pub fn udp_sender(&mut self, from: SocketAddr, to: SocketAddr) -> Result<Peer, PeerError> {
        self.judge(Transport::Udp, from, to)
    }

    /// The other end of a TCP connection whose remote address is `remote`
    /// and ours `local`.
    pub fn tcp_peer(&mut self, remote: SocketAddr, local: SocketAddr) -> Result<Peer, PeerError> {
        self.judge(Transport::Tcp, remote, local)
    }

    fn judge(
        &mut self,
        t: Transport,
        at: SocketAddr,
        other: SocketAddr,
    ) -> Result<Peer, PeerError> {
        if !is_loopback(at.ip()) {
            return Ok(Peer::Remote);
        }
        Ok(match self.lookup(t, at, other)? {
            Some(o) if o.uid == self.me => Peer::Ours,
            Some(o) => Peer::Stranger { uid: o.uid },
            None => Peer::Gone,
        })
    }

    /// The socket whose own address is `at`: for UDP the one that receives
    /// (and sends) there, connected to `other` or to nobody (`other` may be
    /// `0.0.0.0:0`); for TCP the one connected from `at` to `other`, or
    /// listening at `at` when `other` is `0.0.0.0:0`. `None` when there is
    /// none.
    pub fn lookup(
        &mut self,
        t: Transport,
        at: SocketAddr,
        other: SocketAddr,
    ) -> Result<Option<SocketOwner>, PeerError> {
        let (at, other) = same_family(at, other)?;
        self.seq = self.seq.wrapping_add(1);
        self.fill_request(t, at, other);
        let nl = |what, source| PeerError::Netlink { what, source };
        // SAFETY: sends the initialised request buffer of its own length;
        // the kernel is the default destination of an unbound netlink socket.
        let sent = unsafe {
            libc::send(
                self.fd.as_raw_fd(),
                self.request.as_ptr().cast(),
                REQUEST_LEN,
                0,
            )
        };
        if sent < 0 {
            return Err(nl("send the lookup", io::Error::last_os_error()));
        }
        loop {
            // SAFETY: receives into the reply buffer, at most its length.
            let n = unsafe {
                libc::recv(
                    self.fd.as_raw_fd(),
                    self.reply.as_mut_ptr().cast(),
                    REPLY_ROOM,
                    0,
                )
            };
            if n < 0 {
                let e = io::Error::last_os_error();
                if e.kind() == io::ErrorKind::Interrupted {
                    continue;
                }
                return Err(nl("read the answer", e));
            }
            let n = n as usize;
            if n < 20 {
                return Err(PeerError::Malformed("shorter than a netlink header"));
            }
            let seq = u32::from_ne_bytes(word(&self.reply, 8));
            if seq != self.seq {
                continue; // the answer to an earlier lookup that timed out
            }
            let kind = u16::from_ne_bytes([self.reply[4], self.reply[5]]);
            if kind == libc::NLMSG_ERROR as u16 {
                let errno = -i32::from_ne_bytes(word(&self.reply, 16));
                return match errno {
                    libc::ENOENT => Ok(None),
                    _ => Err(nl(
                        "look the socket up",
                        io::Error::from_raw_os_error(errno),
                    )),
                };
            }
            if kind != SOCK_DIAG_BY_FAMILY || n < INODE_AT + 4 {
                return Err(PeerError::Malformed("not an inet_diag_msg"));
            }
            return Ok(Some(SocketOwner {
                uid: u32::from_ne_bytes(word(&self.reply, UID_AT)),
                inode: u32::from_ne_bytes(word(&self.reply, INODE_AT)),
            }));
        }
    }

    /// Writes the request: `nlmsghdr`, then `inet_diag_req_v2` with one
    /// socket id. The kernel looks UDP sockets up by the destination side
    /// of the id and TCP sockets by its source side (`udp_diag.c` says
    /// "src and dst are swapped for historical reasons").
    fn fill_request(&mut self, t: Transport, at: SocketAddr, other: SocketAddr) {
        let (src, dst) = match t {
            Transport::Udp => (other, at),
            Transport::Tcp => (at, other),
        };
        let r = &mut self.request;
        r.fill(0);
        r[0..4].copy_from_slice(&(REQUEST_LEN as u32).to_ne_bytes());
        r[4..6].copy_from_slice(&SOCK_DIAG_BY_FAMILY.to_ne_bytes());
        r[6..8].copy_from_slice(&(libc::NLM_F_REQUEST as u16).to_ne_bytes());
        r[8..12].copy_from_slice(&self.seq.to_ne_bytes());
        // inet_diag_req_v2
        r[16] = if at.is_ipv4() {
            libc::AF_INET as u8
        } else {
            libc::AF_INET6 as u8
        };
        r[17] = t.protocol();
        r[20..24].copy_from_slice(&u32::MAX.to_ne_bytes()); // every state
        // inet_diag_sockid: ports big-endian, addresses in network order.
        let id = &mut r[24..72];
        id[0..2].copy_from_slice(&src.port().to_be_bytes());
        id[2..4].copy_from_slice(&dst.port().to_be_bytes());
        put_ip(&mut id[4..20], src.ip());
        put_ip(&mut id[20..36], dst.ip());
        // idiag_if 0 (any), then the cookie "none".
        id[40..44].copy_from_slice(&NO_COOKIE.to_ne_bytes());
        id[44..48].copy_from_slice(&NO_COOKIE.to_ne_bytes());
    }
}

fn word(b: &[u8], at: usize) -> [u8; 4] {
    [b[at], b[at + 1], b[at + 2], b[at + 3]]
}

fn put_ip(out: &mut [u8], ip: IpAddr) {
    match ip {
        IpAddr::V4(v4) => out[..4].copy_from_slice(&v4.octets()),
        IpAddr::V6(v6) => out[..16].copy_from_slice(&v6.octets()),
    }
}

/// Both addresses in one family (a v4-mapped IPv6 address counts as IPv4,
/// which is how the kernel keeps it; an unspecified `other` takes `at`'s).
fn same_family(at: SocketAddr, other: SocketAddr) -> Result<(SocketAddr, SocketAddr), PeerError> {
    let canon = |a: SocketAddr| match a.ip() {
        IpAddr::V6(v6) => match v6.to_ipv4_mapped() {
            Some(v4) => SocketAddr::new(IpAddr::V4(v4), a.port()),
            None => a,
        },
        IpAddr::V4(_) => a,
    };
    let (at, mut other) = (canon(at), canon(other));
    if other.ip().is_unspecified() {
        let unspec = if at.is_ipv4() {
            IpAddr::from([0u8, 0, 0, 0])
        } else {
            IpAddr::from([0u16; 8])
        };
        other = SocketAddr::new(unspec, other.port());
    }
    if at.is_ipv4() != other.is_ipv4() {
        return Err(PeerError::MixedFamilies(at, other));
    }
    Ok((at, other))
}

/// Who holds a local port: the owner, and the process when `/proc` shows it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Holder {
    /// The owner of the socket.
    pub uid: u32,
    /// A process with the socket open and its name, when this user may see it.
    pub process: Option<(u32, String)>,
}

impl core::fmt::Display for Holder {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "uid {}", self.uid)?;
        if self.uid == my_uid() {
            write!(f, " (this user)")?;
        }
        if let Some((pid, name)) = &self.process {
            write!(f, ", process {pid} ({name})")?;
        }
        Ok(())
    }
}

/// Who holds `at` (a UDP socket bound there, or a TCP socket listening
/// there), if anyone: for the message of a bind that failed.
pub fn holder(t: Transport, at: SocketAddr) -> Option<Holder> {
    let mut check = PeerCheck::new().ok()?;
    let owner = check
        .lookup(t, at, SocketAddr::from(([0, 0, 0, 0], 0)))
        .ok()
        .flatten()
        .or_else(|| {
            // Bound to the wildcard address rather than to `at`'s.
            let any = if at.is_ipv4() {
                IpAddr::from([0u8, 0, 0, 0])
            } else {
                IpAddr::from([0u16; 8])
            };
            check
                .lookup(t, SocketAddr::new(any, at.port()), SocketAddr::new(any, 0))
                .ok()
                .flatten()
        })?;
    Some(Holder {
        uid: owner.uid,
        process: process_with_socket(owner.inode),
    })
}

/// A process that has socket `inode` open, by a walk of `/proc/*/fd`
/// (only the processes this user may inspect).
fn process_with_socket(inode: u32) -> Option<(u32, String)> {
    let needle = format!("socket:[{inode}]");
    for entry in std::fs::read_dir("/proc").ok()?.flatten() {
        let Some(pid) = entry
            .file_name()
            .to_str()
            .and_then(|s| s.parse::<u32>().ok())
        else {
            continue;
        };
        let Ok(fds) = std::fs::read_dir(entry.path().join("fd")) else {
            continue;
        };
        for fd in fds.flatten() {
            if std::fs::read_link(fd.path()).is_ok_and(|l| l.as_os_str() == needle.as_str()) {
                let name = std::fs::read_to_string(entry.path().join("comm"))
                    .map(|s| s.trim().to_string())
                    .unwrap_or_default();
                return Some((pid, name));
            }
        }
    }
    None
}

/// The error of a failed bind of `at`, naming who holds the port when the
/// kernel says (another user's socket in particular); `what` is the socket's
/// role (`the hand bus`, `the TUIO socket`).
pub fn bind_error(t: Transport, at: SocketAddr, what: &str, e: io::Error) -> io::Error {
    if e.kind() != io::ErrorKind::AddrInUse {
        return io::Error::new(
            e.kind(),
            format!("cannot bind {what} to {} {at}: {e}", t.name()),
        );
    }
    let msg = match holder(t, at) {
        Some(h) if h.uid != my_uid() => format!(
            "cannot bind {what} to {} {at}: the port is held by a socket of another user, {h}; refusing to start beside it (a stranger on our port could be taken for this process): stop that process, or configure another port",
            t.name()
        ),
        Some(h) => format!(
            "cannot bind {what} to {} {at}: the port is in use by {h}; stop it or configure another port",
            t.name()
        ),
        None => format!("cannot bind {what} to {} {at}: {e}", t.name()),
    };
    io::Error::new(e.kind(), msg)
}

#[cfg(test)]
mod tests {
    use std::net::{TcpListener, TcpStream, UdpSocket};
    use std::os::unix::fs::MetadataExt;

    use super::*;

    fn inode_of(fd: &impl AsRawFd) -> u32 {
        let meta = std::fs::metadata(format!("/proc/self/fd/{}", fd.as_raw_fd())).expect("fd");
        meta.ino() as u32
    }

    #[test]
    fn a_udp_sender_is_found_by_its_own_address() {
        let mut check = PeerCheck::new().expect("netlink");
        let tx = UdpSocket::bind("127.0.0.1:0").expect("tx");
        let rx = UdpSocket::bind("127.0.0.1:0").expect("rx");
        let (from, to) = (tx.local_addr().expect("a"), rx.local_addr().expect("a"));
        let owner = check
            .lookup(Transport::Udp, from, to)
            .expect("lookup")
            .expect("found");
        assert_eq!(
            owner.inode,
            inode_of(&tx),
            "the sender's socket, not the receiver's"
        );
        assert_eq!(owner.uid, my_uid());
        assert_eq!(check.udp_sender(from, to).expect("judge"), Peer::Ours);
        drop(tx);
        assert_eq!(check.udp_sender(from, to).expect("judge"), Peer::Gone);
    }

    #[test]
    fn a_tcp_peer_is_the_other_end_of_the_connection() {
        let mut check = PeerCheck::new().expect("netlink");
        let l = TcpListener::bind("127.0.0.1:0").expect("listen");
        let c = TcpStream::connect(l.local_addr().expect("a")).expect("connect");
        let (a, remote) = l.accept().expect("accept");
        let owner = check
            .lookup(Transport::Tcp, remote, a.local_addr().expect("a"))
            .expect("lookup")
            .expect("found");
        assert_eq!(owner.inode, inode_of(&c));
        let back = check
            .lookup(Transport::Tcp, a.local_addr().expect("a"), remote)
            .expect("lookup")
            .expect("found");
        assert_eq!(back.inode, inode_of(&a));
    }

    #[test]
    fn remote_addresses_are_not_looked_up() {
        let mut check = PeerCheck::new().expect("netlink");
        let from: SocketAddr = "192.0.2.7:4000".parse().expect("addr");
        let to: SocketAddr = "127.0.0.1:3333".parse().expect("addr");
        assert_eq!(check.udp_sender(from, to).expect("judge"), Peer::Remote);
        assert!(is_loopback("::ffff:127.0.0.2".parse().expect("ip")));
        assert!(!is_loopback("::ffff:192.0.2.1".parse().expect("ip")));
    }

    #[test]
    fn a_bind_refused_names_the_holder() {
        let held = UdpSocket::bind("127.0.0.1:0").expect("bind");
        let at = held.local_addr().expect("a");
        let e = UdpSocket::bind(at).expect_err("in use");
        let e = bind_error(Transport::Udp, at, "the test socket", e);
        let text = e.to_string();
        assert!(text.contains(&format!("uid {}", my_uid())), "{text}");
        assert!(text.contains(&std::process::id().to_string()), "{text}");
    }
}
