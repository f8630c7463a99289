//! dexctl, the supervisor, as a library with one folder per part; the
//! binary (`main.rs`) is a thin command-line shell over them:
//!
//! - [`launch`]: the manifest, the launch plan, starting, watching and
//!   restarting the process set (`dexctl up`), and the tools that talk to a
//!   running set (`status`, `stop`, `clean`, `world`);
//! - [`dial`]: the DIAL timeline-script engine (`dexctl check`, `dexctl run`);
//! - [`latency`]: end-to-end latency measurement (`dexctl latency`) and its
//!   echo process;
//! - [`teleop`]: teleoperation (`dexctl teleop`): TUIO input, finger
//!   registration, the touch → target mapping, touch traces, and the
//!   streams to the hand and the arm;
//! - [`web`]: the browser front end (`dexctl web`, `dexctl up --web`): the
//!   console and the touch page, served over HTTP and a WebSocket.

pub mod dial;
pub mod latency;
pub mod launch;
pub mod record;
pub mod teleop;
pub mod web;

/// Checks a process name given on a command line (`--name`): what a
/// heartbeat carries — 1 to 20 bytes of letters, digits, `_` and `-`.
pub fn process_name(s: &str) -> Result<String, String> {
    let ok = !s.is_empty()
        && s.len() <= 20
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(s.to_string())
    } else {
        Err(format!(
            "{s:?}: a process name is 1 to 20 bytes of letters, digits, `_` and `-`"
        ))
    }
}

#[cfg(test)]
mod process_name_tests {
    #[test]
    fn a_process_name_is_short_and_plain() {
        assert_eq!(super::process_name("latency_web").unwrap(), "latency_web");
        for bad in ["", "a b", "web/1", "abcdefghijklmnopqrstu"] {
            let e = super::process_name(bad).unwrap_err();
            assert!(e.contains("1 to 20 bytes"), "{bad:?}: {e}");
        }
    }
}
