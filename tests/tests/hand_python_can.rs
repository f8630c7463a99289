//! python-can's `can-cannelloni` backend (a cannelloni TCP client) connects
//! to hand_ctl's `cannelloni-tcp-listen:` server and acts as the four finger
//! nodes: it answers each SYNC with the three state frames and follows the
//! POSITION_CMDs. Without the Python package (`pip install can-cannelloni`,
//! which brings python-can) it prints `SKIPPED: …`; where `CI` or
//! `DEX_REQUIRE_PYTHON_CAN` is set (`.ci/run` sets it) a missing package is
//! a failure.

use std::process::Command;
use std::time::Duration;

use dex_tests::{PrefixGuard, Proc, free_tcp_port, unique_prefix, wait_until};
use shm_layout::hand::{HandCommand, HandCommandKind, HandState, Outcome};

const NODES_PY: &str = r#"
import struct, sys, time
import can
bus = can.Bus(interface="cannelloni", channel=sys.argv[1])
q = [[0.1 * (f + 1), 0.2, 0.3, 0.05 * f] for f in range(4)]
syncs = cmds = 0
end = time.time() + float(sys.argv[2])
while time.time() < end:
    m = bus.recv(timeout=0.2)
    if m is None:
        continue
    i = m.arbitration_id
    if i == 0x080:
        syncs += 1
        for f in range(4):
            raw = [max(-32768, min(32767, round(a * 1e4))) for a in q[f]]
            bus.send(can.Message(arbitration_id=0x180 + f, data=struct.pack("<4h", *raw), is_extended_id=False))
            bus.send(can.Message(arbitration_id=0x190 + f, data=struct.pack("<4H", 700, 700, 700, 700), is_extended_id=False))
            bus.send(can.Message(arbitration_id=0x1A0 + f, data=struct.pack("<4H", 500, 500, 500, 500), is_extended_id=False))
    elif 0x100 <= i <= 0x103 and len(m.data) == 8:
        cmds += 1
        q[i - 0x100] = [v * 1e-4 for v in struct.unpack("<4h", bytes(m.data))]
print(f"syncs={syncs} cmds={cmds}", flush=True)
bus.shutdown()
"#;

#[test]
fn python_can_cannelloni_client_acts_as_the_finger_nodes_on_hand_ctls_tcp_server() {
    if let Err(why) = dex_tests::python_modules("can, can_cannelloni", "can-cannelloni") {
        dex_tests::skip_unless_required("DEX_REQUIRE_PYTHON_CAN", &why);
        return;
    }
    let prefix = unique_prefix("pycan");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("tmp");
    let port = free_tcp_port();
    let models = dex_tests::project_path("models");
    let bus = format!("cannelloni-tcp-listen:127.0.0.1:{port}");
    let model = models.join("dexhand_puma560.urdf").display().to_string();
    let poses = models.join("poses.toml").display().to_string();
    let hand = Proc::spawn(
        "hand_ctl",
        &[
            "--bus",
            &bus,
            "--rate-hz",
            "100",
            "--model",
            &model,
            "--poses",
            &poses,
        ],
        &prefix,
        dir.path(),
    );
    let script = dir.path().join("nodes.py");
    std::fs::write(&script, NODES_PY).expect("script");
    std::thread::sleep(Duration::from_millis(300));
    let py = Command::new("python3")
        .arg(&script)
        .arg(format!("127.0.0.1:{port}"))
        .arg("8")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("python3");
    let ipc = dex_runtime::ipc::Ipc::open("pycan_test", &prefix).expect("ipc");
    let sub = ipc
        .subscriber::<HandState>(&shm_layout::services::HAND_STATE)
        .expect("hand/state");
    let mut last = None;
    assert!(
        wait_until(Duration::from_secs(15), || {
            while let Ok(Some(s)) = sub.receive() {
                last = Some(*s);
            }
            last.is_some_and(|s| s.cycle > 20)
        }),
        "hand_ctl never ran against the python nodes; hand_ctl stderr:\n{}",
        hand.stderr()
    );
    let s = last.expect("state");
    assert!(
        (s.joint_rad[2][0] - 0.3).abs() < 1e-3,
        "angles from python: {:?}",
        s.joint_rad
    );
    assert!((s.flexor_n[1][2] - 7.0).abs() < 1e-9 && (s.extensor_n[1][2] - 5.0).abs() < 1e-9);
    let mut c = HandCommand::new(0, HandCommandKind::Goto);
    c.finger_mask = 0b0010;
    c.target_rad[1] = [0.05, 0.5, 0.4, 0.3];
    let done = hand_ctl::cli::send_and_wait(&prefix, c, Duration::from_secs(5)).expect("goto");
    assert_eq!(done.outcome, Outcome::Reached.as_u8(), "{:?}", done.message);
    let out = py.wait_with_output().expect("python exits");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "python nodes failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let syncs: u32 = text
        .split_whitespace()
        .find_map(|w| w.strip_prefix("syncs="))
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(syncs > 50, "python saw {syncs} SYNCs: {text}");
}
