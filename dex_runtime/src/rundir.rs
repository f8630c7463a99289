//! The run directory of a system prefix, `/tmp/dex-<prefix>`: what must
//! outlive any process of the set. It holds the persisted emergency-stop
//! latch (`estop`) and the process ids of the running set (`pids`), and is
//! the default link directory of the emulator's PTYs.
//!
//! The directory is created mode 0700 and refused when it is a symlink or
//! belongs to another user (a predictable `/tmp` path must not be taken over
//! by someone else). Its files are written atomically (a temporary file in
//! the same directory, then `rename`) with mode 0600.
//!
//! The latch file is three `key=value` lines (`latched=1`, `seq=…`,
//! `origin=…`). A latch file that exists but cannot be read or understood
//! counts as **latched**: when in doubt, the robot stays stopped.

use std::io::Write;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// Name of the persisted latch file in the run directory.
pub const LATCH_FILE: &str = "estop";
/// Name of the process-id file in the run directory.
pub const PIDS_FILE: &str = "pids";

/// The run directory of system `prefix` (not created).
pub fn run_dir(prefix: &str) -> PathBuf {
    PathBuf::from(format!("/tmp/dex-{prefix}"))
}

fn euid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// Checks that `dir` is a real directory of ours and closes it to others
/// (mode 0700). Errors say which path and what is wrong with it.
pub fn check_private_dir(dir: &Path) -> std::io::Result<()> {
    let meta = std::fs::symlink_metadata(dir)?;
    let bad = |why: String| {
        std::io::Error::new(
            std::io::ErrorKind::PermissionDenied,
            format!("{}: {why}; remove it or use another prefix", dir.display()),
        )
    };
    if meta.file_type().is_symlink() || !meta.is_dir() {
        return Err(bad("is not a directory (a symlink or a file)".into()));
    }
    if meta.uid() != euid() {
        return Err(bad(format!(
            "belongs to uid {}, not to this user (uid {})",
            meta.uid(),
            euid()
        )));
    }
    if meta.mode() & 0o077 != 0 {
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))?;
    }
    Ok(())
}

/// Creates (or checks) `dir` as a private directory of this user, mode 0700.
pub fn ensure_private_dir(dir: &Path) -> std::io::Result<()> {
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(e),
    }
    check_private_dir(dir)
}

/// Creates (or checks) the run directory of `prefix`; returns its path.
pub fn ensure_run_dir(prefix: &str) -> std::io::Result<PathBuf> {
    let dir = run_dir(prefix);
    ensure_private_dir(&dir)?;
    Ok(dir)
}

/// Writes `contents` to `dir/name` atomically, mode 0600.
pub fn write_atomic(dir: &Path, name: &str, contents: &str) -> std::io::Result<()> {
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let result = (|| {
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW)
            .open(&tmp)?;
        f.write_all(contents.as_bytes())?;
        f.sync_data()?;
        std::fs::rename(&tmp, dir.join(name))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// The emergency-stop latch as persisted in the run directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PersistedLatch {
    /// Whether the stop is latched.
    pub latched: bool,
    /// Sequence number of the change (see `health::EStop::seq`).
    pub seq: u64,
    /// Who made the change.
    pub origin: String,
}

impl PersistedLatch {
    /// The file's text.
    pub fn render(&self) -> String {
        format!(
            "latched={}\nseq={}\norigin={}\n",
            u8::from(self.latched),
            self.seq,
            self.origin.replace(['\n', '\r'], " ")
        )
    }

    /// Parses the file's text; anything not understood is `None`.
    pub fn parse(text: &str) -> Option<Self> {
        let (mut latched, mut seq, mut origin) = (None, None, String::new());
        for line in text.lines() {
            match line.split_once('=') {
                Some(("latched", "1")) => latched = Some(true),
                Some(("latched", "0")) => latched = Some(false),
                Some(("seq", v)) => seq = v.parse().ok(),
                Some(("origin", v)) => origin = v.to_string(),
                _ => return None,
            }
        }
        Some(Self {
            latched: latched?,
            seq: seq?,
            origin,
        })
    }
}

/// The latch persisted for `prefix`: `None` when there is no latch file (no
/// stop was ever persisted). A file that cannot be read or parsed, or a run
/// directory that is not ours, reads as latched (seq 0).
pub fn load_latch(prefix: &str) -> Option<PersistedLatch> {
    let dir = run_dir(prefix);
    let path = dir.join(LATCH_FILE);
    let unreadable = |why: String| {
        Some(PersistedLatch {
            latched: true,
            seq: 0,
            origin: format!("unreadable latch file {}: {why}", path.display()),
        })
    };
    match std::fs::symlink_metadata(&path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return None,
        Err(e) => return unreadable(e.to_string()),
        Ok(_) => {}
    }
    if let Err(e) = check_private_dir(&dir) {
        return unreadable(e.to_string());
    }
    match std::fs::read_to_string(&path) {
        Ok(text) => PersistedLatch::parse(&text).or_else(|| unreadable("not understood".into())),
        Err(e) => unreadable(e.to_string()),
    }
}

/// Persists the latch of `prefix` (creating the run directory), unless the
/// file already holds a newer change.
pub fn store_latch(prefix: &str, latch: &PersistedLatch) -> std::io::Result<()> {
    let dir = ensure_run_dir(prefix)?;
    if let Ok(text) = std::fs::read_to_string(dir.join(LATCH_FILE))
        && let Some(old) = PersistedLatch::parse(&text)
        && old.seq > latch.seq
    {
        return Ok(());
    }
    write_atomic(&dir, LATCH_FILE, &latch.render())
}

/// One line of the pids file: a process of the set.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SetPid {
    /// Process name (`dexctl`, `hand_ctl`, …).
    pub name: String,
    /// Its process id.
    pub pid: u32,
}

/// Records the processes of the running set (`name pid` lines).
pub fn store_pids(prefix: &str, pids: &[SetPid]) -> std::io::Result<()> {
    let dir = ensure_run_dir(prefix)?;
    let text: String = pids
        .iter()
        .map(|p| format!("{} {}\n", p.name, p.pid))
        .collect();
    write_atomic(&dir, PIDS_FILE, &text)
}

/// The processes recorded for `prefix`, whether alive or not (lines that
/// do not parse are skipped).
pub fn load_pids(prefix: &str) -> Vec<SetPid> {
    let dir = run_dir(prefix);
    if check_private_dir(&dir).is_err() {
        return Vec::new();
    }
    let Ok(text) = std::fs::read_to_string(dir.join(PIDS_FILE)) else {
        return Vec::new();
    };
    text.lines()
        .filter_map(|l| {
            let (name, pid) = l.split_once(' ')?;
            Some(SetPid {
                name: name.to_string(),
                pid: pid.trim().parse().ok()?,
            })
        })
        .collect()
}

/// Whether process `pid` is alive, belongs to this user and runs a program
/// called `name` (so a recycled pid is never taken for a process of the set).
pub fn is_set_process(p: &SetPid) -> bool {
    let proc_dir = PathBuf::from(format!("/proc/{}", p.pid));
    let Ok(meta) = std::fs::metadata(&proc_dir) else {
        return false;
    };
    if meta.uid() != euid() {
        return false;
    }
    // A zombie is not alive for our purposes.
    if let Ok(stat) = std::fs::read_to_string(proc_dir.join("stat"))
        && let Some(after) = stat.rsplit_once(") ")
        && after.1.starts_with('Z')
    {
        return false;
    }
    let Ok(comm) = std::fs::read_to_string(proc_dir.join("comm")) else {
        return false;
    };
    // comm is truncated to 15 bytes.
    let comm = comm.trim_end();
    !comm.is_empty() && p.name.starts_with(comm)
}

/// What [`clean_run_dir`] did.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Cleaned {
    /// Paths removed.
    pub removed: Vec<PathBuf>,
    /// The latch file, kept because it holds a latched stop.
    pub kept_latch: Option<PathBuf>,
}

/// Empties the run directory of `prefix` (pids, PTY links, leftovers) but
/// keeps a latch file that holds a latched stop; removes the directory when
/// nothing is kept. Does nothing to a directory that is not ours.
pub fn clean_run_dir(prefix: &str) -> std::io::Result<Cleaned> {
    let dir = run_dir(prefix);
    let mut out = Cleaned::default();
    match check_private_dir(&dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(e),
        Ok(()) => {}
    }
    let latched = load_latch(prefix).is_some_and(|l| l.latched);
    for entry in std::fs::read_dir(&dir)? {
        let entry = entry?;
        let path = entry.path();
        if latched && entry.file_name() == LATCH_FILE {
            out.kept_latch = Some(path);
            continue;
        }
        if entry.file_type()?.is_dir() {
            std::fs::remove_dir_all(&path)?;
        } else {
            std::fs::remove_file(&path)?;
        }
        out.removed.push(path);
    }
    if out.kept_latch.is_none() {
        std::fs::remove_dir(&dir)?;
        out.removed.push(dir);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latch_text_round_trips_and_garbage_is_refused() {
        let l = PersistedLatch {
            latched: true,
            seq: 42,
            origin: "dexctl stop".into(),
        };
        assert_eq!(PersistedLatch::parse(&l.render()), Some(l));
        assert_eq!(PersistedLatch::parse("latched=2\nseq=1\n"), None);
        assert_eq!(PersistedLatch::parse("\u{0}\u{1}garbage"), None);
        assert_eq!(PersistedLatch::parse("seq=1\n"), None);
    }

    #[test]
    fn a_latch_survives_and_a_damaged_latch_file_reads_as_latched() {
        let prefix = format!("rundir-t{}", std::process::id());
        let dir = run_dir(&prefix);
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(load_latch(&prefix), None);
        let l = PersistedLatch {
            latched: true,
            seq: 7,
            origin: "test".into(),
        };
        store_latch(&prefix, &l).unwrap();
        assert_eq!(load_latch(&prefix), Some(l.clone()));
        let meta = std::fs::metadata(dir.join(LATCH_FILE)).unwrap();
        assert_eq!(meta.mode() & 0o777, 0o600);
        assert_eq!(std::fs::metadata(&dir).unwrap().mode() & 0o777, 0o700);
        // An older change does not overwrite a newer one.
        let older = PersistedLatch {
            latched: false,
            seq: 3,
            origin: "old".into(),
        };
        store_latch(&prefix, &older).unwrap();
        assert_eq!(load_latch(&prefix), Some(l));
        std::fs::write(dir.join(LATCH_FILE), b"\xff\xfe").unwrap();
        assert!(load_latch(&prefix).unwrap().latched);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
