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
//! Every hold says why ([`Hold::why`]), for `dexctl teleop`'s status line.

use kinematics::collision::{CheckerOptions, CollisionChecker, Scene};
use kinematics::whole_body::{HoldReason, StepReport, WholeBodyIk, WholeBodyOptions};
use kinematics::{ARM_JOINTS, FINGERS, Robot};
use nalgebra::Point3;

use super::config::TeleopConfig;
use super::mapping::{Targets, TouchMapping};
use super::registration::{RegEvent, Registration};
use super::tuio::{Frame, TuioDecoder};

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
        let start = (0..FINGERS)
            .map(|f| ik.contact_point(&q, f).coords)
            .sum::<nalgebra::Vector3<f64>>()
            / FINGERS as f64;
        let mapping = TouchMapping::new(
            cfg.mapping(),
            cfg.placement([start.x, start.y, start.z], table_z_m),
        );
        Ok(Self {
            trial: q.clone(),
            q,
            robot,
            ik,
            checker,
            scene,
            decoder: TuioDecoder::new(),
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
            };
        }
        self.trial.copy_from_slice(&self.q);
        if let Some(arm) = actual_arm.filter(|a| a.iter().all(|x| x.is_finite())) {
            self.trial[..ARM_JOINTS].copy_from_slice(&arm);
        }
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
            };
        }
        if let Some(c) = self.checker.check(&self.robot, &self.trial, &self.scene) {
            return Cycle {
                targets,
                report: Some(report),
                hold: Some(Hold::Collision(c.describe(&self.robot, &self.scene))),
                moved: false,
            };
        }
        self.q.copy_from_slice(&self.trial);
        Cycle {
            targets,
            report: Some(report),
            hold: None,
            moved: true,
        }
    }

    /// The scene the steps are checked against, to update as objects move.
    pub fn scene_mut(&mut self) -> &mut Scene {
        &mut self.scene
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
mod tests {
    use super::*;
    use crate::teleop::builder::{SetArgs, cursor_bundle};

    /// The arm over the table, fingers a little flexed.
    fn start(robot: &Robot) -> Vec<f64> {
        let mut q = vec![0.2; robot.dof()];
        q[..ARM_JOINTS].copy_from_slice(&[0.2, 0.3, -2.9, 0.0, -0.3, 0.0]);
        q
    }

    fn mapper() -> Mapper {
        let robot = Robot::from_urdf_file(&Robot::default_model_path()).expect("model");
        let q = start(&robot);
        let cfg = TeleopConfig::default();
        let mut scene = Scene::new();
        scene.add_table(0.1, [0.5, 0.0], [2.0, 2.0]);
        Mapper::new(robot, &cfg, &q, 0.1, scene).expect("mapper")
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn without_touches_or_with_the_estop_the_robot_holds_and_says_why() {
        let mut m = mapper();
        let q0 = m.q().to_vec();
        let c = m.cycle(10 * MS, None, false);
        assert_eq!(c.hold, Some(Hold::Clutch));
        m.feed(
            &cursor_bundle(None, &[1], &[SetArgs::at(1, 0.5, 0.5)], 1),
            15 * MS,
        );
        let c = m.cycle(20 * MS, None, true);
        assert_eq!(c.hold, Some(Hold::EStop));
        assert_eq!(m.q(), &q0[..], "nothing moved");
        assert_eq!(Hold::EStop.why(), "e-stop latched");
    }

    #[test]
    fn a_touch_pulls_the_thumb_to_its_target_and_stopped_input_holds() {
        let mut m = mapper();
        let thumb0 = m.contact_point(0);
        let mut first = None;
        let mut last = None;
        for k in 1..=60u64 {
            let t = k * 10 * MS;
            let n = m.feed(
                &cursor_bundle(None, &[1], &[SetArgs::at(1, 0.6, 0.5)], k as i32),
                t,
            );
            assert_eq!(n, 1, "one frame per bundle");
            let c = m.cycle(t + MS, None, false);
            if let Some(r) = c.report.as_ref().and_then(|r| r.residual_m[0]) {
                first.get_or_insert(r);
                last = Some(r);
            }
            assert!(c.hold.is_none() || k == 1, "cycle {k}: {:?}", c.hold);
        }
        let (Some(r0), Some(r1)) = (first, last) else {
            panic!("the thumb never had a residual");
        };
        assert!(r1 < 0.5 * r0, "thumb residual {r0} -> {r1} m");
        assert!(
            (m.contact_point(0) - thumb0).norm() > 0.005,
            "the thumb moved"
        );
        // No frame for 0.1 s: hold, and nothing moves.
        let q = m.q().to_vec();
        let c = m.cycle(600 * MS + 105 * MS, None, false);
        assert!(
            matches!(c.hold, Some(Hold::StaleInput(s)) if s > 0.1),
            "{:?}",
            c.hold
        );
        assert_eq!(m.q(), &q[..]);
    }
}
