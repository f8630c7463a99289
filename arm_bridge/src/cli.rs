//! `dexctl arm …`: one arm request from the command line. The request goes
//! out on `arm/command` with a fresh id; the command waits for `arm/state`
//! to report that id ended and prints the outcome (`--json` for a JSON
//! object). The exit status is non-zero when the request failed or no
//! answer came in time.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use shm_layout::arm::{ArmCommand, ArmCommandKind, ArmOutcome, ArmState, TouchSense};
use shm_layout::ipc::Ipc;
use shm_layout::{FixedText, monotonic_ns, services};

/// `dexctl arm` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct ArmArgs {
    /// What to do.
    #[command(subcommand)]
    pub cmd: ArmCmd,
    /// Print the outcome as JSON.
    #[arg(long, global = true)]
    pub json: bool,
    /// Longest wait for the request to end, s.
    #[arg(long, global = true, default_value_t = 120.0)]
    pub timeout_s: f64,
}

/// `dexctl arm` subcommands.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum ArmCmd {
    /// Print the wrist pose, joint angles and link state.
    Where,
    /// MOVE to a stored location.
    Move {
        /// Location name.
        location: String,
    },
    /// EXECUTE a stored program.
    Ex {
        /// Program name.
        program: String,
    },
    /// Send one raw VAL-II monitor line and print its output.
    Cmd {
        /// The line, e.g. "SPEED 30".
        line: String,
    },
    /// Move down until touch (tendon force by default, or tactile).
    Touch {
        /// Tendon mask (e.g. 0x0666) and threshold in N.
        #[arg(long, num_args = 2, value_names = ["MASK", "THRESHOLD_N"], conflicts_with = "tactile")]
        force: Option<Vec<String>>,
        /// Stop on a tactile pad contact instead.
        #[arg(long)]
        tactile: bool,
        /// Least pad area for a tactile touch, taxels.
        #[arg(long, default_value_t = 1)]
        area: u16,
        /// Descent speed, mm/s.
        #[arg(long, default_value_t = 10.0)]
        speed_mm_s: f64,
        /// Lowest wrist height, mm (default: 100 mm below the start).
        #[arg(long)]
        floor_mm: Option<f64>,
    },
    /// ABORT the running program or motion.
    Abort,
}

fn parse_mask(s: &str) -> anyhow::Result<u16> {
    let r = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(h) => u16::from_str_radix(h, 16),
        None => s.parse(),
    };
    r.with_context(|| format!("tendon mask: expected a 16-bit number like 0x0666, found {s:?}"))
}

fn request(args: &ArmArgs, id: u64) -> anyhow::Result<Option<ArmCommand>> {
    // (The kind is set below, per subcommand.)
    let mut c = ArmCommand::new(id, ArmCommandKind::Abort);
    let (kind, text) = match &args.cmd {
        ArmCmd::Where => return Ok(None),
        ArmCmd::Move { location } => (ArmCommandKind::MoveTo, location.as_str()),
        ArmCmd::Ex { program } => (ArmCommandKind::Execute, program.as_str()),
        ArmCmd::Cmd { line } => (ArmCommandKind::Monitor, line.as_str()),
        ArmCmd::Abort => (ArmCommandKind::Abort, ""),
        ArmCmd::Touch {
            force,
            tactile,
            area,
            speed_mm_s,
            floor_mm,
        } => {
            if *tactile {
                c.touch_sense = TouchSense::Tactile.as_u8();
                c.touch_area_taxels = *area;
            } else {
                c.touch_sense = TouchSense::Force.as_u8();
                if let Some(f) = force {
                    c.touch_tendon_mask = parse_mask(&f[0])?;
                    c.touch_threshold_n = f[1].parse().with_context(|| {
                        format!("threshold: expected newtons, found {:?}", f[1])
                    })?;
                }
            }
            c.touch_speed_m_s = speed_mm_s / 1000.0;
            c.touch_floor_m = floor_mm.map_or(0.0, |z| z / 1000.0);
            (ArmCommandKind::MoveUntilTouch, "")
        }
    };
    if text.len() > FixedText::<92>::CAPACITY {
        bail!(
            "{text:?} is longer than the {} bytes a request carries",
            FixedText::<92>::CAPACITY
        );
    }
    c.kind = kind.as_u8();
    c.text = FixedText::new(text);
    Ok(Some(c))
}

fn state_json(s: &ArmState) -> serde_json::Value {
    let num = |v: f64| {
        if v.is_finite() {
            serde_json::json!(v)
        } else {
            serde_json::Value::Null
        }
    };
    serde_json::json!({
        "request_id": s.last_request_id,
        "outcome": ArmOutcome::try_from(s.outcome).map_or("?", |o| o.name()),
        "message": s.message.as_str(),
        "wrist_mm": s.wrist_m.map(|v| num(v * 1000.0)),
        "wrist_oat_deg": s.wrist_oat_rad.map(|v| num(v.to_degrees())),
        "joints_deg": s.joint_rad.map(|v| num(v.to_degrees())),
        "moving": s.moving != 0,
        "program_running": s.program_running != 0,
        "program": s.program.as_str(),
        "link_ok": s.link_ok != 0,
        "alter_mode": s.alter_mode != 0,
        "touch_height_mm": num(s.touch_height_m * 1000.0),
        "speed_percent": num(s.speed_percent),
    })
}

fn print_where(s: &ArmState) {
    let w = s.wrist_m.map(|v| v * 1000.0);
    let o = s.wrist_oat_rad.map(f64::to_degrees);
    let j = s.joint_rad.map(f64::to_degrees);
    println!(
        "wrist  X {:9.2}  Y {:9.2}  Z {:9.2} mm   O {:8.2}  A {:8.2}  T {:8.2} deg",
        w[0], w[1], w[2], o[0], o[1], o[2]
    );
    println!(
        "joints {:8.2} {:8.2} {:8.2} {:8.2} {:8.2} {:8.2} deg",
        j[0], j[1], j[2], j[3], j[4], j[5]
    );
    println!(
        "{} · link {} · speed {:.0}%{}",
        if s.moving != 0 { "moving" } else { "idle" },
        if s.link_ok != 0 { "ok" } else { "DOWN" },
        s.speed_percent,
        if s.alter_mode != 0 {
            " · real-time path mode"
        } else {
            ""
        }
    );
}

/// Runs `dexctl arm …` against system `prefix`.
pub fn run(args: &ArmArgs, prefix: &str) -> anyhow::Result<ExitCode> {
    let ipc = Ipc::open("dexctl", prefix).context("open shared memory")?;
    let states = ipc.subscriber::<ArmState>(&services::ARM_STATE)?;
    let deadline = Instant::now() + Duration::from_secs_f64(args.timeout_s.max(0.1));
    let id = (monotonic_ns() << 8) ^ u64::from(std::process::id());
    let Some(cmd) = request(args, id)? else {
        // `where`: the newest state.
        let t = Instant::now() + Duration::from_secs(2).min(deadline - Instant::now());
        loop {
            let mut last = None;
            while let Ok(Some(s)) = states.receive() {
                last = Some(*s);
            }
            if let Some(s) = last {
                if args.json {
                    println!("{}", state_json(&s));
                } else {
                    print_where(&s);
                }
                return Ok(if s.link_ok != 0 {
                    ExitCode::SUCCESS
                } else {
                    ExitCode::FAILURE
                });
            }
            if Instant::now() > t {
                bail!("no arm/state in 2 s: is arm_bridge running with prefix {prefix:?}?");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    let publisher = ipc.publisher::<ArmCommand>(&services::ARM_COMMAND)?;
    // Give the bridge's subscriber a moment to see the new publisher.
    std::thread::sleep(Duration::from_millis(50));
    publisher
        .send_copy(cmd)
        .map_err(|e| anyhow::anyhow!("send arm/command: {e:?}"))?;
    loop {
        while let Ok(Some(s)) = states.receive() {
            let outcome = ArmOutcome::try_from(s.outcome).unwrap_or(ArmOutcome::None);
            if s.last_request_id != id || outcome == ArmOutcome::Running {
                continue;
            }
            if args.json {
                println!("{}", state_json(&s));
            } else {
                println!("arm: {}: {}", outcome.name(), s.message.as_str());
                if outcome == ArmOutcome::Touched {
                    println!("touch height: {:.1} mm", s.touch_height_m * 1000.0);
                }
            }
            return Ok(match outcome {
                ArmOutcome::Done | ArmOutcome::Touched => ExitCode::SUCCESS,
                _ => ExitCode::FAILURE,
            });
        }
        if Instant::now() > deadline {
            bail!(
                "no outcome for request {id} within {:.0} s: is arm_bridge running with prefix {prefix:?}?",
                args.timeout_s
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}
