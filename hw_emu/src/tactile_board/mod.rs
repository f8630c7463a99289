//! The emulated tactile board: four 16×16 pads read from the world's pad
//! images, streamed on a serial port (the master side of a PTY) in the
//! tactile link's frames (docs/protocols.md §2, codec in `tactile_ctl::protocol`).
//!
//! It answers `Start { rate_hz }` (1..=1000 Hz; other rates are clamped and
//! flagged), `Stop` and `Tare`, sends a `Status` after every command and once
//! a second, and counts an overrun whenever a scan cannot be sent in time
//! (the host is not reading) or the loop fell a whole period behind. The
//! board clock (`board_time_us`) is the host's monotonic clock in µs, so a
//! test can measure the board-to-host latency.

pub mod sensor;

use std::io::{ErrorKind, Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serialport::{SerialPort, TTYPort};
use tactile_ctl::protocol::{
    BoardMsg, DEFAULT_RATE_HZ, Decoder, Encoder, HostMsg, PAD_TAXELS, PADS, RATE_RANGE_HZ, fault,
};

pub use sensor::{PadDepths, SensorConfig};

/// Where the board gets its pad images: a cheap snapshot of what the pads
/// see, taken under the world's lock, rendered after the lock is let go (a
/// render takes milliseconds with contacts, and the finger nodes need the
/// lock every servo cycle).
pub trait PadSource {
    /// The snapshot.
    type Scene: PadImages;
    /// Takes the snapshot (under the world's lock: keep it cheap).
    fn pad_scene(&self) -> Self::Scene;
}

/// Pad images from a snapshot: the penetration depth (m) at each taxel
/// centre along the pad normal, `[row][col]`.
pub trait PadImages {
    /// Finger `finger`'s pad image.
    fn pad_depth(&self, finger: usize) -> [[f32; sensor::SIDE]; sensor::SIDE];
}

impl PadSource for crate::world::World {
    type Scene = crate::world::PadScene;
    fn pad_scene(&self) -> Self::Scene {
        crate::world::World::pad_scene(self)
    }
}

impl PadImages for crate::world::PadScene {
    fn pad_depth(&self, finger: usize) -> [[f32; sensor::SIDE]; sensor::SIDE] {
        self.pressure_image(finger)
    }
}

/// How the emulated board behaves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardConfig {
    /// The taxels.
    pub sensor: SensorConfig,
    /// Scan without waiting for `Start` (at [`DEFAULT_RATE_HZ`]).
    pub autostart: bool,
    /// Interval between unsolicited `Status` messages.
    pub status_period: Duration,
}

impl Default for BoardConfig {
    fn default() -> Self {
        Self {
            sensor: SensorConfig::default(),
            autostart: false,
            status_period: Duration::from_secs(1),
        }
    }
}

/// Failures of the board emulator (only at set-up: link errors while
/// running are what a real board lives through, and are counted).
#[derive(Debug, thiserror::Error)]
pub enum BoardError {
    /// The serial port could not be configured.
    #[error("tactile board: cannot configure the serial port: {0}")]
    Port(#[from] serialport::Error),
}

/// The board's state without its I/O: what it answers and what it scans.
#[derive(Debug)]
pub struct Board {
    sensor: sensor::Sensor,
    rate_hz: u16,
    running: bool,
    seq: u32,
    overruns: u32,
    fault: u8,
    raw: tactile_ctl::protocol::RawPads,
}

impl Board {
    /// A stopped (or, with `autostart`, running) board, untared.
    pub fn new(config: &BoardConfig) -> Self {
        Self {
            sensor: sensor::Sensor::new(config.sensor),
            rate_hz: DEFAULT_RATE_HZ,
            running: config.autostart,
            seq: 0,
            overruns: 0,
            fault: fault::NONE,
            raw: [[0; PAD_TAXELS]; PADS],
        }
    }

    /// Whether the board is scanning.
    pub fn running(&self) -> bool {
        self.running
    }

    /// The scan rate in force, Hz.
    pub fn rate_hz(&self) -> u16 {
        self.rate_hz
    }

    /// The period between scans.
    pub fn period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / f64::from(self.rate_hz))
    }

    /// Applies a host command; `depths` is what the pads feel now (for Tare).
    pub fn command(&mut self, msg: HostMsg, depths: &PadDepths) {
        match msg {
            HostMsg::Start { rate_hz } => {
                let clamped = rate_hz.clamp(*RATE_RANGE_HZ.start(), *RATE_RANGE_HZ.end());
                self.fault = if clamped == rate_hz {
                    fault::NONE
                } else {
                    fault::RATE_CLAMPED
                };
                self.rate_hz = clamped;
                self.running = true;
            }
            HostMsg::Stop => self.running = false,
            HostMsg::Tare => self.sensor.tare(depths),
        }
    }

    /// Counts `n` scans that could not be sent in time.
    pub fn overrun(&mut self, n: u32) {
        self.overruns = self.overruns.saturating_add(n);
        self.fault = fault::OVERRUN;
    }

    /// The next scan of `depths` at board time `board_time_us`.
    pub fn scan(&mut self, depths: &PadDepths, board_time_us: u64) -> BoardMsg {
        self.seq = self.seq.wrapping_add(1);
        self.sensor.read(depths, &mut self.raw);
        BoardMsg::Scan {
            seq: self.seq,
            board_time_us,
            pads: self.raw,
        }
    }

    /// The board's status. An overrun is reported once, in the next
    /// status (the count keeps it); a clamped rate until the next Start.
    pub fn take_status(&mut self) -> BoardMsg {
        let msg = BoardMsg::Status {
            seq: self.seq,
            rate_hz: if self.running { self.rate_hz } else { 0 },
            overruns: self.overruns,
            fault: self.fault,
        };
        if self.fault == fault::OVERRUN {
            self.fault = fault::NONE;
        }
        msg
    }
}

/// The four pad images from the world: a snapshot under its lock, the
/// rendering after.
fn depths_of<W: PadSource>(world: &Mutex<W>) -> PadDepths {
    let scene = match world.lock() {
        Ok(w) => w.pad_scene(),
        // A panicked holder leaves a world that is still worth reading.
        Err(poisoned) => poisoned.into_inner().pad_scene(),
    };
    core::array::from_fn(|f| scene.pad_depth(f))
}

/// Board time, µs: the host's monotonic clock.
fn board_time_us() -> u64 {
    shm_layout::monotonic_ns() / 1000
}

/// Writes a whole frame within `budget`; false if the port would not take it
/// in time (the tail of the frame is dropped: the host's decoder counts it).
fn send(port: &mut TTYPort, frame: &[u8], budget: Duration) -> bool {
    let deadline = Instant::now() + budget;
    let mut rest = frame;
    while !rest.is_empty() {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() || port.set_timeout(left).is_err() {
            return false;
        }
        match port.write(rest) {
            Ok(0) => return false,
            Ok(n) => rest = &rest[n..],
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(_) => return false,
        }
    }
    true
}

/// Runs the board on `port` (the master side of the tactile PTY) until
/// `stop` is set, reading pad images from `world`.
pub fn serve<W: PadSource>(
    port: TTYPort,
    world: Arc<Mutex<W>>,
    stop: &AtomicBool,
    config: BoardConfig,
) -> Result<(), BoardError> {
    serve_probed(port, world, stop, config, None)
}

/// [`serve`], time-stamping each scan on `emu/probe` through `probe`.
pub fn serve_probed<W: PadSource>(
    mut port: TTYPort,
    world: Arc<Mutex<W>>,
    stop: &AtomicBool,
    config: BoardConfig,
    mut probe: Option<crate::probe::ProbePub>,
) -> Result<(), BoardError> {
    const MAX_WAIT: Duration = Duration::from_millis(20);
    let mut board = Board::new(&config);
    let mut encoder = Encoder::new();
    let mut decoder = Decoder::<HostMsg>::new();
    let mut buf = [0u8; 256];
    let mut next_scan = Instant::now();
    let mut next_status = Instant::now();
    port.set_timeout(MAX_WAIT)?;
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        if board.running() && now >= next_scan {
            let period = board.period();
            let depths = depths_of(&world);
            let scanned_ns = shm_layout::monotonic_ns();
            let msg = board.scan(&depths, board_time_us());
            if let (Some(p), tactile_ctl::protocol::BoardMsg::Scan { seq, .. }) = (&mut probe, &msg)
            {
                p.publish(
                    shm_layout::emu::EmuProbeKind::TactileScan,
                    *seq,
                    scanned_ns,
                    &[],
                );
            }
            let sent = match encoder.encode(&msg) {
                Ok(frame) => send(&mut port, frame, period.max(Duration::from_millis(2))),
                Err(_) => false,
            };
            if !sent {
                board.overrun(1);
            }
            next_scan += period;
            let now = Instant::now();
            if now > next_scan + period {
                // A whole period behind: count the scans skipped, start afresh.
                let behind = (now - next_scan).as_secs_f64() / period.as_secs_f64();
                board.overrun(behind as u32);
                next_scan = now + period;
            }
        }
        if Instant::now() >= next_status {
            next_status = Instant::now() + config.status_period;
            if let Ok(frame) = encoder.encode(&board.take_status()) {
                send(&mut port, frame, MAX_WAIT);
            }
        }
        let wait = if board.running() {
            next_scan.saturating_duration_since(Instant::now())
        } else {
            MAX_WAIT
        }
        .min(MAX_WAIT)
        .max(Duration::from_micros(1));
        if port.set_timeout(wait).is_err() {
            std::thread::sleep(wait);
            continue;
        }
        match port.read(&mut buf) {
            Ok(n) => {
                let mut input = &buf[..n];
                while let Some(cmd) = decoder.next(&mut input) {
                    let was_running = board.running();
                    board.command(cmd, &depths_of(&world));
                    if board.running() && (!was_running || matches!(cmd, HostMsg::Start { .. })) {
                        next_scan = Instant::now();
                    }
                    if let Ok(frame) = encoder.encode(&board.take_status()) {
                        send(&mut port, frame, MAX_WAIT);
                    }
                }
            }
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::Interrupted => {}
            // EIO: nobody has the slave side open. Wait for a host.
            Err(_) => std::thread::sleep(wait),
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests;
