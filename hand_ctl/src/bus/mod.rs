//! The CAN transport behind a small trait, and its backends (docs/protocols.md
//! §1, CAN transports), chosen once at start-up from a URI:
//!
//! | URI | backend |
//! | --- | --- |
//! | `socketcan:IFACE` | [`socketcan::SocketCanBus`] |
//! | `cannelloni:LOCAL_IP:PORT@REMOTE_IP:PORT` | [`udp::CannelloniUdp`] |
//! | `cannelloni-tcp:HOST:PORT` | [`tcp::CannelloniTcp`] client |
//! | `cannelloni-tcp-listen:HOST:PORT` | [`tcp::CannelloniTcp`] server |
//!
//! # The `CanBus` contract
//! - `send` queues one frame for the bus and returns without waiting for the
//!   bus (at most a short bounded wait for a full socket buffer); frames of one
//!   sender arrive in the order sent, or not at all.
//! - `recv_timeout` returns the next received frame, or `Ok(None)` once
//!   `timeout` has passed without one (a zero timeout polls). It is the only
//!   call allowed to block.
//! - Malformed input from the wire (a corrupt datagram, a bad banner) is
//!   counted in [`BusStats`] and skipped; it is never an error and never a
//!   frame. Errors mean the transport itself is broken.
//! - Neither call allocates once the bus is open.

pub mod codec;
pub mod loopback;
pub mod socketcan;
pub mod tcp;
pub mod udp;
mod wait;

use std::time::Duration;

/// A classic CAN 2.0 frame in the Linux `<linux/can.h>` layout: `id` carries
/// the identifier plus the EFF (bit 31), RTR (bit 30) and ERR (bit 29) flags.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct CanFrame {
    /// Identifier word with flags.
    pub id: u32,
    /// Data length, 0..=8.
    pub len: u8,
    /// Data; bytes past `len` are zero.
    pub data: [u8; 8],
}

impl CanFrame {
    /// Extended-identifier flag.
    pub const EFF_FLAG: u32 = 0x8000_0000;
    /// Remote-request flag.
    pub const RTR_FLAG: u32 = 0x4000_0000;
    /// Error-frame flag.
    pub const ERR_FLAG: u32 = 0x2000_0000;
    /// Mask of a standard (11-bit) identifier.
    pub const SFF_MASK: u32 = 0x7FF;
    /// Mask of an extended (29-bit) identifier.
    pub const EFF_MASK: u32 = 0x1FFF_FFFF;

    /// A data frame with identifier word `id` and up to 8 bytes of `data`
    /// (longer data is cut at 8).
    pub fn new(id: u32, data: &[u8]) -> Self {
        let n = data.len().min(8);
        let mut d = [0u8; 8];
        d[..n].copy_from_slice(&data[..n]);
        Self {
            id,
            len: n as u8,
            data: d,
        }
    }

    /// The valid data bytes.
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len.min(8))]
    }

    /// The identifier without flags.
    pub fn raw_id(&self) -> u32 {
        if self.id & Self::EFF_FLAG != 0 {
            self.id & Self::EFF_MASK
        } else {
            self.id & Self::SFF_MASK
        }
    }

    /// Bits on the wire with worst-case stuffing, for bus-load figures
    /// (8 data bytes: 135 bits; docs/protocols.md §1).
    pub fn worst_case_bits(&self) -> u32 {
        // 47 fixed bits + 8 per byte, of which 34 + 8n are stuffable (one stuff bit per 4).
        let n = u32::from(self.len.min(8));
        47 + 8 * n + (34 + 8 * n - 1) / 4
    }
}

impl core::fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{:03X}#", self.raw_id())?;
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

/// Counters every backend keeps about what came off the wire.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BusStats {
    /// Frames sent.
    pub tx_frames: u64,
    /// Frames received.
    pub rx_frames: u64,
    /// Datagrams or stream records that could not be decoded, skipped.
    pub corrupt: u64,
    /// Datagrams missing by sequence number (cannelloni UDP), or frames
    /// dropped because the receive queue was full.
    pub lost: u64,
    /// Frames that could not be sent (no peer connected, buffer full).
    pub tx_dropped: u64,
    /// Peers that connected (stream transports).
    pub connects: u64,
    /// Datagrams from an address other than the configured peer or sent by
    /// another user's socket (cannelloni UDP), or connections of another
    /// user, refused while a peer is connected, or that never sent their
    /// banner (cannelloni TCP): dropped unread.
    pub foreign: u64,
}

/// Transport failures.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The URI names no known transport or is malformed.
    #[error(
        "bad CAN bus URI {uri:?}: {why}; use socketcan:IFACE, cannelloni:LOCAL_IP:PORT@REMOTE_IP:PORT, cannelloni-tcp:HOST:PORT or cannelloni-tcp-listen:HOST:PORT"
    )]
    BadUri {
        /// The URI given.
        uri: String,
        /// What is wrong with it.
        why: String,
    },
    /// This kernel has no SocketCAN (`socket(AF_CAN)` failed with EAFNOSUPPORT).
    #[error(
        "SocketCAN is not available on this kernel (socket(AF_CAN) failed: address family not supported), so {uri:?} cannot be opened; use a cannelloni: transport, or a kernel with CAN support (modprobe can can_raw)"
    )]
    NoSocketCan {
        /// The URI given.
        uri: String,
    },
    /// The kernel could not say who sent a datagram or holds a connection.
    #[error("CAN bus {uri}: {source}")]
    Peer {
        /// The URI of the bus.
        uri: String,
        /// What failed.
        source: dex_runtime::peer::PeerError,
    },
    /// An operating-system call on the transport failed.
    #[error("CAN bus {uri}: {what}: {source}")]
    Io {
        /// The URI of the bus.
        uri: String,
        /// What was being done.
        what: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
}

impl BusError {
    pub(crate) fn io(uri: &str, what: &'static str, source: std::io::Error) -> Self {
        BusError::Io {
            uri: uri.to_string(),
            what,
            source,
        }
    }
}

/// A CAN bus (see the module documentation for the contract).
pub trait CanBus: Send {
    /// Sends one frame.
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError>;

    /// Sends several frames; backends that can put them in one datagram do.
    fn send_batch(&mut self, frames: &[CanFrame]) -> Result<(), BusError> {
        for f in frames {
            self.send(f)?;
        }
        Ok(())
    }

    /// The next received frame, or `None` after `timeout`.
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError>;

    /// What the backend has counted so far.
    fn stats(&self) -> BusStats;

    /// Whether `send_batch` writes several frames at once (one datagram or
    /// one stream write) rather than frame by frame; such a backend sends or
    /// drops a batch's frames in order, whole chunks at a time.
    fn batches(&self) -> bool {
        false
    }

    /// Whether the transport has never had a peer to talk to (a stream
    /// server no client has connected to): the reason nothing answers.
    fn never_connected(&self) -> bool {
        false
    }
}

impl CanBus for Box<dyn CanBus> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        (**self).send(frame)
    }
    fn send_batch(&mut self, frames: &[CanFrame]) -> Result<(), BusError> {
        (**self).send_batch(frames)
    }
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        (**self).recv_timeout(timeout)
    }
    fn stats(&self) -> BusStats {
        (**self).stats()
    }
    fn batches(&self) -> bool {
        (**self).batches()
    }
    fn never_connected(&self) -> bool {
        (**self).never_connected()
    }
}

/// A parsed bus URI.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BusUri {
    /// `socketcan:IFACE`.
    SocketCan(String),
    /// `cannelloni:LOCAL@REMOTE`.
    CannelloniUdp {
        local: std::net::SocketAddr,
        remote: std::net::SocketAddr,
    },
    /// `cannelloni-tcp:HOST:PORT`.
    TcpClient(String),
    /// `cannelloni-tcp-listen:HOST:PORT`.
    TcpServer(String),
}

impl BusUri {
    /// Parses a bus URI.
    pub fn parse(uri: &str) -> Result<Self, BusError> {
        let bad = |why: &str| BusError::BadUri {
            uri: uri.to_string(),
            why: why.to_string(),
        };
        let (scheme, rest) = uri.split_once(':').ok_or_else(|| bad("no scheme"))?;
        if rest.is_empty() {
            return Err(bad("nothing after the scheme"));
        }
        match scheme {
            "socketcan" => Ok(BusUri::SocketCan(rest.to_string())),
            "cannelloni" => {
                let (l, r) = rest
                    .split_once('@')
                    .ok_or_else(|| bad("expected LOCAL_IP:PORT@REMOTE_IP:PORT"))?;
                let local = l.parse().map_err(|_| bad("local address is not IP:PORT"))?;
                let remote = r
                    .parse()
                    .map_err(|_| bad("remote address is not IP:PORT"))?;
                Ok(BusUri::CannelloniUdp { local, remote })
            }
            "cannelloni-tcp" => Ok(BusUri::TcpClient(rest.to_string())),
            "cannelloni-tcp-listen" => Ok(BusUri::TcpServer(rest.to_string())),
            _ => Err(bad("unknown scheme")),
        }
    }
}

/// Opens the bus a URI names.
pub fn open(uri: &str) -> Result<Box<dyn CanBus>, BusError> {
    Ok(match BusUri::parse(uri)? {
        BusUri::SocketCan(iface) => Box::new(socketcan::SocketCanBus::open(uri, &iface)?),
        BusUri::CannelloniUdp { local, remote } => {
            Box::new(udp::CannelloniUdp::open(uri, local, remote)?)
        }
        BusUri::TcpClient(addr) => Box::new(tcp::CannelloniTcp::connect(uri, &addr)?),
        BusUri::TcpServer(addr) => Box::new(tcp::CannelloniTcp::listen(uri, &addr)?),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uris_parse() {
        assert_eq!(
            BusUri::parse("socketcan:can0").ok(),
            Some(BusUri::SocketCan("can0".into()))
        );
        assert!(matches!(
            BusUri::parse("cannelloni:127.0.0.1:20000@127.0.0.1:20001"),
            Ok(BusUri::CannelloniUdp { .. })
        ));
        assert_eq!(
            BusUri::parse("cannelloni-tcp-listen:0.0.0.0:20000").ok(),
            Some(BusUri::TcpServer("0.0.0.0:20000".into()))
        );
        for bad in [
            "can0",
            "udp:1.2.3.4:5",
            "cannelloni:127.0.0.1:1",
            "socketcan:",
        ] {
            let e = BusUri::parse(bad);
            assert!(matches!(e, Err(BusError::BadUri { .. })), "{bad}: {e:?}");
        }
    }

    #[test]
    fn worst_case_bits_match_the_protocol_figure() {
        assert_eq!(CanFrame::new(0x180, &[0; 8]).worst_case_bits(), 135);
    }
}
