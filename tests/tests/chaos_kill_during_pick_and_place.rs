//! Chaos: during a pick-and-place run on the emulated set, one process of
//! the set is killed with SIGKILL (one victim per test). The run must fail
//! at once naming the victim; the hand must hold and the arm stop (judged
//! by the emulated world's joints, which are where the robot really is,
//! whatever its controllers say); nothing may move afterwards until asked;
//! the supervisor must restore the set; and the same script run again must
//! succeed, judged by where the world says the block ended.
//!
//! The victim is killed while the arm travels to the object (the block is
//! not touched yet), so the rerun starts from a world in which the task is
//! still possible. Killing hw_emu replaces the whole emulated world with a
//! fresh one, as unplugging and replugging the hardware would.

use std::time::{Duration, Instant};

use dex_tests::{EmulatedSet, Proc, project_path, run, wait_until};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use serde_json::Value;

const SET: [&str; 4] = ["hw_emu", "tactile_ctl", "hand_ctl", "arm_bridge"];

/// The world as `dexctl world --json` prints it, if the set answers.
fn world(prefix: &str) -> Option<Value> {
    let (st, out, _) = run("dexctl", &["world", "--json"], prefix);
    st.success()
        .then(|| serde_json::from_str(&out).ok())
        .flatten()
}

/// The robot's joints as the world has them (arm 0..6, then the hand).
fn joints(prefix: &str) -> Option<Vec<f64>> {
    let w = world(prefix)?;
    w["joint_rad"]
        .as_array()?
        .iter()
        .map(Value::as_f64)
        .collect::<Option<Vec<f64>>>()
}

fn largest_change(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// The pids of the set's processes once every one is healthy.
fn healthy_pids(prefix: &str) -> Option<Vec<u32>> {
    let (st, out, _) = run("dexctl", &["status", "--json"], prefix);
    if !st.success() {
        return None;
    }
    let rows: Vec<Value> = serde_json::from_str(&out).ok()?;
    SET.iter()
        .map(|p| {
            rows.iter()
                .find(|r| r["process"] == *p && r["state"] == "healthy")
                .and_then(|r| r["pid"].as_u64())
                .map(|pid| pid as u32)
        })
        .collect()
}

/// Waits until the robot's joints stand still (no joint changes by more
/// than 1 mrad between two readings 150 ms apart); returns them.
fn settled(prefix: &str, within: Duration) -> Option<Vec<f64>> {
    let deadline = Instant::now() + within;
    let mut last = joints(prefix);
    while Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(150));
        let now = joints(prefix);
        if let (Some(a), Some(b)) = (&last, &now)
            && largest_change(a, b) < 1e-3
        {
            return now;
        }
        last = now;
    }
    None
}

fn chaos(victim: &str) {
    let script = project_path("scripts/pick_and_place.dial")
        .display()
        .to_string();
    let set = EmulatedSet::up("chaos", "models/worlds/pick_and_place.toml");
    let prefix = set.prefix.clone();
    let pids = healthy_pids(&prefix).expect("every process healthy at start");
    let victim_pid = pids[SET
        .iter()
        .position(|p| *p == victim)
        .expect("a set process")];
    let start = joints(&prefix).expect("the world's joints");

    let dir = tempfile::tempdir().expect("tmp");
    let mut runner = Proc::spawn("dexctl", &["run", &script, "--json"], &prefix, dir.path());
    // Kill while the arm is on its way to the object: its joints have moved.
    assert!(
        wait_until(Duration::from_secs(15), || joints(&prefix)
            .is_some_and(|q| largest_change(&q[..6], &start[..6]) > 0.02)),
        "the arm never started toward the object; run stderr:\n{}",
        runner.stderr()
    );
    kill(Pid::from_raw(victim_pid as i32), Signal::SIGKILL).expect("kill the victim");
    let killed = Instant::now();

    // The run fails at once, naming the victim.
    let status = runner
        .wait_exit(Duration::from_secs(10))
        .unwrap_or_else(|| panic!("dexctl run still running 10 s after {victim} was killed"));
    let failed_after = killed.elapsed();
    // Where the arm is as the run reports its failure: the run has sent
    // its ABORT by now (through a bridge that is alive unless it was the
    // victim; a killed hw_emu takes the whole world with it).
    let at_failure = joints(&prefix);
    assert!(
        !status.success(),
        "the run succeeded although {victim} was killed"
    );
    let doc: Value = serde_json::from_str(&runner.stdout()).unwrap_or_else(|e| {
        panic!(
            "dexctl run printed no JSON ({e}):\n{}\n{}",
            runner.stdout(),
            runner.stderr()
        )
    });
    let error = doc["error"].as_str().unwrap_or("").to_string();
    assert!(
        error.contains(victim),
        "the run's error does not name {victim}: {error:?}"
    );
    assert!(
        failed_after < Duration::from_secs(3),
        "the run took {failed_after:?} to fail after {victim} was killed: {error}"
    );
    if victim == "arm_bridge" {
        // The arm went on with its motion until the successor's ABORT: the
        // error says so, and when.
        assert!(
            error.contains("the arm went on with what the controller was running until the restarted arm_bridge's ABORT")
                && error.contains("ms after the death was seen"),
            "the run's error does not say until when the arm went on: {error:?}"
        );
        eprintln!("figures: the run's error: {error}");
    }

    // The supervisor restores the set: the victim healthy under a new pid.
    let mut restored = None;
    assert!(
        wait_until(Duration::from_secs(20), || {
            restored = healthy_pids(&prefix);
            restored.as_ref().is_some_and(|p| {
                p.iter()
                    .zip(&pids)
                    .all(|(n, o)| SET.len() == p.len() && (n != o) == (*o == victim_pid))
            })
        }),
        "the set was not restored after {victim} was killed; dexctl up stderr:\n{}",
        set.up.stderr()
    );

    // The hand holds and the arm has stopped: the robot settles (a killed
    // arm_bridge's successor aborts the program it finds running), and then
    // nothing moves for a second and a half without being asked.
    let still = settled(&prefix, Duration::from_secs(5))
        .unwrap_or_else(|| panic!("the robot kept moving after {victim} was killed ({error})"));
    std::thread::sleep(Duration::from_millis(1500));
    let later = joints(&prefix).expect("the world's joints");
    let moved = largest_change(&still, &later);
    assert!(
        moved < 1e-3,
        "the robot moved {moved:.4} rad after the failed run, unasked ({victim} killed)"
    );

    // The arm stopped as the run failed, not later: from the first reading
    // after the failure on, it moved less than a controller cycle's worth.
    if let Some(at_failure) = at_failure.filter(|_| matches!(victim, "tactile_ctl" | "hand_ctl")) {
        let drift = largest_change(&at_failure[..6], &later[..6]);
        assert!(
            drift < 5e-3,
            "the arm moved {drift:.4} rad after the run reported its failure ({victim} killed)"
        );
    }

    // Asked again, the task succeeds on the restored set.
    let (st, out, err) = run("dexctl", &["run", &script, "--json"], &prefix);
    let doc: Value = serde_json::from_str(&out)
        .unwrap_or_else(|e| panic!("rerun printed no JSON ({e}): {out}\n{err}"));
    assert!(
        st.success() && doc["ok"] == true,
        "the rerun after {victim} was killed failed: {}\n{}",
        doc["error"],
        set.up.stderr()
    );
    let w = &doc["world"];
    let block = w["objects"]
        .as_array()
        .into_iter()
        .flatten()
        .take(w["n_objects"].as_u64().unwrap_or(0) as usize)
        .find(|o| o["name"] == "block")
        .unwrap_or_else(|| panic!("no block in the world: {w}"));
    let x = block["position_m"][0].as_f64().unwrap_or(f64::NAN);
    let y = block["position_m"][1].as_f64().unwrap_or(f64::NAN);
    assert!(
        (x - 0.5).abs() < 0.01 && (y - 0.15).abs() < 0.01 && block["held_by"] == 0,
        "after the rerun the block is not placed at (500, 150) mm: {block}"
    );
}

#[test]
fn killing_hw_emu_during_pick_and_place_fails_the_run_naming_it_and_the_rerun_succeeds() {
    chaos("hw_emu");
}

#[test]
fn killing_tactile_ctl_during_pick_and_place_fails_the_run_naming_it_and_the_rerun_succeeds() {
    chaos("tactile_ctl");
}

#[test]
fn killing_hand_ctl_during_pick_and_place_fails_the_run_naming_it_and_the_rerun_succeeds() {
    chaos("hand_ctl");
}

#[test]
fn killing_arm_bridge_during_pick_and_place_fails_the_run_naming_it_and_the_rerun_succeeds() {
    chaos("arm_bridge");
}
