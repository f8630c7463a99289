//! The latest heartbeat of every process of a system, read from
//! `system/health`, and the status table that `dexctl up` and `dexctl
//! status` print.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use dex_runtime::ipc::{Ipc, IpcService};
use iceoryx2::port::subscriber::Subscriber;
use shm_layout::health::{Health, ProcessState};
use shm_layout::{monotonic_ns, services};

/// The newest heartbeat of each process, by process name.
#[derive(Debug)]
pub struct HealthBoard {
    subscriber: Subscriber<IpcService, Health, ()>,
    latest: BTreeMap<String, Health>,
}

impl HealthBoard {
    /// Subscribes to `system/health`.
    pub fn new(ipc: &Ipc) -> anyhow::Result<Self> {
        Ok(Self {
            subscriber: ipc.subscriber::<Health>(&services::SYSTEM_HEALTH)?,
            latest: BTreeMap::new(),
        })
    }

    /// Takes every pending heartbeat.
    pub fn poll(&mut self) {
        while let Ok(Some(s)) = self.subscriber.receive() {
            let h = *s;
            let name = h.process.as_str().to_string();
            let newer = self.latest.get(&name).is_none_or(|old| {
                old.pid != h.pid && h.time_ns >= old.time_ns
                    || h.seq > old.seq
                    || h.time_ns > old.time_ns
            });
            if newer {
                self.latest.insert(name, h);
            }
        }
    }

    /// The newest heartbeat of `process`.
    pub fn get(&self, process: &str) -> Option<&Health> {
        self.latest.get(process)
    }

    /// The newest heartbeat of `process` sent by `pid`, and its age in ms.
    pub fn of_pid(&self, process: &str, pid: u32) -> Option<(&Health, u64)> {
        self.latest
            .get(process)
            .filter(|h| h.pid == pid)
            .map(|h| (h, monotonic_ns().saturating_sub(h.time_ns) / 1_000_000))
    }

    /// Every process seen.
    pub fn all(&self) -> impl Iterator<Item = &Health> {
        self.latest.values()
    }
}

/// One row of the status table.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Row {
    pub process: String,
    pub pid: Option<u32>,
    pub state: String,
    pub loop_rate_hz: f64,
    pub faults: u64,
    pub heartbeat_age_ms: Option<u64>,
    pub restarts: Option<u32>,
    pub estop: bool,
    pub note: String,
    /// The process instance's start epoch (changes on every restart).
    pub epoch: Option<u64>,
}

/// A row from a heartbeat. A heartbeat older than `stale_ms` shows as `stale`.
pub fn row_of(h: &Health, stale_ms: u64) -> Row {
    let age = monotonic_ns().saturating_sub(h.time_ns) / 1_000_000;
    let state = if age > stale_ms {
        "stale".to_string()
    } else {
        ProcessState::try_from(h.state)
            .map(|s| s.name().to_string())
            .unwrap_or_else(|e| e.to_string())
    };
    Row {
        process: h.process.as_str().to_string(),
        pid: Some(h.pid),
        state,
        loop_rate_hz: h.loop_rate_hz,
        faults: h.faults,
        heartbeat_age_ms: Some(age),
        restarts: None,
        estop: h.estop != 0,
        note: h.fault_text.as_str().to_string(),
        epoch: Some(h.epoch),
    }
}

/// The note of `dexctl up`'s own heartbeat while nothing failed: the
/// restarts of its processes, `restarts: web×1 hand_ctl×2` (those never
/// restarted left out; empty when none was). The web console reads it back
/// with [`restarts_in_note`], so its restarts column says what `dexctl up`
/// counted, also for restarts it did not see itself.
pub fn restart_note<'a>(restarts: impl IntoIterator<Item = (&'a str, u32)>) -> String {
    let r: Vec<String> = restarts
        .into_iter()
        .filter(|&(_, n)| n > 0)
        .map(|(name, n)| format!("{name}×{n}"))
        .collect();
    if r.is_empty() {
        String::new()
    } else {
        format!("restarts: {}", r.join(" "))
    }
}

/// The restarts of a [`restart_note`], by process (an empty note: none);
/// `None` for a note that is something else (an error `dexctl up` reports
/// in its place).
pub fn restarts_in_note(note: &str) -> Option<BTreeMap<String, u32>> {
    if note.is_empty() {
        return Some(BTreeMap::new());
    }
    note.strip_prefix("restarts: ")?
        .split(' ')
        .map(|item| {
            let (name, n) = item.rsplit_once('×')?;
            Some((name.to_string(), n.parse().ok()?))
        })
        .collect()
}

/// The status table for people.
pub fn render(rows: &[Row]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<12} {:>8} {:<9} {:>9} {:>7} {:>8} {:>8} {:<5} NOTE",
        "PROCESS", "PID", "STATE", "RATE Hz", "FAULTS", "HB AGE", "RESTARTS", "ESTOP"
    );
    for r in rows {
        let _ = writeln!(
            out,
            "{:<12} {:>8} {:<9} {:>9} {:>7} {:>8} {:>8} {:<5} {}",
            r.process,
            r.pid.map_or("-".to_string(), |p| p.to_string()),
            r.state,
            if r.loop_rate_hz > 0.0 {
                format!("{:.1}", r.loop_rate_hz)
            } else {
                "-".into()
            },
            r.faults,
            r.heartbeat_age_ms
                .map_or("-".to_string(), |a| format!("{a} ms")),
            r.restarts.map_or("-".to_string(), |n| n.to_string()),
            if r.estop { "yes" } else { "no" },
            r.note
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::{restart_note, restarts_in_note};

    #[test]
    fn the_restart_note_reads_back_as_it_was_written() {
        assert_eq!(restart_note([("hand_ctl", 0), ("web", 0)]), "");
        assert_eq!(restarts_in_note(""), Some(Default::default()));
        let note = restart_note([("hand_ctl", 2), ("arm_bridge", 0), ("web", 1)]);
        assert_eq!(note, "restarts: hand_ctl×2 web×1");
        let back = restarts_in_note(&note).unwrap();
        assert_eq!(back.get("hand_ctl"), Some(&2));
        assert_eq!(back.get("web"), Some(&1));
        assert_eq!(back.get("arm_bridge"), None);
        assert_eq!(
            restarts_in_note("republish the emergency-stop latch: gone"),
            None
        );
        assert_eq!(restarts_in_note("restarts: web×x"), None);
    }
}
