//! `dexctl`: parses the command line and runs the subcommand.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::{Parser, Subcommand};
use supervisor::{echo, manifest, plan, status, stop, up, world_cmd};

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
        #[arg(long)]
        timeout: Option<f64>,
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
}

fn prefix(cli: &Option<String>, loaded: Option<&manifest::Loaded>) -> String {
    cli.clone()
        .or_else(|| loaded.and_then(|l| l.manifest.prefix.as_ref().map(|p| p.get_ref().clone())))
        .unwrap_or_else(|| shm_layout::ipc::DEFAULT_PREFIX.to_string())
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Up {
            config,
            print_default,
            world,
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
            shm_layout::ipc::validate_prefix(&prefix)?;
            let plan = plan::plan(&loaded, &prefix)?;
            up::up(&loaded, plan).map(|()| ExitCode::SUCCESS)
        }
        Command::Check(args) => supervisor::dial::cli::check(&args),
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
                        timeout: timeout.map(Duration::from_secs_f64),
                    },
                )),
                Command::World { json } => ok(world_cmd::world(&prefix, json)),
                Command::Stop { clear } => ok(stop::stop(&prefix, clear)),
                Command::Up { .. } | Command::Check(_) => unreachable!("handled above"),
            };
            // A tool that finds no set running must not leave the prefix's
            // shared memory behind (refused while any process of it lives).
            let _ = shm_layout::ipc::retire_prefix(&prefix);
            result
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("dexctl: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
