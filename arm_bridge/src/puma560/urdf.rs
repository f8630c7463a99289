//! The arm joints of the project's URDF, generated from the DH parameters,
//! shoulder height, joint limits, speeds and efforts of [`super`], so the
//! arm's geometry has one source. The model file holds the generated text
//! between [`BEGIN`] and [`END`]; the links (masses, shapes) around it are
//! written by hand. After changing a constant, regenerate the block with
//! `cargo run -p arm_bridge --example arm_urdf -- --write`; a test fails
//! while the file and the constants disagree.
//!
//! URDF link `puma_linkI` is DH frame I-1 turned by joint I about its own
//! z; the origin of joint I+1 carries link I's DH transform
//! Tz(d) Tx(a) Rx(α), i.e. `xyz="a 0 d" rpy="α 0 0"`; joint 1's origin is
//! the shoulder height; `puma_flange` is DH frame 6.

use std::fmt::Write;

use super::{
    DH_A, DH_ALPHA, DH_D, EFFORT_LIMIT_NM, LIMITS_DEG, MAX_JOINT_SPEED_RAD_S, SHOULDER_HEIGHT_M,
};

/// The line that opens the generated block in the model file.
pub const BEGIN: &str = "  <!-- BEGIN arm joints: generated from arm_bridge::puma560 by its arm_urdf example; do not edit -->";
/// The line that closes it.
pub const END: &str = "  <!-- END arm joints -->";

/// The generated block: [`BEGIN`], the six arm joints, the flange link and
/// its fixed joint, [`END`], one element per line, each line ending in `\n`.
pub fn arm_joints() -> String {
    let mut out = String::new();
    let _ = writeln!(out, "{BEGIN}");
    for i in 0..6 {
        let parent = if i == 0 {
            "base_link".to_string()
        } else {
            format!("puma_link{i}")
        };
        let (xyz, alpha) = origin_of_joint(i);
        let (lo, hi) = LIMITS_DEG[i];
        let _ = write!(
            out,
            "  <joint name=\"puma_j{n}\" type=\"revolute\">\n    <parent link=\"{parent}\"/>\n    <child link=\"puma_link{n}\"/>\n    <origin xyz=\"{} {} {}\" rpy=\"{alpha} 0 0\"/>\n    <axis xyz=\"0 0 1\"/>\n    <limit lower=\"{}\" upper=\"{}\" effort=\"{}\" velocity=\"{}\"/>\n  </joint>\n",
            xyz[0],
            xyz[1],
            xyz[2],
            lo.to_radians(),
            hi.to_radians(),
            EFFORT_LIMIT_NM[i],
            MAX_JOINT_SPEED_RAD_S[i],
            n = i + 1,
        );
    }
    let (xyz, alpha) = ([DH_A[5], 0.0, DH_D[5]], DH_ALPHA[5]);
    let _ = write!(
        out,
        "  <link name=\"puma_flange\"/>\n  <joint name=\"puma_flange_joint\" type=\"fixed\">\n    <parent link=\"puma_link6\"/>\n    <child link=\"puma_flange\"/>\n    <origin xyz=\"{} {} {}\" rpy=\"{alpha} 0 0\"/>\n  </joint>\n",
        xyz[0], xyz[1], xyz[2],
    );
    let _ = writeln!(out, "{END}");
    out
}

/// Origin (xyz, roll) of joint `i` (0-based): the shoulder for joint 0,
/// else link i-1's DH transform.
fn origin_of_joint(i: usize) -> ([f64; 3], f64) {
    if i == 0 {
        ([0.0, 0.0, SHOULDER_HEIGHT_M], 0.0)
    } else {
        ([DH_A[i - 1], 0.0, DH_D[i - 1]], DH_ALPHA[i - 1])
    }
}

/// `model` with its generated block replaced by [`arm_joints`]; `None` when
/// the model has no such block.
pub fn regenerate(model: &str) -> Option<String> {
    let start = model.find(BEGIN)?;
    let end_line = model[start..].find(END)? + start;
    let after = model[end_line..]
        .find('\n')
        .map_or(model.len(), |n| end_line + n + 1);
    Some(format!(
        "{}{}{}",
        &model[..start],
        arm_joints(),
        &model[after..]
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_model_carries_the_arm_joints_these_constants_generate() {
        let path = kinematics::project_path("models/dexhand_puma560.urdf");
        let model = std::fs::read_to_string(&path).unwrap();
        let regenerated = regenerate(&model).expect("the model has the generated arm block");
        assert!(
            regenerated == model,
            "{} is out of date with arm_bridge::puma560: run `cargo run -p arm_bridge --example arm_urdf -- --write`",
            path.display()
        );
    }

    #[test]
    fn regenerating_replaces_only_the_block() {
        let model = format!("<robot>\n{BEGIN}\nold\n{END}\n  <link name=\"palm\"/>\n</robot>\n");
        let out = regenerate(&model).unwrap();
        assert!(
            out.starts_with("<robot>\n") && out.ends_with("  <link name=\"palm\"/>\n</robot>\n")
        );
        assert!(out.contains("<joint name=\"puma_j6\"") && !out.contains("old"));
        assert_eq!(regenerate("<robot/>"), None);
    }
}
