//! The README's first command on a fresh checkout: `dexctl up` with the
//! built-in manifest starts hw_emu, tactile_ctl, hand_ctl and arm_bridge on
//! loopback transports; all healthy within 10 s; a SIGKILLed process is
//! restarted and healthy again; the e-stop latches and clears through every
//! device owner; SIGINT stops every child and leaves no iceoryx2 files of the
//! prefix behind.

use std::time::{Duration, Instant};

use dex_tests::{PrefixGuard, Proc, run, unique_prefix, wait_until};
use nix::sys::signal::Signal;
use serde_json::Value;

const SET: [&str; 4] = ["hw_emu", "tactile_ctl", "hand_ctl", "arm_bridge"];

fn status(prefix: &str) -> Vec<Value> {
    let (st, out, _) = run("dexctl", &["status", "--json"], prefix);
    if !st.success() {
        return Vec::new();
    }
    serde_json::from_str::<Vec<Value>>(&out).unwrap_or_default()
}

fn pids_when_all_healthy(prefix: &str) -> Option<Vec<u64>> {
    let rows = status(prefix);
    SET.iter()
        .map(|p| {
            rows.iter()
                .find(|r| r["process"] == *p && r["state"] == "healthy")
                .and_then(|r| r["pid"].as_u64())
        })
        .collect()
}

fn alive(pid: u64) -> bool {
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), None).is_ok()
}

#[test]
fn default_set_comes_up_survives_a_kill_and_leaves_nothing_behind() {
    let prefix = unique_prefix("set");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().unwrap();
    let t0 = Instant::now();
    let mut up = Proc::spawn("dexctl", &["up"], &prefix, dir.path());
    assert!(
        wait_until(Duration::from_secs(10), || up
            .stdout()
            .contains("all 4 processes healthy")),
        "the default set was not healthy within 10 s; stdout:\n{}\nstderr:\n{}",
        up.stdout(),
        up.stderr()
    );
    eprintln!(
        "default set healthy after {:.2} s",
        t0.elapsed().as_secs_f64()
    );
    let table = up.stdout();
    for p in SET {
        assert!(table.contains(p), "status table lacks {p}:\n{table}");
    }
    let mut pids = None;
    assert!(wait_until(Duration::from_secs(5), || {
        pids = pids_when_all_healthy(&prefix);
        pids.is_some()
    }));
    let pids = pids.unwrap();

    // Kill hand_ctl: it comes back under a new pid, healthy.
    let victim = pids[2];
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(victim as i32), Signal::SIGKILL).unwrap();
    let mut new_pid = None;
    assert!(
        wait_until(Duration::from_secs(10), || {
            new_pid = pids_when_all_healthy(&prefix)
                .map(|p| p[2])
                .filter(|p| *p != victim);
            new_pid.is_some()
        }),
        "hand_ctl was not restarted; stderr:\n{}",
        up.stderr()
    );
    assert!(
        up.stderr().contains("hand_ctl was killed by SIGKILL"),
        "{}",
        up.stderr()
    );

    // The emergency stop reaches hand_ctl and arm_bridge, and clears.
    let (st, out, err) = run("dexctl", &["stop"], &prefix);
    assert!(st.success(), "dexctl stop: {out}{err}");
    assert!(
        out.contains("emergency stop latched; confirmed by hand_ctl, arm_bridge"),
        "{out}"
    );
    let (st, out, err) = run("dexctl", &["stop", "--clear"], &prefix);
    assert!(st.success(), "dexctl stop --clear: {out}{err}");
    assert!(out.contains("emergency stop cleared"), "{out}");

    // The world is there.
    let (st, out, err) = run("dexctl", &["world", "--json"], &prefix);
    assert!(st.success(), "dexctl world: {err}");
    let w: Value = serde_json::from_str(&out).unwrap();
    assert!(w["n_objects"].as_u64().unwrap() >= 1, "{out}");

    // SIGINT: everything stops, nothing is left.
    up.signal(Signal::SIGINT);
    let st = up
        .wait_exit(Duration::from_secs(15))
        .expect("dexctl up exits after SIGINT");
    assert!(st.success(), "exit {st:?}; stderr:\n{}", up.stderr());
    let mut all = pids.clone();
    all.push(new_pid.unwrap());
    for pid in all {
        assert!(
            !alive(pid),
            "child {pid} still alive after dexctl up exited"
        );
    }
    let left = dex_runtime::ipc::prefix_files(&prefix);
    assert!(left.is_empty(), "iceoryx2 files left: {left:?}");
    assert!(
        !std::path::Path::new(&format!("/tmp/dex-{prefix}")).exists(),
        "link dir left"
    );
}
