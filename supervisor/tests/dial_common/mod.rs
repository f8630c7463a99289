//! Shared by the DIAL tests: the library they check against (the shipped
//! pose library models/poses.toml and the VAL-II programs and locations of
//! models/val2, so the reference scripts are checked against what ships) and
//! paths.

#![allow(clippy::unwrap_used)] // test helpers too: a failed unwrap is a failed test with a location
#![allow(dead_code)] // each test file uses its own part

use std::path::{Path, PathBuf};
use std::sync::Arc;

use supervisor::dial::{self, Diagnostics, Library, LibraryPaths, Program};

/// The workspace root (the one lookup every crate uses).
pub fn root() -> PathBuf {
    kinematics::project_root()
}

/// The library of the tests.
pub fn library() -> Library {
    Library::load(&LibraryPaths {
        poses: root().join("models/poses.toml"),
        val2: root().join("models/val2"),
    })
    .unwrap()
}

/// Checks `text` as a script in `dir`.
pub fn load_in(text: &str, dir: &Path) -> Result<Arc<Program>, Diagnostics> {
    dial::load_str("test.dial", text, dir, &library())
}

/// Checks `text` as a script.
pub fn load(text: &str) -> Result<Arc<Program>, Diagnostics> {
    load_in(text, Path::new("."))
}

/// The errors of a script that must not load.
pub fn errors(text: &str) -> Diagnostics {
    match load(text) {
        Ok(_) => panic!("loaded, but should not:\n{text}"),
        Err(d) => d,
    }
}

/// A reference script.
pub fn script(name: &str) -> PathBuf {
    root().join("scripts").join(name)
}

/// A golden file.
pub fn golden(name: &str) -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(name);
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}
