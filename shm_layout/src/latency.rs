//! `latency/ping` and `latency/pong`: the samples `dexctl latency` sends
//! between two of its own processes to measure the shared-memory path (and,
//! on services of the same payload created with iceoryx2 alone, the
//! baseline it is compared with).

use iceoryx2::prelude::ZeroCopySend;

/// One ping (or the pong answering it).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dex.LatencyPing.v1")]
pub struct LatencyPing {
    /// The measuring run (its pid and start time): pongs of another run are ignored.
    pub run_id: u64,
    /// Ping number within the run (`u64::MAX`: the echo process is ready).
    pub seq: u64,
    /// Sender's monotonic time at publication, ns.
    pub sent_ns: u64,
    /// Echo process's monotonic time when it received the ping, ns (pongs only).
    pub rx_ns: u64,
    /// Padding to a typical small message.
    pub payload: [u8; 32],
}
const _: () = assert!(core::mem::size_of::<LatencyPing>() == 64);
