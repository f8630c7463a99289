//! One supervised child process: started in its own process group (so the
//! terminal's Ctrl-C reaches only `dexctl`, which stops the set in order),
//! told to die with its parent, its output forwarded line by line with its
//! name in front, and the last lines of its stderr kept for error reports.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

use crate::launch::plan::ProcSpec;

/// Lines of stderr kept per child.
const TAIL_LINES: usize = 20;

/// A running child.
#[derive(Debug)]
pub struct Running {
    child: Child,
    started: Instant,
    tail: Arc<Mutex<VecDeque<String>>>,
}

fn forward(
    name: &'static str,
    stream: impl std::io::Read + Send + 'static,
    tail: Option<Arc<Mutex<VecDeque<String>>>>,
) {
    std::thread::spawn(move || {
        for line in BufReader::new(stream).lines() {
            let Ok(line) = line else { break };
            eprintln!("[{name}] {line}");
            if let Some(t) = &tail
                && let Ok(mut t) = t.lock()
            {
                if t.len() == TAIL_LINES {
                    t.pop_front();
                }
                t.push_back(line);
            }
        }
    });
}

impl Running {
    /// Starts `spec` in system `prefix`.
    pub fn start(spec: &ProcSpec, prefix: &str) -> anyhow::Result<Self> {
        let mut cmd = Command::new(&spec.program);
        cmd.args(&spec.args)
            .env(dex_runtime::ipc::PREFIX_ENV, prefix)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .process_group(0);
        // SAFETY: prctl is async-signal-safe; it only asks the kernel to send
        // SIGTERM to this child if dexctl itself dies, so no child outlives a
        // killed supervisor.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        let mut child = cmd
            .spawn()
            .with_context(|| format!("start {} ({})", spec.name, spec.program.display()))?;
        let tail = Arc::new(Mutex::new(VecDeque::new()));
        if let Some(out) = child.stdout.take() {
            forward(spec.name, out, None);
        }
        if let Some(err) = child.stderr.take() {
            forward(spec.name, err, Some(tail.clone()));
        }
        Ok(Self {
            child,
            started: Instant::now(),
            tail,
        })
    }

    /// Operating-system process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Time since start.
    pub fn uptime(&self) -> Duration {
        self.started.elapsed()
    }

    /// The exit status, if it has exited.
    pub fn exited(&mut self) -> Option<ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// The last lines it wrote to stderr.
    pub fn stderr_tail(&self) -> Vec<String> {
        self.tail
            .lock()
            .map(|t| t.iter().cloned().collect())
            .unwrap_or_default()
    }

    /// SIGKILL and reap.
    pub fn kill(&mut self) -> Option<ExitStatus> {
        let _ = self.child.kill();
        self.child.wait().ok()
    }

    /// SIGTERM, then SIGKILL if it has not exited after `grace`.
    pub fn stop(&mut self, grace: Duration) -> Option<ExitStatus> {
        if let Some(s) = self.exited() {
            return Some(s);
        }
        let _ = kill(Pid::from_raw(self.pid() as i32), Signal::SIGTERM);
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline {
            if let Some(s) = self.exited() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        self.kill()
    }
}

/// How an exit status reads to a person.
pub fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exited with status {c}"),
        (None, Some(sig)) => {
            let name = Signal::try_from(sig)
                .map(|s| s.as_str().to_string())
                .unwrap_or(sig.to_string());
            format!("was killed by {name}")
        }
        _ => "ended".to_string(),
    }
}

/// Waits up to `timeout` for any of `pids` (children of this process) to
/// exit, waking at once when one does (pidfds, polled), so the supervisor
/// notices a death within microseconds instead of at its next tick. Does
/// not reap. Without pidfds (a kernel before 5.3) it sleeps `timeout`.
pub fn wait_for_exit(pids: &[u32], timeout: Duration) {
    use std::os::fd::{AsFd, FromRawFd, OwnedFd};
    let fds: Vec<OwnedFd> = pids
        .iter()
        .filter_map(|&pid| {
            // SAFETY: pidfd_open takes a pid and flags and returns a new
            // descriptor (or -1); nothing else is touched.
            let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid as libc::pid_t, 0) };
            // SAFETY: a non-negative result is a descriptor we now own.
            (fd >= 0).then(|| unsafe { OwnedFd::from_raw_fd(fd as i32) })
        })
        .collect();
    if fds.len() != pids.len() || fds.is_empty() {
        std::thread::sleep(timeout);
        return;
    }
    use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
    let mut polled: Vec<PollFd> = fds
        .iter()
        .map(|f| PollFd::new(f.as_fd(), PollFlags::POLLIN))
        .collect();
    let ms = u16::try_from(timeout.as_millis()).unwrap_or(u16::MAX);
    if poll(&mut polled, PollTimeout::from(ms)).is_err() {
        std::thread::sleep(timeout);
    }
}
