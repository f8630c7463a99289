//! One supervised child process: started in its own process group (so the
//! terminal's Ctrl-C reaches only `dexctl`, which stops the set in order),
//! told to die with its parent, its output forwarded line by line with its
//! name in front, and the last lines of its stderr kept for error reports.
//!
//! Lines are split as a terminal shows them ([`ChildLines`]): a carriage
//! return starts the line over, so a status line a child redraws in place
//! (`dexctl teleop`'s, five times a second, never ending in a newline) is
//! not kept redraw after redraw, and no line is kept longer than
//! [`MAX_LINE`] bytes. Whatever a child writes, `dexctl up` holds at most
//! one line per stream and [`TAIL_LINES`] of stderr.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

use crate::launch::plan::ProcSpec;

/// Lines of stderr kept per child.
pub const TAIL_LINES: usize = 20;
/// Longest line kept from a child (bytes); a longer one is cut there.
pub const MAX_LINE: usize = 4096;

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
        for line in ChildLines::new(stream) {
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

/// A child's output as lines, split as a terminal shows them: `\n` (or
/// `\r\n`) ends a line; a lone `\r` starts it over (what follows overwrites
/// it on a terminal); bytes beyond [`MAX_LINE`] are dropped and the line
/// says it was cut. Invalid UTF-8 is replaced, not fatal. Ends at EOF or a
/// read error.
#[derive(Debug)]
pub struct ChildLines<R> {
    inner: BufReader<R>,
    line: Line,
}

/// The line being read.
#[derive(Debug, Default)]
struct Line {
    buf: Vec<u8>,
    cut: bool,
    /// A `\r` was read: the line starts over unless `\n` follows.
    after_cr: bool,
}

impl Line {
    fn take(&mut self) -> String {
        let mut line = String::from_utf8_lossy(&self.buf).into_owned();
        if self.cut {
            line.push_str(" [line cut]");
        }
        self.buf.clear();
        self.cut = false;
        self.after_cr = false;
        line
    }

    /// Takes one byte; true when it ended the line.
    fn push(&mut self, b: u8) -> bool {
        if b == b'\n' {
            return true;
        }
        if self.after_cr {
            self.after_cr = false;
            self.buf.clear();
            self.cut = false;
        }
        if b == b'\r' {
            self.after_cr = true;
        } else if self.buf.len() < MAX_LINE {
            if self.buf.capacity() == 0 {
                self.buf.reserve_exact(MAX_LINE);
            }
            self.buf.push(b);
        } else {
            self.cut = true;
        }
        false
    }
}

impl<R: Read> ChildLines<R> {
    /// The lines of `stream`.
    pub fn new(stream: R) -> Self {
        Self {
            inner: BufReader::new(stream),
            line: Line::default(),
        }
    }

    /// Bytes held for the line being read (bounded by [`MAX_LINE`]).
    pub fn held(&self) -> usize {
        self.line.buf.capacity()
    }
}

impl<R: Read> Iterator for ChildLines<R> {
    type Item = String;

    fn next(&mut self) -> Option<String> {
        loop {
            let chunk = match self.inner.fill_buf() {
                Ok(c) => c,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(_) => &[],
            };
            if chunk.is_empty() {
                // EOF: the last line, if it has anything.
                let pending = !self.line.buf.is_empty() || self.line.cut;
                return pending.then(|| self.line.take());
            }
            let mut used = 0;
            let mut ended = false;
            for &b in chunk {
                used += 1;
                if self.line.push(b) {
                    ended = true;
                    break;
                }
            }
            self.inner.consume(used);
            if ended {
                return Some(self.line.take());
            }
        }
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn lines(bytes: &[u8]) -> Vec<String> {
        ChildLines::new(bytes).collect()
    }

    #[test]
    fn a_status_line_redrawn_in_place_is_held_once_not_once_per_redraw() {
        // `dexctl teleop` as a child: five redraws a second, never a newline.
        let mut out = Vec::new();
        for i in 0..50_000 {
            out.extend_from_slice(
                format!("\r\x1b[2Kteleop: cycle {i} | 1 finger | hand 100.0 Hz | arm 35.7 Hz")
                    .as_bytes(),
            );
        }
        out.extend_from_slice(b"\ndexctl teleop: 50000 cycles\n");
        let mut r = ChildLines::new(&out[..]);
        let first = r.next().expect("the last redraw, ended by the newline");
        assert_eq!(
            first,
            "\x1b[2Kteleop: cycle 49999 | 1 finger | hand 100.0 Hz | arm 35.7 Hz"
        );
        assert!(r.held() <= MAX_LINE, "holds {} bytes", r.held());
        assert_eq!(r.next().as_deref(), Some("dexctl teleop: 50000 cycles"));
        assert_eq!(r.next(), None);
    }

    #[test]
    fn lines_end_at_newlines_crlf_included_and_long_ones_are_cut() {
        assert_eq!(lines(b"a\nb\r\nc"), ["a", "b", "c"]);
        assert_eq!(lines(b"\n\nx\n"), ["", "", "x"]);
        assert_eq!(lines(b"old\rnew\n"), ["new"]);
        assert_eq!(lines(b"\xffok\n"), ["\u{fffd}ok"]);
        let long = vec![b'x'; 3 * MAX_LINE];
        let got = lines(&[&long[..], b"\nnext\n"].concat());
        assert_eq!(got.len(), 2);
        assert_eq!(got[0].len(), MAX_LINE + " [line cut]".len());
        assert!(got[0].ends_with("x [line cut]"));
        assert_eq!(got[1], "next");
    }
}
