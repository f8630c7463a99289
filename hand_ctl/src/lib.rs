//! hand_ctl: the hard-loop hand servo. It owns the hand bus (CAN), runs one
//! servo cycle per period — SYNC, gather the finger nodes' state frames, run
//! the active primitive, send the joint commands, publish `hand/state` — and
//! takes primitive requests on `hand/command`.
//!
//! Modules follow the data: [`protocol`] (the bus's frames, shared with the
//! emulator), [`bus`] (the `CanBus` trait and its transports), [`servo`] (the
//! primitives and the safety rules, pure logic), [`process`] (the loop that
//! ties them to the bus and shared memory), [`candump`] (the frame log off the
//! hard loop), [`cli`] (`dexctl hand …`).
//!
//! The process runs under `dex_runtime::runner` as [`HandProcess`]: its
//! start loads the model, opens the bus and brings the nodes up, each step
//! is one servo cycle (the heartbeat and the e-stop latch reached through
//! the runner's context at their place in the cycle), and its stop leaves
//! every finger holding after the `Stopping` heartbeat.

// Finger- and joint-indexed loops over parallel [f][j] arrays read better than
// zipped iterators in servo code.
#![allow(clippy::needless_range_loop)]

pub mod bus;
pub mod candump;
pub mod cli;
pub mod poses;
pub mod process;
pub mod protocol;
pub mod rt;
pub mod servo;
pub mod timing;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use dex_runtime::runner::{Flow, Lifecycle, RunContext};

use crate::bus::CanBus;
use crate::poses::PoseLibrary;
use crate::process::{LoopConfig, Ports, ServoLoop};
use crate::servo::{Servo, ServoConfig};

/// The hand servo: owns the hand bus and runs the primitives.
#[derive(Debug, Clone, clap::Parser)]
#[command(name = "hand_ctl", version)]
pub struct Args {
    /// iceoryx2 system prefix.
    #[arg(long, env = "DEX_PREFIX", default_value = "dex")]
    pub prefix: String,
    /// The hand bus: socketcan:IFACE, cannelloni:LOCAL_IP:PORT@REMOTE_IP:PORT,
    /// cannelloni-tcp:HOST:PORT or cannelloni-tcp-listen:HOST:PORT.
    #[arg(long, default_value = "cannelloni:127.0.0.1:20000@127.0.0.1:20001")]
    pub bus: String,
    /// Servo rate, Hz (the bus carries at most about 435 at 1 Mbit/s).
    #[arg(long, default_value_t = 250.0)]
    pub rate_hz: f64,
    /// How long after SYNC to wait for the state frames, µs (default: 40% of the period).
    #[arg(long)]
    pub gather_us: Option<u64>,
    /// How long before each period to stop sleeping and poll the bus, µs
    /// (default: 1000 or a quarter of the period, whichever is less). A
    /// timed wake-up is late by up to hundreds of µs on a busy machine; the
    /// poll costs this much CPU per period. Without SCHED_FIFO the default
    /// is 0: a preemptible spin buys nothing and takes CPU from the others.
    #[arg(long)]
    pub spin_us: Option<u64>,
    /// Robot model (URDF).
    #[arg(long, default_value_os_t = kinematics::Robot::default_model_path())]
    pub model: PathBuf,
    /// Pose library (TOML).
    #[arg(long, default_value_os_t = PoseLibrary::default_path())]
    pub poses: PathBuf,
    /// Log every frame on the bus to FILE in `candump -L` format.
    #[arg(long, value_name = "FILE")]
    pub candump: Option<PathBuf>,
    /// Largest tendon tension a command may load further, N.
    #[arg(long, default_value_t = 120.0)]
    pub tendon_limit_n: f64,
    /// A `stream` target not refreshed for longer than this holds, ms
    /// (rounded up to whole servo cycles; the teleoperation mapper
    /// refreshes every 10 ms).
    #[arg(long, default_value_t = 1000.0 * servo::STREAM_STALE_S, value_parser = |s: &str| dex_runtime::duration::Spec::MILLIS.at_most_s(1.0).parse(s).map(|d| d.as_secs_f64() * 1000.0))]
    pub stream_stale_ms: f64,
    /// Bus bit rate, bit/s (for the bus-load figure).
    #[arg(long, default_value_t = 1_000_000)]
    pub bitrate: u32,
    /// Do not lock memory, ask for SCHED_FIFO or request zero CPU wake-up latency.
    #[arg(long)]
    pub no_realtime: bool,
    /// SCHED_FIFO priority.
    #[arg(long, default_value_t = 80)]
    pub rt_priority: i32,
    /// Stop after this many cycles (benchmarks, tests); 0 runs until SIGTERM.
    #[arg(long, default_value_t = 0)]
    pub cycles: u64,
}

/// Loads the robot model and the pose library.
pub fn load_model(
    model: &std::path::Path,
    poses: &std::path::Path,
) -> anyhow::Result<(kinematics::Robot, PoseLibrary)> {
    let robot = kinematics::Robot::from_urdf_file(model)
        .with_context(|| format!("load the robot model {}", model.display()))?;
    let lib = PoseLibrary::load_for(poses, &robot)?;
    Ok((robot, lib))
}

/// Runs hand_ctl until SIGINT/SIGTERM (or `--cycles`).
pub fn run(args: Args) -> anyhow::Result<()> {
    let prefix = args.prefix.clone();
    dex_runtime::runner::run::<HandProcess>(&prefix, args)
}

/// The hand_ctl process, as the runner drives it: one step is one servo
/// cycle of the hard loop ([`ServoLoop::cycle`]), which waits for its own
/// period; the runner adds nothing to the cycle but a flag check and a
/// heartbeat that is not yet due.
pub struct HandProcess {
    lp: ServoLoop<Box<dyn CanBus>>,
    candump: Option<candump::Writer>,
    /// Lives to the end of the run: its PM QoS request lasts while it does.
    _realtime: Option<rt::RealTime>,
    cycles: u64,
    limit: u64,
}

impl std::fmt::Debug for HandProcess {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HandProcess")
            .field("cycles", &self.cycles)
            .field("limit", &self.limit)
            .finish_non_exhaustive()
    }
}

impl Lifecycle for HandProcess {
    type Config = Args;
    type Error = anyhow::Error;
    const NAME: &'static str = "hand_ctl";
    const ACTS_ON_ESTOP: bool = true;

    fn start(
        args: Args,
        ipc: &dex_runtime::ipc::Ipc,
        _cx: &mut RunContext,
    ) -> anyhow::Result<Self> {
        if !(args.rate_hz > 0.0 && args.rate_hz <= 2000.0) {
            anyhow::bail!(
                "--rate-hz {} is out of range: use 1..2000 (the bus carries about 435 at 1 Mbit/s)",
                args.rate_hz
            );
        }
        let (robot, poses) = load_model(&args.model, &args.poses)?;
        announce_bus_load(&args);
        let ports = Ports::open(ipc)?;
        let (bus, candump) = open_bus(&args)?;
        let servo_cfg = ServoConfig {
            rate_hz: args.rate_hz,
            tendon_limit_n: args.tendon_limit_n,
            stream_stale_cycles: servo::stream_stale_cycles(
                args.rate_hz,
                args.stream_stale_ms / 1000.0,
            ),
            ..ServoConfig::default()
        };
        let mut lp = ServoLoop::start(
            bus,
            ports,
            loop_config(&args),
            Duration::from_secs(2),
            |q| Servo::new(servo_cfg, robot, poses, q),
        )?;
        let realtime = (!args.no_realtime).then(|| {
            let (guard, warning) = rt::make_realtime(args.rt_priority);
            if let Some(w) = warning {
                eprintln!("hand_ctl: warning: {w}");
            }
            guard
        });
        // Spinning (before the period and for the answers) buys an exact start
        // and a warm wake-up only to a thread the scheduler does not preempt; at
        // normal priority it would only take the CPU from the processes the loop
        // talks to (on a small machine, the emulated nodes).
        if args.spin_us.is_none() && !realtime.as_ref().is_some_and(rt::RealTime::fifo) {
            lp.set_spin_ns(0, 0);
        }
        Ok(Self {
            lp,
            candump,
            _realtime: realtime,
            cycles: 0,
            limit: args.cycles,
        })
    }

    fn step(&mut self, _now: Instant, cx: &mut RunContext) -> anyhow::Result<Flow> {
        // The loop's schedule is on the monotonic clock in ns (the clock
        // `hand/state` is stamped with); the runner's `Instant` is the same
        // clock without a way to read it as such, so the time is read here,
        // once, at the step's boundary and passed in.
        self.lp.cycle(cx, shm_layout::monotonic_ns())?;
        self.cycles += 1;
        Ok(if self.limit != 0 && self.cycles >= self.limit {
            Flow::Stop
        } else {
            Flow::Continue
        })
    }

    fn stop(self, _cx: &mut RunContext) -> anyhow::Result<()> {
        let Self {
            mut lp,
            candump,
            _realtime,
            ..
        } = self;
        lp.shut_down()?;
        report_figures(&lp);
        drop(lp);
        if let Some(w) = candump {
            w.finish().context("finish the candump log")?;
        }
        Ok(())
    }
}

/// Says on stderr the bus load the rate implies (and warns if it is too much).
fn announce_bus_load(args: &Args) {
    let load = timing::bus_load(args.rate_hz, f64::from(args.bitrate));
    eprintln!(
        "hand_ctl: {} Hz servo on {}: worst-case bus load {:.1}% of {} bit/s",
        args.rate_hz,
        args.bus,
        100.0 * load,
        args.bitrate
    );
    if load > 1.0 {
        eprintln!(
            "hand_ctl: warning: {} Hz needs more than the bus carries; frames will be late or lost",
            args.rate_hz
        );
    }
}

/// Opens the hand bus, wrapped in the candump log when one is asked for.
fn open_bus(args: &Args) -> anyhow::Result<(Box<dyn CanBus>, Option<candump::Writer>)> {
    let raw = bus::open(&args.bus)?;
    let iface = match bus::BusUri::parse(&args.bus)? {
        bus::BusUri::SocketCan(i) => i,
        _ => "can0".to_string(),
    };
    Ok(match &args.candump {
        Some(path) => {
            let (b, w) = candump::wrap(raw, path, &iface)
                .with_context(|| format!("open the candump log {}", path.display()))?;
            (Box::new(b), Some(w))
        }
        None => (raw, None),
    })
}

/// The loop's timing from the command line.
fn loop_config(args: &Args) -> LoopConfig {
    let mut cfg = LoopConfig::at(args.rate_hz);
    if let Some(us) = args.gather_us {
        cfg.gather_ns = us * 1000;
    }
    if let Some(us) = args.spin_us {
        cfg.spin_ns = us * 1000;
    }
    cfg
}

/// The run's timing and bus figures, on stderr at the end.
fn report_figures(lp: &ServoLoop<Box<dyn CanBus>>) {
    let t = lp.stats();
    eprintln!(
        "hand_ctl: {} cycles; period error p50 {:.1} µs p99 {:.1} µs max {:.1} µs; execution p99 {:.1} µs",
        t.count(),
        t.period_err_quantile_ns(0.5) as f64 / 1e3,
        t.period_err_quantile_ns(0.99) as f64 / 1e3,
        t.period_err_max_ns() as f64 / 1e3,
        t.exec_quantile_ns(0.99) as f64 / 1e3
    );
    let b = lp.bus().stats();
    let missed: u64 = lp.state().node.iter().map(|n| n.frames_missed).sum();
    eprintln!(
        "hand_ctl: bus: {} frames sent, {} received, {} corrupt datagrams, {} lost, {} not sent, {} from strangers dropped; {} state frames missed",
        b.tx_frames, b.rx_frames, b.corrupt, b.lost, b.tx_dropped, b.foreign, missed
    );
}
