//! The emulated controller's serial line at a configured baud rate. A PTY
//! moves bytes instantly, so both directions are paced here: a byte takes
//! 10 bit times (8N1) — about 1 ms at 9600 baud.
//!
//! - Transmit: a writer thread hands each byte (or, at high baud rates, each
//!   1 ms worth of bytes) to the PTY only when its last bit would have left a
//!   real UART, so the host sees output trickle in at the line rate.
//! - Receive: a reader thread stamps every byte with the time its last bit
//!   would have arrived (one byte time after the previous byte at the
//!   earliest), and the controller acts on it only then.
//!
//! A PTY master whose slave is closed reads as an error (EIO/HUP) until a
//! host opens the slave again; that is the cable being unplugged, not a
//! fault, so both threads wait and retry. Bytes sent with nobody listening
//! are lost, as on a real line, and counted ([`PacedLine::join`] returns
//! how many).

use std::io::{Read, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serialport::TTYPort;

/// The two pacing threads of one line.
#[derive(Debug)]
pub struct PacedLine {
    /// Received bytes with their arrival times.
    pub rx: Receiver<(u8, Instant)>,
    /// Chunks to send.
    pub tx: Sender<Vec<u8>>,
    threads: Vec<JoinHandle<()>>,
    lost: Arc<AtomicU64>,
}

impl PacedLine {
    /// Starts the reader and writer threads on `port` at `baud`; they end
    /// when `stop` is set or the `PacedLine` is dropped.
    pub fn start(port: TTYPort, baud: u32, stop: Arc<AtomicBool>) -> std::io::Result<Self> {
        let byte = arm_bridge::protocol::byte_time(baud);
        let mut reader = port.try_clone_native().map_err(std::io::Error::other)?;
        let mut writer = port;
        use serialport::SerialPort;
        // Modem lines and baud settings mean nothing on a PTY: non-fatal.
        let _ = reader.set_timeout(Duration::from_millis(20));
        let _ = writer.set_timeout(Duration::from_millis(50));
        let (rx_send, rx) = channel();
        let (tx, tx_recv) = channel::<Vec<u8>>();
        let stop_r = stop.clone();
        let read_thread = std::thread::Builder::new()
            .name("puma-rx".into())
            .spawn(move || {
                let mut buf = [0u8; 256];
                let mut last = Instant::now();
                while !stop_r.load(Ordering::Relaxed) {
                    match reader.read(&mut buf) {
                        Ok(0) => std::thread::sleep(Duration::from_millis(5)),
                        Ok(n) => {
                            for &b in &buf[..n] {
                                last = (last + byte).max(Instant::now());
                                if rx_send.send((b, last)).is_err() {
                                    return;
                                }
                            }
                        }
                        Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                        Err(_) => std::thread::sleep(Duration::from_millis(20)),
                    }
                }
            })?;
        let stop_w = stop;
        let lost = Arc::new(AtomicU64::new(0));
        let lost_w = lost.clone();
        let per_chunk =
            (Duration::from_millis(1).as_nanos() / byte.as_nanos().max(1)).max(1) as usize;
        let write_thread = std::thread::Builder::new()
            .name("puma-tx".into())
            .spawn(move || {
                let mut free_at = Instant::now();
                while !stop_w.load(Ordering::Relaxed) {
                    let chunk = match tx_recv.recv_timeout(Duration::from_millis(20)) {
                        Ok(c) => c,
                        Err(RecvTimeoutError::Timeout) => continue,
                        Err(RecvTimeoutError::Disconnected) => return,
                    };
                    // Bytes go out on an absolute schedule from the moment
                    // the line became busy, so a late wake-up (a loaded
                    // machine) sends the overdue bytes at once instead of
                    // slowing the line below its baud rate.
                    let start = free_at.max(Instant::now());
                    let mut sent = 0;
                    while sent < chunk.len() {
                        let due = start + byte * (sent + per_chunk.min(chunk.len() - sent)) as u32;
                        let now = Instant::now();
                        if due > now {
                            std::thread::sleep(due - now);
                        }
                        let now = Instant::now();
                        let elapsed = now.saturating_duration_since(start).as_nanos();
                        let due_bytes = (elapsed / byte.as_nanos().max(1)) as usize;
                        let upto = due_bytes.clamp(sent + 1, chunk.len());
                        // Nobody listening (slave closed): the bytes are lost.
                        if writer.write_all(&chunk[sent..upto]).is_err() {
                            lost_w.fetch_add((upto - sent) as u64, Ordering::Relaxed);
                        }
                        sent = upto;
                    }
                    free_at = start + byte * chunk.len() as u32;
                }
            })?;
        Ok(Self {
            rx,
            tx,
            threads: vec![read_thread, write_thread],
            lost,
        })
    }

    /// Waits for both threads (after `stop` was set); returns how many bytes
    /// were written while no host had the line open.
    pub fn join(self) -> u64 {
        drop(self.tx);
        for t in self.threads {
            if t.join().is_err() {
                eprintln!("hw_emu: a PUMA serial line thread panicked");
            }
        }
        self.lost.load(Ordering::Relaxed)
    }
}
