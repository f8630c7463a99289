//! The mapper as a process of the set: a manifest with a `[teleop]` table
//! makes `dexctl up` start `dexctl teleop` after the devices, watch its
//! heartbeat (`teleop` on `system/health`) and restart it when it dies; a
//! TUIO trace sent to the manifest's address drives the emulated hand
//! without a second terminal.

use std::time::Duration;

use dex_runtime::ipc::Ipc;
use dex_tests::{
    PrefixGuard, Proc, SET_AND_SUPERVISOR, free_udp_port, project_path, unique_prefix,
    wait_healthy, wait_until,
};
use shm_layout::hand::HandState;
use shm_layout::health::Health;
use shm_layout::services;
use supervisor::teleop::builder::{Stroke, TraceBuilder};
use supervisor::teleop::trace::replay;

/// The pid `system/health` shows for `process`, within `timeout`.
fn pid_of(prefix: &str, process: &str, timeout: Duration) -> Option<u32> {
    let ipc = Ipc::open("teleop_set_pid", prefix).ok()?;
    let sub = ipc.subscriber::<Health>(&services::SYSTEM_HEALTH).ok()?;
    let mut pid = None;
    wait_until(timeout, || {
        while let Ok(Some(h)) = sub.receive() {
            if h.process.as_str() == process {
                pid = Some(h.pid);
            }
        }
        pid.is_some()
    });
    pid
}

#[test]
fn a_teleop_table_runs_the_mapper_in_the_set_which_drives_the_hand_and_is_restarted() {
    let prefix = unique_prefix("tset");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("tmp");
    let port = free_udp_port();
    let p = |rel: &str| project_path(rel).display().to_string();
    let manifest = format!(
        "[hw_emu]\nworld = {:?}\nmodel = {:?}\nval2_dir = {:?}\n\
         [hand_ctl]\nmodel = {:?}\nposes = {:?}\n\
         [teleop]\ntuio = \"127.0.0.1:{port}\"\n",
        p("models/worlds/default.toml"),
        p("models/dexhand_puma560.urdf"),
        p("models/val2"),
        p("models/dexhand_puma560.urdf"),
        p("models/poses.toml"),
    );
    let path = dir.path().join("set.toml");
    std::fs::write(&path, manifest).expect("write the manifest");
    let up = Proc::spawn(
        "dexctl",
        &["up", "--config", &path.display().to_string()],
        &prefix,
        dir.path(),
    );
    let mut all: Vec<&str> = SET_AND_SUPERVISOR.to_vec();
    all.push("teleop");
    assert!(
        wait_healthy(&prefix, &all, Duration::from_secs(30)),
        "the set with teleop was not healthy; stderr:\n{}",
        up.stderr()
    );

    let ipc = Ipc::open("teleop_set_test", &prefix).expect("ipc");
    // Its heartbeat carries its cycle rate (`dexctl status`): idle, the
    // 100 Hz tick.
    let health = ipc
        .subscriber::<Health>(&services::SYSTEM_HEALTH)
        .expect("system/health");
    let mut rate = 0.0;
    assert!(
        wait_until(Duration::from_secs(10), || {
            while let Ok(Some(h)) = health.receive() {
                if h.process.as_str() == "teleop" {
                    rate = h.loop_rate_hz;
                }
            }
            (90.0..=110.0).contains(&rate)
        }),
        "the mapper's heartbeat shows {rate} Hz, not its 100 Hz tick"
    );
    let hand = ipc
        .subscriber::<HandState>(&services::HAND_STATE)
        .expect("hand/state");
    let index = || {
        let mut last = None;
        while let Ok(Some(s)) = hand.receive() {
            last = Some(s.joint_rad[1]);
        }
        last
    };
    let mut before = None;
    assert!(wait_until(Duration::from_secs(2), || {
        before = index();
        before.is_some()
    }));
    let before = before.expect("hand/state");
    let trace = TraceBuilder::new("set@127.0.0.1")
        .stroke(
            Stroke::new(1)
                .at(0.0, 0.61, 0.55)
                .hold_until(0.4)
                .at(1.2, 0.71, 0.55),
        )
        .stroke(
            Stroke::new(2)
                .at(0.1, 0.46, 0.61)
                .hold_until(0.4)
                .at(1.2, 0.56, 0.61),
        )
        .build();
    replay(&trace, format!("127.0.0.1:{port}").parse().expect("addr")).expect("replay");
    let mut after = before;
    let moved = wait_until(Duration::from_secs(2), || {
        if let Some(q) = index() {
            after = q;
        }
        (0..4).map(|j| (after[j] - before[j]).abs()).sum::<f64>() > 0.02
    });
    assert!(
        moved,
        "the index did not move: {before:?} -> {after:?}\n{}",
        up.stderr()
    );

    // Killed, the mapper comes back under a new pid and reports healthy.
    let pid = pid_of(&prefix, "teleop", Duration::from_secs(2)).expect("teleop's pid");
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(pid as i32),
        nix::sys::signal::Signal::SIGKILL,
    )
    .expect("kill teleop");
    let back = wait_until(Duration::from_secs(20), || {
        pid_of(&prefix, "teleop", Duration::from_millis(300)).is_some_and(|p| p != pid)
    });
    assert!(back, "teleop was not restarted\n{}", up.stderr());
    assert!(
        wait_healthy(&prefix, &["teleop"], Duration::from_secs(10)),
        "restarted teleop not healthy\n{}",
        up.stderr()
    );
    up.signal(nix::sys::signal::Signal::SIGINT);
}
