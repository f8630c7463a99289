//! The host side of the real-time path mode (docs/protocols.md §3): after
//! `ALTER ON` the controller sends a status packet every 28 ms and the host
//! answers each with the pose increment for the next cycle.
//!
//! Timing at 9600 baud: a packet is 15 bytes, 15.6 ms on the line, so a host
//! that waited for the whole status packet before answering would need
//! 31 ms per exchange — more than the cycle. The session therefore answers
//! as soon as it has the status packet's sequence byte (the second byte),
//! with the increment chosen beforehand ([`AlterSession::set_increment`]);
//! the line is full duplex, so both packets fit in one cycle. The caller
//! must poll at least every couple of milliseconds.

use std::time::{Duration, Instant};

use crate::link::Link;
use crate::protocol::{
    ControllerError, Correction, LEAVE, PACKET_LEN, STATUS_HEADER, StatusPacket,
};
use crate::val2::{Val2, Val2Error, line_time};

/// A running path-mode session.
#[derive(Debug)]
pub struct AlterSession {
    buf: Vec<u8>,
    text: Vec<u8>,
    next: [f64; 6],
    hold: bool,
    /// The newest good status packet.
    pub last: Option<StatusPacket>,
    /// When it arrived.
    pub last_at: Option<Instant>,
    /// Corrections sent.
    pub answered: u64,
    /// Status packets that failed their checksum.
    pub bad_status: u64,
    /// Intervals between status packets, µs (for the jitter figures).
    pub intervals_us: Vec<u32>,
}

/// How a session ended when the controller left the mode by itself.
fn ended(text: &[u8]) -> Val2Error {
    let s = String::from_utf8_lossy(text);
    let e = s
        .split("\r\n")
        .find_map(ControllerError::from_line)
        .unwrap_or_else(|| ControllerError::Other("the controller left the path mode".into()));
    Val2Error::Controller(e)
}

impl AlterSession {
    /// Sends `ALTER ON` and waits for the first status packet.
    pub fn start<L: Link>(v: &mut Val2<L>, timeout: Duration) -> Result<Self, Val2Error> {
        if v.busy() {
            return Err(Val2Error::Busy("ALTER ON".into()));
        }
        let mut s = Self {
            buf: Vec::new(),
            text: Vec::new(),
            next: [0.0; 6],
            hold: true,
            last: None,
            last_at: None,
            answered: 0,
            bad_status: 0,
            intervals_us: Vec::new(),
        };
        v.link().write_all(b"ALTER ON\r")?;
        let deadline = Instant::now() + timeout + line_time(v.baud(), 30);
        let mut echo = v.take_partial();
        let mut byte = [0u8; 1];
        // The echo line first.
        while !echo.ends_with(b"\r\n") {
            if Instant::now() > deadline {
                return Err(Val2Error::Timeout {
                    command: "ALTER ON".into(),
                    after: timeout,
                });
            }
            if v.link().read_some(&mut byte, Duration::from_millis(5))? == 1 {
                echo.push(byte[0]);
            }
        }
        let echo = String::from_utf8_lossy(&echo[..echo.len() - 2]).into_owned();
        if echo.trim() != "ALTER ON" {
            return Err(Val2Error::Echo {
                sent: "ALTER ON".into(),
                got: echo,
            });
        }
        while s.last.is_none() {
            if Instant::now() > deadline {
                return Err(Val2Error::Timeout {
                    command: "ALTER ON".into(),
                    after: timeout,
                });
            }
            s.poll(v, Duration::from_millis(2))?;
        }
        Ok(s)
    }

    /// The increment (x, y, z mm; O, A, T deg) sent with the next answer.
    /// With `hold` it is sent in every cycle until changed; without, once,
    /// then zero (a stream that stops sending stops the arm).
    pub fn set_increment(&mut self, mm_deg: [f64; 6], hold: bool) {
        self.next = mm_deg;
        self.hold = hold;
    }

    /// Stops the arm at the next answer (zero increment from now on).
    pub fn stop_motion(&mut self) {
        self.set_increment([0.0; 6], true);
    }

    fn feed<L: Link>(&mut self, v: &mut Val2<L>, b: u8, answer: bool) -> Result<bool, Val2Error> {
        if !self.text.is_empty() {
            self.text.push(b);
            if self.text.ends_with(b"\r\n.") || self.text == b"." {
                return Err(ended(&self.text));
            }
            return Ok(false);
        }
        if self.buf.is_empty() {
            match b {
                STATUS_HEADER => self.buf.push(b),
                b'*' | b'.' | b'\r' | b'\n' => {
                    self.text.push(b);
                    if self.text == b"." {
                        return Err(ended(&self.text));
                    }
                }
                _ => {}
            }
            return Ok(false);
        }
        self.buf.push(b);
        if self.buf.len() == 2 && answer {
            let c = Correction::new(self.buf[1], self.next);
            v.link().write_all(&c.encode())?;
            self.answered += 1;
            if !self.hold {
                self.next = [0.0; 6];
            }
        }
        if self.buf.len() == PACKET_LEN {
            let mut p = [0u8; PACKET_LEN];
            p.copy_from_slice(&self.buf);
            self.buf.clear();
            match StatusPacket::decode(&p) {
                Ok(pkt) => {
                    let now = Instant::now();
                    if let Some(t) = self.last_at
                        && self.intervals_us.len() < 100_000
                    {
                        self.intervals_us
                            .push(now.duration_since(t).as_micros().min(u32::MAX as u128) as u32);
                    }
                    self.last = Some(pkt);
                    self.last_at = Some(now);
                    return Ok(true);
                }
                Err(_) => self.bad_status += 1,
            }
        }
        Ok(false)
    }

    /// Reads what arrived within `wait`, answering status packets as their
    /// sequence bytes come in. Returns whether a new status packet arrived.
    /// Fails when the controller left the mode (`*ALTER timeout*`, a
    /// location out of range) or the link failed.
    pub fn poll<L: Link>(&mut self, v: &mut Val2<L>, wait: Duration) -> Result<bool, Val2Error> {
        let mut buf = [0u8; 64];
        let n = v.link().read_some(&mut buf, wait)?;
        let mut fresh = false;
        for &b in &buf[..n] {
            fresh |= self.feed(v, b, true)?;
        }
        Ok(fresh)
    }

    /// Leaves the mode (`0x04`) and waits for the prompt.
    pub fn leave<L: Link>(mut self, v: &mut Val2<L>, timeout: Duration) -> Result<(), Val2Error> {
        v.link().write_all(&[LEAVE])?;
        let deadline = Instant::now() + timeout + line_time(v.baud(), 2 * PACKET_LEN);
        let mut buf = [0u8; 64];
        while Instant::now() < deadline {
            let n = v.link().read_some(&mut buf, Duration::from_millis(2))?;
            for &b in &buf[..n] {
                match self.feed(v, b, false) {
                    Ok(_) => {}
                    // The prompt: left as asked.
                    Err(Val2Error::Controller(ControllerError::Other(_))) => return Ok(()),
                    Err(e) => return Err(e),
                }
            }
        }
        Err(Val2Error::Timeout {
            command: "leave path mode".into(),
            after: timeout,
        })
    }
}
