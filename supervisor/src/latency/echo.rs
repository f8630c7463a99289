//! `dexctl echo SERVICE`: prints the samples of any publish-subscribe
//! service of the set, like `ros2 topic echo`: one JSON object per line with
//! `--json`, indented text otherwise.

use std::fmt::Debug;
use std::time::{Duration, Instant};

use dex_runtime::ipc::Ipc;
use iceoryx2::prelude::ZeroCopySend;
use serde::Serialize;
use shm_layout::services::{self, PubSub};
use shm_layout::{arm, dial, emu, hand, health, tactile, teleop};

/// Options of `dexctl echo`.
#[derive(Debug, Clone)]
pub struct EchoOpts {
    pub service: String,
    pub json: bool,
    pub count: Option<u64>,
    /// Give up when no sample arrives for this long (None: wait forever).
    pub timeout: Option<Duration>,
}

/// Runs `dexctl echo`.
pub fn echo(prefix: &str, opts: &EchoOpts) -> anyhow::Result<()> {
    let Some(spec) = services::by_name(&opts.service) else {
        let names: Vec<_> = services::ALL_PUBSUB.iter().map(|s| s.name).collect();
        anyhow::bail!(
            "unknown service {:?}; the services are: {}",
            opts.service,
            names.join(", ")
        );
    };
    let ipc = Ipc::open("dexctl_echo", prefix)?;
    match spec.name {
        "hand/state" => run::<hand::HandState>(&ipc, &spec, opts),
        "hand/command" => run::<hand::HandCommand>(&ipc, &spec, opts),
        "tactile/scan" => run::<tactile::TactileScan>(&ipc, &spec, opts),
        "arm/state" => run::<arm::ArmState>(&ipc, &spec, opts),
        "arm/command" => run::<arm::ArmCommand>(&ipc, &spec, opts),
        "arm/reply" => run::<arm::ArmReply>(&ipc, &spec, opts),
        "system/health" => run::<health::Health>(&ipc, &spec, opts),
        "system/estop" => run::<health::EStop>(&ipc, &spec, opts),
        "emu/world" => run::<emu::WorldState>(&ipc, &spec, opts),
        "emu/control" => run::<emu::EmuControl>(&ipc, &spec, opts),
        "emu/probe" => run::<emu::EmuProbe>(&ipc, &spec, opts),
        "teleop/state" => run::<teleop::TeleopState>(&ipc, &spec, opts),
        "dial/timeline" => run::<dial::DialTimeline>(&ipc, &spec, opts),
        other => {
            anyhow::bail!("service {other:?} has no printer (a bug: services::ALL_PUBSUB grew)")
        }
    }
}

fn run<T: Debug + ZeroCopySend + Serialize + 'static>(
    ipc: &Ipc,
    spec: &PubSub,
    opts: &EchoOpts,
) -> anyhow::Result<()> {
    dex_runtime::process::install_termination_handler();
    let sub = ipc.subscriber::<T>(spec)?;
    let mut n = 0u64;
    let mut last = Instant::now();
    while !dex_runtime::process::terminate_requested() {
        match sub.receive() {
            Ok(Some(sample)) => {
                let v = serde_json::to_value(&*sample)?;
                if opts.json {
                    println!("{}", serde_json::to_string(&v)?);
                } else {
                    println!("--- {} #{n}", spec.name);
                    print_text(&v, 0);
                }
                n += 1;
                last = Instant::now();
                if opts.count.is_some_and(|c| n >= c) {
                    return Ok(());
                }
            }
            Ok(None) => {
                if let Some(t) = opts.timeout
                    && last.elapsed() > t
                {
                    anyhow::bail!("no sample on {} for {:.1} s", spec.name, t.as_secs_f64());
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            Err(e) => anyhow::bail!("receive on {}: {e:?}", spec.name),
        }
    }
    Ok(())
}

/// YAML-like text: nested objects indented, short arrays on one line.
fn print_text(v: &serde_json::Value, depth: usize) {
    use serde_json::Value;
    let pad = "  ".repeat(depth);
    if let Value::Object(map) = v {
        for (k, x) in map {
            match x {
                Value::Object(_) => {
                    println!("{pad}{k}:");
                    print_text(x, depth + 1);
                }
                Value::Array(items) if items.iter().any(|i| i.is_object()) => {
                    println!("{pad}{k}:");
                    for (i, item) in items.iter().enumerate() {
                        println!("{pad}  - [{i}]");
                        print_text(item, depth + 2);
                    }
                }
                _ => println!("{pad}{k}: {}", compact(x)),
            }
        }
    } else {
        println!("{pad}{}", compact(v));
    }
}

fn compact(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Number(n) => match n.as_f64() {
            Some(f) if n.is_f64() => format!("{}", (f * 1e6).round() / 1e6),
            _ => n.to_string(),
        },
        serde_json::Value::Array(items) => {
            format!(
                "[{}]",
                items.iter().map(compact).collect::<Vec<_>>().join(", ")
            )
        }
        other => other.to_string(),
    }
}
