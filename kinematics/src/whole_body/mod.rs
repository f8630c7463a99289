//! Whole-body differential IK for teleoperation: the arm and the four fingers
//! as one tree rooted at the shoulder (6 + 16 joints), stepped once per mapper
//! cycle toward fingertip targets that come and go.
//!
//! # Tasks
//! Each *active* finger (any subset, changing from call to call) has a 3-D
//! position task: its contact point toward a target in `base_link` (m). The
//! contact points ([`WholeBodyIk::contact_point`]) are the pad centres
//! `f{F}_tip` of index, middle and ring; the thumb's is on its *outer*
//! (dorsal) side, as the multi-touch telemanipulation work chose: the pad
//! centre mirrored through the thumb distal link's axis, the centre of the
//! distal link's dorsal face at the pad's height — (0, +9, 15) mm in
//! `f0_distal` on the shipped model, whose pad is at (0, −9, 15) mm.
//!
//! # The step
//! Damped least squares on the stacked task Jacobian J (3 rows per active
//! finger, one column per joint). The columns are first divided by each
//! joint's lever arm ℓⱼ (the largest distance from joint j's axis to a
//! contact point it moves, at mid-range of every joint), so J̃ = J L⁻¹ has
//! columns of about unit size: the arm's lever arms (~0.5 m) are 10–50 times
//! the fingers', and the raw stacked Jacobian's condition number is 50–200
//! at the arm's ready pose, which would hold the robot everywhere. The
//! scaled one is 9–16 there with all four fingers active (16 with every
//! finger straight, 2–6 for one finger), median 12 and 95th percentile 28
//! over random in-limit poses: it passes 17 as directions are lost. The step
//! is the weighted least-norm dq = L⁻¹ J̃ᵀ (J̃ J̃ᵀ + λ² I)⁻¹ · gain · e, with
//! e the fingertip errors.
//!
//! # Singularities (as MoveIt Servo does)
//! κ is the condition number σmax/σmin of J̃. λ is `damping_m` below
//! `slowdown_condition` (17) and grows linearly to `max_damping_m` at
//! `hold_condition` (30). If κ ≥ 17 and the step would raise κ, the step is
//! scaled by (30 − κ)/(30 − 17), i.e. held at κ ≥ 30
//! ([`HoldReason::Singularity`]); a step that lowers κ (leaving the
//! singularity) moves at full speed. The report gives κ and the
//! manipulability √det(J Jᵀ) of the unscaled J.
//!
//! # Nullspace goals
//! Projected into the nullspace of the active tasks (J̃ z̃ = 0 up to the
//! regularisation ε = 1e-12 of the projector, |J dq_null| ≤ √ε/2 |z̃|):
//! the palm's roll level (its across-palm x axis horizontal: x·ẑ → 0, at
//! `palm_roll_rate`) and the inactive fingers toward `rest_pose` (at
//! `rest_rate`; their joints move no active contact point at all).
//!
//! # Limits
//! No joint goes closer than `limit_margin` to a limit; one already inside
//! the margin may only move away. A joint on its margin that the step would
//! push past is taken out of the Jacobian and the step solved again (so the
//! other joints take up its share); then the whole step is scaled uniformly,
//! keeping its direction, so that no joint crosses its margin and none
//! exceeds its speed limit over `dt`. A step that would raise the total
//! residual above both its old value and `residual_tolerance_m` is solved
//! again without the nullspace goals, then halved (up to `max_backtracks`
//! times; [`HoldReason::NoDescent`] if none helps), so for reachable targets
//! the residual never grows; out-of-reach targets are sought as far as the limits let
//! (the least-squares closest point), never NaN, never diverging.
//!
//! # Use
//! All buffers are made in [`WholeBodyIk::new`]; [`WholeBodyIk::step`] does
//! not allocate. The caller (the teleoperation mapper) passes the current `q`,
//! one optional target per finger and the cycle's `dt`; the [`StepReport`]
//! says per finger how far it still is, κ, the manipulability, how much the
//! step was scaled and by what ([`Limiter`]), and why it was held
//! ([`HoldReason`]). Targets are built from [`WholeBodyIk::contact_point`],
//! so the mapper, the tests and the solver agree on which point of each
//! finger is driven. The rest pose comes from the caller
//! ([`WholeBodyOptions::rest_pose`], [`WholeBodyIk::set_rest_pose`]), e.g. a
//! pose of `models/poses.toml`.
//!
//! ```
//! use kinematics::{Robot, WholeBodyIk, WholeBodyOptions};
//! use nalgebra::Vector3;
//! let robot = Robot::from_urdf_file(&Robot::default_model_path()).unwrap();
//! let mut ik = WholeBodyIk::new(&robot, WholeBodyOptions::default()).unwrap();
//! let mut q = vec![0.3; robot.dof()];
//! // Index fingertip 1 cm down, thumb where it is; middle and ring free.
//! let index = ik.contact_point(&q, 1) - Vector3::new(0.0, 0.0, 0.01);
//! let thumb = ik.contact_point(&q, 0);
//! let targets = [Some(thumb), Some(index), None, None];
//! for _ in 0..100 {
//!     let report = ik.step(&mut q, &targets, 0.01).unwrap();
//!     if let Some(why) = report.hold {
//!         println!("motion held: {why}");
//!     }
//! }
//! assert!((ik.contact_point(&q, 1) - index).norm() < 1e-3);
//! ```

mod options;
mod solve;
#[cfg(test)]
mod tests;

use nalgebra::{Const, DMatrix, DVector, Dyn, OMatrix, Point3, SMatrix, SVector};

pub use options::{HoldReason, Limiter, StepReport, WholeBodyError, WholeBodyOptions};

use crate::fk::Frames;
use crate::model::Robot;
use crate::{FINGERS, JOINTS_PER_FINGER};

/// Rows of the stacked task (3 per finger).
const ROWS: usize = 3 * FINGERS;
type TaskVec = SVector<f64, ROWS>;
type TaskMat = SMatrix<f64, ROWS, ROWS>;
/// A transposed task Jacobian: one row per joint, 3 columns per finger.
type JacT = OMatrix<f64, Dyn, Const<ROWS>>;

/// Regularisation of the nullspace projector (m²).
const NULLSPACE_EPS: f64 = 1e-12;
/// Damping μ² of the palm-roll gradient (the scaled roll Jacobian's squared
/// norm is ~1 in ordinary poses).
const ROLL_DAMPING: f64 = 1e-2;
/// A joint this close to its margin counts as on it (rad or m).
const AT_BOUND: f64 = 1e-9;
/// Index of the palm among the Jacobian points (after the 4 contacts).
const PALM_POINT: usize = FINGERS;

/// The reusable whole-body solver; see the module docs for what it solves.
#[derive(Debug, Clone)]
pub struct WholeBodyIk {
    robot: Robot,
    options: WholeBodyOptions,
    /// Contact points then the palm origin: (link, point in link frame).
    points: [(usize, Point3<f64>); FINGERS + 1],
    /// Lever arm ℓⱼ per joint (m/rad): J̃ = J L⁻¹, dq = L⁻¹ y.
    lever: Vec<f64>,
    /// Margin-limited bounds and speed limits per joint.
    lo: Vec<f64>,
    hi: Vec<f64>,
    vel: Vec<f64>,
    frames: Frames,
    jac: DMatrix<f64>,
    /// Scaled (J̃ᵀ), unscaled (Jᵀ) and with frozen joints zeroed.
    jt: JacT,
    jt_raw: JacT,
    jt_free: JacT,
    q0: Vec<f64>,
    q1: Vec<f64>,
    dq: Vec<f64>,
    frozen: Vec<bool>,
    y_task: DVector<f64>,
    y_null: DVector<f64>,
    y_goal: DVector<f64>,
    /// The last step's nullspace goal motion before and after projection
    /// (joint units, scaled like the step).
    goal_step: Vec<f64>,
    null_step: Vec<f64>,
}

impl WholeBodyIk {
    /// A solver for `robot` (which must follow the crate's naming
    /// convention, as every loaded [`Robot`] does) with `options`.
    pub fn new(robot: &Robot, options: WholeBodyOptions) -> Result<WholeBodyIk, WholeBodyError> {
        let n = robot.dof();
        options.validate(n)?;
        let mut points = [(robot.palm_link(), Point3::origin()); FINGERS + 1];
        for (f, p) in points.iter_mut().take(FINGERS).enumerate() {
            *p = solve::contact_of(robot, f);
        }
        let margin = options.limit_margin;
        let (mut lo, mut hi, mut vel) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        for j in 0..n {
            let l = robot.limits(j);
            let (a, b) = (l.lower + margin, l.upper - margin);
            (lo[j], hi[j]) = if a <= b {
                (a, b)
            } else {
                let mid = 0.5 * (l.lower + l.upper);
                (mid, mid)
            };
            vel[j] = match &options.velocity_limits {
                Some(v) => v[j],
                None if l.velocity > 0.0 && l.velocity.is_finite() => l.velocity,
                None => options.fallback_velocity,
            };
        }
        let lever = solve::lever_arms(robot, &points);
        Ok(WholeBodyIk {
            robot: robot.clone(),
            options,
            points,
            lever,
            lo,
            hi,
            vel,
            frames: robot.new_frames(),
            jac: DMatrix::zeros(6 * (FINGERS + 1), n),
            jt: JacT::zeros(n),
            jt_raw: JacT::zeros(n),
            jt_free: JacT::zeros(n),
            q0: vec![0.0; n],
            q1: vec![0.0; n],
            dq: vec![0.0; n],
            frozen: vec![false; n],
            y_task: DVector::zeros(n),
            y_null: DVector::zeros(n),
            y_goal: DVector::zeros(n),
            goal_step: vec![0.0; n],
            null_step: vec![0.0; n],
        })
    }

    /// The options in force.
    pub fn options(&self) -> &WholeBodyOptions {
        &self.options
    }

    /// Changes the pose inactive fingers move toward (rad, `[f][j]`); a
    /// non-finite angle is refused and the old pose kept.
    pub fn set_rest_pose(
        &mut self,
        rest: [[f64; JOINTS_PER_FINGER]; FINGERS],
    ) -> Result<(), WholeBodyError> {
        if !rest.iter().flatten().all(|x| x.is_finite()) {
            return Err(WholeBodyError::BadOption {
                option: "rest_pose",
                expected: "finite joint angles",
            });
        }
        self.options.rest_pose = rest;
        Ok(())
    }

    /// The contact point of finger `f` as (link index, position in that
    /// link's frame, m): what the position task of that finger moves.
    ///
    /// # Panics
    /// If `f >= 4`.
    pub fn contact_link_point(&self, f: usize) -> (usize, Point3<f64>) {
        self.points[f]
    }

    /// Where finger `f`'s contact point is at `q`, in `base_link` (m).
    /// Allocates a frame buffer; for use outside the loop.
    ///
    /// # Panics
    /// If `f >= 4` or `q.len() != dof()`.
    pub fn contact_point(&self, q: &[f64], f: usize) -> Point3<f64> {
        let frames = self.robot.forward(q);
        self.contact_in(&frames, f)
    }

    /// Finger `f`'s contact point in `base_link` from already computed frames.
    ///
    /// # Panics
    /// If `f >= 4` or `frames` are of another robot.
    pub fn contact_in(&self, frames: &Frames, f: usize) -> Point3<f64> {
        let (link, local) = self.points[f];
        frames.link(link) * local
    }

    /// The joint step the last [`Self::step`] took (rad or m per joint, as
    /// far as the joint limits' clamp against rounding left it: what was
    /// added to `q`).
    pub fn last_step(&self) -> &[f64] {
        &self.dq
    }

    /// The nullspace part of the last step: (the goals' joint motion before
    /// projection, its projection into the nullspace of the active tasks),
    /// both scaled like the step. The projection moves no active contact
    /// point to first order: |J · projected| ≤ 5·10⁻⁷ |L · unprojected|, L = diag(ℓⱼ).
    pub fn last_nullspace_step(&self) -> (&[f64], &[f64]) {
        (&self.goal_step, &self.null_step)
    }

    /// The lever arm ℓⱼ of each joint (m/rad) that scales the Jacobian's
    /// columns (see the module docs).
    pub fn lever_arms(&self) -> &[f64] {
        &self.lever
    }

    /// One differential IK step of `dt_s` seconds: moves `q` (the crate's
    /// ordering, rad/m) toward putting each finger `f` with
    /// `targets[f] = Some(p)` on `p` (base_link, m); `None` marks an inactive
    /// finger. A `q` outside its limits is first moved into them. Does not
    /// allocate.
    pub fn step(
        &mut self,
        q: &mut [f64],
        targets: &[Option<Point3<f64>>; FINGERS],
        dt_s: f64,
    ) -> Result<StepReport, WholeBodyError> {
        self.step_with(q, targets, dt_s, true)
    }

    /// [`Self::step`] without the nullspace goals (palm roll, inactive
    /// fingers toward the rest pose): only the fingertip tasks move `q`.
    /// For a caller that must find another step when the full one is
    /// refused (the mapper, when the full step would collide).
    pub fn step_without_nullspace(
        &mut self,
        q: &mut [f64],
        targets: &[Option<Point3<f64>>; FINGERS],
        dt_s: f64,
    ) -> Result<StepReport, WholeBodyError> {
        self.step_with(q, targets, dt_s, false)
    }

    fn step_with(
        &mut self,
        q: &mut [f64],
        targets: &[Option<Point3<f64>>; FINGERS],
        dt_s: f64,
        nullspace: bool,
    ) -> Result<StepReport, WholeBodyError> {
        self.check_request(q, targets, dt_s)?;
        self.robot.clamp(q);
        self.q0.copy_from_slice(q);
        let active = targets.map(|t| t.is_some());

        // Task, Jacobians and conditioning at q0; the damping from κ.
        self.load_task(&active);
        let residual_before_m = self.residual(targets);
        let (kappa, manipulability) = self.conditioning(&active);
        let o = &self.options;
        let ramp = ((kappa - o.slowdown_condition) / (o.hold_condition - o.slowdown_condition))
            .clamp(0.0, 1.0);
        let lambda = o.damping_m + (o.max_damping_m - o.damping_m) * ramp;
        let e = self.task_error(targets);
        if nullspace {
            self.nullspace_goals(&active, dt_s);
        } else {
            self.y_goal.fill(0.0);
        }
        self.solve_with_limits(&active, &e, lambda);

        // Uniform scale: limit margins and speeds, then the singularity.
        let (mut scale, mut limited_by, mut largest) = self.limit_scale(dt_s);
        let mut hold = None;
        if largest == 0.0 && residual_before_m > self.options.residual_tolerance_m {
            hold = Some(if self.frozen.iter().any(|&z| z) {
                HoldReason::JointLimit
            } else {
                HoldReason::NoDescent
            });
        }
        let singular_factor = self.singularity_factor(&active, kappa, ramp, scale, largest);
        if singular_factor < 1.0 {
            scale *= singular_factor;
            limited_by = Some(Limiter::Singularity);
            if singular_factor == 0.0 {
                hold = Some(HoldReason::Singularity);
            }
        }

        // Never raise the residual (above the tolerance): first drop the
        // nullspace goals (their motion moves the tips to second order),
        // then halve the step until it does not.
        let allowed = residual_before_m.max(self.options.residual_tolerance_m);
        let mut tries = 0;
        let mut goals_dropped = false;
        loop {
            self.set_candidate(scale);
            self.robot.forward_into(&self.q1, &mut self.frames);
            if self.residual(targets) <= allowed || scale == 0.0 {
                break;
            }
            if !goals_dropped && self.y_goal.iter().any(|&y| y != 0.0) {
                goals_dropped = true;
                self.y_goal.fill(0.0);
                self.load_task(&active);
                self.solve_with_limits(&active, &e, lambda);
                (scale, limited_by, largest) = self.limit_scale(dt_s);
                scale *= singular_factor;
                continue;
            }
            if tries == self.options.max_backtracks {
                scale = 0.0;
                hold.get_or_insert(HoldReason::NoDescent);
            } else {
                tries += 1;
                scale *= 0.5;
            }
            limited_by = Some(Limiter::Descent);
        }

        q.copy_from_slice(&self.q1);
        let max_joint_step = largest * scale;
        if max_joint_step > 0.0 {
            hold = None;
        }
        self.record_step(scale);
        Ok(StepReport {
            residual_m: std::array::from_fn(|f| {
                targets[f].map(|t| (t - self.contact_in(&self.frames, f)).norm())
            }),
            residual_before_m,
            condition_number: kappa,
            manipulability,
            damping_m: lambda,
            speed_scale: scale,
            limited_by,
            hold,
            max_joint_step,
        })
    }

    /// Refuses a request the step cannot serve, before anything changes.
    fn check_request(
        &self,
        q: &[f64],
        targets: &[Option<Point3<f64>>; FINGERS],
        dt_s: f64,
    ) -> Result<(), WholeBodyError> {
        let n = self.robot.dof();
        if q.len() != n {
            return Err(WholeBodyError::WrongLength {
                what: "q",
                expected: n,
                found: q.len(),
            });
        }
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(WholeBodyError::BadTimeStep { dt_s });
        }
        match (0..FINGERS)
            .find(|&f| targets[f].is_some_and(|p| !p.coords.iter().all(|v| v.is_finite())))
        {
            Some(finger) => Err(WholeBodyError::NonFiniteTarget { finger }),
            None => Ok(()),
        }
    }

    /// The gained fingertip errors at the current frames (rows of inactive
    /// fingers zero).
    fn task_error(&self, targets: &[Option<Point3<f64>>; FINGERS]) -> TaskVec {
        let mut e = TaskVec::zeros();
        for (f, target) in targets.iter().enumerate() {
            if let Some(t) = *target {
                let p = self.contact_in(&self.frames, f);
                e.fixed_rows_mut::<3>(3 * f)
                    .copy_from(&((t - p) * self.options.task_gain));
            }
        }
        e
    }

    /// MoveIt Servo's rule: 1 below the slow-down threshold or when the
    /// (scaled) step lowers κ, else 1 − ramp (0 at the hold threshold).
    fn singularity_factor(
        &mut self,
        active: &[bool; FINGERS],
        kappa: f64,
        ramp: f64,
        scale: f64,
        largest: f64,
    ) -> f64 {
        if kappa < self.options.slowdown_condition || largest == 0.0 || ramp == 0.0 {
            return 1.0;
        }
        self.set_candidate(scale);
        self.robot.forward_into(&self.q1, &mut self.frames);
        self.load_task_at_frames(active);
        let (kappa_after, _) = self.conditioning(active);
        if kappa_after >= kappa {
            1.0 - ramp
        } else {
            1.0
        }
    }

    /// Keeps the step taken (`dq` scaled) and its nullspace parts.
    fn record_step(&mut self, scale: f64) {
        for j in 0..self.dq.len() {
            self.dq[j] *= scale;
            self.goal_step[j] = scale * self.y_goal[j] / self.lever[j];
            self.null_step[j] = scale * self.y_null[j] / self.lever[j];
        }
    }
}
