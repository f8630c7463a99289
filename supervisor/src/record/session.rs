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
//! A write error (a full disk) stops the recording at once: the writer
//! takes nothing more, the file is ended after its last complete chunk (see
//! [`super::reserve`]: the space for that ending is kept reserved), so any
//! MCAP reader opens it, and the summary counts the messages in the file
//! and those lost (received, not in the file). Chunks are closed every
//! [`CHUNK_PERIOD`] or [`CHUNK_BYTES`], which bounds what an error loses.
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
use super::reserve::{Ending, ReservedFile};

/// How often the drain thread empties the subscribers.
pub const DRAIN_PERIOD: Duration = Duration::from_millis(2);
/// How long the writer holds messages to write them in time order.
pub const REORDER_WINDOW: Duration = Duration::from_millis(250);
/// Batches (one per drain) the queue to the writer holds: 8 s of drains.
const QUEUE_BATCHES: usize = 4096;
/// A chunk is closed (and the file complete up to it) at least this often...
pub const CHUNK_PERIOD: Duration = Duration::from_secs(1);
/// ... and once it holds this many bytes of messages.
pub const CHUNK_BYTES: usize = 512 * 1024;

/// The MCAP writer of a recording.
type McapWriter = mcap::Writer<BufWriter<ReservedFile>>;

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
    /// Messages the writer received that are not in the file (a write
    /// error stopped it: those after the last complete chunk).
    pub lost: u64,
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

    /// Messages lost to a write error.
    pub fn lost(&self) -> u64 {
        self.channels.iter().map(|c| c.lost).sum()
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
            s.push_str(&format!(
                "  writing stopped at the first error: {e}; {} messages written, {} lost (the file ends after its last complete chunk)\n",
                self.written(),
                self.lost()
            ));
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
    /// Set by the writing thread when a write failed: nothing more is written.
    failed: Arc<AtomicBool>,
}

/// What the writing thread reports.
#[derive(Debug, Default)]
struct WriterEnd {
    written: Vec<u64>,
    lost: Vec<u64>,
    late: u64,
    error: Option<String>,
}

/// Creates `path` (refusing a path that cannot be written, before anything
/// subscribes) and its MCAP writer with one schema and channel per spec.
fn create_file(
    path: &Path,
    specs: &[ChannelSpec],
) -> anyhow::Result<(McapWriter, Ending, Vec<u16>)> {
    let cannot = || format!("cannot write the recording {}", path.display());
    let file = File::create(path).with_context(cannot)?;
    let (file, ending) = ReservedFile::new(file).with_context(cannot)?;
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
    // The first complete point: header, schemas and channels.
    w.flush().with_context(cannot)?;
    Ok((w, ending, ids))
}

impl Session {
    /// Starts recording `specs` of the set of `prefix` into `path`. Fails
    /// (having written nothing but an empty file) when the file cannot be
    /// created or a subscriber cannot be opened.
    pub fn start(prefix: &str, specs: Vec<ChannelSpec>, path: &Path) -> anyhow::Result<Self> {
        anyhow::ensure!(!specs.is_empty(), "no services to record");
        let (writer, ending, ids) = create_file(path, &specs)?;
        if !ending.reserving() {
            eprintln!(
                "dexctl record: {}: the file system reserves no space (no fallocate): on a full disk the file may be left without its end",
                path.display()
            );
        }
        let (tx, rx) = std::sync::mpsc::sync_channel::<Batch>(QUEUE_BATCHES);
        let stop = Arc::new(AtomicBool::new(false));
        let failed = Arc::new(AtomicBool::new(false));
        let writer = {
            let failed = Arc::clone(&failed);
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("record-write".into())
                .spawn(move || {
                    let mut f = FileWriter::new(writer, ending, &ids);
                    f.run(&rx, || {
                        failed.store(true, Ordering::Relaxed);
                        stop.store(true, Ordering::Relaxed);
                    })
                })?
        };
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
            failed,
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

    /// Whether a write failed: the recording has stopped (call
    /// [`Session::stop`] for the figures).
    pub fn failed(&self) -> bool {
        self.failed.load(Ordering::Relaxed)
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
                    lost: end.lost.get(i).copied().unwrap_or(0),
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

/// The writing thread's side: the MCAP writer, where the file is complete,
/// and the per-channel counts.
struct FileWriter<'a> {
    w: Option<McapWriter>,
    ending: Ending,
    ids: &'a [u16],
    end: WriterEnd,
    /// Messages written since the last complete chunk, per channel.
    pending: Vec<u64>,
    pending_bytes: usize,
    /// The file is complete up to here (the end of the last closed chunk).
    boundary: u64,
    chunk_started: Instant,
    seq: Vec<u32>,
    last_written: u64,
}

impl<'a> FileWriter<'a> {
    fn new(w: McapWriter, ending: Ending, ids: &'a [u16]) -> Self {
        let boundary = ending.written();
        Self {
            w: Some(w),
            ending,
            ids,
            end: WriterEnd {
                written: vec![0; ids.len()],
                lost: vec![0; ids.len()],
                ..WriterEnd::default()
            },
            pending: vec![0; ids.len()],
            pending_bytes: 0,
            boundary,
            chunk_started: Instant::now(),
            seq: vec![0; ids.len()],
            last_written: 0,
        }
    }

    /// Holds messages for the reorder window, writes them in time order,
    /// and finalizes the file when the drain thread hangs up. On the first
    /// write error it calls `on_error`, counts everything after as lost and
    /// ends the file at its last complete chunk.
    fn run(&mut self, rx: &Receiver<Batch>, on_error: impl FnOnce()) -> WriterEnd {
        let mut heap: BinaryHeap<Reverse<Held>> = BinaryHeap::new();
        let mut arrival = 0u64;
        let window = REORDER_WINDOW.as_nanos() as u64;
        let mut on_error = Some(on_error);
        while let Ok(batch) = rx.recv() {
            for m in batch.msgs {
                arrival += 1;
                heap.push(Reverse(Held(m, arrival)));
            }
            let until = batch.now_ns.saturating_sub(window);
            while heap.peek().is_some_and(|h| h.0.0.time_ns <= until) {
                if let Some(Reverse(Held(m, _))) = heap.pop() {
                    self.write(m);
                }
            }
            self.close_chunk_if_due();
            if self.end.error.is_some()
                && let Some(f) = on_error.take()
            {
                f();
            }
        }
        while let Some(Reverse(Held(m, _))) = heap.pop() {
            self.write(m);
        }
        self.finish();
        std::mem::take(&mut self.end)
    }

    fn write(&mut self, m: Msg) {
        if self.end.error.is_some() {
            self.end.lost[m.channel] += 1;
            return;
        }
        let Some(w) = self.w.as_mut() else { return };
        if m.time_ns < self.last_written {
            self.end.late += 1;
        }
        self.last_written = self.last_written.max(m.time_ns);
        let data = match m.payload.to_json() {
            Ok(d) => d,
            Err(e) => {
                self.end.lost[m.channel] += 1;
                self.fail(format!("encode a sample as JSON: {e}"));
                return;
            }
        };
        self.seq[m.channel] = self.seq[m.channel].wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: self.ids[m.channel],
            sequence: self.seq[m.channel],
            log_time: m.time_ns,
            publish_time: m.time_ns,
        };
        match w.write_to_known_channel(&header, &data) {
            Ok(()) => {
                self.pending[m.channel] += 1;
                self.pending_bytes += data.len();
            }
            Err(e) => {
                self.end.lost[m.channel] += 1;
                self.fail(format!("write: {}", root_cause(&e)));
            }
        }
    }

    /// Closes the chunk when it is old or big enough: what it holds is then
    /// in the file for good.
    fn close_chunk_if_due(&mut self) {
        if self.end.error.is_some()
            || (self.pending_bytes < CHUNK_BYTES && self.chunk_started.elapsed() < CHUNK_PERIOD)
        {
            return;
        }
        let Some(w) = self.w.as_mut() else { return };
        match w.flush() {
            Ok(()) => self.commit(),
            Err(e) => self.fail(format!("write: {}", root_cause(&e))),
        }
    }

    fn commit(&mut self) {
        self.boundary = self.ending.written();
        for (w, p) in self.end.written.iter_mut().zip(&mut self.pending) {
            *w += std::mem::take(p);
        }
        self.pending_bytes = 0;
        self.chunk_started = Instant::now();
    }

    /// The first error: what the open chunk held is lost.
    fn fail(&mut self, why: String) {
        for (l, p) in self.end.lost.iter_mut().zip(&mut self.pending) {
            *l += std::mem::take(p);
        }
        self.pending_bytes = 0;
        self.end.error = Some(why);
    }

    /// Finalizes the file (summary and footer); after an error, or when
    /// that fails, ends it at its last complete chunk instead.
    fn finish(&mut self) {
        let Some(mut w) = self.w.take() else { return };
        if self.end.error.is_none() {
            match w.finish() {
                Ok(_) => match w.into_inner().into_inner() {
                    Ok(_) => {
                        self.commit();
                        return;
                    }
                    Err(e) => self.fail(format!("finish the file: {}", e.error())),
                },
                Err(e) => self.fail(format!("finish the file: {}", root_cause(&e))),
            }
        } else {
            // Its own ending would go where the file is not complete.
            drop(w);
        }
        if let Err(e) = self.ending.end_at(self.boundary)
            && let Some(why) = &mut self.end.error
        {
            why.push_str(&format!(
                "; ending the file after its last complete chunk failed too ({e}): the file has no end"
            ));
        }
    }
}

/// What an error comes down to: its innermost source ("No space left on
/// device (os error 28)"), not the writer's general words around it.
fn root_cause(e: &(dyn std::error::Error + 'static)) -> String {
    let mut last: &dyn std::error::Error = e;
    while let Some(next) = last.source() {
        last = next;
    }
    last.to_string()
}
