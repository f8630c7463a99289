//! End-to-end latency of tactile_ctl: a paced board on a PTY's master (in
//! this process, speaking the link protocol with tactile_ctl's own codec;
//! hw_emu's board is exercised by the process tests, and depending on hw_emu
//! here would tie this crate's benches to every emulator's build), the real
//! tactile_ctl binary on its slave side, and a subscriber on `tactile/scan`
//! here. For each rate it reports, over every published scan:
//! - host: `publish_ns − host_rx_ns`, from the scan's last byte arriving to
//!   its sample being published (decode + chain + publish; target p99 < 1 ms);
//! - board→host: `host_rx_ns − board_time_us`, from the board taking the scan
//!   to its last byte arriving (encode + PTY + wake-up). The board's clock
//!   is the host's monotonic clock, so the two can be subtracted.
//!
//! `cargo bench -p tactile_ctl --bench latency` (add `-- --seconds N` to
//! measure longer than 5 s per rate).

use std::io::{Read, Write};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use dex_runtime::ipc::Ipc;
use serialport::{SerialPort, TTYPort};
use shm_layout::tactile::TactileScan;
use shm_layout::{monotonic_ns, services};
use tactile_ctl::protocol::{
    BoardMsg, Decoder, Encoder, HostMsg, PAD_TAXELS, PADS, RawPads, fault,
};

/// A fingertip on a block edge, with offsets and noise: the chain has work.
fn pads(seq: u32) -> RawPads {
    let mut p = [[0u16; PAD_TAXELS]; PADS];
    let mut seed = seq.wrapping_mul(2_654_435_761);
    for (f, pad) in p.iter_mut().enumerate() {
        for (i, v) in pad.iter_mut().enumerate() {
            let (r, c) = ((i / 16) as f32, (i % 16) as f32);
            seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12345);
            let noise = ((seed >> 16) % 8) as f32;
            let press = if f == 0 {
                (1200.0 - 750.0 * (c - r * 0.6 - 3.0).abs()).max(0.0)
            } else {
                0.0
            };
            *v = (noise + press) as u16;
        }
    }
    p
}

/// The board: answers Tare and Start with a status each, then sends a scan
/// every period until `stop`.
fn board(mut port: TTYPort, rate: u16, stop: &AtomicBool) -> anyhow::Result<()> {
    let mut enc = Encoder::new();
    let mut dec = Decoder::<HostMsg>::new();
    let mut buf = [0u8; 256];
    let period = Duration::from_secs_f64(1.0 / f64::from(rate));
    let mut running = false;
    let mut seq = 0u32;
    let mut next = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        let wait = if running {
            next.saturating_duration_since(Instant::now())
        } else {
            Duration::from_millis(10)
        };
        port.set_timeout(wait.max(Duration::from_micros(1)))?;
        if let Ok(n) = port.read(&mut buf) {
            let mut input = &buf[..n];
            while let Some(cmd) = dec.next(&mut input) {
                if matches!(cmd, HostMsg::Start { .. }) && !running {
                    running = true;
                    next = Instant::now();
                }
                let status = BoardMsg::Status {
                    seq,
                    rate_hz: rate,
                    overruns: 0,
                    fault: fault::NONE,
                };
                port.write_all(enc.encode(&status)?)?;
            }
        }
        if running && Instant::now() >= next {
            seq += 1;
            let msg = BoardMsg::Scan {
                seq,
                board_time_us: monotonic_ns() / 1000,
                pads: pads(seq),
            };
            port.set_timeout(Duration::from_millis(100))?;
            port.write_all(enc.encode(&msg)?)?;
            next += period;
        }
    }
    Ok(())
}

fn percentile(sorted: &[u64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i] as f64 / 1000.0
}

fn report(name: &str, mut v: Vec<u64>) {
    v.sort_unstable();
    println!(
        "  {name:<12} n {:>6}  p50 {:>8.1} µs  p90 {:>8.1} µs  p99 {:>8.1} µs  max {:>8.1} µs",
        v.len(),
        percentile(&v, 0.5),
        percentile(&v, 0.9),
        percentile(&v, 0.99),
        percentile(&v, 1.0)
    );
}

fn measure(rate: u16, seconds: f64) -> anyhow::Result<()> {
    let prefix = format!("benchlat{}r{rate}", std::process::id());
    let (master, slave) = serialport::TTYPort::pair()?;
    // Not inherited by tactile_ctl (posix_openpt gives no O_CLOEXEC).
    // SAFETY: F_SETFD on a descriptor we own changes only its flags.
    unsafe {
        nix::libc::fcntl(
            std::os::fd::AsRawFd::as_raw_fd(&master),
            nix::libc::F_SETFD,
            nix::libc::FD_CLOEXEC,
        )
    };
    let path = slave
        .name()
        .ok_or_else(|| anyhow::anyhow!("PTY without a name"))?;
    drop(slave);
    let stop = Arc::new(AtomicBool::new(false));
    let board = {
        let stop = stop.clone();
        std::thread::spawn(move || board(master, rate, &stop))
    };
    let mut child = Command::new(env!("CARGO_BIN_EXE_tactile_ctl"))
        .args([
            "--port",
            &path,
            "--rate",
            &rate.to_string(),
            "--prefix",
            &prefix,
        ])
        .stdin(Stdio::null())
        .spawn()?;
    let ipc = Ipc::open("tactile_bench", &prefix)?;
    let sub = ipc.subscriber::<TactileScan>(&services::TACTILE_SCAN)?;
    // Wait for the first scan, then let it settle for a moment.
    let start = Instant::now();
    let mut first = None;
    while first.is_none() && start.elapsed() < Duration::from_secs(20) {
        if let Ok(Some(s)) = sub.receive() {
            first = Some(s.seq);
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    anyhow::ensure!(first.is_some(), "no scan from tactile_ctl at {rate} Hz");
    std::thread::sleep(Duration::from_millis(300));
    while let Ok(Some(_)) = sub.receive() {}
    let (mut host, mut link) = (Vec::new(), Vec::new());
    let mut dropped = 0;
    let (mut first_seq, mut last_seq) = (None, 0);
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs_f64(seconds) {
        while let Ok(Some(s)) = sub.receive() {
            host.push(s.publish_ns.saturating_sub(s.host_rx_ns));
            link.push(s.host_rx_ns.saturating_sub(s.board_time_us * 1000));
            dropped = s.frames_dropped;
            first_seq.get_or_insert(s.seq);
            last_seq = s.seq;
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    let span = last_seq.wrapping_sub(first_seq.unwrap_or(last_seq)) + 1;
    println!(
        "tactile_ctl at {rate} Hz: {} scans received of {span} sent, {dropped} frames dropped by the decoder",
        host.len()
    );
    report("host", host);
    report("board→host", link);
    let _ = nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(child.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    );
    let _ = child.wait();
    stop.store(true, Ordering::Relaxed);
    let _ = board.join();
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    // `cargo bench` passes --bench; `cargo test --all-targets` does not, and
    // a ten-second measurement is no test.
    if !args.iter().any(|a| a == "--bench") {
        return Ok(());
    }
    let seconds = args
        .iter()
        .position(|a| a == "--seconds")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(5.0);
    for rate in [100, 1000] {
        measure(rate, seconds)?;
    }
    Ok(())
}
