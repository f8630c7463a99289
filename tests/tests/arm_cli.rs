//! `dexctl arm …` (arm_bridge::cli) against the bridge binary and the
//! emulated controller: outcomes and exit codes, `--json`, and `abort`
//! judged by the emulated joints (the move under way stops short of its
//! target and the arm stays still).

mod arm_common;

use std::process::ExitCode;
use std::time::{Duration, Instant};

use arm_bridge::cli::{ArmArgs, ArmCmd, run};
use arm_common::{Setup, command};
use dex_tests::wait_until;
use shm_layout::arm::ArmCommandKind;

fn args(cmd: ArmCmd) -> ArmArgs {
    ArmArgs {
        cmd,
        json: false,
        timeout_s: Duration::from_secs(60),
        detach: false,
    }
}

fn code(c: ExitCode) -> String {
    format!("{c:?}")
}

#[test]
fn arm_subcommands_report_outcomes_and_exit_codes() {
    let mut setup = Setup::start("armcli", |_| vec![]);
    let Setup {
        prefix,
        emu,
        client: c,
        ..
    } = &mut setup;
    let ok = code(ExitCode::SUCCESS);
    let fail = code(ExitCode::FAILURE);

    let ex = run(
        &args(ArmCmd::Ex {
            program: "move_to_object".into(),
        }),
        prefix,
    )
    .unwrap();
    assert_eq!(code(ex), ok);
    let bad = run(
        &args(ArmCmd::Ex {
            program: "no_such".into(),
        }),
        prefix,
    )
    .unwrap();
    assert_eq!(code(bad), fail);
    let raw = run(
        &args(ArmCmd::Cmd {
            line: "SPEED 40".into(),
        }),
        prefix,
    )
    .unwrap();
    assert_eq!(code(raw), ok);
    let mv = run(
        &args(ArmCmd::Move {
            location: "final_arm_pos".into(),
        }),
        prefix,
    )
    .unwrap();
    assert_eq!(code(mv), ok);
    let mut w = args(ArmCmd::Where);
    w.json = true;
    assert_eq!(code(run(&w, prefix).unwrap()), ok);

    // `abort` stops the move under way: slow, so it is still going.
    let slow = run(
        &args(ArmCmd::Cmd {
            line: "SPEED 10".into(),
        }),
        prefix,
    )
    .unwrap();
    assert_eq!(code(slow), ok);
    let q0 = emu.q();
    c.send(command(ArmCommandKind::MoveTo, "block_place"));
    assert!(
        wait_until(Duration::from_secs(10), || emu.q() != q0),
        "the move to abort never started"
    );
    assert_eq!(code(run(&args(ArmCmd::Abort), prefix).unwrap()), ok);
    let q1 = emu.q();
    let t = Instant::now();
    while t.elapsed() < Duration::from_millis(500) {
        assert_eq!(emu.q(), q1, "the arm moved after `dexctl arm abort`");
        std::thread::sleep(Duration::from_millis(20));
    }
    let target = {
        let mut lib = hw_emu::puma::Library::default();
        lib.load_path(&arm_common::root().join("models/val2"))
            .unwrap();
        lib.locations["block_place"].to_pose().translation.vector
    };
    let reached = arm_bridge::puma560::forward(&q1).translation.vector;
    assert!(
        (reached - target).norm() > 0.01,
        "the move had already ended: the abort stopped nothing"
    );
    emu.shutdown();
}
