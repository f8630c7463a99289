//! A move until touch with nobody publishing the sense it needs (no
//! hand_ctl, no tactile_ctl) does not descend blind: it stops at once and
//! fails, saying which service is missing.

mod arm_common;

use std::time::Duration;

use arm_common::{Setup, command, outcome};
use shm_layout::arm::{ArmCommandKind, ArmOutcome, TouchSense};

#[test]
fn move_until_touch_without_its_sense_fails_without_descending() {
    let mut setup = Setup::start("armblind", |_| vec![]);
    let Setup { emu, client: c, .. } = &mut setup;
    for (sense, service) in [
        (TouchSense::Force, "hand/state"),
        (TouchSense::Tactile, "tactile/scan"),
    ] {
        let z0 = arm_bridge::puma560::forward(&emu.q()).translation.z;
        let mut t = command(ArmCommandKind::MoveUntilTouch, "");
        t.touch_sense = sense.as_u8();
        t.touch_speed_m_s = 0.02;
        let s = c.request(t, Duration::from_secs(10));
        assert_eq!(outcome(&s), ArmOutcome::Failed);
        assert!(s.message.as_str().contains(service), "{}", s.message);
        let z = arm_bridge::puma560::forward(&emu.q()).translation.z;
        assert!(z0 - z < 0.002, "descended {} mm blind", (z0 - z) * 1000.0);
    }
    emu.shutdown();
}
