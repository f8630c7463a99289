//! Recorded touch traces: timestamped raw TUIO datagrams, recorded from the
//! TUIO socket and replayed into it through the same UDP path.
//!
//! **Format** (text, UTF-8, one datagram per line):
//!
//! ```text
//! # dexctl tuio trace v1
//! # any further line starting with '#' is a comment; blank lines are ignored
//! 0 2362756e646c65000000000000000001...
//! 10000000 2362756e646c6500...
//! ```
//!
//! The first line is the header [`HEADER`], exactly. Every other line is
//! `<t_ns> <hex>`: the datagram's arrival time in nanoseconds after the
//! first datagram of the trace (non-decreasing), a single space, and the
//! datagram's bytes in lower- or upper-case hex. Raw datagrams, not decoded
//! cursors, so a replay exercises the decoder exactly as the live input did,
//! garbage included.

use std::fmt;
use std::io::{self, BufRead, Write};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use super::listener::TuioListener;

/// The first line of every trace file.
pub const HEADER: &str = "# dexctl tuio trace v1";

/// One datagram of a trace.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TraceRecord {
    /// Time after the trace's first datagram, ns.
    pub t_ns: u64,
    pub datagram: Vec<u8>,
}

/// A trace that could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        #[source]
        source: io::Error,
    },
    /// A line is not what the format says.
    #[error("{file}:{line}: {message}")]
    Format {
        file: String,
        /// 1-based line number.
        line: usize,
        message: String,
    },
}

/// Writes a trace, header first.
#[derive(Debug)]
pub struct TraceWriter<W: Write> {
    out: W,
    last_t_ns: u64,
}

impl<W: Write> TraceWriter<W> {
    /// Starts a trace on `out` (writes the header).
    pub fn new(mut out: W) -> io::Result<Self> {
        writeln!(out, "{HEADER}")?;
        Ok(Self { out, last_t_ns: 0 })
    }

    /// Appends a datagram at `t_ns` (an earlier time than the last is
    /// written as the last, keeping the file valid).
    pub fn write(&mut self, t_ns: u64, datagram: &[u8]) -> io::Result<()> {
        let t = t_ns.max(self.last_t_ns);
        self.last_t_ns = t;
        writeln!(self.out, "{t} {}", Hex(datagram))
    }

    /// Flushes what was written to the sink.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// Flushes and returns the sink.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

struct Hex<'a>(&'a [u8]);

impl fmt::Display for Hex<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.iter().try_for_each(|b| write!(f, "{b:02x}"))
    }
}

/// Writes a whole trace.
pub fn write_trace<W: Write>(out: W, records: &[TraceRecord]) -> io::Result<W> {
    let mut w = TraceWriter::new(out)?;
    for r in records {
        w.write(r.t_ns, &r.datagram)?;
    }
    w.finish()
}

/// Reads a trace; `file` names it in errors.
pub fn read_trace<R: BufRead>(input: R, file: &str) -> Result<Vec<TraceRecord>, TraceError> {
    let fmt_err = |line: usize, message: String| TraceError::Format {
        file: file.to_string(),
        line,
        message,
    };
    let mut out = Vec::new();
    let mut last = 0u64;
    let mut saw_header = false;
    for (i, line) in input.lines().enumerate() {
        let n = i + 1;
        let line = line.map_err(|source| TraceError::Io {
            file: file.to_string(),
            source,
        })?;
        let line = line.trim_end_matches('\r');
        if n == 1 {
            saw_header = true;
            if line != HEADER {
                return Err(fmt_err(
                    n,
                    format!("expected the header {HEADER:?}, found {line:?}"),
                ));
            }
            continue;
        }
        if line.trim().is_empty() || line.starts_with('#') {
            continue;
        }
        let Some((t, hex)) = line.split_once(' ') else {
            return Err(fmt_err(n, "expected `<t_ns> <hex datagram>`".into()));
        };
        let t_ns: u64 = t
            .parse()
            .map_err(|_| fmt_err(n, format!("expected a time in ns, found {t:?}")))?;
        if t_ns < last {
            return Err(fmt_err(
                n,
                format!("time {t_ns} ns is before the previous line's {last} ns"),
            ));
        }
        last = t_ns;
        let datagram = parse_hex(hex).map_err(|col| {
            fmt_err(
                n,
                format!(
                    "expected hex digits in pairs, at column {}",
                    t.len() + 2 + col
                ),
            )
        })?;
        out.push(TraceRecord { t_ns, datagram });
    }
    if !saw_header {
        return Err(fmt_err(
            1,
            format!("expected the header {HEADER:?}, found an empty file"),
        ));
    }
    Ok(out)
}

/// Reads a trace file.
pub fn load_trace(path: &std::path::Path) -> Result<Vec<TraceRecord>, TraceError> {
    let file = path.display().to_string();
    let f = std::fs::File::open(path).map_err(|source| TraceError::Io {
        file: file.clone(),
        source,
    })?;
    read_trace(io::BufReader::new(f), &file)
}

/// The bytes of a hex string, or the 0-based column of the first bad digit.
fn parse_hex(s: &str) -> Result<Vec<u8>, usize> {
    let b = s.as_bytes();
    if !b.len().is_multiple_of(2) {
        return Err(b.len() - 1);
    }
    let digit = |i: usize| (b[i] as char).to_digit(16).ok_or(i);
    (0..b.len())
        .step_by(2)
        .map(|i| Ok((digit(i)? * 16 + digit(i + 1)?) as u8))
        .collect()
}

/// How a replay went.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ReplayStats {
    pub sent: u64,
    /// Worst lateness of a send against its recorded time.
    pub max_late: Duration,
}

/// How long [`replay`] keeps its socket after the last datagram: the
/// mapper takes a loopback datagram only while the socket that sent it
/// still exists (`dex_runtime::peer`), so a sender must not close it before
/// its datagrams are read.
pub const REPLAY_LINGER: Duration = Duration::from_millis(250);

/// Sends every datagram of `records` to `to` at its recorded time after
/// the start (real time; waits until each deadline on the monotonic clock,
/// never sends early), then keeps the socket for [`REPLAY_LINGER`].
pub fn replay(records: &[TraceRecord], to: SocketAddr) -> io::Result<ReplayStats> {
    let any: std::net::IpAddr = if to.is_ipv4() {
        std::net::Ipv4Addr::UNSPECIFIED.into()
    } else {
        std::net::Ipv6Addr::UNSPECIFIED.into()
    };
    let socket = UdpSocket::bind(SocketAddr::new(any, 0))?;
    let start = Instant::now();
    let mut stats = ReplayStats::default();
    for r in records {
        let deadline = start + Duration::from_nanos(r.t_ns);
        let now = Instant::now();
        if deadline > now {
            std::thread::sleep(deadline - now);
        }
        let late = Instant::now().saturating_duration_since(deadline);
        stats.max_late = stats.max_late.max(late);
        match socket.send_to(&r.datagram, to) {
            Ok(_) => stats.sent += 1,
            // Nobody listening yet: the datagram is lost, as on a network.
            Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {}
            Err(e) => return Err(io::Error::new(e.kind(), format!("sending to {to}: {e}"))),
        }
    }
    std::thread::sleep(REPLAY_LINGER);
    Ok(stats)
}

/// Records every datagram arriving on `listener` into `out`, times relative
/// to the first, until `stop(recorded so far)` says so (asked before each
/// datagram and at least every `poll`).
/// Returns the number of datagrams recorded.
pub fn record<W: Write>(
    listener: &mut TuioListener,
    out: &mut TraceWriter<W>,
    poll: Duration,
    mut stop: impl FnMut(u64) -> bool,
) -> io::Result<u64> {
    let mut first: Option<Instant> = None;
    let mut n = 0u64;
    while !stop(n) {
        let Some(d) = listener.recv_until(Instant::now() + poll)? else {
            continue;
        };
        let t0 = *first.get_or_insert(d.at);
        let t_ns = u64::try_from(d.at.duration_since(t0).as_nanos()).unwrap_or(u64::MAX);
        out.write(t_ns, d.bytes)?;
        // Flushed per datagram: a recording cut short keeps what it had.
        out.flush()?;
        n += 1;
    }
    Ok(n)
}

#[cfg(test)]
#[path = "trace_tests.rs"]
mod tests;
