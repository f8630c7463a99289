//! Real-time set-up of the servo thread, as cyclictest does it: lock memory
//! (no page faults in the loop), ask for SCHED_FIFO, and hold a PM QoS
//! request for zero CPU wake-up latency (`/dev/cpu_dma_latency`, so idle
//! CPUs poll instead of halting; on a VM this also spares the hypervisor's
//! halt/wake round trip on every bus datagram). Any of them may be refused
//! (no CAP_IPC_LOCK / CAP_SYS_NICE / root, a container); the servo then
//! carries on with one warning.

use std::fs::File;
use std::io::Write as _;

/// Holds the real-time set-up: the PM QoS request lasts while this lives.
#[derive(Debug)]
pub struct RealTime {
    _pm_qos: Option<File>,
    fifo: bool,
}

impl RealTime {
    /// Whether the thread got SCHED_FIFO.
    pub fn fifo(&self) -> bool {
        self.fifo
    }
}

/// Locks the process's memory, raises the calling thread to SCHED_FIFO at
/// `priority` and requests zero CPU wake-up latency. Returns the guard and a
/// warning to print once when something was refused.
pub fn make_realtime(priority: i32) -> (RealTime, Option<String>) {
    let mut refused = Vec::new();
    // SAFETY: plain system calls with valid arguments.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
        refused.push(format!("mlockall: {}", std::io::Error::last_os_error()));
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid sched_param; 0 means the calling thread.
    let fifo = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0;
    if !fifo {
        refused.push(format!(
            "SCHED_FIFO {priority}: {}",
            std::io::Error::last_os_error()
        ));
    }
    let pm_qos = match File::options().write(true).open("/dev/cpu_dma_latency") {
        // The request is a native-endian i32 in µs, held while the file is open.
        Ok(mut f) => match f.write_all(&0i32.to_ne_bytes()) {
            Ok(()) => Some(f),
            Err(e) => {
                refused.push(format!("/dev/cpu_dma_latency: {e}"));
                None
            }
        },
        Err(e) => {
            refused.push(format!("/dev/cpu_dma_latency: {e}"));
            None
        }
    };
    let warning = (!refused.is_empty()).then(|| {
        format!(
            "running without full real-time set-up ({}); grant CAP_IPC_LOCK and CAP_SYS_NICE (or raise RLIMIT_MEMLOCK/RLIMIT_RTPRIO) and write access to /dev/cpu_dma_latency for the lowest jitter",
            refused.join("; ")
        )
    });
    (
        RealTime {
            _pm_qos: pm_qos,
            fifo,
        },
        warning,
    )
}
