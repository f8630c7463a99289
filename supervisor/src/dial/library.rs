//! The names a script may refer to, gathered before it is checked: hand
//! poses from the pose library (`models/poses.toml`, read by
//! [`hand_ctl::poses::PoseLibrary`]) and VAL-II programs and locations from
//! `models/val2/*.v2` (read by [`arm_bridge::val2_files`], the reader the
//! emulated controller uses too).
//!
//! Only the names are kept here; the values are the business of the
//! processes that own the devices. Since both files go through their owners'
//! readers, a file the hand or the controller would reject is rejected here
//! too, with the same file:line message.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use anyhow::Context;
use arm_bridge::val2_files::{self, Val2File, Val2FileError};
use hand_ctl::poses::PoseLibrary;

/// The poses, programs and locations a script may name.
#[derive(Debug, Clone, Default)]
pub struct Library {
    /// Pose names, as written.
    pub poses: BTreeSet<String>,
    /// VAL-II program names, lower case.
    pub programs: BTreeSet<String>,
    /// VAL-II location names, lower case.
    pub locations: BTreeSet<String>,
}

/// Where the library files live.
#[derive(Debug, Clone)]
pub struct LibraryPaths {
    /// The pose library (TOML, one table per pose).
    pub poses: PathBuf,
    /// A directory of `.v2` files, or one file.
    pub val2: PathBuf,
}

impl LibraryPaths {
    /// `models/poses.toml` and `models/val2` under `root`.
    pub fn under(root: &Path) -> Self {
        Self {
            poses: root.join("models/poses.toml"),
            val2: root.join("models/val2"),
        }
    }
}

/// Joint limits for reading pose names only: the hand checks the angles
/// against the model when it loads the library.
fn any_limits(_finger: usize, _joint: usize) -> (f64, f64) {
    (f64::NEG_INFINITY, f64::INFINITY)
}

impl Library {
    /// Reads both sources. A missing VAL-II directory gives no programs and
    /// no locations (scripts that need one are then rejected by name); a
    /// missing or broken pose library, or a malformed VAL-II file, is an
    /// error.
    pub fn load(paths: &LibraryPaths) -> anyhow::Result<Self> {
        let mut lib = Self::default();
        let poses = PoseLibrary::load(&paths.poses, &any_limits)?;
        lib.poses.extend(poses.names().map(str::to_string));
        if paths.val2.exists() {
            for f in val2_files::files_at(&paths.val2)? {
                lib.add_val2_file(Val2File::load(&f)?);
            }
        }
        Ok(lib)
    }

    /// Adds the pose names of pose library text.
    pub fn add_poses_toml(&mut self, text: &str) -> anyhow::Result<()> {
        let poses = PoseLibrary::parse(text, "<pose library>", &any_limits)
            .context("reading the pose names")?;
        self.poses.extend(poses.names().map(str::to_string));
        Ok(())
    }

    /// Adds the program and location names of one VAL-II file's text.
    pub fn add_val2(&mut self, text: &str) -> Result<(), Val2FileError> {
        self.add_val2_file(Val2File::parse(text, "<VAL-II text>")?);
        Ok(())
    }

    fn add_val2_file(&mut self, file: Val2File) {
        self.programs
            .extend(file.programs.into_iter().map(|p| p.name));
        self.locations
            .extend(file.locations.into_iter().map(|(name, _)| name));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_program_and_location_names() {
        let mut lib = Library::default();
        lib.add_val2(
            "; header\n.PROGRAM Relocate_Object()\n  MOVE obj ; go\n  TYPE \"a;b\"\n.END\n\
             .LOCATIONS\nobj 500 0 400 0 180 0\n.END\nhome, 400, 100, 900, 0, 180, 0\n",
        )
        .unwrap();
        assert!(lib.programs.contains("relocate_object"));
        assert_eq!(lib.programs.len(), 1);
        assert!(lib.locations.contains("obj") && lib.locations.contains("home"));
        assert_eq!(lib.locations.len(), 2, "program lines are not locations");
    }

    #[test]
    fn a_malformed_val2_file_is_rejected_with_its_line() {
        let e = Library::default().add_val2("home 1 2 3\n").unwrap_err();
        assert!(e.to_string().contains(":1: expected six values"), "{e}");
    }

    #[test]
    fn pose_names_are_the_poses_of_the_library() {
        let mut lib = Library::default();
        let hand = "thumb = [0, 0, 0, 0]\nindex = [0, 0, 0, 0]\nmiddle = [0, 0, 0, 0]\nring = [0, 0, 0, 0]\n";
        lib.add_poses_toml(&format!("[open_hand]\n{hand}[fist]\n{hand}"))
            .unwrap();
        assert_eq!(
            lib.poses.iter().collect::<Vec<_>>(),
            vec!["fist", "open_hand"]
        );
        assert!(lib.add_poses_toml("[x").is_err());
        assert!(lib.add_poses_toml("[x]\nthumb = [0, 0, 0, 0]\n").is_err());
    }

    #[test]
    fn the_shipped_pose_library_has_the_poses_dial_requires() {
        let lib = Library::load(&LibraryPaths::under(&kinematics::project_root())).unwrap();
        for p in [
            "open_hand",
            "3_fing_preshape",
            "pitcher_top",
            "prelight",
            "unscrew",
            "ungrasp",
        ] {
            assert!(lib.poses.contains(p), "{p} missing from models/poses.toml");
        }
    }
}
