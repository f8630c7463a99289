//! Teleoperation front end (`dexctl teleop`): TUIO touches in, fingertip
//! targets out. The pipeline, one stage per module, each pure (time is an
//! argument) except the two that own a socket:
//!
//! 1. [`listener`] — the UDP socket (loopback 3333 by default), waited on
//!    with a deadline so a loop steps on a frame or on its tick;
//! 2. [`tuio`] — TUIO 1.1 `/tuio/2Dcur` decoding as the reference client
//!    does (frames applied at `fseq`, late frames dropped), with a frame
//!    counter per source, `/dexctl/accel` attitude, and bad input counted;
//! 3. [`registration`] — which cursor is which finger (thumb, index,
//!    middle, ring in placement order), re-identification after a short
//!    lift, and the lift-and-replace clutch;
//! 4. [`mapping`] (with [`tilt`]) — touch → target in a control region on
//!    the workspace plane, clutch re-anchoring without jumps, edge
//!    scrolling, tilt for height;
//! 5. [`config`] — the `[teleop]` manifest keys and their defaults;
//! 6. [`trace`] and [`builder`] — recorded traces of raw datagrams
//!    (record, replay in real time) and synthesised ones for tests and
//!    task traces; [`cli`] — `dexctl teleop --record` / `--replay`.
//!
//! 7. [`drive`] — streams the IK's joint targets to the devices
//!    (`hand/command` stream, `arm/command` stream start/increment/stop)
//!    and reads back what they reached.
//!
//! 8. [`mapper`] — one cycle: targets → holds (e-stop, clutch, stale
//!    input) → one whole-body IK step seeded with the arm's measured joints
//!    → the step taken only if the IK moved and nothing collides; every hold
//!    says why; [`run`] — `dexctl teleop`, the loop that feeds it from the
//!    listener and streams its answer through [`drive`]; [`state`] —
//!    each cycle published on `teleop/state` for consoles and touch pages.
//!
//! A mapper cycle is: `listener.recv_until(next_tick)` → `decoder.feed` →
//! for each frame `registration.apply` → `mapping.step` (also on a tick with
//! no frame, for scrolling, tilt and holding).

pub mod builder;
pub mod cli;
pub mod config;
pub mod drive;
pub mod listener;
pub mod mapper;
pub mod mapping;
pub mod registration;
pub mod run;
pub mod state;
pub mod tilt;
pub mod trace;
pub mod tuio;
