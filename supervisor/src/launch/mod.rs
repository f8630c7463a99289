//! Launching and watching the process set: the manifest, the launch plan,
//! the supervised children with their restart policy and health board
//! (`dexctl up`), and the tools that act on a running set (`dexctl status`,
//! `stop`, `clean`, `world`).

pub mod child;
pub mod clean;
pub mod health_board;
pub mod manifest;
pub mod plan;
pub mod restart;
pub mod status;
pub mod stop;
pub mod up;
pub mod world_cmd;
