//! The real-time path mode's own controls, on the emulated PUMA: while a
//! stream runs (increments keep coming), `stream_stop` ends the path mode
//! at once and the arm stands still; a second `stream_start` is answered
//! without starting anything; increments beyond one cycle's reach are
//! refused; `arm/state`'s joints follow the stream; the e-stop ends a
//! stream and refuses a new one.

mod arm_common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use arm_common::{Client, Emu, MotionWatch, Setup, command, outcome, set_estop};
use dex_tests::wait_until;
use shm_layout::arm::{ArmCommandKind, ArmOutcome};

/// Streams 0.2 mm down per cycle from another thread until `stop`.
fn streamer(prefix: &str, stop: &Arc<AtomicBool>) -> JoinHandle<()> {
    let (prefix, stop) = (prefix.to_string(), stop.clone());
    std::thread::spawn(move || {
        let mut s = Client::new(&prefix);
        while !stop.load(Ordering::Relaxed) {
            let mut inc = command(ArmCommandKind::StreamIncrement, "");
            inc.increment = [0.0, 0.0, -0.0002, 0.0, 0.0, 0.0];
            s.send(inc);
            std::thread::sleep(Duration::from_millis(10));
        }
    })
}

fn z(emu: &Emu) -> f64 {
    arm_bridge::puma560::forward(&emu.q()).translation.z
}

#[test]
fn stream_stop_ends_the_path_mode_while_increments_keep_coming() {
    let mut setup = Setup::start("armstreamstop", |_| vec![]);
    let Setup {
        prefix,
        emu,
        bridge,
        client: c,
        ..
    } = &mut setup;
    let start = c.start_stream();

    let again = c.request(
        command(ArmCommandKind::StreamStart, ""),
        Duration::from_secs(2),
    );
    assert_eq!(outcome(&again), ArmOutcome::Done, "{}", again.message);
    assert!(
        again.message.as_str().contains("already streaming")
            && again
                .message
                .as_str()
                .contains(&start.last_request_id.to_string()),
        "{}",
        again.message
    );

    let mut big = command(ArmCommandKind::StreamIncrement, "");
    big.increment = [0.0, 0.0, -0.02, 0.0, 0.0, 0.0];
    let s = c.request(big, Duration::from_secs(2));
    assert_eq!(outcome(&s), ArmOutcome::Failed);
    assert!(
        s.message.as_str().contains("at most 10.0 mm"),
        "{}",
        s.message
    );

    let stop = Arc::new(AtomicBool::new(false));
    let stream = streamer(prefix, &stop);
    let z0 = z(emu);
    let q0 = c.poll().unwrap().joint_rad;
    assert!(
        wait_until(Duration::from_secs(5), || z0 - z(emu) > 0.005),
        "the arm does not follow the stream"
    );
    // arm/state shows it: the wrist went down, the joints moved with it.
    let s = c
        .wait_state(Duration::from_secs(2), |s| {
            s.alter_mode == 1 && s.joint_rad != q0 && s.wrist_m[2] < z0 - 0.004
        })
        .unwrap_or_else(|| panic!("arm/state does not follow: {:?}", c.last));
    let q_emu = emu.q();
    for (j, (published, arm)) in s.joint_rad.iter().zip(q_emu).enumerate() {
        assert!(
            (published - arm).abs() < 0.02,
            "joint {j}: arm/state {published} vs the arm {arm}"
        );
    }

    // Stop while the increments keep coming.
    let stop_id = c.send(command(ArmCommandKind::StreamStop, ""));
    let s = c
        .wait_outcome(stop_id, Duration::from_secs(2))
        .unwrap_or_else(|| {
            panic!(
                "no outcome of stream_stop: {:?}\n{}",
                c.last,
                bridge.stderr()
            )
        });
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    assert!(s.message.as_str().contains("stopped"), "{}", s.message);
    assert!(
        c.wait_state(Duration::from_secs(1), |s| s.alter_mode == 0)
            .is_some(),
        "arm/state still shows the path mode: {:?}",
        c.last
    );
    let mut watch = MotionWatch::new(emu);
    assert!(
        !watch.moved_within(emu, Duration::from_millis(400)),
        "the arm moved after stream_stop"
    );
    // The monitor is back: requests queued behind a stream run after it.
    let s = c.request(
        command(ArmCommandKind::Monitor, "WHERE"),
        Duration::from_secs(5),
    );
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    stop.store(true, Ordering::Relaxed);
    stream.join().unwrap();
    emu.shutdown();
}

#[test]
fn the_estop_ends_a_stream_and_refuses_a_new_one() {
    let mut setup = Setup::start("armstreamestop", |_| vec![]);
    let Setup {
        prefix,
        emu,
        bridge,
        client: c,
        ..
    } = &mut setup;
    let start = c.request(
        command(ArmCommandKind::StreamStart, ""),
        Duration::from_secs(10),
    );
    assert_eq!(outcome(&start), ArmOutcome::Done, "{}", start.message);
    let stop = Arc::new(AtomicBool::new(false));
    let stream = streamer(prefix, &stop);
    let z0 = z(emu);
    assert!(
        wait_until(Duration::from_secs(5), || z0 - z(emu) > 0.003),
        "the arm does not follow the stream"
    );
    let mut keep = Vec::new();
    set_estop(&c.ipc, &mut keep, true);
    assert!(
        c.wait_state(Duration::from_secs(2), |s| s.alter_mode == 0)
            .is_some(),
        "the e-stop did not end the path mode: {:?}\n{}",
        c.last,
        bridge.stderr()
    );
    let mut watch = MotionWatch::new(emu);
    assert!(
        !watch.moved_within(emu, Duration::from_millis(400)),
        "the arm moved with the e-stop latched"
    );
    let s = c.request(
        command(ArmCommandKind::StreamStart, ""),
        Duration::from_secs(2),
    );
    assert_eq!(outcome(&s), ArmOutcome::Failed);
    assert!(s.message.as_str().contains("e-stop"), "{}", s.message);
    stop.store(true, Ordering::Relaxed);
    stream.join().unwrap();
    emu.shutdown();
}

#[test]
fn a_stop_cancels_a_start_still_waiting_in_the_queue() {
    let mut setup = Setup::start("armstreamcancel", |_| vec![]);
    let Setup { client: c, .. } = &mut setup;
    let s = c.request(
        command(ArmCommandKind::Monitor, "SPEED 20"),
        Duration::from_secs(10),
    );
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    // A move keeps the bridge busy, so the start waits in the queue when
    // the stop comes.
    let mv = c.send(command(ArmCommandKind::MoveTo, "block_place"));
    let start = c.send(command(ArmCommandKind::StreamStart, ""));
    let stop = c.send(command(ArmCommandKind::StreamStop, ""));
    let s = c
        .wait_outcome(stop, Duration::from_secs(2))
        .expect("the stop is answered at once, not queued");
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    assert!(
        s.message
            .as_str()
            .contains(&format!("cancelled the queued stream_start {start}")),
        "{}",
        s.message
    );
    let s = c
        .wait_outcome(start, Duration::from_secs(1))
        .expect("the cancelled start has its outcome");
    assert_eq!(outcome(&s), ArmOutcome::Failed, "{}", s.message);
    assert!(s.message.as_str().contains("cancelled"), "{}", s.message);
    // The move goes on to its end; the path mode is never entered after it.
    let s = c
        .wait_outcome(mv, Duration::from_secs(60))
        .expect("the move ends");
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    let t = std::time::Instant::now();
    while t.elapsed() < Duration::from_millis(600) {
        if let Some(s) = c.poll() {
            assert_eq!(s.alter_mode, 0, "the cancelled stream started: {s:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}
