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
//! | `rate_hz` | 100 | mapper rate when no frame arrives (scrolling, tilt, holding) |
//! | `stale_s` | 0.1 | no TUIO frame (or attitude) for this long: hold |
//! | `reacquire_s` | 0.5 | a lifted finger can be re-identified for this long |
//! | `reacquire_radius` | 0.15 | ... within this distance, normalized surface units |
//! | `region_size_m` | [0.30, 0.20] | workspace rectangle the surface covers at scale 1 |
//! | `scale` | 1.0 | multiplies `region_size_m` |
//! | `region_origin_m` | hand's start pose | region centre, base_link x, y |
//! | `yaw_deg` | 0 | surface orientation about base z (0: top of the surface → +x) |
//! | `height_m` | start pose height | initial height above the table |
//! | `height_min_m`, `height_max_m` | 0.0, 0.25 | height range above the table |
//! | `margin` | 0.05 | edge band for scrolling, normalized |
//! | `scroll_dwell_s` | 0.5 | lingering time before scrolling |
//! | `scroll_speed_m_s` | 0.05 | scrolling speed |
//! | `tilt_alpha` | 0.1 | gravity low-pass weight per sample |
//! | `tilt_dead_zone_deg` | 15 | no vertical motion within ± this pitch |
//! | `tilt_speed_m_s` | 0.03 | vertical speed outside the dead zone |

use std::net::{IpAddr, Ipv4Addr, SocketAddr};

use serde::{Deserialize, Deserializer, de::Error as _};

use super::mapping::{MappingParams, Placement};
use super::registration::RegistrationParams;
use super::tilt::TiltParams;

/// The default TUIO address (the TUIO standard port, loopback).
pub const DEFAULT_TUIO_ADDR: &str = "127.0.0.1:3333";
/// [`DEFAULT_TUIO_ADDR`] as an address.
pub const DEFAULT_TUIO: SocketAddr = SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), 3333);

/// The `[teleop]` table.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TeleopConfig {
    #[serde(deserialize_with = "socket_addr")]
    pub tuio: SocketAddr,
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
    #[serde(deserialize_with = "yaw")]
    pub yaw_deg: f64,
    #[serde(deserialize_with = "opt_height")]
    pub height_m: Option<f64>,
    #[serde(deserialize_with = "height")]
    pub height_min_m: f64,
    #[serde(deserialize_with = "height")]
    pub height_max_m: f64,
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
}

impl Default for TeleopConfig {
    fn default() -> Self {
        let m = MappingParams::default();
        let r = RegistrationParams::default();
        // reacquire_radius and margin are f32 in the params (surface units
        // are f32); the f64 defaults here are the same decimal numbers.
        Self {
            tuio: DEFAULT_TUIO,
            rate_hz: 100,
            stale_s: m.stale_s,
            reacquire_s: r.reacquire_s,
            reacquire_radius: 0.15,
            region_size_m: m.region_size_m,
            scale: m.scale,
            region_origin_m: None,
            yaw_deg: 0.0,
            height_m: None,
            height_min_m: m.height_min_m,
            height_max_m: m.height_max_m,
            margin: 0.05,
            scroll_dwell_s: m.scroll_dwell_s,
            scroll_speed_m_s: m.scroll_speed_m_s,
            tilt_alpha: m.tilt.alpha,
            tilt_dead_zone_deg: m.tilt.dead_zone_deg,
            tilt_speed_m_s: m.tilt.speed_m_s,
        }
    }
}

/// A `[teleop]` value that is wrong together with another.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("key `teleop.{key}`: {message}")]
pub struct ConfigError {
    /// The key at fault, without the `teleop.` prefix.
    pub key: &'static str,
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
        if self.height_max_m <= self.height_min_m {
            return Err(ConfigError {
                key: "height_max_m",
                message: format!(
                    "expected more than height_min_m ({} m), found {} m",
                    self.height_min_m, self.height_max_m
                ),
            });
        }
        Ok(())
    }

    /// The registration rules' numbers.
    pub fn registration(&self) -> RegistrationParams {
        RegistrationParams {
            reacquire_s: self.reacquire_s,
            reacquire_radius: self.reacquire_radius as f32,
        }
    }

    /// The mapping's numbers.
    pub fn mapping(&self) -> MappingParams {
        MappingParams {
            region_size_m: self.region_size_m,
            scale: self.scale,
            yaw_rad: self.yaw_deg.to_radians(),
            margin: self.margin as f32,
            scroll_dwell_s: self.scroll_dwell_s,
            scroll_speed_m_s: self.scroll_speed_m_s,
            tilt: TiltParams {
                alpha: self.tilt_alpha,
                dead_zone_deg: self.tilt_dead_zone_deg,
                speed_m_s: self.tilt_speed_m_s,
            },
            height_min_m: self.height_min_m,
            height_max_m: self.height_max_m,
            stale_s: self.stale_s,
        }
    }

    /// The region's start: centred on `start_m` (the hand's start pose,
    /// base_link) unless `region_origin_m` is set, at `height_m` above the
    /// table at `table_z_m` or else at the start pose's height.
    pub fn placement(&self, start_m: [f64; 3], table_z_m: f64) -> Placement {
        Placement {
            origin_xy_m: self.region_origin_m.unwrap_or([start_m[0], start_m[1]]),
            table_z_m,
            height_m: self.height_m.unwrap_or(start_m[2] - table_z_m),
        }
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

ranged! {
    positive_s: 0.0, true, 10.0, " s";
    nonneg_s: 0.0, false, 10.0, " s";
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
            "tuio = \"0.0.0.0:4444\"\nrate_hz = 200\nregion_size_m = [0.4, 0.3]\n\
             region_origin_m = [0.5, -0.1]\nheight_m = 0.1\n",
        )
        .unwrap();
        assert_eq!(cfg.tuio.port(), 4444);
        assert_eq!(cfg.rate_hz, 200);
        assert_eq!(cfg.region_size_m, [0.4, 0.3]);
        let p = cfg.placement([0.0, 0.0, 0.5], 0.2);
        assert_eq!(p.origin_xy_m, [0.5, -0.1]);
        assert_eq!(p.height_m, 0.1);
    }

    #[test]
    fn the_default_placement_is_centred_on_the_start_pose() {
        let p = TeleopConfig::default().placement([0.6, 0.1, 0.35], 0.2);
        assert_eq!(p.origin_xy_m, [0.6, 0.1]);
        assert!((p.height_m - 0.15).abs() < 1e-12);
        assert_eq!(p.table_z_m, 0.2);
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
}
