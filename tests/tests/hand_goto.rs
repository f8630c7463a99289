//! GOTO MOVE to a named pose of the pose library, and a joint-space
#![allow(clippy::needless_range_loop)]
//! trajectory, through the real hand_ctl over cannelloni: the emulated
//! joints arrive where the library says.

mod hand_support;

use hand_support::{HandRig, world};
use shm_layout::hand::{HandCommand, HandCommandKind, Outcome};

#[test]
fn goto_a_named_pose_arrives_at_the_library_angles() {
    let rig = HandRig::start(world("default.toml"), [[0.0; 4]; 4], &[]);
    let mut c = HandCommand::new(0, HandCommandKind::GotoPose);
    c.pose.set("3_fing_preshape");
    let done = rig.send(c, 10.0);
    assert_eq!(done.outcome, Outcome::Reached.as_u8(), "{:?}", done.message);
    // The pose as the shipped library gives it (degrees).
    let robot = hand_support::robot();
    let lib =
        hand_ctl::poses::PoseLibrary::load_for(&hand_support::models().join("poses.toml"), &robot)
            .expect("pose library");
    let want: [[f64; 4]; 4] = lib
        .get("3_fing_preshape")
        .expect("3_fing_preshape")
        .map(|f| f.map(f64::to_degrees));
    // ... which moves every finger from straight.
    assert!(want.iter().flatten().any(|a| a.abs() > 5.0));
    let emu = rig.emu();
    for f in 0..4 {
        for j in 0..4 {
            let got = emu[f].q_rad[j].to_degrees();
            assert!(
                (got - want[f][j]).abs() < 1.5,
                "finger {f} joint {j}: emulator at {got:.2}°, pose says {}°",
                want[f][j]
            );
        }
    }
}

#[test]
fn a_joint_trajectory_ends_at_its_target_and_an_unknown_pose_fails() {
    let rig = HandRig::start(world("default.toml"), [[0.0; 4]; 4], &[]);
    let mut c = HandCommand::new(0, HandCommandKind::TrajectoryJoint);
    c.finger_mask = 0b0100;
    c.target_rad[2] = [0.1, 0.8, 0.6, 0.4];
    c.duration_s = 0.8;
    let done = rig.send(c, 10.0);
    assert_eq!(done.outcome, Outcome::Reached.as_u8(), "{:?}", done.message);
    // The trajectory ends on the desired target; the emulated joints follow within their lag.
    assert!(
        dex_tests::wait_until(std::time::Duration::from_secs(2), || {
            let q = rig.emu()[2].q_rad;
            (0..4).all(|j| (q[j] - c.target_rad[2][j]).abs() < 0.01)
        }),
        "emulator at {:?}",
        rig.emu()[2].q_rad
    );
    let mut bad = HandCommand::new(0, HandCommandKind::GotoPose);
    bad.pose.set("no_such_pose");
    let done = rig.send(bad, 5.0);
    assert_eq!(done.outcome, Outcome::Failed.as_u8());
    assert!(
        done.message.as_str().contains("unknown pose"),
        "{:?}",
        done.message
    );
}

#[test]
fn dexctl_hand_exits_non_zero_on_failure_and_the_candump_log_has_every_frame() {
    let mut rig = HandRig::start(world("default.toml"), [[0.0; 4]; 4], &[]);
    let ok = hand_ctl::cli::HandArgs {
        command: hand_ctl::cli::HandCmd::Goto {
            finger: 1,
            j0: 0,
            j1: 2000,
            j2: 1000,
            j3: 500,
            duration_s: 0.0,
        },
        json: true,
        timeout_s: std::time::Duration::from_secs(10),
        detach: false,
    };
    assert_eq!(
        hand_ctl::cli::run(&ok, &rig.prefix).expect("goto"),
        std::process::ExitCode::SUCCESS
    );
    let bad = hand_ctl::cli::HandArgs {
        command: hand_ctl::cli::HandCmd::Pose {
            name: "nope".into(),
            duration_s: 0.0,
        },
        json: false,
        timeout_s: std::time::Duration::from_secs(10),
        detach: false,
    };
    assert_eq!(
        hand_ctl::cli::run(&bad, &rig.prefix).expect("pose"),
        std::process::ExitCode::FAILURE
    );
    let mut hand = rig.hand.take().expect("hand_ctl");
    hand.signal(nix::sys::signal::Signal::SIGTERM);
    assert!(
        hand.wait_exit(std::time::Duration::from_secs(5))
            .is_some_and(|s| s.success()),
        "{}",
        hand.stderr()
    );
    let log = std::fs::read_to_string(&rig.candump).expect("candump log");
    let lines: Vec<&str> = log.lines().collect();
    assert!(lines.len() > 100, "{} lines", lines.len());
    for l in &lines {
        let (ts, rest) = l.split_once(") ").unwrap_or_else(|| panic!("{l}"));
        let (secs, micros) = ts
            .trim_start_matches('(')
            .split_once('.')
            .unwrap_or_else(|| panic!("{l}"));
        assert!(secs.parse::<u64>().is_ok() && micros.len() == 6, "{l}");
        let (iface, frame) = rest.split_once(' ').unwrap_or_else(|| panic!("{l}"));
        assert_eq!(iface, "can0");
        let (id, data) = frame.split_once('#').unwrap_or_else(|| panic!("{l}"));
        assert_eq!(id.len(), 3, "{l}");
        assert!(
            data.len() % 2 == 0 && data.chars().all(|c| c.is_ascii_hexdigit()),
            "{l}"
        );
    }
    // SYNC out, the three state frames of every node back, a command to every node.
    for id in ["080#", "180#", "193#", "1A2#", "101#", "700#"] {
        assert!(
            lines.iter().any(|l| l.contains(&format!(" can0 {id}"))),
            "no {id} frame"
        );
    }
}
