//! `socketcan:IFACE`: Linux SocketCAN through the `socketcan` crate, for a
//! real adapter (`can0`) or a virtual bus (`vcan0`).
//!
//! On a kernel without CAN support `socket(AF_CAN)` fails with EAFNOSUPPORT;
//! that is reported as [`BusError::NoSocketCan`], which says what to use
//! instead.

use std::time::Duration;

use socketcan::{CanSocket, EmbeddedFrame, Frame, Socket};

use super::{BusError, BusStats, CanBus, CanFrame};

/// The SocketCAN backend.
#[derive(Debug)]
pub struct SocketCanBus {
    uri: String,
    socket: CanSocket,
    stats: BusStats,
}

/// Whether this kernel can open a CAN socket at all (false when
/// `socket(AF_CAN)` fails with EAFNOSUPPORT).
pub fn kernel_supports_socketcan() -> bool {
    // SAFETY: plain socket(2) call; the descriptor is closed right away.
    let fd = unsafe { libc::socket(libc::AF_CAN, libc::SOCK_RAW, libc::CAN_RAW) };
    if fd < 0 {
        return std::io::Error::last_os_error().raw_os_error() != Some(libc::EAFNOSUPPORT);
    }
    // SAFETY: fd was just returned by socket(2).
    unsafe { libc::close(fd) };
    true
}

impl SocketCanBus {
    /// Opens interface `iface`.
    pub fn open(uri: &str, iface: &str) -> Result<Self, BusError> {
        if !kernel_supports_socketcan() {
            return Err(BusError::NoSocketCan {
                uri: uri.to_string(),
            });
        }
        let socket =
            CanSocket::open(iface).map_err(|e| BusError::io(uri, "open CAN interface", e))?;
        socket
            .set_write_timeout(Duration::from_millis(5))
            .map_err(|e| BusError::io(uri, "set write timeout", e))?;
        Ok(Self {
            uri: uri.to_string(),
            socket,
            stats: BusStats::default(),
        })
    }
}

impl CanBus for SocketCanBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        let Some(f) = socketcan::CanFrame::from_raw_id(frame.raw_id(), frame.data()) else {
            self.stats.tx_dropped += 1;
            return Ok(());
        };
        match self.socket.write_frame(&f) {
            Ok(()) => {
                self.stats.tx_frames += 1;
                Ok(())
            }
            // ENOBUFS / timeouts: the adapter's queue is full; the frame is lost, not the bus.
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) || e.raw_os_error() == Some(libc::ENOBUFS) =>
            {
                self.stats.tx_dropped += 1;
                Ok(())
            }
            Err(e) => Err(BusError::io(&self.uri, "write frame", e)),
        }
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        match self.socket.read_frame_timeout(timeout) {
            Ok(f) => {
                self.stats.rx_frames += 1;
                Ok(Some(CanFrame::new(f.id_word(), f.data())))
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                Ok(None)
            }
            Err(e) => Err(BusError::io(&self.uri, "read frame", e)),
        }
    }

    fn stats(&self) -> BusStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Opening an interface this machine cannot give says why: no SocketCAN
    /// in the kernel (what to use instead), or the interface and the error.
    /// (The round trip over a real vcan is in `tests/bus_conformance.rs`,
    /// run when `DEX_VCAN` names one.)
    #[test]
    fn an_interface_that_cannot_be_opened_is_refused_saying_why() {
        let e = SocketCanBus::open("socketcan:dexnone0", "dexnone0")
            .expect_err("there is no interface dexnone0");
        if kernel_supports_socketcan() {
            assert!(matches!(e, BusError::Io { .. }), "{e:?}");
            assert!(e.to_string().contains("socketcan:dexnone0"), "{e}");
        } else {
            assert!(matches!(e, BusError::NoSocketCan { .. }), "{e:?}");
            assert!(
                e.to_string().contains("not available on this kernel"),
                "{e}"
            );
        }
    }
}
