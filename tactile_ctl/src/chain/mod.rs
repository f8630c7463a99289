//! The processing chain, once per scan and pad:
//! tare baseline subtraction → per-taxel normalization (calibration gains)
//! → threshold → 3×3 filter (median, mean or none) → contact detection
//! (area and force, with hysteresis) → moments (force, area, centroid,
//! second moments, principal axis, eccentricity) → Sobel edges → Hough lines.
//!
//! Everything is allocated in [`Chain::new`]; [`Chain::process`] only reads
//! and writes those buffers and the caller's output, so it never allocates.

pub mod contact;
pub mod edges;
pub mod filter;
pub mod hough;
pub mod moments;

use shm_layout::FINGERS;
use shm_layout::tactile::{PAD_SIDE, PadFeatures};

use crate::calibration::Calibration;
use crate::protocol::{PAD_TAXELS, PADS, RawPads};
pub use contact::{Change, ContactConfig};
pub use hough::HoughConfig;

/// Taxels along a pad side.
pub const SIDE: usize = PAD_SIDE;
/// A pad image, `[row][col]`.
pub type Image = [[f32; SIDE]; SIDE];

const _: () = assert!(PADS == FINGERS && PAD_TAXELS == SIDE * SIDE);

/// The smoothing filter after the threshold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum FilterKind {
    /// 3×3 median: removes isolated dead or hot taxels, keeps edges.
    #[default]
    Median,
    /// 3×3 box average.
    Mean,
    /// No filter.
    None,
}

/// Parameters of the chain (counts are tared, normalized A/D counts).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChainConfig {
    /// Taxels below this are zeroed; the filtered image's taxels at or over
    /// it make the contact area.
    pub threshold: f32,
    /// The filter.
    pub filter: FilterKind,
    /// Contact detection.
    pub contact: ContactConfig,
    /// Sobel edge threshold: absolute, counts…
    pub edge_abs: f32,
    /// …or this share of the pad's largest gradient, whichever is higher.
    pub edge_rel: f32,
    /// Hough line detection.
    pub hough: HoughConfig,
}

impl Default for ChainConfig {
    fn default() -> Self {
        Self {
            threshold: 30.0,
            filter: FilterKind::Median,
            contact: ContactConfig::default(),
            edge_abs: 200.0,
            edge_rel: 0.3,
            hough: HoughConfig::default(),
        }
    }
}

/// Per-pad state and work buffers.
#[derive(Debug)]
struct Pad {
    baseline: [f32; PAD_TAXELS],
    sum: [f32; PAD_TAXELS],
    work: Image,
    image: Image,
    edges: edges::Edges,
    hough: hough::Hough,
    contact: contact::Contact,
}

impl Pad {
    fn new() -> Self {
        Self {
            baseline: [0.0; PAD_TAXELS],
            sum: [0.0; PAD_TAXELS],
            work: [[0.0; SIDE]; SIDE],
            image: [[0.0; SIDE]; SIDE],
            edges: edges::Edges::default(),
            hough: hough::Hough::new(),
            contact: contact::Contact::default(),
        }
    }
}

/// The chain for the four pads.
#[derive(Debug)]
pub struct Chain {
    config: ChainConfig,
    calibration: Calibration,
    pads: Box<[Pad; PADS]>,
    /// Scans still to average into the baseline (0: tared).
    tare_left: u32,
    tare_total: u32,
}

impl Chain {
    /// A chain with a zero baseline (call [`Chain::begin_tare`] to take one).
    pub fn new(config: ChainConfig, calibration: Calibration) -> Self {
        Self {
            config,
            calibration,
            pads: Box::new(core::array::from_fn(|_| Pad::new())),
            tare_left: 0,
            tare_total: 0,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &ChainConfig {
        &self.config
    }

    /// Averages the next `scans` scans into a new baseline. Meanwhile
    /// [`Chain::process`] reports no contact and returns false.
    pub fn begin_tare(&mut self, scans: u32) {
        self.tare_left = scans.max(1);
        self.tare_total = self.tare_left;
        for pad in self.pads.iter_mut() {
            pad.sum = [0.0; PAD_TAXELS];
        }
    }

    /// Whether a baseline is being taken.
    pub fn taring(&self) -> bool {
        self.tare_left > 0
    }

    /// Forgets every contact (the link was lost); returns which pads were
    /// in contact, for the caller to report their offsets.
    pub fn release_all(&mut self) -> [bool; PADS] {
        core::array::from_fn(|f| {
            let on = self.pads[f].contact.on();
            self.pads[f].contact.reset();
            on
        })
    }

    /// Whether pad `f` is in contact.
    pub fn in_contact(&self, f: usize) -> bool {
        self.pads.get(f).is_some_and(|p| p.contact.on())
    }

    /// Processes one scan into `out`; `changes[f]` tells pad f's contact
    /// onset or offset. Returns false (and leaves `out` alone) while a
    /// baseline is being taken.
    pub fn process(
        &mut self,
        raw: &RawPads,
        out: &mut [PadFeatures; PADS],
        changes: &mut [Option<Change>; PADS],
    ) -> bool {
        *changes = [None; PADS];
        if self.tare_left > 0 {
            self.accumulate_baseline(raw);
            return false;
        }
        let cfg = self.config;
        for (f, pad) in self.pads.iter_mut().enumerate() {
            let gain = self.calibration.gains(f);
            for (i, (&v, (&b, &g))) in raw[f]
                .iter()
                .zip(pad.baseline.iter().zip(gain.iter()))
                .enumerate()
            {
                pad.work[i / SIDE][i % SIDE] = ((f32::from(v) - b) * g).max(0.0);
            }
            filter::threshold(&mut pad.work, cfg.threshold);
            match cfg.filter {
                FilterKind::Median => filter::median3(&pad.work, &mut pad.image),
                FilterKind::Mean => filter::mean3(&pad.work, &mut pad.image),
                FilterKind::None => pad.image = pad.work,
            }
            let area = pad
                .image
                .iter()
                .flatten()
                .filter(|&&v| v >= cfg.threshold)
                .count() as u16;
            let m = moments::moments(&pad.image);
            changes[f] = pad.contact.update(&cfg.contact, area, m.m00);
            pad.edges.compute(&pad.image, cfg.edge_abs, cfg.edge_rel);
            let o = &mut out[f];
            o.n_lines = pad.hough.detect(&pad.edges, &cfg.hough, &mut o.lines) as u8;
            o.image = pad.image;
            o.contact = u8::from(pad.contact.on());
            o.area_taxels = area;
            o.edge_taxels = pad.edges.count as u16;
            o._pad = 0;
            o.total_force = m.m00;
            o.area_mm2 = f32::from(area); // 1 mm pitch: 1 mm² per taxel
            o.centroid_taxel = [m.cx, m.cy];
            o.centroid_mm = if m.m00 > 0.0 {
                [m.cx + 0.5, m.cy + 0.5]
            } else {
                [0.0, 0.0]
            };
            o.second_moments = [m.mu20, m.mu11, m.mu02];
            o.principal_axis_rad = m.axis_rad;
            o.eccentricity = m.eccentricity;
        }
        true
    }

    fn accumulate_baseline(&mut self, raw: &RawPads) {
        for (pad, img) in self.pads.iter_mut().zip(raw.iter()) {
            for (s, &v) in pad.sum.iter_mut().zip(img.iter()) {
                *s += f32::from(v);
            }
        }
        self.tare_left -= 1;
        if self.tare_left == 0 {
            let n = self.tare_total as f32;
            for pad in self.pads.iter_mut() {
                for (b, &s) in pad.baseline.iter_mut().zip(pad.sum.iter()) {
                    *b = s / n;
                }
                pad.contact.reset();
            }
        }
    }
}

/// Features of a pad with nothing on it ([`PadFeatures::EMPTY`]).
pub fn empty_features() -> PadFeatures {
    PadFeatures::EMPTY
}

#[cfg(test)]
mod tests;
