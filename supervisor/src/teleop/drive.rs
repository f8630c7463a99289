//! The teleoperation mapper's way to the devices: the whole-body IK's
//! 22-joint target (`q[0..6]` the arm, `q[6 + 4f + j]` finger f joint j,
//! rad) goes out as a `hand/command` `stream` request per step for the
//! fingers and as `arm/command` stream increments for the arm, and the
//! joints the devices actually reached come back from `hand/state` and
//! `arm/state` ([`Drive::actual`]), so the mapper can make the hand's
//! targets track what the arm reached.
//!
//! The arm is not driven by joints: arm_bridge's real-time path mode takes
//! one pose increment (x, y, z in m; VAL O, A, T in rad) per 28 ms path
//! cycle, added by the controller to the location it holds. Each IK step
//! starts from the measured arm, so what it asks of the arm is a rate: the
//! [`ArmFollower`] adds up the flange motion (`arm_bridge::puma560`
//! forward kinematics) of the IK steps of the last path cycle and
//! [`Drive::arm_follow`] sends [`DriveConfig::arm_follow`] of it as the
//! next increment, bounded per cycle ([`DriveConfig::arm_max_step_m`],
//! [`DriveConfig::arm_max_turn_rad`]) — the same increment however many
//! steps the mapper took in the cycle. The share is below one because the
//! pose the IK starts from lags the increments already on their way (the
//! status packet of a cycle, `arm/state`'s period, the mapper's own): the
//! fingers make up at once for what the arm has not done yet, and the arm
//! catches up over the next cycles without overshooting. A fixed place to
//! go (the last configuration checked collision-free, during a collision
//! hold) is [`Drive::arm`]: [`DriveConfig::arm_gain`] of the way from the
//! pose `arm/state` reports per cycle. Newest wins at the bridge, and a
//! cycle without an increment gets none: a mapper that stops stops the
//! arm.
//!
//! The hand's stream holds where the fingers are when it is not refreshed
//! for 30 ms (hand_ctl's `--stream-stale-ms`, three periods of the 100 Hz
//! mapper). Nothing that moves is sent while the e-stop latch is set
//! (read from `system/estop` as every process does); [`Drive::hold`] stops
//! both streams, and every request that could not be published is counted.

use std::time::Duration;

use arm_bridge::puma560;
use dex_runtime::ipc::{Ipc, IpcService};
use dex_runtime::process::EStopWatch;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use kinematics::{ARM_JOINTS, CONVENTIONAL_DOF, JOINTS_PER_FINGER};
use nalgebra::UnitQuaternion;
use shm_layout::arm::{ArmCommand, ArmCommandKind, ArmOutcome, ArmState};
use shm_layout::hand::{FingerJoints, HandCommand, HandCommandKind, HandState};
use shm_layout::{FINGERS, FingerMask, RequestId, monotonic_ns, services};

/// The IK's joint vector: arm then fingers, rad.
pub type WholeBodyQ = [f64; CONVENTIONAL_DOF];

/// A device state older than this is not taken as what the device does.
pub const STATE_STALE: Duration = Duration::from_millis(200);

/// How long [`Drive::open`] waits for the first `hand/state` and `arm/state`.
pub const OPEN_TIMEOUT: Duration = Duration::from_millis(1500);

/// Tuning of the arm's increments.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveConfig {
    /// Fraction of the remaining way to a fixed arm target sent per path
    /// cycle ([`Drive::arm`]), (0..1].
    pub arm_gain: f64,
    /// Fraction of the IK's arm motion over the last path cycle sent as
    /// the next cycle's increment ([`Drive::arm_follow`]), (0..1].
    pub arm_follow: f64,
    /// Longest wrist translation of one increment, m (arm_bridge refuses
    /// more than 10 mm).
    pub arm_max_step_m: f64,
    /// Largest tool turn of one increment, rad (arm_bridge refuses more than 2°).
    pub arm_max_turn_rad: f64,
}

impl Default for DriveConfig {
    /// 0.3 of the way: stable with up to about three cycles of lag; the
    /// IK's arm motion followed at ARM_FOLLOW; 4 mm (0.14 m/s) and 1°
    /// (36°/s) per cycle, within the bridge's bounds.
    fn default() -> Self {
        Self {
            arm_gain: 0.3,
            arm_follow: ARM_FOLLOW,
            arm_max_step_m: 0.004,
            arm_max_turn_rad: 1f64.to_radians(),
        }
    }
}

/// The default [`DriveConfig::arm_follow`]: what the per-step rule before
/// it gave at one step per 10 ms (0.3 of a 10 ms step per 28 ms cycle).
/// More rings: at 0.25 the arm overshoots what the fingers already did,
/// and the gathering slide and the pick and place failed (collision holds,
/// the block 15-197 mm off).
pub const ARM_FOLLOW: f64 = 0.107;

/// Why the drive did not send what it was asked to.
#[derive(Debug, thiserror::Error)]
pub enum DriveError {
    /// The e-stop latch is set: nothing that moves goes out.
    #[error("e-stop latched: no motion sent (clear it with `dexctl estop clear` once safe)")]
    EStopLatched,
    /// A device state is missing or too old to act on.
    #[error("no fresh {service} (is {process} running?): {age}")]
    NoState {
        /// The process that publishes it.
        process: &'static str,
        /// The service.
        service: &'static str,
        /// How old the newest one is, or that none came.
        age: String,
    },
    /// The arm is not in the real-time path mode.
    #[error("the arm is not streaming (arm/state shows no path mode): call arm_start first")]
    ArmNotStreaming,
    /// A target value is NaN or infinite.
    #[error("{what} target is not finite: {values:?}")]
    NotFinite {
        /// Which target.
        what: &'static str,
        /// The values given.
        values: Vec<f64>,
    },
    /// Publishing a request failed (counted in [`Drive::publish_failures`]).
    #[error("publish on {service}: {source}")]
    Publish {
        /// The service.
        service: &'static str,
        /// What iceoryx2 said.
        source: iceoryx2::port::SendError,
    },
}

/// The joints the devices reached, as their newest states show them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actual {
    /// Measured joints in the IK's order, rad (NaN where no state came).
    pub q: WholeBodyQ,
    /// Age of the arm's joints (`arm/state`), `None` before the first.
    pub arm_age: Option<Duration>,
    /// Age of the fingers' joints (`hand/state`), `None` before the first.
    pub hand_age: Option<Duration>,
    /// Whether `arm/state` shows the real-time path mode.
    pub arm_streaming: bool,
    /// Whether the e-stop latch is set.
    pub estop: bool,
}

/// What [`Drive::hold`] sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HoldReport {
    /// The `hold` request id for the hand (`None`: not sent — the e-stop
    /// already holds it, or publishing failed).
    pub hand: Option<u64>,
    /// The `stream_stop` request id for the arm (`None`: no stream was
    /// started, or the e-stop already left the path mode).
    pub arm: Option<u64>,
    /// Whether the e-stop latch was set.
    pub estop: bool,
}

/// The arm's pose: flange position (m) and VAL O, A, T (rad), base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmPose {
    /// Position, m.
    pub pos_m: [f64; 3],
    /// O, A, T, rad.
    pub oat_rad: [f64; 3],
}

impl ArmPose {
    /// The flange pose of arm joints `q` (rad).
    pub fn of_joints(q: &[f64; ARM_JOINTS]) -> Self {
        let p = puma560::forward(q);
        let t = p.translation.vector;
        Self {
            pos_m: [t.x, t.y, t.z],
            oat_rad: puma560::rotation_to_oat(&p.rotation),
        }
    }

    fn rotation(&self) -> UnitQuaternion<f64> {
        puma560::oat_to_rotation(self.oat_rad)
    }
}

/// `x + 2πk` nearest `near`.
fn nearest_angle(x: f64, near: f64) -> f64 {
    near + puma560::wrap(x - near)
}

/// O, A, T of rotation `r` (rad), A in [0, π] as the controller reports
/// it, O and T the representatives mod 2π nearest `near`; at A = 0 or π,
/// where only O + T or O − T is defined, the change is split evenly
/// between O and T.
///
/// A stays in [0, π] (the triple (O + π, −A, T + π) is never used): the
/// controller adds increments to the triple it holds but reports the
/// normalized one, and the two agree only while A stays in that range —
/// past it, the reported A would move against the increments.
fn oat_near(r: &UnitQuaternion<f64>, near: [f64; 3]) -> [f64; 3] {
    let [o, a, t] = puma560::rotation_to_oat(r);
    if a.sin().abs() < 1e-9 {
        // rotation_to_oat gives O = 0: the defined sum or difference is ±T.
        let sign = if a.cos() > 0.0 { 1.0 } else { -1.0 };
        let d = puma560::wrap(sign * t - (near[0] + sign * near[2]));
        return [near[0] + d / 2.0, a, near[2] + sign * d / 2.0];
    }
    [nearest_angle(o, near[0]), a, nearest_angle(t, near[2])]
}

/// Largest change of one of O, A, T the drive sends in a cycle, rad (the
/// correction packet carries ±32.7°; arm_bridge refuses more than 30°).
const MAX_ANGLE_STEP_RAD: f64 = 25.0 * std::f64::consts::PI / 180.0;

/// The whole way from `actual` to `target` as one increment (x, y, z m;
/// O, A, T rad): the translation, and in orientation the straight step in
/// O, A, T (as the controller integrates them) to the target's triple
/// nearest the actual one. Not bounded: [`bounded`] makes it one cycle's.
fn whole_way(actual: &ArmPose, target: &ArmPose) -> [f64; 6] {
    let n = oat_near(&target.rotation(), actual.oat_rad);
    [
        target.pos_m[0] - actual.pos_m[0],
        target.pos_m[1] - actual.pos_m[1],
        target.pos_m[2] - actual.pos_m[2],
        n[0] - actual.oat_rad[0],
        n[1] - actual.oat_rad[1],
        n[2] - actual.oat_rad[2],
    ]
}

/// `inc` made one path cycle's increment at tool approach angle `a` (rad):
/// the translation at most `cfg.arm_max_step_m` long, the orientation part
/// shortened until the tool turns at most `cfg.arm_max_turn_rad` (as
/// arm_bridge measures it) and every angle fits the correction packet.
fn bounded(mut inc: [f64; 6], a: f64, cfg: &DriveConfig) -> [f64; 6] {
    let len = (inc[0] * inc[0] + inc[1] * inc[1] + inc[2] * inc[2]).sqrt();
    if len > cfg.arm_max_step_m {
        for d in &mut inc[..3] {
            *d *= cfg.arm_max_step_m / len;
        }
    }
    let biggest = inc[3..].iter().fold(0.0f64, |m, d| m.max(d.abs()));
    let turn = arm_bridge::process::increment_turn_rad(&inc, a);
    let mut scale = 1.0f64;
    if biggest > MAX_ANGLE_STEP_RAD {
        scale = scale.min(MAX_ANGLE_STEP_RAD / biggest);
    }
    if turn > cfg.arm_max_turn_rad {
        scale = scale.min(cfg.arm_max_turn_rad / turn);
    }
    for d in &mut inc[3..] {
        *d *= scale;
    }
    inc
}

/// The increment (x, y, z m; O, A, T rad) for the next path cycle that
/// moves the arm from `actual` toward a fixed `target`: `cfg.arm_gain` of
/// the way, [`bounded`] to one cycle's. Near A = 180° (the tool pointing
/// down) O and T swing together for a small turn: that is cheap in turn
/// and taken quickly.
pub fn arm_increment(actual: &ArmPose, target: &ArmPose, cfg: &DriveConfig) -> [f64; 6] {
    let gain = cfg.arm_gain.clamp(0.0, 1.0);
    let way = whole_way(actual, target).map(|d| d * gain);
    bounded(way, actual.oat_rad[1], cfg)
}

/// One accepted IK step's arm motion: from the arm joints it started at
/// (the measured arm) to the ones it reached, over `dt_s` seconds of the
/// mapper's clock ending at `end_ns`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmStep {
    /// The arm joints the step started from, rad.
    pub from: [f64; ARM_JOINTS],
    /// The arm joints the step reached, rad.
    pub to: [f64; ARM_JOINTS],
    /// The time the step integrated, s.
    pub dt_s: f64,
    /// When it ended (monotonic ns).
    pub end_ns: u64,
}

/// The arm's rate law: the IK's arm motion over the last path cycle.
///
/// Every IK step starts from the measured arm, so the arm joints it
/// reaches are the IK's arm *velocity* times the step's time, not a place
/// to go. The follower keeps the steps of the last [`PATH_CYCLE_S`] and
/// sends, as the next cycle's increment, [`DriveConfig::arm_follow`] times
/// the motion they add up to (the oldest step counted for the part of it
/// inside the window). The increment is thereby a rate — the same whether
/// the mapper stepped two, three or five times in the cycle (a frame and a
/// tick close together, a faster tracker) — where "a share of the one
/// newest step's way" shrank with every extra step.
///
/// Fixed-size (the mapper loop allocates nothing per step): it keeps the
/// newest [`FOLLOWER_STEPS`] steps, a path cycle's worth for a mapper
/// stepping up to 2 kHz; beyond that the oldest in the window are dropped
/// and the arm asked for less.
#[derive(Debug, Clone, Default)]
pub struct ArmFollower {
    steps: heapless::Deque<(u64, f64, [f64; 6]), FOLLOWER_STEPS>,
}

/// How many steps an [`ArmFollower`] keeps.
pub const FOLLOWER_STEPS: usize = 64;

/// One path cycle of the VAL-II real-time path mode, s.
pub const PATH_CYCLE_S: f64 = arm_bridge::protocol::ALTER_CYCLE_MS as f64 * 1e-3;

impl ArmFollower {
    /// An empty follower (the arm's first increment after it is small and
    /// grows as the window fills).
    pub fn new() -> Self {
        Self::default()
    }

    /// Forgets every step (a new stream, or the arm sent elsewhere).
    pub fn clear(&mut self) {
        self.steps.clear();
    }

    /// Takes step `s` (ignored when its time is not positive and finite).
    pub fn push(&mut self, s: &ArmStep) {
        if !(s.dt_s.is_finite() && s.dt_s > 0.0) {
            return;
        }
        let way = whole_way(&ArmPose::of_joints(&s.from), &ArmPose::of_joints(&s.to));
        if self.steps.is_full() {
            self.steps.pop_front();
        }
        // Not full now: the push cannot fail.
        let _ = self.steps.push_back((s.end_ns, s.dt_s, way));
    }

    /// The IK's arm motion over the path cycle ending at `now_ns` (x, y, z
    /// m; O, A, T rad); drops the steps wholly before it.
    pub fn window(&mut self, now_ns: u64) -> [f64; 6] {
        let start_ns = now_ns.saturating_sub((PATH_CYCLE_S * 1e9) as u64);
        while self
            .steps
            .front()
            .is_some_and(|&(end, _, _)| end <= start_ns)
        {
            self.steps.pop_front();
        }
        let mut sum = [0.0; 6];
        for &(end, dt, way) in self.steps.iter() {
            let inside = (end.saturating_sub(start_ns) as f64 * 1e-9 / dt).min(1.0);
            for (s, w) in sum.iter_mut().zip(way) {
                *s += w * inside;
            }
        }
        sum
    }

    /// The next cycle's increment at `now_ns` for an arm whose tool
    /// approach angle is `a` (rad): `cfg.arm_follow` of [`Self::window`],
    /// [`bounded`].
    pub fn increment(&mut self, now_ns: u64, a: f64, cfg: &DriveConfig) -> [f64; 6] {
        let k = cfg.arm_follow.clamp(0.0, 1.0);
        bounded(self.window(now_ns).map(|d| d * k), a, cfg)
    }
}

/// The devices of a running set as the teleoperation mapper drives them.
pub struct Drive {
    hand_cmd: Publisher<IpcService, HandCommand, ()>,
    arm_cmd: Publisher<IpcService, ArmCommand, ()>,
    hand_state: Subscriber<IpcService, HandState, ()>,
    arm_state: Subscriber<IpcService, ArmState, ()>,
    estop: EStopWatch,
    // Dropped last: the ports above belong to its node.
    _ipc: Ipc,
    cfg: DriveConfig,
    hand: Option<HandState>,
    arm: Option<ArmState>,
    /// The stream_start request of the arm stream this drive runs.
    arm_stream: Option<u64>,
    follower: ArmFollower,
    publish_failures: u64,
    refused_estop: u64,
}

impl std::fmt::Debug for Drive {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Drive")
            .field("arm_stream", &self.arm_stream)
            .field("publish_failures", &self.publish_failures)
            .field("refused_estop", &self.refused_estop)
            .finish_non_exhaustive()
    }
}

/// Age of a state stamped `time_ns` on the monotonic clock.
fn age_of(time_ns: u64) -> Duration {
    Duration::from_nanos(monotonic_ns().saturating_sub(time_ns))
}

impl Drive {
    /// Connects to the set under `prefix`; fails (within [`OPEN_TIMEOUT`])
    /// when hand_ctl or arm_bridge publishes no state.
    pub fn open(prefix: &str, cfg: DriveConfig) -> anyhow::Result<Self> {
        let ipc = Ipc::open("dexctl_teleop", prefix)?;
        let mut d = Self {
            hand_cmd: ipc.publisher::<HandCommand>(&services::HAND_COMMAND)?,
            arm_cmd: ipc.publisher::<ArmCommand>(&services::ARM_COMMAND)?,
            hand_state: ipc.subscriber::<HandState>(&services::HAND_STATE)?,
            arm_state: ipc.subscriber::<ArmState>(&services::ARM_STATE)?,
            estop: EStopWatch::new(&ipc)?,
            _ipc: ipc,
            cfg,
            hand: None,
            arm: None,
            arm_stream: None,
            follower: ArmFollower::new(),
            publish_failures: 0,
            refused_estop: 0,
        };
        crate::launch::wait_for_devices(prefix, OPEN_TIMEOUT, || {
            d.poll();
            (d.hand.is_some(), d.arm.is_some())
        })?;
        Ok(d)
    }

    /// Takes the newest states and the e-stop latch; returns whether it is
    /// set. A latch seen set ends the arm stream (the bridge left the path
    /// mode on it). Receive errors keep the last state.
    pub fn poll(&mut self) -> bool {
        while let Ok(Some(s)) = self.hand_state.receive() {
            self.hand = Some(*s);
        }
        while let Ok(Some(s)) = self.arm_state.receive() {
            self.arm = Some(*s);
        }
        let latched = self.estop.poll();
        if latched {
            self.arm_stream = None;
        }
        latched
    }

    /// Refuses motion while the latch is set (and counts it).
    fn motion_allowed(&mut self) -> Result<(), DriveError> {
        if self.poll() {
            self.refused_estop += 1;
            return Err(DriveError::EStopLatched);
        }
        Ok(())
    }

    fn send_hand(&mut self, c: HandCommand) -> Result<u64, DriveError> {
        self.hand_cmd.send_copy(c).map_err(|source| {
            self.publish_failures += 1;
            DriveError::Publish {
                service: "hand/command",
                source,
            }
        })?;
        Ok(c.request_id)
    }

    fn send_arm(&mut self, c: ArmCommand) -> Result<u64, DriveError> {
        self.arm_cmd.send_copy(c).map_err(|source| {
            self.publish_failures += 1;
            DriveError::Publish {
                service: "arm/command",
                source,
            }
        })?;
        Ok(c.request_id)
    }

    /// Streams finger joint targets `q_fingers` (rad, `[finger][joint]`)
    /// for the fingers of `active`; the others keep what they do. Returns
    /// the request id, or `None` for an empty mask (nothing to drive: a
    /// running stream goes stale and holds). hand_ctl clamps targets to
    /// the joint limits.
    pub fn hand(
        &mut self,
        q_fingers: FingerJoints,
        active: FingerMask,
    ) -> Result<Option<u64>, DriveError> {
        if active.is_empty() {
            return Ok(None);
        }
        if !active
            .iter()
            .all(|f| q_fingers[f].iter().all(|v| v.is_finite()))
        {
            return Err(DriveError::NotFinite {
                what: "finger joint",
                values: active.iter().flat_map(|f| q_fingers[f]).collect(),
            });
        }
        self.motion_allowed()?;
        self.send_hand(stream_command(q_fingers, active)).map(Some)
    }

    /// Streams the fingers of a whole-body target `q` (all four fingers).
    pub fn hand_from(&mut self, q: &WholeBodyQ) -> Result<Option<u64>, DriveError> {
        self.hand(fingers_of(q), FingerMask::ALL)
    }

    /// Asks arm_bridge to enter the real-time path mode; returns the
    /// request id (its outcome shows in `arm/state`; a second start while
    /// streaming is answered `done` and changes nothing).
    pub fn arm_start(&mut self) -> Result<u64, DriveError> {
        self.motion_allowed()?;
        let id = self.send_arm(ArmCommand::new(
            RequestId::fresh(),
            ArmCommandKind::StreamStart,
        ))?;
        self.arm_stream = Some(id);
        self.follower.clear();
        Ok(id)
    }

    /// The newest `arm/state` if fresh.
    fn fresh_arm(&self) -> Result<&ArmState, DriveError> {
        let age = self.arm.as_ref().map(|s| age_of(s.time_ns));
        match (&self.arm, age) {
            (Some(s), Some(a)) if a <= STATE_STALE => Ok(s),
            _ => Err(DriveError::NoState {
                process: "arm_bridge",
                service: "arm/state",
                age: age.map_or("none received".into(), |a| {
                    format!("the newest is {} ms old", a.as_millis())
                }),
            }),
        }
    }

    /// The newest `arm/state` if fresh and in the path mode.
    fn streaming_arm(&self) -> Result<&ArmState, DriveError> {
        let s = self.fresh_arm()?;
        if s.alter_mode != 1 {
            return Err(DriveError::ArmNotStreaming);
        }
        Ok(s)
    }

    /// Sends the next path cycle's increment toward the fixed arm joints
    /// `q_arm_target` (rad) from the pose `arm/state` reports
    /// ([`arm_increment`]); returns it (x, y, z m; O, A, T rad). Needs a
    /// fresh `arm/state` in the path mode. The follower's steps are
    /// forgotten: the arm went elsewhere than they said.
    pub fn arm(&mut self, q_arm_target: [f64; ARM_JOINTS]) -> Result<[f64; 6], DriveError> {
        if !q_arm_target.iter().all(|v| v.is_finite()) {
            return Err(DriveError::NotFinite {
                what: "arm joint",
                values: q_arm_target.to_vec(),
            });
        }
        self.motion_allowed()?;
        let s = self.streaming_arm()?;
        let actual = ArmPose {
            pos_m: s.wrist_m,
            oat_rad: s.wrist_oat_rad,
        };
        let inc = arm_increment(&actual, &ArmPose::of_joints(&q_arm_target), &self.cfg);
        self.follower.clear();
        self.send_increment(inc)
    }

    /// Takes IK step `step` into the [`ArmFollower`] and sends the next
    /// path cycle's increment: [`DriveConfig::arm_follow`] of the IK's arm
    /// motion over the last path cycle; returns it (x, y, z m; O, A, T
    /// rad). Needs a fresh `arm/state` in the path mode.
    pub fn arm_follow(&mut self, step: &ArmStep) -> Result<[f64; 6], DriveError> {
        if !step.from.iter().chain(&step.to).all(|v| v.is_finite()) {
            return Err(DriveError::NotFinite {
                what: "arm step",
                values: step.from.iter().chain(&step.to).copied().collect(),
            });
        }
        self.motion_allowed()?;
        let a = self.streaming_arm()?.wrist_oat_rad[1];
        self.follower.push(step);
        let inc = self.follower.increment(step.end_ns, a, &self.cfg);
        self.send_increment(inc)
    }

    fn send_increment(&mut self, inc: [f64; 6]) -> Result<[f64; 6], DriveError> {
        let mut c = ArmCommand::new(RequestId::fresh(), ArmCommandKind::StreamIncrement);
        c.increment = inc;
        self.send_arm(c)?;
        Ok(inc)
    }

    /// Ends the arm stream: arm_bridge leaves the path mode, the arm holds.
    /// Sent even with the latch set (it moves nothing). Returns the id.
    pub fn arm_stop(&mut self) -> Result<u64, DriveError> {
        self.arm_stream = None;
        self.send_arm(ArmCommand::new(
            RequestId::fresh(),
            ArmCommandKind::StreamStop,
        ))
    }

    /// Stops streaming: the hand holds where it is (`hold`), the arm stream
    /// ends (`stream_stop`). With the latch set the devices hold already
    /// and nothing is sent. Publish failures are counted, not returned.
    pub fn hold(&mut self) -> HoldReport {
        let estop = self.poll();
        if estop {
            return HoldReport {
                hand: None,
                arm: None,
                estop,
            };
        }
        let hand = self
            .send_hand(HandCommand::new(RequestId::fresh(), HandCommandKind::Hold))
            .ok();
        let arm = if self.arm_stream.is_some() || self.arm_streaming() {
            self.arm_stop().ok()
        } else {
            None
        };
        HoldReport { hand, arm, estop }
    }

    /// Whether the newest `arm/state` shows the path mode.
    pub fn arm_streaming(&self) -> bool {
        self.arm.as_ref().is_some_and(|s| s.alter_mode == 1)
    }

    /// How arm request `id` ended, if `arm/state` reports it yet.
    pub fn arm_outcome(&mut self, id: u64) -> Option<(ArmOutcome, String)> {
        self.poll();
        let d = self.arm.as_ref()?.recent.find(id)?;
        let o = ArmOutcome::try_from(d.outcome).ok()?;
        Some((o, d.message.as_str().to_string()))
    }

    /// The joints the devices reached, with their ages.
    pub fn actual(&mut self) -> Actual {
        let estop = self.poll();
        let mut q = [f64::NAN; CONVENTIONAL_DOF];
        if let Some(a) = &self.arm {
            q[..ARM_JOINTS].copy_from_slice(&a.joint_rad);
        }
        if let Some(h) = &self.hand {
            for f in 0..FINGERS {
                let at = ARM_JOINTS + f * JOINTS_PER_FINGER;
                q[at..at + JOINTS_PER_FINGER].copy_from_slice(&h.joint_rad[f]);
            }
        }
        Actual {
            q,
            arm_age: self.arm.as_ref().map(|s| age_of(s.time_ns)),
            hand_age: self.hand.as_ref().map(|s| age_of(s.time_ns)),
            arm_streaming: self.arm_streaming(),
            estop,
        }
    }

    /// Requests that could not be published.
    pub fn publish_failures(&self) -> u64 {
        self.publish_failures
    }

    /// Motions not sent because the e-stop latch was set.
    pub fn refused_estop(&self) -> u64 {
        self.refused_estop
    }
}

/// The `hand/command` request [`Drive::hand`] sends: a `stream` of
/// `q_fingers` for the fingers of `active`, with a fresh id, stamped now
/// (`dexctl latency --path stream-can` measures the same request).
pub fn stream_command(q_fingers: FingerJoints, active: FingerMask) -> HandCommand {
    let mut c = HandCommand::new(RequestId::fresh(), HandCommandKind::Stream);
    c.finger_mask = active.bits();
    c.target_rad = q_fingers;
    c
}

/// The finger joints of a whole-body `q`, `[finger][joint]`.
pub fn fingers_of(q: &WholeBodyQ) -> FingerJoints {
    std::array::from_fn(|f| std::array::from_fn(|j| q[ARM_JOINTS + f * JOINTS_PER_FINGER + j]))
}

#[cfg(test)]
mod tests;
