//! The e-stop through the arm: latching it aborts a running move at once
//! (the emulated arm stands still), arm requests are refused while it is
//! latched and the bridge's heartbeat reports it; clearing it lets the arm
//! move again.

mod arm_common;

use std::time::{Duration, Instant};

use arm_common::{Client, Emu, LineLog, Setup, bridge, command, outcome};
use dex_runtime::ipc::Ipc;
use dex_tests::wait_until;
use shm_layout::arm::{ArmCommandKind, ArmOutcome};
use shm_layout::health::{EStop, Health, ProcessState};
use shm_layout::{FixedText, monotonic_ns, services};

/// Publishes a change of the latch from a publisher that stays alive, so
/// the sample stays readable until the bridge has taken it.
/// (`dex_runtime::process::publish_estop` drops its publisher on return.)
fn set_estop(
    ipc: &Ipc,
    keep: &mut Vec<iceoryx2::port::publisher::Publisher<dex_runtime::ipc::IpcService, EStop, ()>>,
    latched: bool,
) {
    let p = ipc.publisher::<EStop>(&services::SYSTEM_ESTOP).unwrap();
    p.send_copy(EStop {
        seq: monotonic_ns() / 1000,
        time_ns: monotonic_ns(),
        latched: u8::from(latched),
        _pad: [0; 7],
        origin: FixedText::new("arm_estop test"),
    })
    .unwrap();
    keep.push(p);
}

#[test]
fn a_latched_estop_aborts_the_arm_and_refuses_requests_until_cleared() {
    let mut setup = Setup::start("armestop", |_| vec![]);
    let Setup {
        emu,
        bridge,
        client: c,
        ..
    } = &mut setup;
    let health = c
        .ipc
        .subscriber::<Health>(&services::SYSTEM_HEALTH)
        .unwrap();
    let s = c.request(
        command(ArmCommandKind::Monitor, "SPEED 10"),
        Duration::from_secs(10),
    );
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);

    let q0 = emu.q();
    let mv = c.send(command(ArmCommandKind::MoveTo, "block_place"));
    assert!(
        wait_until(Duration::from_secs(10), || emu.q() != q0),
        "no motion"
    );
    let mut keep = Vec::new();
    set_estop(&c.ipc, &mut keep, true);
    let s = c
        .wait_outcome(mv, Duration::from_secs(5))
        .filter(|s| s.outcome == ArmOutcome::Failed.as_u8())
        .unwrap_or_else(|| {
            panic!(
                "the move was not aborted: {:?}\n{}",
                c.last,
                bridge.stderr()
            )
        });
    assert!(s.message.as_str().contains("Aborted"), "{}", s.message);
    let q1 = emu.q();
    let t = Instant::now();
    while t.elapsed() < Duration::from_millis(400) {
        assert_eq!(emu.q(), q1, "the arm moved with the e-stop latched");
        std::thread::sleep(Duration::from_millis(20));
    }
    let s = c.request(
        command(ArmCommandKind::MoveTo, "final_arm_pos"),
        Duration::from_secs(5),
    );
    assert_eq!(outcome(&s), ArmOutcome::Failed);
    assert!(s.message.as_str().contains("e-stop"), "{}", s.message);
    let seen = wait_until(Duration::from_secs(3), || {
        let mut latched = false;
        while let Ok(Some(h)) = health.receive() {
            if h.process.as_str() == "arm_bridge" && h.estop == 1 {
                latched = h.state == ProcessState::Healthy.as_u8();
            }
        }
        latched
    });
    assert!(seen, "the heartbeat does not show the latched e-stop");

    keep.clear();
    set_estop(&c.ipc, &mut keep, false);
    std::thread::sleep(Duration::from_millis(200));
    let s = c.request(
        command(ArmCommandKind::MoveTo, "final_arm_pos"),
        Duration::from_secs(60),
    );
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    emu.shutdown();
}

/// With nothing running the bridge still puts ABORT on the line when the
/// stop latches: whatever it believes, the controller is told to stop (and
/// `dexctl latency --path estop` times that ABORT's first byte).
#[test]
fn a_latch_puts_abort_on_the_line_with_the_arm_idle() {
    let prefix = dex_tests::unique_prefix("armestopidle");
    let _guard = dex_tests::PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("test directory");
    let link = dir.path().join("arm");
    let mut emu = Emu::start_probed(&link, &[], &prefix);
    let bridge = bridge(&prefix, &link, dir.path());
    let mut c = Client::new(&prefix);
    c.wait_link();
    let mut lines = LineLog::new(&c.ipc);
    // Let the connection's own ABORT and first WHERE polls pass.
    std::thread::sleep(Duration::from_millis(300));
    let latched_at = monotonic_ns();
    let mut keep = Vec::new();
    set_estop(&c.ipc, &mut keep, true);
    let abort = {
        let mut at = None;
        wait_until(Duration::from_secs(3), || {
            at = lines.abort_since(latched_at);
            at.is_some()
        });
        at
    };
    assert!(
        abort.is_some(),
        "no ABORT on the line after the latch; the controller received {:?}\n{}",
        lines.lines,
        bridge.stderr()
    );
    keep.clear();
    set_estop(&c.ipc, &mut keep, false);
    drop(bridge);
    emu.shutdown();
}
