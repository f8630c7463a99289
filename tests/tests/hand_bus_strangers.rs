//! The cannelloni UDP hand bus hears only its configured peer: a stranger
//! on the same machine sends CONTROL, POSITION_CMD and SYNC to the finger
//! nodes' port and spoofed JOINT_STATE to hand_ctl's port. Nothing moves,
//! hand_ctl never publishes the spoofed angles, and both sides count what
//! they dropped (the emulator in its handle, hand_ctl in its heartbeat's
//! fault count and its exit report). And another user who binds hand_ctl's
//! port while hand_ctl restarts, and sends from it — the peer's very
//! address — moves nothing either: the nodes ask the kernel who owns the
//! sending socket; and the restarted hand_ctl refuses to start beside the
//! squatter, naming the port and its owner.
#![allow(clippy::needless_range_loop)]

mod hand_support;

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use hand_ctl::bus::CanBus;
use hand_ctl::bus::udp::{self, CannelloniUdp};
use hand_ctl::protocol::{self, Message, NodeMode};
use hand_support::{HandRig, world};
use shm_layout::health::Health;

const START: [[f64; 4]; 4] = [[0.0, 0.1, 0.1, 0.1]; 4];
/// What the stranger claims finger 1 measures, and where it tries to send it.
const SPOOFED: [f64; 4] = [0.2, 1.1, 1.3, 0.7];

fn stranger_to(port: u16) -> CannelloniUdp {
    let to: SocketAddr = format!("127.0.0.1:{port}").parse().expect("addr");
    let local: SocketAddr = "127.0.0.1:0".parse().expect("addr");
    CannelloniUdp::open("stranger", local, to).expect("stranger socket")
}

#[test]
fn a_stranger_on_the_loopback_bus_moves_nothing_and_is_counted_on_both_sides() {
    let mut rig = HandRig::start(world("default.toml"), START, &[]);
    let mut to_nodes = stranger_to(rig.node_port);
    let mut to_host = stranger_to(rig.host_port);
    let health = rig
        .ipc
        .subscriber::<Health>(&shm_layout::services::SYSTEM_HEALTH)
        .expect("system/health");
    let before = rig.emu()[1].q_rad;
    let drive = [
        protocol::encode(&Message::Control {
            finger: 1,
            mode: NodeMode::Servo,
            clear_faults: true,
        })
        .frame,
        protocol::encode(&Message::PositionCmd {
            finger: 1,
            target_rad: SPOOFED,
        })
        .frame,
        protocol::encode(&Message::Sync { counter: 7 }).frame,
    ];
    let spoof = protocol::encode(&Message::JointState {
        finger: 1,
        angle_rad: SPOOFED,
    })
    .frame;
    let mut worst_move = 0.0f64;
    let mut spoof_published = false;
    let mut sent = 0u64;
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(800) {
        to_nodes.send_batch(&drive).expect("stranger to the nodes");
        to_host.send(&spoof).expect("stranger to hand_ctl");
        sent += 1;
        let q = rig.emu()[1].q_rad;
        for j in 0..4 {
            worst_move = worst_move.max((q[j] - before[j]).abs());
        }
        while let Some(s) = rig.latest() {
            spoof_published |= (s.joint_rad[1][2] - SPOOFED[2]).abs() < 1e-3;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(
        worst_move < 1e-3,
        "finger 1 moved {worst_move:.3} rad on a stranger's commands"
    );
    assert!(
        !spoof_published,
        "hand_ctl published a stranger's JOINT_STATE"
    );
    let st = rig.next_state();
    for j in 0..4 {
        assert!((st.joint_rad[1][j] - before[j]).abs() < 1e-3);
    }
    // The emulator counted every datagram of the stranger.
    assert!(
        rig.nodes.foreign_datagrams() >= sent * 9 / 10,
        "the nodes counted {} of {sent} stranger datagrams",
        rig.nodes.foreign_datagrams()
    );
    // hand_ctl counts them in its heartbeat's faults ...
    let mut faults = 0;
    assert!(
        dex_tests::wait_until(Duration::from_secs(2), || {
            while let Ok(Some(h)) = health.receive() {
                if h.process.as_str() == "hand_ctl" {
                    faults = h.faults;
                }
            }
            faults >= sent * 9 / 10
        }),
        "hand_ctl's heartbeat counts {faults} faults for {sent} stranger datagrams"
    );
    // ... and reports them when it stops.
    let mut hand = rig.hand.take().expect("hand_ctl");
    hand.signal(nix::sys::signal::Signal::SIGTERM);
    assert!(hand.wait_exit(Duration::from_secs(5)).is_some());
    let err = hand.stderr();
    let n: u64 = err
        .lines()
        .find_map(|l| {
            l.split(", ")
                .find(|p| p.contains(" from strangers dropped"))
                .and_then(|p| p.split_whitespace().next())
                .and_then(|n| n.parse().ok())
        })
        .unwrap_or_else(|| panic!("no stranger count in hand_ctl's report:\n{err}"));
    assert!(n >= sent * 9 / 10, "hand_ctl counted {n} of {sent}: {err}");
}

#[test]
fn a_stranger_squatting_hand_ctls_port_during_its_restart_moves_nothing_and_is_named() {
    let mut rig = HandRig::start(world("default.toml"), START, &[]);
    let drive = [
        protocol::encode(&Message::Control {
            finger: 1,
            mode: NodeMode::Servo,
            clear_faults: true,
        })
        .frame,
        protocol::encode(&Message::PositionCmd {
            finger: 1,
            target_rad: SPOOFED,
        })
        .frame,
        protocol::encode(&Message::Sync { counter: 7 }).frame,
    ];
    let grams: Vec<String> = (0..8u8)
        .map(|seq| {
            let mut buf = [0u8; udp::MAX_DATAGRAM_BYTES];
            let n = udp::encode_datagram(seq, &drive, &mut buf);
            dex_tests::hex(&buf[..n])
        })
        .collect();
    let before = rig.emu()[1].q_rad;
    // hand_ctl dies; its port is free until it comes back.
    let mut hand = rig.hand.take().expect("hand_ctl");
    hand.signal(nix::sys::signal::Signal::SIGKILL);
    assert!(hand.wait_exit(Duration::from_secs(5)).is_some());
    let (host, nodes) = (rig.host_port.to_string(), rig.node_port.to_string());
    let mut args = vec![host.clone(), nodes, "1".into(), "150".into()];
    args.extend(grams);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let Some(mut cmd) = dex_tests::as_stranger(dex_tests::STRANGER_UDP_SENDER, &args) else {
        return;
    };
    let out = rig.dir.path().join("squatter.out");
    let mut squatter = cmd
        .stdout(std::fs::File::create(&out).expect("out"))
        .stderr(std::process::Stdio::inherit())
        .spawn()
        .expect("run the squatter");
    let said = || std::fs::read_to_string(&out).unwrap_or_default();
    assert!(
        dex_tests::wait_until(Duration::from_secs(5), || said().starts_with("bound")),
        "the squatter did not bind hand_ctl's port {host}: {}",
        said()
    );
    // hand_ctl comes back while the stranger holds its port: refused,
    // naming the port and its owner.
    rig.restart_hand();
    let mut hand = rig.hand.take().expect("hand_ctl");
    let status = hand.wait_exit(Duration::from_secs(10));
    let err = hand.stderr();
    assert!(
        status.is_some_and(|s| !s.success()),
        "hand_ctl started beside a stranger on its port ({status:?}): {err}"
    );
    assert!(
        err.contains(&format!("127.0.0.1:{host}"))
            && err.contains(&format!("uid {}", dex_tests::STRANGER_UID)),
        "hand_ctl's refusal does not name the port and its owner: {err}"
    );
    let mut worst_move = 0.0f64;
    let t0 = Instant::now();
    while matches!(squatter.try_wait(), Ok(None)) && t0.elapsed() < Duration::from_secs(30) {
        let q = rig.emu()[1].q_rad;
        for j in 0..4 {
            worst_move = worst_move.max((q[j] - before[j]).abs());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let _ = squatter.kill();
    let _ = squatter.wait();
    let sent: u64 = said()
        .lines()
        .find_map(|l| l.strip_prefix("sent ").and_then(|n| n.trim().parse().ok()))
        .unwrap_or_else(|| panic!("the squatter did not finish: {}", said()));
    assert!(sent > 100, "the squatter sent only {sent} datagrams");
    let q = rig.emu()[1].q_rad;
    for j in 0..4 {
        worst_move = worst_move.max((q[j] - before[j]).abs());
    }
    assert!(
        worst_move < 1e-3,
        "finger 1 moved {worst_move:.3} rad on the frames of a stranger on hand_ctl's port"
    );
    assert!(
        rig.nodes.foreign_datagrams() >= sent * 9 / 10,
        "the nodes counted {} of the squatter's {sent} datagrams",
        rig.nodes.foreign_datagrams()
    );
}
