//! `dexctl up` supervising a set: a killed process is restarted, a hung one
//! (no heartbeat) is restarted, too many restarts stop the set with the
//! process's last stderr lines, Ctrl-C leaves nothing behind, and a bad
//! manifest is refused before anything starts. These run the set with hw_emu
//! alone so that they exercise the supervisor, not the devices.

use std::path::Path;
use std::time::Duration;

use dex_tests::{PrefixGuard, Proc, run, unique_prefix, wait_until};
use nix::sys::signal::Signal;
use serde_json::Value;

fn models() -> std::path::PathBuf {
    dex_tests::project_path("models")
}

fn emu_only_manifest(dir: &Path, extra: &str) -> std::path::PathBuf {
    let m = models();
    let text = format!(
        "[supervisor]\nheartbeat_timeout_ms = 600\n{extra}\n\
         [hand_ctl]\nenabled = false\n[tactile_ctl]\nenabled = false\n[arm_bridge]\nenabled = false\n\
         [hw_emu]\nemulate = [\"tactile\"]\nworld = \"{}\"\nmodel = \"{}\"\n",
        m.join("worlds/default.toml").display(),
        m.join("dexhand_puma560.urdf").display()
    );
    let p = dir.join("set.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn status(prefix: &str) -> Vec<Value> {
    let (st, out, _) = run("dexctl", &["status", "--json"], prefix);
    if !st.success() {
        return Vec::new();
    }
    serde_json::from_str::<Vec<Value>>(&out).unwrap_or_default()
}

fn healthy_pid(prefix: &str, process: &str) -> Option<u64> {
    status(prefix)
        .into_iter()
        .find(|r| r["process"] == process && r["state"] == "healthy")
        .and_then(|r| r["pid"].as_u64())
}

fn alive(pid: u64) -> bool {
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), None).is_ok()
}

#[test]
fn killed_and_hung_processes_are_restarted_and_ctrl_c_leaves_nothing() {
    let prefix = unique_prefix("sup");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().unwrap();
    let manifest = emu_only_manifest(dir.path(), "backoff_initial_ms = 100");
    let mut up = Proc::spawn(
        "dexctl",
        &["up", "--config", manifest.to_str().unwrap()],
        &prefix,
        dir.path(),
    );

    assert!(
        wait_until(Duration::from_secs(10), || up
            .stdout()
            .contains("all 1 processes healthy")),
        "set not healthy; stdout:\n{}\nstderr:\n{}",
        up.stdout(),
        up.stderr()
    );
    let first = healthy_pid(&prefix, "hw_emu").expect("hw_emu in the status table");

    // SIGKILL: restarted, healthy again under a new pid.
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(first as i32), Signal::SIGKILL).unwrap();
    let mut second = None;
    assert!(
        wait_until(Duration::from_secs(10), || {
            second = healthy_pid(&prefix, "hw_emu").filter(|p| *p != first);
            second.is_some()
        }),
        "hw_emu not restarted; stderr:\n{}",
        up.stderr()
    );
    let second = second.unwrap();
    assert!(
        up.stderr().contains("hw_emu was killed by SIGKILL"),
        "{}",
        up.stderr()
    );
    // The killed node's shared memory was cleaned (by dexctl, or by any node
    // created since, which iceoryx2 also lets clean up).
    assert_eq!(dex_runtime::ipc::dead_nodes(&prefix).unwrap(), 0);

    // SIGSTOP: alive but silent, so it misses its heartbeat deadline.
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(second as i32), Signal::SIGSTOP).unwrap();
    let mut third = None;
    assert!(
        wait_until(Duration::from_secs(10), || {
            third = healthy_pid(&prefix, "hw_emu").filter(|p| *p != second && *p != first);
            third.is_some()
        }),
        "hung hw_emu not replaced; stderr:\n{}",
        up.stderr()
    );
    assert!(
        up.stderr().contains("hw_emu missed its heartbeat deadline"),
        "{}",
        up.stderr()
    );
    let third = third.unwrap();

    // Ctrl-C: the children stop, the prefix's shared memory is gone.
    up.signal(Signal::SIGINT);
    let st = up
        .wait_exit(Duration::from_secs(10))
        .expect("dexctl up exits after SIGINT");
    assert!(st.success(), "exit {st:?}; stderr:\n{}", up.stderr());
    for pid in [first, second, third] {
        assert!(!alive(pid), "process {pid} still alive");
    }
    let left = dex_runtime::ipc::prefix_files(&prefix);
    assert!(left.is_empty(), "iceoryx2 files left: {left:?}");
    assert!(
        up.stderr()
            .contains(&format!("shared memory of {prefix:?} removed")),
        "{}",
        up.stderr()
    );
}

#[test]
fn too_many_restarts_stop_the_set_naming_the_process_and_its_stderr() {
    let prefix = unique_prefix("lim");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().unwrap();
    let manifest = emu_only_manifest(
        dir.path(),
        "max_restarts = 2\nbackoff_initial_ms = 50\nbackoff_max_ms = 100",
    );
    let mut up = Proc::spawn(
        "dexctl",
        &["up", "--config", manifest.to_str().unwrap()],
        &prefix,
        dir.path(),
    );
    assert!(wait_until(Duration::from_secs(10), || up
        .stdout()
        .contains("processes healthy")));
    let mut killed = Vec::new();
    // Kill it each time it comes back, until the supervisor gives up.
    let gave_up = wait_until(Duration::from_secs(20), || {
        if let Ok(Some(_)) = up.child.try_wait() {
            return true;
        }
        if let Some(pid) = healthy_pid(&prefix, "hw_emu")
            && !killed.contains(&pid)
        {
            let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), Signal::SIGKILL);
            killed.push(pid);
        }
        false
    });
    assert!(
        gave_up,
        "dexctl up did not stop after {} kills; stderr:\n{}",
        killed.len(),
        up.stderr()
    );
    let st = up.wait_exit(Duration::from_secs(5)).unwrap();
    assert!(!st.success());
    let err = up.stderr();
    assert!(
        err.contains(
            "error: hw_emu was killed by SIGKILL after 2 restarts within 60 s; stopping the set"
        ),
        "{err}"
    );
    assert!(
        err.contains("Its last stderr lines:\n    hw_emu: emulating tactile"),
        "{err}"
    );
    let left = dex_runtime::ipc::prefix_files(&prefix);
    assert!(left.is_empty(), "left {left:?}; stderr:\n{err}");
}

#[test]
fn bad_manifest_is_refused_before_anything_starts() {
    let prefix = unique_prefix("bad");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("lab.toml");
    std::fs::write(&p, "[hand_ctl]\nrate_hz = 250\nbus = \"can0\"\n").unwrap();
    let (st, _out, err) = run("dexctl", &["up", "--config", p.to_str().unwrap()], &prefix);
    assert!(!st.success());
    let want = format!(
        "{}:3:7: key `hand_ctl.bus`: expected a CAN URI",
        p.display()
    );
    assert!(err.contains(&want), "{err}");
    assert!(
        dex_runtime::ipc::prefix_files(&prefix).is_empty(),
        "nothing may start"
    );

    let missing = dir.path().join("nope.toml");
    let (st, _, err) = run(
        "dexctl",
        &["up", "--config", missing.to_str().unwrap()],
        &prefix,
    );
    assert!(!st.success());
    assert!(err.contains("nope.toml: cannot read the manifest"), "{err}");
}
