//! `dexctl latency`: end-to-end latency of every path of the running set,
//! measured the same way every time, as a table, plots and JSON.
//!
//! The pipeline: open the set's services and the bus listener
//! ([`probes`], `emu/probe` of hw_emu); start the platform's wake-up
//! measurement ([`platform`]) for the whole run; measure each chosen path
//! in turn — [`shm`], the hand's ([`hand`]: `command-can`, `stream-can`, `sync-state`,
//! `tactile-halt`), [`touch`] (`touch-can`, through a `dexctl teleop` mapper it starts),
//! [`web_can`] (`web-can`, the same through a `dexctl web` server it starts, as the touch page's packets),
//! the arm's ([`arm`]: `arm-command`, `arm-rt`), and on request only the
//! stop's ([`estop`]: `dexctl stop`, the console's button, Ctrl-C of
//! `dexctl up` → the hand's hold and the arm's ABORT) — each probe tagged so its
//! sample is matched exactly and an unmatched probe is counted as lost;
//! then print the table ([`report`]), write plots ([`plot`]) and JSON, and
//! compare with a baseline. The exit status is non-zero only when the tool
//! itself failed (no set, a path that could not be measured), never
//! because a figure is large.

mod arm;
pub mod can_listener;
pub mod echo;
mod estop;
mod figure;
mod hand;
mod platform;
mod plot;
mod probes;
mod report;
mod shm;
mod touch;
mod web_can;

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, bail};
use clap::ValueEnum;
use dex_runtime::ipc::Ipc;
use indicatif::{ProgressBar, ProgressStyle};
use shm_layout::emu::{EmuProbeKind, WorldState};
use shm_layout::services;

pub use estop::Via;
pub use figure::Figure;
use report::{Goal, Run};

/// The paths `dexctl latency` measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PathName {
    /// Shared memory: the project's IPC layer against raw iceoryx2.
    Shm,
    /// `hand/command` → the POSITION_CMD carrying it on the bus.
    CommandCan,
    /// `hand/command` stream (the teleoperation drive's) → the POSITION_CMD carrying it.
    StreamCan,
    /// SYNC on the bus → `hand/state` of that cycle.
    SyncState,
    /// First tactile scan in contact → the frame stopping the guarded finger.
    TactileHalt,
    /// TUIO bundle → POSITION_CMD through a `dexctl teleop` mapper the tool starts.
    TouchCan,
    /// The touch page's OSC packet on the WebSocket → POSITION_CMD, through a
    /// `dexctl web` server and a `dexctl teleop` mapper the tool starts.
    WebCan,
    /// `arm/command` → first byte on the serial line, and motion start.
    ArmCommand,
    /// ALTER status packet → correction; cycle jitter.
    ArmRt,
    /// A stop (`--via stop|web|sigint`) → the hand's hold on the bus and
    /// the ABORT at the arm controller. Only when asked: it latches the
    /// stop of the set (and clears it) once per sample.
    Estop,
}

const ALL_PATHS: [PathName; 9] = [
    PathName::Shm,
    PathName::CommandCan,
    PathName::StreamCan,
    PathName::SyncState,
    PathName::ArmCommand,
    PathName::ArmRt,
    PathName::TactileHalt,
    PathName::TouchCan,
    PathName::WebCan,
];

impl PathName {
    fn name(self) -> &'static str {
        match self {
            PathName::Shm => "shm",
            PathName::CommandCan => "command-can",
            PathName::StreamCan => "stream-can",
            PathName::SyncState => "sync-state",
            PathName::TactileHalt => "tactile-halt",
            PathName::TouchCan => "touch-can",
            PathName::WebCan => "web-can",
            PathName::ArmCommand => "arm-command",
            PathName::ArmRt => "arm-rt",
            PathName::Estop => "estop",
        }
    }

    /// Probes (or cycles) by default, in quick mode, and the progress units.
    fn default_count(self, quick: bool) -> u64 {
        let (full, q) = match self {
            PathName::Shm => (2000, 100),
            PathName::CommandCan | PathName::StreamCan => (300, 20),
            PathName::SyncState => (1500, 250),
            PathName::TactileHalt => (6, 1),
            PathName::TouchCan | PathName::WebCan => (10_000, 50),
            PathName::ArmCommand => (20, 2),
            PathName::ArmRt => (180, 36),
            PathName::Estop => (200, 3),
        };
        if quick { q } else { full }
    }
}

/// `dexctl latency`.
#[derive(Debug, clap::Args)]
pub struct LatencyArgs {
    /// Measure only these paths (repeat the flag; default: every path).
    #[arg(long, value_enum)]
    pub path: Vec<PathName>,
    /// Probes per path (sync-state: cycles; arm-rt: 28 ms cycles; touch-can,
    /// web-can: TUIO events, one per 10 ms; estop: stops per trigger).
    #[arg(long)]
    pub count: Option<u64>,
    /// touch-can: the fingers down, 1 (the thumb, which slides) or 2 (the
    /// index too, still beside it).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=touch::MAX_FINGERS as i64))]
    pub fingers: u8,
    /// Write per path a percentile curve and a time series (PNG and SVG) here.
    #[arg(long, value_name = "DIR")]
    pub plot: Option<PathBuf>,
    /// Write every histogram (with its serialized form) to this JSON file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Compare with an earlier run's JSON: ratio per figure.
    #[arg(long, value_name = "FILE")]
    pub baseline: Option<PathBuf>,
    /// The listener on the hand's bus: `emu` (the emulated finger nodes
    /// time-stamp what they receive; the default) or `socketcan:IFACE` (a
    /// second socket on the interface with kernel receive timestamps, for a
    /// set on real hardware or on vcan).
    #[arg(long, value_name = "LISTENER", default_value = "emu")]
    pub bus: String,
    /// A few seconds: only check that every path produces samples.
    #[arg(long)]
    pub quick: bool,
    /// estop: the triggers (repeat the flag; default `stop` and `web`, on
    /// the running set). `sigint` starts a `dexctl up` of its own per
    /// sample, so it is measured alone, on a prefix where no set runs.
    #[arg(long, value_enum)]
    pub via: Vec<Via>,
    /// (internal) the shared-memory echo process of a run.
    #[arg(long, hide = true, value_name = "RUN_ID")]
    pub shm_echo: Option<u64>,
}

/// Runs `dexctl latency`.
pub fn run(args: &LatencyArgs, prefix: &str) -> anyhow::Result<()> {
    if let Some(run_id) = args.shm_echo {
        return shm::echo(prefix, run_id);
    }
    let mut paths: Vec<PathName> = if args.path.is_empty() {
        ALL_PATHS.to_vec()
    } else {
        ALL_PATHS
            .iter()
            .copied()
            .filter(|p| args.path.contains(p))
            .collect()
    };
    if args.path.contains(&PathName::Estop) {
        paths.push(PathName::Estop);
    }
    let vias: Vec<Via> = if args.via.is_empty() {
        vec![Via::Stop, Via::Web]
    } else {
        args.via.clone()
    };
    let count = |p: PathName| args.count.unwrap_or(p.default_count(args.quick)).max(1);
    let clock = figure::RunClock::start();
    if paths.contains(&PathName::Estop) && vias.contains(&Via::Sigint) {
        if paths.len() > 1 || vias.len() > 1 {
            bail!(
                "--via sigint starts a `dexctl up` of its own per sample on a prefix where no set runs: measure it alone (`--path estop --via sigint`)"
            );
        }
        let wake =
            platform::WakeUp::start(clock).context("start the wake-up measurement thread")?;
        let (figures, note) = estop::sigint(prefix, count(PathName::Estop), &clock, &|| {})
            .context("path estop --via sigint")?;
        let run = Run {
            goals: Vec::new(),
            figures,
            notes: vec![note],
            platform: wake.finish(),
            servo: None,
            probes_missed: 0,
            quick: args.quick,
        };
        return finish(args, prefix, run, None);
    }
    let ipc = Ipc::open("dexctl_latency", prefix)?;
    let needs_hand = paths.iter().any(|p| {
        matches!(
            p,
            PathName::Estop
                | PathName::CommandCan
                | PathName::StreamCan
                | PathName::SyncState
                | PathName::TactileHalt
                | PathName::TouchCan
                | PathName::WebCan
        )
    });
    let needs_arm = paths.iter().any(|p| {
        matches!(
            p,
            PathName::ArmCommand
                | PathName::ArmRt
                | PathName::TactileHalt
                | PathName::TouchCan
                | PathName::WebCan
        )
    });
    let mut hand = if needs_hand || !paths.is_empty() {
        hand::Hand::open(&ipc).ok()
    } else {
        None
    };
    if needs_hand && hand.is_none() {
        bail!("no hand/state on prefix {prefix:?}: is the set running (dexctl up)?");
    }
    let mut arm_ports = if needs_arm {
        Some(arm::Arm::open(&ipc).with_context(|| format!("prefix {prefix:?}"))?)
    } else {
        None
    };
    let can_iface = match args.bus.as_str() {
        "emu" => None,
        b => Some(
            b.strip_prefix("socketcan:")
                .filter(|i| !i.is_empty())
                .with_context(|| {
                    format!(
                        "--bus {b:?}: expected `emu` or `socketcan:IFACE` (e.g. socketcan:can0)"
                    )
                })?,
        ),
    };
    let log = probes::ProbeLog::start(prefix, can_iface)?;
    let wake = platform::WakeUp::start(clock).context("start the wake-up measurement thread")?;

    let units: u64 = paths.iter().map(|&p| count(p)).sum();
    let bar = ProgressBar::new(units);
    bar.set_style(
        ProgressStyle::with_template("{msg:>14} [{bar:40}] {pos}/{len} {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let mut figures = Vec::new();
    let mut notes = Vec::new();
    let listen_mark = log.mark();
    let mut scan_period_ms = None;
    for &p in &paths {
        bar.set_message(p.name());
        let n = count(p);
        let base = bar.position();
        let tick = || bar.inc(1);
        let frac = |f: f64| bar.set_position(base + (f.clamp(0.0, 1.0) * n as f64) as u64);
        let bus_paths = matches!(
            p,
            PathName::Estop
                | PathName::CommandCan
                | PathName::StreamCan
                | PathName::SyncState
                | PathName::TactileHalt
                | PathName::TouchCan
                | PathName::WebCan
        );
        if bus_paths && !wait_for_bus(&log, listen_mark) {
            bail!(
                "{}: the bus listener ({}) saw no frame of the hand within 2 s on prefix {prefix:?} (with `--bus emu` the bus is observed by hw_emu's finger nodes; on real hardware or vcan use `--bus socketcan:IFACE`)",
                p.name(),
                args.bus
            );
        }
        let h = hand.as_mut();
        match p {
            PathName::Shm => {
                let (a, b) = shm::measure(prefix, n, &clock, &tick).context("path shm")?;
                figures.push(a);
                figures.push(b);
            }
            PathName::CommandCan => {
                let h = h.context("hand")?;
                figures.push(
                    hand::command_can(h, &log, n, &clock, &tick, false)
                        .context("path command-can")?,
                );
            }
            PathName::StreamCan => {
                let h = h.context("hand")?;
                figures.push(
                    hand::command_can(h, &log, n, &clock, &tick, true)
                        .context("path stream-can")?,
                );
            }
            PathName::SyncState => {
                let h = h.context("hand")?;
                let rate = h
                    .last
                    .map(|s| s.timing.rate_hz)
                    .filter(|r| *r > 1.0)
                    .unwrap_or(250.0);
                let d = Duration::from_secs_f64(n as f64 / rate);
                figures
                    .push(hand::sync_state(h, &log, d, &clock, &frac).context("path sync-state")?);
            }
            PathName::TactileHalt => {
                let h = h.context("hand")?;
                let a = arm_ports.as_mut().context("arm")?;
                let (fig, period) = tactile_halt(&ipc, h, a, &log, n, &clock, &tick)
                    .context("path tactile-halt")?;
                scan_period_ms = period;
                figures.push(fig);
            }
            PathName::TouchCan => {
                let h = h.context("hand")?;
                let a = arm_ports.as_mut().context("arm")?;
                let (figs, note) =
                    touch::touch_can(prefix, h, a, &log, n, args.fingers, &clock, &tick)
                        .context("path touch-can")?;
                figures.extend(figs);
                notes.push(note);
            }
            PathName::WebCan => {
                let h = h.context("hand")?;
                let a = arm_ports.as_mut().context("arm")?;
                let (fig, note) = web_can::web_can(prefix, h, a, &log, n, &clock, &tick)
                    .context("path web-can")?;
                figures.push(fig);
                notes.push(note);
            }
            PathName::ArmCommand => {
                let a = arm_ports.as_mut().context("arm")?;
                let (x, y) =
                    arm::arm_command(a, &log, n, &clock, &tick).context("path arm-command")?;
                figures.push(x);
                figures.push(y);
            }
            PathName::ArmRt => {
                let a = arm_ports.as_mut().context("arm")?;
                let d = Duration::from_nanos(n * 28_000_000);
                let (x, y) = arm::arm_rt(a, &log, d, &clock, &frac).context("path arm-rt")?;
                figures.push(x);
                figures.push(y);
            }
            PathName::Estop => {
                let h = h.context("hand")?;
                for &via in &vias {
                    let (figs, note) =
                        estop::on_the_set(prefix, &ipc, h, &log, via, n, &clock, &tick)
                            .context("path estop")?;
                    figures.extend(figs);
                    notes.push(note);
                }
            }
        }
        bar.set_position(base + n);
    }
    bar.finish_and_clear();
    let platform = wake.finish();
    let servo = hand.as_mut().and_then(hand::servo_timing);
    let run = Run {
        goals: Vec::new(),
        figures,
        notes,
        platform,
        servo,
        probes_missed: log.missed(),
        quick: args.quick,
    };
    finish(args, prefix, run, scan_period_ms)
}

/// The report of `run`: the goals, the table, plots, JSON, the baseline.
fn finish(
    args: &LatencyArgs,
    prefix: &str,
    mut run: Run,
    scan_period_ms: Option<f64>,
) -> anyhow::Result<()> {
    run.goals = goals(&run, scan_period_ms);
    print!("{}", report::table(&run));
    if let Some(dir) = &args.plot {
        for f in &run.figures {
            plot::write(dir, f)?;
        }
        if let Some((f, _)) = &run.platform {
            plot::write(dir, f)?;
        }
        println!("plots written to {}", dir.display());
    }
    if let Some(path) = &args.json {
        report::write_json(&run, prefix, path)?;
        println!("histograms written to {}", path.display());
    }
    if let Some(path) = &args.baseline {
        print!("{}", report::baseline(&run, path)?);
    }
    if args.quick {
        let empty: Vec<&str> = run
            .figures
            .iter()
            .filter(|f| f.samples() == 0)
            .map(|f| f.name.as_str())
            .collect();
        if !empty.is_empty() {
            bail!("--quick: no samples from {}", empty.join(", "));
        }
        println!("quick check: every available path produced samples");
    }
    Ok(())
}

/// Waits up to 2 s for the bus listener to have seen a frame.
fn wait_for_bus(log: &probes::ProbeLog, mark: usize) -> bool {
    let deadline = std::time::Instant::now() + Duration::from_secs(2);
    while std::time::Instant::now() < deadline {
        if hand::bus_listened(log, mark) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    false
}

/// The names of the emulated world's objects (empty on real hardware).
fn world_objects(ipc: &Ipc) -> Vec<String> {
    let Ok(sub) = ipc.subscriber::<WorldState>(&services::EMU_WORLD) else {
        return Vec::new();
    };
    let deadline = std::time::Instant::now() + Duration::from_secs(1);
    while std::time::Instant::now() < deadline {
        if let Ok(Some(w)) = sub.receive() {
            let n = (w.n_objects as usize).min(w.objects.len());
            return w.objects[..n]
                .iter()
                .map(|o| o.name.as_str().to_string())
                .collect();
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Vec::new()
}

/// `tactile-halt` with its set-up: the arm takes the hand, open, round an
/// object of the world (a stored location per known world object), the
/// probes close thumb and index on it, then the arm goes back where it was.
fn tactile_halt(
    ipc: &Ipc,
    hand: &mut hand::Hand,
    arm: &mut arm::Arm,
    log: &probes::ProbeLog,
    n: u64,
    clock: &figure::RunClock,
    tick: &dyn Fn(),
) -> anyhow::Result<(Figure, Option<f64>)> {
    let objects = world_objects(ipc);
    let Some((location, object)) = hand::pinch_site(&objects) else {
        bail!(
            "no object to close the fingers on: the world has {:?}; this path knows the \"cylinder\" of models/worlds/default.toml and the \"post\" of guarded.toml",
            objects
        );
    };
    let scans = ipc.subscriber::<shm_layout::tactile::TactileScan>(&services::TACTILE_SCAN)?;
    let motion = Duration::from_secs(30);
    hand::pose(hand, "open_hand", 0.5)?;
    arm.monitor("HERE latency_home", Duration::from_secs(3))?;
    arm.monitor(&format!("DO APPRO {location}, 100"), motion)?;
    arm.monitor(&format!("DO MOVES {location}"), motion)?;
    let mark = log.mark();
    let result = hand::tactile_halt(hand, &scans, log, n, clock, tick);
    let back = arm
        .monitor("DO DEPARTS 100", motion)
        .and_then(|()| arm.monitor("DO MOVE latency_home", motion));
    let fig = result?;
    back.with_context(|| format!("bring the arm back from {object}"))?;
    // The board's scan period, from its own time stamps.
    let mut t: Vec<u64> = log
        .kind_since(mark, EmuProbeKind::TactileScan)
        .iter()
        .map(|p| p.t_ns)
        .collect();
    t.sort_unstable();
    let mut d: Vec<u64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    d.sort_unstable();
    let period = d.get(d.len() / 2).map(|v| *v as f64 / 1e6);
    Ok((fig, period))
}

fn goals(run: &Run, scan_period_ms: Option<f64>) -> Vec<Goal> {
    let fig = |n: &str| run.figures.iter().find(|f| f.name == n && f.samples() > 0);
    let servo_ms = run
        .servo
        .map(|t| t.rate_hz)
        .filter(|r| *r > 1.0)
        .map(|r| 1e3 / r);
    let mut goals = Vec::new();
    if let (Some(a), Some(b)) = (fig("shm"), fig("shm-raw")) {
        let r50 = a.quantile_us(0.5) / b.quantile_us(0.5);
        let r99 = a.quantile_us(0.99) / b.quantile_us(0.99);
        goals.push(Goal {
            goal: "shm within 2× of raw iceoryx2 at p50 and p99".into(),
            met: Some(r50 <= 2.0 && r99 <= 2.0),
            detail: format!("p50 {r50:.2}×, p99 {r99:.2}×"),
        });
    }
    for name in ["command-can", "stream-can"] {
        if let (Some(f), Some(p)) = (fig(name), servo_ms) {
            let limit = p + 1.0;
            let v = f.quantile_us(0.99) / 1e3;
            goals.push(Goal {
                goal: format!("{name} p99 ≤ one servo period + 1 ms"),
                met: Some(v <= limit),
                detail: format!("p99 {v:.2} ms, limit {limit:.2} ms"),
            });
        }
    }
    if let (Some(f), Some(p), Some(s)) = (fig("tactile-halt"), servo_ms, scan_period_ms) {
        let limit = p + s;
        let v = f.quantile_us(0.99) / 1e3;
        goals.push(Goal {
            goal: "tactile-halt p99 ≤ one scan period + one servo period".into(),
            met: Some(v <= limit),
            detail: format!("p99 {v:.2} ms, limit {limit:.2} ms"),
        });
    }
    for (via, limit_ms) in [("stop", 10.0), ("web", 15.0), ("sigint", 15.0)] {
        for what in ["hold", "abort"] {
            if let Some(f) = fig(&format!("estop-{via}-{what}")) {
                let v = f.quantile_us(0.99) / 1e3;
                goals.push(Goal {
                    goal: format!("estop-{via}-{what} p99 ≤ {limit_ms} ms"),
                    met: Some(v <= limit_ms),
                    detail: format!("p99 {v:.2} ms over {} stops ({} lost)", f.samples(), f.lost),
                });
            }
        }
    }
    if let Some(f) = fig("touch-can") {
        let v = f.quantile_us(0.99) / 1e3;
        goals.push(Goal {
            goal: "touch-can p99 ≤ 5 ms".into(),
            met: Some(v <= 5.0),
            detail: format!(
                "p99 {v:.2} ms over {} events ({} lost)",
                f.samples(),
                f.lost
            ),
        });
    }
    goals
}
