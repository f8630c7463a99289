//! `dexctl arm …` (arm_bridge::cli) against the bridge binary and the
//! emulated controller: outcomes and exit codes, `--json`.

mod arm_common;

use std::process::ExitCode;

use arm_bridge::cli::{ArmArgs, ArmCmd, run};
use arm_common::{Client, Emu, bridge};
use dex_tests::{PrefixGuard, unique_prefix};

fn args(cmd: ArmCmd) -> ArmArgs {
    ArmArgs {
        cmd,
        json: false,
        timeout_s: 60.0,
        detach: false,
    }
}

fn code(c: ExitCode) -> String {
    format!("{c:?}")
}

#[test]
fn arm_subcommands_report_outcomes_and_exit_codes() {
    let prefix = unique_prefix("armcli");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("arm");
    let emu = Emu::start(&link, &[]);
    let _bridge = bridge(&prefix, &link, dir.path());
    Client::new(&prefix).wait_link();
    let ok = code(ExitCode::SUCCESS);
    let fail = code(ExitCode::FAILURE);

    let ex = run(
        &args(ArmCmd::Ex {
            program: "move_to_object".into(),
        }),
        &prefix,
    )
    .unwrap();
    assert_eq!(code(ex), ok);
    let bad = run(
        &args(ArmCmd::Ex {
            program: "no_such".into(),
        }),
        &prefix,
    )
    .unwrap();
    assert_eq!(code(bad), fail);
    let raw = run(
        &args(ArmCmd::Cmd {
            line: "SPEED 40".into(),
        }),
        &prefix,
    )
    .unwrap();
    assert_eq!(code(raw), ok);
    let mv = run(
        &args(ArmCmd::Move {
            location: "final_arm_pos".into(),
        }),
        &prefix,
    )
    .unwrap();
    assert_eq!(code(mv), ok);
    let mut w = args(ArmCmd::Where);
    w.json = true;
    assert_eq!(code(run(&w, &prefix).unwrap()), ok);
    assert_eq!(code(run(&args(ArmCmd::Abort), &prefix).unwrap()), ok);
    emu.shutdown();
}
