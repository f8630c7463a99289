//! One emulated finger node's physics: four joints, each a first-order
//! position servo with a torque limit and a velocity limit, pulled by an
//! antagonistic tendon pair, loaded by the world's contact torques.
//!
//! Per joint, with τc the contact torque (positive resists flexion):
//! - servo torque τs = clamp(kp·(goal − q), ±τmax) (0 when relaxed);
//! - motion q̇ = clamp((τs − τc) / b, ±vmax), with kp = b / time constant, so
//!   free motion is a first-order lag and a finger pressing on an object
//!   stops where τc has grown to τs: at most τmax, never further in;
//! - the tendons carry the joint-side load τt = τc + b_joint·q̇: flexor
//!   pretension + max(τt, 0)/r, extensor pretension + max(−τt, 0)/r, so the
//!   flexor − extensor difference is τt / r.
//!
//! The integration is explicit, one step per SYNC; it is stable for contact
//! stiffness·lever² · dt / b < 2 (the shipped world: about 0.5 at 250 Hz,
//! 1.2 at 100 Hz).

// Joint-indexed loops over parallel arrays read better than zipped iterators here.
#![allow(clippy::needless_range_loop)]

use kinematics::Robot;

/// Joints per finger.
pub const JOINTS: usize = 4;

/// Servo, tendon and limit parameters of the four joints of one finger.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointParams {
    /// Position limits (rad).
    pub lower_rad: [f64; JOINTS],
    pub upper_rad: [f64; JOINTS],
    /// Largest servo torque (N·m).
    pub max_torque_nm: [f64; JOINTS],
    /// Largest joint speed (rad/s).
    pub max_velocity_rad_s: [f64; JOINTS],
    /// Servo time constant in free motion (s).
    pub time_constant_s: f64,
    /// Drive damping b (N·m·s/rad).
    pub damping: f64,
    /// Part of the damping on the joint side of the tendons (N·m·s/rad).
    pub joint_damping: f64,
    /// Tendon moment arm r (m).
    pub moment_arm_m: f64,
    /// Tension both tendons keep at rest (N).
    pub pretension_n: f64,
    /// Tension above which the node sets its over-force fault bit (N).
    pub over_force_n: f64,
}

impl JointParams {
    /// The parameters of finger `f` of a robot model: limits, efforts and
    /// speeds from the URDF, the rest nominal.
    pub fn from_robot(robot: &Robot, f: usize) -> Self {
        let lim = |j: usize| robot.limits(Robot::finger_joint(f, j));
        let effort = |j: usize| {
            let e = lim(j).effort;
            if e > 0.0 { e } else { 0.5 }
        };
        let speed = |j: usize| {
            let v = lim(j).velocity;
            if v > 0.0 { v.min(6.0) } else { 6.0 }
        };
        Self {
            lower_rad: core::array::from_fn(|j| lim(j).lower),
            upper_rad: core::array::from_fn(|j| lim(j).upper),
            max_torque_nm: core::array::from_fn(effort),
            max_velocity_rad_s: core::array::from_fn(speed),
            ..Self::nominal()
        }
    }

    /// Nominal parameters with the shipped model's finger limits.
    pub fn nominal() -> Self {
        Self {
            lower_rad: [-0.349, -0.175, 0.0, 0.0],
            upper_rad: [0.349, 1.571, 1.745, 1.396],
            max_torque_nm: [0.5, 0.5, 0.4, 0.3],
            max_velocity_rad_s: [6.0; JOINTS],
            time_constant_s: 0.03,
            damping: 0.2,
            joint_damping: 0.002,
            moment_arm_m: 0.008,
            pretension_n: 5.0,
            over_force_n: 150.0,
        }
    }

    /// Servo stiffness kp (N·m/rad).
    pub fn stiffness(&self) -> f64 {
        self.damping / self.time_constant_s
    }
}

/// What the servo drives toward.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// No servo torque.
    Relaxed,
    /// Servo to these angles (rad).
    To([f64; JOINTS]),
}

/// The four joints' state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Joints {
    /// Angles (rad).
    pub q: [f64; JOINTS],
    /// Speeds at the last step (rad/s).
    pub qd: [f64; JOINTS],
    /// Servo torque at the last step (N·m).
    pub servo_nm: [f64; JOINTS],
    /// Flexor and extensor tensions at the last step (N).
    pub flexor_n: [f64; JOINTS],
    pub extensor_n: [f64; JOINTS],
    /// Joints blocked at an angle (fault injection: something in the way
    /// that takes whatever torque the servo puts on it).
    pub blocked: [Option<f64>; JOINTS],
}

impl Joints {
    /// At rest at `q`, tendons at pretension.
    pub fn at(q: [f64; JOINTS], p: &JointParams) -> Self {
        Self {
            q,
            qd: [0.0; JOINTS],
            servo_nm: [0.0; JOINTS],
            flexor_n: [p.pretension_n; JOINTS],
            extensor_n: [p.pretension_n; JOINTS],
            blocked: [None; JOINTS],
        }
    }

    /// The tendon tensions for contact torques `tau_c` at the current speeds.
    pub fn update_tendons(&mut self, p: &JointParams, tau_c: &[f64; JOINTS]) {
        for j in 0..JOINTS {
            // A blocked joint's tendons carry the servo's whole torque.
            let t = if self.blocked[j].is_some() {
                self.servo_nm[j] + tau_c[j]
            } else {
                tau_c[j] + p.joint_damping * self.qd[j]
            };
            self.flexor_n[j] = p.pretension_n + t.max(0.0) / p.moment_arm_m;
            self.extensor_n[j] = p.pretension_n + (-t).max(0.0) / p.moment_arm_m;
        }
    }

    /// Advances by `dt` under `drive` against contact torques `tau_c` (N·m),
    /// then updates the tendon tensions. The joints never leave their limits.
    pub fn step(&mut self, p: &JointParams, drive: Drive, tau_c: &[f64; JOINTS], dt: f64) {
        let kp = p.stiffness();
        for j in 0..JOINTS {
            let tau_s = match drive {
                Drive::Relaxed => 0.0,
                Drive::To(goal) => {
                    (kp * (goal[j] - self.q[j])).clamp(-p.max_torque_nm[j], p.max_torque_nm[j])
                }
            };
            let v = p.max_velocity_rad_s[j];
            let qd = ((tau_s - tau_c[j]) / p.damping).clamp(-v, v);
            let q = match self.blocked[j] {
                Some(at) => at,
                None => (self.q[j] + qd * dt).clamp(p.lower_rad[j], p.upper_rad[j]),
            };
            self.qd[j] = (q - self.q[j]) / dt.max(1e-9);
            self.q[j] = q;
            self.servo_nm[j] = tau_s;
        }
        self.update_tendons(p, tau_c);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_motion_is_a_first_order_lag_to_the_goal() {
        let p = JointParams::nominal();
        let mut j = Joints::at([0.0; 4], &p);
        let goal = [0.1, 0.2, 0.3, 0.2];
        let dt = 0.004;
        for _ in 0..250 {
            j.step(&p, Drive::To(goal), &[0.0; 4], dt);
        }
        for k in 0..4 {
            assert!((j.q[k] - goal[k]).abs() < 1e-3, "joint {k}: {}", j.q[k]);
            assert!((j.flexor_n[k] - p.pretension_n).abs() < 0.1);
        }
    }

    #[test]
    fn goals_past_the_limits_stop_at_the_limits() {
        let p = JointParams::nominal();
        let mut j = Joints::at([0.0; 4], &p);
        for _ in 0..2000 {
            j.step(&p, Drive::To([5.0, 5.0, -5.0, 5.0]), &[0.0; 4], 0.004);
            for k in 0..4 {
                assert!(j.q[k] >= p.lower_rad[k] && j.q[k] <= p.upper_rad[k]);
            }
        }
        assert_eq!(j.q[1], p.upper_rad[1]);
        assert_eq!(j.q[2], p.lower_rad[2]);
    }

    #[test]
    fn pressing_on_a_wall_stops_with_the_torque_saturated_and_the_flexor_loaded() {
        // A stiff wall at q = 0.5 rad on joint 1: τc = k (q − 0.5) beyond it.
        let p = JointParams::nominal();
        let mut j = Joints::at([0.0; 4], &p);
        let k = 8.0;
        let mut tau = [0.0; 4];
        for _ in 0..1000 {
            j.step(&p, Drive::To([0.0, 1.5, 0.0, 0.0]), &tau, 0.004);
            tau[1] = (k * (j.q[1] - 0.5)).max(0.0);
        }
        let stall = 0.5 + p.max_torque_nm[1] / k;
        assert!((j.q[1] - stall).abs() < 2e-3, "stalled at {}", j.q[1]);
        let diff = j.flexor_n[1] - j.extensor_n[1];
        assert!(
            (diff - p.max_torque_nm[1] / p.moment_arm_m).abs() < 1.0,
            "diff {diff}"
        );
        assert_eq!(j.extensor_n[1], p.pretension_n);
    }

    #[test]
    fn a_blocked_joint_stays_and_its_flexor_carries_the_servo_torque() {
        let p = JointParams::nominal();
        let mut j = Joints::at([0.0, 0.3, 0.4, 0.0], &p);
        j.blocked[2] = Some(0.4);
        for _ in 0..500 {
            j.step(&p, Drive::To([0.0, 0.3, 1.5, 0.0]), &[0.0; 4], 0.004);
        }
        assert_eq!(j.q[2], 0.4);
        let diff = j.flexor_n[2] - j.extensor_n[2];
        assert!(
            (diff - p.max_torque_nm[2] / p.moment_arm_m).abs() < 1e-6,
            "diff {diff}"
        );
    }

    #[test]
    fn a_relaxed_joint_yields_to_contact() {
        let p = JointParams::nominal();
        let mut j = Joints::at([0.0, 0.8, 0.0, 0.0], &p);
        j.step(&p, Drive::Relaxed, &[0.0, 0.05, 0.0, 0.0], 0.004);
        assert!(j.q[1] < 0.8);
    }
}
