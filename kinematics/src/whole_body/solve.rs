//! The numerical parts of one whole-body IK step: the task Jacobians and
//! their conditioning, the nullspace goals, the damped least-squares solve
//! with joints on their margins taken out, and the uniform scale that keeps
//! margins and speed limits. `mod.rs` strings them together.

use nalgebra::{Point3, Vector3};

use super::{
    AT_BOUND, FINGERS, Limiter, NULLSPACE_EPS, PALM_POINT, ROLL_DAMPING, TaskMat, TaskVec,
    WholeBodyIk,
};
use crate::JOINTS_PER_FINGER;
use crate::model::Robot;

impl WholeBodyIk {
    /// The largest fraction (≤ 1) of `dq` that keeps every joint within its
    /// margins and speed limit over `dt_s`, what set it, and the largest
    /// joint change of the full `dq`.
    pub(super) fn limit_scale(&self, dt_s: f64) -> (f64, Option<Limiter>, f64) {
        let (mut scale, mut limited_by, mut largest) = (1.0, None, 0.0f64);
        for (j, &d) in self.dq.iter().enumerate() {
            largest = largest.max(d.abs());
            let room = if d > 0.0 {
                self.hi[j] - self.q0[j]
            } else {
                self.lo[j] - self.q0[j]
            };
            if d != 0.0 && room / d < scale {
                (scale, limited_by) = ((room / d).max(0.0), Some(Limiter::JointLimit));
            }
            let speed = self.vel[j] * dt_s;
            if d.abs() * scale > speed {
                (scale, limited_by) = (speed / d.abs(), Some(Limiter::Velocity));
            }
        }
        (scale, limited_by, largest)
    }

    /// q1 = q0 + scale · dq, kept within the joint limits against rounding.
    pub(super) fn set_candidate(&mut self, scale: f64) {
        for j in 0..self.q1.len() {
            let x = self.q0[j] + scale * self.dq[j];
            let l = self.robot.limits(j);
            self.q1[j] = x.clamp(l.lower, l.upper);
        }
    }

    /// Total residual (m) of the active targets at the current frames.
    pub(super) fn residual(&self, targets: &[Option<Point3<f64>>; FINGERS]) -> f64 {
        (0..FINGERS)
            .filter_map(|f| {
                targets[f].map(|t| (t - self.contact_in(&self.frames, f)).norm_squared())
            })
            .sum::<f64>()
            .sqrt()
    }

    /// FK at q0 and the task Jacobians.
    pub(super) fn load_task(&mut self, active: &[bool; FINGERS]) {
        self.robot.forward_into(&self.q0, &mut self.frames);
        self.load_task_at_frames(active);
    }

    /// The scaled and unscaled transposed task Jacobians at the current
    /// frames (inactive fingers' columns zero).
    pub(super) fn load_task_at_frames(&mut self, active: &[bool; FINGERS]) {
        self.robot
            .jacobian_into(&self.frames, &self.points, &mut self.jac);
        for (f, &on) in active.iter().enumerate() {
            for r in 0..3 {
                let c = 3 * f + r;
                for j in 0..self.lever.len() {
                    let v = if on { self.jac[(6 * f + r, j)] } else { 0.0 };
                    self.jt_raw[(j, c)] = v;
                    self.jt[(j, c)] = v * self.lever_inv(j);
                }
            }
        }
    }

    pub(super) fn lever_inv(&self, j: usize) -> f64 {
        1.0 / self.lever[j]
    }

    /// (condition number of J̃, √det(J Jᵀ)) for the active rows.
    pub(super) fn conditioning(&self, active: &[bool; FINGERS]) -> (f64, f64) {
        if !active.iter().any(|&a| a) {
            return (1.0, 1.0);
        }
        let mut g = TaskMat::zeros();
        self.jt.tr_mul_to(&self.jt, &mut g);
        let mut g_raw = TaskMat::zeros();
        self.jt_raw.tr_mul_to(&self.jt_raw, &mut g_raw);
        for f in (0..FINGERS).filter(|&f| !active[f]) {
            for r in 3 * f..3 * f + 3 {
                // Decoupled sentinel rows: eigenvalue −1 for the condition
                // number, 1 for the determinant.
                g[(r, r)] = -1.0;
                g_raw[(r, r)] = 1.0;
            }
        }
        let eig = g.symmetric_eigenvalues();
        let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
        for &v in eig.iter().filter(|&&v| v > -0.5) {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        let kappa = if lo > 0.0 && hi.is_finite() {
            (hi / lo).sqrt()
        } else {
            f64::INFINITY
        };
        let manip = match g_raw.cholesky() {
            Some(c) => c.l_dirty().diagonal().iter().product::<f64>().abs(),
            None => 0.0,
        };
        (kappa, manip)
    }

    /// The nullspace goals as a scaled joint motion `y_goal` (dq = L⁻¹ y):
    /// palm roll level and inactive fingers toward the rest pose.
    pub(super) fn nullspace_goals(&mut self, active: &[bool; FINGERS], dt_s: f64) {
        let n = self.lever.len();
        self.y_goal.fill(0.0);
        let roll_k = (self.options.palm_roll_rate * dt_s).min(1.0);
        if roll_k > 0.0 {
            let x = self.frames.link(self.points[PALM_POINT].0).rotation * Vector3::x();
            let h = x.z;
            // d(x·ẑ)/dt = ω · (x × ẑ); ω's Jacobian rows are the palm's angular rows.
            let axis = x.cross(&Vector3::z());
            let row = 6 * PALM_POINT + 3;
            let mut norm2 = 0.0;
            for j in 0..n {
                let jr = (axis.x * self.jac[(row, j)]
                    + axis.y * self.jac[(row + 1, j)]
                    + axis.z * self.jac[(row + 2, j)])
                    / self.lever[j];
                self.y_goal[j] = jr;
                norm2 += jr * jr;
            }
            // Damped (μ² = ROLL_DAMPING) so a palm whose roll no joint can
            // change asks for no motion rather than a huge one.
            let k = -roll_k * h / (norm2 + ROLL_DAMPING);
            self.y_goal.scale_mut(k);
        }
        let rest_k = (self.options.rest_rate * dt_s).min(1.0);
        for f in (0..FINGERS).filter(|&f| !active[f]) {
            for jj in 0..JOINTS_PER_FINGER {
                let j = Robot::finger_joint(f, jj);
                let target = self.options.rest_pose[f][jj].clamp(self.lo[j], self.hi[j]);
                self.y_goal[j] += rest_k * (target - self.q0[j]) * self.lever[j];
            }
        }
    }

    /// The step direction dq with joints on their margins taken out.
    pub(super) fn solve_with_limits(&mut self, active: &[bool; FINGERS], e: &TaskVec, lambda: f64) {
        let n = self.lever.len();
        self.frozen.fill(false);
        for _ in 0..=n {
            self.jt_free.copy_from(&self.jt);
            for j in (0..n).filter(|&j| self.frozen[j]) {
                self.jt_free.row_mut(j).fill(0.0);
            }
            let mut a = TaskMat::zeros();
            self.jt_free.tr_mul_to(&self.jt_free, &mut a);
            let mut b = a;
            for (f, &on) in active.iter().enumerate() {
                for r in 3 * f..3 * f + 3 {
                    let (da, db) = if on {
                        (lambda * lambda, NULLSPACE_EPS)
                    } else {
                        (1.0, 1.0)
                    };
                    a[(r, r)] += da;
                    b[(r, r)] += db;
                }
            }
            self.y_task.fill(0.0);
            if let Some(c) = a.cholesky() {
                let w = c.solve(e);
                self.jt_free.mul_to(&w, &mut self.y_task);
            }
            // Nullspace part: y_null = z − J̃ᵀ (J̃ J̃ᵀ + ε)⁻¹ J̃ z over free joints.
            for j in 0..n {
                self.y_null[j] = if self.frozen[j] { 0.0 } else { self.y_goal[j] };
            }
            let mut v = TaskVec::zeros();
            self.jt_free.tr_mul_to(&self.y_null, &mut v);
            if let Some(c) = b.cholesky() {
                let w = c.solve(&v);
                self.y_null.gemv(-1.0, &self.jt_free, &w, 1.0);
            } else {
                self.y_null.fill(0.0);
            }
            let mut changed = false;
            for j in 0..n {
                let d = (self.y_task[j] + self.y_null[j]) / self.lever[j];
                let d = if d.is_finite() && !self.frozen[j] {
                    d
                } else {
                    0.0
                };
                self.dq[j] = d;
                let pushes_out = (self.q0[j] <= self.lo[j] + AT_BOUND && d < 0.0)
                    || (self.q0[j] >= self.hi[j] - AT_BOUND && d > 0.0);
                if pushes_out {
                    self.frozen[j] = true;
                    changed = true;
                }
            }
            if !changed {
                return;
            }
        }
        self.dq.fill(0.0);
    }
}

/// Finger `f`'s contact point: the tip frame, or for the thumb the tip point
/// mirrored through the distal link's axis (its outer face).
pub(super) fn contact_of(robot: &Robot, f: usize) -> (usize, Point3<f64>) {
    let tip = robot.tip_link(f);
    if f != 0 {
        return (tip, Point3::origin());
    }
    let distal = robot.parent_link(tip).unwrap_or(tip);
    let t = robot.links[tip].origin.translation.vector;
    (distal, Point3::new(t.x, -t.y, t.z))
}

/// Lever arm ℓⱼ of every joint at mid-range: the largest norm of its
/// Jacobian column over the contact points; 1 for a joint that moves none.
pub(super) fn lever_arms(robot: &Robot, points: &[(usize, Point3<f64>); FINGERS + 1]) -> Vec<f64> {
    let q: Vec<f64> = (0..robot.dof())
        .map(|j| {
            let l = robot.limits(j);
            if l.lower.is_finite() && l.upper.is_finite() {
                0.5 * (l.lower + l.upper)
            } else {
                0.0
            }
        })
        .collect();
    let jac = robot.jacobian(&q, &points[..FINGERS]);
    (0..robot.dof())
        .map(|j| {
            let l = (0..FINGERS)
                .map(|f| jac.fixed_view::<3, 1>(6 * f, j).norm())
                .fold(0.0, f64::max);
            if l > 1e-6 { l } else { 1.0 }
        })
        .collect()
}
