//! The "on the bus" listener: a thread that drains `emu/probe` (what the
//! emulated devices time-stamped as they received or sent it) into a log
//! the paths read from, counting records it missed (gaps in each source's
//! sequence numbers). With a SocketCAN bus listener
//! ([`super::can_listener`]) the hand's frames come from that second
//! socket instead, and the finger emulator's CAN records (if any) are left
//! out, so each frame is logged once, by the listener on the bus.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use anyhow::Context;
use dex_runtime::ipc::Ipc;
use shm_layout::emu::{EmuProbe, EmuProbeKind};
use shm_layout::services;

/// The log of `emu/probe` records since the listener started.
#[derive(Debug)]
pub struct ProbeLog {
    records: Arc<Mutex<Vec<EmuProbe>>>,
    missed: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    can: Option<super::can_listener::CanListener>,
}

impl ProbeLog {
    /// Starts the listener on system `prefix`; with `can_iface`, the hand's
    /// frames are logged by a SocketCAN listener on that interface.
    pub fn start(prefix: &str, can_iface: Option<&str>) -> anyhow::Result<Self> {
        let records = Arc::new(Mutex::new(Vec::with_capacity(1 << 16)));
        let missed = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = mpsc::channel::<Result<(), String>>();
        let can = can_iface
            .map(|iface| super::can_listener::CanListener::start(iface, records.clone()))
            .transpose()?;
        let skip_emulated_can = can.is_some();
        let (r, m, s, p) = (
            records.clone(),
            missed.clone(),
            stop.clone(),
            prefix.to_string(),
        );
        let thread = std::thread::Builder::new()
            .name("latency-probe".into())
            .spawn(move || listen(&p, &r, &m, &s, skip_emulated_can, &ready_tx))
            .context("start the emu/probe listener thread")?;
        match ready_rx.recv_timeout(Duration::from_secs(5)) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => anyhow::bail!("emu/probe: {e}"),
            Err(_) => anyhow::bail!("emu/probe: the listener did not start within 5 s"),
        }
        Ok(Self {
            records,
            missed,
            stop,
            thread: Some(thread),
            can,
        })
    }

    /// Records logged so far (a mark to read from later).
    pub fn mark(&self) -> usize {
        self.records.lock().map(|r| r.len()).unwrap_or(0)
    }

    /// The records logged since `mark`.
    pub fn since(&self, mark: usize) -> Vec<EmuProbe> {
        self.records
            .lock()
            .map(|r| r.get(mark..).map(<[_]>::to_vec).unwrap_or_default())
            .unwrap_or_default()
    }

    /// Records of `kind` logged since `mark`.
    pub fn kind_since(&self, mark: usize, kind: EmuProbeKind) -> Vec<EmuProbe> {
        let k = kind.as_u8();
        self.since(mark)
            .into_iter()
            .filter(|p| p.kind == k)
            .collect()
    }

    /// Records the listener missed (queue overflow) since it started.
    pub fn missed(&self) -> u64 {
        self.missed.load(Ordering::Relaxed)
    }
}

impl Drop for ProbeLog {
    fn drop(&mut self) {
        drop(self.can.take());
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn listen(
    prefix: &str,
    records: &Mutex<Vec<EmuProbe>>,
    missed: &AtomicU64,
    stop: &AtomicBool,
    skip_emulated_can: bool,
    ready: &mpsc::Sender<Result<(), String>>,
) {
    let opened = Ipc::open("dexctl_latency_probe", prefix).and_then(|ipc| {
        ipc.subscriber::<EmuProbe>(&services::EMU_PROBE)
            .map(|s| (ipc, s))
    });
    let (_ipc, sub) = match opened {
        Ok(x) => {
            let _ = ready.send(Ok(()));
            x
        }
        Err(e) => {
            let _ = ready.send(Err(e.to_string()));
            return;
        }
    };
    let mut next_seq = [None::<u64>; 4];
    while !stop.load(Ordering::Relaxed) {
        let mut got = 0;
        while let Ok(Some(s)) = sub.receive() {
            let p = *s;
            if let Some(slot) = next_seq.get_mut(usize::from(p.source)) {
                if let Some(n) = *slot
                    && p.seq > n
                {
                    missed.fetch_add(p.seq - n, Ordering::Relaxed);
                }
                *slot = Some(p.seq + 1);
            }
            if skip_emulated_can && p.kind == EmuProbeKind::CanRx.as_u8() {
                continue;
            }
            if let Ok(mut r) = records.lock() {
                r.push(p);
            }
            got += 1;
        }
        if got == 0 {
            std::thread::sleep(Duration::from_micros(300));
        }
    }
}
