//! The emulated PUMA 560 controller on a serial PTY: the VAL-II monitor
//! and program interpreter ([`controller`]), stored programs and locations
//! loaded from VAL-II text files ([`files`]), real-time motion
//! ([`motion`]) and a line paced at the configured baud rate ([`line`]).
//! The arm joints go into the shared world under its mutex at every
//! emulator tick, so held objects follow the hand.
//!
//! The kinematics (standard-DH FK, closed-form IK, configurations, joint
//! limits) and the wire formats are `arm_bridge::{puma560, protocol}`: the
//! bridge and its emulator share one codec.

pub mod controller;
pub mod files;
pub mod instr;
pub mod line;
pub mod motion;

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use arm_bridge::protocol::Location;
use arm_bridge::puma560::{self, Config};
use serialport::TTYPort;

pub use controller::Controller;
pub use files::{Library, LoadError};

/// Where the emulated arm's joints go: the shared world (or a test's stand-in).
pub trait ArmWorld: Send {
    /// Sets the six arm joints, rad.
    fn set_arm_joints(&mut self, q: &[f64; 6]);
}

impl ArmWorld for crate::world::World {
    fn set_arm_joints(&mut self, q: &[f64; 6]) {
        crate::world::World::set_arm_joints(self, q);
    }
}

/// The emulated controller's configuration.
#[derive(Debug, Clone)]
pub struct PumaConfig {
    /// Line rate, baud (8N1); the emulator paces both directions at it.
    pub baud: u32,
    /// VAL-II program and location files: a directory (every `*.v2`) or one file.
    pub val2: Vec<PathBuf>,
    /// Where the arm starts: a stored location (solved in `start_config`), or joints.
    pub start: Start,
    /// Monitor speed at power-up, percent.
    pub speed_percent: f64,
    /// Emulator tick, s.
    pub tick_s: f64,
}

/// The arm's position at power-up.
#[derive(Debug, Clone, PartialEq)]
pub enum Start {
    /// Joint angles, deg.
    JointsDeg([f64; 6]),
    /// A stored location, solved in this configuration.
    Location(String, Config),
}

/// The arm's default power-up joints (deg): above the table in front of
/// the robot, the hand pointing straight down (RIGHTY ABOVE FLIP): the
/// stored location `final_arm_pos` of models/val2.
pub const READY_JOINTS_DEG: [f64; 6] = [0.0, 49.2, -203.7, 0.0, -25.5, 0.0];

impl Default for PumaConfig {
    fn default() -> Self {
        Self {
            baud: 9600,
            val2: vec![PathBuf::from("models/val2")],
            start: Start::JointsDeg(READY_JOINTS_DEG),
            speed_percent: 50.0,
            tick_s: 0.002,
        }
    }
}

/// Why the emulated controller could not start.
#[derive(Debug, thiserror::Error)]
pub enum PumaError {
    /// A VAL-II file is missing or invalid.
    #[error("VAL-II files: {0}")]
    Load(#[from] LoadError),
    /// The start location is not stored, or cannot be reached.
    #[error("start location {0:?} is not stored or not reachable in the given configuration")]
    Start(String),
    /// The start joints are outside the joint limits.
    #[error("start joints {0:?} (deg) are outside the PUMA 560's joint limits")]
    StartJoints([f64; 6]),
    /// The serial line threads could not start.
    #[error("serial line: {0}")]
    Io(#[from] std::io::Error),
}

/// Loads the stored programs and locations of `config`.
pub fn load_library(config: &PumaConfig) -> Result<Library, PumaError> {
    let mut lib = Library::default();
    for p in &config.val2 {
        lib.load_path(p)?;
    }
    Ok(lib)
}

/// A controller for `config`, with the arm at its start position.
pub fn controller(config: &PumaConfig) -> Result<Controller, PumaError> {
    let lib = load_library(config)?;
    let q = match &config.start {
        Start::JointsDeg(d) => {
            let q = d.map(f64::to_radians);
            if !puma560::within_limits(&q) {
                return Err(PumaError::StartJoints(*d));
            }
            q
        }
        Start::Location(name, cfg) => {
            let loc: &Location = lib
                .locations
                .get(&name.to_ascii_lowercase())
                .ok_or_else(|| PumaError::Start(name.clone()))?;
            puma560::inverse(&loc.to_pose(), *cfg, &READY_JOINTS_DEG.map(f64::to_radians))
                .map_err(|_| PumaError::Start(name.clone()))?
        }
    };
    Ok(Controller::new(lib, q, config.speed_percent))
}

/// Runs the emulated controller on PTY master `port` until `stop` is set:
/// the VAL-II monitor at `config.baud`, the arm's joints written into
/// `world` (under its mutex, briefly) whenever they change.
pub fn serve<W: ArmWorld + ?Sized>(
    port: TTYPort,
    world: Arc<Mutex<W>>,
    config: &PumaConfig,
    stop: &AtomicBool,
) -> Result<(), PumaError> {
    serve_probed(port, world, config, stop, None)
}

/// [`serve`], time-stamping the line's traffic on `emu/probe` through `probe`.
pub fn serve_probed<W: ArmWorld + ?Sized>(
    port: TTYPort,
    world: Arc<Mutex<W>>,
    config: &PumaConfig,
    stop: &AtomicBool,
    mut probe: Option<crate::probe::ArmProbe>,
) -> Result<(), PumaError> {
    let mut ctl = controller(config)?;
    ctl.set_baud(config.baud);
    let line_stop = Arc::new(AtomicBool::new(false));
    let line = line::PacedLine::start(port, config.baud, line_stop.clone())?;
    let epoch = Instant::now();
    let secs = |t: Instant| t.saturating_duration_since(epoch).as_secs_f64();
    let tick = Duration::from_secs_f64(config.tick_s.clamp(0.0005, 0.02));
    let mut pending: std::collections::VecDeque<(u8, Instant)> = Default::default();
    let mut last_q = [f64::NAN; 6];
    while !stop.load(Ordering::Relaxed) {
        while let Ok(b) = line.rx.try_recv() {
            pending.push_back(b);
        }
        let now = Instant::now();
        while let Some(&(b, at)) = pending.front() {
            if at > now {
                break;
            }
            pending.pop_front();
            ctl.tick(secs(at));
            if let Some(p) = &mut probe {
                p.input(b, crate::probe::instant_ns(at), ctl.in_alter());
            }
            ctl.input(b, secs(at));
        }
        ctl.tick(secs(now));
        while let Some(chunk) = ctl.take_output() {
            if let Some(p) = &mut probe {
                p.output(&chunk, shm_layout::monotonic_ns(), ctl.in_alter());
            }
            if line.tx.send(chunk).is_err() {
                // Only a writer thread that died ends the channel early.
                line_stop.store(true, Ordering::Relaxed);
                line.join();
                return Err(PumaError::Io(std::io::Error::other(
                    "the serial line's writer thread ended",
                )));
            }
        }
        let q = ctl.joints();
        if q != last_q {
            last_q = q;
            if let Ok(mut w) = world.lock() {
                w.set_arm_joints(&q);
            }
        }
        let wake = pending
            .front()
            .map_or(now + tick, |&(_, at)| at.min(now + tick));
        let now = Instant::now();
        if wake > now {
            std::thread::sleep(wake - now);
        }
    }
    line_stop.store(true, Ordering::Relaxed);
    let lost = line.join();
    if lost > 0 {
        eprintln!(
            "hw_emu: PUMA line: {lost} bytes were sent while no host had the port open (lost, as on a real line)"
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests;
