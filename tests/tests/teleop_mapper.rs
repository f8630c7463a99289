//! `dexctl teleop` on the emulated set (`dexctl up`): a synthesised TUIO
//! trace sent over UDP registers the thumb and the index finger and slides
//! both 3 cm; the mapper's IK moves the commanded fingertips after their
//! targets, and the emulated hand's measured joints (`hand/state`) follow.
//! The tracker sends a frame every 25 ms (40 Hz, as tablets do): the
//! mapper steps on each and fills in with its 100 Hz tick, so while frames
//! come no step is more than one period after the one before.
//! When the input stops with the fingers still down, the mapper holds for
//! stale input within 0.1 s of the last frame (plus its next cycle), moves
//! nothing after that, and the hand holds: its commanded joints stay where
//! they were. Judged by the set's states
//! and the mapper's own per-cycle JSON.

use std::time::Duration;

use dex_runtime::ipc::Ipc;
use dex_tests::{EmulatedSet, Proc, free_udp_port, wait_until};
use shm_layout::hand::HandState;
use shm_layout::{monotonic_ns, services};
use supervisor::teleop::builder::{Stroke, TraceBuilder};
use supervisor::teleop::trace::replay;

fn newest(
    sub: &iceoryx2::port::subscriber::Subscriber<dex_runtime::ipc::IpcService, HandState, ()>,
) -> Option<HandState> {
    let mut last = None;
    while let Ok(Some(s)) = sub.receive() {
        last = Some(*s);
    }
    last
}

fn index_joints(
    sub: &iceoryx2::port::subscriber::Subscriber<dex_runtime::ipc::IpcService, HandState, ()>,
) -> Option<[f64; 4]> {
    newest(sub).map(|s| s.joint_rad[1])
}

#[test]
fn sliding_thumb_and_index_move_the_emulated_hand_and_stopped_input_holds_after_100_ms() {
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
        wait_until(Duration::from_secs(10), || teleop
            .stdout()
            .contains("clutch open")),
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

    // Thumb down first, then the index (each target starts where its
    // fingertip stands, wherever the touch is); then both slide up the
    // surface by 0.15 of its height (3 cm on the default 0.2 m region, from
    // the thumb toward the fingers, so they move side by side) over a
    // second, and stay.
    let trace = TraceBuilder::new("test@127.0.0.1")
        .period(Duration::from_millis(25))
        .stroke(
            Stroke::new(1)
                .at(0.0, 0.61, 0.70)
                .hold_until(0.4)
                .at(1.4, 0.61, 0.55)
                .hold_until(2.0),
        )
        .stroke(
            Stroke::new(2)
                .at(0.1, 0.46, 0.46)
                .hold_until(0.4)
                .at(1.4, 0.46, 0.31)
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
        wait_until(Duration::from_secs(2), || teleop
            .stdout()
            .contains("stale input")),
        "no stale-input hold: {}",
        teleop.stderr()
    );
    let after = index_joints(&hand).expect("hand/state");
    // The hand holds: what it is commanded to stays put (a hold, or the
    // stream gone stale, sets the targets once).
    std::thread::sleep(Duration::from_millis(100));
    let held = newest(&hand).expect("hand/state").desired_rad;
    std::thread::sleep(Duration::from_millis(300));
    let still = newest(&hand).expect("hand/state").desired_rad;
    assert_eq!(
        held, still,
        "the hand's targets moved while the mapper held"
    );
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
    let mut holds = std::collections::BTreeMap::<String, usize>::new();
    for l in &lines {
        *holds
            .entry(l["hold"].as_str().unwrap_or("-").to_string())
            .or_default() += 1;
    }
    assert!(
        moved.len() > 50,
        "{} cycles moved of {}; holds: {holds:?}; start tips {}; first targets {}",
        moved.len(),
        lines.len(),
        lines[0]["tips_m"],
        lines
            .iter()
            .find(|l| l["hold"].is_null())
            .map_or(serde_json::Value::Null, |l| l["targets"].clone())
    );
    // While frames came the mapper stepped at least at its rate: between
    // the first and the last frame's cycle, the gaps between consecutive
    // cycles are one 10 ms period (a tick after a frame, or after a tick)
    // or less (a frame between ticks). Counted, not each asserted: the VM
    // stalls a vCPU now and then. (With the tick put off to 1.25 periods
    // after a frame, every gap here was 12.5 ms.)
    let woke: Vec<(u64, bool)> = lines
        .iter()
        .filter_map(|l| Some((l["woke_ns"].as_u64()?, l["tick"].as_bool()?)))
        .collect();
    let first_frame = woke.iter().position(|w| !w.1).expect("a frame's cycle");
    let last_frame = woke.iter().rposition(|w| !w.1).expect("a frame's cycle");
    let gaps: Vec<f64> = woke[first_frame..=last_frame]
        .windows(2)
        .map(|w| (w[1].0 - w[0].0) as f64 * 1e-6)
        .collect();
    let long = gaps.iter().filter(|&&g| g > 11.0).count();
    let frames = woke[first_frame..=last_frame]
        .iter()
        .filter(|w| !w.1)
        .count();
    assert!(
        gaps.len() > 100 && long * 10 < gaps.len(),
        "{long} of {} gaps between cycles over 11 ms while frames came ({frames} frame cycles); \
         the longest {:.1} ms",
        gaps.len(),
        gaps.iter().fold(0.0f64, |m, &g| m.max(g))
    );
    // The commanded index fingertip followed its target: the residual of
    // the last moving cycle is small, and the tip moved with the slide.
    let tip = |l: &serde_json::Value| {
        [0, 1, 2].map(|k| l["tips_m"][1][k].as_f64().expect("tip coordinate"))
    };
    let (first, last) = (moved[0], moved[moved.len() - 1]);
    let (a, b) = (tip(first), tip(last));
    let travel = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
    assert!(travel > 0.01, "the index tip moved {travel} m");
    // Placing the fingers does not move the hand: the index's first target
    // is where its fingertip stood (`first_touch = "fingertip"`, the
    // default), and at the end the tip is nearer its target than the whole
    // slide (the arm may still lag on a loaded machine; the fingers make up
    // what they can).
    let target =
        |l: &serde_json::Value| [0, 1, 2].map(|k| l["targets"][1][k].as_f64().unwrap_or(f64::NAN));
    let placed = lines
        .iter()
        .find(|l| l["targets"][1].is_array())
        .expect("a cycle with the index down");
    let (t0, p0) = (target(placed), tip(placed));
    let jump = (0..3).map(|k| (t0[k] - p0[k]).powi(2)).sum::<f64>().sqrt();
    assert!(
        jump < 0.002,
        "the index target jumped {jump} m: {t0:?} vs tip {p0:?}"
    );
    let residual = |l: &serde_json::Value| l["residual_m"][1].as_f64();
    let Some(r1) = moved.iter().rev().find_map(|l| residual(l)) else {
        panic!("no index residuals: {moved:?}");
    };
    assert!(
        r1 < 0.03,
        "index residual {r1} m at the end of a 0.03 m slide"
    );
    // The emulated hand followed: the index joints changed.
    let change: f64 = (0..4).map(|j| (after[j] - before[j]).abs()).sum();
    assert!(
        change > 0.02,
        "index joints moved {change} rad: {before:?} -> {after:?}"
    );
    // Stale input held once no frame came for 0.1 s (`stale_s`), seen at
    // the next 10 ms cycle: 110 ms, plus 20 ms for a loaded machine's
    // scheduling of the mapper and of this test's clock read.
    let first_stale = lines
        .iter()
        .find(|l| {
            l["hold"]
                .as_str()
                .is_some_and(|h| h.contains("stale input"))
                && l["t_ns"]
                    .as_u64()
                    .is_some_and(|t| t + 200_000_000 > last_sent_ns)
        })
        .and_then(|l| l["t_ns"].as_u64())
        .expect("a stale-input cycle");
    let late_ms = first_stale.saturating_sub(last_sent_ns) as f64 * 1e-6;
    assert!(
        late_ms <= 130.0,
        "held {late_ms:.1} ms after the last frame"
    );
    // From then on nothing moved: every later cycle holds.
    let after_hold: Vec<&serde_json::Value> = lines
        .iter()
        .filter(|l| l["t_ns"].as_u64().is_some_and(|t| t >= first_stale))
        .collect();
    assert!(after_hold.len() > 10, "too few cycles after the hold");
    assert!(
        after_hold
            .iter()
            .all(|l| l["moved"] == false && !l["hold"].is_null()),
        "a cycle moved after the stale-input hold"
    );
}
