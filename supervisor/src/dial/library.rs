//! The names a script may refer to, gathered before it is checked: hand
//! poses from the pose library (`models/poses.toml`, read by hand_ctl) and
//! VAL-II programs and locations from `models/val2/*.v2` (stored on the
//! arm controller; hw_emu's emulated controller loads them).
//!
//! Only the names are read here; the values are the business of the
//! processes that own the devices. The VAL-II reader follows the format of
//! hw_emu's controller (`.PROGRAM name()` … `.END`, `.LOCATIONS` … `.END`,
//! bare `name X Y Z O A T` lines, `;` comments, names case-insensitive).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use anyhow::Context;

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

impl Library {
    /// Reads both sources. A missing VAL-II directory gives no programs and
    /// no locations (scripts that need one are then rejected by name); a
    /// missing or broken pose library is an error.
    pub fn load(paths: &LibraryPaths) -> anyhow::Result<Self> {
        let mut lib = Self::default();
        let text = std::fs::read_to_string(&paths.poses)
            .with_context(|| format!("reading the pose library {}", paths.poses.display()))?;
        lib.add_poses_toml(&text)
            .with_context(|| format!("in the pose library {}", paths.poses.display()))?;
        if paths.val2.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(&paths.val2)
                .with_context(|| format!("listing {}", paths.val2.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "v2"))
                .collect();
            files.sort();
            for f in files {
                let text = std::fs::read_to_string(&f)
                    .with_context(|| format!("reading {}", f.display()))?;
                lib.add_val2(&text);
            }
        } else if paths.val2.is_file() {
            let text = std::fs::read_to_string(&paths.val2)
                .with_context(|| format!("reading {}", paths.val2.display()))?;
            lib.add_val2(&text);
        }
        Ok(lib)
    }

    /// Adds the pose names of a pose library: its top-level tables.
    pub fn add_poses_toml(&mut self, text: &str) -> anyhow::Result<()> {
        let table: toml::Table = text.parse().context("not valid TOML")?;
        for (name, value) in table {
            if value.is_table() {
                self.poses.insert(name);
            }
        }
        Ok(())
    }

    /// Adds the program and location names of one VAL-II file. Lines that
    /// are not names (program bodies) are skipped; the controller itself
    /// reports malformed files when it loads them.
    pub fn add_val2(&mut self, text: &str) {
        let mut in_program = false;
        for raw in text.lines() {
            let line = strip_comment(raw).trim();
            if line.is_empty() {
                continue;
            }
            let upper = line.to_ascii_uppercase();
            if let Some(rest) = upper.strip_prefix(".PROGRAM") {
                let name = rest.trim().split('(').next().unwrap_or("").trim();
                if !name.is_empty() {
                    self.programs.insert(name.to_ascii_lowercase());
                }
                in_program = true;
            } else if upper == ".END" {
                in_program = false;
            } else if upper == ".LOCATIONS" || in_program {
                continue;
            } else {
                let cleaned = line.replace(',', " ");
                let mut words = cleaned.split_whitespace();
                let name = words.next().unwrap_or("");
                let values = words.filter(|w| w.parse::<f64>().is_ok()).count();
                if values == 6 && name.chars().next().is_some_and(|c| c.is_ascii_alphabetic()) {
                    self.locations.insert(name.to_ascii_lowercase());
                }
            }
        }
    }
}

fn strip_comment(line: &str) -> &str {
    let mut quoted = false;
    for (i, c) in line.char_indices() {
        match c {
            '"' => quoted = !quoted,
            ';' if !quoted => return &line[..i],
            _ => {}
        }
    }
    line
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
        );
        assert!(lib.programs.contains("relocate_object"));
        assert_eq!(lib.programs.len(), 1);
        assert!(lib.locations.contains("obj") && lib.locations.contains("home"));
        assert_eq!(lib.locations.len(), 2, "program lines are not locations");
    }

    #[test]
    fn pose_names_are_the_top_level_tables() {
        let mut lib = Library::default();
        lib.add_poses_toml("[open_hand]\nthumb = [0, 0, 0, 0]\n[fist]\nthumb = [1, 2, 3, 4]\n")
            .unwrap();
        assert_eq!(
            lib.poses.iter().collect::<Vec<_>>(),
            vec!["fist", "open_hand"]
        );
        assert!(lib.add_poses_toml("[x").is_err());
    }

    #[test]
    fn the_shipped_pose_library_has_the_poses_dial_requires() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let text = std::fs::read_to_string(root.join("models/poses.toml")).unwrap();
        let mut lib = Library::default();
        lib.add_poses_toml(&text).unwrap();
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
