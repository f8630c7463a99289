//! The bus listener for a set on real hardware: a second SocketCAN socket on
//! the hand's interface, opened by `dexctl latency --bus socketcan:IFACE`,
//! that logs every frame on the bus with the kernel's receive timestamp
//! (`SO_TIMESTAMPNS`, delivered with the frame by one `recvmsg`).
//!
//! The kernel stamps with `CLOCK_REALTIME`; every other figure of the tool
//! is on `CLOCK_MONOTONIC`. The listener converts with the offset between
//! the two clocks, measured when it starts as the tightest of several
//! back-to-back readings (so the offset is known to within the readings'
//! spacing, well under a microsecond), and measured again every second, so
//! a clock step while it runs moves the figures by at most one second's
//! slew. Frames a host sends on a SocketCAN interface are delivered to
//! every other socket on it, so the listener sees hand_ctl's own frames,
//! stamped when the kernel passed them on.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime};

use anyhow::{Context, bail};
use shm_layout::emu::{EmuProbe, EmuProbeKind, PROBE_DATA};
use socketcan::{CanSocket, EmbeddedFrame, Frame, Socket, SocketOptions};

/// The `source` byte of the records this listener logs (hw_emu's devices
/// use 0–2).
pub const SOURCE_SOCKETCAN: u8 = 3;

/// The offset `CLOCK_REALTIME − CLOCK_MONOTONIC`, in ns, as the tightest of
/// `tries` back-to-back readings.
pub fn realtime_minus_monotonic_ns(tries: usize) -> i128 {
    let mut best: Option<(u64, i128)> = None;
    for _ in 0..tries.max(1) {
        let m0 = shm_layout::monotonic_ns();
        let r = realtime_ns(SystemTime::now());
        let m1 = shm_layout::monotonic_ns();
        let spread = m1.saturating_sub(m0);
        let offset = r - i128::from(m0) - i128::from(spread / 2);
        if best.is_none_or(|(s, _)| spread < s) {
            best = Some((spread, offset));
        }
    }
    best.map_or(0, |(_, o)| o)
}

/// A wall-clock time in ns since the Unix epoch (negative before it).
fn realtime_ns(t: SystemTime) -> i128 {
    match t.duration_since(SystemTime::UNIX_EPOCH) {
        Ok(d) => d.as_nanos() as i128,
        Err(e) => -(e.duration().as_nanos() as i128),
    }
}

/// A kernel receive stamp on the monotonic clock, given the clock offset.
pub fn to_monotonic_ns(stamp: SystemTime, offset_ns: i128) -> u64 {
    let ns = realtime_ns(stamp) - offset_ns;
    u64::try_from(ns.max(0)).unwrap_or(u64::MAX)
}

/// The `emu/probe`-shaped record of a frame seen on the bus at `t_ns`.
pub fn record(seq: u64, t_ns: u64, raw_id: u32, data: &[u8]) -> EmuProbe {
    let n = data.len().min(8).min(PROBE_DATA);
    let mut d = [0u8; PROBE_DATA];
    d[..n].copy_from_slice(&data[..n]);
    EmuProbe {
        seq,
        t_ns,
        tag: raw_id,
        kind: EmuProbeKind::CanRx.as_u8(),
        len: n as u8,
        source: SOURCE_SOCKETCAN,
        _pad: 0,
        data: d,
    }
}

/// The running listener thread.
#[derive(Debug)]
pub struct CanListener {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl CanListener {
    /// Opens a second socket on `iface` and logs each frame into `records`.
    pub fn start(iface: &str, records: Arc<Mutex<Vec<EmuProbe>>>) -> anyhow::Result<Self> {
        if !hand_ctl::bus::socketcan::kernel_supports_socketcan() {
            bail!(
                "--bus socketcan:{iface}: this kernel has no SocketCAN (socket(AF_CAN) fails with EAFNOSUPPORT)"
            );
        }
        let socket = CanSocket::open(iface)
            .with_context(|| format!("--bus socketcan:{iface}: open the interface"))?;
        socket
            .set_recv_timestamp(true)
            .with_context(|| format!("--bus socketcan:{iface}: enable SO_TIMESTAMPNS"))?;
        socket
            .set_read_timeout(Duration::from_millis(100))
            .with_context(|| format!("--bus socketcan:{iface}: set the read timeout"))?;
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let name = iface.to_string();
        let thread = std::thread::Builder::new()
            .name("latency-can".into())
            .spawn(move || listen(&socket, &name, &records, &s))
            .context("start the SocketCAN listener thread")?;
        Ok(Self {
            stop,
            thread: Some(thread),
        })
    }
}

impl Drop for CanListener {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn listen(socket: &CanSocket, iface: &str, records: &Mutex<Vec<EmuProbe>>, stop: &AtomicBool) {
    let mut offset = realtime_minus_monotonic_ns(16);
    let mut measured = Instant::now();
    let mut seq = 0u64;
    while !stop.load(Ordering::Relaxed) {
        if measured.elapsed() > Duration::from_secs(1) {
            offset = realtime_minus_monotonic_ns(16);
            measured = Instant::now();
        }
        match socket.read_frame_with_timestamp() {
            Ok((frame, stamp)) => {
                let p = record(
                    seq,
                    to_monotonic_ns(stamp, offset),
                    frame.raw_id(),
                    frame.data(),
                );
                seq += 1;
                if let Ok(mut r) = records.lock() {
                    r.push(p);
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) => {}
            Err(e) => {
                eprintln!("dexctl latency: SocketCAN listener on {iface}: {e}; it stops");
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clock_offset_maps_a_wall_clock_reading_onto_the_monotonic_clock() {
        let offset = realtime_minus_monotonic_ns(16);
        let before = shm_layout::monotonic_ns();
        let t = to_monotonic_ns(SystemTime::now(), offset);
        let after = shm_layout::monotonic_ns();
        // Within the readings' spacing plus a generous allowance for a
        // stalled vCPU between them.
        assert!(
            t + 50_000_000 >= before && t <= after + 50_000_000,
            "{before} <= {t} <= {after}"
        );
    }

    #[test]
    fn a_frame_becomes_a_can_rx_record_of_its_own_source() {
        let p = record(5, 123, 0x180, &[1, 2, 3]);
        assert_eq!(p.kind, EmuProbeKind::CanRx.as_u8());
        assert_eq!((p.seq, p.t_ns, p.tag, p.len), (5, 123, 0x180, 3));
        assert_eq!(&p.data[..4], &[1, 2, 3, 0]);
        assert_eq!(p.source, SOURCE_SOCKETCAN);
    }

    /// Without SocketCAN the listener refuses at once, saying so.
    #[test]
    fn without_socketcan_the_listener_refuses_saying_so() {
        if hand_ctl::bus::socketcan::kernel_supports_socketcan() {
            let err =
                CanListener::start("dexnone0", Arc::default()).expect_err("no such interface");
            assert!(err.to_string().contains("socketcan:dexnone0"), "{err:#}");
        } else {
            let err = CanListener::start("vcan0", Arc::default()).expect_err("must refuse");
            assert!(err.to_string().contains("no SocketCAN"), "{err:#}");
        }
    }

    /// On the vcan `DEX_VCAN` names (see `hand_ctl/tests/bus_conformance.rs`),
    /// a frame another socket sends is logged with a kernel stamp on the
    /// monotonic clock. Without `DEX_VCAN` it prints `SKIPPED`.
    #[test]
    fn a_second_socket_on_vcan_sees_a_frame_with_a_kernel_stamp() {
        let Some(iface) = std::env::var("DEX_VCAN").ok().filter(|s| !s.is_empty()) else {
            println!("SKIPPED: needs a virtual CAN bus; set DEX_VCAN=vcan0");
            return;
        };
        let records = Arc::new(Mutex::new(Vec::new()));
        let listener = CanListener::start(&iface, records.clone())
            .unwrap_or_else(|e| panic!("DEX_VCAN={iface} is set but the listener fails: {e:#}"));
        let tx = CanSocket::open(&iface).expect("a sending socket on the DEX_VCAN interface");
        let sent = shm_layout::monotonic_ns();
        let frame = socketcan::CanFrame::from_raw_id(0x123, &[9, 8, 7]).expect("a valid frame");
        tx.write_frame(&frame).expect("send on vcan");
        let deadline = Instant::now() + Duration::from_secs(2);
        loop {
            let got = records.lock().expect("log").first().copied();
            if let Some(p) = got {
                assert_eq!((p.tag, p.len), (0x123, 3));
                assert!(p.t_ns + 5_000_000 >= sent, "stamped before it was sent");
                assert!(
                    p.t_ns <= shm_layout::monotonic_ns(),
                    "stamped in the future"
                );
                break;
            }
            assert!(Instant::now() < deadline, "the listener saw no frame");
            std::thread::sleep(Duration::from_millis(5));
        }
        drop(listener);
    }
}
