//! arm_bridge: the VAL-II serial bridge to the PUMA 560 controller.
//!
//! - [`protocol`]: the link's wire formats (error lines, `WHERE`/`STATUS`
//!   text, locations, path-mode packets), shared with the emulator;
//! - [`puma560`]: the arm's kinematics (standard DH, closed-form IK);
//! - [`link`]: the serial port behind a small trait;
//! - [`val2`]: the monitor client; [`alter`]: the real-time path mode;
//! - [`val2_files`]: the stored program and location files, read the same
//!   way by the emulated controller and the DIAL checker;
//! - [`touch`]: move until touch; [`process`]: the bridge loop;
//! - [`cli`]: `dexctl arm …`.

pub mod alter;
pub mod cli;
pub mod link;
pub mod process;
pub mod protocol;
pub mod puma560;
pub mod touch;
pub mod val2;
pub mod val2_files;

use std::time::Duration;

/// Command line of the `arm_bridge` process.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "arm_bridge",
    about = "VAL-II serial bridge to the PUMA 560 controller"
)]
pub struct Args {
    /// Serial device of the controller (a PTY symlink under hw_emu).
    #[arg(long)]
    pub port: String,
    /// Line rate, baud (8N1).
    #[arg(long, default_value_t = 9600)]
    pub baud: u32,
    /// iceoryx2 system prefix.
    #[arg(long, env = dex_runtime::ipc::PREFIX_ENV, default_value = dex_runtime::ipc::DEFAULT_PREFIX)]
    pub prefix: String,
    /// `arm/state` publication rate, Hz.
    #[arg(long, default_value_t = 50.0)]
    pub state_hz: f64,
    /// `WHERE` polling period when the arm is idle, ms (at most 60000; less than 20 polls every 20).
    #[arg(long, default_value = "200", value_parser = |s: &str| dex_runtime::duration::Spec::MILLIS.at_most_s(60.0).parse(s))]
    pub where_ms: Duration,
    /// Longest a motion or program may take before it counts as lost, s.
    #[arg(long, default_value = "300", value_parser = |s: &str| dex_runtime::duration::Spec::SECONDS.at_most_s(86_400.0).parse(s))]
    pub motion_timeout_s: Duration,
}

/// Runs the bridge process until SIGINT/SIGTERM.
pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = process::BridgeConfig {
        port: args.port,
        baud: args.baud,
        state_hz: args.state_hz,
        where_period: args.where_ms.max(Duration::from_millis(20)),
        motion_timeout: args.motion_timeout_s.max(Duration::from_secs(1)),
        command_timeout: Duration::from_secs(3),
    };
    process::run(cfg, &args.prefix)
}
