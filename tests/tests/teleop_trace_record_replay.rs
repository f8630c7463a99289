//! `dexctl teleop --record` and `--replay` through real UDP: a synthesised
//! touch trace (with a garbage datagram in it) replayed by one dexctl is
//! recorded by another, datagram for datagram and with its timing; Ctrl-C
//! ends a recording cleanly with what it had.

use std::time::Duration;

use dex_tests::{Proc, free_udp_port, unique_prefix, wait_until};
use nix::sys::signal::Signal;
use supervisor::teleop::builder::{Stroke, TraceBuilder};
use supervisor::teleop::trace::{TraceRecord, load_trace, write_trace};

fn recorder(dir: &std::path::Path, out: &std::path::Path, port: u16, extra: &[&str]) -> Proc {
    let addr = format!("127.0.0.1:{port}");
    let mut args = vec!["teleop", "--tuio", &addr, "--record", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    let p = Proc::spawn("dexctl", &args, &unique_prefix("trc"), dir);
    assert!(
        wait_until(Duration::from_secs(10), || p
            .stderr()
            .contains("recording TUIO on")),
        "recorder never bound: {}",
        p.stderr()
    );
    p
}

#[test]
fn a_replayed_trace_is_recorded_datagram_for_datagram_with_its_timing() {
    let dir = tempfile::tempdir().unwrap();
    let mut trace = TraceBuilder::new("script@127.0.0.1")
        .period(Duration::from_millis(20))
        .stroke(Stroke::new(1).at(0.0, 0.2, 0.5).at(0.3, 0.6, 0.5))
        .build();
    trace.insert(
        3,
        TraceRecord {
            t_ns: trace[2].t_ns,
            datagram: b"not osc".to_vec(),
        },
    );
    let input = dir.path().join("in.trace");
    write_trace(std::fs::File::create(&input).unwrap(), &trace).unwrap();
    let output = dir.path().join("out.trace");
    let port = free_udp_port();
    let n = trace.len().to_string();
    let mut rec = recorder(dir.path(), &output, port, &["--count", &n]);
    let (status, _, stderr) = dex_tests::run(
        "dexctl",
        &[
            "teleop",
            "--tuio",
            &format!("127.0.0.1:{port}"),
            "--replay",
            input.to_str().unwrap(),
        ],
        &unique_prefix("trp"),
    );
    assert!(status.success(), "replay failed: {stderr}");
    assert!(stderr.contains(&format!("sent {n} datagrams")), "{stderr}");
    assert!(stderr.contains("1 dropped by the decoder"), "{stderr}");
    let st = rec
        .wait_exit(Duration::from_secs(10))
        .expect("recorder stops at --count");
    assert!(st.success(), "{}", rec.stderr());
    let got = load_trace(&output).unwrap();
    let bytes = |t: &[TraceRecord]| t.iter().map(|r| r.datagram.clone()).collect::<Vec<_>>();
    assert_eq!(bytes(&got), bytes(&trace));
    // Spacing kept: the last arrives no earlier than 100 ms before its
    // recorded offset would say (it can only be late, never early, at the
    // sender; the first arrival's own delay is the slack).
    let (want, have) = (trace.last().unwrap().t_ns, got.last().unwrap().t_ns);
    assert!(have + 100_000_000 >= want, "{have} vs {want}");
}

#[test]
fn ctrl_c_ends_a_recording_with_a_valid_file() {
    let dir = tempfile::tempdir().unwrap();
    let output = dir.path().join("out.trace");
    let port = free_udp_port();
    let mut rec = recorder(dir.path(), &output, port, &[]);
    let tx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    tx.send_to(b"\x01\x02", ("127.0.0.1", port)).unwrap();
    // Each datagram is flushed as it is recorded.
    assert!(
        wait_until(Duration::from_secs(10), || {
            std::fs::read_to_string(&output).is_ok_and(|t| t.contains("\n0 0102\n"))
        }),
        "datagram not recorded"
    );
    rec.signal(Signal::SIGINT);
    let st = rec
        .wait_exit(Duration::from_secs(10))
        .expect("recorder ignored SIGINT");
    assert!(st.success(), "{}", rec.stderr());
    assert!(
        rec.stderr().contains("recorded 1 datagrams"),
        "{}",
        rec.stderr()
    );
    let got = load_trace(&output).unwrap();
    assert_eq!(
        got,
        vec![TraceRecord {
            t_ns: 0,
            datagram: vec![1, 2]
        }]
    );
}
