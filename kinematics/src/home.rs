//! Where the project's files (`models/`, `scripts/`) live, found one way for
//! every crate: `DEX_HOME` when set (an installed system puts its models
//! there), else the source tree the binary was built from. Every default path
//! of a model, world, pose library or VAL-II directory is resolved through
//! [`project_root`], so setting `DEX_HOME` moves all of them together.

use std::path::{Path, PathBuf};

/// The environment variable naming the project's root on an installed system.
pub const DEX_HOME: &str = "DEX_HOME";

/// The directory holding `models/`: `$DEX_HOME` when set and not empty, else
/// the workspace this crate was built in.
pub fn project_root() -> PathBuf {
    match std::env::var_os(DEX_HOME) {
        Some(home) if !home.is_empty() => PathBuf::from(home),
        _ => Path::new(env!("CARGO_MANIFEST_DIR"))
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default(),
    }
}

/// A path under the project's root, e.g. `project_path("models/poses.toml")`.
pub fn project_path(rel: impl AsRef<Path>) -> PathBuf {
    project_root().join(rel)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_built_in_root_holds_the_shipped_model() {
        // Only meaningful when DEX_HOME does not point elsewhere.
        if std::env::var_os(DEX_HOME).is_none_or(|h| h.is_empty()) {
            assert!(project_path("models/dexhand_puma560.urdf").is_file());
        }
    }
}
