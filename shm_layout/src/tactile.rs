//! `tactile/scan`: the processed images and contact features of the four
//! fingertip pads, published by tactile_ctl once per scan; and the ids of the
//! contact onset/offset events on `tactile/contact`.

use iceoryx2::prelude::ZeroCopySend;

use crate::FINGERS;

/// Taxels along a pad's side (16×16 per pad, 1.0 mm pitch).
pub const PAD_SIDE: usize = 16;
/// Strongest Hough lines kept per pad.
pub const MAX_LINES: usize = 4;

/// A line found by the Hough transform, in pad coordinates: the points
/// (x, y) (x along columns, y along rows, taxel units, origin at taxel (0,0)'s
/// centre) with x·cos θ + y·sin θ = ρ.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
pub struct HoughLine {
    /// Distance from the origin, taxels.
    pub rho_taxel: f32,
    /// Angle of the normal, rad, in [0, π).
    pub theta_rad: f32,
    /// Edge pixels voting for the line.
    pub votes: u32,
}
const _: () = assert!(core::mem::size_of::<HoughLine>() == 12);

/// One pad's processed image and features.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
pub struct PadFeatures {
    /// Processed pressure image (tared, normalized, thresholded, filtered),
    /// row-major `[row][col]`, in normalized A/D units (0..4095 for a unity calibration).
    pub image: [[f32; PAD_SIDE]; PAD_SIDE],
    /// 1 while the pad is in contact (area and force thresholds with hysteresis).
    pub contact: u8,
    /// Number of lines in `lines`.
    pub n_lines: u8,
    /// Taxels over threshold.
    pub area_taxels: u16,
    /// Edge pixels over the Sobel threshold.
    pub edge_taxels: u16,
    #[cfg_attr(feature = "serde", serde(skip))]
    pub _pad: u16,
    /// Sum of the processed image (normalized units).
    pub total_force: f32,
    /// Contact area, mm² (taxels × 1 mm²).
    pub area_mm2: f32,
    /// Centroid (x = column, y = row), taxels from taxel (0,0)'s centre.
    pub centroid_taxel: [f32; 2],
    /// Centroid in the pad frame, mm (taxel (r,c) centre at (c+0.5, r+0.5)).
    pub centroid_mm: [f32; 2],
    /// Central second moments μ20, μ11, μ02, taxel².
    pub second_moments: [f32; 3],
    /// Angle of the principal (major) axis from the x (column) axis, rad, in (−π/2, π/2].
    pub principal_axis_rad: f32,
    /// Eccentricity of the equivalent ellipse, 0 (disc) .. 1 (line).
    pub eccentricity: f32,
    /// The strongest lines, `n_lines` of them valid.
    pub lines: [HoughLine; MAX_LINES],
}
const _: () = assert!(core::mem::size_of::<PadFeatures>() == 1124);

/// `tactile/scan`: all four pads of one scan.
#[repr(C)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dex.TactileScan.v2")]
pub struct TactileScan {
    /// The board's scan sequence number.
    pub seq: u32,
    /// Frames lost since start: damaged frames the link decoder dropped (bad
    /// CRC, bad COBS, truncated, out-of-range values) and whole scans
    /// missing from the sequence; between two scans the larger of the two
    /// counts (a damaged scan is both).
    pub frames_dropped: u32,
    /// The board's clock at the scan, µs.
    pub board_time_us: u64,
    /// Host monotonic time when the scan's last byte arrived, ns.
    pub host_rx_ns: u64,
    /// Host monotonic time when the sample was published, ns.
    pub publish_ns: u64,
    /// Pads by finger.
    pub pads: [PadFeatures; FINGERS],
    /// 1 while scans arrive from the board; 0 while the link is down (the
    /// device is gone or the board silent): then every pad reads no contact
    /// and the images are empty, published at once and repeated while down.
    pub link_up: u8,
    #[cfg_attr(feature = "serde", serde(skip))]
    pub _pad2: [u8; 7],
}
const _: () = assert!(core::mem::size_of::<TactileScan>() == 32 + 4 * 1124 + 8);

/// Event id on `tactile/contact` for finger `f`'s pad: onset is `2f`,
/// offset is `2f + 1`.
pub const fn contact_event_id(finger: usize, onset: bool) -> usize {
    2 * finger + if onset { 0 } else { 1 }
}
