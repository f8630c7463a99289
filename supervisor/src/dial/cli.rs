//! `dexctl check FILE` and `dexctl run [--dry-run] FILE`: the DIAL engine's
//! command line. dexctl's `main.rs` wires these `Args` structs and `check`/
//! `run` functions into its subcommands.
//!
//! `dexctl run` prints each start, end and stretch to stdout as it happens
//! (one line each, [`Progress`]'s format), then the report table, then —
//! when the set runs on hw_emu — the world as the run left it. With
//! `--json` it prints no live lines: stdout holds one JSON document, the
//! report with a `world` field (null on real hardware and in dry runs).
//! On the set (not in dry runs) it publishes the run's `dial/timeline`.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use shm_layout::emu::WorldState;
use shm_layout::monotonic_ns;

use super::devices::DeviceBackend;
use super::engine::{self, Options, Progress, RealClock};
use super::library::{Library, LibraryPaths};
use super::schedule::Schedule;
use super::sim::{SimBackend, SimClock};
use super::timeline::{Timeline, TimelinePublisher};
use super::{Diagnostics, Program};

/// Where the names a script may use come from.
#[derive(Debug, Clone, clap::Args)]
pub struct ModelArgs {
    /// Pose library (default: models/poses.toml of the project).
    #[arg(long)]
    pub poses: Option<PathBuf>,
    /// VAL-II programs and locations: a directory of .v2 files or one file (default: models/val2).
    #[arg(long)]
    pub val2: Option<PathBuf>,
}

impl ModelArgs {
    fn library(&self) -> anyhow::Result<Library> {
        let root = kinematics::project_root();
        let defaults = LibraryPaths::under(&root);
        Library::load(&LibraryPaths {
            poses: self.poses.clone().unwrap_or(defaults.poses),
            val2: self.val2.clone().unwrap_or(defaults.val2),
        })
    }
}

/// `dexctl check FILE`: load and check a script; print its diagnostics, or
/// its schedule.
#[derive(Debug, Clone, clap::Args)]
pub struct CheckArgs {
    /// The script.
    pub file: PathBuf,
    /// Print the schedule (or the errors) as JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub models: ModelArgs,
}

/// `dexctl run FILE`: run a script on the set that `dexctl up` started, or
/// (`--dry-run`) against a simulated clock and backend.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// The script.
    pub file: PathBuf,
    /// Tick period in ms (overrides `@tick`; default 100).
    #[arg(long, value_parser = dex_runtime::duration::millis)]
    pub tick_ms: Option<Duration>,
    /// Run against a simulated clock and backend: no devices, no waiting.
    #[arg(long)]
    pub dry_run: bool,
    /// Print the report (and the world, on hw_emu) as one JSON document, and no live lines.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub models: ModelArgs,
}

/// How long `dexctl run` waits for hw_emu's world after a run; real
/// hardware has none, and this is what it costs there.
const WORLD_WAIT: Duration = Duration::from_millis(300);

/// hw_emu publishes the world every 50 ms, and a new subscriber first gets
/// the last sample: waiting a little longer makes that one from after the
/// run's last tick.
const WORLD_SETTLE: Duration = Duration::from_millis(60);

fn load(
    file: &std::path::Path,
    models: &ModelArgs,
    json: bool,
) -> anyhow::Result<Result<std::sync::Arc<Program>, ExitCode>> {
    let lib = models.library()?;
    match super::load_file(file, &lib) {
        Ok(p) => Ok(Ok(p)),
        Err(diags) => {
            if json {
                println!("{}", serde_json::to_string_pretty(&diags_json(&diags))?);
            } else {
                eprint!("{}", diags.render());
                eprintln!(
                    "dexctl: {}: {} error{}",
                    file.display(),
                    diags.total(),
                    if diags.total() == 1 { "" } else { "s" }
                );
            }
            Ok(Err(ExitCode::FAILURE))
        }
    }
}

/// Diagnostics as data: code, file, line, col, message, label, help.
pub fn diags_json(diags: &Diagnostics) -> serde_json::Value {
    let list: Vec<serde_json::Value> = diags
        .0
        .iter()
        .map(|d| {
            serde_json::json!({
                "code": d.kind.code(),
                "file": d.source.name,
                "line": d.line(),
                "col": d.col(),
                "message": d.message,
                "label": d.label,
                "help": d.help,
            })
        })
        .collect();
    serde_json::json!({ "ok": false, "errors": list, "omitted": diags.1 })
}

/// Runs `dexctl check`.
pub fn check(args: &CheckArgs) -> anyhow::Result<ExitCode> {
    let program = match load(&args.file, &args.models, args.json)? {
        Ok(p) => p,
        Err(code) => return Ok(code),
    };
    let schedule = Schedule::of(&program);
    if args.json {
        let v = serde_json::json!({ "ok": true, "schedule": schedule });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        print!("{}", schedule.table());
    }
    Ok(ExitCode::SUCCESS)
}

/// Runs `dexctl run`. `prefix` is the iceoryx2 prefix of the set.
pub fn run(args: &RunArgs, prefix: &str) -> anyhow::Result<ExitCode> {
    let program = match load(&args.file, &args.models, args.json)? {
        Ok(p) => p,
        Err(code) => return Ok(code),
    };
    let opts = Options {
        tick_override: args.tick_ms,
        ..Options::default()
    };
    // A closed stdout (`dexctl run … | head`) must not panic in the middle
    // of a run, which would leave the hand and the arm without a hold or a
    // stop: write errors are dropped. Ticks are not printed.
    let json = args.json;
    let print = move |p: &Progress<'_>| {
        if !json && !matches!(p, Progress::Tick { .. }) {
            let _ = writeln!(std::io::stdout(), "{p}");
        }
    };
    if !args.dry_run {
        let mut backend = DeviceBackend::open(prefix)
            .with_context(|| format!("running {}", args.file.display()))?;
        let script = args.file.display().to_string();
        let mut timeline = Timeline::new(&script, &Schedule::of(&program), monotonic_ns());
        let publisher = match TimelinePublisher::start(prefix, &timeline) {
            Ok(p) => Some(p),
            Err(e) => {
                eprintln!("dexctl run: no timeline on shared memory ({e:#}); the run goes on");
                None
            }
        };
        let clock = RealClock::default();
        let (report, result) = engine::run_observed(
            &program,
            &clock,
            &mut backend,
            &opts,
            &mut |p: &Progress<'_>| {
                print(p);
                timeline.observe(p, monotonic_ns());
                if let Some(publisher) = &publisher {
                    publisher.update(&timeline);
                }
            },
        );
        let elapsed = engine::Clock::now(&clock);
        timeline.finish(&result, monotonic_ns());
        if let Some(failed @ 1..) = publisher.map(|p| p.finish(&timeline)) {
            eprintln!("dexctl run: {failed} dial/timeline sample(s) could not be published");
        }
        if let (n @ 1.., Some(last)) = backend.dropped_publishes() {
            eprintln!(
                "dexctl run: {n} hold/abort/pause/resume request(s) could not be published (last: {last}); the devices may not have stopped or resumed as the run asked"
            );
        }
        let world = world_after_run(prefix);
        return finish(args.json, &report, result, elapsed, "s", world.as_ref());
    }
    let mut observer = print;
    let clock = SimClock::default();
    let mut backend = SimBackend::new();
    let (report, result) =
        engine::run_observed(&program, &clock, &mut backend, &opts, &mut observer);
    finish(
        args.json,
        &report,
        result,
        engine::Clock::now(&clock),
        "s simulated",
        None,
    )
}

/// The world as the run left it, when the set runs on hw_emu; `None` on
/// real hardware, which has no world (not an error).
fn world_after_run(prefix: &str) -> Option<WorldState> {
    std::thread::sleep(WORLD_SETTLE);
    crate::launch::world_cmd::latest_world(prefix, WORLD_WAIT).ok()
}

fn finish(
    json: bool,
    report: &engine::Report,
    result: Result<(), engine::RunError>,
    elapsed: Duration,
    unit: &str,
    world: Option<&WorldState>,
) -> anyhow::Result<ExitCode> {
    if json {
        let v = serde_json::json!({
            "ok": result.is_ok(),
            "error": result.as_ref().err().map(|e| e.to_string()),
            "report": report,
            "elapsed_s": elapsed.as_secs_f64(),
            "world": world,
        });
        println!(
            "{}",
            serde_json::to_string_pretty(&v).context("encoding the report")?
        );
    } else {
        print!("{}", report_table(report, elapsed, unit));
        if let Some(w) = world {
            print!("{}", crate::launch::world_cmd::render(w));
        }
    }
    match result {
        Ok(()) => Ok(ExitCode::SUCCESS),
        Err(e) => {
            eprintln!("dexctl: run failed: {e}");
            Ok(ExitCode::FAILURE)
        }
    }
}

/// The run's table: occurrences by start tick, stretches, then the totals
/// (`unit`: "s" or "s simulated").
pub fn report_table(report: &engine::Report, elapsed: Duration, unit: &str) -> String {
    let mut rows = report.executed.clone();
    rows.sort_by_key(|r| (r.start, r.request_id));
    let mut out = format!(
        "{:<16}  {:<14}  {:>5}  {:>5}  {:<8}  {}\n",
        "event", "instruction", "start", "end", "outcome", "resource"
    );
    for r in &rows {
        let _ = writeln!(
            out,
            "{:<16}  {:<14}  {:>5}  {:>5}  {:<8}  {}",
            r.event,
            r.instruction,
            r.start,
            r.end,
            r.outcome.as_str(),
            r.resource
        );
    }
    for (tick, d) in &report.stretches {
        let _ = writeln!(out, "tick {tick} stretched {:.3} s", d.as_secs_f64());
    }
    let _ = writeln!(
        out,
        "{} ticks, {:.3} {unit}",
        report.ticks,
        elapsed.as_secs_f64()
    );
    out
}
