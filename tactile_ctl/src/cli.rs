//! `dexctl tactile`: the four pads live in the terminal — a heat map in
//! block characters beside each pad's features — or, with `--json`, one
//! JSON object of features per scan on standard output.

use std::io::Write;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;
use dex_runtime::ipc::Ipc;
use dex_runtime::process::{install_termination_handler, terminate_requested};
use serde_json::json;
use shm_layout::services;
use shm_layout::tactile::{PadFeatures, TactileScan};

use crate::chain::SIDE;

/// Arguments of `dexctl tactile`.
#[derive(Debug, Clone, clap::Args)]
pub struct TactileArgs {
    /// Print each scan's features as one JSON object per line instead of the live view.
    #[arg(long)]
    pub json: bool,
    /// Stop after this many scans.
    #[arg(long)]
    pub count: Option<u64>,
    /// Give up when no scan arrives for this long, s.
    #[arg(long, default_value = "5", allow_negative_numbers = true, value_parser = dex_runtime::duration::seconds)]
    pub timeout: Duration,
    /// Heat-map full scale, counts (0: each pad's own maximum).
    #[arg(long, default_value_t = 2000.0)]
    pub scale: f32,
}

const FINGER_NAMES: [&str; 4] = ["thumb", "index", "middle", "ring"];

/// Runs `dexctl tactile` on system `prefix`.
pub fn run(args: &TactileArgs, prefix: &str) -> anyhow::Result<ExitCode> {
    install_termination_handler();
    let ipc = Ipc::open("dexctl", prefix).context("dexctl tactile: shared memory")?;
    let subscriber = ipc.subscriber::<TactileScan>(&services::TACTILE_SCAN)?;
    let timeout = args.timeout;
    let mut last = Instant::now();
    let mut last_draw: Option<Instant> = None;
    let mut seen = 0u64;
    let stdout = std::io::stdout();
    if !args.json {
        print!("\x1b[2J");
    }
    while !terminate_requested() {
        let sample = subscriber
            .receive()
            .context("dexctl tactile: receive tactile/scan")?;
        let Some(sample) = sample else {
            if last.elapsed() > timeout {
                anyhow::bail!(
                    "no tactile/scan sample for {:.1} s on prefix {prefix:?}: is tactile_ctl running (dexctl up, or tactile_ctl --port …)?",
                    timeout.as_secs_f64()
                );
            }
            std::thread::sleep(Duration::from_millis(2));
            continue;
        };
        last = Instant::now();
        seen += 1;
        let scan: &TactileScan = &sample;
        let mut out = stdout.lock();
        let done = args.count.is_some_and(|n| seen >= n);
        if args.json {
            writeln!(out, "{}", scan_json(scan))?;
        } else if done || last_draw.is_none_or(|t| t.elapsed() >= Duration::from_millis(50)) {
            last_draw = Some(Instant::now());
            write!(out, "\x1b[H{}", render(scan, args.scale))?;
        }
        out.flush()?;
        if done {
            break;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// A scan's features as JSON (images left out).
pub fn scan_json(scan: &TactileScan) -> serde_json::Value {
    let pads: Vec<_> = scan
        .pads
        .iter()
        .enumerate()
        .map(|(f, p)| pad_json(f, p))
        .collect();
    json!({
        "seq": scan.seq,
        "board_time_us": scan.board_time_us,
        "host_rx_ns": scan.host_rx_ns,
        "publish_ns": scan.publish_ns,
        "frames_dropped": scan.frames_dropped,
        "link_up": scan.link_up != 0,
        "pads": pads,
    })
}

fn pad_json(f: usize, p: &PadFeatures) -> serde_json::Value {
    let lines: Vec<_> = p.lines[..usize::from(p.n_lines).min(p.lines.len())]
        .iter()
        .map(|l| {
            json!({
                "rho_taxel": l.rho_taxel,
                "theta_deg": l.theta_rad.to_degrees(),
                "votes": l.votes,
            })
        })
        .collect();
    json!({
        "finger": f,
        "name": FINGER_NAMES[f],
        "contact": p.contact != 0,
        "total_force": p.total_force,
        "area_taxels": p.area_taxels,
        "area_mm2": p.area_mm2,
        "centroid_taxel": p.centroid_taxel,
        "centroid_mm": p.centroid_mm,
        "second_moments": p.second_moments,
        "principal_axis_deg": p.principal_axis_rad.to_degrees(),
        "eccentricity": p.eccentricity,
        "edge_taxels": p.edge_taxels,
        "lines": lines,
    })
}

/// Block characters from empty to full.
const SHADES: [char; 5] = [' ', '░', '▒', '▓', '█'];

/// The live view of a scan: two rows of two pads, each a 16×16 heat map
/// (two characters per taxel) with its features beside it.
pub fn render(scan: &TactileScan, scale: f32) -> String {
    let mut s = String::with_capacity(8192);
    s.push_str(&format!(
        "tactile/scan  seq {:>8}  board {:>12} µs  latency {:>6.1} µs  dropped {}\x1b[K\n",
        scan.seq,
        scan.board_time_us,
        scan.publish_ns.saturating_sub(scan.host_rx_ns) as f64 / 1000.0,
        scan.frames_dropped
    ));
    for pair in [[0usize, 1], [2, 3]] {
        let blocks: Vec<Vec<String>> = pair
            .iter()
            .map(|&f| pad_block(f, &scan.pads[f], scale))
            .collect();
        let rows = blocks.iter().map(Vec::len).max().unwrap_or(0);
        for r in 0..rows {
            for b in &blocks {
                let line = b.get(r).map_or("", String::as_str);
                s.push_str(line);
                let width = line.chars().count();
                s.extend(std::iter::repeat_n(' ', 70usize.saturating_sub(width)));
            }
            s.push_str("\x1b[K\n");
        }
    }
    s
}

/// One pad: a title, then 16 rows of heat map each followed by a feature line.
fn pad_block(f: usize, p: &PadFeatures, scale: f32) -> Vec<String> {
    let full = if scale > 0.0 {
        scale
    } else {
        p.image.iter().flatten().fold(1.0f32, |m, &v| m.max(v))
    };
    let mut features = vec![
        format!("contact  {}", if p.contact != 0 { "YES" } else { "no" }),
        format!("force    {:.0}", p.total_force),
        format!("area     {} mm²", p.area_taxels),
        format!(
            "centroid {:.1}, {:.1} mm",
            p.centroid_mm[0], p.centroid_mm[1]
        ),
        format!("axis     {:.1}°", p.principal_axis_rad.to_degrees()),
        format!("ecc      {:.2}", p.eccentricity),
        format!("edges    {}", p.edge_taxels),
    ];
    for l in &p.lines[..usize::from(p.n_lines).min(p.lines.len())] {
        features.push(format!(
            "line ρ {:.1} θ {:.0}° ({})",
            l.rho_taxel,
            l.theta_rad.to_degrees(),
            l.votes
        ));
    }
    let mut rows = vec![format!("── {} ({f}) ──", FINGER_NAMES[f])];
    for r in 0..SIDE {
        let mut line = String::with_capacity(96);
        line.push('│');
        for c in 0..SIDE {
            let v = (p.image[r][c] / full).clamp(0.0, 1.0);
            let shade =
                SHADES[((v * (SHADES.len() - 1) as f32).round() as usize).min(SHADES.len() - 1)];
            line.push(shade);
            line.push(shade);
        }
        line.push('│');
        if let Some(feat) = features.get(r) {
            line.push(' ');
            line.push_str(feat);
        }
        rows.push(line);
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chain::empty_features;
    use shm_layout::tactile::HoughLine;

    fn scan() -> TactileScan {
        let mut pads = [empty_features(); 4];
        pads[1].contact = 1;
        pads[1].image[3][4] = 2000.0;
        pads[1].n_lines = 1;
        pads[1].lines[0] = HoughLine {
            rho_taxel: 4.0,
            theta_rad: core::f32::consts::FRAC_PI_2,
            votes: 12,
        };
        TactileScan {
            seq: 42,
            frames_dropped: 1,
            board_time_us: 5,
            host_rx_ns: 1000,
            publish_ns: 21000,
            pads,
            link_up: 1,
            ..TactileScan::EMPTY
        }
    }

    #[test]
    fn json_carries_the_features_and_the_lines() {
        let v = scan_json(&scan());
        assert_eq!(v["seq"], 42);
        assert_eq!(v["pads"][1]["contact"], true);
        assert_eq!(v["pads"][0]["contact"], false);
        assert_eq!(v["pads"][1]["lines"][0]["votes"], 12);
        assert_eq!(v["pads"][1]["lines"][0]["theta_deg"], 90.0);
        assert_eq!(v["pads"][2]["lines"].as_array().map(Vec::len), Some(0));
    }

    #[test]
    fn the_heat_map_shows_the_pressed_taxel_and_the_features() {
        let text = render(&scan(), 2000.0);
        assert!(text.contains("index (1)"));
        assert!(text.contains("contact  YES"));
        assert!(text.contains("line ρ 4.0 θ 90°"));
        // Row 3 of the index pad: taxel 4 full, the rest blank.
        let row = text
            .lines()
            .find(|l| l.contains("██"))
            .expect("a full taxel");
        assert!(row.contains("│        ██"), "{row}");
        assert!(text.contains("latency   20.0 µs"), "{text}");
    }
}
