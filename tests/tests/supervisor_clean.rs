//! What a crash leaves is cleaned: a standalone process that exits leaves
//! no shared memory of its prefix; after kill -9 of `dexctl up`, `dexctl
//! clean` refuses while the set still runs, then removes the rest (iceoryx2
//! files, pids, PTY links) and says what it removed.

use std::path::Path;
use std::time::Duration;

use dex_runtime::rundir;
use dex_tests::{PrefixGuard, Proc, run, unique_prefix, wait_until};
use nix::sys::signal::Signal;

fn emu_only_manifest(dir: &Path) -> std::path::PathBuf {
    let m = dex_tests::project_path("models");
    let text = format!(
        "[hand_ctl]\nenabled = false\n[tactile_ctl]\nenabled = false\n[arm_bridge]\nenabled = false\n\
         [hw_emu]\nemulate = [\"tactile\"]\nworld = \"{}\"\nmodel = \"{}\"\n",
        m.join("worlds/default.toml").display(),
        m.join("dexhand_puma560.urdf").display()
    );
    let p = dir.join("set.toml");
    std::fs::write(&p, text).expect("manifest");
    p
}

fn healthy(prefix: &str, process: &str) -> bool {
    let (st, out, _) = run("dexctl", &["status", "--json"], prefix);
    st.success()
        && serde_json::from_str::<Vec<serde_json::Value>>(&out)
            .unwrap_or_default()
            .iter()
            .any(|r| r["process"] == process && r["state"] == "healthy")
}

#[test]
fn a_standalone_process_leaves_no_shared_memory_behind() {
    let prefix = unique_prefix("standalone");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("tmp");
    let link = dir.path().join("tactile");
    let m = dex_tests::project_path("models");
    let mut emu = Proc::spawn(
        "hw_emu",
        &[
            "--world",
            m.join("worlds/default.toml").to_str().expect("utf-8"),
            "--model",
            m.join("dexhand_puma560.urdf").to_str().expect("utf-8"),
            "--emulate",
            "tactile",
            "--tactile-link",
            link.to_str().expect("utf-8"),
        ],
        &prefix,
        dir.path(),
    );
    assert!(
        wait_until(Duration::from_secs(20), || healthy(&prefix, "hw_emu")),
        "{}",
        emu.stderr()
    );
    assert!(!dex_runtime::ipc::prefix_files(&prefix).is_empty());
    emu.signal(Signal::SIGINT);
    let st = emu
        .wait_exit(Duration::from_secs(10))
        .expect("hw_emu exits");
    assert!(st.success(), "{st:?}: {}", emu.stderr());
    let left = dex_runtime::ipc::prefix_files(&prefix);
    assert!(left.is_empty(), "left behind: {left:?}");
}

#[test]
fn dexctl_clean_removes_what_a_kill_9_of_dexctl_up_left_and_says_so() {
    let prefix = unique_prefix("clean");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("tmp");
    let manifest = emu_only_manifest(dir.path());
    let mut up = Proc::spawn(
        "dexctl",
        &["up", "--config", manifest.to_str().expect("utf-8")],
        &prefix,
        dir.path(),
    );
    assert!(
        wait_until(Duration::from_secs(20), || up
            .stdout()
            .contains("all 1 processes healthy")),
        "{}",
        up.stderr()
    );
    // Refused while the set runs.
    let (st, out, err) = run("dexctl", &["clean"], &prefix);
    assert!(!st.success(), "clean ran on a live set: {out}");
    assert!(
        err.contains("is in use") && err.contains("dexctl (pid"),
        "{err}"
    );

    let pids = rundir::load_pids(&prefix);
    up.signal(Signal::SIGKILL);
    let _ = up.wait_exit(Duration::from_secs(5));
    assert!(
        wait_until(Duration::from_secs(15), || !pids
            .iter()
            .any(rundir::is_set_process)),
        "{pids:?}"
    );
    let run_dir = rundir::run_dir(&prefix);
    assert!(run_dir.exists(), "the crash left the run directory");

    let (st, out, err) = run("dexctl", &["clean"], &prefix);
    assert!(st.success(), "clean: {out}{err}");
    assert!(
        out.contains(&format!("prefix {prefix:?}: removed")),
        "{out}"
    );
    assert!(out.contains(&run_dir.display().to_string()), "{out}");
    assert!(dex_runtime::ipc::prefix_files(&prefix).is_empty());
    assert!(!run_dir.exists());
    let (st, out, _) = run("dexctl", &["clean"], &prefix);
    assert!(st.success());
    assert!(out.contains("nothing to clean"), "{out}");
}
