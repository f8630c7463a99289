//! The process runtime that every process of the dexterous-hand system
//! shares, kept apart from the shared-memory types of `shm_layout`:
//!
//! - [`client`]: what a one-shot client watches while its request is
//!   pending (the device restarting or falling silent, signals, its timeout);
//! - [`duration`]: the one parser of durations given on a command line or
//!   in a manifest (finite, above 0 or from 0, bounded);
//! - [`ipc`]: the iceoryx2 node, per-prefix configuration, typed
//!   publish/subscribe and event ports, and the file-permission checks of a
//!   prefix;
//! - [`peer`]: which user owns the other end of a loopback socket (the
//!   check every loopback transport makes on each datagram and connection);
//! - [`process`]: signal handling, start epochs, heartbeats, the e-stop
//!   publisher and watch;
//! - [`rundir`]: the per-prefix run directory (`/tmp/dex-<prefix>/`) with
//!   the persisted e-stop latch and the pids of the set;
//! - [`runner`]: the one shape of every process — a
//!   [`Lifecycle`](runner::Lifecycle) (start, step with the time passed in,
//!   stop) that supplies the process's own work, and
//!   [`run`](runner::run), which owns the signals, the node, the heartbeat,
//!   the loop figures, the e-stop watch and the shutdown order.
//!
//! A process crate's `run()` builds its configuration and calls
//! `dex_runtime::runner::run::<TheProcess>(prefix, config)`; everything
//! that is the same in every process lives here, once.

pub mod client;
pub mod duration;
pub mod ipc;
pub mod peer;
pub mod process;
pub mod rundir;
pub mod runner;
