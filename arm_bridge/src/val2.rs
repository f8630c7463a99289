//! The VAL-II client: one command line at a time over a [`Link`] — send the
//! line and CR, read the echo, collect the output lines up to the prompt,
//! and turn error lines into typed errors; `WHERE` and `STATUS` parsed; a
//! command that never returns times out. The real-time path mode (ALTER) is
//! [`crate::alter`].
//!
//! The client never blocks for long: [`Val2::start`] sends a command and
//! [`Val2::poll`] advances it with what has arrived, so the bridge's loop
//! keeps publishing state and can interject `ABORT` ([`Val2::abort`]) while
//! a program runs. [`Val2::command`] is the blocking form.

use std::io;
use std::time::{Duration, Instant};

use crate::link::Link;
use crate::protocol::{
    self, ControllerError, LEAVE, ParseError, StatusReply, WhereReply, byte_time,
};

/// What went wrong with a command.
#[derive(Debug, thiserror::Error)]
pub enum Val2Error {
    /// The controller answered with an error line.
    #[error("controller: {0}")]
    Controller(#[from] ControllerError),
    /// No prompt came back in time.
    #[error("{command:?}: no prompt from the controller within {after:?}")]
    Timeout {
        /// The command line.
        command: String,
        /// How long the client waited.
        after: Duration,
    },
    /// The port failed (unplugged, the other end closed).
    #[error("serial link: {0}")]
    Link(#[from] io::Error),
    /// The echo was not the line sent (line noise, or another talker).
    #[error("echo mismatch: sent {sent:?}, the controller echoed {got:?}")]
    Echo {
        /// The line sent.
        sent: String,
        /// The echo received.
        got: String,
    },
    /// The output could not be parsed.
    #[error(transparent)]
    Parse(#[from] ParseError),
    /// A command was started while another one was still running.
    #[error("a command is already running: {0:?}")]
    Busy(String),
    /// No controller prompt at connection.
    #[error("no VAL-II prompt on the line: {0}")]
    NoPrompt(String),
}

impl Val2Error {
    /// Whether the link must be dropped and reopened (the port failed or the
    /// dialogue lost its place).
    pub fn breaks_link(&self) -> bool {
        matches!(
            self,
            Val2Error::Link(_) | Val2Error::Timeout { .. } | Val2Error::Echo { .. }
        )
    }
}

/// The output of a command that ended at the prompt without an error line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reply {
    /// The output lines (without the echo and the prompt).
    pub lines: Vec<String>,
}

#[derive(Debug)]
struct Pending {
    line: String,
    deadline: Instant,
    timeout: Duration,
    echo: Option<String>,
    lines: Vec<String>,
    /// ABORT was sent while this ran; its echo line is not output.
    aborted: bool,
    saw_abort_echo: bool,
    /// A command whose reply nobody wants (the echo of a late ABORT).
    hidden: bool,
}

/// A VAL-II client on a link. See the module documentation.
#[derive(Debug)]
pub struct Val2<L: Link> {
    link: L,
    partial: Vec<u8>,
    pending: Option<Pending>,
    queued_hidden: bool,
    baud: u32,
}

/// The time `bytes` take on the line plus a margin for the controller.
pub fn line_time(baud: u32, bytes: usize) -> Duration {
    byte_time(baud) * bytes as u32
}

impl<L: Link> Val2<L> {
    /// A client on `link` at `baud` (used to size timeouts).
    pub fn new(link: L, baud: u32) -> Self {
        Self {
            link,
            partial: Vec::new(),
            pending: None,
            queued_hidden: false,
            baud,
        }
    }

    /// The link.
    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }

    /// Line rate, baud.
    pub fn baud(&self) -> u32 {
        self.baud
    }

    /// Whether a command is running (a hidden one does not count).
    pub fn busy(&self) -> bool {
        self.pending.as_ref().is_some_and(|p| !p.hidden)
    }

    /// Finds the controller's prompt: drops stale input, leaves a path mode
    /// a previous session may have left on (`0x04`), sends CR and waits for
    /// `.` at the start of a line. Retries within `timeout`.
    pub fn sync(&mut self, timeout: Duration) -> Result<(), Val2Error> {
        self.pending = None;
        self.queued_hidden = false;
        self.partial.clear();
        let deadline = Instant::now() + timeout;
        loop {
            self.link.clear_input()?;
            self.link.write_all(&[LEAVE, b'\r'])?;
            let window = Instant::now() + Duration::from_millis(150) + line_time(self.baud, 40);
            let mut buf = [0u8; 256];
            let mut got = Vec::new();
            while Instant::now() < window {
                let n = self.link.read_some(&mut buf, Duration::from_millis(10))?;
                got.extend_from_slice(&buf[..n]);
            }
            if got.ends_with(b"\r\n.") {
                return Ok(());
            }
            if Instant::now() >= deadline {
                let tail = String::from_utf8_lossy(&got[got.len().saturating_sub(60)..]);
                return Err(Val2Error::NoPrompt(if got.is_empty() {
                    "nothing received".into()
                } else {
                    format!("last received {tail:?}")
                }));
            }
        }
    }

    /// Sends `line` (CR-terminated). Its reply comes from [`Val2::poll`];
    /// it fails with [`Val2Error::Timeout`] if the prompt has not come back
    /// within `timeout` (plus the line time of the echo).
    pub fn start(&mut self, line: &str, timeout: Duration) -> Result<(), Val2Error> {
        if let Some(p) = &self.pending
            && !p.hidden
        {
            return Err(Val2Error::Busy(p.line.clone()));
        }
        // Finish a hidden reply first (it is short).
        if self.pending.is_some() {
            let t = Instant::now() + line_time(self.baud, 20) + Duration::from_millis(200);
            while self.pending.is_some() && Instant::now() < t {
                self.poll(Duration::from_millis(5))?;
            }
            self.pending = None;
        }
        let line = line.trim().to_string();
        let mut bytes = line.as_bytes().to_vec();
        bytes.push(b'\r');
        self.link.write_all(&bytes)?;
        let timeout = timeout + line_time(self.baud, 2 * bytes.len() + 2);
        self.pending = Some(Pending {
            line,
            deadline: Instant::now() + timeout,
            timeout,
            echo: None,
            lines: Vec::new(),
            aborted: false,
            saw_abort_echo: false,
            hidden: false,
        });
        Ok(())
    }

    /// Sends `ABORT` now, whether or not a command runs. A running command
    /// then ends (typically with [`ControllerError::Aborted`]).
    pub fn abort(&mut self) -> Result<(), Val2Error> {
        match &mut self.pending {
            Some(p) if !p.hidden => {
                p.aborted = true;
                self.link.write_all(b"ABORT\r")?;
                Ok(())
            }
            _ => {
                self.start("ABORT", Duration::from_secs(2))?;
                if let Some(p) = &mut self.pending {
                    p.hidden = true;
                }
                Ok(())
            }
        }
    }

    /// Reads what arrives within `wait` and advances the running command.
    /// Returns its result once it has ended.
    pub fn poll(&mut self, wait: Duration) -> Result<Option<Reply>, Val2Error> {
        let mut buf = [0u8; 256];
        let n = self.link.read_some(&mut buf, wait)?;
        let Some(p) = &mut self.pending else {
            // Nothing expected: stale bytes.
            return Ok(None);
        };
        // Output on the line is the command answering, not hanging: the
        // timeout counts only the time not spent receiving it.
        p.deadline += byte_time(self.baud) * n as u32;
        let mut done = false;
        for &b in &buf[..n] {
            self.partial.push(b);
            if self.partial.ends_with(b"\r\n") {
                let text =
                    String::from_utf8_lossy(&self.partial[..self.partial.len() - 2]).into_owned();
                self.partial.clear();
                if p.echo.is_none() {
                    p.echo = Some(text);
                } else if p.aborted && !p.saw_abort_echo && text.trim() == "ABORT" {
                    p.saw_abort_echo = true;
                } else {
                    p.lines.push(text);
                }
            }
        }
        if p.echo.is_some() && self.partial == [protocol::PROMPT] {
            self.partial.clear();
            done = true;
        }
        if !done {
            if Instant::now() > p.deadline {
                let line = p.line.clone();
                let after = p.timeout;
                self.pending = None;
                return Err(Val2Error::Timeout {
                    command: line,
                    after,
                });
            }
            return Ok(None);
        }
        let Some(p) = self.pending.take() else {
            return Ok(None);
        };
        if p.aborted && !p.saw_abort_echo {
            // The ABORT crossed the end of the command: its own echo and
            // prompt are still to come.
            self.pending = Some(Pending {
                line: "ABORT".into(),
                deadline: Instant::now() + Duration::from_secs(2),
                timeout: Duration::from_secs(2),
                echo: None,
                lines: Vec::new(),
                aborted: false,
                saw_abort_echo: false,
                hidden: true,
            });
        }
        if p.hidden {
            return Ok(None);
        }
        let echo = p.echo.unwrap_or_default();
        if echo.trim() != p.line {
            return Err(Val2Error::Echo {
                sent: p.line,
                got: echo,
            });
        }
        if let Some(e) = p.lines.iter().find_map(|l| ControllerError::from_line(l)) {
            return Err(Val2Error::Controller(e));
        }
        Ok(Some(Reply { lines: p.lines }))
    }

    /// Runs one command to its prompt (blocking, at most `timeout`).
    pub fn command(&mut self, line: &str, timeout: Duration) -> Result<Reply, Val2Error> {
        self.start(line, timeout)?;
        loop {
            if let Some(r) = self.poll(Duration::from_millis(5))? {
                return Ok(r);
            }
        }
    }

    /// `WHERE`, parsed.
    pub fn where_now(&mut self) -> Result<WhereReply, Val2Error> {
        let r = self.command("WHERE", Duration::from_millis(500))?;
        Ok(protocol::parse_where(&r.lines)?)
    }

    /// `STATUS`, parsed.
    pub fn status(&mut self) -> Result<StatusReply, Val2Error> {
        let r = self.command("STATUS", Duration::from_millis(500))?;
        Ok(protocol::parse_status(&r.lines)?)
    }

    /// Bytes received that belong to no command (the path mode reads them).
    pub(crate) fn take_partial(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.partial)
    }

    /// The link, for the path mode (which owns the dialogue while it runs).
    pub(crate) fn link(&mut self) -> &mut L {
        &mut self.link
    }
}

#[cfg(test)]
mod tests;
