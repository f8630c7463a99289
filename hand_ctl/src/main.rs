//! The `hand_ctl` process: parses the command line, runs the servo process
//! of the hand library, and prints its error chain once if it fails.

use std::process::ExitCode;

use clap::Parser;
use hand_ctl::Args;

fn main() -> ExitCode {
    let args = Args::parse();
    match hand_ctl::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("hand_ctl: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
