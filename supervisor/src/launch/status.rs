//! `dexctl status`: the status table of a running set, read from
//! `system/health` in shared memory, from any terminal.

use std::time::{Duration, Instant};

use dex_runtime::ipc::Ipc;

use crate::launch::health_board::{HealthBoard, render, row_of};

/// How long heartbeats are collected: a few heartbeat periods.
const LISTEN: Duration = Duration::from_millis(350);

/// Prints the table (or JSON); fails when no process of the prefix answers.
pub fn status(prefix: &str, json: bool) -> anyhow::Result<()> {
    let ipc = Ipc::open("dexctl_status", prefix)?;
    let mut board = HealthBoard::new(&ipc)?;
    let end = Instant::now() + LISTEN;
    while Instant::now() < end {
        board.poll();
        std::thread::sleep(Duration::from_millis(20));
    }
    let rows: Vec<_> = board.all().map(|h| row_of(h, 2000)).collect();
    if rows.is_empty() {
        anyhow::bail!(
            "no process of prefix {prefix:?} is publishing heartbeats: is the set up? (`dexctl up`, or set --prefix / DEX_PREFIX)"
        );
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        print!("{}", render(&rows));
    }
    Ok(())
}
