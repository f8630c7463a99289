//! One conformance suite for every `CanBus` backend (the pattern of
//! iceoryx2's conformance tests: the suite is written once, generically,
//! and instantiated per backend), checking the contract written on the
//! trait: frames arrive unchanged and in order in both directions, batches
//! too; `recv_timeout` returns `None` after its timeout and a zero timeout
//! polls; the counters count what was sent and received.
//!
//! Backends: the in-process loopback, cannelloni over UDP, cannelloni over
//! TCP (server and client), the candump logging wrapper (over a loopback),
//! and SocketCAN. SocketCAN needs a virtual bus the test cannot create
//! without privileges: it runs when `DEX_VCAN` names an interface that is up
//! (`ip link add dev vcan0 type vcan && ip link set vcan0 up`, then
//! `DEX_VCAN=vcan0`), and then must pass; without `DEX_VCAN` its tests print
//! `SKIPPED: …` and pass (nextest has no run-time skip), so a run without
//! vcan says so in the output instead of claiming SocketCAN works.

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use hand_ctl::bus::{self, CanBus, CanFrame};

/// Two ends of one bus, and whatever must live as long as they do.
struct Pair {
    a: Box<dyn CanBus>,
    b: Box<dyn CanBus>,
    _keep: Vec<Box<dyn std::any::Any>>,
}

/// How long a frame may take to cross a loopback transport.
const ARRIVAL: Duration = Duration::from_secs(2);

/// The next frame on `bus` within [`ARRIVAL`], skipping nothing.
fn next(bus: &mut dyn CanBus) -> Option<CanFrame> {
    let deadline = Instant::now() + ARRIVAL;
    while Instant::now() < deadline {
        match bus.recv_timeout(Duration::from_millis(20)) {
            Ok(Some(f)) => return Some(f),
            Ok(None) => {}
            Err(e) => panic!("recv_timeout failed: {e}"),
        }
    }
    None
}

fn frames(n: u32) -> Vec<CanFrame> {
    (0..n)
        .map(|i| {
            let len = (i % 9) as usize;
            let data: Vec<u8> = (0..len)
                .map(|k| (i as u8).wrapping_mul(7) ^ k as u8)
                .collect();
            CanFrame::new(0x100 + i, &data)
        })
        .collect()
}

/// The suite, generic over the backend.
mod suite {
    use super::*;

    pub fn a_frame_arrives_unchanged_both_ways(mut p: Pair) {
        let f = CanFrame::new(0x180, &[1, 2, 3, 4, 5, 6, 7, 8]);
        p.a.send(&f).expect("send a→b");
        assert_eq!(next(p.b.as_mut()), Some(f));
        let g = CanFrame::new(0x7FF, &[]);
        p.b.send(&g).expect("send b→a");
        assert_eq!(
            next(p.a.as_mut()),
            Some(g),
            "an empty frame with the largest id"
        );
    }

    pub fn frames_of_every_length_arrive_in_order(mut p: Pair) {
        let sent = frames(45);
        for f in &sent {
            p.a.send(f).expect("send");
        }
        let got: Vec<CanFrame> = (0..sent.len()).map_while(|_| next(p.b.as_mut())).collect();
        assert_eq!(got, sent);
    }

    pub fn a_batch_arrives_whole_and_in_order(mut p: Pair) {
        let sent = frames(12);
        p.b.send_batch(&sent).expect("send_batch");
        let got: Vec<CanFrame> = (0..sent.len()).map_while(|_| next(p.a.as_mut())).collect();
        assert_eq!(got, sent);
    }

    pub fn recv_waits_its_timeout_and_zero_polls(mut p: Pair) {
        assert_eq!(p.a.recv_timeout(Duration::ZERO).expect("poll"), None);
        let t0 = Instant::now();
        assert_eq!(
            p.a.recv_timeout(Duration::from_millis(50)).expect("recv"),
            None
        );
        assert!(
            t0.elapsed() >= Duration::from_millis(45),
            "returned None after {:?}, before its 50 ms timeout",
            t0.elapsed()
        );
    }

    pub fn the_counters_count_sent_and_received_frames(mut p: Pair) {
        let (a0, b0) = (p.a.stats(), p.b.stats());
        for f in frames(5) {
            p.a.send(&f).expect("send");
        }
        for _ in 0..5 {
            assert!(next(p.b.as_mut()).is_some(), "a frame was lost");
        }
        assert_eq!(p.a.stats().tx_frames - a0.tx_frames, 5);
        assert_eq!(p.b.stats().rx_frames - b0.rx_frames, 5);
        assert_eq!(p.b.stats().corrupt, b0.corrupt);
    }
}

/// Instantiates the suite for one backend; `$make` gives a `Pair` or `None`
/// (the backend cannot run here, which it has said).
macro_rules! conformance {
    ($backend:ident, $make:expr) => {
        mod $backend {
            use super::*;

            fn pair() -> Option<Pair> {
                $make
            }

            #[test]
            fn a_frame_arrives_unchanged_both_ways() {
                if let Some(p) = pair() {
                    suite::a_frame_arrives_unchanged_both_ways(p);
                }
            }
            #[test]
            fn frames_of_every_length_arrive_in_order() {
                if let Some(p) = pair() {
                    suite::frames_of_every_length_arrive_in_order(p);
                }
            }
            #[test]
            fn a_batch_arrives_whole_and_in_order() {
                if let Some(p) = pair() {
                    suite::a_batch_arrives_whole_and_in_order(p);
                }
            }
            #[test]
            fn recv_waits_its_timeout_and_zero_polls() {
                if let Some(p) = pair() {
                    suite::recv_waits_its_timeout_and_zero_polls(p);
                }
            }
            #[test]
            fn the_counters_count_sent_and_received_frames() {
                if let Some(p) = pair() {
                    suite::the_counters_count_sent_and_received_frames(p);
                }
            }
        }
    };
}

fn loopback() -> Option<Pair> {
    let (a, b) = bus::loopback::pair();
    Some(Pair {
        a: Box::new(a),
        b: Box::new(b),
        _keep: Vec::new(),
    })
}

fn free_udp_addr() -> SocketAddr {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("a free UDP port on loopback")
}

fn udp() -> Option<Pair> {
    let (la, lb) = (free_udp_addr(), free_udp_addr());
    let a = bus::udp::CannelloniUdp::open("cannelloni:a", la, lb).expect("open a");
    let b = bus::udp::CannelloniUdp::open("cannelloni:b", lb, la).expect("open b");
    Some(Pair {
        a: Box::new(a),
        b: Box::new(b),
        _keep: Vec::new(),
    })
}

/// Sends a probe from `from` until `to` receives it.
fn probe(from: &mut dyn CanBus, to: &mut dyn CanBus) {
    let probe = CanFrame::new(0x7E0, &[0xAA]);
    let deadline = Instant::now() + ARRIVAL;
    loop {
        assert!(Instant::now() < deadline, "the TCP peers did not connect");
        // Sent before the peer is connected, a probe is dropped (and counted): try again.
        let _ = from.send(&probe);
        if to.recv_timeout(Duration::from_millis(20)).expect("recv") == Some(probe) {
            return;
        }
    }
}

/// Probes each way, client first (the server takes its peer while it
/// receives): the TCP peers have connected and exchanged their banners;
/// then drains what the probing left.
fn connect(server: &mut dyn CanBus, client: &mut dyn CanBus) {
    probe(client, server);
    probe(server, client);
    let (a, b) = (server, client);
    while a
        .recv_timeout(Duration::from_millis(20))
        .expect("drain")
        .is_some()
    {}
    while b
        .recv_timeout(Duration::from_millis(20))
        .expect("drain")
        .is_some()
    {}
}

fn tcp() -> Option<Pair> {
    let mut server =
        bus::tcp::CannelloniTcp::listen("cannelloni-tcp-listen:t", "127.0.0.1:0").expect("listen");
    let addr = server.local_addr().expect("server address").to_string();
    let mut client = bus::tcp::CannelloniTcp::connect("cannelloni-tcp:t", &addr).expect("connect");
    connect(&mut server, &mut client);
    Some(Pair {
        a: Box::new(server),
        b: Box::new(client),
        _keep: Vec::new(),
    })
}

fn candump() -> Option<Pair> {
    let dir = tempfile::tempdir().expect("tmp");
    let (a, b) = bus::loopback::pair();
    let (logged, writer) =
        hand_ctl::candump::wrap(a, &dir.path().join("can.log"), "can0").expect("candump log");
    Some(Pair {
        a: Box::new(logged),
        b: Box::new(b),
        _keep: vec![Box::new(writer), Box::new(dir)],
    })
}

fn socketcan() -> Option<Pair> {
    let Some(iface) = std::env::var("DEX_VCAN").ok().filter(|s| !s.is_empty()) else {
        println!(
            "SKIPPED: SocketCAN needs a virtual bus; set DEX_VCAN=vcan0 after `ip link add dev vcan0 type vcan && ip link set vcan0 up`"
        );
        return None;
    };
    let uri = format!("socketcan:{iface}");
    let open = || {
        bus::socketcan::SocketCanBus::open(&uri, &iface)
            .unwrap_or_else(|e| panic!("DEX_VCAN={iface} is set but {uri} does not open: {e}"))
    };
    Some(Pair {
        a: Box::new(open()),
        b: Box::new(open()),
        _keep: Vec::new(),
    })
}

conformance!(loopback_bus, loopback());
conformance!(cannelloni_udp, udp());
conformance!(cannelloni_tcp, tcp());
conformance!(candump_wrapper, candump());
conformance!(socketcan_bus, socketcan());
