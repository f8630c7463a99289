//! What a one-shot client (`hand_ctl cmd …`, `arm_bridge cmd …`) watches
//! while its request is pending, with one set of rules and messages for
//! every device: the device restarting (another start epoch: the request
//! is lost), the device falling silent (it stopped: nothing is left to
//! cancel), Ctrl-C / SIGTERM and the client's own deadline (the client
//! gives up, and cancels or detaches).
//!
//! ```
//! use dex_runtime::client::PendingRequest;
//! use std::time::{Duration, Instant};
//! let mut p = PendingRequest::new(
//!     "hand_ctl", "hand/state", "request 0x1 (goto)", 7, Instant::now(), Duration::from_secs(5),
//! );
//! assert!(p.state(7).is_ok());
//! assert!(p.state(8).unwrap_err().to_string().contains("the request is lost"));
//! assert!(p.check(Instant::now()).unwrap().is_none());
//! ```

use std::time::{Duration, Instant};

/// A device state older than this while a request is pending: the device
/// process is gone.
pub const SILENT: Duration = Duration::from_secs(2);

/// Why the wait for a request ended without its outcome.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PendingError {
    /// The device came back as another instance.
    #[error(
        "{device} restarted (epoch {was:#x} -> {now:#x}) while {what} was pending: the request is lost"
    )]
    Restarted {
        /// The device process.
        device: &'static str,
        /// The request, for the user.
        what: String,
        /// The epoch the request was sent to.
        was: u64,
        /// The epoch seen now.
        now: u64,
    },
    /// No state for [`SILENT`].
    #[error(
        "{service} silent for {secs:.1} s while {what} was pending: {device} stopped (nothing left to cancel)"
    )]
    Silent {
        /// The device process.
        device: &'static str,
        /// Its state service.
        service: &'static str,
        /// The request, for the user.
        what: String,
        /// How long it has been silent (s).
        secs: f64,
    },
}

/// Why the client gives up on a request that is still running.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GiveUp {
    /// SIGINT or SIGTERM arrived.
    Interrupted,
    /// The client's timeout passed (s).
    TimedOut(f64),
}

impl core::fmt::Display for GiveUp {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            GiveUp::Interrupted => write!(f, "interrupted (SIGINT/SIGTERM)"),
            GiveUp::TimedOut(s) => write!(f, "has no outcome after {s:.1} s"),
        }
    }
}

/// One pending request of a client.
#[derive(Debug)]
pub struct PendingRequest {
    device: &'static str,
    service: &'static str,
    what: String,
    epoch: u64,
    last_state: Instant,
    deadline: Instant,
    timeout: Duration,
}

impl PendingRequest {
    /// A request described as `what` ("request 0x… (goto)"), sent to the
    /// `device` instance of start epoch `epoch`, whose states come on
    /// `service`; the client gives up `timeout` after `started` (when it
    /// began, before it looked for the device).
    pub fn new(
        device: &'static str,
        service: &'static str,
        what: impl Into<String>,
        epoch: u64,
        started: Instant,
        timeout: Duration,
    ) -> Self {
        Self {
            device,
            service,
            what: what.into(),
            epoch,
            last_state: Instant::now(),
            deadline: started + timeout,
            timeout,
        }
    }

    /// The request, for the user.
    pub fn what(&self) -> &str {
        &self.what
    }

    /// A state of start epoch `epoch` arrived.
    pub fn state(&mut self, epoch: u64) -> Result<(), PendingError> {
        self.last_state = Instant::now();
        if epoch != self.epoch {
            return Err(PendingError::Restarted {
                device: self.device,
                what: self.what.clone(),
                was: self.epoch,
                now: epoch,
            });
        }
        Ok(())
    }

    /// Checked once per pass at `now`: an error once the device has been
    /// silent for [`SILENT`]; `Some` when the client should give up
    /// (a termination signal, or the deadline passed).
    pub fn check(&self, now: Instant) -> Result<Option<GiveUp>, PendingError> {
        let quiet = now.saturating_duration_since(self.last_state);
        if quiet > SILENT {
            return Err(PendingError::Silent {
                device: self.device,
                service: self.service,
                what: self.what.clone(),
                secs: quiet.as_secs_f64(),
            });
        }
        if crate::process::terminate_requested() {
            return Ok(Some(GiveUp::Interrupted));
        }
        Ok((now > self.deadline).then_some(GiveUp::TimedOut(self.timeout.as_secs_f64())))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_silent_device_ends_the_wait_with_who_and_how_long() {
        let now = Instant::now();
        let p = PendingRequest::new(
            "arm_bridge",
            "arm/state",
            "request 9 (move)",
            1,
            now,
            SILENT * 4,
        );
        let e = p
            .check(Instant::now() + SILENT * 2)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with(
                "arm/state silent for 4.0 s while request 9 (move) was pending: arm_bridge stopped"
            ),
            "{e}"
        );
    }

    #[test]
    fn the_deadline_gives_up_with_the_timeout_in_the_message() {
        let now = Instant::now();
        let mut p = PendingRequest::new(
            "hand_ctl",
            "hand/state",
            "r",
            3,
            now,
            Duration::from_millis(1500),
        );
        let later = Instant::now() + Duration::from_millis(1600);
        p.last_state = later;
        let g = p.check(later).expect("not silent");
        assert_eq!(g, Some(GiveUp::TimedOut(1.5)));
        assert_eq!(
            g.map(|g| g.to_string()).as_deref(),
            Some("has no outcome after 1.5 s")
        );
    }
}
