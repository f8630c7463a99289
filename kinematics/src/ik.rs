//! Fingertip inverse kinematics in the palm frame: damped least squares on one
//! finger's 3×4 position Jacobian, within joint limits.
//!
//! Limits are kept by clamping every iterate and by freezing a joint that sits
//! on a bound the step would push it past (so the remaining joints take up the
//! motion instead of the step being lost to the clamp). The damping adapts
//! (Levenberg–Marquardt style): halved after a step that reduces the error,
//! raised after one that does not. If the caller's seed ends in a local
//! minimum, a few fixed seeds spread over the joint ranges are tried before
//! reporting the target unreachable. Fixed-size maths only: no allocation.

use nalgebra::{Matrix3, Point3, Vector3, Vector4};

use crate::error::IkError;
use crate::model::{JointLimit, Robot};
use crate::{FINGERS, JOINTS_PER_FINGER};

/// Tuning of [`Robot::fingertip_ik_with`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkOptions {
    /// A solution is accepted when the fingertip is this close to the target (m).
    pub tolerance_m: f64,
    /// Iterations per start (the caller's seed, then each fallback seed).
    pub max_iterations: usize,
    /// Initial damping λ (m); larger is slower but steadier near singularities.
    pub damping_m: f64,
    /// Largest change of any joint in one iteration (rad).
    pub max_step_rad: f64,
    /// Iteration stops once the error is below this (m), well inside the
    /// tolerance: the default polishes to 0.1 µm; a servo loop that solves
    /// every cycle from the last cycle's answer can stop far sooner.
    pub converged_m: f64,
    /// Whether to try the fallback seeds when the caller's seed fails (a
    /// servo loop tracking a checked path does not need them).
    pub fallback_seeds: bool,
}

impl Default for IkOptions {
    /// 0.5 mm tolerance, 100 iterations per start, λ = 10 mm, 0.25 rad
    /// steps, polished to 0.1 µm, fallback seeds on.
    fn default() -> Self {
        IkOptions {
            tolerance_m: 5e-4,
            max_iterations: 100,
            damping_m: 1e-2,
            max_step_rad: 0.25,
            converged_m: 1e-7,
            fallback_seeds: true,
        }
    }
}

impl IkOptions {
    /// Tuning for a servo loop that solves every cycle, seeded with the last
    /// cycle's answer along a path already checked reachable: the target
    /// moves a fraction of a millimetre per cycle, so light damping, a 1 µm
    /// stop, at most 8 iterations and no fallback seeds.
    pub const fn tracking() -> Self {
        IkOptions {
            tolerance_m: 5e-4,
            max_iterations: 8,
            damping_m: 1e-3,
            max_step_rad: 0.25,
            converged_m: 1e-6,
            fallback_seeds: false,
        }
    }
}

/// Fractions of each joint's range used as fallback seeds.
const FALLBACK_SEEDS: [f64; 3] = [0.5, 0.2, 0.8];

impl Robot {
    /// Joint angles (rad, within limits) that put finger `f`'s tip on
    /// `target_in_palm` (m, palm frame) within 0.5 mm, starting from `seed`.
    /// The finger is redundant (four joints for three coordinates); descent
    /// starts at the seed, so the answer is usually the solution near it.
    pub fn fingertip_ik(
        &self,
        f: usize,
        target_in_palm: &Point3<f64>,
        seed: &[f64; JOINTS_PER_FINGER],
    ) -> Result<[f64; JOINTS_PER_FINGER], IkError> {
        self.fingertip_ik_with(f, target_in_palm, seed, &IkOptions::default())
    }

    /// [`Robot::fingertip_ik`] with explicit tuning.
    pub fn fingertip_ik_with(
        &self,
        f: usize,
        target_in_palm: &Point3<f64>,
        seed: &[f64; JOINTS_PER_FINGER],
        options: &IkOptions,
    ) -> Result<[f64; JOINTS_PER_FINGER], IkError> {
        if f >= FINGERS {
            return Err(IkError::NoSuchFinger { finger: f });
        }
        if !target_in_palm.coords.iter().all(|v| v.is_finite()) {
            return Err(IkError::NonFiniteTarget { finger: f });
        }
        let limits: [JointLimit; JOINTS_PER_FINGER] =
            std::array::from_fn(|j| self.limits(Robot::finger_joint(f, j)));
        let mut best = (f64::INFINITY, *seed);
        let fallbacks = if options.fallback_seeds {
            &FALLBACK_SEEDS[..]
        } else {
            &[]
        };
        let starts = std::iter::once(*seed).chain(fallbacks.iter().map(|&frac| {
            std::array::from_fn(|j| {
                let l = &limits[j];
                l.lower + frac * (l.upper - l.lower)
            })
        }));
        for start in starts {
            let (q, err) = self.solve_from(f, target_in_palm, &start, &limits, options);
            if err < best.0 {
                best = (err, q);
            }
            if err <= options.tolerance_m {
                return Ok(q);
            }
        }
        let (residual_m, mut q) = best;
        self.clamp_finger(f, &mut q);
        Err(IkError::Unreachable {
            finger: f,
            residual_m,
            tolerance_m: options.tolerance_m,
            best: q,
        })
    }

    /// One damped-least-squares descent; returns the final angles and error (m).
    fn solve_from(
        &self,
        f: usize,
        target: &Point3<f64>,
        seed: &[f64; JOINTS_PER_FINGER],
        limits: &[JointLimit; JOINTS_PER_FINGER],
        options: &IkOptions,
    ) -> ([f64; JOINTS_PER_FINGER], f64) {
        let mut q = *seed;
        self.clamp_finger(f, &mut q);
        let (p, mut jac) = self.fingertip_and_jacobian_in_palm(f, &q);
        let mut e = target - p;
        let mut err = e.norm();
        let mut lambda = options.damping_m;
        for _ in 0..options.max_iterations {
            if err < options.converged_m || !err.is_finite() {
                break;
            }
            let dq = limited_dls_step(&jac, &e, lambda, &q, limits, options.max_step_rad);
            let mut q_new = [0.0; JOINTS_PER_FINGER];
            for j in 0..JOINTS_PER_FINGER {
                q_new[j] = limits[j].clamp(q[j] + dq[j]);
            }
            let (p_new, jac_new) = self.fingertip_and_jacobian_in_palm(f, &q_new);
            let e_new = target - p_new;
            let err_new = e_new.norm();
            if err_new < err {
                (q, jac, e, err) = (q_new, jac_new, e_new, err_new);
                lambda = (lambda * 0.5).max(1e-6);
            } else {
                lambda *= 4.0;
                if lambda > 10.0 {
                    break; // no descent direction left within limits
                }
            }
        }
        (q, err)
    }
}

/// The damped least-squares step Jᵀ (J Jᵀ + λ² I)⁻¹ e, with joints that sit
/// on a bound the step would cross taken out, scaled so no joint moves more
/// than `max_step` rad.
fn limited_dls_step(
    jac: &nalgebra::Matrix3x4<f64>,
    e: &Vector3<f64>,
    lambda: f64,
    q: &[f64; JOINTS_PER_FINGER],
    limits: &[JointLimit; JOINTS_PER_FINGER],
    max_step: f64,
) -> Vector4<f64> {
    const AT_BOUND: f64 = 1e-9;
    let mut free = [true; JOINTS_PER_FINGER];
    let mut dq = Vector4::zeros();
    for _ in 0..=JOINTS_PER_FINGER {
        let mut jf = *jac;
        for (j, is_free) in free.iter().enumerate() {
            if !is_free {
                jf.column_mut(j).fill(0.0);
            }
        }
        let a = jf * jf.transpose() + Matrix3::identity() * (lambda * lambda);
        let Some(chol) = a.cholesky() else {
            return Vector4::zeros();
        };
        dq = jf.transpose() * chol.solve(e);
        let mut changed = false;
        for j in 0..JOINTS_PER_FINGER {
            let l = &limits[j];
            let pushes_out = (q[j] <= l.lower + AT_BOUND && dq[j] < 0.0)
                || (q[j] >= l.upper - AT_BOUND && dq[j] > 0.0);
            if free[j] && pushes_out {
                free[j] = false;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    let largest = dq.amax();
    if largest > max_step {
        dq *= max_step / largest;
    }
    dq
}
