//! `dexctl stop [--clear]`: latches (or clears) the emergency stop, and
//! waits until the processes that own devices confirm it in their
//! heartbeats.
//!
//! With `dexctl up` running, the request goes to it over the control
//! socket of the run directory ([`crate::launch::latch`]): its latch thread
//! has its node and publisher open already, so the stop is published the
//! moment it arrives, and the devices' confirmation (a heartbeat they send
//! at once when they act on a change) comes back within milliseconds.
//! Without `dexctl up` (gone, or a set started by hand), `dexctl stop`
//! opens shared memory itself and publishes.
//!
//! When the prefix's shared memory is unusable (damaged, or not ours), a
//! latch cannot be published: `dexctl stop` then persists the latch in the
//! run directory (so anything restarted comes up stopped) and sends SIGTERM
//! to the processes recorded in its pids file — `dexctl up` first, which
//! latches over its own, still working, ports and stops the children in
//! order; then any child still running (each holds/aborts as it shuts
//! down).

use std::time::{Duration, Instant};

use dex_runtime::ipc::Ipc;
use dex_runtime::process::EStopPublisher;

use crate::launch::health_board::HealthBoard;
use crate::launch::latch::{Handed, hand_to_up};

/// Latches (`clear == false`) or clears the stop; prints who confirmed.
/// Hands the request to `dexctl up` when it runs; else publishes itself,
/// falling back to signals for a latch when shared memory fails.
pub fn stop(prefix: &str, clear: bool) -> anyhow::Result<()> {
    let origin = if clear {
        "dexctl stop --clear"
    } else {
        "dexctl stop"
    };
    match hand_to_up(prefix, clear, origin)? {
        Handed::Done(sentence) => println!("{sentence}"),
        Handed::NotTaken(_) => {
            let result = change(prefix, clear, origin);
            // With no set running, leave no shared memory of the prefix
            // behind (refused while any process of it lives).
            let _ = dex_runtime::ipc::retire_prefix(prefix);
            println!("{}", result?);
        }
    }
    Ok(())
}

/// Latches (`clear == false`) or clears the stop in the name of `origin`
/// (`dexctl stop`, `dexctl web`), waits for the devices to confirm, and
/// returns what happened in a sentence. Falls back to signals for a latch
/// when shared memory fails.
pub fn change(prefix: &str, clear: bool, origin: &str) -> anyhow::Result<String> {
    let opened = Ipc::open("dexctl_stop", prefix)
        .map_err(anyhow::Error::from)
        .and_then(|ipc| {
            let board = HealthBoard::new(&ipc)?;
            let publisher = EStopPublisher::new(&ipc)?;
            Ok((ipc, board, publisher))
        });
    match opened {
        Ok((_ipc, board, publisher)) => {
            crate::launch::latch::change_once(board, publisher, prefix, clear, origin)
        }
        Err(e) if !clear => stop_by_signals(prefix, &e),
        Err(e) => Err(e.context("cannot clear the emergency stop")),
    }
}

/// Latches by signals: shared memory of `prefix` failed with `why`.
fn stop_by_signals(prefix: &str, why: &anyhow::Error) -> anyhow::Result<String> {
    use dex_runtime::rundir;
    eprintln!(
        "dexctl: shared memory of prefix {prefix:?} is unusable ({why:#}); stopping the set by signals"
    );
    let latch = rundir::PersistedLatch {
        latched: true,
        seq: shm_layout::monotonic_ns() / 1000 + 1,
        origin: "dexctl stop (signals)".into(),
    };
    let persisted = rundir::store_latch(prefix, &latch);
    let recorded = rundir::load_pids(prefix);
    let alive = |p: &rundir::SetPid| rundir::is_set_process(p);
    let targets: Vec<_> = recorded.iter().filter(|p| alive(p)).cloned().collect();
    if targets.is_empty() {
        anyhow::bail!(
            "{why:#}; the latch is persisted in {} ({}), but no process of the set is recorded as running there to signal",
            rundir::run_dir(prefix).display(),
            match &persisted {
                Ok(()) => "restarts come up stopped".to_string(),
                Err(e) => format!("could not write it: {e}"),
            }
        );
    }
    let term = |p: &rundir::SetPid| {
        let _ = nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(p.pid as i32),
            nix::sys::signal::Signal::SIGTERM,
        );
    };
    // `dexctl up` first: it stops its children in order.
    let (up, children): (Vec<_>, Vec<_>) = targets.iter().partition(|p| p.name == "dexctl");
    up.iter().for_each(|p| term(p));
    let all_gone = |within: Duration| {
        let end = Instant::now() + within;
        loop {
            if !targets.iter().any(alive) {
                return true;
            }
            if Instant::now() >= end {
                return false;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    if up.is_empty() || !all_gone(Duration::from_secs(15)) {
        children.iter().filter(|p| alive(p)).for_each(|p| term(p));
        all_gone(Duration::from_secs(5));
    }
    let left: Vec<_> = targets.iter().filter(|p| alive(p)).collect();
    let names = |v: &[&rundir::SetPid]| {
        v.iter()
            .map(|p| format!("{} (pid {})", p.name, p.pid))
            .collect::<Vec<_>>()
            .join(", ")
    };
    if !left.is_empty() {
        anyhow::bail!(
            "sent SIGTERM to the set of prefix {prefix:?}, but {} still run",
            names(&left)
        );
    }
    if let Err(e) = persisted {
        eprintln!("dexctl: could not persist the latch: {e}");
    }
    Ok(format!(
        "emergency stop latched by signals (shared memory unusable): stopped {}; run `dexctl clean` before starting the set again",
        names(&targets.iter().collect::<Vec<_>>())
    ))
}
