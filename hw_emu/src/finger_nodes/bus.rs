//! The finger nodes' side of the hand bus: hand_ctl's own backend, wrapped
//! so the emulator's tests can corrupt what the nodes send.
//!
//! Corruption is a property of the wire, so it is only possible where the
//! emulator owns the wire format's bytes: on cannelloni UDP the wrapper keeps
//! a second handle on the bus's socket and sends a damaged datagram from the
//! nodes' own address (the host hears only that address) in place of the
//! next one. On the other backends an injection is refused
//! ([`NodeBus::corrupt_next`] returns false, and the emulator says so).

use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

use hand_ctl::bus::udp::{self, CannelloniUdp};
use hand_ctl::bus::{BusError, BusStats, BusUri, CanBus, CanFrame};

/// The hand bus as the finger nodes use it.
pub struct NodeBus {
    inner: Box<dyn CanBus>,
    /// The raw socket and the host's address, on cannelloni UDP.
    raw: Option<(UdpSocket, SocketAddr)>,
    pending: u32,
    kind: u32,
    buf: Vec<u8>,
}

impl core::fmt::Debug for NodeBus {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("NodeBus")
            .field("can_corrupt", &self.raw.is_some())
            .field("pending", &self.pending)
            .finish_non_exhaustive()
    }
}

impl From<Box<dyn CanBus>> for NodeBus {
    /// A bus the emulator cannot corrupt (any backend).
    fn from(inner: Box<dyn CanBus>) -> Self {
        Self {
            inner,
            raw: None,
            pending: 0,
            kind: 0,
            buf: Vec::new(),
        }
    }
}

impl NodeBus {
    /// Opens the bus a URI names (as `hand_ctl::bus::open`); on cannelloni
    /// UDP, able to corrupt datagrams.
    pub fn open(uri: &str) -> Result<Self, BusError> {
        match BusUri::parse(uri)? {
            BusUri::CannelloniUdp { local, remote } => {
                let socket = udp::bind(uri, local)?;
                let raw = socket
                    .try_clone()
                    .map_err(|e| io(uri, "clone the UDP socket", e))?;
                let inner = CannelloniUdp::from_socket(uri, socket, remote)?;
                Ok(Self {
                    inner: Box::new(inner),
                    raw: Some((raw, remote)),
                    pending: 0,
                    kind: 0,
                    buf: vec![0; udp::MAX_DATAGRAM_BYTES],
                })
            }
            _ => Ok(Self::from(hand_ctl::bus::open(uri)?)),
        }
    }

    /// Makes the next `n` outgoing datagrams corrupt, in turn: a version no
    /// peer speaks, a frame count larger than the frames that follow, a
    /// length byte no classic frame has. False where the backend's bytes
    /// are not the emulator's (nothing is injected then).
    pub fn corrupt_next(&mut self, n: u32) -> bool {
        if self.raw.is_none() {
            return false;
        }
        self.pending += n;
        true
    }

    /// Sends `frames` as one damaged datagram if one is pending; true if it did.
    fn send_corrupt(&mut self, frames: &[CanFrame]) -> Result<bool, BusError> {
        let Some((socket, to)) = self.raw.as_ref().filter(|_| self.pending > 0) else {
            return Ok(false);
        };
        if frames.is_empty() {
            return Ok(false);
        }
        self.pending -= 1;
        self.kind += 1;
        let per = (udp::MAX_DATAGRAM_BYTES - 5) / 13;
        let frames = &frames[..frames.len().min(per)];
        let n = udp::encode_datagram(0, frames, &mut self.buf);
        match self.kind % 3 {
            0 => self.buf[0] = 7,
            1 => self.buf[3..5].copy_from_slice(&(frames.len() as u16 + 3).to_be_bytes()),
            _ => self.buf[5 + 4] = 0x0F,
        }
        match socket.send_to(&self.buf[..n], to) {
            Ok(_) => Ok(true),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::ConnectionRefused
                ) =>
            {
                Ok(true)
            }
            Err(e) => Err(io("emulated finger nodes", "send a corrupt datagram", e)),
        }
    }
}

fn io(uri: &str, what: &'static str, source: std::io::Error) -> BusError {
    BusError::Io {
        uri: uri.to_string(),
        what,
        source,
    }
}

impl CanBus for NodeBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        if self.send_corrupt(core::slice::from_ref(frame))? {
            return Ok(());
        }
        self.inner.send(frame)
    }

    fn send_batch(&mut self, frames: &[CanFrame]) -> Result<(), BusError> {
        if self.send_corrupt(frames)? {
            return Ok(());
        }
        self.inner.send_batch(frames)
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        self.inner.recv_timeout(timeout)
    }

    fn stats(&self) -> BusStats {
        self.inner.stats()
    }

    fn batches(&self) -> bool {
        self.inner.batches()
    }

    fn never_connected(&self) -> bool {
        self.inner.never_connected()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn free_port() -> u16 {
        UdpSocket::bind("127.0.0.1:0")
            .and_then(|s| s.local_addr())
            .map(|a| a.port())
            .expect("a free UDP port on loopback")
    }

    #[test]
    fn corrupted_datagrams_reach_the_host_as_corrupt_and_the_next_frames_pass() {
        let (a, b) = (free_port(), free_port());
        let mut nodes =
            NodeBus::open(&format!("cannelloni:127.0.0.1:{a}@127.0.0.1:{b}")).expect("nodes");
        let mut host =
            hand_ctl::bus::open(&format!("cannelloni:127.0.0.1:{b}@127.0.0.1:{a}")).expect("host");
        assert!(nodes.corrupt_next(3));
        for i in 0..4u8 {
            nodes.send(&CanFrame::new(0x80, &[i, 0])).expect("send");
        }
        let got = host.recv_timeout(Duration::from_secs(2)).expect("recv");
        assert_eq!(got, Some(CanFrame::new(0x80, &[3, 0])));
        assert_eq!(host.stats().corrupt, 3);
        assert_eq!(host.stats().foreign, 0, "sent from the nodes' own address");
    }

    #[test]
    fn a_bus_whose_bytes_are_not_the_emulators_refuses_corruption() {
        let (a, b) = (free_port(), free_port());
        let inner =
            hand_ctl::bus::open(&format!("cannelloni:127.0.0.1:{a}@127.0.0.1:{b}")).expect("bus");
        let mut bus = NodeBus::from(inner);
        assert!(!bus.corrupt_next(1));
    }
}
