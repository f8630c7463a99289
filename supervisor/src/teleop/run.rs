//! `dexctl teleop`: the mapper loop on a running set. It listens for TUIO
//! on the configured address, steps the [`Mapper`] as soon as a datagram
//! applies a frame and at least at `rate_hz` (for scrolling, tilt and
//! holding), and streams every accepted step through the [`Drive`]: the
//! fingers as a `hand/command` stream, the arm as path-mode increments.
//! A hold stops both streams once (the hand holds, the arm leaves the path
//! mode); motion resumes with a new arm stream.
//!
//! Output: a compact status line on stderr every 0.2 s (fingers down,
//! region, residuals, condition number, the hold and why), or with
//! `--json` one JSON object per cycle on stdout.

use std::net::SocketAddr;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::Context;
use dex_runtime::ipc::Ipc;
use dex_runtime::runner::RunContext;
use kinematics::{ARM_JOINTS, CONVENTIONAL_DOF, FINGERS, Robot, Scene};
use shm_layout::emu::WorldState;
use shm_layout::health::ProcessState;
use shm_layout::{monotonic_ns, services};

use super::config::TeleopConfig;
use super::drive::{Drive, DriveConfig, WholeBodyQ};
use super::listener::TuioListener;
use super::mapper::{Cycle, Mapper};

/// An `arm/state` older than this is not taken as where the arm is.
const ARM_FRESH: Duration = Duration::from_millis(100);

/// How the loop reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    /// A status line on stderr, refreshed a few times a second.
    Status,
    /// One JSON line per cycle on stdout.
    Json,
}

/// The table the scene holds when the set publishes no world (real
/// hardware without a manifest scene): none — only the links are checked
/// against each other, and the status says so.
fn table_from_world(prefix: &str) -> Option<(f64, Scene)> {
    let ipc = Ipc::open("dexctl_teleop_world", prefix).ok()?;
    let sub = ipc.subscriber::<WorldState>(&services::EMU_WORLD).ok()?;
    let until = Instant::now() + Duration::from_millis(500);
    while Instant::now() < until {
        if let Ok(Some(w)) = sub.receive() {
            let z = w.table_top_m;
            let mut scene = Scene::new();
            // The emulated table: a slab under the whole reach.
            scene.add_table(z, [0.5, 0.0], [2.0, 2.0]);
            return Some((z, scene));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    None
}

/// Runs the mapper on the set of `prefix`, TUIO on `tuio` (the config's
/// address unless given), until SIGINT/SIGTERM.
pub fn run(
    prefix: &str,
    mut cfg: TeleopConfig,
    tuio: Option<SocketAddr>,
    output: Output,
) -> anyhow::Result<()> {
    if let Some(a) = tuio {
        cfg.tuio = a;
    }
    cfg.validate()?;
    let stop = dex_runtime::process::install_termination_handler();
    let robot =
        Robot::from_urdf_file(&Robot::default_model_path()).context("load the robot model")?;
    let mut drive = Drive::open(prefix, DriveConfig::default())?;
    let actual = drive.actual();
    if actual.q.iter().any(|x| !x.is_finite()) {
        anyhow::bail!("the set reports no joints yet (hand/state and arm/state are needed)");
    }
    let (table_z, scene) = match table_from_world(prefix) {
        Some(t) => t,
        None => {
            eprintln!(
                "dexctl teleop: no emu/world on this set: the table is taken at z = 0 and only link–link collisions are checked"
            );
            (0.0, Scene::new())
        }
    };
    let mut start = vec![0.0; robot.dof()];
    start[..CONVENTIONAL_DOF].copy_from_slice(&actual.q);
    let mut mapper = Mapper::new(robot, &cfg, &start, table_z, scene)?;
    let mut listener =
        TuioListener::bind(cfg.tuio).with_context(|| format!("listen for TUIO on {}", cfg.tuio))?;
    eprintln!(
        "dexctl teleop: TUIO on {} ({} Hz); place the thumb first, then index, middle, ring",
        listener.local_addr()?,
        cfg.rate_hz
    );
    // Its own heartbeat, as every process of the set has (`dexctl up`
    // watches it under the name `teleop`; run by hand it shows in
    // `dexctl status` too).
    let ipc = Ipc::open(crate::launch::plan::TELEOP, prefix)?;
    let mut cx = RunContext::new(&ipc, crate::launch::plan::TELEOP, false)?;
    cx.report(ProcessState::Healthy, "");
    let period = Duration::from_secs_f64(1.0 / f64::from(cfg.rate_hz));
    let mut next_tick = Instant::now() + period;
    let mut holding = true;
    let mut last_status = Instant::now();
    let mut cycles: u64 = 0;
    let mut device_error: Option<String> = None;
    while !stop.load(Ordering::Relaxed) {
        let due = match listener.recv_until(next_tick)? {
            Some(d) => {
                let now = monotonic_ns();
                mapper.feed(d.bytes, now) > 0
            }
            None => true,
        };
        if Instant::now() >= next_tick {
            next_tick += period;
            if next_tick < Instant::now() {
                next_tick = Instant::now() + period;
            }
        } else if !due {
            continue;
        }
        let estop = drive.poll();
        let actual = drive.actual();
        // Where the arm is (streaming or not yet): the IK starts each step
        // from it, so the fingers make up for an arm that lags.
        let arm = actual
            .arm_age
            .is_some_and(|a| a < ARM_FRESH)
            .then(|| core::array::from_fn::<f64, ARM_JOINTS, _>(|i| actual.q[i]));
        let cycle = mapper.cycle(monotonic_ns(), arm, estop);
        cycles += 1;
        if cycle.moved {
            let q: WholeBodyQ = core::array::from_fn(|i| mapper.q()[i]);
            let mut sent = drive.hand_from(&q).map(|_| ());
            if sent.is_ok() && !drive.arm_streaming() && holding {
                sent = drive.arm_start().map(|_| ());
            }
            if sent.is_ok() && drive.arm_streaming() {
                sent = drive.arm(core::array::from_fn(|i| q[i])).map(|_| ());
            }
            // Failures are counted by the drive; the newest is shown.
            device_error = sent.err().map(|e| e.to_string());
            holding = false;
        } else if cycle.hold.is_some() && !holding {
            drive.hold();
            holding = true;
        }
        let faults = drive.publish_failures() + mapper.decoder().counters().dropped();
        cx.figures(cycles, faults);
        match &cycle.hold {
            Some(h) => cx.report(ProcessState::Healthy, &format!("holding: {}", h.why())),
            None => cx.report(ProcessState::Healthy, ""),
        }
        cx.beat();
        match output {
            Output::Json => println!("{}", json(&mapper, &cycle, cycles, device_error.as_deref())),
            Output::Status if last_status.elapsed() > Duration::from_millis(200) => {
                last_status = Instant::now();
                let mut line = status(&cycle);
                if let Some(e) = &device_error {
                    line.push_str(&format!(" | device: {e}"));
                }
                eprint!("\r\x1b[2K{line}");
            }
            Output::Status => {}
        }
    }
    if !holding {
        drive.hold();
    }
    if output == Output::Status {
        eprintln!();
    }
    let c = mapper.decoder().counters();
    eprintln!(
        "dexctl teleop: {cycles} cycles, {} TUIO frames, {} bad packets dropped, {} publish failures",
        mapper.decoder().frames_applied(),
        c.dropped(),
        drive.publish_failures()
    );
    Ok(())
}

/// The status line.
fn status(c: &Cycle) -> String {
    let mut s = String::new();
    for (name, target) in ["T", "I", "M", "R"].iter().zip(&c.targets.active) {
        s.push_str(if target.is_some() { name } else { "." });
    }
    s.push_str(&format!(
        " region ({:+.3}, {:+.3}) z {:.3} m",
        c.targets.origin_xy_m[0], c.targets.origin_xy_m[1], c.targets.z_m
    ));
    if let Some(r) = &c.report {
        let res: Vec<String> = r
            .residual_m
            .iter()
            .map(|x| x.map_or("-".into(), |v| format!("{:.1}", v * 1e3)))
            .collect();
        s.push_str(&format!(
            " | residual mm [{}] κ {:.1} w {:.2e}",
            res.join(" "),
            r.condition_number,
            r.manipulability
        ));
    }
    if c.targets.scrolling.is_some() {
        s.push_str(" | scrolling");
    }
    if let Some(h) = &c.hold {
        s.push_str(&format!(" | HOLD: {}", h.why()));
    }
    s
}

/// One cycle as JSON.
fn json(m: &Mapper, c: &Cycle, n: u64, device_error: Option<&str>) -> serde_json::Value {
    let tips: Vec<[f64; 3]> = (0..FINGERS)
        .map(|f| {
            let p = m.contact_point(f);
            [p.x, p.y, p.z]
        })
        .collect();
    serde_json::json!({
        "cycle": n,
        "t_ns": monotonic_ns(),
        "targets": c.targets.active,
        "tips_m": tips,
        "origin_xy_m": c.targets.origin_xy_m,
        "z_m": c.targets.z_m,
        "scrolling": c.targets.scrolling,
        "residual_m": c.report.as_ref().map(|r| r.residual_m),
        "condition_number": c.report.as_ref().map(|r| r.condition_number),
        "manipulability": c.report.as_ref().map(|r| r.manipulability),
        "moved": c.moved,
        "hold": c.hold.as_ref().map(|h| h.why()),
        "device_error": device_error,
        "q": m.q(),
    })
}
