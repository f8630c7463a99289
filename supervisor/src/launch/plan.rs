//! Turns a manifest into the processes to start: program, arguments and
//! order. Loopback transports left open by the manifest are filled in here
//! (free UDP ports for the hand bus, PTY links under the link directory).

use std::net::UdpSocket;
use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::launch::manifest::Loaded;

/// One process of the set.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProcSpec {
    /// Process (and binary) name.
    pub name: &'static str,
    /// The program to run.
    pub program: PathBuf,
    /// Its arguments.
    pub args: Vec<String>,
}

/// The processes of a set, in start order (stopped in reverse).
#[derive(Debug, Clone)]
pub struct Plan {
    pub prefix: String,
    pub procs: Vec<ProcSpec>,
    /// Directory holding the emulator's PTY links (removed at shutdown).
    pub link_dir: PathBuf,
}

fn free_udp_port() -> anyhow::Result<u16> {
    Ok(UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .context("pick a free UDP port on 127.0.0.1 for the hand bus")?
        .port())
}

/// Where the workspace binaries are: next to this `dexctl`.
pub fn bin_dir() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("."))
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// Builds the plan of `loaded` for system `prefix`.
pub fn plan(loaded: &Loaded, prefix: &str) -> anyhow::Result<Plan> {
    let m = &loaded.manifest;
    let bins = bin_dir();
    let link_dir = m
        .supervisor
        .link_dir
        .as_deref()
        .map(|d| loaded.path(d))
        .unwrap_or_else(|| PathBuf::from(format!("/tmp/dex-{prefix}")));
    let emulates = |d: &str| m.hw_emu.enabled && m.hw_emu.emulate.get_ref().iter().any(|x| x == d);

    // Hand bus: explicit URIs, or a loopback cannelloni pair on free ports.
    let (hand_bus, emu_bus) = match (&m.hand_ctl.bus, &m.hw_emu.hand_bus) {
        (Some(h), Some(e)) => (h.get_ref().clone(), e.get_ref().clone()),
        (Some(h), None) => (h.get_ref().clone(), String::new()),
        (None, Some(e)) => (String::new(), e.get_ref().clone()),
        (None, None) => {
            let a = free_udp_port()?;
            let mut b = free_udp_port()?;
            while b == a {
                b = free_udp_port()?;
            }
            (
                format!("cannelloni:127.0.0.1:{a}@127.0.0.1:{b}"),
                format!("cannelloni:127.0.0.1:{b}@127.0.0.1:{a}"),
            )
        }
    };
    let tactile_port = m
        .tactile_ctl
        .port
        .as_deref()
        .map(|p| loaded.path(p))
        .unwrap_or(link_dir.join("tactile"));
    let arm_port = m
        .arm_bridge
        .port
        .as_deref()
        .map(|p| loaded.path(p))
        .unwrap_or(link_dir.join("arm"));
    let rate = m.hand_ctl.rate_hz.get_ref().to_string();

    let mut procs = Vec::new();
    if m.hw_emu.enabled {
        let devices: Vec<String> = m.hw_emu.emulate.get_ref().clone();
        let mut args = vec![
            "--world".into(),
            s(&loaded.path(&m.hw_emu.world)),
            "--model".into(),
            s(&loaded.path(&m.hw_emu.model)),
            "--emulate".into(),
            devices.join(","),
            "--servo-rate".into(),
            rate.clone(),
        ];
        if emulates("hand") {
            if emu_bus.is_empty() {
                anyhow::bail!(
                    "{}: key `hw_emu.hand_bus`: expected the emulator's CAN URI, since hand_ctl.bus is set by hand",
                    loaded.file
                );
            }
            args.extend(["--hand-bus".into(), emu_bus.clone()]);
        }
        if emulates("tactile") {
            args.extend(["--tactile-link".into(), s(&tactile_port)]);
        }
        if emulates("arm") {
            args.extend([
                "--arm-link".into(),
                s(&arm_port),
                "--arm-baud".into(),
                m.hw_emu.arm_baud.get_ref().to_string(),
                "--val2-dir".into(),
                s(&loaded.path(&m.hw_emu.val2_dir)),
            ]);
        }
        args.extend(m.hw_emu.args.iter().cloned());
        procs.push(ProcSpec {
            name: "hw_emu",
            program: bins.join("hw_emu"),
            args,
        });
    }
    if m.tactile_ctl.enabled {
        let t = &m.tactile_ctl;
        let mut args = vec![
            "--port".into(),
            s(&tactile_port),
            "--rate".into(),
            t.rate_hz.get_ref().to_string(),
            "--filter".into(),
            t.filter.get_ref().clone(),
        ];
        if let Some(c) = &t.calibration {
            args.extend(["--calibration".into(), s(&loaded.path(c))]);
        }
        args.extend(t.args.iter().cloned());
        procs.push(ProcSpec {
            name: "tactile_ctl",
            program: bins.join("tactile_ctl"),
            args,
        });
    }
    if m.hand_ctl.enabled {
        let h = &m.hand_ctl;
        if hand_bus.is_empty() {
            anyhow::bail!(
                "{}: key `hand_ctl.bus`: expected hand_ctl's CAN URI, since hw_emu.hand_bus is set by hand",
                loaded.file
            );
        }
        let mut args = vec![
            "--bus".into(),
            hand_bus,
            "--rate-hz".into(),
            rate,
            "--model".into(),
            s(&loaded.path(&h.model)),
            "--poses".into(),
            s(&loaded.path(&h.poses)),
        ];
        if let Some(c) = &h.candump {
            args.extend(["--candump".into(), s(&loaded.path(c))]);
        }
        args.extend(h.args.iter().cloned());
        procs.push(ProcSpec {
            name: "hand_ctl",
            program: bins.join("hand_ctl"),
            args,
        });
    }
    if m.arm_bridge.enabled {
        let a = &m.arm_bridge;
        let mut args = vec![
            "--port".into(),
            s(&arm_port),
            "--baud".into(),
            a.baud.get_ref().to_string(),
        ];
        args.extend(a.args.iter().cloned());
        procs.push(ProcSpec {
            name: "arm_bridge",
            program: bins.join("arm_bridge"),
            args,
        });
    }
    Ok(Plan {
        prefix: prefix.to_string(),
        procs,
        link_dir,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_overridden_world_is_the_one_hw_emu_is_started_with() {
        let cwd = tempfile::tempdir().unwrap();
        let world = cwd.path().join("bulb.toml");
        std::fs::write(&world, "").unwrap();
        let mut loaded = crate::launch::manifest::builtin();
        loaded
            .override_world(Path::new("bulb.toml"), cwd.path())
            .unwrap();
        let plan = plan(&loaded, "tplanworld").unwrap();
        let emu = plan.procs.iter().find(|p| p.name == "hw_emu").unwrap();
        let at = emu.args.iter().position(|a| a == "--world").unwrap();
        assert_eq!(emu.args[at + 1], world.display().to_string());
    }
}
