//! `dexctl record -o FILE.mcap [--services a,b,…] [--duration-s N]`:
//! records until Ctrl-C/SIGTERM or the duration, finalizes the file, and
//! prints `recorded N samples of S services, D dropped` with a line per
//! service. A write error stops it at once; it then says how many messages
//! it wrote and lost, leaves a file any MCAP reader opens, and exits
//! non-zero.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use super::channels;
use super::session::Session;

/// `dexctl record`.
#[derive(Debug, Clone, clap::Args)]
pub struct RecordArgs {
    /// The MCAP file to write (created or replaced).
    #[arg(short = 'o', long = "output", value_name = "FILE.mcap")]
    pub output: PathBuf,
    /// The services to record, comma-separated (default: every service but latency/*).
    #[arg(long, value_name = "a,b,…")]
    pub services: Option<String>,
    /// Stop after this many seconds (default: at Ctrl-C).
    #[arg(long, value_name = "N", allow_negative_numbers = true, value_parser = dex_runtime::duration::seconds)]
    pub duration_s: Option<Duration>,
}

/// Runs `dexctl record` on the set of `prefix`.
pub fn run(args: &RecordArgs, prefix: &str) -> anyhow::Result<ExitCode> {
    let duration = args.duration_s;
    let specs = channels::choose(args.services.as_deref())?;
    dex_runtime::process::install_termination_handler();
    let session = Session::start(prefix, specs, &args.output)?;
    eprintln!(
        "dexctl record: recording {} to {}{}",
        args.services.as_deref().unwrap_or("every service"),
        args.output.display(),
        duration.map_or(" until Ctrl-C".to_string(), |d| format!(
            " for {:.1} s",
            d.as_secs_f64()
        ))
    );
    let started = Instant::now();
    // A write error (a full disk) stops the recording at once.
    while !dex_runtime::process::terminate_requested()
        && !session.failed()
        && duration.is_none_or(|d| started.elapsed() < d)
    {
        std::thread::sleep(Duration::from_millis(20));
    }
    let summary = session.stop();
    print!("dexctl record: {}", summary.render());
    Ok(if summary.write_error.is_some() {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}
