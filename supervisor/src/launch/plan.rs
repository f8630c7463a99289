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

/// The transports the set's processes meet on: the hand bus (each side's
/// URI, empty when the manifest sets only the other side), the PTY paths and
/// the servo rate.
struct Transports {
    hand_bus: String,
    emu_bus: String,
    tactile_port: PathBuf,
    arm_port: PathBuf,
    rate: String,
}

/// The process name of the teleoperation mapper in the set (its heartbeat's).
pub const TELEOP: &str = "teleop";

/// Builds the plan of `loaded` for system `prefix`: each enabled process in
/// start order (hw_emu, tactile_ctl, hand_ctl, arm_bridge, and the
/// teleoperation mapper when the manifest has a `[teleop]` table).
pub fn plan(loaded: &Loaded, prefix: &str) -> anyhow::Result<Plan> {
    let m = &loaded.manifest;
    let bins = bin_dir();
    let link_dir = m
        .supervisor
        .link_dir
        .as_deref()
        .map(|d| loaded.path(d))
        .unwrap_or_else(|| PathBuf::from(format!("/tmp/dex-{prefix}")));
    let t = transports(loaded, &link_dir)?;
    let specs = [
        hw_emu_spec(loaded, &t)?,
        tactile_spec(loaded, &t),
        hand_spec(loaded, &t)?,
        arm_spec(loaded, &t),
    ];
    let mut procs: Vec<ProcSpec> = specs
        .into_iter()
        .flatten()
        .map(|(name, args)| ProcSpec {
            name,
            program: bins.join(name),
            args,
        })
        .collect();
    // The teleoperation mapper, last (it needs the hand's and the arm's
    // states): `dexctl teleop` on this manifest's `[teleop]`.
    if m.teleop.is_some() {
        let manifest = std::path::absolute(&loaded.file)
            .with_context(|| format!("[teleop]: find the manifest {}", loaded.file))?;
        procs.push(ProcSpec {
            name: TELEOP,
            program: bins.join("dexctl"),
            args: vec!["teleop".into(), "--config".into(), s(&manifest)],
        });
    }
    Ok(Plan {
        prefix: prefix.to_string(),
        procs,
        link_dir,
    })
}

/// The process name of the web front end in the set (its heartbeat's).
pub const WEB: &str = crate::web::state::WEB;

/// Adds the web front end to `plan`, last: `dexctl web --bind BIND` for
/// the mapper's TUIO address of the manifest. Its token (`token`, the first
/// line of `token_file`, or a generated one) is written to the run
/// directory, mode 0600, for the server (and a restarted one) to read: the
/// server's command line names that file, never the token (other users can
/// read command lines in /proc). The addresses to open are printed, with
/// the token, and the touch page's as a QR code on a terminal.
pub fn add_web(
    plan: &mut Plan,
    loaded: &Loaded,
    bind: &str,
    token: Option<&str>,
    token_file: Option<&Path>,
) -> anyhow::Result<()> {
    use crate::web::access;
    let web_opt = |e: String| {
        anyhow::anyhow!(
            "{}",
            e.replacen("--bind", "--web", 1)
                .replacen("--token-file", "--web-token-file", 1)
                .replacen("--token", "--web-token", 1)
        )
    };
    let addr = access::parse_bind(bind).map_err(|e| web_opt(e.to_string()))?;
    let given = match token_file {
        Some(f) => Some(access::read_token_file(f).map_err(|e| web_opt(e.to_string()))?),
        None => token.map(str::to_string),
    };
    let (token, _) = access::token_for(given.as_deref()).map_err(|e| web_opt(format!("{e:#}")))?;
    let tuio = loaded
        .manifest
        .teleop
        .as_ref()
        .map_or(crate::teleop::config::DEFAULT_TUIO, |t| t.tuio);
    let dir = dex_runtime::rundir::ensure_run_dir(&plan.prefix)
        .with_context(|| format!("create the run directory of prefix {:?}", plan.prefix))?;
    dex_runtime::rundir::write_atomic(&dir, crate::web::TOKEN_FILE, &format!("{token}\n"))
        .with_context(|| format!("write the web token into {}", dir.display()))?;
    let args = vec![
        "web".to_string(),
        "--bind".into(),
        addr.to_string(),
        "--tuio".into(),
        tuio.to_string(),
        "--token-file".into(),
        s(&dir.join(crate::web::TOKEN_FILE)),
    ];
    crate::web::print_addresses("dexctl: web front end", addr, &token, true, false, "");
    plan.procs.push(ProcSpec {
        name: WEB,
        program: bin_dir().join("dexctl"),
        args,
    });
    Ok(())
}

/// Explicit URIs and ports of the manifest, or loopback ones: a cannelloni
/// pair on free UDP ports for the hand bus, PTY links under `link_dir`.
fn transports(loaded: &Loaded, link_dir: &Path) -> anyhow::Result<Transports> {
    let m = &loaded.manifest;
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
    let port = |given: &Option<String>, link: &str| {
        given
            .as_deref()
            .map(|p| loaded.path(p))
            .unwrap_or(link_dir.join(link))
    };
    Ok(Transports {
        hand_bus,
        emu_bus,
        tactile_port: port(&m.tactile_ctl.port, "tactile"),
        arm_port: port(&m.arm_bridge.port, "arm"),
        rate: m.hand_ctl.rate_hz.get_ref().to_string(),
    })
}

/// A process to start: its name (and binary) and arguments.
type Spec = Option<(&'static str, Vec<String>)>;

fn hw_emu_spec(loaded: &Loaded, t: &Transports) -> anyhow::Result<Spec> {
    let m = &loaded.manifest;
    if !m.hw_emu.enabled {
        return Ok(None);
    }
    let devices: &Vec<String> = m.hw_emu.emulate.get_ref();
    let emulates = |d: &str| devices.iter().any(|x| x == d);
    let mut args = vec![
        "--world".into(),
        s(&loaded.path(&m.hw_emu.world)),
        "--model".into(),
        s(&loaded.path(&m.hw_emu.model)),
        "--emulate".into(),
        devices.join(","),
        "--servo-rate".into(),
        t.rate.clone(),
    ];
    if emulates("hand") {
        if t.emu_bus.is_empty() {
            anyhow::bail!(
                "{}: key `hw_emu.hand_bus`: expected the emulator's CAN URI, since hand_ctl.bus is set by hand",
                loaded.file
            );
        }
        args.extend(["--hand-bus".into(), t.emu_bus.clone()]);
    }
    if emulates("tactile") {
        args.extend(["--tactile-link".into(), s(&t.tactile_port)]);
    }
    if emulates("arm") {
        args.extend([
            "--arm-link".into(),
            s(&t.arm_port),
            "--arm-baud".into(),
            m.hw_emu.arm_baud.get_ref().to_string(),
            "--val2-dir".into(),
            s(&loaded.path(&m.hw_emu.val2_dir)),
        ]);
    }
    args.extend(m.hw_emu.args.iter().cloned());
    Ok(Some(("hw_emu", args)))
}

fn tactile_spec(loaded: &Loaded, t: &Transports) -> Spec {
    let c = &loaded.manifest.tactile_ctl;
    if !c.enabled {
        return None;
    }
    let mut args = vec![
        "--port".into(),
        s(&t.tactile_port),
        "--rate".into(),
        c.rate_hz.get_ref().to_string(),
        "--filter".into(),
        c.filter.get_ref().clone(),
    ];
    if let Some(cal) = &c.calibration {
        args.extend(["--calibration".into(), s(&loaded.path(cal))]);
    }
    args.extend(c.args.iter().cloned());
    Some(("tactile_ctl", args))
}

fn hand_spec(loaded: &Loaded, t: &Transports) -> anyhow::Result<Spec> {
    let h = &loaded.manifest.hand_ctl;
    if !h.enabled {
        return Ok(None);
    }
    if t.hand_bus.is_empty() {
        anyhow::bail!(
            "{}: key `hand_ctl.bus`: expected hand_ctl's CAN URI, since hw_emu.hand_bus is set by hand",
            loaded.file
        );
    }
    let mut args = vec![
        "--bus".into(),
        t.hand_bus.clone(),
        "--rate-hz".into(),
        t.rate.clone(),
        "--model".into(),
        s(&loaded.path(&h.model)),
        "--poses".into(),
        s(&loaded.path(&h.poses)),
    ];
    if let Some(c) = &h.candump {
        args.extend(["--candump".into(), s(&loaded.path(c))]);
    }
    args.extend(h.args.iter().cloned());
    Ok(Some(("hand_ctl", args)))
}

fn arm_spec(loaded: &Loaded, t: &Transports) -> Spec {
    let a = &loaded.manifest.arm_bridge;
    if !a.enabled {
        return None;
    }
    let mut args = vec![
        "--port".into(),
        s(&t.arm_port),
        "--baud".into(),
        a.baud.get_ref().to_string(),
    ];
    args.extend(a.args.iter().cloned());
    Some(("arm_bridge", args))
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
