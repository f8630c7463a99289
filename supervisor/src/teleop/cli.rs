//! `dexctl teleop --record FILE` and `--replay FILE`: touch traces through
//! the real UDP path. Recording listens on the TUIO address and writes every
//! datagram with its arrival time (until Ctrl-C or `--count`); replaying
//! sends each one to the TUIO address at its recorded time. Both print a
//! one-line summary on stderr, decoded by the same decoder the mapper uses.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;

use super::config::DEFAULT_TUIO;
use super::listener::TuioListener;
use super::trace::{TraceWriter, load_trace, record, replay};
use super::tuio::TuioDecoder;

/// Arguments of `dexctl teleop`.
#[derive(Debug, Clone, clap::Args)]
pub struct TeleopArgs {
    /// UDP address of the TUIO input: listened on, or sent to by --replay
    /// (default 127.0.0.1:3333; another address only when given here).
    #[arg(long, value_name = "ADDR:PORT")]
    pub tuio: Option<SocketAddr>,
    /// A tracker address or network (`192.0.2.7`, `192.0.2.0/24`) whose
    /// TUIO a non-loopback --tuio takes, besides the manifest's
    /// `teleop.tuio_allow` (repeatable).
    #[arg(long, value_name = "IP[/LEN]")]
    pub tuio_allow: Vec<super::config::AllowNet>,
    /// Record the TUIO datagrams arriving on --tuio into FILE (until Ctrl-C or --count).
    #[arg(long, value_name = "FILE", conflicts_with = "replay")]
    pub record: Option<PathBuf>,
    /// Send the datagrams of trace FILE to --tuio at their recorded times.
    #[arg(long, value_name = "FILE")]
    pub replay: Option<PathBuf>,
    /// With --record: stop after this many datagrams.
    #[arg(long, requires = "record")]
    pub count: Option<u64>,
    /// Manifest whose `[teleop]` table sets the mapper's numbers (default:
    /// the built-in defaults).
    #[arg(long, value_name = "FILE", conflicts_with_all = ["record", "replay"])]
    pub config: Option<PathBuf>,
    /// Print one JSON line per mapper cycle on stdout instead of the status line.
    #[arg(long, conflicts_with_all = ["record", "replay"])]
    pub json: bool,
    /// Run the mapper loop at normal priority: no SCHED_FIFO, no memory
    /// lock, no CPU wake-up latency request.
    #[arg(long)]
    pub no_realtime: bool,
    /// The mapper loop's SCHED_FIFO priority (below hand_ctl's servo, 80).
    #[arg(long, default_value_t = super::run::RT_PRIORITY, value_parser = clap::value_parser!(i32).range(1..=99))]
    pub rt_priority: i32,
    /// The process name of its heartbeat (`dexctl status`): a second mapper
    /// beside a set's own `teleop` needs a name of its own (letters,
    /// digits, `_`, `-`; at most 20 bytes).
    #[arg(long, default_value = crate::launch::plan::TELEOP, value_parser = crate::process_name)]
    pub name: String,
}

impl TeleopArgs {
    fn addr(&self) -> SocketAddr {
        self.tuio.unwrap_or(DEFAULT_TUIO)
    }
}

/// Runs `dexctl teleop`: the mapper on the set of `prefix`, or with
/// `--record` / `--replay` a touch trace.
pub fn run(args: &TeleopArgs, prefix: &str) -> anyhow::Result<()> {
    if let Some(path) = &args.record {
        return record_cmd(args.addr(), &args.tuio_allow, path, args.count);
    }
    if let Some(path) = &args.replay {
        return replay_cmd(args.addr(), path);
    }
    let mut cfg = match &args.config {
        Some(path) => crate::launch::manifest::load(path)?
            .manifest
            .teleop
            .unwrap_or_default(),
        None => super::config::TeleopConfig::default(),
    };
    let output = if args.json {
        super::run::Output::Json
    } else {
        super::run::Output::Status
    };
    cfg.tuio_allow.extend_from_slice(&args.tuio_allow);
    let realtime = (!args.no_realtime).then_some(args.rt_priority);
    super::run::run(prefix, &args.name, cfg, args.tuio, output, realtime)
}

fn record_cmd(
    addr: SocketAddr,
    allow: &[super::config::AllowNet],
    path: &Path,
    count: Option<u64>,
) -> anyhow::Result<()> {
    let stop = dex_runtime::process::install_termination_handler();
    let mut listener = TuioListener::bind(addr, allow)?;
    let file =
        File::create(path).with_context(|| format!("--record: create {}", path.display()))?;
    let mut writer = TraceWriter::new(BufWriter::new(file))
        .with_context(|| format!("--record: write {}", path.display()))?;
    eprintln!(
        "recording TUIO on {} into {} (Ctrl-C stops)",
        listener.local_addr()?,
        path.display()
    );
    let n = record(
        &mut listener,
        &mut writer,
        Duration::from_millis(100),
        |n| stop.load(std::sync::atomic::Ordering::Relaxed) || count.is_some_and(|c| n >= c),
    )
    .with_context(|| format!("--record: {}", path.display()))?;
    let mut out = writer
        .finish()
        .with_context(|| format!("--record: write {}", path.display()))?;
    out.flush()?;
    eprintln!("recorded {n} datagrams into {}", path.display());
    Ok(())
}

fn replay_cmd(addr: SocketAddr, path: &Path) -> anyhow::Result<()> {
    let trace = load_trace(path).context("--replay")?;
    let mut dec = TuioDecoder::new();
    let mut frames = Vec::new();
    for r in &trace {
        dec.feed(&r.datagram, r.t_ns, &mut frames);
    }
    let span = trace.last().map_or(0, |r| r.t_ns) as f64 * 1e-9;
    eprintln!(
        "replaying {} datagrams ({} TUIO frames, {} dropped by the decoder) over {span:.2} s to {addr}",
        trace.len(),
        frames.len(),
        dec.counters().dropped()
    );
    let stats = replay(&trace, addr).with_context(|| format!("--replay: send to {addr}"))?;
    eprintln!(
        "sent {} datagrams, worst lateness {:.2} ms",
        stats.sent,
        stats.max_late.as_secs_f64() * 1e3
    );
    Ok(())
}
