//! `--candump FILE`: every frame on the bus, sent or received, in
//! `candump -L` format (`(1702451234.123456) can0 180#0100FFFF10270000`), so
//! the log replays with `canplayer` and reads with the can-utils tools.
//!
//! The hard loop never writes the file: [`LoggedBus`] puts each frame with
//! its time into a bounded channel (allocated once; `try_send` never blocks
//! or allocates) and a separate thread drains it to the file. When the
//! channel is full the frame is not logged and the loss is counted.
//!
//! Only frames that were on the bus are logged: a received frame, and a
//! sent frame once the transport has taken it (a frame the transport
//! dropped — no peer connected, a full socket buffer — never reached the
//! bus and is not in the log; the transport counts it in `tx_dropped`).

use std::io::Write;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::bus::{BusError, BusStats, CanBus, CanFrame};

/// Frames the ring holds before the writer falls behind.
pub const RING: usize = 16_384;

#[derive(Debug, Clone, Copy)]
struct Entry {
    time_ns: u64,
    frame: CanFrame,
}

fn realtime_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the valid timespec.
    unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Formats one `candump -L` line (without the newline).
pub fn format_line(
    out: &mut impl Write,
    time_ns: u64,
    iface: &str,
    f: &CanFrame,
) -> std::io::Result<()> {
    write!(
        out,
        "({}.{:06}) {iface} ",
        time_ns / 1_000_000_000,
        (time_ns % 1_000_000_000) / 1000
    )?;
    if f.id & CanFrame::EFF_FLAG != 0 {
        write!(out, "{:08X}#", f.raw_id())?;
    } else {
        write!(out, "{:03X}#", f.raw_id())?;
    }
    if f.id & CanFrame::RTR_FLAG != 0 {
        write!(out, "R")?;
    } else {
        for b in f.data() {
            write!(out, "{b:02X}")?;
        }
    }
    Ok(())
}

/// A bus whose every frame is also logged.
#[derive(Debug)]
pub struct LoggedBus<B> {
    inner: B,
    tx: SyncSender<Entry>,
    lost: Arc<AtomicU64>,
}

/// The log's writer thread.
#[derive(Debug)]
pub struct Writer {
    handle: JoinHandle<std::io::Result<()>>,
    lost: Arc<AtomicU64>,
}

impl Writer {
    /// Frames that could not be logged because the ring was full.
    pub fn lost(&self) -> u64 {
        self.lost.load(Ordering::Relaxed)
    }

    /// Waits for the writer to drain and close the file (after the bus is dropped).
    pub fn finish(self) -> std::io::Result<()> {
        self.handle
            .join()
            .unwrap_or_else(|_| Err(std::io::Error::other("candump writer panicked")))
    }
}

/// Wraps `inner` so that its frames are logged to `path` as interface `iface`.
pub fn wrap<B: CanBus>(
    inner: B,
    path: &Path,
    iface: &str,
) -> std::io::Result<(LoggedBus<B>, Writer)> {
    let file = std::fs::File::create(path)?;
    let (tx, rx) = sync_channel::<Entry>(RING);
    let iface = iface.to_string();
    let handle = std::thread::Builder::new()
        .name("candump".into())
        .spawn(move || drain(rx, file, &iface))?;
    let lost = Arc::new(AtomicU64::new(0));
    Ok((
        LoggedBus {
            inner,
            tx,
            lost: lost.clone(),
        },
        Writer { handle, lost },
    ))
}

fn drain(rx: Receiver<Entry>, file: std::fs::File, iface: &str) -> std::io::Result<()> {
    let mut out = std::io::BufWriter::new(file);
    loop {
        match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(e) => {
                format_line(&mut out, e.time_ns, iface, &e.frame)?;
                out.write_all(b"\n")?;
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => out.flush()?,
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => return out.flush(),
        }
    }
}

impl<B: CanBus> LoggedBus<B> {
    fn log(&self, frame: &CanFrame) {
        self.log_at(realtime_ns(), frame);
    }

    fn log_at(&self, time_ns: u64, frame: &CanFrame) {
        match self.tx.try_send(Entry {
            time_ns,
            frame: *frame,
        }) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.lost.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

impl<B: CanBus> CanBus for LoggedBus<B> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        self.send_batch(core::slice::from_ref(frame))
    }
    fn send_batch(&mut self, frames: &[CanFrame]) -> Result<(), BusError> {
        if !self.inner.batches() {
            for f in frames {
                let t = realtime_ns();
                let before = self.inner.stats().tx_frames;
                self.inner.send(f)?;
                if self.inner.stats().tx_frames > before {
                    self.log_at(t, f);
                }
            }
            return Ok(());
        }
        // The time is taken before the write, as a frame's time on the bus.
        let t = realtime_ns();
        let before = self.inner.stats().tx_frames;
        let r = self.inner.send_batch(frames);
        // What the transport counts as sent went on the wire; a batching
        // transport sends or drops whole chunks in order, so those are the
        // batch's first frames.
        let sent = self.inner.stats().tx_frames.saturating_sub(before);
        for f in frames
            .iter()
            .take(usize::try_from(sent).unwrap_or(usize::MAX))
        {
            self.log_at(t, f);
        }
        r
    }
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        let r = self.inner.recv_timeout(timeout)?;
        if let Some(f) = &r {
            self.log(f);
        }
        Ok(r)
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
    use crate::bus::loopback;

    #[test]
    fn lines_are_candump_l_format() {
        let mut v = Vec::new();
        format_line(
            &mut v,
            1_702_451_234_123_456_789,
            "can0",
            &CanFrame::new(0x180, &[1, 0, 0xFF, 0xFF]),
        )
        .expect("fmt");
        assert_eq!(
            String::from_utf8(v).expect("utf8"),
            "(1702451234.123456) can0 180#0100FFFF"
        );
        let mut v = Vec::new();
        format_line(
            &mut v,
            5_000_001_000,
            "vcan0",
            &CanFrame::new(CanFrame::EFF_FLAG | 0x1234, &[]),
        )
        .expect("fmt");
        assert_eq!(
            String::from_utf8(v).expect("utf8"),
            "(5.000001) vcan0 00001234#"
        );
    }

    #[test]
    fn frames_the_transport_did_not_send_are_not_logged() {
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("bus.log");
        // A listener nobody has connected to: every frame is dropped.
        let srv = crate::bus::tcp::CannelloniTcp::listen("srv", "127.0.0.1:0").expect("listen");
        let (mut logged, writer) = wrap(srv, &path, "can0").expect("wrap");
        for i in 0..12u8 {
            logged.send(&CanFrame::new(0x80, &[i, 0])).expect("send");
        }
        logged
            .send_batch(&[CanFrame::new(0x101, &[0; 8]), CanFrame::new(0x102, &[0; 8])])
            .expect("send");
        assert_eq!(logged.stats().tx_dropped, 14);
        drop(logged);
        writer.finish().expect("writer");
        let text = std::fs::read_to_string(&path).expect("read");
        assert_eq!(text, "", "frames that never reached the bus were logged");
    }

    #[test]
    fn every_frame_both_ways_reaches_the_file() {
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("bus.log");
        let (a, mut b) = loopback::pair();
        let (mut logged, writer) = wrap(a, &path, "can0").expect("wrap");
        logged.send(&CanFrame::new(0x80, &[1, 0])).expect("send");
        b.send(&CanFrame::new(0x181, &[0; 8])).expect("send");
        assert!(
            logged
                .recv_timeout(Duration::from_secs(1))
                .expect("recv")
                .is_some()
        );
        drop(logged);
        writer.finish().expect("writer");
        let text = std::fs::read_to_string(&path).expect("read");
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2, "{text}");
        assert!(lines[0].ends_with(" can0 080#0100"), "{}", lines[0]);
        assert!(
            lines[1].ends_with(" can0 181#0000000000000000"),
            "{}",
            lines[1]
        );
    }
}
