//! Serial links of the emulated devices: a PTY pair whose slave end is
//! published as a symlink at a path given on the command line, so a
//! controller opens "its serial device" without knowing it's emulated.
//!
//! The emulator keeps the slave end open itself: the PTY then stays usable
//! while a controller closes and reopens it, and the master never reads EIO
//! in between.
//!
//! Only this user may open the slave: it is set to mode 0600 before it is
//! linked, and checked (owned by us, closed to group and others), so no
//! other local user can write commands to the emulated device or read its
//! answers (`grantpt` leaves it 0620, group `tty`).

use std::path::{Path, PathBuf};

use serialport::{SerialPort, TTYPort};

/// Failures to create a link.
#[derive(Debug, thiserror::Error)]
pub enum PtyError {
    /// The PTY pair could not be opened.
    #[error("open a PTY pair for {link}: {source}")]
    Open {
        link: String,
        #[source]
        source: serialport::Error,
    },
    /// The symlink could not be made.
    #[error("link {link} → {target}: {source}")]
    Link {
        link: String,
        target: String,
        #[source]
        source: std::io::Error,
    },
    /// The slave end could not be made this user's alone.
    #[error("the PTY {device} for {link} is not private: {why}")]
    NotPrivate {
        link: String,
        device: String,
        why: String,
    },
    /// Something other than a symlink is at the link's path.
    #[error("{0} exists and is not a symlink; refusing to replace it")]
    NotALink(String),
}

/// An emulated serial device: the master end for the emulator, and the
/// symlink to the slave end for the controller.
#[derive(Debug)]
pub struct PtyLink {
    /// The emulator's end.
    pub master: TTYPort,
    /// Held open so the PTY survives the controller closing it.
    _slave: TTYPort,
    /// The slave device (`/dev/pts/N`).
    pub device: PathBuf,
    /// The symlink made to it.
    pub link: PathBuf,
}

impl PtyLink {
    /// Opens a PTY pair and links its slave at `link` (replacing a stale
    /// symlink; parent directories are created).
    pub fn create(link: &Path) -> Result<Self, PtyError> {
        let link_s = link.display().to_string();
        let (master, slave) = TTYPort::pair().map_err(|source| PtyError::Open {
            link: link_s.clone(),
            source,
        })?;
        let device = PathBuf::from(slave.name().unwrap_or_default());
        make_private(&slave, &device).map_err(|why| PtyError::NotPrivate {
            link: link_s.clone(),
            device: device.display().to_string(),
            why,
        })?;
        if let Some(dir) = link.parent() {
            let _ = std::fs::create_dir_all(dir);
        }
        match std::fs::symlink_metadata(link) {
            Ok(meta) if meta.file_type().is_symlink() => {
                let _ = std::fs::remove_file(link);
            }
            Ok(_) => return Err(PtyError::NotALink(link_s)),
            Err(_) => {}
        }
        std::os::unix::fs::symlink(&device, link).map_err(|source| PtyError::Link {
            link: link_s,
            target: device.display().to_string(),
            source,
        })?;
        Ok(Self {
            master,
            _slave: slave,
            device,
            link: link.to_path_buf(),
        })
    }
}

/// Sets the slave end to 0600 and checks that it is ours and closed to
/// everyone else.
fn make_private(slave: &TTYPort, device: &Path) -> Result<(), String> {
    use std::os::fd::AsRawFd;
    use std::os::unix::fs::MetadataExt;
    // SAFETY: fchmod on the slave's open descriptor.
    if unsafe { libc::fchmod(slave.as_raw_fd(), 0o600) } != 0 {
        return Err(format!("fchmod 0600: {}", std::io::Error::last_os_error()));
    }
    let meta = std::fs::metadata(device).map_err(|e| format!("stat: {e}"))?;
    let me = dex_runtime::peer::my_uid();
    if meta.uid() != me {
        return Err(format!(
            "owned by uid {}, not by this user (uid {me})",
            meta.uid()
        ));
    }
    if meta.mode() & 0o077 != 0 {
        return Err(format!(
            "mode {:o}, open to group or others",
            meta.mode() & 0o7777
        ));
    }
    Ok(())
}

impl Drop for PtyLink {
    fn drop(&mut self) {
        // Remove our link only if it still points at our device.
        if std::fs::read_link(&self.link).is_ok_and(|t| t == self.device) {
            let _ = std::fs::remove_file(&self.link);
        }
    }
}

#[cfg(test)]
mod tests {
    use std::os::fd::AsRawFd;
    use std::os::unix::fs::MetadataExt;
    use std::process::Command;

    use super::*;

    fn mode(device: &Path) -> u32 {
        std::fs::metadata(device).expect("stat").mode() & 0o777
    }

    #[test]
    fn a_linked_slave_is_ours_alone() {
        let link = std::env::temp_dir().join(format!("hw_emu-pty-test-{}", std::process::id()));
        let pty = PtyLink::create(&link).expect("pty");
        let meta = std::fs::metadata(&pty.device).expect("stat");
        assert_eq!(meta.uid(), dex_runtime::peer::my_uid());
        assert_eq!(mode(&pty.device), 0o600, "{}", pty.device.display());
    }

    #[test]
    fn a_slave_left_open_to_others_is_closed_before_it_is_linked() {
        // What devpts gives depends on its mount options (0620 group tty is
        // common, some systems 0666): start from the worst.
        let (_master, slave) = TTYPort::pair().expect("pty pair");
        let device = PathBuf::from(slave.name().expect("slave name"));
        // SAFETY: fchmod on the slave's open descriptor.
        assert_eq!(unsafe { libc::fchmod(slave.as_raw_fd(), 0o666) }, 0);
        make_private(&slave, &device).expect("private");
        assert_eq!(mode(&device), 0o600);
        if dex_runtime::peer::my_uid() != 0 {
            eprintln!("skipped the stranger's open: playing another user needs root");
            return;
        }
        let out = Command::new("setpriv")
            .args(["--reuid=65534", "--regid=65534", "--clear-groups", "/usr/bin/python3", "-c"])
            .arg(
                "import os,sys\ntry:\n os.open(sys.argv[1], os.O_RDWR|os.O_NOCTTY); print('opened')\nexcept OSError as e:\n print(e.errno)",
            )
            .arg(&device)
            .output()
            .expect("run setpriv");
        let said = String::from_utf8_lossy(&out.stdout);
        assert_eq!(
            said.trim(),
            libc::EACCES.to_string(),
            "{said}{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}
