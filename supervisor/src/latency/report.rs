//! What a run prints and writes: the table, the JSON document (every
//! histogram, with hdrhistogram's V2 + DEFLATE serialized form in base64 so
//! runs can be merged), and the comparison with an earlier document.

use std::path::Path;

use anyhow::Context;
use base64::Engine;
use hdrhistogram::Histogram;
use hdrhistogram::serialization::{Deserializer, Serializer, V2DeflateSerializer};
use serde_json::{Value, json};

use super::figure::{Figure, QUANTILES};

/// A goal of the issue, as this run found it.
#[derive(Debug, Clone)]
pub struct Goal {
    /// The goal.
    pub goal: String,
    /// Met, missed, or not measurable in this run.
    pub met: Option<bool>,
    /// The figures it was judged on.
    pub detail: String,
}

/// A whole run.
#[derive(Debug)]
pub struct Run {
    /// Figures in path order.
    pub figures: Vec<Figure>,
    /// What a path says about how it was measured (printed under the table).
    pub notes: Vec<String>,
    /// The platform's own figure (wake-up), and whether it ran at SCHED_FIFO.
    pub platform: Option<(Figure, bool)>,
    /// The servo's own timing from hand/state.
    pub servo: Option<shm_layout::hand::LoopTiming>,
    /// Bus records the listener missed.
    pub probes_missed: u64,
    /// Goals.
    pub goals: Vec<Goal>,
    /// Quick mode.
    pub quick: bool,
}

fn fmt_us(v: f64) -> String {
    if v.is_nan() {
        "-".into()
    } else if v >= 100.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.1}")
    }
}

/// The table of figures.
pub fn table(run: &Run) -> String {
    let mut out = String::new();
    out.push_str(&format!(
        "{:<15} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>6}\n",
        "path", "samples", "p50 µs", "p90 µs", "p99 µs", "p99.9 µs", "max µs", "lost"
    ));
    let row = |out: &mut String, f: &Figure| {
        let s = f.summary_us();
        out.push_str(&format!(
            "{:<15} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>6}\n",
            f.name,
            f.samples(),
            fmt_us(s[0].1),
            fmt_us(s[1].1),
            fmt_us(s[2].1),
            fmt_us(s[3].1),
            fmt_us(s[4].1),
            f.lost
        ));
    };
    for f in &run.figures {
        row(&mut out, f);
    }
    for n in &run.notes {
        out.push_str(&format!("  {n}\n"));
    }
    if let Some((f, fifo)) = &run.platform {
        out.push_str("\nthe platform (same run):\n");
        row(&mut out, f);
        out.push_str(&format!(
            "  (a thread sleeping to 1 ms deadlines{})\n",
            if *fifo {
                " at SCHED_FIFO 90"
            } else {
                ", at normal priority: SCHED_FIFO refused"
            }
        ));
    }
    if let Some(t) = &run.servo {
        out.push_str(&format!(
            "hand servo (hand/state): {:.1} Hz, period error p50 {:.1} µs p99 {:.1} µs max {:.1} µs, execution p99 {:.1} µs, {} overruns\n",
            t.rate_hz, t.period_err_p50_us, t.period_err_p99_us, t.period_err_max_us, t.exec_p99_us, t.overruns
        ));
    }
    if run.probes_missed > 0 {
        out.push_str(&format!(
            "bus records missed by the listener: {}\n",
            run.probes_missed
        ));
    }
    if !run.goals.is_empty() {
        out.push_str("\ngoals (reported, not asserted):\n");
        for g in &run.goals {
            let m = match g.met {
                Some(true) => "met",
                Some(false) => "MISSED",
                None => "n/a",
            };
            out.push_str(&format!("  {:<7} {}: {}\n", m, g.goal, g.detail));
        }
    }
    out
}

/// hdrhistogram's V2 + DEFLATE form of `h`, base64.
pub fn serialize(h: &Histogram<u64>) -> anyhow::Result<String> {
    let mut buf = Vec::new();
    V2DeflateSerializer::new()
        .serialize(h, &mut buf)
        .map_err(|e| anyhow::anyhow!("serialize a histogram: {e:?}"))?;
    Ok(base64::engine::general_purpose::STANDARD.encode(buf))
}

/// The inverse of [`serialize`].
pub fn deserialize(s: &str) -> anyhow::Result<Histogram<u64>> {
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(s)
        .context("histogram: not base64")?;
    Deserializer::new()
        .deserialize(&mut bytes.as_slice())
        .map_err(|e| anyhow::anyhow!("histogram: {e:?}"))
}

fn figure_json(f: &Figure) -> anyhow::Result<Value> {
    let mut v = json!({
        "name": f.name,
        "what": f.what,
        "unit": "us",
        "samples": f.samples(),
        "lost": f.lost,
        "hdr_v2_deflate_base64": serialize(&f.hist)?,
    });
    for (n, x) in f.summary_us() {
        v[format!("{n}_us")] = if x.is_nan() { Value::Null } else { json!(x) };
    }
    Ok(v)
}

/// The JSON document of a run.
pub fn to_json(run: &Run, prefix: &str) -> anyhow::Result<Value> {
    let figures: anyhow::Result<Vec<Value>> = run.figures.iter().map(figure_json).collect();
    Ok(json!({
        "tool": "dexctl latency",
        "format": 1,
        "prefix": prefix,
        "quick": run.quick,
        "unix_time_s": std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0),
        "figures": figures?,
        "notes": run.notes,
        "platform": match &run.platform {
            Some((f, fifo)) => json!({"wake_up": figure_json(f)?, "sched_fifo": fifo}),
            None => Value::Null,
        },
        "servo": run.servo.map(|t| json!({
            "rate_hz": t.rate_hz,
            "period_err_p50_us": t.period_err_p50_us,
            "period_err_p99_us": t.period_err_p99_us,
            "period_err_max_us": t.period_err_max_us,
            "exec_p99_us": t.exec_p99_us,
            "overruns": t.overruns,
        })),
        "probes_missed": run.probes_missed,
        "goals": run.goals.iter().map(|g| json!({"goal": g.goal, "met": g.met, "detail": g.detail})).collect::<Vec<_>>(),
    }))
}

/// Writes the JSON document to `path`.
pub fn write_json(run: &Run, prefix: &str, path: &Path) -> anyhow::Result<()> {
    let doc = to_json(run, prefix)?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    }
    let text = serde_json::to_string_pretty(&doc).context("encode the JSON document")?;
    std::fs::write(path, text).with_context(|| format!("write {}", path.display()))
}

/// The comparison with the document at `path`: per figure both runs have,
/// now ÷ then for each percentile and the maximum.
pub fn baseline(run: &Run, path: &Path) -> anyhow::Result<String> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("--baseline: read {}", path.display()))?;
    let doc: Value = serde_json::from_str(&text)
        .with_context(|| format!("--baseline: {} is not JSON", path.display()))?;
    let figures = doc["figures"].as_array().with_context(|| {
        format!(
            "--baseline: {} has no \"figures\" list (not written by dexctl latency --json)",
            path.display()
        )
    })?;
    let mut names: Vec<&str> = QUANTILES.iter().map(|q| q.0).collect();
    names.push("max");
    let mut out = format!("compared with {} (now ÷ then):\n", path.display());
    out.push_str(&format!("{:<15}", "path"));
    for n in &names {
        out.push_str(&format!(" {:>8}", n));
    }
    out.push('\n');
    let mut any = false;
    for f in &run.figures {
        let Some(then) = figures.iter().find(|v| v["name"] == f.name.as_str()) else {
            continue;
        };
        // The stored histogram is the reference (the summary numbers are its rounding).
        let then_hist = then["hdr_v2_deflate_base64"]
            .as_str()
            .map(deserialize)
            .transpose()
            .with_context(|| format!("--baseline: {}: figure {}", path.display(), f.name))?;
        let Some(then_hist) = then_hist.filter(|h| !h.is_empty()) else {
            continue;
        };
        any = true;
        out.push_str(&format!("{:<15}", f.name));
        for (i, n) in names.iter().enumerate() {
            let now = f.summary_us()[i].1;
            let before = if *n == "max" {
                then_hist.max() as f64 / 1e3
            } else {
                then_hist.value_at_quantile(QUANTILES[i].1) as f64 / 1e3
            };
            let r = now / before;
            out.push_str(&format!(
                " {:>8}",
                if r.is_finite() {
                    format!("{r:.2}×")
                } else {
                    "-".into()
                }
            ));
        }
        out.push('\n');
    }
    if !any {
        out.push_str("  (no figure in common)\n");
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run_of(values: &[u64]) -> Run {
        let mut f = Figure::new("command-can", "test");
        for (i, v) in values.iter().enumerate() {
            f.record(*v, i as f64);
        }
        Run {
            figures: vec![f],
            notes: vec![],
            platform: None,
            servo: None,
            probes_missed: 0,
            goals: vec![],
            quick: false,
        }
    }

    #[test]
    fn serialized_histograms_merge_with_another_run() {
        let a = run_of(&[1000, 2000, 3000]);
        let s = serialize(&a.figures[0].hist).expect("serialize");
        let mut back = deserialize(&s).expect("deserialize");
        assert_eq!(back.len(), 3);
        back.add(&a.figures[0].hist).expect("merge");
        assert_eq!(back.len(), 6);
    }

    #[test]
    fn baseline_reports_ratios_of_the_same_figure() {
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("then.json");
        write_json(&run_of(&[1000; 10]), "t", &path).expect("write");
        let text = baseline(&run_of(&[2000; 10]), &path).expect("compare");
        let line = text
            .lines()
            .find(|l| l.starts_with("command-can"))
            .expect("a row for the figure");
        assert!(line.contains("2.00×"), "{text}");
    }

    #[test]
    fn baseline_names_a_file_that_is_not_a_run() {
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("x.json");
        std::fs::write(&path, "{}").expect("write");
        let e = baseline(&run_of(&[1]), &path).expect_err("refused");
        assert!(format!("{e:#}").contains("figures"), "{e:#}");
    }
}
