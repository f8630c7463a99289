//! `dexctl clean`: removes what a crash of a set left behind — the
//! iceoryx2 files of the prefix (dead nodes' resources, the management
//! segment, anything else named after the prefix) and the run directory's
//! pids and PTY links — and says what it removed. Refused while any process
//! of the prefix is alive (a node iceoryx2 sees alive, or a recorded pid
//! that still runs). A latched e-stop is kept: clear it with
//! `dexctl stop --clear`.

use dex_runtime::rundir;

/// Cleans prefix `prefix`; prints each removed path.
pub fn clean(prefix: &str) -> anyhow::Result<()> {
    dex_runtime::ipc::validate_prefix(prefix)?;
    let running: Vec<String> = rundir::load_pids(prefix)
        .into_iter()
        .filter(rundir::is_set_process)
        .map(|p| format!("{} (pid {})", p.name, p.pid))
        .collect();
    if !running.is_empty() {
        anyhow::bail!(
            "prefix {prefix:?} is in use: {} still run{}; stop the set first (`dexctl stop`, then Ctrl-C its `dexctl up`)",
            running.join(", "),
            if running.len() == 1 { "s" } else { "" }
        );
    }
    let before = dex_runtime::ipc::prefix_files(prefix);
    // Removes dead nodes and the management segment; refuses a live node.
    match dex_runtime::ipc::retire_prefix(prefix) {
        Ok(_) => {}
        Err(e @ dex_runtime::ipc::IpcError::StillInUse { .. }) => {
            anyhow::bail!("prefix {prefix:?} is in use: {e}")
        }
        // Damaged shared memory: no node can be listed; remove by name below.
        Err(_) => {}
    }
    // Whatever iceoryx2 could not remove (a damaged segment) goes by name:
    // no process of the prefix is alive, so nothing uses these files.
    for f in dex_runtime::ipc::prefix_files(prefix) {
        std::fs::remove_file(&f).map_err(|e| anyhow::anyhow!("remove {}: {e}", f.display()))?;
    }
    let mut removed: Vec<_> = before.into_iter().filter(|f| !f.exists()).collect();
    let run = rundir::clean_run_dir(prefix)?;
    removed.extend(run.removed);
    if removed.is_empty() {
        println!("prefix {prefix:?}: nothing to clean");
    } else {
        println!("prefix {prefix:?}: removed");
        for f in &removed {
            println!("  {}", f.display());
        }
    }
    if let Some(latch) = run.kept_latch {
        println!(
            "kept {}: the emergency stop is latched (clear it with `dexctl stop --clear`)",
            latch.display()
        );
    }
    Ok(())
}
