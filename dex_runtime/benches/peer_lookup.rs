//! What one owner lookup costs (`dex_runtime::peer`): the check every
//! loopback datagram of the hand bus and the TUIO listener goes through.
//! Times `PeerCheck::udp_sender` on a live sender (the common case) and on
//! a closed one, and `PeerCheck::tcp_peer` on a connection, each over
//! many calls, and prints p50, p99 and max in µs.
//!
//! `cargo bench -p dex_runtime --bench peer_lookup` (add `-- --calls N`).

use std::net::{TcpListener, TcpStream, UdpSocket};
use std::time::Instant;

use dex_runtime::peer::{Peer, PeerCheck};

fn report(what: &str, mut ns: Vec<u64>) {
    ns.sort_unstable();
    let at = |q: f64| ns[((ns.len() - 1) as f64 * q) as usize] as f64 / 1000.0;
    println!(
        "{what:<28} {:>8} calls  p50 {:>6.2} µs  p99 {:>6.2} µs  max {:>8.2} µs",
        ns.len(),
        at(0.5),
        at(0.99),
        at(1.0)
    );
}

fn time(calls: usize, mut f: impl FnMut()) -> Vec<u64> {
    for _ in 0..calls / 10 {
        f(); // warm-up
    }
    (0..calls)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_nanos() as u64
        })
        .collect()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let calls = args
        .iter()
        .position(|a| a == "--calls")
        .and_then(|i| args.get(i + 1))
        .and_then(|n| n.parse().ok())
        .unwrap_or(100_000usize);
    let mut check = PeerCheck::new().expect("the kernel's socket diagnostics");
    let tx = UdpSocket::bind("127.0.0.1:0").expect("tx");
    let rx = UdpSocket::bind("127.0.0.1:0").expect("rx");
    let (from, to) = (
        tx.local_addr().expect("addr"),
        rx.local_addr().expect("addr"),
    );
    report(
        "UDP sender, ours",
        time(calls, || {
            assert_eq!(check.udp_sender(from, to).expect("lookup"), Peer::Ours);
        }),
    );
    drop(tx);
    report(
        "UDP sender, closed",
        time(calls, || {
            assert_eq!(check.udp_sender(from, to).expect("lookup"), Peer::Gone);
        }),
    );
    let l = TcpListener::bind("127.0.0.1:0").expect("listen");
    let _c = TcpStream::connect(l.local_addr().expect("addr")).expect("connect");
    let (a, remote) = l.accept().expect("accept");
    let local = a.local_addr().expect("addr");
    report(
        "TCP peer, ours",
        time(calls / 10, || {
            assert_eq!(check.tcp_peer(remote, local).expect("lookup"), Peer::Ours);
        }),
    );
}
