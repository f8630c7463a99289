//! The hw_emu process: loads the robot model and the world, opens the
//! emulated devices' transports (the hand bus, and PTYs linked at the paths
//! given on the command line), runs each device emulator in its own thread
//! over a shared world and publishes the world on `emu/world`. It runs under
//! `dex_runtime::runner` ([`EmuProcess`]), which owns its heartbeat on
//! `system/health`, the signals and the shutdown order (the `Stopping` beat,
//! then the devices stopped and joined, then the PTYs closed).
//!
//! The world advances with the hand bus's SYNC frames (the finger-node
//! emulator steps it with a fixed dt per SYNC; a step owed while another
//! emulator holds the world is caught up, within a bound, at the next SYNC,
//! and counted). When no SYNC has come for a while (no hand_ctl running)
//! the world free-runs at 100 Hz so the arm and falling objects still move.
//! What repeats from run to run and what depends on scheduling is described
//! in the `world` module and in docs/architecture.md.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use dex_runtime::ipc::{Ipc, IpcService};
use dex_runtime::runner::{Flow, Lifecycle, RunContext};
use iceoryx2::port::publisher::Publisher;
use shm_layout::emu::{MAX_OBJECTS, ObjectState, WorldState};
use shm_layout::health::ProcessState;
use shm_layout::{FixedText, services};

use crate::pty::PtyLink;
use crate::world::World;

/// Emulated finger controllers (CAN), tactile board and PUMA controller
/// (serial PTYs), over a world of objects.
#[derive(Debug, Clone, Parser)]
#[command(name = "hw_emu", version)]
pub struct Args {
    /// iceoryx2 system prefix.
    #[arg(long, env = "DEX_PREFIX", default_value = "dex")]
    pub prefix: String,
    /// World file (TOML).
    #[arg(long, default_value_os_t = default_path("models/worlds/default.toml"))]
    pub world: PathBuf,
    /// Robot model (URDF).
    #[arg(long, default_value_os_t = default_path("models/dexhand_puma560.urdf"))]
    pub model: PathBuf,
    /// Devices to emulate, comma-separated: hand, tactile, arm.
    #[arg(long, value_delimiter = ',', default_value = "hand,tactile,arm")]
    pub emulate: Vec<String>,
    /// The emulator's side of the hand bus (a CAN URI, e.g.
    /// cannelloni:127.0.0.1:20001@127.0.0.1:20000).
    #[arg(long, default_value = "cannelloni:127.0.0.1:20001@127.0.0.1:20000")]
    pub hand_bus: String,
    /// Servo rate the host runs at, Hz: the world advances 1/rate per SYNC.
    #[arg(long, default_value_t = 250)]
    pub servo_rate: u32,
    /// Where to link the tactile board's serial device.
    #[arg(long, default_value = "/tmp/dex-dex/tactile")]
    pub tactile_link: PathBuf,
    /// Where to link the PUMA controller's serial device.
    #[arg(long, default_value = "/tmp/dex-dex/arm")]
    pub arm_link: PathBuf,
    /// Line rate of the emulated PUMA controller, baud (its byte time is honoured).
    #[arg(long, default_value_t = 9600)]
    pub arm_baud: u32,
    /// VAL-II programs and locations directory.
    #[arg(long, default_value_os_t = default_path("models/val2"))]
    pub val2_dir: PathBuf,
}

fn default_path(rel: &str) -> PathBuf {
    kinematics::project_path(rel)
}

/// Loads the robot model and a world file into a world.
pub fn load_world(world: &std::path::Path, model: &std::path::Path) -> anyhow::Result<World> {
    let robot = kinematics::Robot::from_urdf_file(model)
        .with_context(|| format!("load the robot model {}", model.display()))?;
    let hand = crate::world::HandModel::from_robot(robot)
        .with_context(|| format!("build the world's hand from {}", model.display()))?;
    World::from_file(world, hand).with_context(|| format!("load the world {}", world.display()))
}

/// The world as published on `emu/world`.
pub fn world_state(world: &World, file: &str, step: u64) -> WorldState {
    let outcome = world.outcome();
    let mut objects = [ObjectState::default(); MAX_OBJECTS];
    let index = |name: &str| outcome.objects.iter().position(|o| o.name == name);
    for (slot, o) in objects.iter_mut().zip(outcome.objects.iter()) {
        let touching = o
            .touching
            .iter()
            .filter_map(|n| index(n))
            .filter(|&j| j < MAX_OBJECTS.min(16))
            .fold(0u16, |m, j| m | (1u16 << j));
        *slot = ObjectState {
            name: FixedText::new(&o.name),
            kind: FixedText::new(&o.kind),
            position_m: o.position_m,
            rpy_deg: o.rpy_deg,
            held_by: o
                .held_by
                .iter()
                .fold(0u8, |m, f| m | (1u8 << (*f as u8 & 7))),
            on_table: u8::from(o.on_table),
            in_socket: u8::from(o.in_socket),
            touched_by_robot: u8::from(outcome.collisions_with(&o.name).next().is_some()),
            touching,
            _pad: [0; 2],
            unscrewed_deg: o.unscrewed_deg,
            max_tilt_deg: o.max_tilt_deg,
            size_m: o.size_m,
        };
    }
    WorldState {
        step,
        sim_time_s: outcome.time_s,
        table_top_m: world.table().top_height,
        table_centre_m: world.table().centre,
        table_size_m: world.table().size,
        n_objects: outcome.objects.len().min(MAX_OBJECTS) as u32,
        table_touches: outcome.collisions_with("table").count() as u32,
        world_file: FixedText::new(file),
        objects,
        joint_rad: core::array::from_fn(|i| world.joints()[i]),
    }
}

struct Device {
    name: &'static str,
    handle: JoinHandle<anyhow::Result<()>>,
}

/// Runs a device emulator in its own thread; an error is printed at once
/// (so the supervisor's stderr tail shows it) and returned at join.
fn spawn_device(
    name: &'static str,
    f: impl FnOnce() -> anyhow::Result<()> + Send + 'static,
) -> anyhow::Result<Device> {
    let handle = std::thread::Builder::new()
        .name(name.replace(' ', "_"))
        .spawn(move || {
            let r = f();
            if let Err(e) = &r {
                eprintln!("hw_emu: the {name} emulator stopped: {e:#}");
            }
            r
        })?;
    Ok(Device { name, handle })
}

/// Runs the emulators until SIGINT/SIGTERM.
pub fn run(args: Args) -> anyhow::Result<()> {
    let prefix = args.prefix.clone();
    dex_runtime::runner::run::<EmuProcess>(&prefix, args)
}

/// How often the world is looked at (and free-run when nothing drives it).
const TICK: Duration = Duration::from_millis(10);
/// How long the world may stand still before it free-runs (no SYNC driving it).
const FREE_RUN_AFTER: Duration = Duration::from_millis(100);
/// The world's step when it free-runs, s.
const FREE_RUN_DT_S: f64 = 0.01;
/// `emu/world` publication period.
const WORLD_PERIOD: Duration = Duration::from_millis(50);

/// The hw_emu process, as the runner drives it: the device emulators run
/// in their own threads; each step watches them, free-runs the world when
/// no SYNC drives it, and publishes `emu/world`.
pub struct EmuProcess {
    world: Arc<Mutex<World>>,
    world_pub: Publisher<IpcService, WorldState, ()>,
    stop: Arc<AtomicBool>,
    links: Vec<PtyLink>,
    devices: Vec<Device>,
    hand_nodes: Option<crate::finger_nodes::Handle>,
    file: String,
    last_time: f64,
    last_advance: Instant,
    last_publish: Instant,
    step: u64,
    loops: u64,
    fault: String,
    /// `emu/world` publishes that failed (counted into the faults).
    publish_errors: u64,
}

impl std::fmt::Debug for EmuProcess {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EmuProcess")
            .field("file", &self.file)
            .field("step", &self.step)
            .field("fault", &self.fault)
            .finish_non_exhaustive()
    }
}

impl Lifecycle for EmuProcess {
    type Config = Args;
    type Error = anyhow::Error;
    const NAME: &'static str = "hw_emu";

    fn start(args: Args, ipc: &Ipc, _cx: &mut RunContext) -> anyhow::Result<Self> {
        for d in &args.emulate {
            if !["hand", "tactile", "arm"].contains(&d.as_str()) {
                anyhow::bail!("--emulate: expected hand, tactile or arm, found {d:?}");
            }
        }
        let world_pub = ipc.publisher::<WorldState>(&services::EMU_WORLD)?;
        let world = Arc::new(Mutex::new(load_world(&args.world, &args.model)?));
        let stop = Arc::new(AtomicBool::new(false));
        let emulate = |d: &str| args.emulate.iter().any(|x| x == d);
        let mut links: Vec<PtyLink> = Vec::new();
        let mut devices: Vec<Device> = Vec::new();
        let mut hand_nodes: Option<crate::finger_nodes::Handle> = None;
        let started = start_devices(
            &args,
            &world,
            &stop,
            &mut links,
            &mut devices,
            &mut hand_nodes,
            &emulate,
        );
        if let Err(e) = started {
            stop.store(true, Ordering::SeqCst);
            return Err(e);
        }
        announce(&args, &emulate);
        Ok(Self {
            world,
            world_pub,
            stop,
            links,
            devices,
            hand_nodes,
            file: args
                .world
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default(),
            last_time: -1.0,
            last_advance: Instant::now(),
            last_publish: Instant::now() - Duration::from_secs(1),
            step: 0,
            loops: 0,
            fault: String::new(),
            publish_errors: 0,
        })
    }

    fn step(&mut self, _now: Instant, cx: &mut RunContext) -> anyhow::Result<Flow> {
        std::thread::sleep(TICK);
        self.loops += 1;
        for d in &self.devices {
            if d.handle.is_finished() && self.fault.is_empty() {
                self.fault = format!("the {} emulator stopped (see stderr)", d.name);
            }
        }
        if let Some(s) = self.advance_world()? {
            if self.world_pub.send_copy(s).is_err() {
                self.publish_errors += 1;
            }
            self.last_publish = Instant::now();
        }
        let ps = if self.fault.is_empty() {
            ProcessState::Healthy
        } else {
            ProcessState::Degraded
        };
        cx.report(ps, &self.fault);
        // Datagrams from strangers on the hand bus are dropped and counted here.
        let foreign = self
            .hand_nodes
            .as_ref()
            .map_or(0, |h| h.foreign_datagrams());
        cx.figures(
            self.loops,
            u64::from(!self.fault.is_empty()) + foreign + self.publish_errors,
        );
        Ok(Flow::Continue)
    }

    fn stop(self, _cx: &mut RunContext) -> anyhow::Result<()> {
        self.stop.store(true, Ordering::SeqCst);
        let deadline = Instant::now() + Duration::from_secs(2);
        for d in self.devices {
            while !d.handle.is_finished() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(10));
            }
            if d.handle.is_finished() {
                // An error was printed when it happened (`spawn_device`); a
                // panic printed its message, and is named here.
                if d.handle.join().is_err() {
                    eprintln!("hw_emu: the {} emulator panicked", d.name);
                }
            } else {
                eprintln!("hw_emu: the {} emulator did not stop within 2 s", d.name);
            }
        }
        drop(self.links);
        Ok(())
    }
}

impl EmuProcess {
    /// Notices whether the world advanced (SYNC drives it) and free-runs it
    /// if it has not for a while; returns the world to publish when the
    /// publication is due.
    fn advance_world(&mut self) -> anyhow::Result<Option<WorldState>> {
        let mut w = self
            .world
            .lock()
            .map_err(|_| anyhow::anyhow!("a device emulator panicked holding the world"))?;
        if w.time() != self.last_time {
            self.last_time = w.time();
            self.last_advance = Instant::now();
        } else if self.last_advance.elapsed() > FREE_RUN_AFTER {
            // No SYNC driving the world: free-run so the arm and falling objects move.
            w.step(FREE_RUN_DT_S);
            self.last_time = w.time();
        }
        self.step += 1;
        Ok((self.last_publish.elapsed() >= WORLD_PERIOD)
            .then(|| world_state(&w, &self.file, self.step)))
    }
}

/// Says on stderr what is emulated where.
fn announce(args: &Args, emulate: &dyn Fn(&str) -> bool) {
    eprintln!(
        "hw_emu: emulating {} over world {}{}{}",
        args.emulate.join(", "),
        args.world.display(),
        if emulate("tactile") {
            format!("; tactile board at {}", args.tactile_link.display())
        } else {
            String::new()
        },
        if emulate("arm") {
            format!("; PUMA controller at {}", args.arm_link.display())
        } else {
            String::new()
        },
    );
}

fn start_devices(
    args: &Args,
    world: &Arc<Mutex<World>>,
    stop: &Arc<AtomicBool>,
    links: &mut Vec<PtyLink>,
    devices: &mut Vec<Device>,
    hand_nodes: &mut Option<crate::finger_nodes::Handle>,
    emulate: &dyn Fn(&str) -> bool,
) -> anyhow::Result<()> {
    if emulate("hand") {
        let bus = crate::finger_nodes::NodeBus::open(&args.hand_bus)
            .with_context(|| format!("open the hand bus {}", args.hand_bus))?;
        let robot = kinematics::Robot::from_urdf_file(&args.model)
            .with_context(|| format!("load the robot model {}", args.model.display()))?;
        let mut config = crate::finger_nodes::Config::new(f64::from(args.servo_rate), Some(&robot));
        config.emu_control_prefix = Some(args.prefix.clone());
        *hand_nodes = Some(config.handle.clone());
        // A world file may say where its scene needs the fingers at power-up.
        if let Some(q) = world.lock().ok().and_then(|w| w.hand_start()) {
            config.initial_rad = q;
        }
        let (world, stop) = (world.clone(), stop.clone());
        devices.push(spawn_device("finger nodes", move || {
            // Real nodes answer SYNC within the cycle whatever the host is
            // doing: ask for SCHED_FIFO below hand_ctl's 80 (best effort: a
            // refusal leaves the emulator at normal priority, and a loaded
            // machine then shows as missed frames, which hand_ctl counts).
            let param = libc::sched_param { sched_priority: 70 };
            // SAFETY: plain system call on the calling thread with a valid sched_param.
            if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
                eprintln!(
                    "hw_emu: note: finger nodes at normal priority (SCHED_FIFO refused: {})",
                    std::io::Error::last_os_error()
                );
            }
            crate::finger_nodes::serve(bus, world, config, &stop).map_err(anyhow::Error::from)
        })?);
    }
    if emulate("tactile") {
        let link = PtyLink::create(&args.tactile_link)
            .with_context(|| "create the tactile board's serial link")?;
        let port = link
            .master
            .try_clone_native()
            .context("clone the tactile PTY")?;
        links.push(link);
        let config = crate::tactile_board::BoardConfig::default();
        let (world, stop, prefix) = (world.clone(), stop.clone(), args.prefix.clone());
        devices.push(spawn_device("tactile board", move || {
            let probe = crate::probe::ProbePub::open(&prefix, crate::probe::Source::Tactile)?;
            crate::tactile_board::serve_probed(port, world, &stop, config, Some(probe))
                .map_err(anyhow::Error::from)
        })?);
    }
    if emulate("arm") {
        let link = PtyLink::create(&args.arm_link)
            .with_context(|| "create the PUMA controller's serial link")?;
        let port = link
            .master
            .try_clone_native()
            .context("clone the arm PTY")?;
        links.push(link);
        let mut config = crate::puma::PumaConfig {
            baud: args.arm_baud,
            val2: vec![args.val2_dir.clone()],
            ..crate::puma::PumaConfig::default()
        };
        // A world file may say where its scene needs the arm at power-up.
        // (The world keeps it in radians.)
        if let Some(rad) = world.lock().ok().and_then(|w| w.arm_start()) {
            config.start = crate::puma::Start::JointsDeg(rad.map(f64::to_degrees));
        }
        let (world, stop, prefix) = (world.clone(), stop.clone(), args.prefix.clone());
        devices.push(spawn_device("PUMA controller", move || {
            let probe = crate::probe::ProbePub::open(&prefix, crate::probe::Source::Puma)?;
            let probe = Some(crate::probe::ArmProbe::new(probe));
            crate::puma::serve_probed(port, world, &config, &stop, probe)
                .map_err(anyhow::Error::from)
        })?);
    }
    Ok(())
}
