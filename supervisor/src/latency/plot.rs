//! `--plot DIR`: per figure, one picture of two panels, as PNG and SVG
//! (plotters): the latency distribution as an HDR-style percentile curve
//! (x: percentile on a log scale of 1/(1 − q), so 90 %, 99 %, 99.9 % … are
//! evenly spaced) and the samples as a time series over the run. Text is
//! drawn with DejaVu Sans compiled in, so no system font set-up is needed.

use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::Context;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

use super::figure::Figure;

/// Picture size, pixels.
const SIZE: (u32, u32) = (960, 360);
/// Points of a time series kept for drawing (the rest are thinned, keeping each bucket's largest).
const MAX_POINTS: usize = 4000;

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        // The bundled font is a valid TTF; a failure would only lose the text.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

/// Writes `DIR/<figure>.png` and `DIR/<figure>.svg`; returns the files written.
pub fn write(dir: &Path, fig: &Figure) -> anyhow::Result<Vec<PathBuf>> {
    register_font();
    std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    let png = dir.join(format!("{}.png", fig.name));
    let svg = dir.join(format!("{}.svg", fig.name));
    {
        let root = BitMapBackend::new(&png, SIZE).into_drawing_area();
        draw(&root, fig).with_context(|| format!("draw {}", png.display()))?;
        root.present()
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("write {}", png.display()))?;
    }
    {
        let root = SVGBackend::new(&svg, SIZE).into_drawing_area();
        draw(&root, fig).with_context(|| format!("draw {}", svg.display()))?;
        root.present()
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("write {}", svg.display()))?;
    }
    Ok(vec![png, svg])
}

fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow::anyhow!("{e:?}")
}

fn percent_label(x: &f64) -> String {
    // x = 1 / (1 − q)
    let q = 100.0 * (1.0 - 1.0 / x);
    if q < 1e-9 {
        "0%".into()
    } else {
        let s = format!("{q:.4}");
        format!("{}%", s.trim_end_matches('0').trim_end_matches('.'))
    }
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, fig: &Figure) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let (left, right) = root.split_horizontally(SIZE.0 / 2);
    let title = format!(
        "{} — {} samples, {} lost",
        fig.name,
        fig.samples(),
        fig.lost
    );
    let max_us = if fig.samples() > 0 {
        fig.max_us().max(1e-3)
    } else {
        1.0
    };

    // Percentile curve.
    let points: Vec<(f64, f64)> = fig
        .hist
        .iter_quantiles(1)
        .filter(|v| v.quantile_iterated_to() < 1.0)
        .map(|v| {
            (
                1.0 / (1.0 - v.quantile_iterated_to()),
                fig.hist.highest_equivalent(v.value_iterated_to()) as f64 / 1e3,
            )
        })
        .collect();
    let x_max = points.iter().map(|p| p.0).fold(10.0f64, f64::max).max(10.0);
    let decades = x_max.log10().ceil();
    let mut chart = ChartBuilder::on(&left)
        .caption(&title, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d((1.0..10f64.powf(decades)).log_scale(), 0.0..max_us * 1.05)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("percentile")
        .y_desc("latency, µs")
        .x_label_formatter(&percent_label)
        .x_labels(decades as usize + 1)
        .draw()
        .map_err(err)?;
    chart
        .draw_series(LineSeries::new(points, BLUE.stroke_width(2)))
        .map_err(err)?;

    // Time series, thinned to the largest of each bucket.
    let series = thin(&fig.series, MAX_POINTS);
    let t_max = series.iter().map(|p| p.0).fold(0.0f64, f64::max);
    let t_min = series.iter().map(|p| p.0).fold(t_max, f64::min);
    let span = (t_max - t_min).max(1e-3);
    let mut chart = ChartBuilder::on(&right)
        .caption("samples over the run", ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(t_min..t_min + span, 0.0..max_us * 1.05)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("time into the run, s")
        .y_desc("latency, µs")
        .draw()
        .map_err(err)?;
    chart
        .draw_series(
            series
                .iter()
                .map(|&(t, v)| Circle::new((t, v), 2, RED.filled())),
        )
        .map_err(err)?;
    Ok(())
}

fn thin(series: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    if series.len() <= max {
        return series.to_vec();
    }
    let per = series.len().div_ceil(max);
    series
        .chunks(per)
        .filter_map(|c| c.iter().copied().max_by(|a, b| a.1.total_cmp(&b.1)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percent_labels_read_as_percentiles() {
        assert_eq!(percent_label(&1.0), "0%");
        assert_eq!(percent_label(&10.0), "90%");
        assert_eq!(percent_label(&1000.0), "99.9%");
    }

    #[test]
    fn plots_are_written_as_png_and_svg() {
        let dir = tempfile::tempdir().expect("tmp");
        let mut f = Figure::new("demo", "test");
        for i in 0..500u64 {
            f.record(1000 + i * 37 % 5000, i as f64 * 0.01);
        }
        let files = write(dir.path(), &f).expect("plot");
        for p in files {
            let n = std::fs::metadata(&p).expect("written").len();
            assert!(n > 1000, "{} is only {n} bytes", p.display());
        }
    }
}
