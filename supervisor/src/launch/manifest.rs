//! The TOML manifest that describes a process set: which processes run,
//! their transports, rates and files. With no manifest the built-in default
//! (`default_manifest.toml`) runs everything on hw_emu over loopback
//! transports. A bad manifest is refused before anything starts, with the
//! file, line, column, key and what was expected.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use toml::Spanned;

/// The built-in manifest: everything emulated, loopback transports.
pub const DEFAULT_MANIFEST: &str = include_str!("../../default_manifest.toml");

/// A manifest that could not be used.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ManifestError {
    /// The manifest file (or `<built-in>`).
    pub file: String,
    /// 1-based line and column of the offending value, when known.
    pub line_col: Option<(usize, usize)>,
    /// Dotted key (`hand_ctl.rate_hz`), when known.
    pub key: String,
    /// What was wrong and what was expected.
    pub message: String,
}

impl fmt::Display for ManifestError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if let Some((l, c)) = self.line_col {
            write!(f, ":{l}:{c}")?;
        }
        if !self.key.is_empty() {
            write!(f, ": key `{}`", self.key)?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for ManifestError {}

/// The whole manifest.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// iceoryx2 system prefix; `--prefix` and `DEX_PREFIX` override it.
    pub prefix: Option<Spanned<String>>,
    #[serde(default)]
    pub supervisor: SupervisorCfg,
    #[serde(default)]
    pub hw_emu: HwEmuCfg,
    #[serde(default)]
    pub tactile_ctl: TactileCfg,
    #[serde(default)]
    pub hand_ctl: HandCfg,
    #[serde(default)]
    pub arm_bridge: ArmCfg,
    /// Teleoperation (`[teleop]`); absent: the defaults of `dexctl teleop`.
    pub teleop: Option<crate::teleop::config::TeleopConfig>,
}

/// How the supervisor watches the set.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorCfg {
    /// A process whose heartbeat is older than this is restarted, ms.
    pub heartbeat_timeout_ms: Spanned<u64>,
    /// Time for the whole set to report healthy at start-up, s.
    pub startup_timeout_s: Spanned<f64>,
    /// Restarts of one process allowed within `restart_window_s` before the set stops.
    pub max_restarts: Spanned<u32>,
    /// Window for `max_restarts`, s.
    pub restart_window_s: Spanned<u64>,
    /// First restart delay, doubled at each further restart, ms.
    pub backoff_initial_ms: Spanned<u64>,
    /// Longest restart delay, ms.
    pub backoff_max_ms: Spanned<u64>,
    /// Directory for the emulator's serial links (default `/tmp/dex-<prefix>`).
    pub link_dir: Option<String>,
}

impl Default for SupervisorCfg {
    fn default() -> Self {
        Self {
            heartbeat_timeout_ms: Spanned::new(0..0, 1000),
            startup_timeout_s: Spanned::new(0..0, 10.0),
            max_restarts: Spanned::new(0..0, 5),
            restart_window_s: Spanned::new(0..0, 60),
            backoff_initial_ms: Spanned::new(0..0, 250),
            backoff_max_ms: Spanned::new(0..0, 8000),
            link_dir: None,
        }
    }
}

/// The emulators.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HwEmuCfg {
    pub enabled: bool,
    /// Devices emulated: any of `hand`, `tactile`, `arm`.
    pub emulate: Spanned<Vec<String>>,
    /// World file.
    pub world: String,
    /// Robot model (URDF).
    pub model: String,
    /// VAL-II programs and locations directory.
    pub val2_dir: String,
    /// The emulator's side of the hand bus (default: loopback to hand_ctl).
    pub hand_bus: Option<Spanned<String>>,
    /// Serial line rate of the emulated PUMA controller, baud.
    pub arm_baud: Spanned<u32>,
    /// Extra command-line arguments.
    pub args: Vec<String>,
}

impl Default for HwEmuCfg {
    fn default() -> Self {
        Self {
            enabled: true,
            emulate: Spanned::new(0..0, vec!["hand".into(), "tactile".into(), "arm".into()]),
            world: "models/worlds/default.toml".into(),
            model: "models/dexhand_puma560.urdf".into(),
            val2_dir: "models/val2".into(),
            hand_bus: None,
            arm_baud: Spanned::new(0..0, 9600),
            args: Vec::new(),
        }
    }
}

/// The hand servo.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HandCfg {
    pub enabled: bool,
    /// CAN URI (default: loopback cannelloni to hw_emu).
    pub bus: Option<Spanned<String>>,
    /// Servo rate, Hz.
    pub rate_hz: Spanned<u32>,
    /// Robot model (URDF).
    pub model: String,
    /// Pose library.
    pub poses: String,
    /// Log every bus frame to this file in `candump -L` format.
    pub candump: Option<String>,
    pub args: Vec<String>,
}

impl Default for HandCfg {
    fn default() -> Self {
        Self {
            enabled: true,
            bus: None,
            rate_hz: Spanned::new(0..0, 250),
            model: "models/dexhand_puma560.urdf".into(),
            poses: "models/poses.toml".into(),
            candump: None,
            args: Vec::new(),
        }
    }
}

/// The tactile process.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TactileCfg {
    pub enabled: bool,
    /// Serial device of the tactile board (default: hw_emu's link).
    pub port: Option<String>,
    /// Scan rate, Hz (1..1000).
    pub rate_hz: Spanned<u32>,
    /// Image filter: `median`, `mean` or `none`.
    pub filter: Spanned<String>,
    /// Per-taxel calibration file.
    pub calibration: Option<String>,
    pub args: Vec<String>,
}

impl Default for TactileCfg {
    fn default() -> Self {
        Self {
            enabled: true,
            port: None,
            rate_hz: Spanned::new(0..0, 100),
            filter: Spanned::new(0..0, "median".into()),
            calibration: None,
            args: Vec::new(),
        }
    }
}

/// The arm bridge.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmCfg {
    pub enabled: bool,
    /// Serial device of the PUMA controller (default: hw_emu's link).
    pub port: Option<String>,
    /// Line rate, baud.
    pub baud: Spanned<u32>,
    pub args: Vec<String>,
}

impl Default for ArmCfg {
    fn default() -> Self {
        Self {
            enabled: true,
            port: None,
            baud: Spanned::new(0..0, 9600),
            args: Vec::new(),
        }
    }
}

/// A parsed manifest with where it came from (for messages and for
/// resolving relative paths).
#[derive(Debug, Clone)]
pub struct Loaded {
    pub manifest: Manifest,
    /// File name for messages.
    pub file: String,
    /// Directory that relative paths are taken from.
    pub base_dir: PathBuf,
    source: String,
}

/// 1-based line and column of byte `offset` in `src`.
pub fn line_col(src: &str, offset: usize) -> (usize, usize) {
    let before = &src[..offset.min(src.len())];
    let line = before.matches('\n').count() + 1;
    let col = before
        .rfind('\n')
        .map_or(before.len(), |i| before.len() - i - 1)
        + 1;
    (line, col)
}

/// Where the value of dotted key `key` (`teleop.scene.objects[2].name`)
/// stands in `src`, for a value checked after the whole manifest was read
/// (a check that involves more than one value).
pub fn value_span(src: &str, key: &str) -> Option<std::ops::Range<usize>> {
    use toml::de::{DeTable, DeValue};
    let root = DeTable::parse(src).ok()?;
    let mut span = root.span();
    let top = DeValue::Table(root.into_inner());
    let mut value = &top;
    for part in key.split('.') {
        let (name, indices) = part.split_once('[').unwrap_or((part, ""));
        let next = value.get(name)?;
        span = next.span();
        value = next.get_ref();
        for index in indices.split('[').filter(|i| !i.is_empty()) {
            let i: usize = index.strip_suffix(']')?.parse().ok()?;
            let next = value.get(i)?;
            span = next.span();
            value = next.get_ref();
        }
    }
    Some(span)
}

/// Parses manifest text; `file` names it in errors, `base_dir` anchors its
/// relative paths. Checks the values too (see [`Loaded::validate`]).
pub fn parse(src: &str, file: &str, base_dir: &Path) -> Result<Loaded, ManifestError> {
    let err = |key: String, span: Option<std::ops::Range<usize>>, message: String| ManifestError {
        file: file.to_string(),
        line_col: span.map(|s| line_col(src, s.start)),
        key,
        message,
    };
    let de = toml::Deserializer::parse(src)
        .map_err(|e| err(String::new(), e.span(), e.message().to_string()))?;
    let manifest: Manifest = serde_path_to_error::deserialize(de).map_err(|e| {
        // Spanned<T> fields add a private segment to the path; people don't need it.
        let key = e
            .path()
            .to_string()
            .replace(".$__serde_spanned_private_value", "");
        let inner = e.into_inner();
        err(
            if key == "." { String::new() } else { key },
            inner.span(),
            inner.message().to_string(),
        )
    })?;
    let loaded = Loaded {
        manifest,
        file: file.to_string(),
        base_dir: base_dir.to_path_buf(),
        source: src.to_string(),
    };
    loaded.validate()?;
    Ok(loaded)
}

/// Reads and parses a manifest file.
pub fn load(path: &Path) -> Result<Loaded, ManifestError> {
    let file = path.display().to_string();
    let src = std::fs::read_to_string(path).map_err(|e| ManifestError {
        file: file.clone(),
        line_col: None,
        key: String::new(),
        message: format!("cannot read the manifest: {e}"),
    })?;
    let base = path
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."));
    parse(&src, &file, &base)
}

/// The built-in manifest, with paths relative to the project's root.
pub fn builtin() -> Loaded {
    parse(
        DEFAULT_MANIFEST,
        "<built-in manifest>",
        &kinematics::project_root(),
    )
    .unwrap_or_else(|e| panic!("the built-in manifest is invalid: {e}"))
}

const CAN_SCHEMES: &[&str] = &[
    "socketcan:",
    "cannelloni:",
    "cannelloni-tcp:",
    "cannelloni-tcp-listen:",
];
const DEVICES: &[&str] = &["hand", "tactile", "arm"];
const FILTERS: &[&str] = &["median", "mean", "none"];
const BAUDS: &[u32] = &[300, 1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200];
/// What `supervisor.startup_timeout_s` accepts (the one duration parser's words).
const STARTUP_TIMEOUT: dex_runtime::duration::Spec =
    dex_runtime::duration::Spec::SECONDS.at_most_s(3600.0);

/// Checks the addresses and ports of a CAN URI whose scheme is known:
/// ports 1 to 65535, IP addresses that parse, an interface name for
/// socketcan. `Ok` for an unknown scheme (refused elsewhere, listing the
/// schemes).
fn check_can_uri(uri: &str) -> Result<(), String> {
    fn addr(what: &str, a: &str, uri: &str) -> Result<(), String> {
        let Some((host, port)) = a.rsplit_once(':') else {
            return Err(format!(
                "expected {what} as IP:PORT in the CAN URI, found {a:?} in {uri:?}"
            ));
        };
        let host_ok = host.parse::<std::net::IpAddr>().is_ok()
            || (!host.is_empty()
                && host.len() <= 253
                && host
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '.'));
        if !host_ok {
            return Err(format!(
                "expected {what}'s host to be an IP address or host name, found {host:?} in {uri:?}"
            ));
        }
        match port.parse::<u32>() {
            Ok(p) if (1..=65535).contains(&p) => Ok(()),
            _ => Err(format!(
                "expected {what}'s port to be 1 to 65535, found {port:?} in {uri:?}"
            )),
        }
    }
    if let Some(rest) = uri.strip_prefix("cannelloni:") {
        let Some((local, remote)) = rest.split_once('@') else {
            return Err(format!(
                "expected cannelloni:LOCAL_IP:PORT@REMOTE_IP:PORT, found {uri:?}"
            ));
        };
        addr("the local address", local, uri)?;
        addr("the remote address", remote, uri)
    } else if let Some(rest) = uri
        .strip_prefix("cannelloni-tcp-listen:")
        .or_else(|| uri.strip_prefix("cannelloni-tcp:"))
    {
        addr("the address", rest, uri)
    } else if let Some(iface) = uri.strip_prefix("socketcan:") {
        let ok = !iface.is_empty()
            && iface.len() < 16
            && iface
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.');
        if ok {
            Ok(())
        } else {
            Err(format!(
                "expected socketcan:IFACE with an interface name of 1 to 15 letters, digits, '_', '-' or '.', found {uri:?}"
            ))
        }
    } else {
        Ok(())
    }
}

impl Loaded {
    fn range<T: PartialOrd + fmt::Display + Copy>(
        &self,
        key: &str,
        v: &Spanned<T>,
        min: T,
        max: T,
        unit: &str,
    ) -> Result<(), ManifestError> {
        let x = *v.get_ref();
        if x < min || x > max {
            return Err(self.at(key, v, format!("expected {min} to {max} {unit}, found {x}")));
        }
        Ok(())
    }

    fn at<T>(&self, key: &str, v: &Spanned<T>, message: String) -> ManifestError {
        let span = v.span();
        ManifestError {
            file: self.file.clone(),
            line_col: (span.end > 0).then(|| line_col(&self.source, span.start)),
            key: key.to_string(),
            message,
        }
    }

    /// Checks values that TOML types alone don't pin down.
    pub fn validate(&self) -> Result<(), ManifestError> {
        let m = &self.manifest;
        if let Some(Err(e)) = m.teleop.as_ref().map(|t| t.validate()) {
            let key = format!("teleop.{}", e.key);
            return Err(ManifestError {
                file: self.file.clone(),
                line_col: value_span(&self.source, &key).map(|s| line_col(&self.source, s.start)),
                key,
                message: e.message,
            });
        }
        if let Some(p) = &m.prefix
            && dex_runtime::ipc::validate_prefix(p.get_ref()).is_err()
        {
            return Err(self.at(
                "prefix",
                p,
                format!(
                    "expected 1 to 32 letters, digits, '-' or '_', found {:?}",
                    p.get_ref()
                ),
            ));
        }
        let hb = &m.supervisor.heartbeat_timeout_ms;
        if !(200..=60_000).contains(hb.get_ref()) {
            return Err(self.at(
                "supervisor.heartbeat_timeout_ms",
                hb,
                format!("expected 200 to 60000 ms, found {}", hb.get_ref()),
            ));
        }
        let st = &m.supervisor.startup_timeout_s;
        if let Err(e) = STARTUP_TIMEOUT.check(*st.get_ref()) {
            return Err(self.at("supervisor.startup_timeout_s", st, e.to_string()));
        }
        let sup = &m.supervisor;
        self.range(
            "supervisor.max_restarts",
            &sup.max_restarts,
            0,
            1000,
            "restarts",
        )?;
        self.range(
            "supervisor.restart_window_s",
            &sup.restart_window_s,
            1,
            86_400,
            "s",
        )?;
        self.range(
            "supervisor.backoff_initial_ms",
            &sup.backoff_initial_ms,
            1,
            600_000,
            "ms",
        )?;
        self.range(
            "supervisor.backoff_max_ms",
            &sup.backoff_max_ms,
            *sup.backoff_initial_ms.get_ref(),
            600_000,
            "ms (not below supervisor.backoff_initial_ms)",
        )?;
        let ab = &m.hw_emu.arm_baud;
        if !BAUDS.contains(ab.get_ref()) {
            return Err(self.at(
                "hw_emu.arm_baud",
                ab,
                format!(
                    "expected a standard baud rate {BAUDS:?}, found {}",
                    ab.get_ref()
                ),
            ));
        }
        for d in m.hw_emu.emulate.get_ref() {
            if !DEVICES.contains(&d.as_str()) {
                return Err(self.at(
                    "hw_emu.emulate",
                    &m.hw_emu.emulate,
                    format!("expected devices among {DEVICES:?}, found {d:?}"),
                ));
            }
        }
        for (key, uri) in [
            ("hand_ctl.bus", &m.hand_ctl.bus),
            ("hw_emu.hand_bus", &m.hw_emu.hand_bus),
        ] {
            if let Some(uri) = uri
                && let Err(why) = check_can_uri(uri.get_ref())
            {
                return Err(self.at(key, uri, why));
            }
            if let Some(uri) = uri
                && !CAN_SCHEMES.iter().any(|s| uri.get_ref().starts_with(s))
            {
                return Err(self.at(
                    key,
                    uri,
                    format!(
                        "expected a CAN URI (socketcan:IFACE, cannelloni:LOCAL_IP:PORT@REMOTE_IP:PORT, cannelloni-tcp:HOST:PORT or cannelloni-tcp-listen:HOST:PORT), found {:?}",
                        uri.get_ref()
                    ),
                ));
            }
        }
        let rate = &m.hand_ctl.rate_hz;
        if !(1..=1000).contains(rate.get_ref()) {
            return Err(self.at(
                "hand_ctl.rate_hz",
                rate,
                format!(
                    "expected a servo rate of 1 to 1000 Hz (the bus carries at most ~435 cycles/s worst case), found {}",
                    rate.get_ref()
                ),
            ));
        }
        let trate = &m.tactile_ctl.rate_hz;
        if !(1..=1000).contains(trate.get_ref()) {
            return Err(self.at(
                "tactile_ctl.rate_hz",
                trate,
                format!(
                    "expected a scan rate of 1 to 1000 Hz, found {}",
                    trate.get_ref()
                ),
            ));
        }
        let f = &m.tactile_ctl.filter;
        if !FILTERS.contains(&f.get_ref().as_str()) {
            return Err(self.at(
                "tactile_ctl.filter",
                f,
                format!("expected one of {FILTERS:?}, found {:?}", f.get_ref()),
            ));
        }
        let b = &m.arm_bridge.baud;
        if !BAUDS.contains(b.get_ref()) {
            return Err(self.at(
                "arm_bridge.baud",
                b,
                format!(
                    "expected a standard baud rate {BAUDS:?}, found {}",
                    b.get_ref()
                ),
            ));
        }
        let emulates =
            |d: &str| m.hw_emu.enabled && m.hw_emu.emulate.get_ref().iter().any(|x| x == d);
        let missing = |what: &str, key: &str| ManifestError {
            file: self.file.clone(),
            line_col: None,
            key: key.to_string(),
            message: format!("expected the {what}, since hw_emu does not emulate it"),
        };
        if m.hand_ctl.enabled && m.hand_ctl.bus.is_none() && !emulates("hand") {
            return Err(missing(
                "hand's CAN URI (e.g. \"socketcan:can0\")",
                "hand_ctl.bus",
            ));
        }
        if m.tactile_ctl.enabled && m.tactile_ctl.port.is_none() && !emulates("tactile") {
            return Err(missing(
                "tactile board's serial device (e.g. \"/dev/ttyACM0\")",
                "tactile_ctl.port",
            ));
        }
        if m.arm_bridge.enabled && m.arm_bridge.port.is_none() && !emulates("arm") {
            return Err(missing(
                "PUMA controller's serial device (e.g. \"/dev/ttyS0\")",
                "arm_bridge.port",
            ));
        }
        Ok(())
    }

    /// Makes hw_emu load `world` instead of the manifest's `hw_emu.world`
    /// (`dexctl up --world FILE`). A relative `world` is taken from `cwd`,
    /// where the user typed it, not from the manifest's directory. Refused,
    /// before anything starts, unless the set runs hw_emu and the file
    /// exists.
    pub fn override_world(&mut self, world: &Path, cwd: &Path) -> anyhow::Result<()> {
        let shown = world.display();
        if !self.manifest.hw_emu.enabled {
            anyhow::bail!(
                "--world {shown}: {} runs no emulators (hw_emu.enabled = false), so there is no world to load",
                self.file
            );
        }
        let abs = cwd.join(world);
        let meta = std::fs::metadata(&abs).map_err(|e| {
            let hint = if world.is_relative() {
                " (a relative path is taken from the current directory)"
            } else {
                ""
            };
            anyhow::anyhow!("--world {shown}: cannot read {}: {e}{hint}", abs.display())
        })?;
        if !meta.is_file() {
            anyhow::bail!(
                "--world {shown}: {} is not a file; expected a world file such as models/worlds/default.toml",
                abs.display()
            );
        }
        let Some(text) = abs.to_str() else {
            anyhow::bail!(
                "--world {shown}: the path is not valid UTF-8; rename the file or give a path that is"
            );
        };
        self.manifest.hw_emu.world = text.to_string();
        Ok(())
    }

    /// `p` made absolute against the manifest's directory.
    pub fn path(&self, p: &str) -> PathBuf {
        let p = Path::new(p);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base_dir.join(p)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(src: &str) -> String {
        parse(src, "set.toml", Path::new("/lab"))
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn builtin_manifest_is_valid_and_all_emulated() {
        let l = builtin();
        assert!(l.manifest.hw_emu.enabled);
        assert_eq!(l.manifest.hw_emu.emulate.get_ref().len(), 3);
        assert_eq!(*l.manifest.hand_ctl.rate_hz.get_ref(), 250);
    }

    #[test]
    fn a_teleop_table_is_read_and_its_values_checked_at_their_line() {
        let l = parse("[teleop]\nrate_hz = 50\n", "set.toml", Path::new("/lab")).unwrap();
        let t = l.manifest.teleop.unwrap();
        assert_eq!((t.rate_hz, t.stale_s), (50, 0.1));
        assert!(builtin().manifest.teleop.is_none());
        let e = err("[teleop]\nrate_hz = 50\ntilt_alpha = 2.0\n");
        assert!(
            e.starts_with("set.toml:3:14: key `teleop.tilt_alpha`"),
            "{e}"
        );
        assert!(e.contains("found 2"), "{e}");
        let e = err("[teleop]\nscroll = 1\n");
        assert!(e.starts_with("set.toml:2:1: key `teleop.scroll`"), "{e}");
        let e = err("[teleop]\nheight_min_m = 0.3\nheight_max_m = 0.2\n");
        assert!(
            e.starts_with("set.toml:3:16: key `teleop.height_max_m`"),
            "{e}"
        );
    }

    #[test]
    fn unknown_key_names_file_line_key_and_the_keys_expected() {
        let e = err("[hand_ctl]\nrate_hz = 250\nrat_hz = 100\n");
        assert!(e.starts_with("set.toml:3:1: key `hand_ctl.rat_hz`"), "{e}");
        assert!(e.contains("unknown field `rat_hz`, expected one of"), "{e}");
    }

    #[test]
    fn wrong_type_names_the_key_and_the_type_expected() {
        let e = err("[tactile_ctl]\nrate_hz = \"fast\"\n");
        assert!(
            e.starts_with("set.toml:2:11: key `tactile_ctl.rate_hz`"),
            "{e}"
        );
        assert!(e.contains("expected u32"), "{e}");
    }

    #[test]
    fn bad_can_uri_says_which_uris_are_accepted() {
        let e = err("[hand_ctl]\nbus = \"can0\"\n");
        assert!(e.starts_with("set.toml:2:7: key `hand_ctl.bus`"), "{e}");
        assert!(e.contains("expected a CAN URI (socketcan:IFACE"), "{e}");
        assert!(e.contains("found \"can0\""), "{e}");
    }

    #[test]
    fn out_of_range_rate_is_refused_with_the_range() {
        let e = err("[hand_ctl]\nrate_hz = 5000\n");
        assert!(
            e.starts_with("set.toml:2:11: key `hand_ctl.rate_hz`"),
            "{e}"
        );
        assert!(e.contains("expected a servo rate of 1 to 1000 Hz"), "{e}");
    }

    #[test]
    fn ports_0_and_70000_are_refused_at_their_line_and_column() {
        for port in ["0", "70000", "-1", "x"] {
            let e = err(&format!(
                "[hand_ctl]\nbus = \"cannelloni:127.0.0.1:{port}@127.0.0.1:20001\"\n"
            ));
            assert!(e.starts_with("set.toml:2:7: key `hand_ctl.bus`"), "{e}");
            assert!(
                e.contains(&format!(
                    "expected the local address's port to be 1 to 65535, found \"{port}\""
                )),
                "{e}"
            );
        }
        let e = err("[hw_emu]\nhand_bus = \"cannelloni:127.0.0.1:20000@127.0.0.1:70000\"\n");
        assert!(e.starts_with("set.toml:2:12: key `hw_emu.hand_bus`"), "{e}");
        assert!(e.contains("remote address's port"), "{e}");
        let e = err("[hand_ctl]\nbus = \"cannelloni-tcp:127.0.0.1:0\"\n");
        assert!(e.contains("port to be 1 to 65535"), "{e}");
        let e = err("[hand_ctl]\nbus = \"socketcan:\"\n");
        assert!(e.contains("interface name"), "{e}");
        parse(
            "[hand_ctl]\nbus = \"cannelloni:127.0.0.1:1@127.0.0.1:65535\"\n[hw_emu]\nhand_bus = \"cannelloni:127.0.0.1:65535@127.0.0.1:1\"\n",
            "set.toml",
            Path::new("/lab"),
        )
        .expect("ports 1 and 65535 are fine");
    }

    #[test]
    fn out_of_range_numbers_and_nan_are_refused_at_their_line_and_column() {
        for (src, key, col) in [
            (
                "[supervisor]\nstartup_timeout_s = nan\n",
                "supervisor.startup_timeout_s",
                21,
            ),
            (
                "[supervisor]\nstartup_timeout_s = inf\n",
                "supervisor.startup_timeout_s",
                21,
            ),
            (
                "[supervisor]\nstartup_timeout_s = 1e300\n",
                "supervisor.startup_timeout_s",
                21,
            ),
            (
                "[supervisor]\nstartup_timeout_s = -1.0\n",
                "supervisor.startup_timeout_s",
                21,
            ),
            (
                "[supervisor]\nmax_restarts = 100000\n",
                "supervisor.max_restarts",
                16,
            ),
            (
                "[supervisor]\nrestart_window_s = 0\n",
                "supervisor.restart_window_s",
                20,
            ),
            (
                "[supervisor]\nbackoff_initial_ms = 0\n",
                "supervisor.backoff_initial_ms",
                22,
            ),
            (
                "[supervisor]\nbackoff_max_ms = 10\n",
                "supervisor.backoff_max_ms",
                18,
            ),
            (
                "[supervisor]\nheartbeat_timeout_ms = 0\n",
                "supervisor.heartbeat_timeout_ms",
                24,
            ),
            ("[hw_emu]\narm_baud = 70000\n", "hw_emu.arm_baud", 12),
            ("[tactile_ctl]\nrate_hz = 0\n", "tactile_ctl.rate_hz", 11),
            ("[hand_ctl]\nrate_hz = 0\n", "hand_ctl.rate_hz", 11),
        ] {
            let e = err(src);
            assert!(
                e.starts_with(&format!("set.toml:2:{col}: key `{key}`")),
                "{src:?}: {e}"
            );
        }
        // Not a number at all: refused by type, also at its place.
        let e = err("[tactile_ctl]\nrate_hz = nan\n");
        assert!(
            e.starts_with("set.toml:2:11: key `tactile_ctl.rate_hz`"),
            "{e}"
        );
    }

    #[test]
    fn real_device_without_emulator_needs_its_port() {
        let e = err("[hw_emu]\nemulate = [\"hand\", \"arm\"]\n");
        assert!(e.contains("key `tactile_ctl.port`"), "{e}");
        assert!(
            e.contains("expected the tactile board's serial device"),
            "{e}"
        );
        let e = err("[hw_emu]\nemulate = [\"hand\", \"teapot\"]\n");
        assert!(e.starts_with("set.toml:2:11: key `hw_emu.emulate`"), "{e}");
        assert!(e.contains("found \"teapot\""), "{e}");
    }

    #[test]
    fn toml_syntax_error_points_at_it() {
        let e = err("[hand_ctl\nrate_hz = 1\n");
        assert!(e.starts_with("set.toml:1:"), "{e}");
    }

    #[test]
    fn world_override_is_taken_from_the_current_directory_and_must_exist() {
        let cwd = tempfile::tempdir().unwrap();
        std::fs::create_dir(cwd.path().join("w")).unwrap();
        std::fs::write(cwd.path().join("w/bulb.toml"), "").unwrap();
        let mut l = parse(
            "[hw_emu]\nworld = \"worlds/a.toml\"\n",
            "set.toml",
            Path::new("/lab"),
        )
        .unwrap();
        assert_eq!(
            l.path(&l.manifest.hw_emu.world),
            PathBuf::from("/lab/worlds/a.toml")
        );
        l.override_world(Path::new("w/bulb.toml"), cwd.path())
            .unwrap();
        assert_eq!(
            l.path(&l.manifest.hw_emu.world),
            cwd.path().join("w/bulb.toml"),
            "relative to the current directory, not the manifest's"
        );
        let e = l
            .override_world(Path::new("w/none.toml"), cwd.path())
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("--world w/none.toml: cannot read "), "{e}");
        assert!(e.contains("taken from the current directory"), "{e}");
        assert_eq!(
            l.path(&l.manifest.hw_emu.world),
            cwd.path().join("w/bulb.toml"),
            "a refused override changes nothing"
        );
        let e = l
            .override_world(Path::new("w"), cwd.path())
            .unwrap_err()
            .to_string();
        assert!(e.contains("is not a file"), "{e}");
        let src = "[hw_emu]\nenabled = false\n[hand_ctl]\nbus = \"socketcan:can0\"\n\
                   [tactile_ctl]\nport = \"/dev/ttyACM0\"\n[arm_bridge]\nport = \"/dev/ttyS0\"\n";
        let mut real = parse(src, "lab.toml", Path::new("/lab")).unwrap();
        let e = real
            .override_world(Path::new("w/bulb.toml"), cwd.path())
            .unwrap_err()
            .to_string();
        assert!(e.contains("lab.toml runs no emulators"), "{e}");
    }

    #[test]
    fn real_hardware_manifest_is_accepted() {
        let src = "[hw_emu]\nenabled = false\n[hand_ctl]\nbus = \"socketcan:can0\"\n\
                   [tactile_ctl]\nport = \"/dev/ttyACM0\"\n[arm_bridge]\nport = \"/dev/ttyS0\"\nbaud = 9600\n";
        let l = parse(src, "lab.toml", Path::new("/lab")).unwrap();
        assert_eq!(l.path("poses.toml"), PathBuf::from("/lab/poses.toml"));
    }
}
