//! Closing the controller's PTY and opening a new one at the same path:
//! the bridge reports the link down, then reconnects by itself.

mod arm_common;

use std::time::Duration;

use arm_common::{Emu, Setup, command, outcome};
use shm_layout::arm::{ArmCommandKind, ArmOutcome};

#[test]
fn the_bridge_reconnects_when_the_port_comes_back() {
    let mut setup = Setup::start("armreconn", |_| vec![]);
    let Setup {
        link,
        emu,
        client: c,
        ..
    } = &mut setup;

    emu.shutdown();
    let down = c.wait_state(Duration::from_secs(10), |s| s.link_ok == 0);
    assert!(
        down.is_some(),
        "the bridge did not notice the port going away"
    );
    // While it is down, requests fail at once with the reason.
    let s = c.request(
        command(ArmCommandKind::Monitor, "WHERE"),
        Duration::from_secs(5),
    );
    assert_eq!(outcome(&s), ArmOutcome::Failed);
    assert!(s.message.as_str().contains("link down"), "{}", s.message);

    let mut emu = Emu::start(link, &[]);
    c.wait_link();
    let s = c.request(
        command(ArmCommandKind::MoveTo, "block_grasp"),
        Duration::from_secs(60),
    );
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    emu.shutdown();
}
