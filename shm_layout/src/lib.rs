//! Shared-memory message types and service names that every process of the
//! dexterous-hand system shares (the iceoryx2 set-up and the process
//! runtime are in `dex_runtime`).
//!
//! Everything that crosses a process boundary is defined here, once, as a
//! plain `#[repr(C)]`, `Copy`, fixed-size type deriving iceoryx2's
//! `ZeroCopySend`, with a versioned type name and a compile-time size
//! assertion: a layout change is a compile error here and a refused
//! connection between mismatched binaries, never a corrupted robot.
//!
//! Conventions: SI units in field names (`_rad`, `_n`, `_m`, `_s`, `_ns`),
//! except where a field says otherwise; fingers `f` are 0 thumb, 1 index,
//! 2 middle, 3 ring; joints `j` are 0 abduction, 1 MCP, 2 PIP, 3 DIP.
//! Enumerations are carried as raw `u8` so that a byte written by a
//! mismatched or faulty peer can never be an invalid Rust enum; each has a
//! `TryFrom<u8>` conversion.

pub mod arm;
pub mod dial;
mod empty;
pub mod emu;
pub mod hand;
pub mod health;
pub mod latency;
pub mod mask;
pub mod request_id;
pub mod ring;
pub mod services;
pub mod tactile;
pub mod teleop;
pub mod text;
pub mod wire_enum;

pub use mask::{FingerMask, JointMask};
pub use request_id::RequestId;
pub use text::FixedText;

/// Version of every layout in this crate. Bump it on any change of a shared
/// type; processes refuse to connect to services created by another version.
pub const LAYOUT_VERSION: u32 = 7;

/// Number of fingers of the hand.
pub const FINGERS: usize = 4;
/// Joints per finger.
pub const JOINTS_PER_FINGER: usize = 4;
/// Joints of the arm.
pub const ARM_JOINTS: usize = 6;

/// Nanoseconds on the system-wide monotonic clock (`CLOCK_MONOTONIC`), the
/// time base that every process stamps its samples with, so that latencies
/// can be measured across processes.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime only writes the timespec behind the valid pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
}
