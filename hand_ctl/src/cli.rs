//! `dexctl hand …`: send one primitive to the running hand_ctl of a system
//! and wait for its outcome. Angles are centidegrees and thresholds
//! centinewtons, as in DIAL (docs/dial.md §7); masks are 16-bit joint masks
//! (`0x0666`). Exits non-zero when the primitive failed or was preempted.
//!
//! The outcome is looked up by request id in `hand/state`'s ring of recent
//! outcomes. A restart of hand_ctl while the request is pending (its epoch
//! changes) fails the command at once, naming the restart. When the command
//! gives up (`--timeout-s`, Ctrl-C, SIGTERM) it cancels the primitive — the
//! hand holds — and says so, unless `--detach` asks to leave it running.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use dex_runtime::client::PendingRequest;
use dex_runtime::ipc::Ipc;
use shm_layout::hand::{
    ContactKind, HandCommand, HandCommandKind, HandState, Outcome, RequestStatus,
};
use shm_layout::services;

/// `dexctl hand` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct HandArgs {
    /// The primitive.
    #[command(subcommand)]
    pub command: HandCmd,
    /// Print the outcome as JSON (before or after the primitive).
    #[arg(long, global = true)]
    pub json: bool,
    /// Give up waiting for the outcome after this long, s; the primitive is
    /// then cancelled (the hand holds) unless --detach.
    #[arg(long, global = true, default_value = "30", allow_negative_numbers = true, value_parser = dex_runtime::duration::seconds)]
    pub timeout_s: Duration,
    /// On the timeout (or Ctrl-C), leave the primitive running instead of
    /// cancelling it.
    #[arg(long, global = true)]
    pub detach: bool,
}

/// One primitive.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum HandCmd {
    /// Move every finger to a named pose of the pose library (GOTO MOVE, or a
    /// TRAJECTORY MOVE with --duration-s).
    Pose {
        /// Pose name (`open_hand`, `3_fing_preshape`, …).
        name: String,
        /// Trajectory duration, s (0: GOTO).
        #[arg(long, default_value = "0", allow_negative_numbers = true, value_parser = request_duration)]
        duration_s: f64,
    },
    /// GOTO MOVE of finger F to joint angles in centidegrees.
    Goto {
        finger: u8,
        #[arg(allow_negative_numbers = true)]
        j0: i32,
        #[arg(allow_negative_numbers = true)]
        j1: i32,
        #[arg(allow_negative_numbers = true)]
        j2: i32,
        #[arg(allow_negative_numbers = true)]
        j3: i32,
        /// Trajectory duration, s (0: GOTO, the target at once).
        #[arg(long, default_value = "0", allow_negative_numbers = true, value_parser = request_duration)]
        duration_s: f64,
    },
    /// GRASP WITH FORCE: close JMASK until every tendon pair of TMASK is over THRESHOLD (cN).
    Grasp {
        jmask: String,
        tmask: String,
        #[arg(allow_negative_numbers = true)]
        threshold: f64,
        /// Fail if the grasp has not completed after this long, s (0: the
        /// servo's limit, 10 s).
        #[arg(long, default_value = "0", allow_negative_numbers = true, value_parser = request_duration)]
        duration_s: f64,
    },
    /// GUARDED MOVE of finger F that stops on KIND contact (position, force, tactile).
    Guarded {
        kind: String,
        finger: u8,
        #[arg(allow_negative_numbers = true)]
        j0: i32,
        #[arg(allow_negative_numbers = true)]
        j1: i32,
        #[arg(allow_negative_numbers = true)]
        j2: i32,
        #[arg(allow_negative_numbers = true)]
        j3: i32,
        /// Duration of the move, s.
        #[arg(long, default_value = "2", allow_negative_numbers = true, value_parser = request_duration)]
        duration_s: f64,
        /// Contact threshold (mm for position, cN for force; default: the servo's).
        #[arg(long, allow_negative_numbers = true)]
        threshold: Option<f64>,
    },
    /// LIMP: the joints of MASK follow a push by hand, the others hold.
    Limp {
        mask: String,
        /// How long, s (0: until the next request).
        #[arg(long, default_value = "0", allow_negative_numbers = true, value_parser = request_duration)]
        duration_s: f64,
    },
    /// Hold the measured position (the nodes hold it themselves, CONTROL mode 2).
    Hold,
    /// Relax every finger (no servo torque).
    Relax,
    /// Clear the finger nodes' latched fault bits (CONTROL's clear-fault
    /// flag); fails naming the bits a node still reports.
    Clear,
}

/// A number as typed, short for huge ones (`1e300`).
fn num(x: f64) -> String {
    if x.is_finite() && x.abs() >= 1e6 {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// A request's `--duration-s`: seconds from 0 (what 0 means is the
/// primitive's) up to the servo's limit, as a number for the request.
fn request_duration(text: &str) -> Result<f64, dex_runtime::duration::DurationError> {
    dex_runtime::duration::Spec::SECONDS
        .or_zero()
        .at_most_s(crate::servo::MAX_DURATION_S)
        .parse(text)
        .map(|d| d.as_secs_f64())
}

/// `value` as a threshold in `unit`: a finite number over 0, at most `max`.
fn check_threshold(name: &str, value: f64, unit: &str, max: f64) -> anyhow::Result<()> {
    if !value.is_finite() || value <= 0.0 || value > max {
        bail!(
            "{name} {}: expected a number of {unit} over 0, at most {max}",
            num(value)
        );
    }
    Ok(())
}

/// A 16-bit mask in hex (`0x0666`) or decimal.
pub fn parse_mask(s: &str) -> anyhow::Result<u16> {
    let v = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(h) => u16::from_str_radix(h, 16),
        None => s.parse::<u16>(),
    };
    v.with_context(|| format!("mask {s:?}: expected a 16-bit number such as 0x0666"))
}

fn centideg(v: [i32; 4]) -> [f64; 4] {
    v.map(|c| (f64::from(c) / 100.0).to_radians())
}

/// The request a command line asks for (id 0; the caller sets it).
pub fn build(cmd: &HandCmd) -> anyhow::Result<HandCommand> {
    let c = build_unchecked(cmd)?;
    // The servo checks every request it receives the same way.
    crate::servo::check_request(&c).map_err(|why| anyhow::anyhow!("{why}"))?;
    Ok(c)
}

fn build_unchecked(cmd: &HandCmd) -> anyhow::Result<HandCommand> {
    Ok(match cmd {
        HandCmd::Pose { name, duration_s } => {
            let kind = if *duration_s > 0.0 {
                HandCommandKind::TrajectoryPose
            } else {
                HandCommandKind::GotoPose
            };
            let mut c = HandCommand::new(0, kind);
            c.pose.set(name);
            if c.pose.truncated() {
                bail!("pose name {name:?} is longer than {} bytes", 28);
            }
            c.duration_s = *duration_s;
            c
        }
        HandCmd::Goto {
            finger,
            j0,
            j1,
            j2,
            j3,
            duration_s,
        } => {
            if *finger > 3 {
                bail!("finger {finger}: fingers are 0 (thumb) to 3 (ring)");
            }
            let kind = if *duration_s > 0.0 {
                HandCommandKind::TrajectoryJoint
            } else {
                HandCommandKind::Goto
            };
            let mut c = HandCommand::new(0, kind);
            c.finger_mask = 1 << finger;
            c.target_rad[usize::from(*finger)] = centideg([*j0, *j1, *j2, *j3]);
            c.duration_s = *duration_s;
            c
        }
        HandCmd::Grasp {
            jmask,
            tmask,
            threshold,
            duration_s,
        } => {
            let max_cn = crate::servo::MAX_FORCE_THRESHOLD_N * 100.0;
            check_threshold("threshold", *threshold, "cN", max_cn)?;
            let mut c = HandCommand::new(0, HandCommandKind::Grasp);
            c.joint_mask = parse_mask(jmask)?;
            c.tendon_mask = parse_mask(tmask)?;
            c.force_threshold_n = threshold / 100.0;
            c.duration_s = *duration_s;
            c
        }
        HandCmd::Guarded {
            kind,
            finger,
            j0,
            j1,
            j2,
            j3,
            duration_s,
            threshold,
        } => {
            if *finger > 3 {
                bail!("finger {finger}: fingers are 0 (thumb) to 3 (ring)");
            }
            let contact = ContactKind::from_name(kind).with_context(|| {
                format!("contact kind {kind:?}: expected position, force or tactile")
            })?;
            if let Some(t) = threshold {
                match contact {
                    ContactKind::Position => check_threshold(
                        "--threshold",
                        *t,
                        "mm",
                        crate::servo::MAX_POSITION_THRESHOLD_M * 1000.0,
                    )?,
                    _ => check_threshold(
                        "--threshold",
                        *t,
                        "cN",
                        crate::servo::MAX_FORCE_THRESHOLD_N * 100.0,
                    )?,
                }
            }
            let mut c = HandCommand::new(0, HandCommandKind::Guarded);
            c.contact = contact.as_u8();
            c.finger_mask = 1 << finger;
            c.target_rad[usize::from(*finger)] = centideg([*j0, *j1, *j2, *j3]);
            c.duration_s = *duration_s;
            match (contact, threshold) {
                (_, None) => {}
                (ContactKind::Position, Some(mm)) => c.position_threshold_m = mm / 1000.0,
                (_, Some(cn)) => c.force_threshold_n = cn / 100.0,
            }
            c
        }
        HandCmd::Limp { mask, duration_s } => {
            let mut c = HandCommand::new(0, HandCommandKind::Limp);
            c.joint_mask = parse_mask(mask)?;
            c.duration_s = *duration_s;
            c
        }
        HandCmd::Hold => HandCommand::new(0, HandCommandKind::Hold),
        HandCmd::Relax => HandCommand::new(0, HandCommandKind::Relax),
        HandCmd::Clear => HandCommand::new(0, HandCommandKind::Clear),
    })
}

fn outcome_name(b: u8) -> &'static str {
    Outcome::try_from(b).map(|o| o.name()).unwrap_or("invalid")
}

fn kind_name(b: u8) -> &'static str {
    HandCommandKind::try_from(b)
        .map(|k| k.name())
        .unwrap_or("invalid")
}

/// The JSON form of a request's status.
pub fn status_json(s: &RequestStatus) -> serde_json::Value {
    serde_json::json!({
        "request_id": s.request_id,
        "kind": kind_name(s.kind),
        "outcome": outcome_name(s.outcome),
        "finger_outcome": s.finger_outcome.iter().map(|b| outcome_name(*b)).collect::<Vec<_>>(),
        "accepted_cycle": s.accepted_cycle,
        "ended_cycle": s.ended_cycle,
        "message": s.message.as_str(),
    })
}

/// Whether an outcome counts as success for the exit code.
pub fn succeeded(s: &RequestStatus) -> bool {
    matches!(
        Outcome::try_from(s.outcome),
        Ok(Outcome::Reached | Outcome::Contact | Outcome::Grasped | Outcome::Running)
    )
}

/// What a client does with a request it stops waiting for (on its timeout,
/// or on SIGINT/SIGTERM).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OnGiveUp {
    /// Cancel it: the hand holds its measured position.
    Cancel,
    /// Leave it running (`--detach`).
    Detach,
}

/// How long a cancelling `hold` is waited for.
const CANCEL_WAIT: Duration = Duration::from_secs(1);

fn new_request_id() -> u64 {
    shm_layout::RequestId::fresh()
}

/// Sends `cmd` (id set here) to the hand_ctl of `prefix` and waits for how
/// it ends; on the timeout the request is cancelled (the hand holds). See
/// [`send_and_wait_with`].
pub fn send_and_wait(
    prefix: &str,
    cmd: HandCommand,
    timeout: Duration,
) -> anyhow::Result<RequestStatus> {
    send_and_wait_with(prefix, cmd, timeout, OnGiveUp::Cancel)
}

/// Sends `cmd` (id set here) to the hand_ctl of `prefix` and waits for how
/// it ends: its id in the ring of recent outcomes of `hand/state`. Requests
/// without an end of their own (LIMP without a duration) return once
/// accepted, with outcome `running`.
///
/// Fails at once, naming the restart, when hand_ctl's epoch changes while
/// the request is pending (the request is lost), and when `hand/state` is
/// silent for [`dex_runtime::client::SILENT`]. On the timeout, or SIGINT/SIGTERM once a handler
/// is installed ([`dex_runtime::process::install_termination_handler`]), it
/// cancels the request with a `hold` unless `on_give_up` is
/// [`OnGiveUp::Detach`], and says which in the error.
pub fn send_and_wait_with(
    prefix: &str,
    mut cmd: HandCommand,
    timeout: Duration,
    on_give_up: OnGiveUp,
) -> anyhow::Result<RequestStatus> {
    let ipc = Ipc::open("dexctl", prefix)?;
    let publisher = ipc.publisher::<HandCommand>(&services::HAND_COMMAND)?;
    let subscriber = ipc.subscriber::<HandState>(&services::HAND_STATE)?;
    let t0 = Instant::now();
    let epoch = loop {
        if let Ok(Some(s)) = subscriber.receive() {
            break s.epoch;
        } else if t0.elapsed() > Duration::from_secs(3) {
            bail!("no hand/state on prefix {prefix:?}: is hand_ctl running (dexctl up)?");
        } else {
            std::thread::sleep(Duration::from_millis(5));
        }
    };
    cmd.request_id = new_request_id();
    let kind = HandCommandKind::try_from(cmd.kind).ok();
    let what = format!(
        "request {:#x} ({})",
        cmd.request_id,
        kind.map(|k| k.name()).unwrap_or("?")
    );
    let open_ended = kind == Some(HandCommandKind::Limp) && cmd.duration_s <= 0.0;
    let mut accepted = false;
    let mut last_send: Option<Instant> = None;
    let mut pending = PendingRequest::new(
        "hand_ctl",
        services::HAND_STATE.name,
        what,
        epoch,
        t0,
        timeout,
    );
    loop {
        if !accepted && last_send.is_none_or(|t| t.elapsed() > Duration::from_millis(200)) {
            cmd.sent_ns = shm_layout::monotonic_ns();
            publisher
                .send_copy(cmd)
                .map_err(|e| anyhow::anyhow!("publish on hand/command: {e:?}"))?;
            last_send = Some(Instant::now());
        }
        while let Ok(Some(s)) = subscriber.receive() {
            pending.state(s.epoch)?;
            if let Some(done) = s.recent.find(cmd.request_id) {
                return Ok(*done);
            }
            if s.active.request_id == cmd.request_id {
                accepted = true;
                if open_ended {
                    return Ok(s.active);
                }
            }
        }
        if let Some(why) = pending.check(Instant::now())? {
            let fate = match on_give_up {
                OnGiveUp::Detach => "left running (--detach)".to_string(),
                OnGiveUp::Cancel => cancel(&publisher, &subscriber, epoch),
            };
            bail!("{} {why}: {fate}", pending.what());
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Cancels what a client started: a `hold` (the hand holds its measured
/// position, which preempts the request), confirmed in `hand/state` within
/// [`CANCEL_WAIT`]. Returns what happened, for the user.
fn cancel(
    publisher: &iceoryx2::port::publisher::Publisher<dex_runtime::ipc::IpcService, HandCommand, ()>,
    subscriber: &iceoryx2::port::subscriber::Subscriber<
        dex_runtime::ipc::IpcService,
        HandState,
        (),
    >,
    epoch: u64,
) -> String {
    let mut hold = HandCommand::new(new_request_id(), HandCommandKind::Hold);
    let t0 = Instant::now();
    let mut last_send: Option<Instant> = None;
    while t0.elapsed() < CANCEL_WAIT {
        if last_send.is_none_or(|t| t.elapsed() > Duration::from_millis(200)) {
            hold.sent_ns = shm_layout::monotonic_ns();
            if let Err(e) = publisher.send_copy(hold) {
                return format!("cancelling it failed: publish hold on hand/command: {e:?}");
            }
            last_send = Some(Instant::now());
        }
        while let Ok(Some(s)) = subscriber.receive() {
            if s.epoch != epoch {
                return format!("hand_ctl restarted (epoch {:#x}) meanwhile", s.epoch);
            }
            if let Some(d) = s.recent.find(hold.request_id) {
                return if d.outcome == Outcome::Reached.as_u8() {
                    "cancelled it: the hand holds its position".to_string()
                } else {
                    format!(
                        "cancelling it failed: hold {}: {}",
                        outcome_name(d.outcome),
                        d.message
                    )
                };
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    format!(
        "sent a hold to cancel it, but hand_ctl did not confirm it within {:.1} s",
        CANCEL_WAIT.as_secs_f64()
    )
}

/// `dexctl hand …`.
pub fn run(args: &HandArgs, prefix: &str) -> anyhow::Result<ExitCode> {
    let cmd = build(&args.command)?;
    // Ctrl-C or SIGTERM ends the wait in order: the primitive is cancelled
    // (or left running with --detach) and the user told which.
    dex_runtime::process::install_termination_handler();
    let on_give_up = if args.detach {
        OnGiveUp::Detach
    } else {
        OnGiveUp::Cancel
    };
    let status = send_and_wait_with(prefix, cmd, args.timeout_s, on_give_up)?;
    if args.json {
        println!("{}", status_json(&status));
    } else {
        let mut line = format!(
            "{}: {}",
            kind_name(status.kind),
            outcome_name(status.outcome)
        );
        if !status.message.is_empty() {
            line.push_str(&format!(" ({})", status.message));
        }
        println!("{line}");
        if status.finger_outcome.iter().any(|b| *b != 0) {
            for (f, b) in status.finger_outcome.iter().enumerate() {
                if *b != 0 {
                    println!("  finger {f}: {}", outcome_name(*b));
                }
            }
        }
    }
    Ok(if succeeded(&status) {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, clap::Parser)]
    struct Cli {
        #[command(flatten)]
        hand: HandArgs,
    }

    #[test]
    fn json_and_timeout_go_before_or_after_the_primitive() {
        use clap::Parser as _;
        for argv in [
            &["hand", "--json", "--timeout-s", "5", "pose", "open_hand"][..],
            &["hand", "pose", "open_hand", "--json", "--timeout-s", "5"][..],
        ] {
            let c = Cli::try_parse_from(argv).unwrap_or_else(|e| panic!("{argv:?}: {e}"));
            assert!(c.hand.json, "{argv:?}");
            assert_eq!(c.hand.timeout_s, Duration::from_secs(5));
            assert!(
                matches!(c.hand.command, HandCmd::Pose { ref name, .. } if name == "open_hand")
            );
        }
    }

    #[test]
    fn command_lines_become_requests_in_si_units() {
        let c = build(&HandCmd::Goto {
            finger: 2,
            j0: 0,
            j1: 2000,
            j2: -1000,
            j3: 4500,
            duration_s: 0.0,
        })
        .expect("goto");
        assert_eq!(c.finger_mask, 0b0100);
        assert!((c.target_rad[2][1] - 20f64.to_radians()).abs() < 1e-12);
        assert!((c.target_rad[2][2] + 10f64.to_radians()).abs() < 1e-12);
        let c = build(&HandCmd::Grasp {
            jmask: "0x0666".into(),
            tmask: "0x0222".into(),
            threshold: 200.0,
            duration_s: 0.0,
        })
        .expect("grasp");
        assert_eq!((c.joint_mask, c.tendon_mask), (0x0666, 0x0222));
        assert!((c.force_threshold_n - 2.0).abs() < 1e-12);
        let c = build(&HandCmd::Guarded {
            kind: "tactile".into(),
            finger: 1,
            j0: 0,
            j1: 3000,
            j2: 3000,
            j3: 0,
            duration_s: 2.0,
            threshold: None,
        })
        .expect("guarded");
        assert_eq!(c.contact, ContactKind::Tactile.as_u8());
        assert!(
            build(&HandCmd::Guarded {
                kind: "smell".into(),
                finger: 1,
                j0: 0,
                j1: 0,
                j2: 0,
                j3: 0,
                duration_s: 1.0,
                threshold: None
            })
            .is_err()
        );
        assert!(parse_mask("0xZZ").is_err());
        assert_eq!(parse_mask("17").expect("dec"), 17);
    }

    fn parsed(argv: &[&str]) -> anyhow::Result<HandCommand> {
        use clap::Parser as _;
        let c = Cli::try_parse_from(argv).map_err(|e| anyhow::anyhow!("clap: {e}"))?;
        build(&c.hand.command)
    }

    #[test]
    fn nan_infinite_negative_and_absurd_numbers_are_refused_naming_the_option() {
        let guarded = ["hand", "guarded", "force", "1", "0", "3000", "3000", "0"];
        for (extra, names) in [
            (&["--threshold", "NaN"][..], "--threshold NaN"),
            (&["--threshold", "-1"][..], "--threshold -1"),
            (&["--threshold", "inf"][..], "--threshold inf"),
            (&["--threshold", "1e300"][..], "--threshold 1e300"),
        ] {
            let argv: Vec<&str> = guarded.iter().chain(extra).copied().collect();
            let e = parsed(&argv).expect_err(&format!("{argv:?} accepted"));
            let text = format!("{e:#}");
            assert!(text.starts_with(names), "{argv:?}: {text}");
        }
        // Durations are refused by the command line's one duration parser,
        // which names the flag and the value.
        let goto = ["hand", "goto", "1", "0", "0", "0", "0"];
        let grasp = ["hand", "grasp", "0x0040", "0x0020", "300"];
        for (argv, flag, value) in [
            (&guarded[..], "--duration-s", "NaN"),
            (&guarded[..], "--duration-s", "1e300"),
            (&guarded[..], "--duration-s", "-2"),
            (&grasp[..], "--duration-s", "inf"),
            (&["hand", "pose", "fist"][..], "--duration-s", "NaN"),
            (&["hand", "limp", "0x0020"][..], "--duration-s", "-1"),
            (&goto[..], "--duration-s", "601"),
            (&goto[..], "--timeout-s", "1e300"),
            (&goto[..], "--timeout-s", "NaN"),
            (&goto[..], "--timeout-s", "-1"),
            (&goto[..], "--timeout-s", "0"),
        ] {
            let argv: Vec<&str> = argv.iter().chain(&[flag, value]).copied().collect();
            let e = parsed(&argv).expect_err(&format!("{argv:?} accepted"));
            let text = format!("{e:#}");
            assert!(
                text.contains(&format!("invalid value '{value}' for '{flag} "))
                    && text.contains("expected a number of seconds"),
                "{argv:?}: {text}"
            );
        }
        for argv in [
            &["hand", "grasp", "0x0040", "0x0020", "NaN"][..],
            &["hand", "grasp", "0x0040", "0x0020", "-300"][..],
        ] {
            let e = parsed(argv).expect_err(&format!("{argv:?} accepted"));
            assert!(!format!("{e:#}").starts_with("clap"), "{argv:?}: {e:#}");
        }
        // Sensible numbers still pass.
        let argv: Vec<&str> = guarded
            .iter()
            .chain(&["--threshold", "150", "--duration-s", "2"])
            .copied()
            .collect();
        assert!(parsed(&argv).is_ok());
        assert_eq!(
            parsed(&["hand", "clear"]).expect("clear").kind,
            HandCommandKind::Clear.as_u8()
        );
    }
}
