//! PUMA 560 kinematics: standard Denavit–Hartenberg forward kinematics, the
//! closed-form inverse kinematics (Paul & Zhang's decomposition as used in
//! Corke's `ikine560`), the arm configurations (lefty/righty, above/below,
//! flip/noflip) and the joint limits.
//!
//! It lives in the bridge crate because both sides of the VAL-II link need
//! it: the emulated controller turns Cartesian locations into joint motion,
//! and the bridge turns the poses it reads back into a tool direction.
//!
//! Frames: the base frame is `base_link` of the project's URDF (z up, the
//! shoulder [`SHOULDER_HEIGHT_M`] above it). The flange frame is DH frame 6
//! (d6 = 0), whose origin is the wrist centre and whose z axis is the tool
//! approach direction (out of the flange, along the fingers).
//!
//! The constants here are the arm's one source of geometry: the arm joints
//! of the project's URDF (`models/dexhand_puma560.urdf`, which the hand, the
//! world and the supervisor load through `kinematics`) are generated from
//! them by [`urdf::arm_joints`] (see there for how to regenerate).

use core::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Link lengths a (m), standard DH (Corke's `Puma560`).
pub const DH_A: [f64; 6] = [0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0];
/// Link offsets d (m).
pub const DH_D: [f64; 6] = [0.0, 0.0, 0.15005, 0.4318, 0.0, 0.0];
/// Link twists α (rad).
pub const DH_ALPHA: [f64; 6] = [FRAC_PI_2, 0.0, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, 0.0];
/// Height of the shoulder (joints 1 and 2 intersect there) above `base_link`, m.
pub const SHOULDER_HEIGHT_M: f64 = 0.6718;
/// Joint limits (deg), Corke's `qlim`.
pub const LIMITS_DEG: [(f64, f64); 6] = [
    (-160.0, 160.0),
    (-45.0, 225.0),
    (-225.0, 45.0),
    (-110.0, 170.0),
    (-100.0, 100.0),
    (-266.0, 266.0),
];
/// Largest joint speeds at 100 % SPEED, rad/s (nominal figures for a PUMA
/// 560, not datasheet values).
pub const MAX_JOINT_SPEED_RAD_S: [f64; 6] = [2.0, 2.0, 2.0, 4.0, 4.0, 4.0];
/// Joint effort limits, N·m (nominal, written into the model's `<limit>`).
pub const EFFORT_LIMIT_NM: [f64; 6] = [97.6, 186.4, 89.4, 24.2, 20.1, 21.3];

/// Joint angles, rad.
pub type Joints = [f64; 6];

/// The arm configuration that picks one of the up to eight IK solutions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Config {
    /// RIGHTY (true) or LEFTY: the wrist centre in front of (true) or behind
    /// the shoulder along link 1's x axis, like a right or a left human arm.
    pub righty: bool,
    /// ABOVE (true) or BELOW: the elbow above or below the line from the
    /// shoulder to the wrist centre.
    pub above: bool,
    /// NOFLIP (true: joint 5 ≥ 0) or FLIP (joint 5 < 0).
    pub noflip: bool,
}

impl Config {
    /// Every configuration.
    pub const ALL: [Config; 8] = {
        let mut all = [Config {
            righty: true,
            above: true,
            noflip: true,
        }; 8];
        let mut i = 0;
        while i < 8 {
            all[i] = Config {
                righty: i & 1 == 0,
                above: i & 2 == 0,
                noflip: i & 4 == 0,
            };
            i += 1;
        }
        all
    };

    /// VAL-II style name (`RIGHTY ABOVE NOFLIP`).
    pub fn name(&self) -> String {
        format!(
            "{} {} {}",
            if self.righty { "RIGHTY" } else { "LEFTY" },
            if self.above { "ABOVE" } else { "BELOW" },
            if self.noflip { "NOFLIP" } else { "FLIP" }
        )
    }
}

/// Why a pose has no joint solution.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum IkError {
    /// The wrist centre is farther than the arm reaches, or inside the
    /// shoulder offset column.
    #[error("the wrist centre is out of the arm's reach")]
    OutOfReach,
    /// The solution of the requested configuration puts a joint outside its limits.
    #[error("joint {joint} would be at {angle_deg:.1}°, outside its limits {lower}..{upper}°")]
    JointLimit {
        /// Joint number, 1..6.
        joint: usize,
        /// The angle the solution needs, deg.
        angle_deg: f64,
        /// Lower limit, deg.
        lower: f64,
        /// Upper limit, deg.
        upper: f64,
    },
    /// A non-finite pose.
    #[error("the pose is not a finite number")]
    NotFinite,
}

fn dh(theta: f64, i: usize) -> Matrix4<f64> {
    let (st, ct) = theta.sin_cos();
    let (sa, ca) = DH_ALPHA[i].sin_cos();
    let (a, d) = (DH_A[i], DH_D[i]);
    Matrix4::new(
        ct,
        -st * ca,
        st * sa,
        a * ct,
        st,
        ct * ca,
        -ct * sa,
        a * st,
        0.0,
        sa,
        ca,
        d,
        0.0,
        0.0,
        0.0,
        1.0,
    )
}

fn to_iso(m: &Matrix4<f64>) -> Isometry3<f64> {
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Isometry3::from_parts(Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]), rot)
}

fn chain(q: &Joints, n: usize) -> Matrix4<f64> {
    let mut t = Matrix4::identity();
    t[(2, 3)] = SHOULDER_HEIGHT_M;
    for (i, &qi) in q.iter().enumerate().take(n) {
        t *= dh(qi, i);
    }
    t
}

/// Flange pose in the base frame for joint angles `q` (rad).
pub fn forward(q: &Joints) -> Isometry3<f64> {
    to_iso(&chain(q, 6))
}

/// Elbow (DH frame 2 origin) position in the base frame, m.
fn elbow(q: &Joints) -> Vector3<f64> {
    chain(q, 2).fixed_view::<3, 1>(0, 3).into_owned()
}

/// The configuration joint angles `q` are in.
pub fn config_of(q: &Joints) -> Config {
    let w = forward(q).translation.vector;
    let (s1, c1) = q[0].sin_cos();
    let h = w.z - SHOULDER_HEIGHT_M;
    // Radial distance of the wrist along link 1's x axis.
    let rho = w.x * c1 + w.y * s1;
    let e = elbow(q);
    let (eh, ez) = (e.x * c1 + e.y * s1, e.z - SHOULDER_HEIGHT_M);
    let cross = rho * ez - h * eh;
    let righty = rho >= 0.0;
    Config {
        righty,
        above: if righty { cross > 0.0 } else { cross < 0.0 },
        noflip: wrap(q[4]) >= 0.0,
    }
}

/// `x` wrapped into (−π, π].
pub fn wrap(x: f64) -> f64 {
    let y = x.rem_euclid(2.0 * PI);
    if y > PI { y - 2.0 * PI } else { y }
}

/// Whether `q` is within the joint limits (with 1e-9 rad of slack).
pub fn within_limits(q: &Joints) -> bool {
    q.iter()
        .zip(LIMITS_DEG)
        .all(|(&x, (lo, hi))| x >= lo.to_radians() - 1e-9 && x <= hi.to_radians() + 1e-9)
}

/// The representative of angle `x` (mod 2π) inside joint `i`'s limits that
/// is nearest `near`.
fn fit(i: usize, x: f64, near: f64) -> Result<f64, IkError> {
    let (lo, hi) = LIMITS_DEG[i];
    let (lo_r, hi_r) = (lo.to_radians() - 1e-9, hi.to_radians() + 1e-9);
    let base = wrap(x);
    (-2..=2)
        .map(|k| base + f64::from(k) * 2.0 * PI)
        .filter(|c| *c >= lo_r && *c <= hi_r)
        .min_by(|a, b| (a - near).abs().total_cmp(&(b - near).abs()))
        .ok_or(IkError::JointLimit {
            joint: i + 1,
            angle_deg: base.to_degrees(),
            lower: lo,
            upper: hi,
        })
}

/// Inverse kinematics: joint angles in configuration `cfg` that put the
/// flange at `pose`, each angle the representative within its limits that is
/// nearest `near` (pass the current joints so that joints 4 and 6 do not
/// unwind needlessly). At the wrist singularity (joint 5 = 0) joint 4 keeps
/// `near[3]`.
pub fn inverse(pose: &Isometry3<f64>, cfg: Config, near: &Joints) -> Result<Joints, IkError> {
    let p = pose.translation.vector;
    let r = pose.rotation.to_rotation_matrix().into_inner();
    if !p.iter().chain(r.iter()).all(|v| v.is_finite()) {
        return Err(IkError::NotFinite);
    }
    let (a2, a3, d3, d4) = (DH_A[1], DH_A[2], DH_D[2], DH_D[3]);
    let (px, py, pz) = (p.x, p.y, p.z - SHOULDER_HEIGHT_M);

    // Joint 1: the wrist lies d3 to the side of link 1's x axis.
    let r_xy = px.hypot(py);
    if r_xy < d3 {
        return Err(IkError::OutOfReach);
    }
    let phi = py.atan2(px);
    let offset = (d3 / r_xy).asin();
    let q1 = if cfg.righty {
        phi + offset
    } else {
        phi + PI - offset
    };
    let (s1, c1) = q1.sin_cos();
    let rho = px * c1 + py * s1;

    // Joints 2 and 3: the planar two-link problem in link 1's plane.
    let k = (rho * rho + pz * pz - a2 * a2 - a3 * a3 - d4 * d4) / (2.0 * a2);
    let r3 = a3.hypot(d4);
    if k.abs() > r3 {
        return Err(IkError::OutOfReach);
    }
    let beta = d4.atan2(a3);
    let gamma = (k / r3).acos();
    let mut arm = None;
    for q3 in [gamma - beta, -gamma - beta] {
        let (s3, c3) = q3.sin_cos();
        let vx = a2 + a3 * c3 - d4 * s3;
        let vy = a3 * s3 + d4 * c3;
        let q2 = pz.atan2(rho) - vy.atan2(vx);
        let trial = [q1, q2, q3, 0.0, 0.0, 0.0];
        let c = config_of(&trial);
        if c.above == cfg.above || (gamma.abs() < 1e-12) {
            arm = Some((q2, q3));
            break;
        }
    }
    let (q2, q3) = arm.ok_or(IkError::OutOfReach)?;

    // Joints 4..6: R36 = Rz(q4)·Ry(−q5)·Rz(q6).
    let r03 = chain(&[q1, q2, q3, 0.0, 0.0, 0.0], 3)
        .fixed_view::<3, 3>(0, 0)
        .into_owned();
    let m = r03.transpose() * r;
    let s5 = m[(0, 2)].hypot(m[(1, 2)]);
    let (q4, q5, q6) = if s5 < 1e-9 {
        // Singular wrist: only q4 + q6 matters (q5 = 0, or π which the limits forbid).
        let sum = m[(1, 0)].atan2(m[(0, 0)]);
        (near[3], 0.0, sum - near[3])
    } else if cfg.noflip {
        (
            (-m[(1, 2)]).atan2(-m[(0, 2)]),
            s5.atan2(m[(2, 2)]),
            (-m[(2, 1)]).atan2(m[(2, 0)]),
        )
    } else {
        (
            m[(1, 2)].atan2(m[(0, 2)]),
            (-s5).atan2(m[(2, 2)]),
            m[(2, 1)].atan2(-m[(2, 0)]),
        )
    };
    let raw = [q1, q2, q3, q4, q5, q6];
    let mut q = [0.0; 6];
    for i in 0..6 {
        q[i] = fit(i, raw[i], near[i])?;
    }
    Ok(q)
}

/// VAL orientation angles O, A, T (rad) as a rotation: in this project they
/// are Z–Y–Z Euler angles, R = Rz(O)·Ry(A)·Rz(T) (Corke's `eul2r`); the hand
/// pointing straight down is A = 180°.
pub fn oat_to_rotation(oat: [f64; 3]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), oat[0])
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), oat[1])
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), oat[2])
}

/// O, A, T (rad) of a rotation, A in [0, π]. At A = 0 or π (where only
/// O ± T is defined) O is 0.
pub fn rotation_to_oat(q: &UnitQuaternion<f64>) -> [f64; 3] {
    let r = q.to_rotation_matrix().into_inner();
    let s = r[(0, 2)].hypot(r[(1, 2)]);
    if s > 1e-9 {
        [
            r[(1, 2)].atan2(r[(0, 2)]),
            s.atan2(r[(2, 2)]),
            r[(2, 1)].atan2(-r[(2, 0)]),
        ]
    } else if r[(2, 2)] > 0.0 {
        [0.0, 0.0, r[(1, 0)].atan2(r[(0, 0)])]
    } else {
        [0.0, PI, r[(1, 0)].atan2(r[(1, 1)])]
    }
}

/// Pose from a position (m) and O, A, T (rad).
pub fn pose_from(pos_m: [f64; 3], oat: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(pos_m[0], pos_m[1], pos_m[2]),
        oat_to_rotation(oat),
    )
}

pub mod urdf;

#[cfg(test)]
mod tests;
