//! `dexctl up`: starts the set in order, waits until every process reports
//! healthy, prints the status table, then watches: a process that exits or
//! misses its heartbeat deadline is restarted with back-off (and its dead
//! iceoryx2 node cleaned); too many restarts stop the whole set with an
//! error naming the process and its last stderr lines. Ctrl-C or SIGTERM
//! latches the emergency stop, stops the children in reverse order and
//! leaves no shared-memory files of the prefix behind.
//!
//! The run directory of the prefix (`dex_runtime::rundir`) holds what must
//! outlive `dexctl up`: the e-stop latch, persisted on every change and
//! restored at start (so a set restarted after a crash of `dexctl up` comes
//! up stopped if it was stopped), and the pids of the set, which `dexctl
//! stop` signals when shared memory is unusable and `dexctl clean` checks.

use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use dex_runtime::ipc::{Ipc, IpcService};
use dex_runtime::process::{
    EStopWatch, Heartbeat, install_termination_handler, terminate_requested,
};
use iceoryx2::port::publisher::Publisher;
use shm_layout::health::{EStop, ProcessState};
use shm_layout::services;

use crate::launch::child::{Running, describe};
use crate::launch::health_board::{HealthBoard, Row, render, row_of};
use crate::launch::manifest::Loaded;
use crate::launch::plan::{Plan, ProcSpec};
use crate::launch::restart::{Decision, RestartPolicy};

/// Watch-loop period.
const TICK: Duration = Duration::from_millis(50);
/// How long a child gets to exit after SIGTERM.
const STOP_GRACE: Duration = Duration::from_secs(3);

enum Phase {
    /// Started, not yet healthy.
    Starting(Running),
    /// Healthy at least once.
    Up(Running),
    /// Dead, to be restarted at the instant.
    Waiting(Instant),
}

struct Slot {
    spec: ProcSpec,
    phase: Phase,
    policy: RestartPolicy,
    restarts: u32,
    last_tail: Vec<String>,
}

/// Keeps the emergency-stop latch alive for processes that start later: the
/// newest change seen is republished periodically with its own sequence
/// number, so it never overrides a newer change.
struct EStopRelay {
    watch: EStopWatch,
    publisher: Publisher<IpcService, EStop, ()>,
    last: Option<EStop>,
    last_sent: Instant,
}

impl EStopRelay {
    fn new(ipc: &Ipc) -> anyhow::Result<Self> {
        Ok(Self {
            watch: EStopWatch::new(ipc)?,
            publisher: ipc.publisher::<EStop>(&services::SYSTEM_ESTOP)?,
            last: None,
            last_sent: Instant::now(),
        })
    }

    fn latch(&mut self, origin: &str) {
        let s = EStop {
            seq: self.watch.seq().max(shm_layout::monotonic_ns() / 1000) + 1,
            time_ns: shm_layout::monotonic_ns(),
            latched: 1,
            _pad: [0; 7],
            origin: shm_layout::FixedText::new(origin),
        };
        let _ = self.publisher.send_copy(s);
        self.last = Some(s);
    }

    fn tick(&mut self) -> bool {
        let seq_before = self.watch.seq();
        let latched = self.watch.poll();
        if self.watch.seq() != seq_before {
            // Whoever changed it persisted it too; this covers a change by
            // a publisher that could not write the run directory.
            dex_runtime::process::persist(
                self.watch.prefix(),
                &EStop {
                    seq: self.watch.seq(),
                    time_ns: shm_layout::monotonic_ns(),
                    latched: u8::from(latched),
                    _pad: [0; 7],
                    origin: shm_layout::FixedText::new("dexctl up"),
                },
            );
        }
        if self.watch.seq() != seq_before || self.last.is_none() {
            self.last = Some(EStop {
                seq: self.watch.seq(),
                time_ns: shm_layout::monotonic_ns(),
                latched: u8::from(latched),
                _pad: [0; 7],
                origin: shm_layout::FixedText::new("dexctl up"),
            });
        }
        if self.last_sent.elapsed() >= Duration::from_millis(500)
            && let Some(s) = self.last
            && s.seq > 0
        {
            let _ = self.publisher.send_copy(s);
            self.last_sent = Instant::now();
        }
        latched || self.last.is_some_and(|s| s.latched != 0)
    }
}

/// Runs the set of `loaded` under `prefix` until Ctrl-C/SIGTERM (Ok) or a
/// process fails for good (Err).
pub fn up(loaded: &Loaded, plan: Plan) -> anyhow::Result<()> {
    let missing: Vec<_> = plan.procs.iter().filter(|p| !p.program.exists()).collect();
    if !missing.is_empty() {
        bail!(
            "cannot start the set: {} not built (looked in {}); build them with `cargo build --release --workspace`",
            missing
                .iter()
                .map(|p| p.name)
                .collect::<Vec<_>>()
                .join(", "),
            crate::launch::plan::bin_dir().display()
        );
    }
    install_termination_handler();
    let prefix = plan.prefix.clone();
    let ipc = Ipc::open("dexctl_up", &prefix)?;
    ipc.cleanup_dead_nodes();
    if ipc
        .alive_nodes()
        .iter()
        .filter(|n| n.as_str() == "dexctl_up")
        .count()
        > 1
    {
        bail!(
            "a set with prefix {prefix:?} is already up (another `dexctl up` is running); stop it first or use --prefix"
        );
    }
    let run_dir = dex_runtime::rundir::ensure_run_dir(&prefix)
        .with_context(|| format!("create the run directory of prefix {prefix:?}"))?;
    if plan.link_dir == run_dir {
        dex_runtime::rundir::ensure_private_dir(&plan.link_dir)
    } else {
        std::fs::create_dir_all(&plan.link_dir)
    }
    .with_context(|| format!("create the link directory {}", plan.link_dir.display()))?;

    let sup = &loaded.manifest.supervisor;
    let hb_timeout = Duration::from_millis(*sup.heartbeat_timeout_ms.get_ref());
    let startup_timeout = Duration::from_secs_f64(*sup.startup_timeout_s.get_ref());
    let mut board = HealthBoard::new(&ipc)?;
    let mut hb = Heartbeat::new(&ipc, "dexctl")?;
    let mut relay = EStopRelay::new(&ipc)?;
    let epoch = Instant::now();

    let mut slots: Vec<Slot> = Vec::new();
    let result = (|| -> anyhow::Result<()> {
        // Start in order, each healthy before the next (hw_emu's links must
        // exist before the controllers open them).
        eprintln!(
            "dexctl: starting {} processes (prefix {prefix:?})",
            plan.procs.len()
        );
        let deadline = Instant::now() + startup_timeout;
        for spec in &plan.procs {
            let mut run = Running::start(spec, &prefix)?;
            record_pids(&prefix, &slots, Some((spec.name, run.pid())));
            loop {
                board.poll();
                hb.beat_if_due(false)?;
                relay.tick();
                if terminate_requested() {
                    run.stop(STOP_GRACE);
                    return Ok(());
                }
                if let Some(status) = run.exited() {
                    bail!(
                        "{} {} during start-up; its last stderr lines:\n{}",
                        spec.name,
                        describe(status),
                        indent(&run.stderr_tail())
                    );
                }
                if let Some((h, _)) = board.of_pid(spec.name, run.pid())
                    && matches!(
                        ProcessState::try_from(h.state),
                        Ok(ProcessState::Healthy | ProcessState::Degraded)
                    )
                {
                    break;
                }
                if Instant::now() > deadline {
                    let tail = run.stderr_tail();
                    run.kill();
                    bail!(
                        "{} did not report healthy within {:.1} s of the set's start; its last stderr lines:\n{}",
                        spec.name,
                        startup_timeout.as_secs_f64(),
                        indent(&tail)
                    );
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            slots.push(Slot {
                spec: spec.clone(),
                phase: Phase::Up(run),
                policy: RestartPolicy::new(
                    *sup.max_restarts.get_ref(),
                    Duration::from_secs(*sup.restart_window_s.get_ref()),
                    Duration::from_millis(*sup.backoff_initial_ms.get_ref()),
                    Duration::from_millis(*sup.backoff_max_ms.get_ref()),
                ),
                restarts: 0,
                last_tail: Vec::new(),
            });
        }
        record_pids(&prefix, &slots, None);
        let elapsed = deadline.saturating_duration_since(Instant::now());
        println!(
            "dexctl: all {} processes healthy after {:.2} s",
            slots.len(),
            startup_timeout.saturating_sub(elapsed).as_secs_f64()
        );
        print!("{}", render(&rows(&slots, &board)));
        println!("dexctl: watching; Ctrl-C stops the set");

        loop {
            std::thread::sleep(TICK);
            if terminate_requested() {
                return Ok(());
            }
            board.poll();
            let latched = relay.tick();
            hb.estop(latched);
            hb.update(ProcessState::Healthy, &restart_summary(&slots));
            hb.beat_if_due(false)?;
            let now = epoch.elapsed();
            let pids_before = pids_of(&slots);
            for slot in &mut slots {
                watch(
                    slot,
                    &board,
                    &ipc,
                    &prefix,
                    hb_timeout,
                    startup_timeout,
                    now,
                )?;
            }
            if pids_of(&slots) != pids_before {
                record_pids(&prefix, &slots, None);
            }
        }
    })();

    // Shutdown, whatever happened: latch the stop (hand holds, arm aborts),
    // then stop the children in reverse order.
    relay.latch("dexctl up shutdown");
    std::thread::sleep(Duration::from_millis(50));
    for slot in slots.iter_mut().rev() {
        let name = slot.spec.name;
        if let Phase::Starting(run) | Phase::Up(run) = &mut slot.phase {
            let pid = run.pid();
            let status = run.stop(STOP_GRACE);
            eprintln!(
                "dexctl: stopped {name} (pid {pid}): {}",
                status
                    .map(describe)
                    .unwrap_or_else(|| "could not be reaped".into())
            );
        }
    }
    drop(relay);
    drop(hb);
    drop(board);
    drop(ipc);
    // The run directory keeps a latch set on purpose (by `dexctl stop`, not
    // by this shutdown); the PTY links and pids go.
    if plan.link_dir != run_dir {
        let _ = std::fs::remove_dir_all(&plan.link_dir);
    }
    let _ = dex_runtime::rundir::clean_run_dir(&prefix);
    // Another terminal's `dexctl status` may hold a node for a moment: retry.
    let deadline = Instant::now() + Duration::from_secs(3);
    let outcome = loop {
        match dex_runtime::ipc::retire_prefix(&prefix) {
            Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(50)),
            other => break other,
        }
    };
    match outcome {
        Ok(left) if left.is_empty() => {
            eprintln!("dexctl: set stopped; shared memory of {prefix:?} removed")
        }
        Ok(left) => eprintln!("dexctl: set stopped; could not remove {left:?}"),
        Err(e) => eprintln!("dexctl: set stopped; {e}"),
    }
    result
}

fn pids_of(slots: &[Slot]) -> Vec<u32> {
    slots
        .iter()
        .filter_map(|s| match &s.phase {
            Phase::Starting(r) | Phase::Up(r) => Some(r.pid()),
            Phase::Waiting(_) => None,
        })
        .collect()
}

/// Writes the pids file: this `dexctl up`, every running child and `extra`
/// (a child being started). A failure is reported, not fatal.
fn record_pids(prefix: &str, slots: &[Slot], extra: Option<(&str, u32)>) {
    let mut pids = vec![dex_runtime::rundir::SetPid {
        name: "dexctl".into(),
        pid: std::process::id(),
    }];
    for s in slots {
        if let Phase::Starting(r) | Phase::Up(r) = &s.phase {
            pids.push(dex_runtime::rundir::SetPid {
                name: s.spec.name.into(),
                pid: r.pid(),
            });
        }
    }
    if let Some((name, pid)) = extra {
        pids.push(dex_runtime::rundir::SetPid {
            name: name.into(),
            pid,
        });
    }
    if let Err(e) = dex_runtime::rundir::store_pids(prefix, &pids) {
        eprintln!("dexctl: could not record the pids of the set: {e}");
    }
}

fn indent(lines: &[String]) -> String {
    if lines.is_empty() {
        return "    (nothing)".to_string();
    }
    lines
        .iter()
        .map(|l| format!("    {l}"))
        .collect::<Vec<_>>()
        .join("\n")
}

fn restart_summary(slots: &[Slot]) -> String {
    let r: Vec<String> = slots
        .iter()
        .filter(|s| s.restarts > 0)
        .map(|s| format!("{}×{}", s.spec.name, s.restarts))
        .collect();
    if r.is_empty() {
        String::new()
    } else {
        format!("restarts: {}", r.join(" "))
    }
}

fn rows(slots: &[Slot], board: &HealthBoard) -> Vec<Row> {
    slots
        .iter()
        .map(|s| {
            let mut row = match board.get(s.spec.name) {
                Some(h) => row_of(h, 2000),
                None => Row {
                    process: s.spec.name.to_string(),
                    pid: None,
                    state: "-".into(),
                    loop_rate_hz: 0.0,
                    faults: 0,
                    heartbeat_age_ms: None,
                    restarts: None,
                    estop: false,
                    note: String::new(),
                    epoch: None,
                },
            };
            row.restarts = Some(s.restarts);
            row
        })
        .collect()
}

/// One watch step of one process.
fn watch(
    slot: &mut Slot,
    board: &HealthBoard,
    ipc: &Ipc,
    prefix: &str,
    hb_timeout: Duration,
    startup_timeout: Duration,
    now: Duration,
) -> anyhow::Result<()> {
    let name = slot.spec.name;
    let death = match &mut slot.phase {
        Phase::Waiting(at) => {
            if Instant::now() >= *at {
                let run = Running::start(&slot.spec, prefix)?;
                eprintln!("dexctl: restarted {name} (pid {})", run.pid());
                slot.phase = Phase::Starting(run);
            }
            None
        }
        Phase::Starting(run) => {
            if let Some(status) = run.exited() {
                Some((describe(status), run.stderr_tail()))
            } else if let Some((h, _)) = board.of_pid(name, run.pid())
                && h.state == ProcessState::Healthy.as_u8()
            {
                eprintln!("dexctl: {name} (pid {}) healthy again", run.pid());
                let Phase::Starting(run) =
                    std::mem::replace(&mut slot.phase, Phase::Waiting(Instant::now()))
                else {
                    unreachable!("matched Starting above")
                };
                slot.phase = Phase::Up(run);
                None
            } else if run.uptime() > startup_timeout {
                let tail = run.stderr_tail();
                run.kill();
                Some((
                    format!(
                        "did not report healthy within {:.1} s",
                        startup_timeout.as_secs_f64()
                    ),
                    tail,
                ))
            } else {
                None
            }
        }
        Phase::Up(run) => {
            if let Some(status) = run.exited() {
                Some((describe(status), run.stderr_tail()))
            } else {
                let age = board.of_pid(name, run.pid()).map(|(_, age)| age);
                match age {
                    Some(a) if a as u128 <= hb_timeout.as_millis() => None,
                    _ => {
                        let tail = run.stderr_tail();
                        run.kill();
                        Some((
                            format!(
                                "missed its heartbeat deadline ({} ms without a heartbeat)",
                                age.map_or("no heartbeat".to_string(), |a| a.to_string())
                            ),
                            tail,
                        ))
                    }
                }
            }
        }
    };
    let Some((why, tail)) = death else {
        return Ok(());
    };
    let cleaned = ipc.cleanup_dead_nodes();
    slot.last_tail = tail;
    match slot.policy.on_death(now) {
        Decision::RestartAfter(delay) => {
            slot.restarts += 1;
            eprintln!(
                "dexctl: {name} {why}; cleaned {cleaned} dead node(s); restarting in {} ms (restart {} within {} s)",
                delay.as_millis(),
                slot.policy.recent_restarts(),
                slot.policy_window_s()
            );
            slot.phase = Phase::Waiting(Instant::now() + delay);
            Ok(())
        }
        Decision::GiveUp { restarts_in_window } => {
            slot.phase = Phase::Waiting(Instant::now() + Duration::from_secs(3600));
            bail!(
                "{name} {why} after {restarts_in_window} restarts within {} s; stopping the set. Its last stderr lines:\n{}",
                slot.policy_window_s(),
                indent(&slot.last_tail)
            )
        }
    }
}

impl Slot {
    fn policy_window_s(&self) -> u64 {
        self.policy.window().as_secs()
    }
}
