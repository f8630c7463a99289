//! `dexctl world`: the emulated world's objects and task outcome, as hw_emu
//! last published them on `emu/world`.

use std::time::{Duration, Instant};

use dex_runtime::ipc::Ipc;
use shm_layout::emu::{ObjectState, WorldState};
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
        "world {}: step {}, t = {:.2} s, table top at z = {:.3} m ({:.2} × {:.2} m about ({:.2}, {:.2}) m), robot links that touched the table: {}",
        w.world_file,
        w.step,
        w.sim_time_s,
        w.table_top_m,
        w.table_size_m[0],
        w.table_size_m[1],
        w.table_centre_m[0],
        w.table_centre_m[1],
        w.table_touches
    );
    let _ = writeln!(
        out,
        "{:<16} {:<9} {:>8} {:>8} {:>8} {:>7} {:>7} {:>7} {:<8} {:<5} {:>7} {:>7} {:<7} TOUCHING",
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
        "MAXTLT°",
        "ROBOT"
    );
    let objects = &w.objects[..(w.n_objects as usize).min(w.objects.len())];
    for o in objects {
        let held: String = (0..4)
            .filter(|f| o.held_by & (1 << f) != 0)
            .map(|f| char::from(b'0' + f as u8))
            .collect();
        let _ = writeln!(
            out,
            "{:<16} {:<9} {:>8.4} {:>8.4} {:>8.4} {:>7.1} {:>7.1} {:>7.1} {:<8} {:<5} {:>7.0} {:>7.1} {:<7} {}",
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
            o.max_tilt_deg,
            // Whether any robot link has touched it in the run.
            if o.touched_by_robot != 0 {
                "touched"
            } else {
                "-"
            },
            touching(o.touching, objects)
        );
    }
    out
}

/// The names of the objects `bits` marks (bit j = `objects[j]`), or `-`.
fn touching(bits: u16, objects: &[ObjectState]) -> String {
    let names: Vec<&str> = objects
        .iter()
        .enumerate()
        .filter(|(j, _)| *j < 16 && bits & (1 << j) != 0)
        .map(|(_, o)| o.name.as_str())
        .collect();
    if names.is_empty() {
        "-".to_string()
    } else {
        names.join(",")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_text_shows_touches_and_which_objects_touch() {
        let mut w = WorldState {
            step: 7,
            sim_time_s: 1.5,
            table_top_m: 0.1,
            n_objects: 3,
            table_touches: 2,
            table_centre_m: [0.55, 0.0],
            table_size_m: [0.9, 1.2],
            world_file: Default::default(),
            objects: [ObjectState::default(); shm_layout::emu::MAX_OBJECTS],
            joint_rad: [0.0; shm_layout::emu::ROBOT_JOINTS],
        };
        for (i, name) in ["a", "b", "c"].iter().enumerate() {
            w.objects[i].name.set(name);
            w.objects[i].kind.set("block");
        }
        w.objects[0].touching = 0b110;
        w.objects[1].touching = 0b001;
        w.objects[2].touching = 0b001;
        w.objects[1].touched_by_robot = 1;
        let text = render(&w);
        assert!(
            text.contains("robot links that touched the table: 2"),
            "{text}"
        );
        assert!(
            text.contains("table top at z = 0.100 m (0.90 × 1.20 m about (0.55, 0.00) m)"),
            "{text}"
        );
        // The last two columns: ROBOT and TOUCHING.
        let tail = |n: &str| {
            let l = text
                .lines()
                .find(|l| l.starts_with(&format!("{n} ")))
                .unwrap_or_else(|| panic!("no line for {n}: {text}"));
            let cols: Vec<&str> = l.split_whitespace().collect();
            cols[cols.len() - 2..].join(" ")
        };
        assert_eq!(tail("a"), "- b,c", "{text}");
        assert_eq!(tail("b"), "touched a", "{text}");
        assert_eq!(tail("c"), "- a", "{text}");
    }
}
