//! The process runtime that every process of the dexterous-hand system
//! shares, kept apart from the shared-memory types of `shm_layout`:
//!
//! - [`ipc`]: the iceoryx2 node, per-prefix configuration, typed
//!   publish/subscribe and event ports, and the file-permission checks of a
//!   prefix;
//! - [`process`]: signal handling, start epochs, heartbeats, the e-stop
//!   publisher and watch;
//! - [`rundir`]: the per-prefix run directory (`/tmp/dex-<prefix>/`) with
//!   the persisted e-stop latch and the pids of the set.

pub mod ipc;
pub mod process;
pub mod rundir;
