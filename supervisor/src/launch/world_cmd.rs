//! `dexctl world`: the emulated world's objects and task outcome, as hw_emu
//! last published them on `emu/world`.

use std::time::{Duration, Instant};

use dex_runtime::ipc::Ipc;
use shm_layout::emu::WorldState;
use shm_layout::services;

/// Waits up to `wait` for the newest world sample.
pub fn latest_world(prefix: &str, wait: Duration) -> anyhow::Result<WorldState> {
    let ipc = Ipc::open("dexctl_world", prefix)?;
    let sub = ipc.subscriber::<WorldState>(&services::EMU_WORLD)?;
    let end = Instant::now() + wait;
    let mut latest = None;
    while Instant::now() < end {
        while let Ok(Some(s)) = sub.receive() {
            latest = Some(*s);
        }
        if latest.is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    latest.ok_or_else(|| {
        anyhow::anyhow!(
            "no world on prefix {prefix:?}: is hw_emu running? (`dexctl up` starts it; real hardware has no world)"
        )
    })
}

/// Prints the world.
pub fn world(prefix: &str, json: bool) -> anyhow::Result<()> {
    let w = latest_world(prefix, Duration::from_secs(2))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&w)?);
        return Ok(());
    }
    print!("{}", render(&w));
    Ok(())
}

/// The world for people.
pub fn render(w: &WorldState) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "world {}: step {}, t = {:.2} s, table top at z = {:.3} m",
        w.world_file, w.step, w.sim_time_s, w.table_top_m
    );
    let _ = writeln!(
        out,
        "{:<16} {:<9} {:>8} {:>8} {:>8} {:>7} {:>7} {:>7} {:<8} {:<5} {:>7} {:>7}",
        "OBJECT",
        "KIND",
        "X m",
        "Y m",
        "Z m",
        "ROLL°",
        "PITCH°",
        "YAW°",
        "HELD BY",
        "TABLE",
        "UNSCR°",
        "MAXTLT°"
    );
    for o in w.objects.iter().take(w.n_objects as usize) {
        let held: String = (0..4)
            .filter(|f| o.held_by & (1 << f) != 0)
            .map(|f| char::from(b'0' + f as u8))
            .collect();
        let _ = writeln!(
            out,
            "{:<16} {:<9} {:>8.4} {:>8.4} {:>8.4} {:>7.1} {:>7.1} {:>7.1} {:<8} {:<5} {:>7.0} {:>7.1}",
            o.name.as_str(),
            o.kind.as_str(),
            o.position_m[0],
            o.position_m[1],
            o.position_m[2],
            o.rpy_deg[0],
            o.rpy_deg[1],
            o.rpy_deg[2],
            if held.is_empty() {
                "-".to_string()
            } else {
                held
            },
            if o.on_table != 0 { "yes" } else { "no" },
            o.unscrewed_deg,
            o.max_tilt_deg
        );
    }
    out
}
