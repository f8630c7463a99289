//! The pose library (`models/poses.toml`): named hand poses, each the four
//! joint angles of every finger, written in degrees and held in rad. Loaded
//! once at start-up and checked against the robot model's joint limits, so a
//! pose can never command a joint past its stop.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use shm_layout::hand::FingerJoints;

/// Finger names as the file writes them, by index.
pub const FINGER_NAMES: [&str; 4] = ["thumb", "index", "middle", "ring"];

/// Why a pose library cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum PoseError {
    /// The file could not be read.
    #[error("pose library {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not TOML of the expected shape.
    #[error("pose library {file}: {detail}")]
    Syntax {
        /// The file.
        file: String,
        /// The parser's message (with line and column).
        detail: String,
    },
    /// A pose leaves out a finger or names one that does not exist.
    #[error(
        "pose library {file}: pose {pose:?}: {detail}; each pose gives thumb, index, middle and ring as [j0, j1, j2, j3] in degrees"
    )]
    Shape {
        /// The file.
        file: String,
        /// The pose.
        pose: String,
        /// What is wrong.
        detail: String,
    },
    /// An angle outside its joint's limits.
    #[error(
        "pose library {file}: pose {pose:?}: {finger} joint {joint} = {deg}° is outside the joint's limits [{lo:.1}°, {hi:.1}°]"
    )]
    OutOfLimits {
        /// The file.
        file: String,
        /// The pose.
        pose: String,
        /// The finger name.
        finger: &'static str,
        /// The joint 0..4.
        joint: usize,
        /// The angle given (degrees).
        deg: f64,
        /// The limits (degrees).
        lo: f64,
        hi: f64,
    },
}

/// Named poses, rad.
#[derive(Debug, Clone, Default)]
pub struct PoseLibrary {
    poses: BTreeMap<String, FingerJoints>,
}

impl PoseLibrary {
    /// The library this project ships: `models/poses.toml` under the
    /// project's root ([`kinematics::project_root`], which honours `DEX_HOME`).
    pub fn default_path() -> PathBuf {
        kinematics::project_path("models/poses.toml")
    }

    /// Loads a library file; `limits(f, j)` gives each joint's (lower, upper) in rad.
    pub fn load(
        path: &Path,
        limits: &dyn Fn(usize, usize) -> (f64, f64),
    ) -> Result<Self, PoseError> {
        let text = std::fs::read_to_string(path).map_err(|source| PoseError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string(), limits)
    }

    /// Loads a library file checked against the finger joint limits of
    /// `robot` (the model the servo runs).
    pub fn load_for(path: &Path, robot: &kinematics::Robot) -> Result<Self, PoseError> {
        let limits = |f: usize, j: usize| {
            let l = robot.limits(kinematics::Robot::finger_joint(f, j));
            (l.lower, l.upper)
        };
        Self::load(path, &limits)
    }

    /// Parses library text (`file` names it in errors).
    pub fn parse(
        text: &str,
        file: &str,
        limits: &dyn Fn(usize, usize) -> (f64, f64),
    ) -> Result<Self, PoseError> {
        let raw: BTreeMap<String, BTreeMap<String, Vec<f64>>> =
            toml::from_str(text).map_err(|e| PoseError::Syntax {
                file: file.to_string(),
                detail: e.to_string(),
            })?;
        let mut poses = BTreeMap::new();
        for (name, fingers) in raw {
            let shape = |detail: String| PoseError::Shape {
                file: file.to_string(),
                pose: name.clone(),
                detail,
            };
            if let Some(other) = fingers.keys().find(|k| !FINGER_NAMES.contains(&k.as_str())) {
                return Err(shape(format!("unknown finger {other:?}")));
            }
            let mut q = [[0.0; 4]; 4];
            for (f, fname) in FINGER_NAMES.iter().enumerate() {
                let v = fingers
                    .get(*fname)
                    .ok_or_else(|| shape(format!("finger {fname} is missing")))?;
                if v.len() != 4 {
                    return Err(shape(format!("{fname} has {} angles, expected 4", v.len())));
                }
                for (j, deg) in v.iter().enumerate() {
                    let (lo, hi) = limits(f, j);
                    let rad = deg.to_radians();
                    if !(lo - 1e-9..=hi + 1e-9).contains(&rad) {
                        return Err(PoseError::OutOfLimits {
                            file: file.to_string(),
                            pose: name.clone(),
                            finger: fname,
                            joint: j,
                            deg: *deg,
                            lo: lo.to_degrees(),
                            hi: hi.to_degrees(),
                        });
                    }
                    q[f][j] = rad.clamp(lo, hi);
                }
            }
            poses.insert(name, q);
        }
        Ok(Self { poses })
    }

    /// The pose called `name`, rad.
    pub fn get(&self, name: &str) -> Option<&FingerJoints> {
        self.poses.get(name)
    }

    /// Adds or replaces a pose (DIAL `save_pose`).
    pub fn insert(&mut self, name: &str, q: FingerJoints) {
        self.poses.insert(name.to_string(), q);
    }

    /// Every pose name, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.poses.keys().map(String::as_str)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lim(_f: usize, j: usize) -> (f64, f64) {
        [(-0.349, 0.349), (-0.175, 1.571), (0.0, 1.745), (0.0, 1.396)][j]
    }

    #[test]
    fn the_shipped_library_loads_within_the_models_limits() {
        // (Which poses the shipped scripts need is DIAL's test, beside them.)
        let robot = kinematics::Robot::from_urdf_file(&kinematics::Robot::default_model_path())
            .expect("model");
        let lib = PoseLibrary::load_for(&PoseLibrary::default_path(), &robot).expect("library");
        assert!(lib.get("open_hand").is_some(), "the start pose is missing");
    }

    #[test]
    fn out_of_limit_angles_and_missing_fingers_are_refused_with_the_pose_named() {
        let text = "[bad]\nthumb=[0,0,0,0]\nindex=[0,0,0,0]\nmiddle=[0,0,120,0]\nring=[0,0,0,0]\n";
        let e = PoseLibrary::parse(text, "t.toml", &lim).expect_err("refused");
        assert!(e.to_string().contains("middle joint 2 = 120°"), "{e}");
        let e = PoseLibrary::parse("[p]\nthumb=[0,0,0,0]\n", "t.toml", &lim).expect_err("refused");
        assert!(e.to_string().contains("index is missing"), "{e}");
        let e = PoseLibrary::parse("[p]\npinky=[0,0,0,0]\n", "t.toml", &lim).expect_err("refused");
        assert!(e.to_string().contains("unknown finger"), "{e}");
    }
}
