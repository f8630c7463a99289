//! The tactile_ctl process: one iteration per scan — decode, run the chain,
//! publish `tactile/scan`, notify contact onsets and offsets on
//! `tactile/contact` — plus the link's life cycle: open the device, tare
//! and start the board, notice silence (restart the board) and loss
//! (reopen the device), and report it all in the heartbeat.
//!
//! Losses are published, never hidden: a taxel value over 4095 makes its
//! frame bad (counted), scans missing from the board's sequence are counted
//! in `frames_dropped`, and while the link is down (device gone, or no scan
//! for [`LINK_DOWN_SCANS`] scan periods) `tactile/scan` says so at once
//! (`link_up == 0`, no contact, empty images; offsets notified for pads
//! that were in contact), repeated every [`DOWN_REPEAT`].
//!
//! [`Controller`] holds everything allocated once; the loop feeds it bytes
//! and it hands finished scans to a [`Sink`], so the same code runs against
//! iceoryx2 in the process and against a recorder in tests.

use std::time::{Duration, Instant};

use anyhow::Context as _;
use dex_runtime::ipc::{Ipc, IpcService};
use dex_runtime::runner::{Flow, Lifecycle, RunContext};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::EventId;
use shm_layout::health::ProcessState;
use shm_layout::tactile::{TactileScan, contact_event_id};
use shm_layout::{monotonic_ns, services};

use crate::Args;
use crate::calibration::Calibration;
use crate::chain::{Chain, ChainConfig, Change, empty_features};
use crate::link::{Link, SerialLink};
use crate::protocol::{BoardMsg, Decoder, Encoder, HostMsg, PADS, fault};

/// Where finished scans go.
pub trait Sink {
    /// Publishes a scan (`publish_ns` is set by the sink).
    fn publish(&mut self, scan: &mut TactileScan);
    /// Signals pad `finger`'s contact onset (`true`) or offset.
    fn contact(&mut self, finger: usize, onset: bool);
}

/// Where the controller is in bringing the board up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Tare and Start sent; waiting for the board's two acknowledgements.
    AwaitAck { statuses: u8, since: Instant },
    /// Averaging scans into the baseline.
    Taring,
    /// Publishing.
    Running,
}

/// Scan periods without a scan after which the link counts as down (but at
/// least [`LINK_DOWN_MIN`]).
pub const LINK_DOWN_SCANS: u32 = 5;
/// Shortest silence taken for a lost link.
pub const LINK_DOWN_MIN: Duration = Duration::from_millis(50);
/// How often the loss is republished while the link stays down.
pub const DOWN_REPEAT: Duration = Duration::from_millis(100);

/// Scans to average into the baseline at `rate_hz` (a tenth of a second,
/// 1 to 16 scans).
pub fn tare_scans(rate_hz: u16) -> u32 {
    u32::from(rate_hz / 10).clamp(1, 16)
}

/// The per-link state of tactile_ctl.
#[derive(Debug)]
pub struct Controller {
    rate_hz: u16,
    chain: Chain,
    decoder: Decoder<BoardMsg>,
    encoder: Encoder,
    scan: Box<TactileScan>,
    phase: Phase,
    /// When the last scan arrived (or the link was opened).
    last_scan: Option<Instant>,
    /// When Start was last re-sent to a silent board.
    last_restart: Option<Instant>,
    board_fault: u8,
    board_overruns: u32,
    scans: u64,
    /// Sequence number of the last scan (none since the link was opened).
    last_seq: Option<u32>,
    /// The decoder's drop count already in `lost`.
    dropped_seen: u64,
    /// Frames lost so far (see `TactileScan::frames_dropped`).
    lost: u64,
    /// When the loss was last published (`Some` while the link is down).
    down_since_publish: Option<Instant>,
}

impl Controller {
    /// A controller for a board at `rate_hz`.
    pub fn new(rate_hz: u16, config: ChainConfig, calibration: Calibration) -> Self {
        Self {
            rate_hz,
            chain: Chain::new(config, calibration),
            decoder: Decoder::new(),
            encoder: Encoder::new(),
            scan: Box::new(TactileScan {
                seq: 0,
                frames_dropped: 0,
                board_time_us: 0,
                host_rx_ns: 0,
                publish_ns: 0,
                pads: [empty_features(); PADS],
                link_up: 1,
                _pad2: [0; 7],
            }),
            phase: Phase::Running,
            last_scan: None,
            last_restart: None,
            board_fault: fault::NONE,
            board_overruns: 0,
            scans: 0,
            last_seq: None,
            dropped_seen: 0,
            lost: 0,
            down_since_publish: None,
        }
    }

    /// Starts a (re)opened link: forgets a partial frame, asks the board to
    /// tare and to start, and reports every pad that was in contact as
    /// released (a reopened board is re-tared, so a held contact vanishes).
    pub fn on_open(
        &mut self,
        link: &mut dyn Link,
        sink: &mut dyn Sink,
        now: Instant,
    ) -> std::io::Result<()> {
        self.decoder.reset();
        for (f, on) in self.chain.release_all().into_iter().enumerate() {
            if on {
                sink.contact(f, false);
            }
        }
        self.last_seq = None;
        self.send(link, HostMsg::Tare)?;
        self.send(
            link,
            HostMsg::Start {
                rate_hz: self.rate_hz,
            },
        )?;
        self.phase = Phase::AwaitAck {
            statuses: 0,
            since: now,
        };
        self.last_scan = Some(now);
        self.last_restart = None;
        Ok(())
    }

    fn send(&mut self, link: &mut dyn Link, msg: HostMsg) -> std::io::Result<()> {
        let frame = self
            .encoder
            .encode(&msg)
            .map_err(|e| std::io::Error::other(e.to_string()))?;
        link.write_all(frame)
    }

    /// Feeds bytes that arrived at `rx_ns` (host monotonic ns); every
    /// complete scan is processed and handed to `sink`.
    pub fn on_bytes(&mut self, mut bytes: &[u8], rx_ns: u64, now: Instant, sink: &mut dyn Sink) {
        while let Some(msg) = self.decoder.next(&mut bytes) {
            match msg {
                BoardMsg::Status {
                    overruns, fault, ..
                } => {
                    self.board_fault = fault;
                    self.board_overruns = overruns;
                    if let Phase::AwaitAck { statuses, since } = self.phase {
                        // Tare is acknowledged before Start; two statuses
                        // after sending both mean every later scan is tared.
                        self.phase = if statuses >= 1 {
                            self.begin_tare()
                        } else {
                            Phase::AwaitAck {
                                statuses: statuses + 1,
                                since,
                            }
                        };
                    }
                }
                BoardMsg::Scan {
                    seq,
                    board_time_us,
                    pads,
                } => {
                    self.last_scan = Some(now);
                    self.on_scan(seq, board_time_us, &pads, rx_ns, sink);
                }
            }
        }
    }

    fn begin_tare(&mut self) -> Phase {
        self.chain.begin_tare(tare_scans(self.rate_hz));
        Phase::Taring
    }

    fn on_scan(
        &mut self,
        seq: u32,
        board_time_us: u64,
        pads: &crate::protocol::RawPads,
        rx_ns: u64,
        sink: &mut dyn Sink,
    ) {
        if matches!(self.phase, Phase::AwaitAck { .. }) {
            return; // possibly untared
        }
        let mut changes = [None; PADS];
        let processed = self.chain.process(pads, &mut self.scan.pads, &mut changes);
        if !self.chain.taring() {
            self.phase = Phase::Running;
        }
        if !processed {
            return;
        }
        self.scans += 1;
        self.count_losses(seq);
        self.down_since_publish = None;
        self.scan.link_up = 1;
        self.scan.seq = seq;
        self.scan.board_time_us = board_time_us;
        self.scan.host_rx_ns = rx_ns;
        self.scan.frames_dropped = u32::try_from(self.lost).unwrap_or(u32::MAX);
        sink.publish(&mut self.scan);
        for (f, c) in changes.iter().enumerate() {
            match c {
                Some(Change::Onset) => sink.contact(f, true),
                Some(Change::Offset) => sink.contact(f, false),
                None => {}
            }
        }
    }

    /// Adds the frames lost since the last scan: the larger of the scans
    /// missing from the sequence and the frames the decoder dropped (each
    /// damaged scan is both; a damaged status only the second). A jump
    /// backwards or by half the sequence space is a board reset, not a loss.
    fn count_losses(&mut self, seq: u32) {
        let dropped = self.decoder.stats().dropped();
        let damaged = dropped.saturating_sub(self.dropped_seen);
        let gap = match self.last_seq {
            Some(last) => {
                let gap = seq.wrapping_sub(last).wrapping_sub(1);
                if gap < u32::MAX / 2 {
                    u64::from(gap)
                } else {
                    0
                }
            }
            None => 0,
        };
        self.lost += gap.max(damaged);
        self.dropped_seen = dropped;
        self.last_seq = Some(seq);
    }

    /// Publishes the loss of the link at once (and again every
    /// [`DOWN_REPEAT`] while it lasts): no contact, empty images,
    /// `link_up == 0`; offsets for pads that were in contact. Only once a
    /// scan was published (before that nobody was told of a link).
    pub fn on_link_down(&mut self, sink: &mut dyn Sink, now: Instant) {
        // Nothing was published yet, so nothing can be stale.
        if self.scans == 0 {
            return;
        }
        if self
            .down_since_publish
            .is_some_and(|t| now.duration_since(t) < DOWN_REPEAT)
        {
            return;
        }
        for (f, on) in self.chain.release_all().into_iter().enumerate() {
            if on {
                sink.contact(f, false);
            }
        }
        self.down_since_publish = Some(now);
        self.scan.link_up = 0;
        self.scan.pads = [empty_features(); PADS];
        self.scan.host_rx_ns = monotonic_ns();
        self.scan.frames_dropped = u32::try_from(self.lost).unwrap_or(u32::MAX);
        sink.publish(&mut self.scan);
    }

    /// Whether the board has sent no scan for long enough to take the link
    /// for lost (only once it has sent scans or been opened).
    pub fn link_silent(&self, now: Instant) -> bool {
        let period = Duration::from_secs_f64(1.0 / f64::from(self.rate_hz.max(1)));
        let limit = (period * LINK_DOWN_SCANS).max(LINK_DOWN_MIN);
        self.running()
            && self
                .last_scan
                .is_some_and(|t| now.duration_since(t) > limit)
    }

    /// Time-driven work: an acknowledgement that never came (start the
    /// baseline anyway), a board that sent no scan for a second (send Start
    /// again, once a second). Returns whether the board is silent.
    pub fn on_tick(&mut self, link: &mut dyn Link, now: Instant) -> std::io::Result<bool> {
        if let Phase::AwaitAck { since, .. } = self.phase
            && now.duration_since(since) > Duration::from_secs(1)
        {
            self.phase = self.begin_tare();
        }
        let second = Duration::from_secs(1);
        let silent = self
            .last_scan
            .is_some_and(|t| now.duration_since(t) > second);
        if silent
            && self
                .last_restart
                .is_none_or(|t| now.duration_since(t) > second)
        {
            self.last_restart = Some(now);
            self.send(
                link,
                HostMsg::Start {
                    rate_hz: self.rate_hz,
                },
            )?;
        }
        Ok(silent)
    }

    /// Whether scans are being published.
    pub fn running(&self) -> bool {
        self.phase == Phase::Running
    }

    /// Scans published.
    pub fn scans(&self) -> u64 {
        self.scans
    }

    /// The decoder's counters.
    pub fn link_stats(&self) -> &crate::protocol::DecoderStats {
        self.decoder.stats()
    }

    /// The board's last reported fault and overrun count.
    pub fn board_health(&self) -> (u8, u32) {
        (self.board_fault, self.board_overruns)
    }
}

/// The iceoryx2 side: `tactile/scan` and `tactile/contact`.
#[derive(Debug)]
struct IpcSink {
    publisher: Publisher<IpcService, TactileScan, ()>,
    notifier: Notifier<IpcService>,
    failures: u64,
}

impl Sink for IpcSink {
    fn publish(&mut self, scan: &mut TactileScan) {
        let Ok(sample) = self.publisher.loan_uninit() else {
            self.failures += 1;
            return;
        };
        scan.publish_ns = monotonic_ns();
        if sample.write_payload(*scan).send().is_err() {
            self.failures += 1;
        }
    }

    fn contact(&mut self, finger: usize, onset: bool) {
        let id = EventId::new(contact_event_id(finger, onset));
        if self.notifier.notify_with_custom_event_id(id).is_err() {
            self.failures += 1;
        }
    }
}

/// Runs tactile_ctl until SIGINT/SIGTERM.
pub fn run(args: Args) -> anyhow::Result<()> {
    let prefix = args.prefix.clone();
    dex_runtime::runner::run::<TactileProcess>(&prefix, args)
}

/// The tactile_ctl process, as the runner drives it: the link's life cycle
/// around the [`Controller`].
#[derive(Debug)]
pub struct TactileProcess {
    port: std::path::PathBuf,
    sink: IpcSink,
    ctl: Controller,
    link: Option<SerialLink>,
    next_open: Instant,
    buf: Box<[u8; 4096]>,
    fault_text: String,
}

/// How long a failed open waits before the device is opened again.
const REOPEN: Duration = Duration::from_millis(200);

impl Lifecycle for TactileProcess {
    type Config = Args;
    type Error = anyhow::Error;
    const NAME: &'static str = "tactile_ctl";

    fn start(args: Args, ipc: &Ipc, _cx: &mut RunContext) -> anyhow::Result<Self> {
        let calibration = match &args.calibration {
            Some(path) => Calibration::from_file(path)?,
            None => Calibration::unity(),
        };
        let config = ChainConfig {
            filter: args.filter,
            threshold: args.threshold,
            ..ChainConfig::default()
        };
        let sink = IpcSink {
            publisher: ipc
                .publisher::<TactileScan>(&services::TACTILE_SCAN)
                .context("tactile_ctl: shared memory")?,
            notifier: ipc
                .notifier(&services::TACTILE_CONTACT)
                .context("tactile_ctl: shared memory")?,
            failures: 0,
        };
        Ok(Self {
            port: args.port,
            sink,
            ctl: Controller::new(args.rate, config, calibration),
            link: None,
            next_open: Instant::now(),
            buf: Box::new([0u8; 4096]),
            fault_text: String::with_capacity(256),
        })
    }

    fn step(&mut self, now: Instant, cx: &mut RunContext) -> anyhow::Result<Flow> {
        self.fault_text.clear();
        let mut state = match self.link {
            None => self.step_link_down(now),
            Some(_) => self.step_link_up(),
        };
        if self.link.is_some() && !self.ctl.running() {
            state = ProcessState::Starting;
        }
        let (board_fault, overruns) = self.ctl.board_health();
        if board_fault != fault::NONE && state == ProcessState::Healthy {
            state = ProcessState::Degraded;
            self.fault_text.push_str(match board_fault {
                fault::RATE_CLAMPED => "tactile board: rate out of range, clamped",
                fault::OVERRUN => "tactile board: scan overruns",
                _ => "tactile board: fault",
            });
        }
        cx.report(state, &self.fault_text);
        let faults = self.ctl.link_stats().dropped() + u64::from(overruns) + self.sink.failures;
        cx.figures(self.ctl.scans(), faults);
        Ok(Flow::Continue)
    }

    fn stop(self, _cx: &mut RunContext) -> anyhow::Result<()> {
        let Self { mut ctl, link, .. } = self;
        if let Some(mut l) = link {
            // Leave the board quiet; it may not be there any more, and then
            // the failure is only worth a note (the process is stopping).
            if let Err(e) = ctl.send(&mut l, HostMsg::Stop) {
                eprintln!("tactile_ctl: note: could not tell the board to stop: {e}");
            }
        }
        Ok(())
    }
}

impl TactileProcess {
    /// No device: publishes the loss, opens the device when it is time
    /// (else sleeps towards it).
    fn step_link_down(&mut self, now: Instant) -> ProcessState {
        self.ctl.on_link_down(&mut self.sink, now);
        if now >= self.next_open {
            self.next_open = now + REOPEN;
            match SerialLink::open(&self.port) {
                Ok(mut l) => match self.ctl.on_open(&mut l, &mut self.sink, now) {
                    Ok(()) => self.link = Some(l),
                    Err(e) => self.fault_text.push_str(&format!("tactile link: {e}")),
                },
                Err(e) => self.fault_text.push_str(&e.to_string()),
            }
        } else {
            std::thread::sleep((self.next_open - now).min(DOWN_REPEAT));
        }
        if self.link.is_none() && self.fault_text.is_empty() {
            self.fault_text
                .push_str("tactile link: waiting for the serial device");
        }
        ProcessState::Degraded
    }

    /// A device: reads what came (20 ms at most), feeds it to the
    /// controller, notices silence and loss.
    fn step_link_up(&mut self) -> ProcessState {
        let Some(l) = self.link.as_mut() else {
            return ProcessState::Degraded;
        };
        match l.read(&mut self.buf[..], Duration::from_millis(20)) {
            Ok(n) => {
                let rx_ns = monotonic_ns();
                self.ctl
                    .on_bytes(&self.buf[..n], rx_ns, Instant::now(), &mut self.sink);
                if self.ctl.link_silent(Instant::now()) {
                    self.ctl.on_link_down(&mut self.sink, Instant::now());
                }
                match self.ctl.on_tick(l, Instant::now()) {
                    Ok(false) => {}
                    Ok(true) => {
                        self.fault_text
                            .push_str("tactile link: no scans from the board for over 1 s");
                        return ProcessState::Degraded;
                    }
                    Err(_) => {
                        self.link = None;
                        self.ctl.on_link_down(&mut self.sink, Instant::now());
                    }
                }
            }
            Err(_) => {
                self.link = None;
                self.ctl.on_link_down(&mut self.sink, Instant::now());
                self.next_open = Instant::now() + REOPEN;
            }
        }
        ProcessState::Healthy
    }
}

#[cfg(test)]
mod tests;
