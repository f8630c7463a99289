//! Timing of the VAL-II link at 9600 baud, measured (never asserted): the
//! emulated PUMA controller on one end of a PTY pair, the bridge's VAL-II
//! client on the other, in one process.
//!
//! - `WHERE` round trip (command sent → prompt back);
//! - command-to-motion-start latency (`DO MOVE` sent → the first change
//!   of the emulated joints);
//! - real-time path mode: the interval between status packets at the host
//!   (nominal 28 ms) and the share of cycles the controller counted as
//!   answered in time.
//!
//! `cargo run --release -p hw_emu --example puma_timing [-- BAUD]`

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use arm_bridge::alter::AlterSession;
use arm_bridge::link::SerialLink;
use arm_bridge::val2::Val2;
use hw_emu::puma::{ArmWorld, PumaConfig};
use serialport::TTYPort;

#[derive(Debug, Default)]
struct Recorder {
    q: [f64; 6],
    changed: Option<Instant>,
}

impl ArmWorld for Recorder {
    fn set_arm_joints(&mut self, q: &[f64; 6]) {
        if *q != self.q && self.changed.is_none() {
            self.changed = Some(Instant::now());
        }
        self.q = *q;
    }
}

fn stats(name: &str, mut v: Vec<f64>, unit: &str) {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        println!("{name}: no samples");
        return;
    }
    let pct = |p: f64| v[((n - 1) as f64 * p).round() as usize];
    let mean = v.iter().sum::<f64>() / n as f64;
    println!(
        "{name}: n = {n}, mean {mean:.2} {unit}, p50 {:.2}, p99 {:.2}, min {:.2}, max {:.2}",
        pct(0.5),
        pct(0.99),
        v[0],
        v[n - 1]
    );
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let baud: u32 = std::env::args().nth(1).map_or(Ok(9600), |s| s.parse())?;
    let root = kinematics::project_root();
    let (master, slave) = TTYPort::pair()?;
    let world = Arc::new(Mutex::new(Recorder::default()));
    let stop = Arc::new(AtomicBool::new(false));
    let config = PumaConfig {
        baud,
        val2: vec![root.join("models/val2")],
        ..PumaConfig::default()
    };
    let emu = {
        let (w, s) = (world.clone(), stop.clone());
        std::thread::spawn(move || hw_emu::puma::serve(master, w, &config, &s))
    };
    let mut v = Val2::new(SerialLink::from_port(slave), baud);
    v.sync(Duration::from_secs(2))?;
    println!(
        "VAL-II link at {baud} baud (8N1, {:.3} ms per byte)",
        10_000.0 / f64::from(baud)
    );

    let mut rtt = Vec::new();
    for _ in 0..50 {
        let t = Instant::now();
        v.where_now()?;
        rtt.push(t.elapsed().as_secs_f64() * 1000.0);
    }
    stats("WHERE round trip", rtt, "ms");

    let mut start = Vec::new();
    for i in 0..10 {
        let loc = if i % 2 == 0 {
            "block_grasp"
        } else {
            "final_arm_pos"
        };
        world.lock().map_err(|_| "world lock")?.changed = None;
        let line = format!("DO MOVE {loc}");
        let t = Instant::now();
        v.start(&line, Duration::from_secs(30))?;
        let mut first = None;
        loop {
            if first.is_none() {
                first = world.lock().map_err(|_| "world lock")?.changed;
            }
            if v.poll(Duration::from_millis(1))?.is_some() {
                break;
            }
        }
        if let Some(f) = first {
            start.push(f.duration_since(t).as_secs_f64() * 1000.0);
        }
    }
    stats(
        "command-to-motion-start (DO MOVE sent -> joints change)",
        start,
        "ms",
    );

    let mut session = AlterSession::start(&mut v, Duration::from_secs(1))?;
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(10) {
        session.poll(&mut v, Duration::from_millis(1))?;
    }
    let intervals: Vec<f64> = session
        .intervals_us
        .iter()
        .map(|&u| f64::from(u) / 1000.0)
        .collect();
    let jitter: Vec<f64> = intervals.iter().map(|i| (i - 28.0).abs()).collect();
    let answered = session.answered;
    stats("path mode status interval", intervals, "ms");
    stats("path mode cycle jitter |interval - 28 ms|", jitter, "ms");
    println!("path mode: {answered} status packets answered in 10 s");
    session.leave(&mut v, Duration::from_secs(1))?;
    stop.store(true, Ordering::SeqCst);
    emu.join().map_err(|_| "emulator thread")??;
    Ok(())
}
