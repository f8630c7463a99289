//! The console's CPU cost on a running set with the web server in it
//! (`dexctl up --web ADDR`), in one run: for `--seconds` T each, first with
//! no browser connected, then with `--browsers` N (default 2) headless
//! Chromium instances showing the console `/` (each its own fresh profile,
//! `--headless --no-sandbox --disable-background-networking`, started over
//! the DevTools protocol as the browser tests start it; nothing is
//! downloaded), it measures
//!
//! - each process's CPU, % of one core: its utime + stime from
//!   `/proc/PID/stat` (all its threads) over the phase, the processes being
//!   those that publish heartbeats on `system/health` of the set's prefix;
//! - the set's rates: each process's loop rate (its heartbeat's
//!   `loop_count` over the phase), `hand/state` (its `cycle`),
//!   `tactile/scan` (its `seq`) and `arm/state` (samples received) per
//!   second of their own time stamps;
//! - the faults: each heartbeat's fault counter, the servo's overruns
//!   (`hand/state` timing), the tactile frames dropped, over the phase;
//! - the web server's documents sent and coalesced (`/api/state`);
//! - the browsers' own CPU (each browser's whole process tree) apart;
//!
//! and prints both phases side by side (`--json FILE` writes them too).
//!
//! ```sh
//! DEX_PREFIX=webfig target/release/dexctl up --web 127.0.0.1:18080 &
//! DEX_PREFIX=webfig cargo run --release -p dex_tests --example console_cpu -- \
//!     --url http://127.0.0.1:18080/ --seconds 30
//! ```
//!
//! Without Chromium it says so and stops (exit status 2).

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use dex_runtime::ipc::Ipc;
use dex_tests::cdp::{self, Browser};
use serde_json::{Value, json};
use shm_layout::arm::ArmState;
use shm_layout::hand::HandState;
use shm_layout::services;
use shm_layout::tactile::TactileScan;
use supervisor::launch::health_board::HealthBoard;

/// What the command line asks for.
#[derive(Debug)]
struct Args {
    seconds: f64,
    url: String,
    token: Option<String>,
    browsers: usize,
    json: Option<std::path::PathBuf>,
}

fn usage() -> &'static str {
    "usage: console_cpu [--seconds T (30)] [--url http://HOST:PORT/ (http://127.0.0.1:8080/)] [--token T] [--browsers N (2)] [--json FILE]; the set's prefix from DEX_PREFIX"
}

fn parse_args() -> anyhow::Result<Args> {
    let mut a = Args {
        seconds: 30.0,
        url: "http://127.0.0.1:8080/".into(),
        token: std::env::var("DEX_WEB_TOKEN").ok(),
        browsers: 2,
        json: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || {
            it.next()
                .with_context(|| format!("{flag}: needs a value; {}", usage()))
        };
        match flag.as_str() {
            "--seconds" => {
                let v = value()?;
                a.seconds = v
                    .parse()
                    .ok()
                    .filter(|s: &f64| *s >= 1.0)
                    .with_context(|| format!("--seconds {v:?}: expected a number ≥ 1"))?;
            }
            "--url" => a.url = value()?,
            "--token" => a.token = Some(value()?),
            "--browsers" => {
                let v = value()?;
                a.browsers = v
                    .parse()
                    .ok()
                    .filter(|n| (1..=8).contains(n))
                    .with_context(|| format!("--browsers {v:?}: expected 1 to 8"))?;
            }
            "--json" => a.json = Some(value()?.into()),
            "-h" | "--help" => {
                println!("{}", usage());
                std::process::exit(0);
            }
            other => bail!("unknown argument {other:?}; {}", usage()),
        }
    }
    Ok(a)
}

/// The server's address in `url` (`http://HOST:PORT/…`, HOST an IP).
fn server_addr(url: &str) -> anyhow::Result<SocketAddr> {
    url.strip_prefix("http://")
        .and_then(|r| r.split('/').next())
        .and_then(|hp| hp.parse().ok())
        .with_context(|| format!("--url {url:?}: expected http://IP:PORT/"))
}

/// Clock ticks per second of `/proc/PID/stat`'s times.
fn clock_ticks() -> f64 {
    // SAFETY: sysconf reads a constant of the system; no memory is passed.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 { t as f64 } else { 100.0 }
}

/// (parent pid, utime + stime in ticks) of `pid`, from `/proc/PID/stat`.
fn proc_stat(pid: u32) -> Option<(u32, u64)> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name is in parentheses and may hold spaces.
    let rest = &s[s.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    // After the name: state(3) ppid(4) … utime(14) stime(15).
    let ppid = f.get(1)?.parse().ok()?;
    let utime: u64 = f.get(11)?.parse().ok()?;
    let stime: u64 = f.get(12)?.parse().ok()?;
    Some((ppid, utime + stime))
}

/// The CPU ticks of `root` and of every process below it, by pid.
fn tree_ticks(root: u32) -> BTreeMap<u32, u64> {
    let mut all: Vec<(u32, u32, u64)> = Vec::new();
    if let Ok(dir) = std::fs::read_dir("/proc") {
        for e in dir.flatten() {
            if let Some(pid) = e.file_name().to_str().and_then(|n| n.parse::<u32>().ok())
                && let Some((ppid, t)) = proc_stat(pid)
            {
                all.push((pid, ppid, t));
            }
        }
    }
    let mut out = BTreeMap::new();
    let mut frontier = vec![root];
    while let Some(p) = frontier.pop() {
        for &(pid, ppid, t) in &all {
            if (pid == p && !out.contains_key(&pid)) || (ppid == p && pid != p) {
                if pid != p {
                    frontier.push(pid);
                }
                out.insert(pid, t);
            }
        }
    }
    out
}

/// Ticks spent in a tree between two snapshots (a process that appeared
/// in between counts whole; one that ended is missed).
fn tree_delta(before: &BTreeMap<u32, u64>, after: &BTreeMap<u32, u64>) -> u64 {
    after
        .iter()
        .map(|(pid, t)| t.saturating_sub(before.get(pid).copied().unwrap_or(0)))
        .sum()
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

/// The newest state document's `server` figures.
fn server_figures(addr: SocketAddr, token: Option<&str>) -> anyhow::Result<Value> {
    let auth = token.map(|t| format!("Bearer {t}"));
    let headers: Vec<(&str, &str)> = auth
        .as_deref()
        .map(|a| vec![("Authorization", a)])
        .unwrap_or_default();
    let r = dex_tests::web::http(addr, "GET", "/api/state", None, &headers)
        .with_context(|| format!("GET http://{addr}/api/state"))?;
    if r.status != 200 {
        bail!(
            "GET http://{addr}/api/state: HTTP {} {}",
            r.status,
            r.body.trim()
        );
    }
    let v: Value = serde_json::from_str(&r.body).context("/api/state: not JSON")?;
    Ok(v["server"].clone())
}

/// One process's heartbeat figures at an instant.
#[derive(Debug, Clone, Copy)]
struct Beat {
    pid: u32,
    faults: u64,
    loop_count: u64,
    time_ns: u64,
}

/// A stream's first and last (time ns, counter) and samples received.
#[derive(Debug, Default, Clone, Copy)]
struct Stream {
    first: Option<(u64, u64)>,
    last: Option<(u64, u64)>,
    received: u64,
}

impl Stream {
    fn take(&mut self, t_ns: u64, counter: u64) {
        if self.last.is_some_and(|(t, _)| t == t_ns) {
            return;
        }
        self.first.get_or_insert((t_ns, counter));
        self.last = Some((t_ns, counter));
        self.received += 1;
    }

    /// Counter steps per second of the samples' own time.
    fn rate(&self) -> Option<f64> {
        let ((t0, c0), (t1, c1)) = (self.first?, self.last?);
        (t1 > t0).then(|| (c1.saturating_sub(c0)) as f64 / ((t1 - t0) as f64 / 1e9))
    }
}

/// What one phase measured.
#[derive(Debug)]
struct Phase {
    seconds: f64,
    load_before: String,
    load_after: String,
    /// Per process: pid, CPU %, loop rate Hz, faults during the phase.
    processes: BTreeMap<String, (u32, f64, Option<f64>, u64)>,
    hand: Stream,
    tactile: Stream,
    arm: Stream,
    overruns: u64,
    tactile_dropped: u64,
    /// The server's documents sent and coalesced during the phase, and its clients.
    documents: Option<(u64, u64, u64)>,
    /// CPU % of each browser's process tree.
    browsers: Vec<f64>,
}

fn beats(board: &mut HealthBoard, listen: Duration) -> BTreeMap<String, Beat> {
    let end = Instant::now() + listen;
    while Instant::now() < end {
        board.poll();
        std::thread::sleep(Duration::from_millis(20));
    }
    board
        .all()
        .map(|h| {
            (
                h.process.as_str().to_string(),
                Beat {
                    pid: h.pid,
                    faults: h.faults,
                    loop_count: h.loop_count,
                    time_ns: h.time_ns,
                },
            )
        })
        .collect()
}

/// Measures one phase of `seconds` on the set of `ipc`, with the browsers
/// of pids `browsers` running.
fn measure(
    ipc: &Ipc,
    seconds: f64,
    web: SocketAddr,
    token: Option<&str>,
    browsers: &[u32],
) -> anyhow::Result<Phase> {
    let mut board = HealthBoard::new(ipc)?;
    let hand_sub = ipc.subscriber::<HandState>(&services::HAND_STATE)?;
    let scan_sub = ipc.subscriber::<TactileScan>(&services::TACTILE_SCAN)?;
    let arm_sub = ipc.subscriber::<ArmState>(&services::ARM_STATE)?;
    let before = beats(&mut board, Duration::from_millis(500));
    if before.is_empty() {
        bail!("no process publishes heartbeats on this prefix: is the set up (DEX_PREFIX)?");
    }
    let load_before = load_average();
    let docs_before = server_figures(web, token)?;
    let cpu_before: BTreeMap<String, u64> = before
        .iter()
        .filter_map(|(n, b)| proc_stat(b.pid).map(|(_, t)| (n.clone(), t)))
        .collect();
    let trees_before: Vec<BTreeMap<u32, u64>> = browsers.iter().map(|&p| tree_ticks(p)).collect();
    let start = Instant::now();
    let (mut hand, mut tactile, mut arm) =
        (Stream::default(), Stream::default(), Stream::default());
    let (mut overruns, mut dropped) = (None::<(u64, u64)>, None::<(u64, u64)>);
    let span = Duration::from_secs_f64(seconds);
    while start.elapsed() < span {
        while let Ok(Some(s)) = hand_sub.receive() {
            hand.take(s.time_ns, s.cycle);
            let o = s.timing.overruns;
            overruns = Some(overruns.map_or((o, o), |(a, _)| (a, o)));
        }
        while let Ok(Some(s)) = scan_sub.receive() {
            tactile.take(s.publish_ns, u64::from(s.seq));
            let d = u64::from(s.frames_dropped);
            dropped = Some(dropped.map_or((d, d), |(a, _)| (a, d)));
        }
        while let Ok(Some(s)) = arm_sub.receive() {
            let n = arm.received + 1;
            arm.take(s.time_ns, n);
        }
        board.poll();
        std::thread::sleep(Duration::from_millis(2));
    }
    let elapsed = start.elapsed().as_secs_f64();
    let ticks = clock_ticks();
    let cpu_after: BTreeMap<String, u64> = before
        .iter()
        .filter_map(|(n, b)| proc_stat(b.pid).map(|(_, t)| (n.clone(), t)))
        .collect();
    let browsers_cpu: Vec<f64> = browsers
        .iter()
        .zip(&trees_before)
        .map(|(&p, b)| tree_delta(b, &tree_ticks(p)) as f64 / ticks / elapsed * 100.0)
        .collect();
    let after = beats(&mut board, Duration::from_millis(200));
    let docs_after = server_figures(web, token)?;
    let load_after = load_average();
    let mut processes = BTreeMap::new();
    for (name, b) in &before {
        let cpu = match (cpu_before.get(name), cpu_after.get(name)) {
            (Some(x), Some(y)) => y.saturating_sub(*x) as f64 / ticks / elapsed * 100.0,
            _ => f64::NAN,
        };
        let a = after.get(name);
        let rate = a
            .filter(|a| a.pid == b.pid && a.time_ns > b.time_ns)
            .and_then(|a| {
                (a.loop_count > b.loop_count).then(|| {
                    (a.loop_count - b.loop_count) as f64 / ((a.time_ns - b.time_ns) as f64 / 1e9)
                })
            });
        let faults = a.map_or(0, |a| a.faults.saturating_sub(b.faults));
        if a.is_some_and(|a| a.pid != b.pid) {
            eprintln!(
                "console_cpu: {name} restarted during the phase (pid {} → {})",
                b.pid,
                a.map_or(0, |a| a.pid)
            );
        }
        processes.insert(name.clone(), (b.pid, cpu, rate, faults));
    }
    let g = |v: &Value, k: &str| v[k].as_u64().unwrap_or(0);
    let documents = Some((
        g(&docs_after, "sent").saturating_sub(g(&docs_before, "sent")),
        g(&docs_after, "coalesced").saturating_sub(g(&docs_before, "coalesced")),
        g(&docs_after, "clients"),
    ));
    Ok(Phase {
        seconds: elapsed,
        load_before,
        load_after,
        processes,
        hand,
        tactile,
        arm,
        overruns: overruns.map_or(0, |(a, b)| b.saturating_sub(a)),
        tactile_dropped: dropped.map_or(0, |(a, b)| b.saturating_sub(a)),
        documents,
        browsers: browsers_cpu,
    })
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("-".into(), |v| format!("{v:.digits$}"))
}

fn report(quiet: &Phase, loaded: &Phase, n: usize) -> String {
    use std::fmt::Write as _;
    let mut o = String::new();
    let _ = writeln!(
        o,
        "{:<14} {:>8} {:>14} {:>14} {:>12} {:>12} {:>8} {:>8}",
        "process",
        "pid",
        "CPU % none",
        format!("CPU % {n} br."),
        "rate none",
        format!("rate {n} br."),
        "faults",
        "faults"
    );
    let (mut sum_q, mut sum_l) = (0.0, 0.0);
    for (name, (pid, cpu, rate, faults)) in &quiet.processes {
        let l = loaded.processes.get(name);
        let lc = l.map_or(f64::NAN, |l| l.1);
        sum_q += if cpu.is_finite() { *cpu } else { 0.0 };
        sum_l += if lc.is_finite() { lc } else { 0.0 };
        let _ = writeln!(
            o,
            "{:<14} {:>8} {:>14.1} {:>14.1} {:>12} {:>12} {:>8} {:>8}",
            name,
            pid,
            cpu,
            lc,
            opt(*rate, 1),
            opt(l.and_then(|l| l.2), 1),
            faults,
            l.map_or("-".into(), |l| l.3.to_string())
        );
    }
    let _ = writeln!(
        o,
        "{:<14} {:>8} {:>14.1} {:>14.1}",
        "the set", "", sum_q, sum_l
    );
    let _ = writeln!(
        o,
        "{:<14} {:>8} {:>14} {:>14.1}   ({})",
        "browsers",
        "",
        "-",
        loaded.browsers.iter().sum::<f64>(),
        loaded
            .browsers
            .iter()
            .map(|c| format!("{c:.1}"))
            .collect::<Vec<_>>()
            .join(" + ")
    );
    let _ = writeln!(o);
    let _ = writeln!(
        o,
        "{:<34} {:>14} {:>14}",
        "stream (own time stamps)",
        "none",
        format!("{n} browsers")
    );
    for (label, a, b) in [
        ("hand/state Hz (cycle)", quiet.hand, loaded.hand),
        ("tactile/scan Hz (seq)", quiet.tactile, loaded.tactile),
        ("arm/state Hz (samples)", quiet.arm, loaded.arm),
    ] {
        let _ = writeln!(
            o,
            "{:<34} {:>14} {:>14}",
            label,
            opt(a.rate(), 1),
            opt(b.rate(), 1)
        );
    }
    let _ = writeln!(
        o,
        "{:<34} {:>14} {:>14}",
        "servo overruns", quiet.overruns, loaded.overruns
    );
    let _ = writeln!(
        o,
        "{:<34} {:>14} {:>14}",
        "tactile frames dropped", quiet.tactile_dropped, loaded.tactile_dropped
    );
    let docs = |p: &Phase| {
        p.documents.map_or("-".into(), |(s, c, _)| {
            format!("{:.1}/s, {c}", s as f64 / p.seconds)
        })
    };
    let _ = writeln!(
        o,
        "{:<34} {:>14} {:>14}",
        "web documents sent, coalesced",
        docs(quiet),
        docs(loaded)
    );
    let _ = writeln!(
        o,
        "{:<34} {:>14} {:>14}",
        "web clients",
        quiet.documents.map_or("-".into(), |d| d.2.to_string()),
        loaded.documents.map_or("-".into(), |d| d.2.to_string())
    );
    let _ = writeln!(
        o,
        "{:<34} {:>14.1} {:>14.1}",
        "seconds measured", quiet.seconds, loaded.seconds
    );
    let _ = writeln!(
        o,
        "{:<34} {:>14} {:>14}",
        "load average before", quiet.load_before, loaded.load_before
    );
    let _ = writeln!(
        o,
        "{:<34} {:>14} {:>14}",
        "load average after", quiet.load_after, loaded.load_after
    );
    o
}

fn phase_json(p: &Phase) -> Value {
    json!({
        "seconds": p.seconds,
        "load_average_before": p.load_before,
        "load_average_after": p.load_after,
        "processes": p.processes.iter().map(|(n, (pid, cpu, rate, faults))| json!({
            "process": n, "pid": pid, "cpu_percent": cpu, "loop_rate_hz": rate, "faults": faults,
        })).collect::<Vec<_>>(),
        "hand_state_hz": p.hand.rate(),
        "tactile_scan_hz": p.tactile.rate(),
        "arm_state_hz": p.arm.rate(),
        "servo_overruns": p.overruns,
        "tactile_frames_dropped": p.tactile_dropped,
        "web_documents_sent": p.documents.map(|d| d.0),
        "web_documents_coalesced": p.documents.map(|d| d.1),
        "web_clients": p.documents.map(|d| d.2),
        "browsers_cpu_percent": p.browsers,
    })
}

fn run() -> anyhow::Result<()> {
    let args = parse_args()?;
    let web = server_addr(&args.url)?;
    let prefix = dex_runtime::ipc::prefix_from_env();
    if cdp::chromium().is_none() {
        eprintln!(
            "console_cpu: Chromium is not installed (apt-get install chromium): the phase with browsers cannot run, so nothing is measured"
        );
        std::process::exit(2);
    }
    let token = args.token.as_deref();
    server_figures(web, token).with_context(|| format!("the web server of {}", args.url))?;
    let ipc = Ipc::open("console_cpu", &prefix)?;
    println!(
        "console_cpu: prefix {prefix:?}, {} s per phase, console {}",
        args.seconds, args.url
    );
    println!("phase 1: no browser");
    let quiet = measure(&ipc, args.seconds, web, token, &[])?;
    println!(
        "phase 2: {} headless Chromium showing the console",
        args.browsers
    );
    let page_url = match token {
        Some(t) => format!("{}?token={t}", args.url),
        None => args.url.clone(),
    };
    let mut browsers = Vec::new();
    for i in 0..args.browsers {
        let mut b = Browser::launch().map_err(|e| anyhow::anyhow!("browser {}: {e}", i + 1))?;
        let page = b
            .open(&page_url, 1280, 900, false)
            .map_err(|e| anyhow::anyhow!("browser {}: {e}", i + 1))?;
        if !b.wait_for(
            &page,
            "document.getElementById('conn').textContent === 'connected'",
            Duration::from_secs(20),
        ) {
            bail!("browser {}: the console did not connect within 20 s", i + 1);
        }
        browsers.push((b, page));
    }
    // Let the pages' start (first layout, the first documents) pass.
    std::thread::sleep(Duration::from_secs(3));
    let pids: Vec<u32> = browsers.iter().map(|(b, _)| b.pid()).collect();
    let loaded = measure(&ipc, args.seconds, web, token, &pids)?;
    // Still showing it at the end?
    for (i, (b, page)) in browsers.iter_mut().enumerate() {
        let ok = b
            .eval(page, "document.getElementById('conn').textContent")
            .is_ok_and(|v| v == json!("connected"));
        if !ok {
            eprintln!(
                "console_cpu: browser {} was no longer connected at the end",
                i + 1
            );
        }
    }
    drop(browsers);
    println!();
    print!("{}", report(&quiet, &loaded, args.browsers));
    if let Some(path) = &args.json {
        let doc = json!({
            "prefix": prefix,
            "url": args.url,
            "browsers": args.browsers,
            "none": phase_json(&quiet),
            "with_browsers": phase_json(&loaded),
        });
        std::fs::write(path, serde_json::to_string_pretty(&doc)?)
            .with_context(|| format!("--json {}", path.display()))?;
        println!("written to {}", path.display());
    }
    Ok(())
}

fn main() {
    if let Err(e) = run() {
        eprintln!("console_cpu: {e:#}");
        std::process::exit(1);
    }
}
