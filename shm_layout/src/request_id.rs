//! Request ids, made one way for every client: the `request_id` of a
//! `HandCommand`, `ArmCommand` or `EmuControl` is matched against the
//! outcome the device reports, so two clients (two `dexctl` calls, a DIAL
//! run and a latency probe) must never use the same id, and 0 means "no
//! request".

use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

/// The maker of request ids (the ids themselves are the `u64` fields of the
/// command types).
#[derive(Debug, Clone, Copy)]
pub struct RequestId;

impl RequestId {
    /// A request id no other call, in this process or another, returns:
    /// the process id in the high bits and the monotonic time at the first
    /// call in the middle ones seed a counter; never 0.
    pub fn fresh() -> u64 {
        static NEXT: OnceLock<AtomicU64> = OnceLock::new();
        let next = NEXT.get_or_init(|| {
            let seed = (crate::monotonic_ns() << 16) ^ (u64::from(std::process::id()) << 48);
            AtomicU64::new(seed)
        });
        loop {
            let id = next.fetch_add(1, Ordering::Relaxed).wrapping_add(1);
            if id != 0 {
                return id;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_never_zero_and_never_repeat_in_a_process() {
        let ids: Vec<u64> = (0..1000).map(|_| RequestId::fresh()).collect();
        assert!(ids.iter().all(|&id| id != 0));
        let mut sorted = ids.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), ids.len());
    }
}
