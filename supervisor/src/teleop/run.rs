//! `dexctl teleop`: the mapper loop on a running set. It listens for TUIO
//! on the configured address, steps the [`Mapper`] as soon as a datagram
//! applies a frame and on a tick at `rate_hz` when no frame came for a
//! period (for scrolling, tilt and holding; [`TICK_AFTER_FRAME`]), and
//! streams every accepted step
//! through the [`Drive`]: the
//! fingers as a `hand/command` stream, the arm as path-mode increments.
//! A hold stops both streams once (the hand holds, the arm leaves the path
//! mode); motion resumes with a new arm stream. A collision hold is the
//! exception: the arm goes on to the last accepted configuration (a whole
//! configuration checked collision-free), so the next step starts from it.
//!
//! The scene every step is checked against is chosen at the start by
//! `teleop.scene_source` ([`SceneSource`]) from the manifest's
//! `[teleop.scene]` and the set's `emu/world`, and named in one line on
//! stderr (the source, the table height, the objects); `emu/world`'s
//! objects are refreshed every cycle, the manifest's stay where they are.
//!
//! Output: a compact status line on stderr every 0.2 s (fingers down,
//! region, residuals, condition number, the hold and why, bad input
//! dropped), or with `--json` one JSON object per cycle on stdout (its
//! `tuio` member: frames applied, bad input dropped per reason, each
//! source's current fseq, the cursor each registered finger follows and where it is —
//! what the fault tests and `dexctl latency --path touch-can` read).

use std::net::SocketAddr;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::Context;
use dex_runtime::ipc::Ipc;
use dex_runtime::runner::{RateWindow, RunContext};
use kinematics::collision::SceneDesc;
use kinematics::{ARM_JOINTS, CONVENTIONAL_DOF, FINGERS, Robot, Scene};
use shm_layout::emu::{ObjectState, WorldState};
use shm_layout::health::ProcessState;
use shm_layout::{monotonic_ns, services};

use super::config::{SceneSource, TeleopConfig};
use super::drive::{Drive, DriveConfig, WholeBodyQ};
use super::listener::TuioListener;
use super::mapper::{Cycle, Hold, Mapper};
use super::tuio::SourceId;

/// An `arm/state` older than this is not taken as where the arm is.
const ARM_FRESH: Duration = Duration::from_millis(100);

/// A stream start that has not put the arm in the path mode after this
/// long is sent again.
const ARM_RESTART: Duration = Duration::from_millis(500);

/// After a cycle on a TUIO frame, the next tick is due this many periods
/// later (after a tick, one period later): the mapper steps on every frame
/// and at least at `rate_hz` whether frames come or not. A tracker at the
/// mapper's rate may then be stepped twice per period (a tick just before
/// a frame a little late); that costs one more step's work and changes no
/// motion: scrolling, tilt, the stale-input hold and the IK's speed limits
/// go by the time since the cycle before, and the arm follows the IK's
/// motion per path cycle, not per step (`drive::ArmFollower`).
const TICK_AFTER_FRAME: f64 = 1.0;

/// The mapper loop's SCHED_FIFO priority by default: below hand_ctl's
/// servo (80), so the mapper never delays a servo cycle, above every
/// process at normal priority, so a loaded machine does not delay a frame.
pub const RT_PRIORITY: i32 = 70;

/// How the loop reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    /// A status line on stderr, refreshed a few times a second.
    Status,
    /// One JSON line per cycle on stdout.
    Json,
}

/// A table top: height (m), centre in x and y (m), extent along x and y (m).
#[derive(Debug, Clone, Copy, PartialEq)]
struct TableTop {
    z_m: f64,
    centre_m: [f64; 2],
    size_m: [f64; 2],
}

/// The table of an `emu/world` sample, as its world file places it. A
/// sample without an extent (not positive and finite) gets a slab under
/// the whole reach: 2 × 2 m about (0.5, 0) m.
fn table_of(w: &WorldState) -> TableTop {
    let ok = |v: &[f64; 2]| v.iter().all(|x| x.is_finite());
    let sized = ok(&w.table_size_m) && w.table_size_m.iter().all(|&s| s > 0.0);
    if sized && ok(&w.table_centre_m) {
        TableTop {
            z_m: w.table_top_m,
            centre_m: w.table_centre_m,
            size_m: w.table_size_m,
        }
    } else {
        TableTop {
            z_m: w.table_top_m,
            centre_m: [0.5, 0.0],
            size_m: [2.0, 2.0],
        }
    }
}

/// Fills `scene` from an `emu/world` sample: the table, and every object
/// no finger holds (a held object moves with the fingers that hold it; it
/// would read as a collision with them), as a box or an upright cylinder of
/// its size at its pose.
fn scene_from_world(w: &WorldState, scene: &mut Scene) {
    let n = (w.n_objects as usize).min(w.objects.len());
    fill_scene(table_of(w), &w.objects[..n], scene);
}

/// [`scene_from_world`] on the table and the objects.
fn fill_scene(table: TableTop, objects: &[ObjectState], scene: &mut Scene) {
    scene.clear();
    scene.add_table(table.z_m, table.centre_m, table.size_m);
    for o in objects.iter().filter(|o| o.held_by == 0) {
        let [sx, sy, sz] = o.size_m;
        if !(sx > 0.0 && sy > 0.0 && sz > 0.0) {
            continue;
        }
        let [r, p, y] = o.rpy_deg.map(f64::to_radians);
        let rot = nalgebra::UnitQuaternion::from_euler_angles(r, p, y);
        let base =
            nalgebra::Isometry3::from_parts(nalgebra::Vector3::from(o.position_m).into(), rot);
        // The pose is the bottom face's centre; the solids are centred.
        let centre = base * nalgebra::Translation3::new(0.0, 0.0, 0.5 * sz);
        match o.kind.as_str() {
            "cylinder" | "bulb" => scene.add_cylinder(o.name.as_str(), 0.5 * sx, 0.5 * sz, centre),
            _ => scene.add_box(
                o.name.as_str(),
                nalgebra::Vector3::new(0.5 * sx, 0.5 * sy, 0.5 * sz),
                centre,
            ),
        }
    }
}

/// The world of the set, when it publishes one (the emulators): its
/// subscriber and the first sample (within 0.5 s).
fn world_of(
    ipc: &Ipc,
) -> Option<(
    iceoryx2::port::subscriber::Subscriber<dex_runtime::ipc::IpcService, WorldState, ()>,
    WorldState,
)> {
    let sub = ipc.subscriber::<WorldState>(&services::EMU_WORLD).ok()?;
    let until = Instant::now() + Duration::from_millis(500);
    while Instant::now() < until {
        if let Ok(Some(w)) = sub.receive() {
            let w = *w;
            return Some((sub, w));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    None
}

/// The scene the mapper checks against, chosen at the start by
/// `scene_source` (see [`SceneSource`]) from `[teleop.scene]` and the
/// first `emu/world` sample.
#[derive(Debug)]
struct SceneChoice {
    /// The scene to start with.
    scene: Scene,
    /// The table top (base_link z, m): the height clamp's floor.
    table_z_m: f64,
    /// Whether each `emu/world` sample refills the scene.
    follow_world: bool,
    /// The manifest's objects, added after every refill (fixed obstacles).
    fixed: Scene,
    /// What `dexctl teleop` says at the start: the source, the table
    /// height, the objects' names.
    line: String,
}

/// The names of a scene's items other than the table, for the start line.
fn object_names(scene: &Scene) -> String {
    let names: Vec<&str> = (0..scene.len())
        .map(|i| scene.name(i))
        .filter(|n| *n != "table")
        .collect();
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}

/// Applies the rule of [`SceneSource`] to the manifest's scene and the
/// world's first sample (`None`: the set publishes no `emu/world`, or it
/// was not read).
fn choose_scene(cfg: &TeleopConfig, world: Option<&WorldState>) -> anyhow::Result<SceneChoice> {
    let manifest = match cfg.scene_source {
        SceneSource::World => None,
        SceneSource::Auto | SceneSource::Manifest => cfg.scene.as_ref(),
    };
    let world = match cfg.scene_source {
        SceneSource::Manifest => None,
        SceneSource::Auto | SceneSource::World => world,
    };
    let built = |desc: &SceneDesc| Scene::from_desc(desc).context("[teleop.scene]");
    match (world, manifest) {
        (None, None) if cfg.scene_source == SceneSource::World => anyhow::bail!(
            "teleop.scene_source = \"world\": this set publishes no emu/world (only the emulators do); use \"manifest\" with a [teleop.scene] table, or \"auto\""
        ),
        (None, None) => Ok(SceneChoice {
            scene: Scene::new(),
            table_z_m: 0.0,
            follow_world: false,
            fixed: Scene::new(),
            line: "scene: none (no emu/world on this set and no [teleop.scene]): the table is taken at z = 0 and only link–link collisions are checked".into(),
        }),
        (None, Some(desc)) => {
            let scene = built(desc)?;
            let table = match &desc.table {
                Some(t) => format!("table top z = {:.3} m", t.top_height),
                None => "no table (heights from z = 0)".into(),
            };
            let line = format!(
                "scene: the manifest's [teleop.scene]{}: {table}; objects: {}",
                if world.is_none() && cfg.scene_source == SceneSource::Auto {
                    " (no emu/world on this set)"
                } else {
                    ""
                },
                object_names(&scene)
            );
            Ok(SceneChoice {
                table_z_m: desc.table.map_or(0.0, |t| t.top_height),
                scene,
                follow_world: false,
                fixed: Scene::new(),
                line,
            })
        }
        (Some(w), manifest) => {
            let mut scene = Scene::new();
            scene_from_world(w, &mut scene);
            let t = table_of(w);
            let mut line = format!(
                "scene: emu/world: table top z = {:.3} m, {:.2} × {:.2} m about ({:.2}, {:.2}) m; objects: {}",
                t.z_m,
                t.size_m[0],
                t.size_m[1],
                t.centre_m[0],
                t.centre_m[1],
                object_names(&scene)
            );
            let fixed = match manifest {
                Some(desc) => {
                    let objects = SceneDesc {
                        table: None,
                        objects: desc.objects.clone(),
                    };
                    let fixed = built(&objects)?;
                    line.push_str(&format!(
                        "; fixed, from [teleop.scene]: {}",
                        object_names(&fixed)
                    ));
                    if let Some(t) = &desc.table {
                        line.push_str(&format!(
                            " (its table at {:.3} m is not used: the world's is)",
                            t.top_height
                        ));
                    }
                    let world_names: Vec<&str> = (0..scene.len()).map(|i| scene.name(i)).collect();
                    let shared: Vec<&str> = desc
                        .objects
                        .iter()
                        .map(|o| o.name())
                        .filter(|n| world_names.contains(n))
                        .collect();
                    if !shared.is_empty() {
                        line.push_str(&format!(
                            "; named in both, so a hold on it may mean either: {}",
                            shared.join(", ")
                        ));
                    }
                    scene.extend_from(&fixed);
                    fixed
                }
                None => Scene::new(),
            };
            Ok(SceneChoice {
                scene,
                table_z_m: w.table_top_m,
                follow_world: true,
                fixed,
                line,
            })
        }
    }
}

/// Runs the mapper on the set of `prefix`, TUIO on `tuio` (the config's
/// address unless given), until SIGINT/SIGTERM. With `realtime` the loop
/// runs at that SCHED_FIFO priority, memory locked, as hand_ctl's servo
/// does (`hand_ctl::rt`; refused, it warns once and runs on).
pub fn run(
    prefix: &str,
    name: &str,
    mut cfg: TeleopConfig,
    tuio: Option<SocketAddr>,
    output: Output,
    realtime: Option<i32>,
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
    let ipc = Ipc::open(name, prefix)?;
    let world = match cfg.scene_source {
        SceneSource::Manifest => None,
        SceneSource::Auto | SceneSource::World => world_of(&ipc),
    };
    let choice = choose_scene(&cfg, world.as_ref().map(|(_, w)| w))?;
    eprintln!("dexctl teleop: {}", choice.line);
    let world = world.filter(|_| choice.follow_world).map(|(sub, _)| sub);
    let fixed = choice.fixed;
    let mut start = vec![0.0; robot.dof()];
    start[..CONVENTIONAL_DOF].copy_from_slice(&actual.q);
    let mut mapper = Mapper::new(robot, &cfg, &start, choice.table_z_m, choice.scene)?;
    let mut listener = TuioListener::bind(cfg.tuio, &cfg.tuio_allow)
        .with_context(|| format!("listen for TUIO on {}", cfg.tuio))?;
    eprintln!(
        "dexctl teleop: TUIO on {} ({} Hz); place the thumb first, then index, middle, ring",
        listener.local_addr()?,
        cfg.rate_hz
    );
    // Its own heartbeat, as every process of the set has (`dexctl up`
    // watches it under the name `teleop`; run by hand it shows in
    // `dexctl status` too).
    let mut cx = RunContext::new(&ipc, name, false)?;
    cx.report(ProcessState::Healthy, "");
    let mut state = super::state::StatePublisher::open(&ipc, &cfg)?;
    // Set up before the loop (everything above allocated what it needs):
    // a frame then wakes the loop at once, whatever else the machine runs.
    let _realtime = realtime.map(|priority| {
        let (guard, warning) = hand_ctl::rt::make_realtime(priority);
        if let Some(w) = warning {
            eprintln!("dexctl teleop: warning: {w}");
        }
        guard
    });
    let period = Duration::from_secs_f64(1.0 / f64::from(cfg.rate_hz));
    let mut next_tick = Instant::now() + period;
    let mut holding = true;
    let mut last_status = Instant::now();
    let mut cycles: u64 = 0;
    let mut device_error: Option<String> = None;
    let mut arm_started: Option<Instant> = None;
    let mut rate = RateWindow::new(Instant::now(), 0);
    while !stop.load(Ordering::Relaxed) {
        let received = listener.recv_until(next_tick)?;
        // When the loop woke (a datagram, or the tick's deadline): the
        // period error of the tick cycles is measured on it.
        let woke_ns = monotonic_ns();
        let frame = match received {
            Some(d) => mapper.feed(d.bytes, woke_ns) > 0,
            None => false,
        };
        let now = Instant::now();
        let tick = now >= next_tick;
        if frame {
            // A frame's cycle puts the tick off: no step is ever more than a
            // period after the one before, and the ticks fill in when
            // frames stop or come slower (see TICK_AFTER_FRAME).
            next_tick = now + period.mul_f64(TICK_AFTER_FRAME);
        } else if tick {
            next_tick += period;
            if next_tick < now {
                next_tick = now + period;
            }
        } else {
            continue;
        }
        if let Some(sub) = &world {
            let mut newest = None;
            while let Ok(Some(w)) = sub.receive() {
                newest = Some(*w);
            }
            if let Some(w) = newest {
                scene_from_world(&w, mapper.scene_mut());
                mapper.scene_mut().extend_from(&fixed);
            }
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
        let mut hand_sent_ns = None;
        if cycle.moved {
            let q: WholeBodyQ = core::array::from_fn(|i| mapper.q()[i]);
            let mut sent = drive.hand_from(&q).map(|_| ());
            hand_sent_ns = sent.is_ok().then(monotonic_ns);
            // (Re)start the arm's stream after a hold, and again when a
            // start did not take (the bridge was busy or refused it): the
            // fingers alone would otherwise make up for an arm that never
            // moves.
            let start_due = holding || arm_started.is_none_or(|t| t.elapsed() > ARM_RESTART);
            if sent.is_ok() && !drive.arm_streaming() && start_due {
                sent = drive.arm_start().map(|_| ());
                arm_started = Some(Instant::now());
            }
            if let Some(step) = &cycle.arm_step
                && sent.is_ok()
                && drive.arm_streaming()
            {
                sent = drive.arm_follow(step).map(|_| ());
            }
            // Failures are counted by the drive; the newest is shown.
            device_error = sent.err().map(|e| e.to_string());
            holding = false;
        } else if matches!(cycle.hold, Some(Hold::Collision(_))) && drive.arm_streaming() {
            // The arm goes on to the last accepted configuration (checked
            // collision-free as a whole), so the next step starts from a
            // configuration that was checked rather than from a lagging arm
            // beside fingers that were placed for where it was going.
            let q: WholeBodyQ = core::array::from_fn(|i| mapper.q()[i]);
            device_error = drive
                .arm(core::array::from_fn(|i| q[i]))
                .err()
                .map(|e| e.to_string());
        } else if cycle.hold.is_some() && !holding {
            drive.hold();
            holding = true;
        }
        let faults = drive.publish_failures() + mapper.decoder().counters().dropped();
        cx.figures(cycles, faults);
        // Its cycle rate in `dexctl status` (100 Hz idle; more while frames
        // come between ticks).
        cx.measured_rate(rate.update(now, cycles));
        match &cycle.hold {
            Some(h) => cx.report(ProcessState::Healthy, &format!("holding: {}", h.why())),
            None => cx.report(ProcessState::Healthy, ""),
        }
        cx.beat();
        state.publish(
            &mapper,
            &cycle,
            cycles,
            drive.publish_failures(),
            listener.strangers(),
        );
        match output {
            Output::Json => {
                let woke = Woke {
                    ns: woke_ns,
                    tick,
                    hand_sent_ns,
                };
                println!(
                    "{}",
                    json(
                        &mapper,
                        &cycle,
                        cycles,
                        woke,
                        device_error.as_deref(),
                        listener.strangers()
                    )
                );
            }
            Output::Status if last_status.elapsed() > Duration::from_millis(200) => {
                last_status = Instant::now();
                let mut line = status(&cycle);
                let dropped = mapper.decoder().counters().dropped();
                if dropped > 0 {
                    line.push_str(&format!(" | {dropped} bad TUIO input dropped"));
                }
                let strangers = listener.strangers();
                if strangers > 0 {
                    line.push_str(&format!(
                        " | {strangers} TUIO datagrams of strangers dropped"
                    ));
                }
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
        "dexctl teleop: {cycles} cycles, {} TUIO frames, {} bad packets dropped, {} datagrams of strangers dropped, {} publish failures",
        mapper.decoder().frames_applied(),
        c.dropped(),
        listener.strangers(),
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
    if let Some(e) = &c.eased {
        s.push_str(&format!(" | eased: collision {e}"));
    }
    if let Some(h) = &c.hold {
        s.push_str(&format!(" | HOLD: {}", h.why()));
    }
    s
}

/// When a cycle's loop iteration woke, whether the tick was due, and when
/// its `hand/command` stream request was published (if it sent one).
#[derive(Debug, Clone, Copy)]
struct Woke {
    ns: u64,
    tick: bool,
    hand_sent_ns: Option<u64>,
}

/// One cycle as JSON.
fn json(
    m: &Mapper,
    c: &Cycle,
    n: u64,
    woke: Woke,
    device_error: Option<&str>,
    strangers: u64,
) -> serde_json::Value {
    let tips: Vec<[f64; 3]> = (0..FINGERS)
        .map(|f| {
            let p = m.contact_point(f);
            [p.x, p.y, p.z]
        })
        .collect();
    serde_json::json!({
        "cycle": n,
        "t_ns": monotonic_ns(),
        "woke_ns": woke.ns,
        "tick": woke.tick,
        "hand_sent_ns": woke.hand_sent_ns,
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
        "eased": c.eased,
        "device_error": device_error,
        "q": m.q(),
        "tuio": tuio_json(m, strangers),
    })
}

/// The decoder's and the registration's view of the input: frames applied,
/// bad input dropped (per reason), datagrams of strangers dropped unread
/// (`stranger`), sources forgotten to make room, each source with its
/// current fseq, and
/// which cursor each registered finger follows and where it is (normalized
/// surface position, origin top left).
fn tuio_json(m: &Mapper, strangers: u64) -> serde_json::Value {
    let d = m.decoder();
    let c = d.counters();
    let sources: Vec<serde_json::Value> = (0..=u16::MAX)
        .map(SourceId)
        .map_while(|id| Some((id, d.source_name(id)?)))
        .map(|(id, name)| serde_json::json!({"name": name, "fseq": d.current_frame(id)}))
        .collect();
    let fingers: Vec<serde_json::Value> = m
        .registration()
        .touching()
        .map(|t| {
            serde_json::json!({
                "finger": t.finger.name(),
                "source": d.source_name(t.key.source),
                "session": t.key.session,
                "at": [t.x, t.y],
            })
        })
        .collect();
    serde_json::json!({
        "frames": d.frames_applied(),
        "dropped": c.dropped(),
        "stranger": strangers,
        "sources_forgotten": d.sources_forgotten(),
        "counters": {
            "not_osc": c.not_osc,
            "unknown_address": c.unknown_address,
            "unknown_profile": c.unknown_profile,
            "unknown_command": c.unknown_command,
            "bad_arguments": c.bad_arguments,
            "non_finite": c.non_finite,
            "out_of_range": c.out_of_range,
            "clamped": c.clamped,
            "late_frames": c.late_frames,
            "too_many_sources": c.too_many_sources,
            "too_many_cursors": c.too_many_cursors,
            "too_deep": c.too_deep,
        },
        "sources": sources,
        "fingers": fingers,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_layout::FixedText;

    fn object(name: &str, kind: &str, at: [f64; 3], size: [f64; 3], held_by: u8) -> ObjectState {
        ObjectState {
            name: FixedText::new(name),
            kind: FixedText::new(kind),
            position_m: at,
            size_m: size,
            held_by,
            ..ObjectState::default()
        }
    }

    #[test]
    fn the_scene_holds_the_table_and_the_unheld_objects_where_they_stand() {
        let objects = [
            object("block", "block", [0.5, 0.1, 0.1], [0.04, 0.04, 0.04], 0),
            object(
                "cup",
                "cylinder",
                [0.5, -0.1, 0.1],
                [0.036, 0.036, 0.1],
                0b11,
            ),
            object("ghost", "block", [0.0, 0.0, 0.1], [0.0, 0.0, 0.0], 0),
        ];
        let mut scene = Scene::new();
        let table = TableTop {
            z_m: 0.1,
            centre_m: [0.55, 0.0],
            size_m: [0.9, 1.2],
        };
        fill_scene(table, &objects, &mut scene);
        assert_eq!(
            scene.len(),
            2,
            "the table and the block; the held cup and the sizeless ghost left out"
        );
        assert_eq!(scene.name(1), "block");
        // The hand pointing down over the block, low enough that the middle
        // phalanges (which may not touch the scene) stand in it.
        let robot = Robot::from_urdf_file(&Robot::default_model_path()).expect("model");
        let mut checker =
            kinematics::CollisionChecker::new(&robot, &Default::default()).expect("checker");
        let mut seed = vec![0.0; robot.dof()];
        seed[..ARM_JOINTS].copy_from_slice(&[0.2, 0.3, -2.9, 0.0, -0.3, 0.0]);
        let down = nalgebra::UnitQuaternion::from_axis_angle(
            &nalgebra::Vector3::x_axis(),
            core::f64::consts::PI,
        );
        let palm_at =
            nalgebra::Isometry3::from_parts(nalgebra::Vector3::new(0.5, 0.1, 0.30).into(), down);
        let arm = robot.palm_ik(&palm_at, &seed).expect("reachable");
        seed[..ARM_JOINTS].copy_from_slice(&arm);
        let hit = checker.check(&robot, &seed, &scene).expect("a collision");
        let what = hit.describe(&robot, &scene);
        assert!(what.contains("block"), "{what}");
    }

    fn world(table_top_m: f64, objects: &[ObjectState]) -> WorldState {
        let mut all = [ObjectState::default(); shm_layout::emu::MAX_OBJECTS];
        all[..objects.len()].copy_from_slice(objects);
        WorldState {
            step: 0,
            sim_time_s: 0.0,
            table_top_m,
            n_objects: objects.len() as u32,
            table_touches: 0,
            table_centre_m: [0.55, 0.0],
            table_size_m: [0.9, 1.2],
            world_file: FixedText::new("w.toml"),
            objects: all,
            joint_rad: [0.0; shm_layout::emu::ROBOT_JOINTS],
        }
    }

    /// `[teleop]` with a lab's scene (table at 0.08 m, a wall) and `source`.
    fn lab(source: &str) -> TeleopConfig {
        let src = format!(
            "[teleop]\nscene_source = \"{source}\"\n[teleop.scene.table]\ntop_height = 0.08\nsize = [1.0, 1.0]\n\
             [[teleop.scene.objects]]\nkind = \"block\"\nname = \"wall\"\nsize = [0.02, 1.0, 0.6]\nposition = [0.9, 0.0, 0.08]\n"
        );
        crate::launch::manifest::parse(&src, "lab.toml", std::path::Path::new("/lab"))
            .expect("manifest")
            .manifest
            .teleop
            .expect("[teleop]")
    }

    fn names(scene: &Scene) -> Vec<&str> {
        (0..scene.len()).map(|i| scene.name(i)).collect()
    }

    #[test]
    fn without_emu_world_the_manifests_scene_and_its_table_height_are_used() {
        let c = choose_scene(&lab("auto"), None).expect("scene");
        assert_eq!(names(&c.scene), ["table", "wall"]);
        assert_eq!(c.table_z_m, 0.08);
        assert!(!c.follow_world);
        assert_eq!(
            c.line,
            "scene: the manifest's [teleop.scene] (no emu/world on this set): table top z = 0.080 m; objects: wall"
        );
        // "manifest" ignores a world even where there is one.
        let w = world(
            0.1,
            &[object("block", "block", [0.5, 0.1, 0.1], [0.04; 3], 0)],
        );
        let c = choose_scene(&lab("manifest"), Some(&w)).expect("scene");
        assert_eq!(names(&c.scene), ["table", "wall"]);
        assert_eq!((c.table_z_m, c.follow_world), (0.08, false));
        assert!(
            c.line
                .starts_with("scene: the manifest's [teleop.scene]: table top z = 0.080 m"),
            "{}",
            c.line
        );
    }

    #[test]
    fn with_emu_world_its_objects_move_and_the_manifests_stay_as_fixed_obstacles() {
        let w = world(
            0.1,
            &[object("block", "block", [0.5, 0.1, 0.1], [0.04; 3], 0)],
        );
        let c = choose_scene(&lab("auto"), Some(&w)).expect("scene");
        assert_eq!(names(&c.scene), ["table", "block", "wall"]);
        assert_eq!(names(&c.fixed), ["wall"]);
        assert_eq!((c.table_z_m, c.follow_world), (0.1, true));
        assert_eq!(
            c.line,
            "scene: emu/world: table top z = 0.100 m, 0.90 × 1.20 m about (0.55, 0.00) m; objects: block; fixed, from [teleop.scene]: wall (its table at 0.080 m is not used: the world's is)"
        );
        // A refill from a newer sample keeps the fixed ones.
        let mut scene = c.scene.clone();
        scene_from_world(&world(0.1, &[]), &mut scene);
        scene.extend_from(&c.fixed);
        assert_eq!(names(&scene), ["table", "wall"]);
        // "world": the manifest's scene is not used.
        let c = choose_scene(&lab("world"), Some(&w)).expect("scene");
        assert_eq!(names(&c.scene), ["table", "block"]);
        assert_eq!(c.fixed.len(), 0);
    }

    #[test]
    fn with_neither_the_table_is_at_zero_and_world_without_one_is_refused() {
        let c = choose_scene(&TeleopConfig::default(), None).expect("scene");
        assert!(c.scene.is_empty());
        assert_eq!((c.table_z_m, c.follow_world), (0.0, false));
        assert!(
            c.line.contains("only link–link collisions are checked"),
            "{}",
            c.line
        );
        let e = choose_scene(&lab("world"), None).unwrap_err().to_string();
        assert!(e.contains("publishes no emu/world"), "{e}");
        // The world alone without a manifest scene.
        let w = world(0.12, &[]);
        let c = choose_scene(&TeleopConfig::default(), Some(&w)).expect("scene");
        assert_eq!(names(&c.scene), ["table"]);
        assert_eq!(c.table_z_m, 0.12);
        assert_eq!(
            c.line,
            "scene: emu/world: table top z = 0.120 m, 0.90 × 1.20 m about (0.55, 0.00) m; objects: none"
        );
    }

    #[test]
    fn the_table_is_the_worlds_and_a_sample_without_its_extent_gets_the_slab() {
        let w = world(0.1, &[]);
        assert_eq!(
            table_of(&w),
            TableTop {
                z_m: 0.1,
                centre_m: [0.55, 0.0],
                size_m: [0.9, 1.2],
            }
        );
        for size in [[0.0, 1.0], [f64::NAN, 1.0], [1.0, -2.0]] {
            let w = WorldState {
                table_size_m: size,
                ..world(0.1, &[])
            };
            let t = table_of(&w);
            assert_eq!((t.centre_m, t.size_m), ([0.5, 0.0], [2.0, 2.0]), "{size:?}");
        }
    }
}
