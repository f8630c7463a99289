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

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use dex_runtime::ipc::Ipc;
use dex_runtime::process::{
    EStopPublisher, Heartbeat, install_termination_handler, terminate_requested,
};
use shm_layout::health::ProcessState;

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
    publisher: EStopPublisher,
    last_sent: Instant,
}

/// How often the relay repeats the newest change.
const RELAY_PERIOD: Duration = Duration::from_millis(500);

impl EStopRelay {
    fn new(ipc: &Ipc) -> anyhow::Result<Self> {
        Ok(Self {
            publisher: EStopPublisher::new(ipc)?,
            last_sent: Instant::now(),
        })
    }

    /// Latches the stop for the set's shutdown; not persisted, so the next
    /// `dexctl up` does not come up stopped because this one stopped.
    fn latch(&mut self, origin: &str) -> anyhow::Result<()> {
        self.publisher
            .send_unpersisted(true, origin)
            .map(|_| ())
            .context("latch the emergency stop for the shutdown")
    }

    /// Follows the latch and repeats it when due: whether it is latched, and
    /// whether the repetition (if due) went out.
    fn tick(&mut self) -> (bool, anyhow::Result<()>) {
        let latched = self.publisher.follow("dexctl up");
        let mut sent = Ok(());
        if self.last_sent.elapsed() >= RELAY_PERIOD {
            self.last_sent = Instant::now();
            sent = self
                .publisher
                .resend()
                .context("republish the emergency-stop latch");
        }
        (latched, sent)
    }
}

/// Runs the set of `loaded` under `prefix` until Ctrl-C/SIGTERM (Ok) or a
/// process fails for good (Err).
pub fn up(loaded: &Loaded, plan: Plan, record: Option<&Path>) -> anyhow::Result<()> {
    check_built(&plan)?;
    install_termination_handler();
    let ipc = claim_prefix(&plan.prefix)?;
    let run_dir = prepare_dirs(&plan)?;
    // The latch, ready before anyone asks: `dexctl stop` hands its request
    // over the control socket, and SIGINT/SIGTERM latch the moment they come.
    let latch = crate::launch::latch::LatchService::start(&plan.prefix, "dexctl_up_latch")?;
    let control = crate::launch::latch::ControlServer::start(
        &plan.prefix,
        latch.handle(),
        dex_runtime::process::termination_wakeup().ok(),
    )?;
    // The recording starts before the first process, so it holds the
    // whole run, and ends after the last has stopped.
    let recording = match record {
        Some(path) => {
            let r = crate::record::session::Session::start(
                &plan.prefix,
                crate::record::channels::choose(None)?,
                path,
            )?;
            eprintln!("dexctl: recording every service to {}", path.display());
            Some(r)
        }
        None => None,
    };
    let mut set = Set::new(loaded, &plan, ipc)?;
    let result = set.start_all(&plan).and_then(|started| {
        if started {
            set.watch_until_stopped()
        } else {
            Ok(())
        }
    });
    // Shutdown, whatever happened: latch the stop (hand holds, arm aborts),
    // then stop the children in reverse order.
    set.stop_children();
    drop(set);
    drop(control);
    drop(latch);
    if let Some(r) = recording {
        eprint!("dexctl: {}", r.stop().render());
    }
    // The run directory keeps a latch set on purpose (by `dexctl stop`, not
    // by this shutdown); the PTY links and pids go.
    if plan.link_dir != run_dir {
        let _ = std::fs::remove_dir_all(&plan.link_dir);
    }
    let _ = dex_runtime::rundir::clean_run_dir(&plan.prefix);
    retire_shared_memory(&plan.prefix);
    result
}

/// Fails naming the binaries of the plan that are not built.
fn check_built(plan: &Plan) -> anyhow::Result<()> {
    let missing: Vec<_> = plan.procs.iter().filter(|p| !p.program.exists()).collect();
    if missing.is_empty() {
        return Ok(());
    }
    bail!(
        "cannot start the set: {} not built (looked in {}); build them with `cargo build --release --workspace`",
        missing
            .iter()
            .map(|p| p.name)
            .collect::<Vec<_>>()
            .join(", "),
        crate::launch::plan::bin_dir().display()
    )
}

/// Opens the prefix's shared memory as `dexctl_up`, refusing a prefix whose
/// set is already up.
fn claim_prefix(prefix: &str) -> anyhow::Result<Ipc> {
    let ipc = Ipc::open("dexctl_up", prefix)?;
    ipc.cleanup_dead_nodes();
    let ups = ipc
        .alive_nodes()
        .iter()
        .filter(|n| n.as_str() == "dexctl_up")
        .count();
    if ups > 1 {
        bail!(
            "a set with prefix {prefix:?} is already up (another `dexctl up` is running); stop it first or use --prefix"
        );
    }
    Ok(ipc)
}

/// Creates the run directory and the link directory; returns the run directory.
fn prepare_dirs(plan: &Plan) -> anyhow::Result<std::path::PathBuf> {
    let prefix = &plan.prefix;
    let run_dir = dex_runtime::rundir::ensure_run_dir(prefix)
        .with_context(|| format!("create the run directory of prefix {prefix:?}"))?;
    if plan.link_dir == run_dir {
        dex_runtime::rundir::ensure_private_dir(&plan.link_dir)
    } else {
        std::fs::create_dir_all(&plan.link_dir)
    }
    .with_context(|| format!("create the link directory {}", plan.link_dir.display()))?;
    Ok(run_dir)
}

/// Removes the prefix's shared memory; another terminal's `dexctl status`
/// may hold a node for a moment, so it retries for a while.
fn retire_shared_memory(prefix: &str) {
    let deadline = Instant::now() + Duration::from_secs(3);
    let outcome = loop {
        match dex_runtime::ipc::retire_prefix(prefix) {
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
}

/// The running set as `dexctl up` sees it.
struct Set {
    prefix: String,
    board: HealthBoard,
    hb: Heartbeat,
    relay: EStopRelay,
    slots: Vec<Slot>,
    epoch: Instant,
    hb_timeout: Duration,
    startup_timeout: Duration,
    policy: RestartPolicy,
    /// Failed e-stop publishes, reported in `dexctl up`'s own health record.
    faults: u64,
    /// `ipc` last: the ports above are dropped before the node.
    ipc: Ipc,
}

impl Set {
    fn new(loaded: &Loaded, plan: &Plan, ipc: Ipc) -> anyhow::Result<Self> {
        let sup = &loaded.manifest.supervisor;
        Ok(Self {
            prefix: plan.prefix.clone(),
            board: HealthBoard::new(&ipc)?,
            hb: Heartbeat::new(&ipc, "dexctl")?,
            relay: EStopRelay::new(&ipc)?,
            slots: Vec::new(),
            epoch: Instant::now(),
            hb_timeout: Duration::from_millis(*sup.heartbeat_timeout_ms.get_ref()),
            startup_timeout: Duration::from_secs_f64(*sup.startup_timeout_s.get_ref()),
            policy: RestartPolicy::new(
                *sup.max_restarts.get_ref(),
                Duration::from_secs(*sup.restart_window_s.get_ref()),
                Duration::from_millis(*sup.backoff_initial_ms.get_ref()),
                Duration::from_millis(*sup.backoff_max_ms.get_ref()),
            ),
            faults: 0,
            ipc,
        })
    }

    /// Follows the e-stop; a failed publish is counted and shown, not fatal.
    fn relay_tick(&mut self) -> bool {
        let (latched, sent) = self.relay.tick();
        if let Err(e) = sent {
            self.count_fault(&e);
        }
        latched
    }

    fn count_fault(&mut self, e: &anyhow::Error) {
        self.faults += 1;
        self.hb.loop_figures(0.0, 0, self.faults);
        self.hb.update(ProcessState::Healthy, &format!("{e:#}"));
    }

    /// Starts the processes in order, each healthy before the next (hw_emu's
    /// links must exist before the controllers open them). False when a
    /// termination was requested meanwhile.
    fn start_all(&mut self, plan: &Plan) -> anyhow::Result<bool> {
        eprintln!(
            "dexctl: starting {} processes (prefix {:?})",
            plan.procs.len(),
            self.prefix
        );
        let deadline = Instant::now() + self.startup_timeout;
        for spec in &plan.procs {
            let Some(run) = self.start_healthy(spec, deadline)? else {
                return Ok(false);
            };
            self.slots.push(Slot {
                spec: spec.clone(),
                phase: Phase::Up(run),
                policy: self.policy.clone(),
                restarts: 0,
                last_tail: Vec::new(),
            });
        }
        record_pids(&self.prefix, &self.slots, None);
        let elapsed = deadline.saturating_duration_since(Instant::now());
        println!(
            "dexctl: all {} processes healthy after {:.2} s",
            self.slots.len(),
            self.startup_timeout.saturating_sub(elapsed).as_secs_f64()
        );
        print!("{}", render(&rows(&self.slots, &self.board)));
        println!("dexctl: watching; Ctrl-C stops the set");
        Ok(true)
    }

    /// Starts one process and waits until it reports healthy (None: a
    /// termination was requested, the process is stopped).
    fn start_healthy(
        &mut self,
        spec: &ProcSpec,
        deadline: Instant,
    ) -> anyhow::Result<Option<Running>> {
        let mut run = Running::start(spec, &self.prefix)?;
        record_pids(&self.prefix, &self.slots, Some((spec.name, run.pid())));
        loop {
            self.board.poll();
            self.hb.beat_if_due(false)?;
            self.relay_tick();
            if terminate_requested() {
                run.stop(STOP_GRACE);
                return Ok(None);
            }
            if let Some(status) = run.exited() {
                bail!(
                    "{} {} during start-up; its last stderr lines:\n{}",
                    spec.name,
                    describe(status),
                    indent(&run.stderr_tail())
                );
            }
            if let Some((h, _)) = self.board.of_pid(spec.name, run.pid())
                && matches!(
                    ProcessState::try_from(h.state),
                    Ok(ProcessState::Healthy | ProcessState::Degraded)
                )
            {
                return Ok(Some(run));
            }
            if Instant::now() > deadline {
                let tail = run.stderr_tail();
                run.kill();
                bail!(
                    "{} did not report healthy within {:.1} s of the set's start; its last stderr lines:\n{}",
                    spec.name,
                    self.startup_timeout.as_secs_f64(),
                    indent(&tail)
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Watches the set until Ctrl-C/SIGTERM (Ok) or a process fails for good.
    fn watch_until_stopped(&mut self) -> anyhow::Result<()> {
        loop {
            // A child's death wakes the tick at once: a restart of the arm's
            // bridge is what stops a program its predecessor left running.
            crate::launch::child::wait_for_exit(&pids_of(&self.slots), TICK);
            if terminate_requested() {
                return Ok(());
            }
            self.board.poll();
            let latched = self.relay_tick();
            self.hb.estop(latched);
            if self.faults == 0 {
                self.hb
                    .update(ProcessState::Healthy, &restart_summary(&self.slots));
            }
            self.hb.beat_if_due(false)?;
            let now = self.epoch.elapsed();
            let pids_before = pids_of(&self.slots);
            let watching = Watching {
                board: &self.board,
                ipc: &self.ipc,
                prefix: &self.prefix,
                hb_timeout: self.hb_timeout,
                startup_timeout: self.startup_timeout,
                now,
            };
            for slot in &mut self.slots {
                watching.step(slot)?;
            }
            if pids_of(&self.slots) != pids_before {
                record_pids(&self.prefix, &self.slots, None);
            }
        }
    }

    /// Latches the stop and stops the children in reverse order.
    fn stop_children(&mut self) {
        if let Err(e) = self.relay.latch(dex_runtime::process::SHUTDOWN_ORIGIN) {
            eprintln!("dexctl: {e:#}; stopping the set anyway");
        }
        std::thread::sleep(Duration::from_millis(50));
        for slot in self.slots.iter_mut().rev() {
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
    }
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
    crate::launch::health_board::restart_note(slots.iter().map(|s| (s.spec.name, s.restarts)))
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

/// What a watch step of one process looks at.
struct Watching<'a> {
    board: &'a HealthBoard,
    ipc: &'a Ipc,
    prefix: &'a str,
    hb_timeout: Duration,
    startup_timeout: Duration,
    /// Time since `dexctl up` started (the restart policy's clock).
    now: Duration,
}

/// Why a process is taken for dead, and its last stderr lines.
type Death = (String, Vec<String>);

impl Watching<'_> {
    /// One watch step of one process.
    fn step(&self, slot: &mut Slot) -> anyhow::Result<()> {
        let death = match &mut slot.phase {
            Phase::Waiting(at) => {
                if Instant::now() >= *at {
                    let run = Running::start(&slot.spec, self.prefix)?;
                    eprintln!("dexctl: restarted {} (pid {})", slot.spec.name, run.pid());
                    slot.phase = Phase::Starting(run);
                }
                None
            }
            Phase::Starting(run) => match self.starting(slot.spec.name, run) {
                Ok(()) => {
                    eprintln!(
                        "dexctl: {} (pid {}) healthy again",
                        slot.spec.name,
                        run.pid()
                    );
                    let Phase::Starting(run) =
                        std::mem::replace(&mut slot.phase, Phase::Waiting(Instant::now()))
                    else {
                        unreachable!("matched Starting above")
                    };
                    slot.phase = Phase::Up(run);
                    None
                }
                Err(death) => death,
            },
            Phase::Up(run) => self.up(slot.spec.name, run),
        };
        match death {
            Some(death) => self.on_death(slot, death),
            None => Ok(()),
        }
    }

    /// A restarted process: Ok once healthy, Err(Some) when dead, Err(None)
    /// while still starting.
    fn starting(&self, name: &str, run: &mut Running) -> Result<(), Option<Death>> {
        if let Some(status) = run.exited() {
            return Err(Some((describe(status), run.stderr_tail())));
        }
        if let Some((h, _)) = self.board.of_pid(name, run.pid())
            && h.state == ProcessState::Healthy.as_u8()
        {
            return Ok(());
        }
        if run.uptime() > self.startup_timeout {
            let tail = run.stderr_tail();
            run.kill();
            return Err(Some((
                format!(
                    "did not report healthy within {:.1} s",
                    self.startup_timeout.as_secs_f64()
                ),
                tail,
            )));
        }
        Err(None)
    }

    /// A running process: dead when it exited or missed its heartbeat deadline.
    fn up(&self, name: &str, run: &mut Running) -> Option<Death> {
        if let Some(status) = run.exited() {
            return Some((describe(status), run.stderr_tail()));
        }
        let age = self.board.of_pid(name, run.pid()).map(|(_, age)| age);
        match age {
            Some(a) if a as u128 <= self.hb_timeout.as_millis() => None,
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

    /// Restarts a dead process after its back-off, or gives up on the set.
    fn on_death(&self, slot: &mut Slot, (why, tail): Death) -> anyhow::Result<()> {
        let name = slot.spec.name;
        let cleaned = self.ipc.cleanup_dead_nodes();
        slot.last_tail = tail;
        match slot.policy.on_death(self.now) {
            Decision::RestartAfter(delay) => {
                slot.restarts += 1;
                eprintln!(
                    "dexctl: {name} {why}; cleaned {cleaned} dead node(s); restarting in {} ms (restart {} within {} s)",
                    delay.as_millis(),
                    slot.policy.recent_restarts(),
                    slot.policy_window_s()
                );
                slot.phase = Phase::Waiting(Instant::now() + delay);
                if delay.is_zero() {
                    let run = Running::start(&slot.spec, self.prefix)?;
                    eprintln!("dexctl: restarted {name} (pid {})", run.pid());
                    slot.phase = Phase::Starting(run);
                }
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
}

impl Slot {
    fn policy_window_s(&self) -> u64 {
        self.policy.window().as_secs()
    }
}
