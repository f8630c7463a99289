//! The `shm` path: a sample published through the project's IPC layer
//! (`dex_runtime::ipc`, layout-checked services) and received by another
//! process, against the same payload on services made with iceoryx2 alone,
//! pings of the two kinds interleaved in one run so both see the same
//! machine. The other process is this binary again (`dexctl latency
//! --shm-echo`), which stamps each ping as it receives it and sends the
//! stamp back; the figure is receipt − publication, one way.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use dex_runtime::ipc::{Ipc, IpcService, config_for};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shm_layout::latency::LatencyPing;
use shm_layout::{monotonic_ns, services};

use super::figure::{Figure, RunClock};

const RAW_PING: &str = "latency/raw_ping";
const RAW_PONG: &str = "latency/raw_pong";
/// `seq` of the echo process's "ready" pong.
const READY: u64 = u64::MAX;
/// `seq` of the ping that ends the echo process.
const QUIT: u64 = u64::MAX - 1;

/// The four ports of one side, on the project layer and on raw iceoryx2.
struct Ports {
    ping_pub: Publisher<IpcService, LatencyPing, ()>,
    pong_sub: Subscriber<IpcService, LatencyPing, ()>,
    raw_ping_pub: Publisher<IpcService, LatencyPing, ()>,
    raw_pong_sub: Subscriber<IpcService, LatencyPing, ()>,
}

/// The raw iceoryx2 publisher and subscriber on `pub_name` / `sub_name`:
/// a node of its own, iceoryx2's defaults (only the prefix, so its files
/// are the system's and cleaned with it).
#[allow(clippy::type_complexity)]
fn raw_ports(
    prefix: &str,
    node_name: &str,
    pub_name: &str,
    sub_name: &str,
) -> anyhow::Result<(
    Node<IpcService>,
    Publisher<IpcService, LatencyPing, ()>,
    Subscriber<IpcService, LatencyPing, ()>,
)> {
    let config = config_for(prefix)?;
    let node = NodeBuilder::new()
        .name(&NodeName::new(node_name).map_err(|e| anyhow::anyhow!("{e:?}"))?)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<IpcService>()
        .map_err(|e| anyhow::anyhow!("raw iceoryx2 node: {e:?}"))?;
    let service = |name: &str| -> anyhow::Result<_> {
        node.service_builder(&ServiceName::new(name).map_err(|e| anyhow::anyhow!("{e:?}"))?)
            .publish_subscribe::<LatencyPing>()
            .open_or_create()
            .map_err(|e| anyhow::anyhow!("raw iceoryx2 service {name}: {e:?}"))
    };
    let publisher = service(pub_name)?
        .publisher_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("raw iceoryx2 publisher {pub_name}: {e:?}"))?;
    let subscriber = service(sub_name)?
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("raw iceoryx2 subscriber {sub_name}: {e:?}"))?;
    Ok((node, publisher, subscriber))
}

fn ping(run_id: u64, seq: u64) -> LatencyPing {
    LatencyPing {
        run_id,
        seq,
        sent_ns: monotonic_ns(),
        rx_ns: 0,
        payload: [0; 32],
    }
}

/// The echo process (`dexctl latency --shm-echo RUN_ID`): answers every ping
/// of run `run_id` with its receipt time until the quit ping, or 60 s idle.
pub fn echo(prefix: &str, run_id: u64) -> anyhow::Result<()> {
    let ipc = Ipc::open("dexctl_latency_echo", prefix)?;
    let ping_sub = ipc.subscriber::<LatencyPing>(&services::LATENCY_PING)?;
    let pong_pub = ipc.publisher::<LatencyPing>(&services::LATENCY_PONG)?;
    let (_node, raw_pong_pub, raw_ping_sub) =
        raw_ports(prefix, "dexctl_latency_raw_echo", RAW_PONG, RAW_PING)?;
    let mut last = Instant::now();
    let mut last_ready = Instant::now() - Duration::from_secs(1);
    let mut started = false;
    while last.elapsed() < Duration::from_secs(60) {
        let mut got = false;
        for (sub, publisher) in [(&ping_sub, &pong_pub), (&raw_ping_sub, &raw_pong_pub)] {
            while let Ok(Some(s)) = sub.receive() {
                let rx_ns = monotonic_ns();
                let p = *s;
                if p.run_id != run_id {
                    continue;
                }
                if p.seq == QUIT {
                    return Ok(());
                }
                started = true;
                let _ = publisher.send_copy(LatencyPing { rx_ns, ..p });
                got = true;
                last = Instant::now();
            }
        }
        if !started && last_ready.elapsed() > Duration::from_millis(20) {
            for publisher in [&pong_pub, &raw_pong_pub] {
                let _ = publisher.send_copy(ping(run_id, READY));
            }
            last_ready = Instant::now();
        }
        if !got {
            std::thread::yield_now();
        }
    }
    Ok(())
}

fn spawn_echo(prefix: &str, run_id: u64) -> anyhow::Result<Child> {
    let exe = std::env::current_exe().context("find this binary to start its echo process")?;
    Command::new(exe)
        .args([
            "--prefix",
            prefix,
            "latency",
            "--shm-echo",
            &run_id.to_string(),
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .spawn()
        .context("start the echo process (dexctl latency --shm-echo)")
}

/// Waits for the next pong of `seq` on `sub` until `deadline`.
fn await_pong(
    sub: &Subscriber<IpcService, LatencyPing, ()>,
    run_id: u64,
    seq: u64,
    deadline: Instant,
) -> Option<LatencyPing> {
    loop {
        while let Ok(Some(s)) = sub.receive() {
            if s.run_id == run_id && s.seq == seq {
                return Some(*s);
            }
        }
        if Instant::now() > deadline {
            return None;
        }
        std::thread::yield_now();
    }
}

/// Measures `count` pings of each kind; returns (project layer, raw iceoryx2).
pub fn measure(
    prefix: &str,
    count: u64,
    clock: &RunClock,
    tick: &dyn Fn(),
) -> anyhow::Result<(Figure, Figure)> {
    let run_id = (u64::from(std::process::id()) << 32) ^ monotonic_ns();
    let ipc = Ipc::open("dexctl_latency", prefix)?;
    let (_node, raw_ping_pub, raw_pong_sub) =
        raw_ports(prefix, "dexctl_latency_raw", RAW_PING, RAW_PONG)?;
    let ports = Ports {
        ping_pub: ipc.publisher::<LatencyPing>(&services::LATENCY_PING)?,
        pong_sub: ipc.subscriber::<LatencyPing>(&services::LATENCY_PONG)?,
        raw_ping_pub,
        raw_pong_sub,
    };
    let mut child = spawn_echo(prefix, run_id)?;
    let result = run_pings(&ports, run_id, count, clock, tick);
    for publisher in [&ports.ping_pub, &ports.raw_ping_pub] {
        let _ = publisher.send_copy(ping(run_id, QUIT));
    }
    let deadline = Instant::now() + Duration::from_secs(2);
    while Instant::now() < deadline && matches!(child.try_wait(), Ok(None)) {
        std::thread::sleep(Duration::from_millis(5));
    }
    if matches!(child.try_wait(), Ok(None)) {
        let _ = child.kill();
        let _ = child.wait();
    }
    result
}

fn run_pings(
    p: &Ports,
    run_id: u64,
    count: u64,
    clock: &RunClock,
    tick: &dyn Fn(),
) -> anyhow::Result<(Figure, Figure)> {
    let ready = Instant::now() + Duration::from_secs(5);
    if await_pong(&p.pong_sub, run_id, READY, ready).is_none()
        || await_pong(&p.raw_pong_sub, run_id, READY, ready).is_none()
    {
        anyhow::bail!("the echo process (dexctl latency --shm-echo) did not answer within 5 s");
    }
    let mut layer = Figure::new(
        "shm",
        "publish through dex_runtime::ipc → receipt in another process",
    );
    let mut raw = Figure::new(
        "shm-raw",
        "publish through raw iceoryx2 → receipt in another process",
    );
    for seq in 0..2 * count {
        let (publisher, sub, fig) = if seq % 2 == 0 {
            (&p.ping_pub, &p.pong_sub, &mut layer)
        } else {
            (&p.raw_ping_pub, &p.raw_pong_sub, &mut raw)
        };
        let sent = ping(run_id, seq);
        publisher
            .send_copy(sent)
            .map_err(|e| anyhow::anyhow!("publish a ping: {e:?}"))?;
        match await_pong(
            sub,
            run_id,
            seq,
            Instant::now() + Duration::from_millis(100),
        ) {
            Some(pong) => fig.record(
                pong.rx_ns.saturating_sub(sent.sent_ns),
                clock.at(sent.sent_ns),
            ),
            None => fig.lost += 1,
        }
        if seq % 2 == 1 {
            tick();
        }
    }
    Ok((layer, raw))
}
