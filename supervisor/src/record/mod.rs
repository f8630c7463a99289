//! `dexctl record -o FILE.mcap` and `dexctl up --record FILE.mcap`:
//! recordings of the set's shared memory that Foxglove (or any MCAP
//! reader) opens without ROS — one channel per service, JSON messages
//! (`message_encoding` `json`) described by the JSON Schema of the shm type
//! (`schema_encoding` `jsonschema`), each message stamped with its sample's
//! own `CLOCK_MONOTONIC` time.
//!
//! [`channels`] knows the services and their types; [`session`] runs one
//! recording (drain thread, writing thread, drop counting); [`reserve`]
//! keeps the file endable on a full disk; [`cli`] is the command.

pub mod channels;
pub mod cli;
pub mod reserve;
pub mod session;
