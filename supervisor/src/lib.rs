//! dexctl, the supervisor: launches and watches the process set, and the
//! command-line tools that talk to a running set through shared memory.
//! The DIAL engine and the teleoperation mapper will live here too.

pub mod child;
pub mod clean;
pub mod dial;
pub mod echo;
pub mod health_board;
pub mod latency;
pub mod manifest;
pub mod plan;
pub mod restart;
pub mod status;
pub mod stop;
pub mod up;
pub mod world_cmd;
