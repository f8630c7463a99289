//! A bridge that dies while the arm runs a program, and comes back: the
//! restarted bridge sends ABORT on connecting, so the program its
//! predecessor started stops at once — with the e-stop latched while no
//! bridge was there, and also without (the new bridge cannot know what the
//! controller is doing). Judged by the emulated arm's joints, not by what
//! the bridge reports.

mod arm_common;

use std::time::{Duration, Instant};

use arm_common::{
    Emu, LineLog, MotionWatch, Setup, bridge, command, long_program, outcome, set_estop,
};
use dex_tests::{Proc, wait_until};
use nix::sys::signal::Signal;
use shm_layout::arm::{ArmCommandKind, ArmOutcome};
use shm_layout::monotonic_ns;

/// Starts `long_sweep` at SPEED 10 through `dexctl arm ex`, kills the
/// bridge with SIGKILL (and latches the e-stop if `latch`), restarts the
/// bridge and checks by the emulated joints that the arm stops by the time
/// the new bridge's link is up; prints the delays.
fn kill_bridge_mid_program(tag: &str, latch: bool) {
    let mut setup = Setup::start(tag, |dir| vec![long_program(dir)]);
    let Setup {
        prefix,
        dir,
        link,
        emu,
        bridge: first,
        client: c,
        ..
    } = &mut setup;
    let s = c.request(
        command(ArmCommandKind::Monitor, "SPEED 10"),
        Duration::from_secs(10),
    );
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);

    let mut watch = MotionWatch::new(emu);
    let _ex = Proc::spawn("dexctl", &["arm", "ex", "long_sweep"], prefix, dir.path());
    assert!(
        wait_until(Duration::from_secs(10), || watch.sample(emu)),
        "long_sweep did not start: {}",
        first.stderr()
    );
    std::thread::sleep(Duration::from_millis(700));
    first.signal(Signal::SIGKILL);
    assert!(first.wait_exit(Duration::from_secs(5)).is_some());
    // As the supervisor does before a restart: clean the dead node.
    c.ipc.cleanup_dead_nodes();
    let mut keep = Vec::new();
    if latch {
        set_estop(&c.ipc, &mut keep, true);
    }
    // With no bridge, nothing stops the controller: the program goes on.
    assert!(
        watch.moved_within(emu, Duration::from_millis(300)),
        "the arm stopped by itself: the test shows nothing"
    );

    // Nothing of the dead bridge's may pass for the new one's link.
    c.poll();
    c.last = None;
    let restart = Instant::now();
    let restart_ns = monotonic_ns();
    let second = bridge(prefix, link, dir.path());
    assert!(
        c.wait_state(Duration::from_secs(20), |s| s.link_ok == 1
            && s.time_ns > restart_ns)
            .is_some(),
        "the restarted bridge did not connect: {}",
        second.stderr()
    );
    let linked = restart.elapsed();
    // Stopped by the time the link is up (ABORT goes first), and stays so.
    watch.moved_within(emu, Duration::from_millis(1500));
    let stopped = watch.last_change.duration_since(restart);
    assert!(
        stopped < linked + Duration::from_millis(100),
        "the arm moved {:.0} ms after the restart, the link was up after {:.0} ms: {}",
        stopped.as_secs_f64() * 1000.0,
        linked.as_secs_f64() * 1000.0,
        second.stderr()
    );
    eprintln!(
        "figures: latch {latch}: arm stopped {:.0} ms after the bridge restart, link up after {:.0} ms",
        stopped.as_secs_f64() * 1000.0,
        linked.as_secs_f64() * 1000.0
    );
    assert!(
        second.stderr().contains("sent ABORT"),
        "{}",
        second.stderr()
    );
    if latch {
        // Still refused while latched (republished, as `dexctl up` does for
        // processes that join late).
        set_estop(&c.ipc, &mut keep, true);
        std::thread::sleep(Duration::from_millis(200));
        let s = c.request(
            command(ArmCommandKind::MoveTo, "final_arm_pos"),
            Duration::from_secs(5),
        );
        assert_eq!(outcome(&s), ArmOutcome::Failed, "{}", s.message);
        keep.clear();
        set_estop(&c.ipc, &mut keep, false);
        std::thread::sleep(Duration::from_millis(200));
    }
    // The restarted bridge serves requests.
    let s = c.request(
        command(ArmCommandKind::MoveTo, "final_arm_pos"),
        Duration::from_secs(90),
    );
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    drop(second);
    emu.shutdown();
}

#[test]
fn a_restarted_bridge_aborts_the_running_program_when_the_estop_was_latched_meanwhile() {
    kill_bridge_mid_program("armrestest", true);
}

#[test]
fn a_restarted_bridge_aborts_a_program_it_cannot_know_about() {
    kill_bridge_mid_program("armresunk", false);
}

/// The bridge's first act is ABORT on the line, before its shared memory,
/// its ports or the controller's prompt: here its prefix cannot even be
/// opened (the process fails at once), and the controller has the ABORT.
#[test]
fn a_starting_bridge_sends_abort_before_it_opens_shared_memory() {
    let prefix = dex_tests::unique_prefix("armearly");
    let _guard = dex_tests::PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("test directory");
    let link = dir.path().join("arm");
    let mut emu = Emu::start_probed(&link, &[], &prefix);
    let ipc = dex_runtime::ipc::Ipc::open("test", &prefix).expect("the test's node");
    let mut lines = LineLog::new(&ipc);
    let since = monotonic_ns();
    let mut b = Proc::spawn(
        "arm_bridge",
        &[
            "--port",
            link.to_str().unwrap(),
            "--prefix",
            "not a prefix!",
        ],
        &prefix,
        dir.path(),
    );
    let status = b.wait_exit(Duration::from_secs(10));
    assert!(
        status.is_some_and(|s| !s.success()),
        "the bridge with an unusable prefix did not fail: {status:?}\n{}",
        b.stderr()
    );
    let mut abort = None;
    wait_until(Duration::from_secs(2), || {
        abort = lines.abort_since(since);
        abort.is_some()
    });
    assert!(
        abort.is_some(),
        "the bridge failed without sending ABORT first; the controller received {:?}\n{}",
        lines.lines,
        b.stderr()
    );
    drop(ipc);
    emu.shutdown();
}

/// A full set minus the hand: hw_emu emulating the arm, arm_bridge, under
/// `dexctl up` with a one-second restart window, so every kill below is
/// the first of its window (restarted at once, as the first is).
fn arm_set_manifest(dir: &std::path::Path) -> std::path::PathBuf {
    let m = dex_tests::project_path("models");
    let text = format!(
        "[supervisor]\nrestart_window_s = 1\nmax_restarts = 1000\n\
         [hand_ctl]\nenabled = false\n[tactile_ctl]\nenabled = false\n\
         [hw_emu]\nemulate = [\"arm\"]\nworld = \"{}\"\nmodel = \"{}\"\nval2_dir = \"{}\"\n",
        m.join("worlds/default.toml").display(),
        m.join("dexhand_puma560.urdf").display(),
        m.join("val2").display()
    );
    let p = dir.join("arm_set.toml");
    std::fs::write(&p, text).expect("write the manifest");
    p
}

/// The pid of a healthy arm_bridge other than `not`, from `dexctl status`.
fn healthy_bridge(prefix: &str, not: Option<u64>) -> Option<u64> {
    let (st, out, _) = dex_tests::run("dexctl", &["status", "--json"], prefix);
    if !st.success() {
        return None;
    }
    let rows: Vec<serde_json::Value> = serde_json::from_str(&out).ok()?;
    rows.iter()
        .find(|r| r["process"] == "arm_bridge" && r["state"] == "healthy")
        .and_then(|r| r["pid"].as_u64())
        .filter(|p| Some(*p) != not)
}

/// kill -9 of arm_bridge under `dexctl up`, repeated: each time the
/// supervisor restarts it and the successor's ABORT reaches the
/// controller; prints kill → ABORT's first byte at the controller (p50,
/// p99, max), the time the arm goes on with whatever it ran.
#[test]
fn a_killed_bridge_is_restarted_and_its_abort_reaches_the_controller_every_time() {
    const KILLS: usize = 12;
    let prefix = dex_tests::unique_prefix("armkillabort");
    let _guard = dex_tests::PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("test directory");
    let manifest = arm_set_manifest(dir.path());
    let mut up = Proc::spawn(
        "dexctl",
        &["up", "--config", manifest.to_str().unwrap()],
        &prefix,
        dir.path(),
    );
    let mut pid = None;
    assert!(
        wait_until(Duration::from_secs(30), || {
            pid = healthy_bridge(&prefix, None);
            pid.is_some()
        }),
        "the set did not come up; stdout:\n{}\nstderr:\n{}",
        up.stdout(),
        up.stderr()
    );
    let ipc = dex_runtime::ipc::Ipc::open("test", &prefix).expect("the test's node");
    let mut lines = LineLog::new(&ipc);
    let mut ms = Vec::new();
    for k in 0..KILLS {
        let victim = pid.expect("a bridge");
        // More than the restart window since the last kill.
        std::thread::sleep(Duration::from_millis(1100));
        lines.poll();
        let killed = monotonic_ns();
        nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(victim as i32),
            nix::sys::signal::Signal::SIGKILL,
        )
        .expect("kill the bridge");
        let mut abort = None;
        wait_until(Duration::from_secs(10), || {
            abort = lines.abort_since(killed);
            abort.is_some()
        });
        let abort = abort.unwrap_or_else(|| {
            panic!(
                "kill {k}: no ABORT from a restarted bridge within 10 s; dexctl up stderr:\n{}",
                up.stderr()
            )
        });
        ms.push((abort - killed) as f64 / 1e6);
        pid = None;
        assert!(
            wait_until(Duration::from_secs(20), || {
                pid = healthy_bridge(&prefix, Some(victim));
                pid.is_some()
            }),
            "kill {k}: arm_bridge not healthy again; stderr:\n{}",
            up.stderr()
        );
    }
    ms.sort_by(f64::total_cmp);
    let q = |p: f64| ms[((ms.len() - 1) as f64 * p).round() as usize];
    eprintln!(
        "figures: kill -9 of arm_bridge -> the successor's ABORT at the controller over {KILLS} kills: p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms",
        q(0.5),
        q(0.99),
        ms[ms.len() - 1]
    );
    drop(lines);
    drop(ipc);
    up.signal(Signal::SIGINT);
    assert!(up.wait_exit(Duration::from_secs(15)).is_some());
}
