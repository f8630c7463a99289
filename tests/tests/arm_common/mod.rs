//! Shared by the arm_* process tests: the emulated PUMA controller in
//! process on a PTY (its slave linked at a path in the test's directory),
//! the real `arm_bridge` binary on that path, and a shared-memory client
//! that sends `arm/command` requests and follows `arm/state`.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use dex_runtime::ipc::{Ipc, IpcService};
use dex_tests::Proc;
use hw_emu::puma::{ArmWorld, PumaConfig};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use serialport::{SerialPort, TTYPort};
use shm_layout::arm::{ArmCommand, ArmCommandKind, ArmOutcome, ArmState};
use shm_layout::{FixedText, monotonic_ns, services};

/// The workspace root (the one lookup every crate uses).
pub fn root() -> PathBuf {
    kinematics::project_root()
}

/// Where the emulated arm's joints land: the test reads them.
#[derive(Debug, Default)]
pub struct Joints {
    pub q: [f64; 6],
    pub updates: u64,
}

impl ArmWorld for Joints {
    fn set_arm_joints(&mut self, q: &[f64; 6]) {
        self.q = *q;
        self.updates += 1;
    }
}

/// The emulated controller serving a PTY whose slave is linked at `link`.
pub struct Emu {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    pub joints: Arc<Mutex<Joints>>,
    pub link: PathBuf,
    _slave: TTYPort,
}

impl Emu {
    /// Starts the controller with models/val2 plus `extra` VAL-II files.
    pub fn start(link: &Path, extra: &[PathBuf]) -> Emu {
        Self::start_with(link, extra, None)
    }

    /// [`Emu::start`], time-stamping the line's traffic on `emu/probe` of
    /// `prefix` (command lines by their first byte, as `dexctl latency` reads them).
    pub fn start_probed(link: &Path, extra: &[PathBuf], prefix: &str) -> Emu {
        Self::start_with(link, extra, Some(prefix))
    }

    fn start_with(link: &Path, extra: &[PathBuf], probe_prefix: Option<&str>) -> Emu {
        let (master, slave) = TTYPort::pair().expect("PTY pair");
        let device = slave.name().expect("slave name");
        let _ = std::fs::remove_file(link);
        std::os::unix::fs::symlink(&device, link).expect("link the PTY");
        let mut val2 = vec![root().join("models/val2")];
        val2.extend_from_slice(extra);
        let config = PumaConfig {
            baud: 9600,
            val2,
            ..PumaConfig::default()
        };
        let stop = Arc::new(AtomicBool::new(false));
        let joints = Arc::new(Mutex::new(Joints::default()));
        let (s, j) = (stop.clone(), joints.clone());
        let probe_prefix = probe_prefix.map(str::to_string);
        let thread = std::thread::spawn(move || {
            // The publisher lives in the thread that uses it (iceoryx2's
            // ports are not Send).
            let probe = probe_prefix.map(|p| {
                let publisher = hw_emu::probe::ProbePub::open(&p, hw_emu::probe::Source::Puma)
                    .expect("emu/probe publisher");
                hw_emu::probe::ArmProbe::new(publisher)
            });
            hw_emu::puma::serve_probed(master, j, &config, &s, probe)
                .expect("emulated PUMA controller");
        });
        Emu {
            stop,
            thread: Some(thread),
            joints,
            link: link.to_path_buf(),
            _slave: slave,
        }
    }

    /// The arm joints (rad) the controller last set.
    pub fn q(&self) -> [f64; 6] {
        self.joints.lock().unwrap().q
    }

    /// Stops the controller and closes the PTY (the port goes away).
    pub fn shutdown(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let _ = std::fs::remove_file(&self.link);
    }
}

impl Drop for Emu {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Starts the bridge binary on `link`.
pub fn bridge(prefix: &str, link: &Path, dir: &Path) -> Proc {
    Proc::spawn(
        "arm_bridge",
        &[
            "--port",
            link.to_str().unwrap(),
            "--baud",
            "9600",
            "--where-ms",
            "100",
        ],
        prefix,
        dir,
    )
}

/// A shared-memory client of the bridge.
pub struct Client {
    pub ipc: Ipc,
    publisher: Publisher<IpcService, ArmCommand, ()>,
    states: Subscriber<IpcService, ArmState, ()>,
    pub last: Option<ArmState>,
    next_id: u64,
}

pub fn command(kind: ArmCommandKind, text: &str) -> ArmCommand {
    let mut c = ArmCommand::new(0, kind);
    c.text = FixedText::new(text);
    c
}

impl Client {
    pub fn new(prefix: &str) -> Client {
        let ipc = Ipc::open("armtest", prefix).unwrap();
        let publisher = ipc.publisher::<ArmCommand>(&services::ARM_COMMAND).unwrap();
        let states = ipc.subscriber::<ArmState>(&services::ARM_STATE).unwrap();
        Client {
            ipc,
            publisher,
            states,
            last: None,
            next_id: 1,
        }
    }

    /// Takes every pending state; returns the newest.
    pub fn poll(&mut self) -> Option<ArmState> {
        while let Ok(Some(s)) = self.states.receive() {
            self.last = Some(*s);
        }
        self.last
    }

    /// Waits until a state satisfies `cond`.
    pub fn wait_state(
        &mut self,
        timeout: Duration,
        mut cond: impl FnMut(&ArmState) -> bool,
    ) -> Option<ArmState> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.poll()
                && cond(&s)
            {
                return Some(s);
            }
            if Instant::now() > deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Waits for the bridge's link to the controller.
    pub fn wait_link(&mut self) {
        assert!(
            self.wait_state(Duration::from_secs(20), |s| s.link_ok == 1)
                .is_some(),
            "arm_bridge did not report link_ok"
        );
    }

    /// Sends a request; returns its id.
    pub fn send(&mut self, mut c: ArmCommand) -> u64 {
        self.next_id += 1;
        c.request_id = (monotonic_ns() << 4) + self.next_id;
        self.publisher.send_copy(c).unwrap();
        c.request_id
    }

    /// Waits for request `id` to end: its outcome in the ring `recent` of
    /// `arm/state`. Returns the state with `last_request_id`, `outcome`,
    /// `message` and `touch_height_m` as of that outcome.
    pub fn wait_outcome(&mut self, id: u64, timeout: Duration) -> Option<ArmState> {
        let deadline = Instant::now() + timeout;
        loop {
            while let Ok(Some(s)) = self.states.receive() {
                self.last = Some(*s);
                if let Some(d) = s.recent.find(id) {
                    let mut s = *s;
                    s.last_request_id = d.request_id;
                    s.outcome = d.outcome;
                    s.message = d.message;
                    s.touch_height_m = d.touch_height_m;
                    return Some(s);
                }
            }
            if Instant::now() > deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Enters the real-time path mode (`stream_start`), asserting it did.
    pub fn start_stream(&mut self) -> ArmState {
        let start = self.request(
            command(ArmCommandKind::StreamStart, ""),
            Duration::from_secs(10),
        );
        assert_eq!(outcome(&start), ArmOutcome::Done, "{}", start.message);
        assert_eq!(start.alter_mode, 1);
        start
    }

    /// Sends a request and waits for its end (see [`Client::wait_outcome`]).
    pub fn request(&mut self, c: ArmCommand, timeout: Duration) -> ArmState {
        let id = self.send(c);
        self.wait_outcome(id, timeout).unwrap_or_else(|| {
            panic!(
                "no outcome for request {id} in {timeout:?}: {:?}",
                self.last
            )
        })
    }
}

/// Whether a request ended with `outcome`.
pub fn outcome(s: &ArmState) -> ArmOutcome {
    ArmOutcome::try_from(s.outcome).unwrap()
}

/// Publishes a change of the e-stop latch from a publisher kept alive in
/// `keep`, so the sample stays readable until every process has taken it.
pub fn set_estop(
    ipc: &Ipc,
    keep: &mut Vec<Publisher<IpcService, shm_layout::health::EStop, ()>>,
    latched: bool,
) {
    let p = ipc
        .publisher::<shm_layout::health::EStop>(&services::SYSTEM_ESTOP)
        .unwrap();
    p.send_copy(shm_layout::health::EStop {
        seq: monotonic_ns() / 1000,
        time_ns: monotonic_ns(),
        latched: u8::from(latched),
        _pad: [0; 7],
        origin: FixedText::new("arm test"),
    })
    .unwrap();
    keep.push(p);
}

/// Follows the emulated arm's joints: when they last changed.
pub struct MotionWatch {
    last_q: [f64; 6],
    pub last_change: Instant,
}

impl MotionWatch {
    pub fn new(emu: &Emu) -> MotionWatch {
        MotionWatch {
            last_q: emu.q(),
            last_change: Instant::now(),
        }
    }

    /// Samples the joints; returns whether they moved since the last sample.
    pub fn sample(&mut self, emu: &Emu) -> bool {
        let q = emu.q();
        if q != self.last_q {
            self.last_q = q;
            self.last_change = Instant::now();
            true
        } else {
            false
        }
    }

    /// Samples every 5 ms for `d`; returns whether the arm moved meanwhile.
    pub fn moved_within(&mut self, emu: &Emu, d: Duration) -> bool {
        let end = Instant::now() + d;
        let mut moved = false;
        while Instant::now() < end {
            moved |= self.sample(emu);
            std::thread::sleep(Duration::from_millis(5));
        }
        moved
    }
}

/// A VAL-II file with `long_sweep`: joint 1 back and forth, about 40 s at SPEED 10.
pub fn long_program(dir: &Path) -> PathBuf {
    let p = dir.join("long.v2");
    std::fs::write(
        &p,
        ".PROGRAM long_sweep()\n  DRIVE 1, 60, 100\n  DRIVE 1, -120, 100\n  DRIVE 1, 120, 100\n  DRIVE 1, -60, 100\n.END\n",
    )
    .unwrap();
    p
}

/// The set-up every arm test starts from: its own prefix and directory,
/// the emulated controller on a PTY linked at `<dir>/arm` (with
/// models/val2 plus the test's own VAL-II files), the real bridge on it,
/// and a client whose link is up. Bind every field (`guard: _guard`): the
/// guard and the directory must live as long as the test.
pub struct Setup {
    pub prefix: String,
    pub dir: tempfile::TempDir,
    pub link: PathBuf,
    pub emu: Emu,
    pub bridge: Proc,
    pub client: Client,
    pub guard: dex_tests::PrefixGuard,
}

impl Setup {
    /// Starts it all under a prefix tagged `tag`; `extra` writes the test's
    /// VAL-II files into the directory and returns their paths.
    pub fn start(tag: &str, extra: impl FnOnce(&Path) -> Vec<PathBuf>) -> Setup {
        let prefix = dex_tests::unique_prefix(tag);
        let guard = dex_tests::PrefixGuard(prefix.clone());
        let dir = tempfile::tempdir().expect("test directory");
        let link = dir.path().join("arm");
        let emu = Emu::start(&link, &extra(dir.path()));
        let bridge = bridge(&prefix, &link, dir.path());
        let mut client = Client::new(&prefix);
        client.wait_link();
        Setup {
            prefix,
            dir,
            link,
            emu,
            bridge,
            client,
            guard,
        }
    }
}

/// The command lines the emulated controller received, as its probe on
/// `emu/probe` time-stamped them (first byte, monotonic ns).
pub struct LineLog {
    sub: Subscriber<IpcService, shm_layout::emu::EmuProbe, ()>,
    /// (time of the first byte, the line's text) in arrival order.
    pub lines: Vec<(u64, String)>,
}

impl LineLog {
    /// Subscribes through `ipc` (before the lines of interest are sent).
    pub fn new(ipc: &Ipc) -> LineLog {
        LineLog {
            sub: ipc
                .subscriber::<shm_layout::emu::EmuProbe>(&services::EMU_PROBE)
                .expect("emu/probe"),
            lines: Vec::new(),
        }
    }

    /// Takes what arrived.
    pub fn poll(&mut self) {
        while let Ok(Some(p)) = self.sub.receive() {
            if p.kind == shm_layout::emu::EmuProbeKind::ArmLine.as_u8() {
                let text = String::from_utf8_lossy(&p.data[..usize::from(p.len)]).into_owned();
                self.lines.push((p.t_ns, text));
            }
        }
    }

    /// The first `ABORT` line whose first byte came at or after `since_ns`.
    pub fn abort_since(&mut self, since_ns: u64) -> Option<u64> {
        self.poll();
        self.lines
            .iter()
            .find(|(t, l)| *t >= since_ns && l == "ABORT")
            .map(|(t, _)| *t)
    }
}
