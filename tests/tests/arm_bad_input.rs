//! Bad input to the arm, at the CLI and at the bridge: lines that would
//! smuggle a second command (CR, LF) or control bytes to the controller,
//! and NaN, infinite, negative or absurd move-until-touch values, are
//! refused with an error naming what is wrong — and the emulated arm does
//! not move, the link stays up.

mod arm_common;

use std::time::Duration;

use arm_common::{MotionWatch, Setup, command, outcome};
use dex_tests::run;
use shm_layout::arm::{ArmCommandKind, ArmOutcome, TouchSense};

#[test]
fn lines_with_control_bytes_are_refused_by_the_cli_and_the_bridge() {
    let mut setup = Setup::start("armsmuggle", |_| vec![]);
    let Setup {
        prefix,
        emu,
        client: c,
        ..
    } = &mut setup;
    let mut watch = MotionWatch::new(emu);

    // The CLI refuses before sending.
    for args in [
        &["arm", "cmd", "WHERE\r\nEX move_to_object"][..],
        &["arm", "cmd", "WHERE\nDO MOVE block_place"],
        &["arm", "cmd", "SPEED\x0320"],
        &["arm", "ex", "move_to_object\r"],
        &["arm", "move", "block_place\x1b"],
    ] {
        let (status, out, err) = run("dexctl", args, prefix);
        assert!(!status.success(), "{args:?} accepted: {out}");
        assert!(err.contains("not printable ASCII"), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    // The bridge refuses what a client sends it anyway.
    for (kind, text) in [
        (ArmCommandKind::Monitor, "WHERE\r\nDO MOVE block_place"),
        (ArmCommandKind::Monitor, "WHERE\n"),
        (ArmCommandKind::Monitor, "\x02\x04\x03"),
        (
            ArmCommandKind::Execute,
            "move_to_object\rEX relocate_object",
        ),
        (ArmCommandKind::MoveTo, "block_place\n"),
    ] {
        let s = c.request(command(kind, text), Duration::from_secs(5));
        assert_eq!(outcome(&s), ArmOutcome::Failed, "{text:?}: {}", s.message);
        assert!(
            s.message.as_str().contains("not printable ASCII"),
            "{text:?}: {}",
            s.message
        );
        assert_eq!(s.link_ok, 1, "{text:?} dropped the link");
    }
    assert!(
        !watch.moved_within(emu, Duration::from_millis(1000)),
        "the arm moved"
    );
    // And the link answers at once.
    let s = c.request(
        command(ArmCommandKind::Monitor, "WHERE"),
        Duration::from_secs(5),
    );
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    emu.shutdown();
}

#[test]
fn nan_and_absurd_touch_values_are_refused_naming_the_field() {
    let mut setup = Setup::start("armtouchnan", |_| vec![]);
    let Setup {
        prefix,
        emu,
        client: c,
        ..
    } = &mut setup;
    let mut watch = MotionWatch::new(emu);

    for (args, flag) in [
        (&["arm", "touch", "--force", "0x0020", "NaN"][..], "--force"),
        (&["arm", "touch", "--force", "0x0020", "inf"], "--force"),
        (&["arm", "touch", "--force", "0x0020", "-1"], "--force"),
        (&["arm", "touch", "--force", "0x0020", "1e300"], "--force"),
        (&["arm", "touch", "--speed-mm-s", "NaN"], "--speed-mm-s"),
        (&["arm", "touch", "--speed-mm-s=-5"], "--speed-mm-s"),
        (&["arm", "touch", "--speed-mm-s", "1e9"], "--speed-mm-s"),
        (&["arm", "touch", "--floor-mm", "NaN"], "--floor-mm"),
        (&["arm", "touch", "--floor-mm=-inf"], "--floor-mm"),
        (&["arm", "touch", "--floor-mm", "1e12"], "--floor-mm"),
        (&["arm", "touch", "--tactile", "--area", "5000"], "--area"),
    ] {
        let (status, out, err) = run("dexctl", args, prefix);
        assert!(!status.success(), "{args:?} accepted: {out}");
        assert!(err.contains(flag), "{args:?}: {err}");
        assert!(err.contains("nothing was sent"), "{args:?}: {err}");
    }
    type Set = fn(&mut shm_layout::arm::ArmCommand);
    let cases: [(&str, Set); 7] = [
        ("touch threshold", |t| t.touch_threshold_n = f64::NAN),
        ("touch threshold", |t| t.touch_threshold_n = -1.0),
        ("touch threshold", |t| t.touch_threshold_n = f64::INFINITY),
        ("touch speed", |t| t.touch_speed_m_s = f64::NAN),
        ("touch speed", |t| t.touch_speed_m_s = 3.0),
        ("touch floor", |t| t.touch_floor_m = f64::NEG_INFINITY),
        ("touch area", |t| {
            t.touch_sense = TouchSense::Tactile.as_u8();
            t.touch_area_taxels = 9999;
        }),
    ];
    for (field, set) in cases {
        let mut t = command(ArmCommandKind::MoveUntilTouch, "");
        t.touch_sense = TouchSense::Force.as_u8();
        set(&mut t);
        let s = c.request(t, Duration::from_secs(5));
        assert_eq!(outcome(&s), ArmOutcome::Failed, "{field}: {}", s.message);
        assert!(s.message.as_str().contains(field), "{field}: {}", s.message);
        assert_eq!(s.alter_mode, 0, "{field}: the path mode was entered");
    }
    assert!(
        !watch.moved_within(emu, Duration::from_millis(500)),
        "the arm moved"
    );
    emu.shutdown();
}
