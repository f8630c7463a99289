//! The tactile link under abuse, end to end: a scripted board on a PTY's
//! master answers tactile_ctl's Tare and Start, then streams scans with
//! damage injected — flipped bytes, truncated frames, random bytes between
//! frames, frames written in small pieces — and the real tactile_ctl binary
//! on the slave side publishes every scan except the damaged ones, counting
//! what it dropped.

use std::io::{Read, Write};

use std::time::{Duration, Instant};

use dex_runtime::ipc::Ipc;
use dex_tests::{PrefixGuard, Proc, unique_prefix, wait_until};
use nix::sys::signal::Signal;
use serialport::{SerialPort, TTYPort};
use shm_layout::services;
use shm_layout::tactile::TactileScan;
use tactile_ctl::protocol::{BoardMsg, Decoder, Encoder, HostMsg, PAD_TAXELS, PADS, fault};

fn scan(enc: &mut Encoder, seq: u32) -> Vec<u8> {
    let mut pads = [[0u16; PAD_TAXELS]; PADS];
    for (f, pad) in pads.iter_mut().enumerate() {
        for (i, v) in pad.iter_mut().enumerate() {
            *v = ((i * 7 + f * 13 + seq as usize) % 20) as u16;
        }
    }
    let msg = BoardMsg::Scan {
        seq,
        board_time_us: u64::from(seq) * 5000,
        pads,
    };
    enc.encode(&msg).expect("encode").to_vec()
}

fn status(enc: &mut Encoder, seq: u32) -> Vec<u8> {
    let msg = BoardMsg::Status {
        seq,
        rate_hz: 200,
        overruns: 0,
        fault: fault::NONE,
    };
    enc.encode(&msg).expect("encode").to_vec()
}

#[test]
fn garbage_on_the_link_loses_only_the_damaged_scans() {
    let prefix = unique_prefix("tactgarbage");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("temp dir");
    let (mut master, slave) = TTYPort::pair().expect("pty pair");
    let path = slave.name().expect("slave name");
    // Kept open (never read): the PTY is not hung up when tactile_ctl
    // exits, so what it wrote last can still be read here.
    let _slave = slave;
    let mut ctl = Proc::spawn(
        "tactile_ctl",
        &["--port", &path, "--rate", "200"],
        &prefix,
        dir.path(),
    );
    let ipc = Ipc::open("tactile_test", &prefix).expect("ipc");
    let sub = ipc
        .subscriber::<TactileScan>(&services::TACTILE_SCAN)
        .expect("subscriber");

    // Wait for Tare then Start, and acknowledge both.
    let mut enc = Encoder::new();
    let mut commands = Decoder::<HostMsg>::new();
    let mut got = Vec::new();
    master
        .set_timeout(Duration::from_millis(50))
        .expect("timeout");
    let mut buf = [0u8; 256];
    assert!(
        wait_until(Duration::from_secs(10), || {
            if let Ok(n) = master.read(&mut buf) {
                let mut input = &buf[..n];
                while let Some(m) = commands.next(&mut input) {
                    got.push(m);
                }
            }
            got.len() >= 2
        }),
        "no commands from tactile_ctl: {got:?}\n{}",
        ctl.stderr()
    );
    assert_eq!(got[..2], [HostMsg::Tare, HostMsg::Start { rate_hz: 200 }]);
    master
        .write_all(&[status(&mut enc, 0), status(&mut enc, 0)].concat())
        .expect("write");

    // Clean scans for the baseline (200 Hz / 10 = 16), then damage.
    let mut corrupted = Vec::new();
    let mut seen = Vec::new();
    let drain = |seen: &mut Vec<u32>| {
        while let Ok(Some(s)) = sub.receive() {
            seen.push(s.seq);
        }
    };
    let total = 200u32;
    for seq in 1..=total {
        let mut frame = scan(&mut enc, seq);
        if seq > 30 {
            match seq % 6 {
                1 => {
                    let at = frame.len() / 2;
                    frame[at] = frame[at].wrapping_add(1).max(1);
                    corrupted.push(seq);
                }
                3 => {
                    frame.truncate(frame.len() / 3);
                    corrupted.push(seq);
                }
                4 => frame
                    .splice(0..0, (1..=50u8).map(|i| i.wrapping_mul(97) | 1))
                    .for_each(drop),
                5 => frame.splice(0..0, [0u8, 0, 0x42, 0x13, 0]).for_each(drop),
                _ => {}
            }
        }
        // Written in small pieces, so frames split across reads.
        for piece in frame.chunks(700) {
            master.write_all(piece).expect("write");
        }
        let next = Instant::now() + Duration::from_millis(5);
        while Instant::now() < next {
            drain(&mut seen);
            std::thread::sleep(Duration::from_micros(500));
        }
    }
    assert!(wait_until(Duration::from_secs(5), || {
        drain(&mut seen);
        seen.last() == Some(&total)
    }));
    let first = *seen.first().expect("scans published");
    assert!(
        first <= 30,
        "baseline took too long: first published {first}"
    );
    let expected: Vec<u32> = (first..=total).filter(|s| !corrupted.contains(s)).collect();
    assert_eq!(seen, expected, "lost or extra scans");

    ctl.signal(Signal::SIGTERM);
    let status = ctl
        .wait_exit(Duration::from_secs(10))
        .expect("tactile_ctl exits");
    assert!(status.success(), "{}", ctl.stderr());
    // It says Stop on the way out.
    let mut last = None;
    while let Ok(n) = master.read(&mut buf) {
        let mut input = &buf[..n];
        while let Some(m) = commands.next(&mut input) {
            last = Some(m);
        }
    }
    assert_eq!(last, Some(HostMsg::Stop));
}
