//! The mapper: TUIO datagrams in, a whole-body joint target out. Pure —
//! time is the `now_ns` argument and the devices are what the caller does
//! with the answer ([`super::run`] streams it through [`super::drive`]).
//!
//! One cycle ([`Mapper::cycle`], after every datagram that applied a frame
//! and on every tick of the mapper's rate):
//! 1. the mapping turns the registered touches into fingertip targets
//!    (base_link, m);
//! 2. holds are checked in order — the e-stop latch, the clutch (no finger
//!    down), stale input (fingers down but no TUIO frame for `stale_s`);
//! 3. one whole-body IK step from the commanded configuration, with the
//!    arm's joints replaced by what the arm actually reached when that is
//!    known, so a lagging arm never drives the fingertips off their
//!    targets (the fingers make up the difference);
//! 4. the step is taken only if the IK did not hold (singularity, limits,
//!    no descent) and the new configuration collides with nothing
//!    (link–link, link–scene; fingertips may touch the scene).
//!
//! **Getting past a collision.** The same step from the same configuration
//! toward the same targets collides again, so a plain collision hold would
//! last until the operator moved (with an arm that lags, the fingers' share
//! of the motion grows and, say, index and middle distal links meet and
//! stay met). When the full step would collide, two others are tried from
//! the same start, each taken only if it collides with nothing either:
//! the same targets without the nullspace goals (their motion is what
//! brought links together as often as the tasks), then the step with the
//! fingers whose links are in the collision let go of their targets (they
//! drift toward the rest pose in the nullspace, away from each other, while
//! the other fingers and the arm go on). A cycle that took one of them says
//! so ([`Cycle::eased`]); when neither is collision-free the robot holds
//! with the colliding pair named. A step that would collide is never taken.
//!
//! Every hold says why ([`Hold::why`]), for `dexctl teleop`'s status line.

use kinematics::collision::{CheckerOptions, Collision, CollisionChecker, Obstacle, Scene};
use kinematics::whole_body::{HoldReason, StepReport, WholeBodyIk, WholeBodyOptions};
use kinematics::{ARM_JOINTS, FINGERS, Robot};
use nalgebra::Point3;

use super::config::{StartPose, TeleopConfig};
use super::drive::ArmStep;
use super::mapping::{Targets, TouchMapping};
use super::registration::{Finger, RegEvent, Registration};
use super::tuio::{Frame, TuioDecoder};

/// The finger each link of `robot` belongs to: the links from each
/// fingertip up to (not including) the palm.
fn finger_of_links(robot: &Robot) -> Vec<Option<usize>> {
    let mut out = vec![None; robot.link_count()];
    let palm = robot.palm_link();
    for (f, slot) in (0..FINGERS).map(|f| (f, robot.tip_link(f))) {
        let mut link = Some(slot);
        while let Some(l) = link.filter(|&l| l != palm) {
            out[l] = Some(f);
            link = robot.parent_link(l);
        }
    }
    out
}

/// Why a cycle did not move the robot.
#[derive(Debug, Clone, PartialEq)]
pub enum Hold {
    /// The e-stop latch is set.
    EStop,
    /// No finger is down (the lift-and-replace clutch is open).
    Clutch,
    /// Fingers are down but no TUIO frame came for this long (s).
    StaleInput(f64),
    /// The IK held: singularity, joint limit or no descent.
    Ik(HoldReason),
    /// The step would collide (the pair, named).
    Collision(String),
}

impl Hold {
    /// One short phrase for the status line.
    pub fn why(&self) -> String {
        match self {
            Hold::EStop => "e-stop latched".into(),
            Hold::Clutch => "clutch open (no finger down)".into(),
            Hold::StaleInput(s) => format!("stale input (no TUIO frame for {:.0} ms)", s * 1e3),
            Hold::Ik(r) => format!("IK: {}", r.as_str()),
            Hold::Collision(what) => format!("collision: {what}"),
        }
    }
}

/// What one cycle did.
#[derive(Debug, Clone)]
pub struct Cycle {
    /// The mapping's targets and region.
    pub targets: Targets,
    /// The IK step's report (when it ran).
    pub report: Option<StepReport>,
    /// Why the robot held, if it did.
    pub hold: Option<Hold>,
    /// Whether the commanded configuration changed.
    pub moved: bool,
    /// When the full step would have collided and a lesser one was taken:
    /// the pair and what was given up (see the module docs).
    pub eased: Option<String>,
    /// The accepted step's arm motion (when it moved): what the arm
    /// follows ([`super::drive::ArmFollower`]).
    pub arm_step: Option<ArmStep>,
}

/// Why the mapper could not be built.
#[derive(Debug, thiserror::Error)]
pub enum MapperError {
    /// The IK refused its options or the model.
    #[error("whole-body IK: {0}")]
    Ik(#[from] kinematics::whole_body::WholeBodyError),
    /// The collision checker refused the model or its options.
    #[error("collision checker: {0}")]
    Collision(#[from] kinematics::collision::CollisionError),
    /// The start configuration is not a full joint vector of the model.
    #[error("start configuration has {got} joints; the model has {want}")]
    BadStart {
        /// Its length.
        got: usize,
        /// The model's.
        want: usize,
    },
}

/// The mapper's state between cycles.
pub struct Mapper {
    robot: Robot,
    ik: WholeBodyIk,
    checker: CollisionChecker,
    scene: Scene,
    decoder: TuioDecoder,
    registration: Registration,
    mapping: TouchMapping,
    frames: Vec<Frame>,
    events: Vec<RegEvent>,
    q: Vec<f64>,
    trial: Vec<f64>,
    /// The configuration each step starts from (the commanded fingers, the
    /// measured arm), kept for the lesser steps after a collision.
    step_start: Vec<f64>,
    /// The finger each link belongs to (links of the palm and arm: none).
    link_finger: Vec<Option<usize>>,
    last_frame_ns: Option<u64>,
    last_cycle_ns: Option<u64>,
    stale_ns: u64,
    max_dt_s: f64,
}

impl core::fmt::Debug for Mapper {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Mapper")
            .field("q", &self.q)
            .field("last_frame_ns", &self.last_frame_ns)
            .finish_non_exhaustive()
    }
}

impl Mapper {
    /// A mapper for `robot` starting at configuration `start_q` (what the
    /// devices show), the control region placed by `cfg` over the
    /// fingertips' start positions, above a table at `table_z_m`, avoiding
    /// `scene`.
    pub fn new(
        robot: Robot,
        cfg: &TeleopConfig,
        start_q: &[f64],
        table_z_m: f64,
        scene: Scene,
    ) -> Result<Self, MapperError> {
        if start_q.len() != robot.dof() {
            return Err(MapperError::BadStart {
                got: start_q.len(),
                want: robot.dof(),
            });
        }
        let mut ik = WholeBodyIk::new(&robot, WholeBodyOptions::default())?;
        let mut q = start_q.to_vec();
        robot.clamp(&mut q);
        // Idle fingers rest where they start.
        let rest: [[f64; 4]; FINGERS] = core::array::from_fn(|f| Robot::finger_q(&q, f));
        ik.set_rest_pose(rest)?;
        let checker = CollisionChecker::new(
            &robot,
            &CheckerOptions {
                reference_poses: vec![q.clone()],
                ..CheckerOptions::default()
            },
        )?;
        let start = StartPose {
            tips_m: core::array::from_fn(|f| {
                let p = ik.contact_point(&q, f);
                [p.x, p.y, p.z]
            }),
            table_z_m,
        };
        let (params, placement) = cfg.mapping_for(&start);
        let mapping = TouchMapping::new(params, placement);
        let link_finger = finger_of_links(&robot);
        Ok(Self {
            trial: q.clone(),
            step_start: q.clone(),
            link_finger,
            q,
            robot,
            ik,
            checker,
            scene,
            decoder: TuioDecoder::with_source_timeout(cfg.source_timeout_s),
            registration: Registration::new(cfg.registration()),
            mapping,
            frames: Vec::new(),
            events: Vec::new(),
            last_frame_ns: None,
            last_cycle_ns: None,
            stale_ns: (cfg.stale_s * 1e9) as u64,
            max_dt_s: 2.0 / f64::from(cfg.rate_hz.max(1)),
        })
    }

    /// Decodes one datagram received at `now_ns`; returns how many TUIO
    /// frames it applied (a cycle is due when any did).
    pub fn feed(&mut self, datagram: &[u8], now_ns: u64) -> usize {
        self.frames.clear();
        self.decoder.feed(datagram, now_ns, &mut self.frames);
        for frame in &self.frames {
            self.registration.apply(frame, &mut self.events);
        }
        if !self.frames.is_empty() {
            self.last_frame_ns = Some(now_ns);
        }
        self.frames.len()
    }

    /// One mapper cycle at `now_ns`. `actual_arm` is the arm's measured
    /// joints when fresh; `estop` the latch.
    pub fn cycle(
        &mut self,
        now_ns: u64,
        actual_arm: Option<[f64; ARM_JOINTS]>,
        estop: bool,
    ) -> Cycle {
        let dt = self
            .last_cycle_ns
            .map_or(0.0, |t| now_ns.saturating_sub(t) as f64 * 1e-9)
            .min(self.max_dt_s);
        self.last_cycle_ns = Some(now_ns);
        let targets = self.mapping.step(
            &self.registration,
            &self.events,
            self.decoder.attitude(),
            now_ns,
        );
        self.events.clear();
        let held = |hold| Cycle {
            targets,
            report: None,
            hold: Some(hold),
            moved: false,
            eased: None,
            arm_step: None,
        };
        if estop {
            return held(Hold::EStop);
        }
        if targets.clutch_open {
            return held(Hold::Clutch);
        }
        let quiet = self
            .last_frame_ns
            .map_or(u64::MAX, |t| now_ns.saturating_sub(t));
        if quiet > self.stale_ns {
            return held(Hold::StaleInput(quiet.min(10_000_000_000) as f64 * 1e-9));
        }
        if dt <= 0.0 {
            // The first cycle (or two at one instant): nothing to integrate.
            return Cycle {
                targets,
                report: None,
                hold: None,
                moved: false,
                eased: None,
                arm_step: None,
            };
        }
        self.step_start.copy_from_slice(&self.q);
        if let Some(arm) = actual_arm.filter(|a| a.iter().all(|x| x.is_finite())) {
            self.step_start[..ARM_JOINTS].copy_from_slice(&arm);
        }
        self.trial.copy_from_slice(&self.step_start);
        let goals: [Option<Point3<f64>>; FINGERS] =
            core::array::from_fn(|f| targets.active[f].map(|p| Point3::new(p[0], p[1], p[2])));
        let report = match self.ik.step(&mut self.trial, &goals, dt) {
            Ok(r) => r,
            // The request is checked before anything moves: not finite
            // targets (the mapping clamps, so this is a bug) hold.
            Err(_) => return held(Hold::Ik(HoldReason::NoDescent)),
        };
        if let Some(r) = report.hold {
            return Cycle {
                targets,
                report: Some(report),
                hold: Some(Hold::Ik(r)),
                moved: false,
                eased: None,
                arm_step: None,
            };
        }
        let mut report = report;
        let mut eased = None;
        if let Some(c) = self.checker.check(&self.robot, &self.trial, &self.scene) {
            let what = c.describe(&self.robot, &self.scene);
            match self.ease(&goals, dt, &c) {
                Some((r, how)) => {
                    report = r;
                    eased = Some(format!("{what}: {how}"));
                }
                None => {
                    return Cycle {
                        targets,
                        report: Some(report),
                        hold: Some(Hold::Collision(what)),
                        moved: false,
                        eased: None,
                        arm_step: None,
                    };
                }
            }
        }
        self.q.copy_from_slice(&self.trial);
        let arm_step = ArmStep {
            from: core::array::from_fn(|i| self.step_start[i]),
            to: core::array::from_fn(|i| self.q[i]),
            dt_s: dt,
            end_ns: now_ns,
        };
        Cycle {
            targets,
            report: Some(report),
            hold: None,
            moved: true,
            eased,
            arm_step: Some(arm_step),
        }
    }

    /// The lesser steps after a full step that would collide (`hit`), from
    /// the same start: without the nullspace goals, then with the colliding
    /// fingers' targets let go. The first that moves and collides with
    /// nothing is left in `trial`, with its report and what it gave up.
    fn ease(
        &mut self,
        goals: &[Option<Point3<f64>>; FINGERS],
        dt: f64,
        hit: &Collision,
    ) -> Option<(StepReport, String)> {
        self.trial.copy_from_slice(&self.step_start);
        if let Ok(r) = self.ik.step_without_nullspace(&mut self.trial, goals, dt)
            && self.acceptable(&r)
        {
            return Some((r, "stepped without the nullspace goals".into()));
        }
        let mut fewer = *goals;
        let mut names = Vec::new();
        let other = match hit.with {
            Obstacle::Link(l) => Some(l),
            Obstacle::Scene(_) => None,
        };
        for link in core::iter::once(hit.link).chain(other) {
            if let Some(f) = self.link_finger.get(link).copied().flatten()
                && fewer[f].take().is_some()
            {
                names.push(Finger::ALL[f].name());
            }
        }
        if names.is_empty() {
            return None;
        }
        self.trial.copy_from_slice(&self.step_start);
        let r = self.ik.step(&mut self.trial, &fewer, dt).ok()?;
        self.acceptable(&r).then(|| {
            let whose = names.join(" and ");
            (r, format!("{whose} let go of the target"))
        })
    }

    /// Whether the step just left in `trial` moved without holding and
    /// collides with nothing.
    fn acceptable(&mut self, r: &StepReport) -> bool {
        r.hold.is_none()
            && r.max_joint_step > 0.0
            && self
                .checker
                .check(&self.robot, &self.trial, &self.scene)
                .is_none()
    }

    /// The scene the steps are checked against, to update as objects move.
    pub fn scene_mut(&mut self) -> &mut Scene {
        &mut self.scene
    }

    /// The control region's orientation about base z in use (rad).
    pub fn region_yaw_rad(&self) -> f64 {
        self.mapping.yaw_rad()
    }

    /// The commanded configuration (the IK's last accepted answer).
    pub fn q(&self) -> &[f64] {
        &self.q
    }

    /// The decoder (its counters, sources, attitude).
    pub fn decoder(&self) -> &TuioDecoder {
        &self.decoder
    }

    /// The finger registration.
    pub fn registration(&self) -> &Registration {
        &self.registration
    }

    /// The fingertip contact point of finger `f` at the commanded
    /// configuration (base_link, m).
    pub fn contact_point(&self, f: usize) -> Point3<f64> {
        self.ik.contact_point(&self.q, f)
    }
}

#[cfg(test)]
#[path = "mapper_tests.rs"]
mod tests;
