//! hand_ctl on a `cannelloni-tcp-listen:` hand bus: a client that connects
//! and says nothing cannot hold the listener from the finger nodes, a second
//! connection is closed rather than queued, and when no peer ever connects
//! hand_ctl says that rather than blame the nodes.

mod hand_support;

use std::io::Read;
use std::net::TcpStream;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use dex_tests::{PrefixGuard, Proc, free_tcp_port, unique_prefix, wait_until};
use hand_support::{models, robot, world};
use hw_emu::finger_nodes;
use shm_layout::hand::HandState;

fn hand_ctl(prefix: &str, dir: &std::path::Path, port: u16) -> Proc {
    let bus = format!("cannelloni-tcp-listen:127.0.0.1:{port}");
    let model = models().join("dexhand_puma560.urdf").display().to_string();
    let poses = models().join("poses.toml").display().to_string();
    Proc::spawn(
        "hand_ctl",
        &["--bus", &bus, "--model", &model, "--poses", &poses],
        prefix,
        dir,
    )
}

/// Connects to the listener once it listens.
fn connect(port: u16) -> TcpStream {
    let mut got = None;
    assert!(
        wait_until(Duration::from_secs(10), || {
            got = TcpStream::connect(("127.0.0.1", port)).ok();
            got.is_some()
        }),
        "hand_ctl never listened on {port}"
    );
    got.expect("stream")
}

#[test]
fn an_idle_client_cannot_hold_the_listener_and_a_second_connection_is_closed() {
    let prefix = unique_prefix("tcpl");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("tmp");
    let port = free_tcp_port();
    let hand = hand_ctl(&prefix, dir.path(), port);
    // Someone connects first and never sends the banner.
    let _idle = connect(port);
    // Then the finger nodes connect as a proper cannelloni client.
    let bus = hand_ctl::bus::open(&format!("cannelloni-tcp:127.0.0.1:{port}")).expect("node bus");
    let world = Arc::new(std::sync::Mutex::new(world("default.toml")));
    let config = finger_nodes::Config::new(250.0, Some(&robot()));
    let stop = Arc::new(AtomicBool::new(false));
    let nodes = {
        let stop = stop.clone();
        std::thread::spawn(move || finger_nodes::serve(bus, world, config, &stop))
    };
    let ipc = dex_runtime::ipc::Ipc::open("tcpl_test", &prefix).expect("ipc");
    let sub = ipc
        .subscriber::<HandState>(&shm_layout::services::HAND_STATE)
        .expect("hand/state");
    let mut last = None;
    let up = wait_until(Duration::from_secs(10), || {
        while let Ok(Some(s)) = sub.receive() {
            last = Some(*s);
        }
        last.is_some_and(|s| s.cycle > 25 && s.node.iter().all(|n| n.host_faulted == 0))
    });
    assert!(
        up,
        "hand_ctl never served the nodes behind an idle client; stderr:\n{}",
        hand.stderr()
    );
    // A second client while the nodes are connected: closed at once, not queued.
    let mut second = TcpStream::connect(("127.0.0.1", port)).expect("second");
    second
        .set_read_timeout(Some(Duration::from_secs(3)))
        .expect("timeout");
    let t0 = Instant::now();
    let mut buf = [0u8; 16];
    let read = second.read(&mut buf);
    assert!(
        matches!(read, Ok(0)),
        "the second client was not closed (read {read:?} after {:?})",
        t0.elapsed()
    );
    // The nodes are still served.
    let cycle = last.map_or(0, |s| s.cycle);
    assert!(wait_until(Duration::from_secs(2), || {
        while let Ok(Some(s)) = sub.receive() {
            last = Some(*s);
        }
        last.is_some_and(|s| s.cycle > cycle + 25 && s.node.iter().all(|n| n.host_faulted == 0))
    }));
    drop(hand);
    stop.store(true, Ordering::SeqCst);
    let _ = nodes.join();
}

#[test]
fn with_no_peer_ever_connected_hand_ctl_says_so() {
    let prefix = unique_prefix("tcpn");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("tmp");
    let port = free_tcp_port();
    let mut hand = hand_ctl(&prefix, dir.path(), port);
    let status = hand.wait_exit(Duration::from_secs(20));
    assert!(
        status.is_some_and(|s| !s.success()),
        "hand_ctl did not fail without a peer"
    );
    let err = hand.stderr();
    assert!(
        err.contains("no peer connected to the hand bus listener"),
        "{err}"
    );
    assert!(!err.contains("no finger node answered"), "{err}");
}
