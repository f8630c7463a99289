//! "On the bus" observation for `dexctl latency`: each emulated device
//! time-stamps what it receives (host CAN frames, the arm's command lines
//! and correction packets) and what it emits (ALTER status packets, tactile
//! scans) and publishes it on `emu/probe` ([`shm_layout::emu::EmuProbe`]).
//! A real set has no such service: there the bus listener is a second
//! SocketCAN socket or the cannelloni peer.
//!
//! Publishing is best effort: a full subscriber queue drops the oldest
//! record (the reader sees the gap in `seq` and counts it); a failure to
//! publish never disturbs the device.

use std::time::Instant;

use arm_bridge::protocol::{CORRECTION_HEADER, PACKET_LEN, STATUS_HEADER};
use dex_runtime::ipc::{Ipc, IpcError, IpcService};
use iceoryx2::port::publisher::Publisher;
use shm_layout::emu::{EmuProbe, EmuProbeKind, PROBE_DATA};
use shm_layout::{monotonic_ns, services};

/// The device a record comes from ([`EmuProbe::source`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Source {
    /// The finger nodes on the hand bus.
    FingerNodes = 0,
    /// The PUMA controller on its serial line.
    Puma = 1,
    /// The tactile board on its serial line.
    Tactile = 2,
}

/// One device thread's publisher on `emu/probe`.
#[derive(Debug)]
pub struct ProbePub {
    publisher: Publisher<IpcService, EmuProbe, ()>,
    // Kept alive for the publisher (its node).
    _ipc: Ipc,
    source: Source,
    seq: u64,
}

impl ProbePub {
    /// Opens a publisher for `source` in system `prefix` (its own node `hw_emu`).
    pub fn open(prefix: &str, source: Source) -> Result<Self, IpcError> {
        let ipc = Ipc::open("hw_emu", prefix)?;
        let publisher = ipc.publisher::<EmuProbe>(&services::EMU_PROBE)?;
        Ok(Self {
            publisher,
            _ipc: ipc,
            source,
            seq: 0,
        })
    }

    /// Publishes one record.
    pub fn publish(&mut self, kind: EmuProbeKind, tag: u32, t_ns: u64, data: &[u8]) {
        let mut d = [0u8; PROBE_DATA];
        let n = data.len().min(PROBE_DATA);
        d[..n].copy_from_slice(&data[..n]);
        let record = EmuProbe {
            seq: self.seq,
            t_ns,
            tag,
            kind: kind.as_u8(),
            len: n as u8,
            source: self.source as u8,
            _pad: 0,
            data: d,
        };
        self.seq += 1;
        let _ = self.publisher.send_copy(record);
    }
}

/// Monotonic ns of an [`Instant`] in the past or future (both are
/// `CLOCK_MONOTONIC` on Linux; the std type just hides the value).
pub fn instant_ns(at: Instant) -> u64 {
    let (now_i, now_ns) = (Instant::now(), monotonic_ns());
    if at <= now_i {
        now_ns.saturating_sub((now_i - at).as_nanos() as u64)
    } else {
        now_ns + (at - now_i).as_nanos() as u64
    }
}

/// The PUMA controller's line as the probe sees it: command lines (stamped
/// with their first byte) and, in the real-time path mode, correction
/// packets (stamped with their first byte, tagged by their sequence byte).
#[derive(Debug)]
pub struct ArmProbe {
    publisher: ProbePub,
    line: Vec<u8>,
    line_ns: u64,
    packet: Vec<u8>,
    packet_ns: u64,
}

impl ArmProbe {
    /// A probe publishing through `publisher`.
    pub fn new(publisher: ProbePub) -> Self {
        Self {
            publisher,
            line: Vec::with_capacity(96),
            line_ns: 0,
            packet: Vec::with_capacity(PACKET_LEN),
            packet_ns: 0,
        }
    }

    /// A byte received at `t_ns`, with the controller in the path mode or not.
    pub fn input(&mut self, b: u8, t_ns: u64, in_alter: bool) {
        if in_alter {
            self.line.clear();
            if self.packet.is_empty() && b != CORRECTION_HEADER {
                return;
            }
            if self.packet.is_empty() {
                self.packet_ns = t_ns;
            }
            self.packet.push(b);
            if self.packet.len() == PACKET_LEN {
                let seq = u32::from(self.packet[1]);
                let ns = self.packet_ns;
                self.publisher
                    .publish(EmuProbeKind::AlterCorrection, seq, ns, &[]);
                self.packet.clear();
            }
            return;
        }
        self.packet.clear();
        if b == b'\r' || b == b'\n' {
            if !self.line.is_empty() {
                let ns = self.line_ns;
                let line = core::mem::take(&mut self.line);
                self.publisher.publish(EmuProbeKind::ArmLine, 0, ns, &line);
                self.line = line;
                self.line.clear();
            }
            return;
        }
        if self.line.is_empty() {
            self.line_ns = t_ns;
        }
        if self.line.len() < 96 {
            self.line.push(b);
        }
    }

    /// A chunk the controller emitted at `t_ns`.
    pub fn output(&mut self, chunk: &[u8], t_ns: u64, in_alter: bool) {
        if in_alter && chunk.len() == PACKET_LEN && chunk[0] == STATUS_HEADER {
            self.publisher
                .publish(EmuProbeKind::AlterStatus, u32::from(chunk[1]), t_ns, &[]);
        }
    }
}
