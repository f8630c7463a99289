//! What a caller tunes in the whole-body IK ([`WholeBodyOptions`], with the
//! documented defaults), what one step reports back ([`StepReport`], with why
//! motion was slowed or held), and why a step request was refused
//! ([`WholeBodyError`]).

use std::fmt;

use crate::{FINGERS, JOINTS_PER_FINGER};

/// Tuning of [`WholeBodyIk`](super::WholeBodyIk). Every field has a default
/// (see [`Default`]); rates are per second and are turned into a fraction per
/// step with the step's `dt`.
#[derive(Debug, Clone, PartialEq)]
pub struct WholeBodyOptions {
    /// Fraction of the fingertip error the step aims to remove (0..=1] before
    /// the speed limits scale it down. Default 1.0: go for the target as fast
    /// as the limits allow.
    pub task_gain: f64,
    /// Damping λ of the least-squares step away from singularities (m).
    /// Default 1 mm.
    pub damping_m: f64,
    /// Damping at and beyond [`hold_condition`](Self::hold_condition) (m);
    /// it grows linearly from `damping_m` between the two condition numbers.
    /// Default 50 mm.
    pub max_damping_m: f64,
    /// Condition number from which the step is slowed (linearly to zero at
    /// `hold_condition`) when it would increase the condition number.
    /// Default 17 (MoveIt Servo's lower singularity threshold).
    pub slowdown_condition: f64,
    /// Condition number at which a step that would increase it is held.
    /// Default 30 (MoveIt Servo's hard stop).
    pub hold_condition: f64,
    /// No joint is moved closer than this to either limit (rad or m); a
    /// joint already inside the margin may only move away from its limit.
    /// Default 0.02.
    pub limit_margin: f64,
    /// Largest speed of each joint (rad/s or m/s), one per joint in `q`
    /// order; `None` (the default) takes the model's `<limit velocity>`, or
    /// `fallback_velocity` where the model leaves it 0.
    pub velocity_limits: Option<Vec<f64>>,
    /// Speed limit of a joint whose model gives none (rad/s). Default 1.0.
    pub fallback_velocity: f64,
    /// Rate (1/s) at which the palm's roll error (its x axis out of the
    /// horizontal) is taken out in the nullspace of the fingertip tasks.
    /// Default 2.0; 0 turns the goal off.
    pub palm_roll_rate: f64,
    /// Rate (1/s) at which inactive fingers move toward `rest_pose`.
    /// Default 2.0; 0 leaves them where they are.
    pub rest_rate: f64,
    /// Joint angles (rad) inactive fingers move toward, per finger `[f][j]`
    /// (e.g. a pose of `models/poses.toml`). Default all 0 (straight).
    pub rest_pose: [[f64; JOINTS_PER_FINGER]; FINGERS],
    /// Below this total residual (m) a step may leave the residual anywhere
    /// below it, so the nullspace goals keep moving once the fingertips are
    /// on target; above it a step never increases the residual. Default
    /// 0.1 mm.
    pub residual_tolerance_m: f64,
    /// How many times a step that would increase the residual is halved
    /// before it is given up (held). Default 8.
    pub max_backtracks: u32,
}

impl Default for WholeBodyOptions {
    /// Gain 1, λ from 1 mm to 50 mm, slow from condition 17, hold at 30,
    /// 0.02 rad margins, the model's speed limits, nullspace rates 2/s, rest
    /// pose straight fingers, 0.1 mm residual tolerance, 8 halvings.
    fn default() -> Self {
        WholeBodyOptions {
            task_gain: 1.0,
            damping_m: 1e-3,
            max_damping_m: 5e-2,
            slowdown_condition: 17.0,
            hold_condition: 30.0,
            limit_margin: 0.02,
            velocity_limits: None,
            fallback_velocity: 1.0,
            palm_roll_rate: 2.0,
            rest_rate: 2.0,
            rest_pose: [[0.0; JOINTS_PER_FINGER]; FINGERS],
            residual_tolerance_m: 1e-4,
            max_backtracks: 8,
        }
    }
}

impl WholeBodyOptions {
    /// Checks every field; `dof` is the robot's joint count.
    pub(crate) fn validate(&self, dof: usize) -> Result<(), WholeBodyError> {
        let bad = |option: &'static str, expected: &'static str| {
            Err(WholeBodyError::BadOption { option, expected })
        };
        let positive = |x: f64| x.is_finite() && x > 0.0;
        let non_negative = |x: f64| x.is_finite() && x >= 0.0;
        if !(positive(self.task_gain) && self.task_gain <= 1.0) {
            return bad("task_gain", "a number in (0, 1]");
        }
        if !positive(self.damping_m)
            || !self.max_damping_m.is_finite()
            || self.max_damping_m < self.damping_m
        {
            return bad(
                "damping_m / max_damping_m",
                "0 < damping_m <= max_damping_m, finite",
            );
        }
        let ordered = self.slowdown_condition >= 1.0
            && self.hold_condition > self.slowdown_condition
            && self.hold_condition.is_finite();
        if !ordered {
            return bad(
                "slowdown_condition / hold_condition",
                "1 <= slowdown_condition < hold_condition, finite",
            );
        }
        if !non_negative(self.limit_margin) {
            return bad("limit_margin", "a finite number >= 0");
        }
        if !positive(self.fallback_velocity) {
            return bad("fallback_velocity", "a finite number > 0");
        }
        if let Some(v) = &self.velocity_limits {
            if v.len() != dof {
                return Err(WholeBodyError::WrongLength {
                    what: "velocity_limits",
                    expected: dof,
                    found: v.len(),
                });
            }
            if !v.iter().all(|&x| positive(x)) {
                return bad("velocity_limits", "every entry a finite number > 0");
            }
        }
        if !non_negative(self.palm_roll_rate) || !non_negative(self.rest_rate) {
            return bad("palm_roll_rate / rest_rate", "finite numbers >= 0");
        }
        if !self.rest_pose.iter().flatten().all(|x| x.is_finite()) {
            return bad("rest_pose", "finite joint angles");
        }
        if !positive(self.residual_tolerance_m) {
            return bad("residual_tolerance_m", "a finite number > 0");
        }
        Ok(())
    }
}

/// Why a step did not move the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HoldReason {
    /// The task Jacobian's condition number is at or above
    /// `hold_condition` and the step would raise it further.
    Singularity,
    /// Every joint that could serve the tasks sits on its limit margin and
    /// the step would push it past.
    JointLimit,
    /// No fraction of the step (down to 2^-max_backtracks) reduced the
    /// fingertip residual: the targets pull against each other or the model
    /// is at a local minimum.
    NoDescent,
}

impl HoldReason {
    /// A short lower-case phrase for a status line ("singularity", ...).
    pub const fn as_str(self) -> &'static str {
        match self {
            HoldReason::Singularity => "singularity",
            HoldReason::JointLimit => "joint limit",
            HoldReason::NoDescent => "no descent",
        }
    }
}

impl fmt::Display for HoldReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What set the step's speed scale when it was below 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Limiter {
    /// The condition number is above `slowdown_condition` and rising.
    Singularity,
    /// A joint would otherwise have crossed its limit margin.
    JointLimit,
    /// A joint would otherwise have exceeded its speed limit over `dt`.
    Velocity,
    /// The full step would have increased the residual, so it was halved.
    Descent,
}

/// The outcome of one [`WholeBodyIk::step`](super::WholeBodyIk::step).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// Distance (m) of each active finger's contact point from its target
    /// after the step; `None` for inactive fingers.
    pub residual_m: [Option<f64>; FINGERS],
    /// Root of the sum of the squared residuals before the step (m).
    pub residual_before_m: f64,
    /// Condition number of the (lever-arm scaled) task Jacobian before the
    /// step; 1 with no active finger, infinite when it is rank deficient.
    pub condition_number: f64,
    /// Manipulability √det(J Jᵀ) of the unscaled task Jacobian before the
    /// step (m^rows per rad^rows); 1 with no active finger.
    pub manipulability: f64,
    /// The damping λ used (m).
    pub damping_m: f64,
    /// Fraction of the unconstrained step taken (0..=1).
    pub speed_scale: f64,
    /// What made `speed_scale` smaller than 1, the tightest of them.
    pub limited_by: Option<Limiter>,
    /// Why the step did not move at all, when that was not because there
    /// was nothing left to do.
    pub hold: Option<HoldReason>,
    /// Largest joint change of the step (rad or m).
    pub max_joint_step: f64,
}

/// A step request that cannot be served (nothing was changed).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WholeBodyError {
    /// A vector has the wrong number of entries.
    #[error("{what} has {found} entries; the robot has {expected} joints, one entry each")]
    WrongLength {
        /// Which vector (`q`, `velocity_limits`).
        what: &'static str,
        /// The robot's joint count.
        expected: usize,
        /// The length given.
        found: usize,
    },
    /// A finger's target has a NaN or infinite coordinate.
    #[error("the target of finger {finger} is not finite; give finite base_link coordinates (m)")]
    NonFiniteTarget {
        /// The finger (0 thumb .. 3 ring).
        finger: usize,
    },
    /// The time step is not a positive finite number of seconds.
    #[error("time step {dt_s} s is not positive and finite; pass the cycle period in s")]
    BadTimeStep {
        /// The time step given (s).
        dt_s: f64,
    },
    /// An option is out of its range.
    #[error("whole-body IK option {option} is out of range: expected {expected}")]
    BadOption {
        /// The option's field name.
        option: &'static str,
        /// What it must be.
        expected: &'static str,
    },
}
