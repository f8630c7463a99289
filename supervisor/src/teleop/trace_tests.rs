//! Unit tests of the trace format and of record/replay over loopback UDP.

use std::io::Cursor as IoCursor;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

use super::*;
use crate::teleop::builder::{Stroke, TraceBuilder};
use crate::teleop::listener::TuioListener;

fn sample() -> Vec<TraceRecord> {
    vec![
        TraceRecord {
            t_ns: 0,
            datagram: vec![0x23, 0x62, 0x00, 0xff],
        },
        TraceRecord {
            t_ns: 10_000_000,
            datagram: b"garbage is kept as sent".to_vec(),
        },
        TraceRecord {
            t_ns: 10_000_000,
            datagram: vec![],
        },
    ]
}

#[test]
fn a_trace_written_and_read_back_is_the_same() {
    let bytes = write_trace(Vec::new(), &sample()).unwrap();
    let text = String::from_utf8(bytes.clone()).unwrap();
    assert!(
        text.starts_with(&format!("{HEADER}\n0 236200ff\n")),
        "{text}"
    );
    assert_eq!(read_trace(IoCursor::new(bytes), "t").unwrap(), sample());
}

#[test]
fn a_built_trace_survives_the_round_trip() {
    let trace = TraceBuilder::new("s@l")
        .stroke(Stroke::new(1).at(0.0, 0.1, 0.1).at(0.2, 0.9, 0.9))
        .build();
    let bytes = write_trace(Vec::new(), &trace).unwrap();
    assert_eq!(read_trace(IoCursor::new(bytes), "t").unwrap(), trace);
}

#[test]
fn comments_blank_lines_and_crlf_are_accepted() {
    let text = format!("{HEADER}\r\n# recorded by hand\r\n\r\n5 AB\r\n");
    let r = read_trace(IoCursor::new(text), "t").unwrap();
    assert_eq!(
        r,
        vec![TraceRecord {
            t_ns: 5,
            datagram: vec![0xab]
        }]
    );
}

#[test]
fn bad_lines_are_refused_with_the_file_line_and_what_is_wrong() {
    for (body, want) in [
        ("x 00", "t:2: expected a time in ns, found \"x\""),
        ("10 0", "t:2: expected hex digits in pairs, at column 4"),
        ("10 0g", "t:2: expected hex digits in pairs, at column 5"),
        ("10", "t:2: expected `<t_ns> <hex datagram>`"),
        (
            "10 00\n5 00",
            "t:3: time 5 ns is before the previous line's 10 ns",
        ),
    ] {
        let text = format!("{HEADER}\n{body}\n");
        let e = read_trace(IoCursor::new(text), "t")
            .unwrap_err()
            .to_string();
        assert_eq!(e, want, "{body:?}");
    }
    let e = read_trace(IoCursor::new("0 00\n"), "t")
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("t:1: expected the header"), "{e}");
    let e = read_trace(IoCursor::new(""), "t").unwrap_err().to_string();
    assert!(e.contains("empty file"), "{e}");
}

#[test]
fn the_writer_never_writes_time_backwards() {
    let mut w = TraceWriter::new(Vec::new()).unwrap();
    w.write(100, &[1]).unwrap();
    w.write(50, &[2]).unwrap();
    let r = read_trace(IoCursor::new(w.finish().unwrap()), "t").unwrap();
    assert_eq!(r[1].t_ns, 100);
}

#[test]
fn replay_sends_every_datagram_no_earlier_than_its_time_and_record_keeps_the_spacing() {
    let mut rx = TuioListener::bind(SocketAddr::from(([127, 0, 0, 1], 0)), &[]).unwrap();
    let to = rx.local_addr().unwrap();
    let trace: Vec<TraceRecord> = (0..5u8)
        .map(|i| TraceRecord {
            t_ns: u64::from(i) * 20_000_000,
            datagram: vec![i; 3],
        })
        .collect();
    let sent = trace.clone();
    let start = Instant::now();
    let sender = std::thread::spawn(move || replay(&sent, to).unwrap());
    let mut w = TraceWriter::new(Vec::new()).unwrap();
    let deadline = start + Duration::from_secs(10);
    let n = record(&mut rx, &mut w, Duration::from_millis(10), |n| {
        n == 5 || Instant::now() > deadline
    })
    .unwrap();
    let stats = sender.join().unwrap();
    assert_eq!((n, stats.sent), (5, 5));
    assert!(start.elapsed() >= Duration::from_millis(80), "sent early");
    let got = read_trace(IoCursor::new(w.finish().unwrap()), "t").unwrap();
    assert_eq!(
        got.iter().map(|r| r.datagram.clone()).collect::<Vec<_>>(),
        trace.iter().map(|r| r.datagram.clone()).collect::<Vec<_>>()
    );
    assert_eq!(got[0].t_ns, 0);
    // Arrival times are relative to the first and never earlier than sent.
    assert!(got[4].t_ns >= 60_000_000, "{got:?}");
}
