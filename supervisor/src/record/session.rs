//! One recording: the MCAP file with a JSON-Schema channel per service, a
//! drain thread that empties every subscriber each [`DRAIN_PERIOD`] (well
//! inside the smallest buffer's time: `tactile/scan` queues 4 samples, 40 ms
//! at 100 Hz; `hand/state` 8, 32 ms at 250 Hz), and a writing thread that
//! encodes the samples as JSON and writes them in time order.
//!
//! Drops are counted two ways: a gap in a sample sequence (the types that
//! have one: `hand/state` cycles, `tactile/scan` scans less those
//! tactile_ctl itself lost, heartbeats per process, `teleop/state` cycles,
//! `dial/timeline` publishes) means the subscriber's buffer overflowed
//! before the drain came; a full queue to the writer (it fell behind) drops
//! the batch and counts it. Both are in the summary.
//!
//! Order: the drain stamps nothing; each message keeps its sample's own
//! time. Samples of different services arrive out of order by up to a
//! drain period and their publishers' stamping delays, so the writer holds
//! them for [`REORDER_WINDOW`] and writes them sorted; one that comes later
//! than that is written anyway (MCAP allows it) and counted as late.

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::Context;
use shm_layout::monotonic_ns;

use super::channels::{ChannelSpec, Msg, SourceCounts};

/// How often the drain thread empties the subscribers.
pub const DRAIN_PERIOD: Duration = Duration::from_millis(2);
/// How long the writer holds messages to write them in time order.
pub const REORDER_WINDOW: Duration = Duration::from_millis(250);
/// Batches (one per drain) the queue to the writer holds: 8 s of drains.
const QUEUE_BATCHES: usize = 4096;

/// A drain's samples, and when it drained.
struct Batch {
    now_ns: u64,
    msgs: Vec<Msg>,
}

/// The figures of one channel at the end.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ChannelSummary {
    /// The service.
    pub service: &'static str,
    /// Messages written to the file.
    pub written: u64,
    /// Samples missing from the sequence (see the module doc).
    pub gaps: u64,
    /// Samples dropped because the writer's queue was full.
    pub queue_drops: u64,
    /// Whether this channel's type lets gaps be seen.
    pub checks_gaps: bool,
}

/// What a recording did.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    /// The file.
    pub path: PathBuf,
    /// Per channel, in the file's order.
    pub channels: Vec<ChannelSummary>,
    /// Messages written later than the reorder window allowed.
    pub late: u64,
    /// The file's size, bytes.
    pub bytes: u64,
    /// How long it recorded.
    pub duration: Duration,
    /// The first write error, if writing stopped early.
    pub write_error: Option<String>,
}

impl Summary {
    /// Messages written.
    pub fn written(&self) -> u64 {
        self.channels.iter().map(|c| c.written).sum()
    }

    /// Samples dropped, either way.
    pub fn dropped(&self) -> u64 {
        self.channels.iter().map(|c| c.gaps + c.queue_drops).sum()
    }

    /// `recorded N samples of S services, D dropped` and a line per service.
    pub fn render(&self) -> String {
        let mut s = format!(
            "recorded {} samples of {} services, {} dropped, in {:.1} s to {} ({:.1} MB)\n",
            self.written(),
            self.channels.len(),
            self.dropped(),
            self.duration.as_secs_f64(),
            self.path.display(),
            self.bytes as f64 / 1e6
        );
        for c in &self.channels {
            let drops = if c.checks_gaps {
                format!("{} dropped", c.gaps + c.queue_drops)
            } else {
                format!(
                    "{} dropped (no sequence number: gaps not seen)",
                    c.queue_drops
                )
            };
            s.push_str(&format!(
                "  {:<16} {:>8} samples, {drops}\n",
                c.service, c.written
            ));
        }
        if self.late > 0 {
            s.push_str(&format!(
                "  {} samples arrived later than the {} ms reorder window (written out of order)\n",
                self.late,
                REORDER_WINDOW.as_millis()
            ));
        }
        if let Some(e) = &self.write_error {
            s.push_str(&format!("  writing stopped early: {e}\n"));
        }
        s
    }
}

/// A recording under way.
#[derive(Debug)]
pub struct Session {
    stop: Arc<AtomicBool>,
    drain: Option<JoinHandle<Vec<(SourceCounts, u64)>>>,
    writer: Option<JoinHandle<WriterEnd>>,
    specs: Vec<ChannelSpec>,
    path: PathBuf,
    started: Instant,
}

/// What the writing thread reports.
#[derive(Debug, Default)]
struct WriterEnd {
    written: Vec<u64>,
    late: u64,
    error: Option<String>,
}

/// Creates `path` (refusing a path that cannot be written, before anything
/// subscribes) and its MCAP writer with one schema and channel per spec.
fn create_file(
    path: &Path,
    specs: &[ChannelSpec],
) -> anyhow::Result<(mcap::Writer<BufWriter<File>>, Vec<u16>)> {
    let file = File::create(path)
        .with_context(|| format!("cannot write the recording {}", path.display()))?;
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .profile("")
        .library(concat!("dexctl ", env!("CARGO_PKG_VERSION")))
        .create(BufWriter::with_capacity(1 << 20, file))
        .with_context(|| format!("start the MCAP file {}", path.display()))?;
    let mut ids = Vec::new();
    for s in specs {
        let schema = serde_json::to_vec(&s.schema()).context("encode a JSON Schema")?;
        let schema_id = w
            .add_schema(s.schema_name(), "jsonschema", &schema)
            .with_context(|| format!("{}: add the schema of {}", path.display(), s.service.name))?;
        let id = w
            .add_channel(schema_id, s.service.name, "json", &Default::default())
            .with_context(|| format!("{}: add the channel {}", path.display(), s.service.name))?;
        ids.push(id);
    }
    Ok((w, ids))
}

impl Session {
    /// Starts recording `specs` of the set of `prefix` into `path`. Fails
    /// (having written nothing but an empty file) when the file cannot be
    /// created or a subscriber cannot be opened.
    pub fn start(prefix: &str, specs: Vec<ChannelSpec>, path: &Path) -> anyhow::Result<Self> {
        anyhow::ensure!(!specs.is_empty(), "no services to record");
        let (writer, ids) = create_file(path, &specs)?;
        let (tx, rx) = std::sync::mpsc::sync_channel::<Batch>(QUEUE_BATCHES);
        let stop = Arc::new(AtomicBool::new(false));
        let writer = std::thread::Builder::new()
            .name("record-write".into())
            .spawn(move || write_loop(writer, &ids, &rx))?;
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), String>>();
        let drain = {
            let stop = Arc::clone(&stop);
            let prefix = prefix.to_string();
            let specs = specs.clone();
            std::thread::Builder::new()
                .name("record-drain".into())
                .spawn(move || drain_loop(&prefix, &specs, &stop, &tx, &ready_tx))?
        };
        let session = Self {
            stop,
            drain: Some(drain),
            writer: Some(writer),
            specs,
            path: path.to_path_buf(),
            started: Instant::now(),
        };
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(session),
            Ok(Err(e)) => {
                drop(session);
                let _ = std::fs::remove_file(path);
                anyhow::bail!("{e}")
            }
            Err(_) => anyhow::bail!("the recorder's drain thread ended before it subscribed"),
        }
    }

    /// Stops draining, writes what is queued, finalizes the file (summary
    /// and footer) and returns the figures.
    pub fn stop(mut self) -> Summary {
        self.finish()
    }

    fn finish(&mut self) -> Summary {
        self.stop.store(true, Ordering::Relaxed);
        let counts = self
            .drain
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default();
        let end = self
            .writer
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_else(|| WriterEnd {
                error: Some("the writing thread panicked".into()),
                ..WriterEnd::default()
            });
        let channels = self
            .specs
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let (c, queue_drops) = counts.get(i).copied().unwrap_or_default();
                ChannelSummary {
                    service: s.service.name,
                    written: end.written.get(i).copied().unwrap_or(0),
                    gaps: c.gaps,
                    queue_drops,
                    checks_gaps: s.checks_gaps,
                }
            })
            .collect();
        Summary {
            path: self.path.clone(),
            channels,
            late: end.late,
            bytes: std::fs::metadata(&self.path).map_or(0, |m| m.len()),
            duration: self.started.elapsed(),
            write_error: end.error,
        }
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        if self.drain.is_some() || self.writer.is_some() {
            self.finish();
        }
    }
}

/// The drain thread: subscribes (reporting the outcome on `ready`), then
/// empties every subscriber each [`DRAIN_PERIOD`] until `stop`; returns per
/// channel its counts and the samples dropped for a full queue.
fn drain_loop(
    prefix: &str,
    specs: &[ChannelSpec],
    stop: &AtomicBool,
    tx: &SyncSender<Batch>,
    ready: &std::sync::mpsc::Sender<Result<(), String>>,
) -> Vec<(SourceCounts, u64)> {
    // Samples stamped before the recorder connected are iceoryx2's history
    // (each publisher's last few, delivered as its connection is made, so
    // some only after newer samples were written): they precede the
    // recording and are left out, which keeps every channel's times running
    // forward.
    let opened_ns = monotonic_ns();
    let opened = dex_runtime::ipc::Ipc::open("dexctl_record", prefix)
        .map_err(|e| e.to_string())
        .and_then(|ipc| {
            let sources = specs
                .iter()
                .enumerate()
                .map(|(i, s)| s.open(&ipc, i))
                .collect::<Result<Vec<_>, _>>()?;
            Ok((ipc, sources))
        });
    let (_ipc, mut sources) = match opened {
        Ok(o) => {
            let _ = ready.send(Ok(()));
            o
        }
        Err(e) => {
            let _ = ready.send(Err(e));
            return Vec::new();
        }
    };
    let mut queue_drops = vec![0u64; specs.len()];
    let mut next = Instant::now();
    let mut failed: Vec<bool> = vec![false; specs.len()];
    loop {
        let last = stop.load(Ordering::Relaxed);
        let now_ns = monotonic_ns();
        let mut msgs = Vec::new();
        for (i, s) in sources.iter_mut().enumerate() {
            if let Err(e) = s.drain(now_ns, &mut msgs)
                && !failed[i]
            {
                failed[i] = true;
                eprintln!("dexctl record: {e}; that service is no longer recorded");
            }
        }
        msgs.retain(|m| m.time_ns >= opened_ns);
        let batch = Batch { now_ns, msgs };
        let sent = if last {
            tx.send(batch).map_err(|e| e.0)
        } else {
            tx.try_send(batch).map_err(|e| match e {
                TrySendError::Full(b) | TrySendError::Disconnected(b) => b,
            })
        };
        if let Err(b) = sent {
            for m in &b.msgs {
                queue_drops[m.channel] += 1;
            }
        }
        if last {
            break;
        }
        next += DRAIN_PERIOD;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
    sources
        .iter()
        .map(|s| s.counts())
        .zip(queue_drops)
        .collect()
}

/// A message waiting in the reorder buffer, ordered by its time and then
/// by arrival (so one channel's samples keep their order).
struct Held(Msg, u64);

impl Held {
    fn key(&self) -> (u64, u64) {
        (self.0.time_ns, self.1)
    }
}
impl PartialEq for Held {
    fn eq(&self, o: &Self) -> bool {
        self.key() == o.key()
    }
}
impl Eq for Held {}
impl PartialOrd for Held {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Held {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.key().cmp(&o.key())
    }
}

/// The writing thread: holds messages for the reorder window, writes them
/// in time order, and finalizes the file when the drain thread hangs up.
fn write_loop(
    mut w: mcap::Writer<BufWriter<File>>,
    ids: &[u16],
    rx: &Receiver<Batch>,
) -> WriterEnd {
    let mut end = WriterEnd {
        written: vec![0; ids.len()],
        ..WriterEnd::default()
    };
    let mut heap: BinaryHeap<Reverse<Held>> = BinaryHeap::new();
    let mut arrival = 0u64;
    let mut last_written = 0u64;
    let mut seq = vec![0u32; ids.len()];
    let window = REORDER_WINDOW.as_nanos() as u64;
    let mut write = |m: Msg, end: &mut WriterEnd| {
        if end.error.is_some() {
            return;
        }
        if m.time_ns < last_written {
            end.late += 1;
        }
        last_written = last_written.max(m.time_ns);
        let data = match m.payload.to_json() {
            Ok(d) => d,
            Err(e) => {
                end.error = Some(format!("encode a sample as JSON: {e}"));
                return;
            }
        };
        seq[m.channel] = seq[m.channel].wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: ids[m.channel],
            sequence: seq[m.channel],
            log_time: m.time_ns,
            publish_time: m.time_ns,
        };
        match w.write_to_known_channel(&header, &data) {
            Ok(()) => end.written[m.channel] += 1,
            Err(e) => end.error = Some(format!("write: {e}")),
        }
    };
    while let Ok(batch) = rx.recv() {
        for m in batch.msgs {
            arrival += 1;
            heap.push(Reverse(Held(m, arrival)));
        }
        let until = batch.now_ns.saturating_sub(window);
        while heap.peek().is_some_and(|h| h.0.0.time_ns <= until) {
            if let Some(Reverse(Held(m, _))) = heap.pop() {
                write(m, &mut end);
            }
        }
    }
    while let Some(Reverse(Held(m, _))) = heap.pop() {
        write(m, &mut end);
    }
    if let Err(e) = w.finish()
        && end.error.is_none()
    {
        end.error = Some(format!("finish the file: {e}"));
    }
    end
}
