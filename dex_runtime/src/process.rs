//! What every process of the set does the same way: heartbeats on
//! `system/health` (with the process's start instance, its epoch), watching
//! the emergency-stop latch on `system/estop`, and noticing SIGINT/SIGTERM so
//! that it can shut down in order.
//!
//! The latch outlives every process: [`EStopPublisher`] persists each change
//! in the run directory ([`crate::rundir`]) and every [`EStopWatch`] starts
//! from the persisted latch, then holds it until a newer change (a
//! deliberate clear) arrives on `system/estop`, whether or not anyone
//! republishes it.

use std::os::fd::{FromRawFd, OwnedFd};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;

use crate::ipc::{Ipc, IpcError, IpcService};
use shm_layout::health::{EStop, HEARTBEAT_PERIOD_MS, Health, ProcessState};
use shm_layout::{FixedText, LAYOUT_VERSION, monotonic_ns, services};

static TERMINATE: AtomicBool = AtomicBool::new(false);
/// The write end of [`termination_wakeup`]'s pipe (-1: none).
static WAKE_FD: AtomicI32 = AtomicI32::new(-1);

extern "C" fn on_terminate(_sig: libc::c_int) {
    TERMINATE.store(true, Ordering::SeqCst);
    let fd = WAKE_FD.load(Ordering::SeqCst);
    if fd >= 0 {
        let b = 1u8;
        // SAFETY: write(2) is async-signal-safe; the pipe is non-blocking,
        // so a full pipe (a wake-up already pending) loses nothing.
        unsafe { libc::write(fd, (&raw const b).cast(), 1) };
    }
}

/// A pipe that becomes readable when SIGINT or SIGTERM arrives (after
/// [`install_termination_handler`]): a thread that blocks on it acts on the
/// signal at once, where a loop polling [`terminate_requested`] would act
/// at its next tick. Returns the read end; one per process (a second call
/// fails). The handler itself is the one above (signal-hook would install
/// a second mechanism beside it for this one byte).
pub fn termination_wakeup() -> std::io::Result<OwnedFd> {
    let mut fds = [0 as libc::c_int; 2];
    // SAFETY: pipe2 writes two descriptors into `fds`, which has room for them.
    if unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC | libc::O_NONBLOCK) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: both descriptors were just created and are owned by nobody else.
    let (read, write) = unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) };
    use std::os::fd::IntoRawFd;
    let w = write.into_raw_fd();
    if WAKE_FD
        .compare_exchange(-1, w, Ordering::SeqCst, Ordering::SeqCst)
        .is_err()
    {
        // SAFETY: `w` is ours and was not stored.
        drop(unsafe { OwnedFd::from_raw_fd(w) });
        return Err(std::io::Error::other(
            "termination_wakeup: a wake-up pipe is already registered",
        ));
    }
    if terminate_requested() {
        let b = 1u8;
        // SAFETY: as in the handler.
        unsafe { libc::write(w, (&raw const b).cast(), 1) };
    }
    Ok(read)
}

/// Installs SIGINT and SIGTERM handlers that set a flag; returns the flag.
/// Loops poll it (`terminate_requested`) and shut down in order.
pub fn install_termination_handler() -> &'static AtomicBool {
    let handler = on_terminate as extern "C" fn(libc::c_int);
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, handler as libc::sighandler_t);
        libc::signal(libc::SIGTERM, handler as libc::sighandler_t);
    }
    &TERMINATE
}

/// Whether SIGINT or SIGTERM arrived since [`install_termination_handler`].
pub fn terminate_requested() -> bool {
    TERMINATE.load(Ordering::SeqCst)
}

/// This process instance's epoch: a non-zero number chosen once, at the
/// first call, from the wall clock (ns) and the process id, so a restarted
/// process publishes another. It is in every heartbeat and in the state a
/// process publishes (`hand/state`, `arm/state`); a client that sees it
/// change while a request is pending knows the request was lost.
pub fn start_epoch() -> u64 {
    static EPOCH: OnceLock<u64> = OnceLock::new();
    *EPOCH.get_or_init(|| {
        let wall_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        (wall_ns ^ (u64::from(std::process::id()) << 44)).max(1)
    })
}

/// Publishes this process's heartbeat on `system/health`, at most once per
/// [`HEARTBEAT_PERIOD_MS`] however often [`Heartbeat::beat`] is called.
#[derive(Debug)]
pub struct Heartbeat {
    publisher: Publisher<IpcService, Health, ()>,
    sample: Health,
    last_ns: u64,
}

impl Heartbeat {
    /// A heartbeat for process `process` (e.g. `hand_ctl`).
    pub fn new(ipc: &Ipc, process: &str) -> Result<Self, IpcError> {
        let publisher = ipc.publisher::<Health>(&services::SYSTEM_HEALTH)?;
        let sample = Health {
            layout_version: LAYOUT_VERSION,
            pid: std::process::id(),
            seq: 0,
            time_ns: 0,
            process: FixedText::new(process),
            state: ProcessState::Starting.as_u8(),
            estop: 0,
            _pad: [0; 6],
            faults: 0,
            loop_rate_hz: 0.0,
            loop_count: 0,
            epoch: start_epoch(),
            fault_text: FixedText::empty(),
        };
        Ok(Self {
            publisher,
            sample,
            last_ns: 0,
        })
    }

    /// Sets what the next heartbeat reports.
    pub fn update(&mut self, state: ProcessState, fault_text: &str) {
        self.sample.state = state.as_u8();
        if self.sample.fault_text.as_str() != fault_text {
            self.sample.fault_text.set(fault_text);
        }
    }

    /// Sets the loop figures of the next heartbeat.
    pub fn loop_figures(&mut self, rate_hz: f64, loop_count: u64, faults: u64) {
        self.sample.loop_rate_hz = rate_hz;
        self.sample.loop_count = loop_count;
        self.sample.faults = faults;
    }

    /// Sets whether this process sees the emergency stop latched.
    pub fn estop(&mut self, latched: bool) {
        self.sample.estop = u8::from(latched);
    }

    /// Publishes a heartbeat if the period has passed (or `force`).
    /// Publishing never blocks; a failure is returned for the caller to count.
    pub fn beat_if_due(&mut self, force: bool) -> Result<bool, IpcError> {
        let now = monotonic_ns();
        if !force && now.saturating_sub(self.last_ns) < HEARTBEAT_PERIOD_MS * 1_000_000 {
            return Ok(false);
        }
        self.last_ns = now;
        self.sample.seq += 1;
        self.sample.time_ns = now;
        self.publisher
            .send_copy(self.sample)
            .map_err(|e| crate::ipc::ice("publish heartbeat", services::SYSTEM_HEALTH.name, e))?;
        Ok(true)
    }
}

/// Follows the emergency-stop latch on `system/estop`: the sample with the
/// highest sequence number wins, so a stale republication never undoes a
/// newer change.
#[derive(Debug)]
pub struct EStopWatch {
    subscriber: Subscriber<IpcService, EStop, ()>,
    seq: u64,
    latched: bool,
    /// Who made the newest change seen on the service (empty: none yet).
    origin: FixedText<20>,
    prefix: String,
    receive_errors: u64,
}

impl EStopWatch {
    /// Subscribes to `system/estop` (its history tells the current latch),
    /// starting from the latch persisted in the run directory of the prefix:
    /// a process (re)started after a stop is stopped, even when nobody
    /// republishes the latch.
    pub fn new(ipc: &Ipc) -> Result<Self, IpcError> {
        let subscriber = ipc.subscriber::<EStop>(&services::SYSTEM_ESTOP)?;
        let (seq, latched) = match crate::rundir::load_latch(ipc.prefix()) {
            // Never ahead of the clock that numbers new changes (the file
            // may come from before a reboot), so a clear made now wins.
            Some(l) => (l.seq.min(monotonic_ns() / 1000), l.latched),
            None => (0, false),
        };
        let mut w = Self {
            subscriber,
            seq,
            latched,
            origin: FixedText::empty(),
            prefix: ipc.prefix().to_string(),
            receive_errors: 0,
        };
        w.poll();
        Ok(w)
    }

    /// Takes every pending sample; returns whether the stop is latched.
    /// Never blocks; a receive error keeps the last known state and is
    /// counted ([`EStopWatch::receive_errors`]).
    pub fn poll(&mut self) -> bool {
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    if sample.seq > self.seq {
                        self.seq = sample.seq;
                        self.latched = sample.latched != 0;
                        self.origin = sample.origin;
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    self.receive_errors += 1;
                    break;
                }
            }
        }
        self.latched
    }

    /// Receives that failed so far (each kept the last known latch).
    pub fn receive_errors(&self) -> u64 {
        self.receive_errors
    }

    /// The system prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The latch as of the last poll.
    pub fn latched(&self) -> bool {
        self.latched
    }

    /// Sequence number of the last change seen.
    pub fn seq(&self) -> u64 {
        self.seq
    }

    /// Who made the newest change seen on the service ("" when the latch
    /// comes from the run directory only).
    pub fn origin(&self) -> &str {
        self.origin.as_str()
    }
}

/// The origin of the latch `dexctl up` sets while it shuts the set down: a
/// latch that must not outlive the set, so it is never persisted, by its
/// publisher or by a relay that follows it ([`EStopPublisher::follow`]).
pub const SHUTDOWN_ORIGIN: &str = "dexctl up shutdown";

/// Publishes changes of the emergency-stop latch, numbered after the newest
/// change seen on the service. Keep it alive until the change is confirmed
/// (and [`EStopPublisher::resend`] meanwhile): samples of a publisher that is
/// gone are not delivered to subscribers that connect later.
#[derive(Debug)]
pub struct EStopPublisher {
    publisher: Publisher<IpcService, EStop, ()>,
    watch: EStopWatch,
    last: Option<EStop>,
}

impl EStopPublisher {
    /// A publisher on `system/estop`.
    pub fn new(ipc: &Ipc) -> Result<Self, IpcError> {
        let mut watch = EStopWatch::new(ipc)?;
        let publisher = ipc.publisher::<EStop>(&services::SYSTEM_ESTOP)?;
        // Let the service's history arrive, so our number follows the newest change.
        for _ in 0..5 {
            watch.poll();
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        Ok(Self {
            publisher,
            watch,
            last: None,
        })
    }

    /// Latches (`true`) or clears the stop, and persists the change in the
    /// run directory.
    pub fn send(&mut self, latched: bool, origin: &str) -> Result<EStop, IpcError> {
        let sample = self.send_unpersisted(latched, origin)?;
        persist(self.watch.prefix(), &sample);
        Ok(sample)
    }

    /// Latches or clears the stop without persisting it: for a latch that
    /// must not outlive the set (the stop `dexctl up` latches while it shuts
    /// the set down).
    pub fn send_unpersisted(&mut self, latched: bool, origin: &str) -> Result<EStop, IpcError> {
        self.watch.poll();
        let sample = EStop {
            seq: self.watch.seq().max(monotonic_ns() / 1000) + 1,
            time_ns: monotonic_ns(),
            latched: u8::from(latched),
            _pad: [0; 7],
            origin: FixedText::new(origin),
        };
        self.last = Some(sample);
        self.resend()?;
        Ok(sample)
    }

    /// Takes the changes others published: the newest becomes the change
    /// [`EStopPublisher::resend`] repeats (same sequence number, origin
    /// `relay`), and is persisted (which covers a publisher that could not
    /// write the run directory). Returns whether the stop is latched.
    pub fn follow(&mut self, relay: &str) -> bool {
        let seq_before = self.watch.seq();
        let latched = self.watch.poll();
        let changed = self.watch.seq() != seq_before;
        if changed || (self.last.is_none() && self.watch.seq() > 0) {
            let seen = EStop {
                seq: self.watch.seq(),
                time_ns: monotonic_ns(),
                latched: u8::from(latched),
                _pad: [0; 7],
                origin: FixedText::new(relay),
            };
            if changed && self.watch.origin() != SHUTDOWN_ORIGIN {
                persist(self.watch.prefix(), &seen);
            }
            self.last = Some(seen);
        }
        latched || self.last.is_some_and(|s| s.latched != 0)
    }

    /// Connects to the subscribers that joined since the last call (and
    /// hands them the service's history): done at every send too, but it
    /// costs a shared-memory mapping per new subscriber, so a publisher
    /// kept ready for a stop calls this while it waits, and the stop itself
    /// only publishes.
    pub fn connect(&self) -> Result<(), IpcError> {
        use iceoryx2::port::update_connections::UpdateConnections;
        self.publisher
            .update_connections()
            .map_err(|e| crate::ipc::ice("connect", services::SYSTEM_ESTOP.name, e))
    }

    /// Sends the last change again (same sequence number: idempotent).
    pub fn resend(&mut self) -> Result<(), IpcError> {
        let Some(sample) = self.last else {
            return Ok(());
        };
        self.publisher
            .send_copy(sample)
            .map(|_| ())
            .map_err(|e| crate::ipc::ice("publish", services::SYSTEM_ESTOP.name, e))
    }
}

/// Persists latch change `sample` of `prefix` in its run directory. A
/// failure is reported on stderr (the change is on `system/estop` anyway).
pub fn persist(prefix: &str, sample: &EStop) {
    let latch = crate::rundir::PersistedLatch {
        latched: sample.latched != 0,
        seq: sample.seq,
        origin: sample.origin.as_str().to_string(),
    };
    if let Err(e) = crate::rundir::store_latch(prefix, &latch) {
        eprintln!(
            "could not persist the emergency-stop latch in {}: {e}",
            crate::rundir::run_dir(prefix).display()
        );
    }
}

/// Publishes a change of the emergency-stop latch and keeps offering it for
/// 300 ms, long enough for every process polling the service at its loop
/// rate to take it. For a caller that waits for confirmations, keep an
/// [`EStopPublisher`] instead.
pub fn publish_estop(ipc: &Ipc, latched: bool, origin: &str) -> Result<EStop, IpcError> {
    let mut p = EStopPublisher::new(ipc)?;
    let sample = p.send(latched, origin)?;
    for _ in 0..15 {
        std::thread::sleep(std::time::Duration::from_millis(20));
        p.resend()?;
    }
    Ok(sample)
}
