//! `dexctl`: parses the command line and runs the subcommand.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::{Parser, Subcommand};
use supervisor::latency::echo;
use supervisor::launch::{clean, manifest, plan, status, stop, up, world_cmd};

/// Controller of a dextrous hand on a PUMA 560: start the process set,
/// inspect it, stop it.
#[derive(Debug, Parser)]
#[command(name = "dexctl", version)]
struct Cli {
    /// iceoryx2 system prefix: several sets (and parallel tests) can share a
    /// machine under different prefixes.
    #[arg(long, global = true, env = "DEX_PREFIX")]
    prefix: Option<String>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Start the set and watch it until Ctrl-C (default: everything on the emulators).
    Up {
        /// TOML manifest of the set (default: the built-in one; see `--print-default`).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Print the built-in manifest and exit.
        #[arg(long)]
        print_default: bool,
        /// World file for hw_emu, instead of the manifest's `hw_emu.world`
        /// (a relative path is taken from the current directory).
        #[arg(long, value_name = "FILE")]
        world: Option<PathBuf>,
        /// Also serve the web front end on ADDR (IP:PORT), as a process of
        /// the set (`web`); see `dexctl web --help`.
        #[arg(long, value_name = "ADDR")]
        web: Option<String>,
        /// The web front end's access token (required on every address; one
        /// is generated and printed when not given).
        #[arg(
            long,
            value_name = "TOKEN",
            env = "DEX_WEB_TOKEN",
            hide_env_values = true,
            requires = "web"
        )]
        web_token: Option<String>,
        /// A fixed token for the web front end: this file's first line
        /// (refused when group or others may read or write it: chmod 600).
        #[arg(long, value_name = "FILE", requires = "web")]
        web_token_file: Option<PathBuf>,
        /// Record every service of the run into this MCAP file (as `dexctl record`), from the set's start until it stops.
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<PathBuf>,
    },
    /// Print the status table of the running set.
    Status {
        #[arg(long)]
        json: bool,
    },
    /// Print the samples of a service (hand/state, tactile/scan, arm/state, system/health, ...).
    Echo {
        service: String,
        #[arg(long)]
        json: bool,
        /// Stop after N samples.
        #[arg(long)]
        count: Option<u64>,
        /// Fail if no sample arrives for this many seconds.
        #[arg(long, allow_negative_numbers = true, value_parser = dex_runtime::duration::seconds)]
        timeout: Option<Duration>,
    },
    /// Print the emulated world's objects and outcome.
    World {
        #[arg(long)]
        json: bool,
    },
    /// Latch the emergency stop (the hand holds, the arm aborts) or clear it.
    Stop {
        /// Clear the latch.
        #[arg(long)]
        clear: bool,
    },
    /// Remove what a crashed set left (iceoryx2 files, pids, PTY links) when
    /// no process of the prefix is alive; a latched e-stop is kept.
    Clean,
    /// Send one primitive to the hand and wait for its outcome.
    Hand(hand_ctl::cli::HandArgs),
    /// Show the four tactile pads live (or their features as JSON).
    Tactile(tactile_ctl::cli::TactileArgs),
    /// Jog the arm: where, move, ex, cmd, touch, abort.
    Arm(arm_bridge::cli::ArmArgs),
    /// Check a DIAL script: diagnostics, or its schedule.
    Check(supervisor::dial::cli::CheckArgs),
    /// Run a DIAL script on the running set (or --dry-run on a simulated clock).
    Run(supervisor::dial::cli::RunArgs),
    /// Measure the latency of every path of the running set: table, plots, JSON.
    Latency(supervisor::latency::LatencyArgs),
    /// Teleoperation from a TUIO touch surface: drive the hand and arm live
    /// (the mapper), or record / replay a touch trace.
    Teleop(supervisor::teleop::cli::TeleopArgs),
    /// Serve the browser front end for the running set: the console (`/`)
    /// and the touch page (`/touch`).
    Web(supervisor::web::WebArgs),
    /// Record the services of the running set into an MCAP file (JSON channels Foxglove opens).
    Record(supervisor::record::cli::RecordArgs),
}

fn prefix(cli: &Option<String>, loaded: Option<&manifest::Loaded>) -> String {
    cli.clone()
        .or_else(|| loaded.and_then(|l| l.manifest.prefix.as_ref().map(|p| p.get_ref().clone())))
        .unwrap_or_else(|| dex_runtime::ipc::DEFAULT_PREFIX.to_string())
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Up {
            config,
            print_default,
            world,
            web,
            web_token,
            web_token_file,
            record,
        } => {
            if print_default {
                print!("{}", manifest::DEFAULT_MANIFEST);
                return Ok(ExitCode::SUCCESS);
            }
            let mut loaded = match &config {
                Some(path) => manifest::load(path)?,
                None => manifest::builtin(),
            };
            if let Some(world) = &world {
                let cwd = std::env::current_dir()
                    .context("--world: find the current directory a relative path is taken from")?;
                loaded.override_world(world, &cwd)?;
            }
            let prefix = prefix(&cli.prefix, Some(&loaded));
            dex_runtime::ipc::validate_prefix(&prefix)?;
            let mut plan = plan::plan(&loaded, &prefix)?;
            if let Some(bind) = &web {
                plan::add_web(
                    &mut plan,
                    &loaded,
                    bind,
                    web_token.as_deref(),
                    web_token_file.as_deref(),
                )?;
            }
            up::up(&loaded, plan, record.as_deref()).map(|()| ExitCode::SUCCESS)
        }
        Command::Check(args) => supervisor::dial::cli::check(&args),
        // Handed to `dexctl up` it opens no shared memory, so it has none to
        // retire on its way out (its fallback retires what it opened).
        Command::Stop { clear } => {
            let prefix = prefix(&cli.prefix, None);
            stop::stop(&prefix, clear).map(|()| ExitCode::SUCCESS)
        }
        Command::Teleop(args) => {
            let prefix = prefix(&cli.prefix, None);
            supervisor::teleop::cli::run(&args, &prefix).map(|()| ExitCode::SUCCESS)
        }
        Command::Web(args) => {
            let prefix = prefix(&cli.prefix, None);
            supervisor::web::run(&args, &prefix).map(|()| ExitCode::SUCCESS)
        }
        Command::Record(args) => {
            let prefix = prefix(&cli.prefix, None);
            let result = supervisor::record::cli::run(&args, &prefix);
            let _ = dex_runtime::ipc::retire_prefix(&prefix);
            result
        }
        tool => {
            let prefix = prefix(&cli.prefix, None);
            let ok = |r: anyhow::Result<()>| r.map(|()| ExitCode::SUCCESS);
            let result = match tool {
                Command::Hand(args) => hand_ctl::cli::run(&args, &prefix),
                Command::Tactile(args) => tactile_ctl::cli::run(&args, &prefix),
                Command::Arm(args) => arm_bridge::cli::run(&args, &prefix),
                Command::Run(args) => supervisor::dial::cli::run(&args, &prefix),
                Command::Latency(args) => ok(supervisor::latency::run(&args, &prefix)),
                Command::Status { json } => ok(status::status(&prefix, json)),
                Command::Echo {
                    service,
                    json,
                    count,
                    timeout,
                } => ok(echo::echo(
                    &prefix,
                    &echo::EchoOpts {
                        service,
                        json,
                        count,
                        timeout,
                    },
                )),
                Command::World { json } => ok(world_cmd::world(&prefix, json)),
                Command::Clean => ok(clean::clean(&prefix)),
                Command::Up { .. }
                | Command::Check(_)
                | Command::Stop { .. }
                | Command::Teleop(_)
                | Command::Web(_)
                | Command::Record(_) => {
                    unreachable!("handled above")
                }
            };
            // A tool that finds no set running must not leave the prefix's
            // shared memory behind (refused while any process of it lives).
            let _ = dex_runtime::ipc::retire_prefix(&prefix);
            result
        }
    }
}

/// Exit status when the reader of stdout went away (`dexctl … | head -1`):
/// 128 + SIGPIPE, what a shell reports for a Unix tool that stopped there.
const BROKEN_PIPE_EXIT: u8 = 141;

/// Whether a panic is `print!`/`eprint!` failing because the reader of the
/// pipe closed it (EPIPE), not a bug.
fn is_broken_pipe(payload: &(dyn std::any::Any + Send)) -> bool {
    let msg = payload
        .downcast_ref::<String>()
        .map(String::as_str)
        .or_else(|| payload.downcast_ref::<&str>().copied())
        .unwrap_or("");
    msg.starts_with("failed printing to std")
        && (msg.contains("os error 32") || msg.contains("Broken pipe"))
}

fn main() -> ExitCode {
    // A closed pipe is how a reader says it has seen enough: every
    // subcommand then ends quietly (no panic message), and as it unwinds
    // its shared-memory nodes are dropped cleanly, which SIGPIPE's default
    // (killing the process) would not do.
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if !is_broken_pipe(info.payload()) {
            default_hook(info);
        }
    }));
    let cli = Cli::parse();
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(cli))) {
        Ok(Ok(code)) => code,
        Ok(Err(e))
            if e.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            }) =>
        {
            ExitCode::from(BROKEN_PIPE_EXIT)
        }
        Ok(Err(e)) => {
            // stderr may be the closed pipe too: never panic here.
            use std::io::Write;
            let _ = writeln!(std::io::stderr(), "dexctl: error: {e:#}");
            ExitCode::FAILURE
        }
        Err(payload) if is_broken_pipe(payload.as_ref()) => ExitCode::from(BROKEN_PIPE_EXIT),
        Err(payload) => std::panic::resume_unwind(payload),
    }
}
