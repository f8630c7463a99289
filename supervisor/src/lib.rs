//! dexctl, the supervisor, as a library with one folder per part; the
//! binary (`main.rs`) is a thin command-line shell over them:
//!
//! - [`launch`]: the manifest, the launch plan, starting, watching and
//!   restarting the process set (`dexctl up`), and the tools that talk to a
//!   running set (`status`, `stop`, `clean`, `world`);
//! - [`dial`]: the DIAL timeline-script engine (`dexctl check`, `dexctl run`);
//! - [`latency`]: end-to-end latency measurement (`dexctl latency`) and its
//!   echo process;
//! - [`teleop`]: teleoperation (`dexctl teleop`): TUIO input, finger
//!   registration, the touch → target mapping, touch traces, and the
//!   streams to the hand and the arm;
//! - [`web`]: the browser front end (`dexctl web`, `dexctl up --web`): the
//!   console and the touch page, served over HTTP and a WebSocket.

pub mod dial;
pub mod latency;
pub mod launch;
pub mod record;
pub mod teleop;
pub mod web;
