//! `cannelloni:LOCAL_IP:PORT@REMOTE_IP:PORT`: CAN frames over UDP in the
//! cannelloni v2 format. A datagram is a 5-byte header (u8 version 2, u8 op
//! code 0 = DATA, u8 sequence number, u16 big-endian frame count) followed by
//! that many frame records ([`super::codec`]). Several frames share a datagram
//! when sent with [`CanBus::send_batch`].
//!
//! A datagram that does not parse completely is dropped whole and counted as
//! corrupt; gaps in the sequence numbers are counted as lost datagrams.
//!
//! Only the configured peer is heard: a datagram whose source address and
//! port are not exactly `REMOTE_IP:PORT` is dropped unread and counted in
//! [`BusStats::foreign`] (any local user can send to a loopback port; none
//! but the peer may drive the hand or speak for its nodes). On loopback the
//! address is not enough — while the peer restarts, another user can bind
//! its port — so every datagram's sender is also looked up in the kernel's
//! socket table ([`dex_runtime::peer`]) and one sent by another user's
//! socket (or by a socket already closed) is dropped and counted the same
//! way, before any of its frames is read. A non-loopback peer (a CAN
//! gateway) is governed by its configured address alone. Binding a port
//! that another user's socket holds fails, naming the holder.

use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;
use std::time::{Duration, Instant};

use dex_runtime::peer::{self, PeerCheck, Transport};
use heapless::Deque;

use super::codec::{self, Record};
use super::{BusError, BusStats, CanBus, CanFrame, wait};

const VERSION: u8 = 2;
const OP_DATA: u8 = 0;
const HEADER: usize = 5;
/// Datagrams stay under a typical Ethernet MTU.
const MAX_DATAGRAM: usize = 1400;
/// Frames received but not yet taken.
const RX_QUEUE: usize = 512;

/// The cannelloni UDP backend.
#[derive(Debug)]
pub struct CannelloniUdp {
    uri: String,
    socket: UdpSocket,
    /// The address bound, for the sender lookups.
    local: SocketAddr,
    remote: SocketAddr,
    /// Who sent each loopback datagram.
    check: PeerCheck,
    tx_seq: u8,
    rx_seq: Option<u8>,
    rx: Deque<CanFrame, RX_QUEUE>,
    tx_buf: [u8; MAX_DATAGRAM],
    rx_buf: [u8; 2048],
    stats: BusStats,
}

impl CannelloniUdp {
    /// Binds `local` and sends to `remote`.
    pub fn open(uri: &str, local: SocketAddr, remote: SocketAddr) -> Result<Self, BusError> {
        let socket = bind(uri, local)?;
        Self::from_socket(uri, socket, remote)
    }

    /// The bus on a socket the caller bound (with options of its own, or
    /// keeping a second handle to it), sending to `remote`.
    pub fn from_socket(uri: &str, socket: UdpSocket, remote: SocketAddr) -> Result<Self, BusError> {
        socket
            .set_nonblocking(true)
            .map_err(|e| BusError::io(uri, "set non-blocking", e))?;
        let local = socket
            .local_addr()
            .map_err(|e| BusError::io(uri, "read the bound address", e))?;
        let check = PeerCheck::new().map_err(|source| BusError::Peer {
            uri: uri.to_string(),
            source,
        })?;
        Ok(Self {
            uri: uri.to_string(),
            socket,
            local,
            remote,
            check,
            tx_seq: 0,
            rx_seq: None,
            rx: Deque::new(),
            tx_buf: [0; MAX_DATAGRAM],
            rx_buf: [0; 2048],
            stats: BusStats::default(),
        })
    }

    /// The local address actually bound (useful with port 0).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.socket.local_addr().ok()
    }

    fn send_datagram(&mut self, frames: &[CanFrame]) -> Result<(), BusError> {
        let n = encode_datagram(self.tx_seq, frames, &mut self.tx_buf);
        self.tx_seq = self.tx_seq.wrapping_add(1);
        match self.socket.send_to(&self.tx_buf[..n], self.remote) {
            Ok(_) => {
                self.stats.tx_frames += frames.len() as u64;
                Ok(())
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::ConnectionRefused
                ) =>
            {
                self.stats.tx_dropped += frames.len() as u64;
                Ok(())
            }
            Err(e) => Err(BusError::io(&self.uri, "send datagram", e)),
        }
    }

    /// Parses one datagram into the queue; false if it is corrupt.
    fn accept_datagram(&mut self, len: usize) -> bool {
        let b = &self.rx_buf[..len];
        if len < HEADER || b[0] != VERSION || b[1] != OP_DATA {
            return false;
        }
        let seq = b[2];
        let count = usize::from(u16::from_be_bytes([b[3], b[4]]));
        // Validate the whole datagram before taking any frame from it.
        let mut pos = HEADER;
        for _ in 0..count {
            match codec::take(&b[pos..]) {
                Record::Frame { used, .. } | Record::Fd { used } => pos += used,
                Record::Incomplete | Record::Corrupt => return false,
            }
        }
        if pos != len {
            return false;
        }
        if let Some(last) = self.rx_seq {
            let gap = seq.wrapping_sub(last.wrapping_add(1));
            if gap != 0 && gap < 128 {
                self.stats.lost += u64::from(gap);
            }
        }
        self.rx_seq = Some(seq);
        let mut pos = HEADER;
        for _ in 0..count {
            match codec::take(&self.rx_buf[pos..len]) {
                Record::Frame { frame, used } => {
                    pos += used;
                    if self.rx.push_back(frame).is_err() {
                        self.stats.lost += 1;
                    }
                }
                Record::Fd { used } => pos += used,
                Record::Incomplete | Record::Corrupt => break,
            }
        }
        true
    }

    /// Whether the socket that sends from `from` is this user's (always
    /// true for a non-loopback peer, which the kernel cannot name).
    fn sent_by_us(&mut self, from: SocketAddr) -> Result<bool, BusError> {
        self.check
            .udp_sender(from, self.local)
            .map(|p| p.admitted())
            .map_err(|source| BusError::Peer {
                uri: self.uri.clone(),
                source,
            })
    }

    /// Reads every datagram waiting on the socket; true if any arrived.
    fn drain_socket(&mut self) -> Result<bool, BusError> {
        let mut any = false;
        loop {
            match self.socket.recv_from(&mut self.rx_buf) {
                Ok((_, from)) if from != self.remote => {
                    self.stats.foreign += 1;
                }
                Ok((_, from)) if !self.sent_by_us(from)? => {
                    self.stats.foreign += 1;
                }
                Ok((len, _)) => {
                    any = true;
                    if !self.accept_datagram(len) {
                        self.stats.corrupt += 1;
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return Ok(any),
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::ConnectionRefused | std::io::ErrorKind::Interrupted
                    ) => {}
                Err(e) => return Err(BusError::io(&self.uri, "receive datagram", e)),
            }
        }
    }
}

/// Binds the bus's UDP socket at `local`; when the port is taken, the
/// error names who holds it (another user's socket in particular).
pub fn bind(uri: &str, local: SocketAddr) -> Result<UdpSocket, BusError> {
    UdpSocket::bind(local).map_err(|e| {
        BusError::io(
            uri,
            "bind UDP socket",
            peer::bind_error(Transport::Udp, local, "the CAN bus", e),
        )
    })
}

/// The largest datagram [`encode_datagram`] writes for `send_batch`, bytes.
pub const MAX_DATAGRAM_BYTES: usize = MAX_DATAGRAM;

/// Writes one cannelloni v2 DATA datagram with sequence number `seq`
/// holding `frames` into `out`; returns its length. `out` must hold the
/// 5-byte header and 13 bytes per frame.
pub fn encode_datagram(seq: u8, frames: &[CanFrame], out: &mut [u8]) -> usize {
    out[0] = VERSION;
    out[1] = OP_DATA;
    out[2] = seq;
    out[3..HEADER].copy_from_slice(&(frames.len() as u16).to_be_bytes());
    let mut n = HEADER;
    for f in frames {
        n += codec::put(f, &mut out[n..]);
    }
    n
}

impl CanBus for CannelloniUdp {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        self.send_datagram(core::slice::from_ref(frame))
    }

    fn send_batch(&mut self, frames: &[CanFrame]) -> Result<(), BusError> {
        // 13 bytes per classic record at most.
        let per = (MAX_DATAGRAM - HEADER) / 13;
        for chunk in frames.chunks(per) {
            self.send_datagram(chunk)?;
        }
        Ok(())
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(f) = self.rx.pop_front() {
                self.stats.rx_frames += 1;
                return Ok(Some(f));
            }
            if self.drain_socket()? {
                continue;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            if !wait::readable(self.socket.as_raw_fd(), left)
                .map_err(|e| BusError::io(&self.uri, "wait for datagram", e))?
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
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pair() -> (CannelloniUdp, CannelloniUdp) {
        let a = UdpSocket::bind("127.0.0.1:0").and_then(|s| s.local_addr());
        let b = UdpSocket::bind("127.0.0.1:0").and_then(|s| s.local_addr());
        let (Ok(a), Ok(b)) = (a, b) else {
            panic!("no free UDP port on loopback");
        };
        let x = CannelloniUdp::open("a", a, b).expect("bind a");
        let y = CannelloniUdp::open("b", b, a).expect("bind b");
        (x, y)
    }

    #[test]
    fn batches_arrive_in_order_in_one_datagram() {
        let (mut a, mut b) = pair();
        let frames: Vec<CanFrame> = (0..12u8)
            .map(|i| CanFrame::new(0x180 + u32::from(i % 4), &[i; 8]))
            .collect();
        a.send_batch(&frames).expect("send");
        for f in &frames {
            assert_eq!(
                b.recv_timeout(Duration::from_secs(2)).expect("recv"),
                Some(*f)
            );
        }
        assert_eq!(
            b.recv_timeout(Duration::from_millis(10)).expect("recv"),
            None
        );
        assert_eq!(b.stats().lost, 0);
        assert_eq!(b.stats().rx_frames, 12);
    }

    #[test]
    fn corrupt_datagrams_from_the_peer_are_counted_and_skipped() {
        let (a, mut b) = pair();
        let to = b.socket.local_addr().expect("addr");
        let mut good = [0u8; 32];
        let n = encode_datagram(0, &[CanFrame::new(0x80, &[1, 0])], &mut good);
        let mut bad = [good; 3];
        // A version no peer speaks.
        bad[0][0] = 7;
        // A frame count larger than the frames that follow.
        bad[1][3..5].copy_from_slice(&3u16.to_be_bytes());
        // A length byte no classic frame has.
        bad[2][HEADER + 4] = 0x0F;
        for d in &bad {
            a.socket.send_to(&d[..n], to).expect("send raw");
        }
        a.socket.send_to(&good[..n], to).expect("send raw");
        let got = b.recv_timeout(Duration::from_secs(2)).expect("recv");
        assert_eq!(got, Some(CanFrame::new(0x80, &[1, 0])));
        assert_eq!(b.stats().corrupt, 3);
        assert_eq!(b.stats().rx_frames, 1);
    }

    #[test]
    fn sequence_gaps_count_as_lost() {
        let (mut a, mut b) = pair();
        a.send(&CanFrame::new(0x80, &[0, 0])).expect("send");
        a.tx_seq = a.tx_seq.wrapping_add(2);
        a.send(&CanFrame::new(0x80, &[1, 0])).expect("send");
        assert!(
            b.recv_timeout(Duration::from_secs(2))
                .expect("recv")
                .is_some()
        );
        assert!(
            b.recv_timeout(Duration::from_secs(2))
                .expect("recv")
                .is_some()
        );
        assert_eq!(b.stats().lost, 2);
    }

    #[test]
    fn datagrams_from_anyone_but_the_peer_are_dropped_and_counted() {
        let (mut a, mut b) = pair();
        let stranger = UdpSocket::bind("127.0.0.1:0").expect("stranger");
        let raw = [2u8, 0, 0, 0, 1, 0, 0, 0x01, 0x01, 8, 0, 0, 0, 0, 0, 0, 0, 0];
        for _ in 0..5 {
            stranger
                .send_to(&raw, b.socket.local_addr().expect("addr"))
                .expect("send raw");
        }
        a.send(&CanFrame::new(0x80, &[1, 0])).expect("send");
        assert_eq!(
            b.recv_timeout(Duration::from_secs(2)).expect("recv"),
            Some(CanFrame::new(0x80, &[1, 0]))
        );
        assert_eq!(
            b.recv_timeout(Duration::from_millis(20)).expect("recv"),
            None
        );
        assert_eq!(b.stats().foreign, 5);
        assert_eq!(b.stats().rx_frames, 1);
        assert_eq!(b.stats().corrupt, 0);
    }

    #[test]
    fn a_datagram_from_the_peers_address_sent_by_another_users_socket_is_dropped() {
        if dex_runtime::peer::my_uid() != 0 {
            eprintln!("skipped: playing another user (setpriv) needs root");
            return;
        }
        let peer_port = UdpSocket::bind("127.0.0.1:0")
            .and_then(|s| s.local_addr())
            .expect("a free port")
            .port();
        let peer: SocketAddr = format!("127.0.0.1:{peer_port}").parse().expect("addr");
        let mut bus =
            CannelloniUdp::open("host", "127.0.0.1:0".parse().expect("addr"), peer).expect("bus");
        let to = bus.local_addr().expect("addr");
        let mut raw = [0u8; 32];
        let n = encode_datagram(0, &[CanFrame::new(0x80, &[1, 0])], &mut raw);
        // Another user binds the peer's port (the peer is restarting) and
        // sends a valid datagram from it, then keeps its socket open a moment.
        let script = "import socket,sys,time\ns=socket.socket(socket.AF_INET,socket.SOCK_DGRAM)\ns.bind(('127.0.0.1',int(sys.argv[1])))\ns.sendto(bytes.fromhex(sys.argv[3]),('127.0.0.1',int(sys.argv[2])))\ntime.sleep(1.0)";
        let hex: String = raw[..n].iter().map(|b| format!("{b:02x}")).collect();
        let mut stranger = std::process::Command::new("setpriv")
            .args([
                "--reuid=65534",
                "--regid=65534",
                "--clear-groups",
                "/usr/bin/python3",
                "-c",
                script,
            ])
            .args([peer_port.to_string(), to.port().to_string(), hex])
            .spawn()
            .expect("setpriv");
        let t0 = Instant::now();
        while bus.stats().foreign == 0 && t0.elapsed() < Duration::from_secs(5) {
            assert_eq!(
                bus.recv_timeout(Duration::from_millis(20)).expect("recv"),
                None
            );
        }
        let _ = stranger.wait();
        assert_eq!(
            bus.stats().foreign,
            1,
            "the stranger's datagram was not refused"
        );
        assert_eq!(bus.stats().rx_frames, 0);
        // The peer back on its port is heard.
        let back = UdpSocket::bind(peer).expect("the peer rebinds");
        back.send_to(&raw[..n], to).expect("send");
        assert_eq!(
            bus.recv_timeout(Duration::from_secs(2)).expect("recv"),
            Some(CanFrame::new(0x80, &[1, 0]))
        );
    }

    #[test]
    fn hand_written_v2_datagram_parses() {
        let (a, mut b) = pair();
        let raw = [
            2u8, 0, 9, 0, 2, 0, 0, 0, 0x80, 2, 5, 0, 0, 0, 0x07, 0x01, 4, 1, 2, 3, 4,
        ];
        a.socket
            .send_to(&raw, b.socket.local_addr().expect("addr"))
            .expect("send raw");
        assert_eq!(
            b.recv_timeout(Duration::from_secs(2)).expect("recv"),
            Some(CanFrame::new(0x80, &[5, 0]))
        );
        assert_eq!(
            b.recv_timeout(Duration::from_secs(2)).expect("recv"),
            Some(CanFrame::new(0x701, &[1, 2, 3, 4]))
        );
    }
}
