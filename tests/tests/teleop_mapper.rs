//! `dexctl teleop` on the emulated set (`dexctl up`): a synthesised TUIO
//! trace sent over UDP registers the thumb and the index finger and slides
//! the index; the mapper's IK moves the commanded fingertip after its
//! target, and the emulated hand's measured joints (`hand/state`) follow.
//! When the input stops with the fingers still down, the mapper holds for
//! stale input within 0.1 s of the last frame. Judged by the set's states
//! and the mapper's own per-cycle JSON.

use std::time::Duration;

use dex_runtime::ipc::Ipc;
use dex_tests::{EmulatedSet, Proc, free_udp_port, wait_until};
use shm_layout::hand::HandState;
use shm_layout::{monotonic_ns, services};
use supervisor::teleop::builder::{Stroke, TraceBuilder};
use supervisor::teleop::trace::replay;

fn index_joints(sub: &iceoryx2::port::subscriber::Subscriber<dex_runtime::ipc::IpcService, HandState, ()>) -> Option<[f64; 4]> {
    let mut last = None;
    while let Ok(Some(s)) = sub.receive() {
        last = Some(s.joint_rad[1]);
    }
    last
}

#[test]
fn a_sliding_index_finger_moves_the_emulated_index_and_stopped_input_holds_within_100_ms() {
    let set = EmulatedSet::up("tmap", "models/worlds/default.toml");
    let dir = tempfile::tempdir().expect("tmp");
    let port = free_udp_port();
    let addr = format!("127.0.0.1:{port}");
    let mut teleop = Proc::spawn(
        "dexctl",
        &["teleop", "--tuio", &addr, "--json"],
        &set.prefix,
        dir.path(),
    );
    // The mapper runs its 100 Hz cycle (holding: clutch open) once it listens.
    assert!(
        wait_until(Duration::from_secs(10), || teleop.stdout().contains("clutch open")),
        "no mapper cycles: {}",
        teleop.stderr()
    );
    let ipc = Ipc::open("teleop_test", &set.prefix).expect("ipc");
    let hand = ipc
        .subscriber::<HandState>(&services::HAND_STATE)
        .expect("hand/state");
    let mut before = None;
    assert!(wait_until(Duration::from_secs(2), || {
        before = index_joints(&hand);
        before.is_some()
    }));
    let before = before.expect("hand/state");

    // Thumb down first, then the index; the index slides right by a fifth
    // of the surface over a second, then both stay down.
    let trace = TraceBuilder::new("test@127.0.0.1")
        .stroke(Stroke::new(1).at(0.0, 0.45, 0.6).hold_until(2.0))
        .stroke(
            Stroke::new(2)
                .at(0.1, 0.55, 0.5)
                .hold_until(0.4)
                .at(1.4, 0.75, 0.5)
                .hold_until(2.0),
        )
        .build();
    // Stop sending mid-way (fingers still down) at 1.6 s.
    let cut: Vec<_> = trace
        .into_iter()
        .filter(|r| r.t_ns <= 1_600_000_000)
        .collect();
    replay(&cut, addr.parse().expect("addr")).expect("replay");
    let last_sent_ns = monotonic_ns();
    // The hold shows within 0.1 s of the last frame (plus a cycle to print).
    assert!(
        wait_until(Duration::from_secs(2), || teleop.stdout().contains("stale input")),
        "no stale-input hold: {}",
        teleop.stderr()
    );
    let after = index_joints(&hand).expect("hand/state");
    teleop.signal(nix::sys::signal::Signal::SIGINT);
    assert!(
        teleop
            .wait_exit(Duration::from_secs(5))
            .is_some_and(|s| s.success()),
        "{}",
        teleop.stderr()
    );

    let lines: Vec<serde_json::Value> = teleop
        .stdout()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let moved: Vec<&serde_json::Value> = lines.iter().filter(|l| l["moved"] == true).collect();
    assert!(moved.len() > 50, "{} cycles moved of {}", moved.len(), lines.len());
    // The commanded index fingertip followed its target: the residual of
    // the last moving cycle is small, and the tip moved with the slide.
    let tip = |l: &serde_json::Value| {
        [0, 1, 2].map(|k| l["tips_m"][1][k].as_f64().expect("tip coordinate"))
    };
    let (first, last) = (moved[0], moved[moved.len() - 1]);
    let (a, b) = (tip(first), tip(last));
    let travel = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
    assert!(travel > 0.01, "the index tip moved {travel} m");
    let residual = last["residual_m"][1].as_f64().expect("index residual");
    assert!(residual < 0.01, "index residual {residual} m at the end of the slide");
    // The emulated hand followed: the index joints changed.
    let change: f64 = (0..4).map(|j| (after[j] - before[j]).abs()).sum();
    assert!(change > 0.02, "index joints moved {change} rad: {before:?} -> {after:?}");
    // Stale input held within 0.1 s (+ one 10 ms cycle) of the last frame.
    let first_stale = lines
        .iter()
        .find(|l| {
            l["hold"].as_str().is_some_and(|h| h.contains("stale input"))
                && l["t_ns"].as_u64().is_some_and(|t| t + 200_000_000 > last_sent_ns)
        })
        .and_then(|l| l["t_ns"].as_u64())
        .expect("a stale-input cycle");
    let late_ms = first_stale.saturating_sub(last_sent_ns) as f64 * 1e-6;
    assert!(late_ms <= 110.0, "held {late_ms:.1} ms after the last frame");
}
