//! `dexctl arm …`: one arm request from the command line. The request goes
//! out on `arm/command` with a fresh id; the command waits for `arm/state`
//! to report that id ended and prints the outcome (`--json` for a JSON
//! object). The exit status is non-zero when the request failed or no
//! answer came in time.
//!
//! The outcome is looked up by request id in `arm/state`'s ring of recent
//! outcomes, so an ABORT that ends the request (and itself) at once hides
//! neither. A restart of arm_bridge while the request is pending (its epoch
//! changes) fails the command at once, naming the restart. When the command
//! gives up (`--timeout-s`, Ctrl-C, SIGTERM) it sends ABORT and says so,
//! unless `--detach` asks to leave the request running.
//!
//! Input is checked before anything is sent: lines and names for the
//! controller must be printable ASCII (a CR or LF would smuggle in a second
//! command), move-until-touch values finite and within their ranges. `cmd`
//! prints the command's whole output (from `arm/reply`), not the start of
//! it that `arm/state`'s message holds.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use dex_runtime::client::PendingRequest;
use dex_runtime::ipc::Ipc;
use shm_layout::arm::{ArmCommand, ArmCommandKind, ArmOutcome, ArmReply, ArmState, TouchSense};
use shm_layout::{FixedText, services};

/// `dexctl arm` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct ArmArgs {
    /// What to do.
    #[command(subcommand)]
    pub cmd: ArmCmd,
    /// Print the outcome as JSON.
    #[arg(long, global = true)]
    pub json: bool,
    /// Longest wait for the request to end, s; the request is then
    /// cancelled (ABORT) unless --detach.
    #[arg(long, global = true, default_value = "120", allow_negative_numbers = true, value_parser = dex_runtime::duration::seconds)]
    pub timeout_s: Duration,
    /// On the timeout (or Ctrl-C), leave the request running instead of
    /// cancelling it with ABORT.
    #[arg(long, global = true)]
    pub detach: bool,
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
        #[arg(long, num_args = 2, value_names = ["MASK", "THRESHOLD_N"], conflicts_with = "tactile", allow_negative_numbers = true)]
        force: Option<Vec<String>>,
        /// Stop on a tactile pad contact instead.
        #[arg(long)]
        tactile: bool,
        /// Least pad area for a tactile touch, taxels.
        #[arg(long, default_value_t = 1)]
        area: u16,
        /// Descent speed, mm/s.
        #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
        speed_mm_s: f64,
        /// Lowest wrist height, mm (default: 100 mm below the start).
        #[arg(long, allow_negative_numbers = true)]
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
            if let Err(e) = crate::touch::TouchSpec::from_command(&c) {
                let flag = if e.starts_with("touch threshold") {
                    "--force MASK THRESHOLD_N"
                } else if e.starts_with("touch speed") {
                    "--speed-mm-s"
                } else if e.starts_with("touch floor") {
                    "--floor-mm"
                } else if e.starts_with("touch area") {
                    "--area"
                } else {
                    "arm touch"
                };
                bail!("{flag}: {e}; nothing was sent");
            }
            (ArmCommandKind::MoveUntilTouch, "")
        }
    };
    let what = match kind {
        ArmCommandKind::MoveTo => "location",
        ArmCommandKind::Execute => "program",
        _ => "monitor line",
    };
    crate::protocol::check_line_text(what, text).map_err(|e| anyhow::anyhow!(e))?;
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
        "message_cut": s.message.truncated(),
    })
}

/// The full output of raw command `id` from `arm/reply`, if it came: the
/// bridge publishes it just before the outcome, so it is waiting already.
fn collect_reply(
    replies: &iceoryx2::port::subscriber::Subscriber<dex_runtime::ipc::IpcService, ArmReply, ()>,
    id: u64,
) -> Option<String> {
    let mut parts: Vec<Option<String>> = Vec::new();
    let deadline = Instant::now() + Duration::from_millis(300);
    loop {
        while let Ok(Some(r)) = replies.receive() {
            if r.request_id != id || r.parts == 0 {
                continue;
            }
            parts.resize(usize::from(r.parts), None);
            if let Some(p) = parts.get_mut(usize::from(r.part)) {
                *p = Some(r.text.as_str().to_string());
            }
        }
        if !parts.is_empty() && parts.iter().all(Option::is_some) {
            return Some(parts.into_iter().flatten().collect());
        }
        if Instant::now() > deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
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

/// Prints a request's outcome: for `cmd`, the controller's whole output.
fn print_outcome(args: &ArmArgs, s: &ArmState, outcome: ArmOutcome, output: Option<&str>) {
    if args.json {
        let mut j = state_json(s);
        if let Some(o) = output {
            j["output"] = serde_json::json!(o.lines().collect::<Vec<_>>());
        }
        println!("{j}");
        return;
    }
    match output {
        Some(o) => {
            println!("arm: {}", outcome.name());
            for l in o.lines() {
                println!("{l}");
            }
        }
        None => {
            let cut = if s.message.truncated() {
                " […cut]"
            } else {
                ""
            };
            println!("arm: {}: {}{cut}", outcome.name(), s.message.as_str());
        }
    }
    if outcome == ArmOutcome::Touched {
        println!("touch height: {:.1} mm", s.touch_height_m * 1000.0);
    }
}

/// Runs `dexctl arm …` against system `prefix`.
pub fn run(args: &ArmArgs, prefix: &str) -> anyhow::Result<ExitCode> {
    let ipc = Ipc::open("dexctl", prefix).context("open shared memory")?;
    let states = ipc.subscriber::<ArmState>(&services::ARM_STATE)?;
    let started = Instant::now();
    let timeout = args.timeout_s;
    let deadline = started + timeout;
    let id = shm_layout::RequestId::fresh();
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
    // Subscribed before the request goes out: a raw command's output.
    let replies = ipc.subscriber::<ArmReply>(&services::ARM_REPLY)?;
    let publisher = ipc.publisher::<ArmCommand>(&services::ARM_COMMAND)?;
    // The bridge's instance: a new one while the request is pending lost it.
    let epoch = first_state(&states, prefix)?.epoch;
    // Ctrl-C or SIGTERM ends the wait in order: the request is cancelled
    // (or left running with --detach) and the user told which.
    dex_runtime::process::install_termination_handler();
    // Give the bridge's subscriber a moment to see the new publisher.
    std::thread::sleep(Duration::from_millis(50));
    publisher.send_copy(cmd).context("send arm/command")?;
    let kind = ArmCommandKind::try_from(cmd.kind).map_or("?", |k| k.name());
    let what = format!("request {id} ({kind})");
    let mut pending = PendingRequest::new(
        "arm_bridge",
        services::ARM_STATE.name,
        what,
        epoch,
        started,
        timeout,
    );
    loop {
        while let Ok(Some(s)) = states.receive() {
            pending.state(s.epoch)?;
            let Some(done) = s.recent.find(id) else {
                continue;
            };
            // The state as of this request's outcome.
            let mut s = *s;
            s.last_request_id = done.request_id;
            s.outcome = done.outcome;
            s.message = done.message;
            s.touch_height_m = done.touch_height_m;
            let outcome = ArmOutcome::try_from(s.outcome).unwrap_or(ArmOutcome::None);
            let output = (matches!(args.cmd, ArmCmd::Cmd { .. }) && outcome == ArmOutcome::Done)
                .then(|| collect_reply(&replies, id))
                .flatten();
            print_outcome(args, &s, outcome, output.as_deref());
            return Ok(match outcome {
                ArmOutcome::Done | ArmOutcome::Touched => ExitCode::SUCCESS,
                _ => ExitCode::FAILURE,
            });
        }
        if let Some(why) = pending.check(Instant::now())? {
            let fate = if cmd.kind == ArmCommandKind::Abort.as_u8() {
                "nothing to cancel".to_string()
            } else if args.detach {
                "left running (--detach)".to_string()
            } else {
                cancel(&publisher, &states, epoch)
            };
            bail!("{} {why}: {fate}", pending.what());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// How long a cancelling ABORT is waited for (leaving path mode takes up to 0.5 s).
const CANCEL_WAIT: Duration = Duration::from_secs(2);

/// The first `arm/state`, within 2 s.
fn first_state(
    states: &iceoryx2::port::subscriber::Subscriber<dex_runtime::ipc::IpcService, ArmState, ()>,
    prefix: &str,
) -> anyhow::Result<ArmState> {
    let t0 = Instant::now();
    loop {
        if let Ok(Some(s)) = states.receive() {
            return Ok(*s);
        }
        if t0.elapsed() > Duration::from_secs(2) {
            bail!("no arm/state in 2 s: is arm_bridge running with prefix {prefix:?}?");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Cancels what the client started with an ABORT, confirmed in `arm/state`
/// within [`CANCEL_WAIT`]. Returns what happened, for the user.
fn cancel(
    publisher: &iceoryx2::port::publisher::Publisher<dex_runtime::ipc::IpcService, ArmCommand, ()>,
    states: &iceoryx2::port::subscriber::Subscriber<dex_runtime::ipc::IpcService, ArmState, ()>,
    epoch: u64,
) -> String {
    let id = shm_layout::RequestId::fresh();
    if let Err(e) = publisher.send_copy(ArmCommand::new(id, ArmCommandKind::Abort)) {
        return format!("cancelling it failed: send ABORT on arm/command: {e}");
    }
    let t0 = Instant::now();
    while t0.elapsed() < CANCEL_WAIT {
        while let Ok(Some(s)) = states.receive() {
            if s.epoch != epoch {
                return format!("arm_bridge restarted (epoch {:#x}) meanwhile", s.epoch);
            }
            if let Some(d) = s.recent.find(id) {
                return if d.outcome == ArmOutcome::Done.as_u8() {
                    format!("cancelled it: ABORT sent, the arm stopped ({})", d.message)
                } else {
                    format!("cancelling it failed: ABORT: {}", d.message)
                };
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    format!(
        "sent ABORT to cancel it, but arm_bridge did not confirm it within {:.1} s",
        CANCEL_WAIT.as_secs_f64()
    )
}
