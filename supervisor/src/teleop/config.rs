//! The `[teleop]` manifest table: every number of the teleoperation rules,
//! with its default, checked as it is read so that an error names the key,
//! the value found and the range expected (and, through the manifest
//! parser, the file, line and column).
//!
//! Keys and defaults:
//!
//! | key | default | meaning |
//! | --- | --- | --- |
//! | `tuio` | `"127.0.0.1:3333"` | UDP address the TUIO listener binds (another than loopback only when given here or with `--tuio`) |
//! | `tuio_allow` | `[]` | addresses (`"192.0.2.7"`) or networks (`"192.0.2.0/24"`) whose TUIO is taken on a non-loopback `tuio`; such a `tuio` without it is refused (loopback senders are taken when their socket is this user's) |
//! | `source_timeout_s` | 2.0 | a TUIO source silent for this long is forgotten when a new one needs its place (the decoder keeps 16) |
//! | `rate_hz` | 100 | mapper rate when no frame arrives (scrolling, tilt, holding) |
//! | `stale_s` | 0.1 | no TUIO frame (or attitude) for this long: hold |
//! | `reacquire_s` | 0.5 | a lifted finger can be re-identified for this long |
//! | `reacquire_radius` | 0.15 | ... within this distance, normalized surface units |
//! | `region_size_m` | [0.30, 0.20] | workspace rectangle the surface covers at scale 1 |
//! | `scale` | 1.0 | multiplies `region_size_m` |
//! | `region_origin_m` | the fingertips' centre at the start | region centre, base_link x, y |
//! | `yaw_deg` | from the start pose | surface orientation about base z (0: top of the surface → +x, right → −y); by default the top points from the thumb's fingertip toward the other three's centre, so a thumb-bottom / fingers-top placement lands as the hand's fingers stand |
//! | `height_m` | the fingertips' mean height at the start | initial height above the table |
//! | `height_min_m` | 0.0 | lowest height above the table (the table surface) |
//! | `height_max_m` | 0.25, or the start height if higher | highest height above the table |
//! | `first_touch` | `"fingertip"` | where a finger's first touch puts its target: `"fingertip"` anchors it where that fingertip stands (placing fingers never moves the hand), `"absolute"` maps the touch's surface position into the region |
//! | `margin` | 0.05 | edge band for scrolling, normalized |
//! | `scroll_dwell_s` | 0.5 | lingering time before scrolling |
//! | `scroll_speed_m_s` | 0.05 | scrolling speed |
//! | `tilt_alpha` | 0.1 | gravity low-pass weight per sample |
//! | `tilt_dead_zone_deg` | 15 | no vertical motion within ± this pitch |
//! | `tilt_speed_m_s` | 0.03 | vertical speed outside the dead zone |
//! | `scene_source` | `"auto"` | which scene a step is checked against: see [`SceneSource`] |
//! | `[teleop.scene]` | none | the lab's known scene: a `[teleop.scene.table]` and `[[teleop.scene.objects]]` ([`kinematics::collision::SceneDesc`]; m, base_link frame) |

use std::net::{IpAddr, Ipv4Addr, SocketAddr};

use kinematics::collision::{CollisionError, SceneDesc};
use serde::{Deserialize, Deserializer, de::Error as _};

use super::mapping::{MappingParams, Placement};
use super::registration::{FINGER_COUNT, RegistrationParams};
use super::tilt::TiltParams;

/// The default TUIO address (the TUIO standard port, loopback).
pub const DEFAULT_TUIO_ADDR: &str = "127.0.0.1:3333";
/// [`DEFAULT_TUIO_ADDR`] as an address.
pub const DEFAULT_TUIO: SocketAddr = SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), 3333);

/// The default highest region height above the table (m), unless the
/// start pose is higher.
pub const DEFAULT_HEIGHT_MAX_M: f64 = 0.25;

/// Where a finger's first touch of a session puts its target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FirstTouch {
    /// Where that finger's fingertip stands at the start: nothing jumps.
    #[default]
    Fingertip,
    /// The touch's surface position mapped into the region.
    Absolute,
}

/// Which scene the mapper checks each step against (link–link pairs are
/// checked whatever it is).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SceneSource {
    /// `[teleop.scene]` and `emu/world` as there are: with both, the
    /// world's table and objects (what moves) plus the manifest's objects
    /// as fixed obstacles (the manifest's table is not used: the world's
    /// is the one its objects stand on); the manifest's scene alone where
    /// the set publishes no `emu/world` (real hardware); the world's alone
    /// without `[teleop.scene]`; neither: the table taken at z = 0 and
    /// link–link pairs only, with a warning.
    #[default]
    Auto,
    /// `[teleop.scene]` only (required), `emu/world` not read even where
    /// the set publishes one: the scene real hardware will have, tried on
    /// the emulators.
    Manifest,
    /// `emu/world` only (the set must publish one); `[teleop.scene]` not used.
    World,
}

/// The hand at the mapper's start, what the defaults are taken from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartPose {
    /// Every finger's contact point (thumb, index, middle, ring), base_link m.
    pub tips_m: [[f64; 3]; FINGER_COUNT],
    /// The table surface, base_link z, m.
    pub table_z_m: f64,
}

impl StartPose {
    /// The fingertips' centre.
    pub fn centre(&self) -> [f64; 3] {
        let n = FINGER_COUNT as f64;
        core::array::from_fn(|k| self.tips_m.iter().map(|t| t[k]).sum::<f64>() / n)
    }

    /// The surface yaw (rad) that puts the surface's top along the thumb →
    /// fingers direction on the table plane (0 if the tips stand one above
    /// the other).
    pub fn natural_yaw_rad(&self) -> f64 {
        let [t, rest @ ..] = self.tips_m;
        let n = rest.len() as f64;
        let up = [0, 1].map(|k| rest.iter().map(|p| p[k]).sum::<f64>() / n - t[k]);
        if up[0].hypot(up[1]) < 1e-6 {
            return 0.0;
        }
        up[1].atan2(up[0])
    }
}

/// The `[teleop]` table.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TeleopConfig {
    #[serde(deserialize_with = "socket_addr")]
    pub tuio: SocketAddr,
    /// Non-loopback TUIO senders admitted.
    pub tuio_allow: Vec<AllowNet>,
    /// A silent TUIO source may be forgotten after this long, s.
    #[serde(deserialize_with = "positive_s")]
    pub source_timeout_s: f64,
    #[serde(deserialize_with = "rate")]
    pub rate_hz: u32,
    #[serde(deserialize_with = "positive_s")]
    pub stale_s: f64,
    #[serde(deserialize_with = "nonneg_s")]
    pub reacquire_s: f64,
    #[serde(deserialize_with = "fraction")]
    pub reacquire_radius: f64,
    #[serde(deserialize_with = "size_pair")]
    pub region_size_m: [f64; 2],
    #[serde(deserialize_with = "scale")]
    pub scale: f64,
    #[serde(deserialize_with = "opt_xy")]
    pub region_origin_m: Option<[f64; 2]>,
    /// `None`: from the start pose ([`TeleopConfig::mapping_for`]).
    #[serde(deserialize_with = "opt_yaw")]
    pub yaw_deg: Option<f64>,
    #[serde(deserialize_with = "opt_height")]
    pub height_m: Option<f64>,
    #[serde(deserialize_with = "height")]
    pub height_min_m: f64,
    /// `None`: [`DEFAULT_HEIGHT_MAX_M`] or the start height if higher.
    #[serde(deserialize_with = "opt_height")]
    pub height_max_m: Option<f64>,
    pub first_touch: FirstTouch,
    #[serde(deserialize_with = "margin")]
    pub margin: f64,
    #[serde(deserialize_with = "nonneg_s")]
    pub scroll_dwell_s: f64,
    #[serde(deserialize_with = "speed")]
    pub scroll_speed_m_s: f64,
    #[serde(deserialize_with = "alpha")]
    pub tilt_alpha: f64,
    #[serde(deserialize_with = "dead_zone")]
    pub tilt_dead_zone_deg: f64,
    #[serde(deserialize_with = "speed")]
    pub tilt_speed_m_s: f64,
    pub scene_source: SceneSource,
    /// The lab's scene (`[teleop.scene]`), base_link frame, m.
    pub scene: Option<SceneDesc>,
}

impl Default for TeleopConfig {
    fn default() -> Self {
        let m = MappingParams::default();
        let r = RegistrationParams::default();
        // reacquire_radius and margin are f32 in the params (surface units
        // are f32); the f64 defaults here are the same decimal numbers.
        Self {
            tuio: DEFAULT_TUIO,
            tuio_allow: Vec::new(),
            source_timeout_s: super::tuio::DEFAULT_SOURCE_TIMEOUT_S,
            rate_hz: 100,
            stale_s: m.stale_s,
            reacquire_s: r.reacquire_s,
            reacquire_radius: 0.15,
            region_size_m: m.region_size_m,
            scale: m.scale,
            region_origin_m: None,
            yaw_deg: None,
            height_m: None,
            height_min_m: m.height_min_m,
            height_max_m: None,
            first_touch: FirstTouch::Fingertip,
            margin: 0.05,
            scroll_dwell_s: m.scroll_dwell_s,
            scroll_speed_m_s: m.scroll_speed_m_s,
            tilt_alpha: m.tilt.alpha,
            tilt_dead_zone_deg: m.tilt.dead_zone_deg,
            tilt_speed_m_s: m.tilt.speed_m_s,
            scene_source: SceneSource::Auto,
            scene: None,
        }
    }
}

/// A `[teleop]` value that is wrong together with another.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("key `teleop.{key}`: {message}")]
pub struct ConfigError {
    /// The key at fault, without the `teleop.` prefix
    /// (`height_max_m`, `scene.objects[2].name`).
    pub key: String,
    /// What was found and what is expected.
    pub message: String,
}

impl TeleopConfig {
    /// Parses a `[teleop]` table on its own (`dexctl teleop --config`, tests);
    /// the manifest parser reads the same struct inside the manifest.
    pub fn from_toml(src: &str) -> Result<Self, String> {
        let cfg: Self = toml::from_str(src).map_err(|e| e.to_string())?;
        cfg.validate().map_err(|e| e.to_string())?;
        Ok(cfg)
    }

    /// Checks what one key alone cannot (each key's range is checked as it is read).
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !dex_runtime::peer::is_loopback(self.tuio.ip()) && self.tuio_allow.is_empty() {
            return Err(ConfigError {
                key: "tuio".into(),
                message: format!(
                    "{} is not a loopback address and `teleop.tuio_allow` is empty: any host that reaches it could drive the robot; name the tablets that may, e.g. tuio_allow = [\"192.0.2.7\", \"192.0.2.0/24\"], or listen on 127.0.0.1",
                    self.tuio
                ),
            });
        }
        if let Some(max) = self.height_max_m
            && max <= self.height_min_m
        {
            return Err(ConfigError {
                key: "height_max_m".into(),
                message: format!(
                    "expected more than height_min_m ({} m), found {max} m",
                    self.height_min_m
                ),
            });
        }
        if self.scene_source == SceneSource::Manifest && self.scene.is_none() {
            return Err(ConfigError {
                key: "scene_source".into(),
                message: "\"manifest\" checks against the manifest's scene, and there is no [teleop.scene] table".into(),
            });
        }
        match self.scene.as_ref().map(SceneDesc::check_names) {
            Some(Err(CollisionError::BadName { index, message })) => Err(ConfigError {
                key: format!("scene.objects[{index}].name"),
                message,
            }),
            Some(Err(e)) => Err(ConfigError {
                key: "scene".into(),
                message: e.to_string(),
            }),
            _ => Ok(()),
        }
    }

    /// The registration rules' numbers.
    pub fn registration(&self) -> RegistrationParams {
        RegistrationParams {
            reacquire_s: self.reacquire_s,
            reacquire_radius: self.reacquire_radius as f32,
        }
    }

    /// The mapping's numbers as configured; what the configuration leaves
    /// to the start pose (yaw, highest height) at its defaults for no pose
    /// (yaw 0, [`DEFAULT_HEIGHT_MAX_M`]). The mapper uses
    /// [`Self::mapping_for`].
    pub fn mapping(&self) -> MappingParams {
        MappingParams {
            region_size_m: self.region_size_m,
            scale: self.scale,
            yaw_rad: self.yaw_deg.unwrap_or(0.0).to_radians(),
            margin: self.margin as f32,
            scroll_dwell_s: self.scroll_dwell_s,
            scroll_speed_m_s: self.scroll_speed_m_s,
            tilt: TiltParams {
                alpha: self.tilt_alpha,
                dead_zone_deg: self.tilt_dead_zone_deg,
                speed_m_s: self.tilt_speed_m_s,
            },
            height_min_m: self.height_min_m,
            height_max_m: self
                .height_max_m
                .unwrap_or(DEFAULT_HEIGHT_MAX_M.max(self.height_min_m)),
            stale_s: self.stale_s,
        }
    }

    /// The mapping's numbers and the region's start for a hand starting at
    /// `start`, what a key leaves unset taken from it: the region centred
    /// on the fingertips (`region_origin_m`) at their mean height
    /// (`height_m`), the surface's top along the thumb → fingers direction
    /// (`yaw_deg`), the highest height at least the start height
    /// (`height_max_m`), and with `first_touch = "fingertip"` every
    /// finger's first target where its fingertip stands.
    pub fn mapping_for(&self, start: &StartPose) -> (MappingParams, Placement) {
        let mut params = self.mapping();
        let centre = start.centre();
        let start_height = centre[2] - start.table_z_m;
        if self.yaw_deg.is_none() {
            params.yaw_rad = start.natural_yaw_rad();
        }
        if self.height_max_m.is_none() {
            params.height_max_m = params.height_max_m.max(start_height);
        }
        let placement = Placement {
            origin_xy_m: self.region_origin_m.unwrap_or([centre[0], centre[1]]),
            table_z_m: start.table_z_m,
            height_m: self.height_m.unwrap_or(start_height),
            start_targets: (self.first_touch == FirstTouch::Fingertip).then_some(start.tips_m),
        };
        (params, placement)
    }
}

/// An address or network whose TUIO a non-loopback listener takes
/// (`"192.0.2.7"`, `"192.0.2.0/24"`, `"2001:db8::/32"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AllowNet {
    /// The network's address.
    pub addr: IpAddr,
    /// Leading bits that must match (32 or 128 for one address).
    pub prefix_len: u8,
}

impl AllowNet {
    /// Whether `ip` is in the network (an IPv4-mapped IPv6 address counts
    /// as its IPv4 address).
    pub fn contains(&self, ip: IpAddr) -> bool {
        let ip = match ip {
            IpAddr::V6(v6) => v6.to_ipv4_mapped().map_or(ip, IpAddr::V4),
            v4 => v4,
        };
        let bits = |a: IpAddr| match a {
            IpAddr::V4(v4) => (u128::from(u32::from(v4)) << 96, 32u32),
            IpAddr::V6(v6) => (u128::from(v6), 128),
        };
        let ((net, width), (got, got_width)) = (bits(self.addr), bits(ip));
        if width != got_width {
            return false;
        }
        let n = u32::from(self.prefix_len);
        let mask = if n == 0 { 0 } else { u128::MAX << (128 - n) };
        net & mask == got & mask
    }
}

impl std::str::FromStr for AllowNet {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "expected an IP address like \"192.0.2.7\" or a network like \"192.0.2.0/24\", found {s:?}"
            )
        };
        let (ip, len) = match s.split_once('/') {
            Some((ip, len)) => (ip, Some(len)),
            None => (s, None),
        };
        let addr: IpAddr = ip.trim().parse().map_err(|_| bad())?;
        let max = if addr.is_ipv4() { 32 } else { 128 };
        let prefix_len = match len {
            None => max,
            Some(l) => l
                .trim()
                .parse::<u8>()
                .ok()
                .filter(|l| *l <= max)
                .ok_or_else(bad)?,
        };
        Ok(Self { addr, prefix_len })
    }
}

impl std::fmt::Display for AllowNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.addr, self.prefix_len)
    }
}

impl<'de> Deserialize<'de> for AllowNet {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        String::deserialize(d)?.parse().map_err(D::Error::custom)
    }
}

fn socket_addr<'de, D: Deserializer<'de>>(d: D) -> Result<SocketAddr, D::Error> {
    let s = String::deserialize(d)?;
    s.parse().map_err(|_| {
        D::Error::custom(format!(
            "expected an IP address and UDP port like {DEFAULT_TUIO_ADDR:?}, found {s:?}"
        ))
    })
}

fn rate<'de, D: Deserializer<'de>>(d: D) -> Result<u32, D::Error> {
    let v = u32::deserialize(d)?;
    if !(1..=1000).contains(&v) {
        return Err(D::Error::custom(format!(
            "expected 1 to 1000 Hz, found {v}"
        )));
    }
    Ok(v)
}

/// A finite number within `lo..=hi` (`lo` excluded when `open_lo`).
fn number<'de, D: Deserializer<'de>>(
    d: D,
    lo: f64,
    open_lo: bool,
    hi: f64,
    unit: &str,
) -> Result<f64, D::Error> {
    let v = f64::deserialize(d)?;
    let above = if open_lo { v > lo } else { v >= lo };
    if !(v.is_finite() && above && v <= hi) {
        let from = if open_lo { "above" } else { "from" };
        return Err(D::Error::custom(format!(
            "expected a number {from} {lo} up to {hi}{unit}, found {v}"
        )));
    }
    Ok(v)
}

macro_rules! ranged {
    ($($name:ident: $lo:expr, $open:expr, $hi:expr, $unit:expr;)*) => {$(
        fn $name<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
            number(d, $lo, $open, $hi, $unit)
        }
    )*};
}

/// `[teleop]` durations (s), read by the one duration parser.
const TELEOP_SECONDS: dex_runtime::duration::Spec =
    dex_runtime::duration::Spec::SECONDS.at_most_s(10.0);

fn positive_s<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    TELEOP_SECONDS.deserialize(d).map(|t| t.as_secs_f64())
}

fn nonneg_s<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    TELEOP_SECONDS
        .or_zero()
        .deserialize(d)
        .map(|t| t.as_secs_f64())
}

ranged! {
    fraction: 0.0, false, 1.0, " (normalized surface units)";
    scale: 0.0, true, 10.0, "";
    yaw: -360.0, false, 360.0, " degrees";
    height: 0.0, false, 2.0, " m above the table";
    margin: 0.0, false, 0.45, " (normalized surface units)";
    speed: 0.0, true, 1.0, " m/s";
    alpha: 0.0, true, 1.0, "";
    dead_zone: 0.0, false, 89.0, " degrees";
}

fn opt_height<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    height(d).map(Some)
}

fn opt_yaw<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    yaw(d).map(Some)
}

fn size_pair<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
    let v = <[f64; 2]>::deserialize(d)?;
    if !v.iter().all(|s| s.is_finite() && *s > 0.0 && *s <= 5.0) {
        return Err(D::Error::custom(format!(
            "expected [width, height] in metres, each above 0 up to 5, found {v:?}"
        )));
    }
    Ok(v)
}

fn opt_xy<'de, D: Deserializer<'de>>(d: D) -> Result<Option<[f64; 2]>, D::Error> {
    let v = <[f64; 2]>::deserialize(d)?;
    if !v.iter().all(|s| s.is_finite() && s.abs() <= 10.0) {
        return Err(D::Error::custom(format!(
            "expected [x, y] in metres (base_link), each within ±10, found {v:?}"
        )));
    }
    Ok(Some(v))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_table_gives_every_default() {
        let cfg = TeleopConfig::from_toml("").unwrap();
        assert_eq!(cfg, TeleopConfig::default());
        assert_eq!(cfg.tuio.to_string(), DEFAULT_TUIO_ADDR);
        assert_eq!(cfg.rate_hz, 100);
        assert_eq!(cfg.stale_s, 0.1);
        assert_eq!(cfg.reacquire_s, 0.5);
        assert_eq!(cfg.reacquire_radius, 0.15);
        assert_eq!(cfg.scroll_dwell_s, 0.5);
        assert_eq!(cfg.tilt_alpha, 0.1);
        assert_eq!(cfg.tilt_dead_zone_deg, 15.0);
        assert!(cfg.tuio.ip().is_loopback());
    }

    #[test]
    fn given_keys_override_the_defaults() {
        let cfg = TeleopConfig::from_toml(
            "tuio = \"0.0.0.0:4444\"\ntuio_allow = [\"192.0.2.7\"]\nrate_hz = 200\n\
             region_size_m = [0.4, 0.3]\nregion_origin_m = [0.5, -0.1]\nheight_m = 0.1\n",
        )
        .unwrap();
        assert_eq!(cfg.tuio.port(), 4444);
        assert_eq!(cfg.rate_hz, 200);
        assert_eq!(cfg.region_size_m, [0.4, 0.3]);
        let (_, p) = cfg.mapping_for(&start([[0.0, 0.0, 0.5]; 4], 0.2));
        assert_eq!(p.origin_xy_m, [0.5, -0.1]);
        assert_eq!(p.height_m, 0.1);
    }

    fn start(tips_m: [[f64; 3]; 4], table_z_m: f64) -> StartPose {
        StartPose { tips_m, table_z_m }
    }

    /// Thumb at −y, the fingers in a row along +x at y = 0, 0.35 m up.
    fn natural() -> StartPose {
        let z = 0.55;
        start(
            [
                [0.6, -0.05, z],
                [0.62, 0.0, z],
                [0.6, 0.0, z],
                [0.58, 0.0, z],
            ],
            0.2,
        )
    }

    #[test]
    fn the_default_placement_is_centred_on_the_fingertips_at_their_height() {
        let s = natural();
        let (params, p) = TeleopConfig::default().mapping_for(&s);
        assert!((p.origin_xy_m[0] - 0.6).abs() < 1e-12, "{p:?}");
        assert!((p.origin_xy_m[1] + 0.0125).abs() < 1e-12, "{p:?}");
        assert!((p.height_m - 0.35).abs() < 1e-12);
        assert_eq!(p.table_z_m, 0.2);
        // Above the 0.25 m default maximum: the range grows to take it.
        assert!((params.height_max_m - 0.35).abs() < 1e-12);
        assert_eq!(p.start_targets, Some(s.tips_m));
        // The surface's top along thumb → fingers (+y here).
        assert!((params.yaw_rad - core::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn configured_keys_win_over_the_start_pose() {
        let cfg = TeleopConfig::from_toml(
            "yaw_deg = 0\nheight_max_m = 0.2\nheight_m = 0.1\nfirst_touch = \"absolute\"\n",
        )
        .unwrap();
        let (params, p) = cfg.mapping_for(&natural());
        assert_eq!(params.yaw_rad, 0.0);
        assert_eq!(params.height_max_m, 0.2);
        assert_eq!(p.height_m, 0.1);
        assert_eq!(p.start_targets, None);
        let e = TeleopConfig::from_toml("first_touch = \"nearest\"").unwrap_err();
        assert!(e.contains("fingertip") && e.contains("absolute"), "{e}");
    }

    #[test]
    fn a_lan_listener_needs_an_allow_list() {
        let e = TeleopConfig::from_toml("tuio = \"0.0.0.0:4444\"\n").unwrap_err();
        assert!(
            e.contains("teleop.tuio") && e.contains("tuio_allow = ["),
            "{e}"
        );
        let cfg = TeleopConfig::from_toml(
            "tuio = \"0.0.0.0:4444\"\ntuio_allow = [\"192.0.2.7\", \"198.51.100.0/24\", \"2001:db8::/32\"]\n",
        )
        .unwrap();
        let ip = |s: &str| s.parse::<IpAddr>().unwrap();
        let admits = |s: &str| cfg.tuio_allow.iter().any(|n| n.contains(ip(s)));
        assert!(admits("192.0.2.7") && !admits("192.0.2.8"));
        assert!(admits("198.51.100.200") && !admits("198.51.101.1"));
        assert!(admits("::ffff:192.0.2.7"), "an IPv4-mapped sender");
        assert!(admits("2001:db8:1::5") && !admits("2001:db9::1"));
        for bad in ["\"192.0.2.0/33\"", "\"tablet\"", "\"192.0.2.7/\""] {
            let e = TeleopConfig::from_toml(&format!("tuio_allow = [{bad}]")).unwrap_err();
            assert!(e.contains("expected an IP address"), "{bad}: {e}");
        }
        assert_eq!(TeleopConfig::default().source_timeout_s, 2.0);
    }

    #[test]
    fn an_unknown_key_is_refused_by_name() {
        let e = TeleopConfig::from_toml("scroll_speed = 0.1\n").unwrap_err();
        assert!(e.contains("scroll_speed"), "{e}");
    }

    #[test]
    fn out_of_range_values_say_the_range_and_the_value() {
        for (src, want) in [
            ("rate_hz = 0", "expected 1 to 1000 Hz, found 0"),
            ("tilt_alpha = 0.0", "above 0"),
            ("tilt_alpha = 1.5", "found 1.5"),
            ("stale_s = -1.0", "found -1"),
            ("margin = 0.6", "found 0.6"),
            ("region_size_m = [0.3, 0.0]", "each above 0"),
            ("tuio = \"localhost\"", "IP address and UDP port"),
            ("scale = nan", "found NaN"),
        ] {
            let e = TeleopConfig::from_toml(src).unwrap_err();
            assert!(e.contains(want), "{src}: {e}");
        }
    }

    #[test]
    fn a_height_range_that_is_empty_is_refused() {
        let e = TeleopConfig::from_toml("height_min_m = 0.2\nheight_max_m = 0.1\n").unwrap_err();
        assert!(e.contains("teleop.height_max_m"), "{e}");
        assert!(e.contains("more than height_min_m"), "{e}");
    }

    #[test]
    fn the_default_params_are_the_default_config() {
        let cfg = TeleopConfig::default();
        assert_eq!(cfg.registration(), RegistrationParams::default());
        assert_eq!(cfg.mapping(), MappingParams::default());
    }

    #[test]
    fn the_params_carry_the_configured_numbers() {
        let cfg = TeleopConfig::from_toml("yaw_deg = 90\nreacquire_radius = 0.2\n").unwrap();
        assert!((cfg.mapping().yaw_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(cfg.registration().reacquire_radius, 0.2);
        assert_eq!(cfg.mapping().tilt.dead_zone_deg, 15.0);
    }

    /// A lab's scene as a manifest gives it.
    const LAB: &str = r#"[teleop]
scene_source = "manifest"

[teleop.scene.table]
top_height = 0.08
size = [0.9, 1.2]
centre = [0.55, 0.0]

[[teleop.scene.objects]]
kind = "block"
name = "wall"
size = [0.02, 1.2, 0.6]
position = [0.95, 0.0, 0.08]
yaw_deg = 5

[[teleop.scene.objects]]
kind = "cylinder"
name = "camera_post"
radius = 0.03
height = 1.0
position = [0.3, -0.45, 0.08]
"#;

    fn manifest(src: &str) -> Result<TeleopConfig, String> {
        crate::launch::manifest::parse(src, "lab.toml", std::path::Path::new("/lab"))
            .map(|l| l.manifest.teleop.expect("a [teleop] table"))
            .map_err(|e| e.to_string())
    }

    #[test]
    fn a_scene_in_the_manifest_reads_into_its_description() {
        use kinematics::collision::{ObjectDesc, TableDesc};
        let cfg = manifest(LAB).unwrap();
        assert_eq!(cfg.scene_source, SceneSource::Manifest);
        let want = SceneDesc {
            table: Some(TableDesc {
                top_height: 0.08,
                size: [0.9, 1.2],
                centre: [0.55, 0.0],
            }),
            objects: vec![
                ObjectDesc::Block {
                    name: "wall".into(),
                    size: [0.02, 1.2, 0.6],
                    position: [0.95, 0.0, 0.08],
                    yaw_deg: 5.0,
                },
                ObjectDesc::Cylinder {
                    name: "camera_post".into(),
                    radius: 0.03,
                    height: 1.0,
                    position: [0.3, -0.45, 0.08],
                    yaw_deg: 0.0,
                },
            ],
        };
        assert_eq!(cfg.scene, Some(want));
        // The rest stays at its defaults; without a scene the source is auto.
        assert_eq!(cfg.rate_hz, 100);
        let plain = manifest("[teleop]\n").unwrap();
        assert_eq!((plain.scene_source, plain.scene), (SceneSource::Auto, None));
    }

    #[test]
    fn a_bad_scene_is_refused_at_its_file_line_and_column_naming_the_key() {
        for (from, to, want) in [
            // A wrong key: its line, column 1.
            (
                "top_height = 0.08",
                "top_hieght = 0.08",
                "lab.toml:5:1: key `teleop.scene.table.top_hieght`: unknown field `top_hieght`",
            ),
            // A non-finite size: the value.
            (
                "size = [0.02, 1.2, 0.6]",
                "size = [0.02, nan, 0.6]",
                "lab.toml:12:8: key `teleop.scene.objects[0].size`: expected [x, y, z] in metres, each above 0 up to 10, found [0.02, NaN, 0.6]",
            ),
            // A negative one.
            (
                "radius = 0.03",
                "radius = -0.03",
                "lab.toml:19:10: key `teleop.scene.objects[1].radius`: expected a length in metres above 0 up to 10, found -0.03",
            ),
            (
                "size = [0.9, 1.2]",
                "size = [0.9, -1.2]",
                "lab.toml:6:8: key `teleop.scene.table.size`: expected [x, y] in metres, each above 0 up to 10, found [0.9, -1.2]",
            ),
            (
                "top_height = 0.08",
                "top_height = inf",
                "lab.toml:5:14: key `teleop.scene.table.top_height`: expected a height in metres within ±10, found inf",
            ),
            // An unknown kind.
            (
                "kind = \"cylinder\"",
                "kind = \"cone\"",
                "lab.toml:17:8: key `teleop.scene.objects[1].kind`: unknown variant `cone`, expected `block` or `cylinder`",
            ),
            // A key the kind does not take.
            (
                "yaw_deg = 5",
                "yaw = 5",
                "lab.toml:14:1: key `teleop.scene.objects[0].yaw`: unknown field `yaw`",
            ),
            // A duplicate name: the second one.
            (
                "name = \"camera_post\"",
                "name = \"wall\"",
                "lab.toml:18:8: key `teleop.scene.objects[1].name`: object #0 already has the name \"wall\"",
            ),
            (
                "name = \"camera_post\"",
                "name = \"table\"",
                "lab.toml:18:8: key `teleop.scene.objects[1].name`: `table` is the table's name",
            ),
            (
                "scene_source = \"manifest\"",
                "scene_source = \"lab\"",
                "lab.toml:2:16: key `teleop.scene_source`: unknown variant `lab`, expected one of `auto`, `manifest`, `world`",
            ),
        ] {
            assert!(LAB.contains(from), "{from}");
            let e = manifest(&LAB.replacen(from, to, 1)).unwrap_err();
            assert!(e.starts_with(want), "{to}:\n got  {e}\n want {want}");
        }
        // A block without its size, a cylinder with one: the object's table.
        let e = manifest(&LAB.replacen("size = [0.02, 1.2, 0.6]\n", "", 1)).unwrap_err();
        assert!(e.starts_with("lab.toml:"), "{e}");
        assert!(
            e.contains("key `teleop.scene.objects[0]`: object \"wall\": a block needs `size`"),
            "{e}"
        );
        // "manifest" with no scene to check against.
        let e = manifest("[teleop]\nscene_source = \"manifest\"\n").unwrap_err();
        assert!(
            e.starts_with("lab.toml:2:16: key `teleop.scene_source`: \"manifest\" checks against the manifest's scene, and there is no [teleop.scene] table"),
            "{e}"
        );
    }

    #[test]
    fn the_shipped_real_hardware_manifest_parses_and_the_readme_shows_it() {
        let path = kinematics::project_path("models/manifests/real_hardware.toml");
        let l = crate::launch::manifest::load(&path).unwrap_or_else(|e| panic!("{e}"));
        assert!(!l.manifest.hw_emu.enabled);
        let t = l.manifest.teleop.expect("[teleop]");
        assert_eq!(t.scene_source, SceneSource::Manifest);
        let desc = t.scene.expect("[teleop.scene]");
        assert_eq!(desc.table.map(|t| t.top_height), Some(0.10));
        let names: Vec<&str> = desc.objects.iter().map(|o| o.name()).collect();
        assert_eq!(names, ["wall", "camera_post", "vice"]);
        let scene = kinematics::Scene::from_desc(&desc).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(scene.len(), 4);
        // The README's "Real hardware" section shows the file from its
        // first table on, as it is.
        let text = std::fs::read_to_string(&path).expect("read the manifest");
        let shown = &text[text.find("[hw_emu]").expect("[hw_emu]")..];
        let readme =
            std::fs::read_to_string(kinematics::project_path("README.md")).expect("README");
        assert!(
            readme.contains(shown),
            "README.md's \"Real hardware\" example is not {} from [hw_emu] on",
            path.display()
        );
    }
}
