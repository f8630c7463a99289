//! The bridge binary against the emulated PUMA controller over a PTY at
//! 9600 baud: EX of a stored program leaves the arm at the program's final
//! location (the bridge's WHERE agrees to 0.5 mm and 0.1°); an unknown
//! program, an unreachable location and a garbled line each give their
//! typed error, and the bridge stays usable.

mod arm_common;

use std::time::Duration;

use arm_bridge::protocol::Location;
use arm_common::{Client, Emu, bridge, command, outcome};
use dex_tests::{PrefixGuard, unique_prefix};
use shm_layout::arm::{ArmCommandKind, ArmOutcome, ArmState};

fn assert_at(s: &ArmState, loc: &Location) {
    let want = loc.to_pose();
    let p = want.translation.vector;
    for (i, w) in [p.x, p.y, p.z].iter().enumerate() {
        assert!(
            (s.wrist_m[i] - w).abs() < 0.0005,
            "wrist {:?} m, expected {:?} mm",
            s.wrist_m,
            loc.pos_mm
        );
    }
    let oat = s.wrist_oat_rad;
    let got = arm_bridge::puma560::oat_to_rotation(oat);
    let err = got.angle_to(&want.rotation).to_degrees();
    assert!(err < 0.1, "orientation off by {err}°");
}

#[test]
fn ex_ends_at_the_programs_location_and_errors_are_typed() {
    let prefix = unique_prefix("armprog");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().unwrap();
    let far = dir.path().join("far.v2");
    std::fs::write(&far, ".LOCATIONS\nmoon 3000 0 500 0 180 0\n.END\n").unwrap();
    let link = dir.path().join("arm");
    let mut emu = Emu::start(&link, &[far]);
    let _bridge = bridge(&prefix, &link, dir.path());
    let mut c = Client::new(&prefix);
    c.wait_link();

    let long = Duration::from_secs(60);
    let s = c.request(command(ArmCommandKind::Execute, "move_to_object"), long);
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    assert!(
        s.message.as_str().contains("PROGRAM COMPLETED"),
        "{}",
        s.message
    );
    // The WHERE poll after the program reports the final location.
    let mut lib = hw_emu::puma::Library::default();
    lib.load_path(&arm_common::root().join("models/val2"))
        .unwrap();
    let target = lib.locations["block_grasp"];
    let s = c
        .wait_state(Duration::from_secs(5), |s| {
            (s.wrist_m[2] - target.pos_mm[2] / 1000.0).abs() < 0.0005
        })
        .expect("WHERE shows the final location");
    assert_at(&s, &target);
    // And so does the emulated arm itself.
    let fk = arm_bridge::puma560::forward(&emu.q()).translation.vector;
    assert!((fk - target.to_pose().translation.vector).norm() < 0.0005);

    let short = Duration::from_secs(10);
    let s = c.request(command(ArmCommandKind::Execute, "no_such_program"), short);
    assert_eq!(outcome(&s), ArmOutcome::Failed);
    assert!(
        s.message
            .as_str()
            .contains("*Undefined program or variable*"),
        "{}",
        s.message
    );

    let s = c.request(command(ArmCommandKind::MoveTo, "moon"), short);
    assert_eq!(outcome(&s), ArmOutcome::Failed);
    assert!(
        s.message.as_str().contains("*Location out of range*"),
        "{}",
        s.message
    );

    let s = c.request(command(ArmCommandKind::Monitor, "XYZZY 12 @#"), short);
    assert_eq!(outcome(&s), ArmOutcome::Failed);
    assert!(
        s.message.as_str().contains("*Unknown command*"),
        "{}",
        s.message
    );

    // Still usable: a move and a raw monitor command.
    let s = c.request(command(ArmCommandKind::MoveTo, "final_arm_pos"), long);
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    let s = c.request(command(ArmCommandKind::Monitor, "STATUS"), short);
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    assert!(s.message.as_str().contains("Speed:"), "{}", s.message);
    assert_eq!(s.link_ok, 1);
    emu.shutdown();
}
