//! `dexctl stop [--clear]`: latches (or clears) the emergency stop, and
//! waits until the processes that own devices confirm it in their
//! heartbeats.

use std::time::{Duration, Instant};

use shm_layout::ipc::Ipc;
use shm_layout::process::EStopPublisher;

use crate::health_board::HealthBoard;

/// Processes that must act on the latch.
const ACTORS: &[&str] = &["hand_ctl", "arm_bridge"];

/// Latches (`clear == false`) or clears the stop; prints who confirmed.
pub fn stop(prefix: &str, clear: bool) -> anyhow::Result<()> {
    let ipc = Ipc::open("dexctl_stop", prefix)?;
    let mut board = HealthBoard::new(&ipc)?;
    let origin = if clear {
        "dexctl stop --clear"
    } else {
        "dexctl stop"
    };
    let mut publisher = EStopPublisher::new(&ipc)?;
    publisher.send(!clear, origin)?;
    let want = !clear;
    let start = Instant::now();
    let end = start + Duration::from_secs(2);
    // Who is present is learnt from heartbeats: hear every process at least
    // three beats long before deciding that all present have confirmed.
    let discover = Duration::from_millis(3 * shm_layout::health::HEARTBEAT_PERIOD_MS);
    let mut confirmed: Vec<&str> = Vec::new();
    let mut present: Vec<&str> = Vec::new();
    while Instant::now() < end {
        board.poll();
        present = ACTORS
            .iter()
            .copied()
            .filter(|a| board.get(a).is_some())
            .collect();
        confirmed = present
            .iter()
            .copied()
            .filter(|a| board.get(a).is_some_and(|h| (h.estop != 0) == want))
            .collect();
        if !present.is_empty() && confirmed.len() == present.len() && start.elapsed() >= discover {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
        let _ = publisher.resend();
    }
    let what = if clear { "cleared" } else { "latched" };
    if present.is_empty() {
        println!(
            "emergency stop {what}; no hand_ctl or arm_bridge is running on prefix {prefix:?} to confirm it"
        );
        return Ok(());
    }
    let missing: Vec<_> = present.iter().filter(|p| !confirmed.contains(p)).collect();
    if missing.is_empty() {
        println!(
            "emergency stop {what}; confirmed by {}",
            confirmed.join(", ")
        );
        Ok(())
    } else {
        anyhow::bail!(
            "emergency stop {what}, but {} did not confirm within 2 s",
            missing
                .iter()
                .map(|s| s.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )
    }
}
