//! The servo loop's timing: runs the real hard loop (shared-memory ports,
//! cannelloni UDP on loopback, four responding nodes in another thread) at
//! 250 Hz and at the highest rate the bus carries, with fingertip
//! trajectories of all four fingers running (IK every cycle), and reports
//! the achieved rate, the period error p50/p99/max, the execution time per
//! cycle and the bus load the rate implies.
//!
//! `cargo bench -p hand_ctl --bench loop_rate` (add `-- --seconds 20` for
//! longer runs, `--spin-us N` to change the poll before each period,
//! `--no-cpu-time` to leave out the CPU-time measurement).
//!
//! Execution is reported twice: in wall time (what the loop's work spans,
//! including any time the thread or its virtual CPU was not running) and in
//! the thread's CPU time (the work itself: the kernel's thread clock stops
//! while the host runs something else, as steal time). The CPU-time
//! measurement costs four clock reads per cycle, which the wall figure
//! includes.

use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use hand_ctl::bus::CanBus;
use hand_ctl::bus::udp::CannelloniUdp;
use hand_ctl::poses::PoseLibrary;
use hand_ctl::process::{LoopConfig, Ports, ServoLoop};
use hand_ctl::protocol::{self, Message};
use hand_ctl::servo::{Servo, ServoConfig};
use hand_ctl::timing::{bus_load, max_rate_hz};
use shm_layout::hand::{HandCommand, HandCommandKind};

fn port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .unwrap_or(0)
}

/// Four nodes that follow their commands at once and answer each SYNC with one datagram.
fn nodes(mut bus: CannelloniUdp, stop: Arc<AtomicBool>) {
    let mut q = [[0.0, 0.3, 0.5, 0.3]; 4];
    let mut out = Vec::with_capacity(12);
    while !stop.load(Ordering::Relaxed) {
        let Ok(Some(f)) = bus.recv_timeout(Duration::from_millis(5)) else {
            continue;
        };
        match protocol::decode(&f) {
            Ok(Message::Sync { .. }) => {
                out.clear();
                for finger in 0..4u8 {
                    let fi = usize::from(finger);
                    out.push(
                        protocol::encode(&Message::JointState {
                            finger,
                            angle_rad: q[fi],
                        })
                        .frame,
                    );
                    out.push(
                        protocol::encode(&Message::FlexorForce {
                            finger,
                            force_n: [5.0; 4],
                        })
                        .frame,
                    );
                    out.push(
                        protocol::encode(&Message::ExtensorForce {
                            finger,
                            force_n: [5.0; 4],
                        })
                        .frame,
                    );
                }
                let _ = bus.send_batch(&out);
            }
            Ok(Message::PositionCmd { finger, target_rad }) => q[usize::from(finger)] = target_rad,
            _ => {}
        }
    }
}

/// The platform's own stalls: the calling (SCHED_FIFO) thread spins on the
/// clock for `seconds` and counts the gaps it sees, as cyclictest would. No
/// loop can start on time more often than this allows.
fn platform_stalls(seconds: f64) {
    let t0 = Instant::now();
    let mut last = t0;
    let (mut over100, mut over1000, mut max) = (0u64, 0u64, Duration::ZERO);
    let mut chunk = t0;
    while t0.elapsed().as_secs_f64() < seconds {
        // Spin in 200 ms stretches: a FIFO thread spinning for 950 ms of a
        // second is throttled by the kernel, which is not the platform's doing.
        if chunk.elapsed() > Duration::from_millis(200) {
            std::thread::sleep(Duration::from_millis(50));
            chunk = Instant::now();
            last = chunk;
        }
        let t = Instant::now();
        let gap = t - last;
        if gap > Duration::from_micros(100) {
            over100 += 1;
        }
        if gap > Duration::from_millis(1) {
            over1000 += 1;
        }
        max = max.max(gap);
        last = t;
    }
    println!(
        "platform: a SCHED_FIFO thread spinning on the clock for {seconds} s was stalled > 100 µs {:.0} times/s, > 1 ms {:.1} times/s, longest {:.0} µs",
        over100 as f64 / (seconds * 0.8),
        over1000 as f64 / (seconds * 0.8),
        max.as_secs_f64() * 1e6
    );
}

fn run_at(rate_hz: f64, seconds: f64, spin_us: Option<u64>, cpu_time: bool) {
    let prefix = format!("bench{}x{}", std::process::id(), rate_hz as u32);
    let ipc = dex_runtime::ipc::Ipc::open("hand_ctl", &prefix).expect("ipc");
    let ports = Ports::open(&ipc).expect("ports");
    // The heartbeat and e-stop watch the runner would lend the loop.
    let mut cx = dex_runtime::runner::RunContext::new(&ipc, "hand_ctl", true).expect("context");
    let (a, b) = (port(), port());
    let host = CannelloniUdp::open(
        "bench-host",
        format!("127.0.0.1:{a}").parse().expect("addr"),
        format!("127.0.0.1:{b}").parse().expect("addr"),
    )
    .expect("host bus");
    let node = CannelloniUdp::open(
        "bench-nodes",
        format!("127.0.0.1:{b}").parse().expect("addr"),
        format!("127.0.0.1:{a}").parse().expect("addr"),
    )
    .expect("node bus");
    let stop = Arc::new(AtomicBool::new(false));
    let t = {
        let stop = stop.clone();
        std::thread::spawn(move || nodes(node, stop))
    };
    let robot =
        kinematics::Robot::from_urdf_file(&kinematics::Robot::default_model_path()).expect("robot");
    let poses = PoseLibrary::load_for(&PoseLibrary::default_path(), &robot).expect("poses");
    let tips: Vec<[f64; 3]> = (0..4)
        .map(|f| {
            let p = robot.fingertip_in_palm(f, &[0.1, 0.6, 0.8, 0.5]);
            [p.x, p.y, p.z]
        })
        .collect();
    let home: Vec<[f64; 3]> = (0..4)
        .map(|f| {
            let p = robot.fingertip_in_palm(f, &[0.0, 0.3, 0.5, 0.3]);
            [p.x, p.y, p.z]
        })
        .collect();
    let cfg = ServoConfig {
        rate_hz,
        ..ServoConfig::default()
    };
    let mut lp = ServoLoop::start(
        host,
        ports,
        {
            let mut c = LoopConfig::at(rate_hz);
            if let Some(us) = spin_us {
                c.spin_ns = us * 1000;
            }
            c.cpu_time = cpu_time;
            c
        },
        Duration::from_secs(2),
        |q| Servo::new(cfg, robot, poses, q),
    )
    .expect("start");
    let commands = ipc
        .publisher::<HandCommand>(&shm_layout::services::HAND_COMMAND)
        .expect("publisher");
    let warm = (rate_hz * 0.5) as u64;
    for _ in 0..warm {
        lp.cycle(&mut cx, shm_layout::monotonic_ns())
            .expect("cycle");
    }
    lp.reset_stats();
    let start_count = lp.stats().count();
    let t0 = Instant::now();
    let mut id = 1;
    let mut next_cmd = Instant::now();
    let idle = std::env::var_os("BENCH_IDLE").is_some();
    while t0.elapsed().as_secs_f64() < seconds {
        if !idle && Instant::now() >= next_cmd {
            let mut c = HandCommand::new(id, HandCommandKind::TrajectoryTip);
            c.finger_mask = 0xF;
            let target = if id % 2 == 1 { &tips } else { &home };
            c.tip_m.copy_from_slice(&target[..4]);
            c.duration_s = 0.9;
            let _ = commands.send_copy(c);
            id += 1;
            next_cmd += Duration::from_secs(1);
        }
        lp.cycle(&mut cx, shm_layout::monotonic_ns())
            .expect("cycle");
    }
    let elapsed = t0.elapsed().as_secs_f64();
    let cycles = lp.stats().count() - start_count;
    stop.store(true, Ordering::Relaxed);
    let _ = t.join();
    let s = lp.stats();
    let us = |ns: u64| ns as f64 / 1000.0;
    println!(
        "{:>7.1} Hz target | {:>7.2} Hz achieved | period error p50 {:>6.1} µs p99 {:>6.1} µs max {:>7.1} µs | exec p50 {:>5.1} µs p99 {:>5.1} µs max {:>6.1} µs | exec CPU time p50 {:>5.1} µs p99 {:>5.1} µs max {:>6.1} µs | housekeeping p99 {:>5.1} µs max {:>6.1} µs | bus writes p50 {:>5.1} µs p99 {:>5.1} µs | exec+writes p50 {:>5.1} µs p99 {:>5.1} µs | SYNC→state round trip p50 {:>5.1} µs p99 {:>6.1} µs | bus load {:>5.1}% | {} cycles, {} overruns, {} IK misses, {} full IK solves",
        rate_hz,
        cycles as f64 / elapsed,
        us(s.period_err_quantile_ns(0.5)),
        us(s.period_err_quantile_ns(0.99)),
        us(s.period_err_max_ns()),
        us(s.exec_quantile_ns(0.5)),
        us(s.exec_quantile_ns(0.99)),
        us(s.exec_max_ns()),
        us(s.exec_cpu_quantile_ns(0.5)),
        us(s.exec_cpu_quantile_ns(0.99)),
        us(s.exec_cpu_max_ns()),
        us(s.housekeeping_quantile_ns(0.99)),
        us(s.housekeeping_max_ns()),
        us(s.write_quantile_ns(0.5)),
        us(s.write_quantile_ns(0.99)),
        us(s.busy_quantile_ns(0.5)),
        us(s.busy_quantile_ns(0.99)),
        us(s.round_trip_quantile_ns(0.5)),
        us(s.round_trip_quantile_ns(0.99)),
        100.0 * bus_load(rate_hz, 1e6),
        cycles,
        s.figures().overruns,
        lp.servo().ik_misses,
        lp.servo().ik_full_solves,
    );
}

fn main() {
    let mut seconds: f64 = 10.0;
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--seconds") {
        seconds = args
            .get(i + 1)
            .and_then(|s| s.parse().ok())
            .unwrap_or(seconds);
    }
    // `cargo test --benches` runs benches with no --bench flag: keep that short.
    if !args.iter().any(|a| a == "--bench") {
        seconds = 0.5;
    }
    let (_realtime, warning) = hand_ctl::rt::make_realtime(80);
    match warning {
        None => println!("real-time: memory locked, SCHED_FIFO 80, CPU wake-up latency 0"),
        Some(w) => println!("real-time: {w}"),
    }
    let max = max_rate_hz(1e6).floor();
    println!(
        "hand_ctl servo loop, cannelloni UDP on loopback, fingertip trajectories on all four fingers, {seconds} s per rate"
    );
    let spin_us = args
        .iter()
        .position(|a| a == "--spin-us")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok());
    platform_stalls((seconds / 5.0).clamp(0.1, 2.0));
    let cpu_time = !args.iter().any(|a| a == "--no-cpu-time");
    run_at(250.0, seconds, spin_us, cpu_time);
    run_at(max, seconds, spin_us, cpu_time);
}
