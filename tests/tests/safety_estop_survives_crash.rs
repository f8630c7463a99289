//! The emergency-stop latch survives the death of any process: `dexctl
//! stop`, then kill -9 of `dexctl up` (its children stop with it), then the
//! set started again under the same prefix comes up stopped — every process
//! reports the latch, a pose request is refused and the hand does not
//! move — until a deliberate `dexctl stop --clear`.

use std::time::Duration;

use dex_runtime::rundir;
use dex_tests::{EmulatedSet, Proc, project_path, run, wait_until};
use nix::sys::signal::Signal;
use serde_json::Value;

fn status(prefix: &str) -> Vec<Value> {
    let (st, out, _) = run("dexctl", &["status", "--json"], prefix);
    if !st.success() {
        return Vec::new();
    }
    serde_json::from_str::<Vec<Value>>(&out).unwrap_or_default()
}

fn latched_by(prefix: &str, process: &str) -> bool {
    status(prefix)
        .iter()
        .any(|r| r["process"] == process && r["estop"] == true && r["state"] != "stale")
}

fn joints(prefix: &str) -> Vec<f64> {
    let (st, out, err) = run(
        "dexctl",
        &[
            "echo",
            "hand/state",
            "--json",
            "--count",
            "1",
            "--timeout",
            "5",
        ],
        prefix,
    );
    assert!(st.success(), "echo hand/state: {err}");
    let v: Value = serde_json::from_str(out.lines().next().unwrap_or("")).expect("json");
    let mut q = Vec::new();
    fn walk(v: &Value, out: &mut Vec<f64>) {
        match v {
            Value::Array(a) => a.iter().for_each(|x| walk(x, out)),
            Value::Number(n) => out.extend(n.as_f64()),
            _ => {}
        }
    }
    walk(&v["joint_rad"], &mut q);
    q
}

#[test]
fn a_stop_survives_a_kill_9_of_dexctl_up_and_the_restarted_set_comes_up_stopped() {
    let mut set = EmulatedSet::up("estopcrash", "models/worlds/default.toml");
    let prefix = set.prefix.clone();
    let (st, out, err) = run("dexctl", &["stop"], &prefix);
    assert!(st.success(), "dexctl stop: {out}{err}");
    assert!(out.contains("confirmed by hand_ctl, arm_bridge"), "{out}");

    // kill -9 the supervisor; its children are told to die with it.
    let pids = rundir::load_pids(&prefix);
    set.up.signal(Signal::SIGKILL);
    let _ = set.up.wait_exit(Duration::from_secs(5));
    assert!(
        wait_until(Duration::from_secs(15), || !pids
            .iter()
            .any(rundir::is_set_process)),
        "the set did not die with its supervisor: {pids:?}"
    );

    // The same prefix again.
    let dir = tempfile::tempdir().expect("tmp");
    let world = project_path("models/worlds/default.toml");
    let up = Proc::spawn(
        "dexctl",
        &["up", "--world", world.to_str().expect("utf-8")],
        &prefix,
        dir.path(),
    );
    assert!(
        wait_until(Duration::from_secs(30), || up
            .stdout()
            .contains("all 4 processes healthy")),
        "restart not healthy; stdout:\n{}\nstderr:\n{}",
        up.stdout(),
        up.stderr()
    );
    for p in ["hand_ctl", "arm_bridge", "dexctl"] {
        assert!(
            wait_until(Duration::from_secs(5), || latched_by(&prefix, p)),
            "{p} does not report the latch after the restart: {:?}",
            status(&prefix)
        );
    }
    let before = joints(&prefix);
    let (st, out, err) = run(
        "dexctl",
        &["hand", "--timeout-s", "5", "pose", "open_hand"],
        &prefix,
    );
    assert!(!st.success(), "a pose ran while latched: {out}{err}");
    assert!(
        format!("{out}{err}").contains("emergency stop latched"),
        "{out}{err}"
    );
    let after = joints(&prefix);
    let moved = before
        .iter()
        .zip(&after)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(moved < 0.02, "the hand moved {moved} rad while latched");

    // Only a deliberate clear releases it.
    let (st, out, err) = run("dexctl", &["stop", "--clear"], &prefix);
    assert!(st.success(), "clear: {out}{err}");
    assert!(
        wait_until(Duration::from_secs(5), || !latched_by(&prefix, "hand_ctl")),
        "{:?}",
        status(&prefix)
    );
    let mut up = up;
    up.signal(Signal::SIGINT);
    assert!(up.wait_exit(Duration::from_secs(10)).is_some());
}
