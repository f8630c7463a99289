//! The real-time path mode's dead-man: while the bridge streams increments
//! the arm follows; when the bridge stops answering (SIGSTOP) the emulated
//! controller stops the arm at once and, after 10 missed 28 ms cycles,
//! leaves the mode and prints `*ALTER timeout*`, which the bridge reports
//! when it runs again.

mod arm_common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use arm_common::{Client, Emu, Setup, command, outcome};
use dex_tests::wait_until;
use nix::sys::signal::Signal;
use shm_layout::arm::{ArmCommandKind, ArmOutcome};

#[test]
fn a_bridge_that_stops_answering_makes_the_controller_stop_and_time_out() {
    let mut setup = Setup::start("armalter", |_| vec![]);
    let Setup {
        prefix,
        emu,
        bridge,
        client: c,
        ..
    } = &mut setup;
    let start = c.start_stream();

    // Stream 0.2 mm down per cycle from another thread.
    let stop = Arc::new(AtomicBool::new(false));
    let streamer = {
        let (prefix, stop) = (prefix.clone(), stop.clone());
        std::thread::spawn(move || {
            let mut s = Client::new(&prefix);
            while !stop.load(Ordering::Relaxed) {
                let mut inc = command(ArmCommandKind::StreamIncrement, "");
                inc.increment = [0.0, 0.0, -0.0002, 0.0, 0.0, 0.0];
                s.send(inc);
                std::thread::sleep(Duration::from_millis(20));
            }
        })
    };
    let z = |emu: &Emu| arm_bridge::puma560::forward(&emu.q()).translation.z;
    let z0 = z(emu);
    assert!(
        wait_until(Duration::from_secs(5), || z0 - z(emu) > 0.005),
        "the arm does not follow the stream"
    );

    // The bridge stops answering.
    bridge.signal(Signal::SIGSTOP);
    std::thread::sleep(Duration::from_millis(60));
    let z_stopped = z(emu);
    std::thread::sleep(Duration::from_millis(600));
    let z_later = z(emu);
    assert!(
        (z_stopped - z_later).abs() < 0.0005,
        "the arm went on {} mm without answers",
        (z_stopped - z_later) * 1000.0
    );
    bridge.signal(Signal::SIGCONT);
    stop.store(true, Ordering::Relaxed);
    streamer.join().unwrap();
    let s = c
        .wait_state(Duration::from_secs(5), |s| {
            s.message.as_str().contains("ALTER timeout")
        })
        .unwrap_or_else(|| panic!("no *ALTER timeout* reported: {:?}", c.last));
    assert_eq!(s.last_request_id, start.last_request_id);
    assert_eq!(outcome(&s), ArmOutcome::Failed);
    assert_eq!(s.alter_mode, 0);
    // The monitor works again.
    let s = c.request(
        command(ArmCommandKind::MoveTo, "final_arm_pos"),
        Duration::from_secs(60),
    );
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    emu.shutdown();
}
