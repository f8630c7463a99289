//! Harness for the process-level tests: each test gets its own iceoryx2
//! prefix, ports and temporary directory, starts real workspace binaries
//! (killed when the test ends, pass or fail), and waits on conditions with
//! deadlines rather than sleeping and hoping.

use std::io::Read;
use std::net::{TcpListener, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

pub use shm_layout;

pub mod cdp;
pub mod web;

static COUNTER: AtomicU32 = AtomicU32::new(0);

/// An iceoryx2 system prefix no other test uses: `t<tag><pid><n>`.
pub fn unique_prefix(tag: &str) -> String {
    let n = COUNTER.fetch_add(1, Ordering::SeqCst);
    let tag: String = tag
        .chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .take(12)
        .collect();
    format!("t{tag}{}x{n}", std::process::id())
}

/// A UDP port on 127.0.0.1 that was free a moment ago.
pub fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("bind an ephemeral UDP port on loopback")
}

/// A TCP port on 127.0.0.1 that was free a moment ago.
pub fn free_tcp_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("bind an ephemeral TCP port on loopback")
}

/// The directory cargo put the workspace binaries in (`target/debug`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current test executable");
    // target/debug/deps/<test>-<hash> → target/debug
    let deps = exe.parent().expect("deps dir");
    deps.parent().expect("profile dir").to_path_buf()
}

/// The path of workspace binary `name`; panics with the build command if it
/// has not been built.
pub fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(
        p.exists(),
        "binary {} not built: run `cargo build --workspace --bins` (the README's test command does)",
        p.display()
    );
    p
}

/// Waits until `cond` holds or `timeout` passes; returns whether it held.
pub fn wait_until(timeout: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let deadline = Instant::now() + timeout;
    loop {
        if cond() {
            return true;
        }
        if Instant::now() >= deadline {
            return false;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A child process that is killed (SIGKILL) when dropped, with its stderr
/// captured in a file so a failing test can show it.
#[derive(Debug)]
pub struct Proc {
    pub child: Child,
    pub name: String,
    pub stderr_path: PathBuf,
    pub stdout_path: PathBuf,
}

impl Proc {
    /// Starts `bin(name)` with `args`, the system prefix in `DEX_PREFIX`, and
    /// stdout/stderr into `dir`.
    pub fn spawn(name: &str, args: &[&str], prefix: &str, dir: &Path) -> Proc {
        let n = COUNTER.fetch_add(1, Ordering::SeqCst);
        let stderr_path = dir.join(format!("{name}.{n}.stderr"));
        let stdout_path = dir.join(format!("{name}.{n}.stdout"));
        let child = Command::new(bin(name))
            .args(args)
            .env("DEX_PREFIX", prefix)
            .stdin(Stdio::null())
            .stdout(std::fs::File::create(&stdout_path).expect("stdout file"))
            .stderr(std::fs::File::create(&stderr_path).expect("stderr file"))
            .spawn()
            .unwrap_or_else(|e| panic!("spawn {name}: {e}"));
        Proc {
            child,
            name: name.to_string(),
            stderr_path,
            stdout_path,
        }
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends `signal` to the process.
    pub fn signal(&self, signal: nix::sys::signal::Signal) {
        let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(self.pid() as i32), signal);
    }

    /// Waits up to `timeout` for the process to exit; returns its status.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Ok(Some(status)) = self.child.try_wait() {
                return Some(status);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// What the process wrote to stderr so far.
    pub fn stderr(&self) -> String {
        read_file(&self.stderr_path)
    }

    /// What the process wrote to stdout so far.
    pub fn stdout(&self) -> String {
        read_file(&self.stdout_path)
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn read_file(p: &Path) -> String {
    let mut s = String::new();
    if let Ok(mut f) = std::fs::File::open(p) {
        let _ = f.read_to_string(&mut s);
    }
    s
}

/// Runs `bin(name)` to completion with `args` and `DEX_PREFIX=prefix`;
/// returns (exit status, stdout, stderr).
pub fn run(name: &str, args: &[&str], prefix: &str) -> (std::process::ExitStatus, String, String) {
    let out = Command::new(bin(name))
        .args(args)
        .env("DEX_PREFIX", prefix)
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| panic!("run {name}: {e}"));
    (
        out.status,
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Removes whatever iceoryx2 files a test's prefix left behind (after a
/// test that killed processes on purpose), so test runs don't accumulate
/// them. Returns what it removed.
pub fn remove_prefix_files(prefix: &str) -> Vec<PathBuf> {
    let files = dex_runtime::ipc::prefix_files(prefix);
    for f in &files {
        let _ = std::fs::remove_file(f);
    }
    // The run directory (persisted e-stop latch, pids) of the test's prefix.
    let _ = std::fs::remove_dir_all(dex_runtime::rundir::run_dir(prefix));
    files
}

/// Cleans up a test's prefix when dropped, pass or fail.
#[derive(Debug)]
pub struct PrefixGuard(pub String);

impl Drop for PrefixGuard {
    fn drop(&mut self) {
        remove_prefix_files(&self.0);
    }
}

/// A path in the project (`models/…`, `scripts/…`), under
/// [`kinematics::project_root`]; panics naming it if it does not exist.
pub fn project_path(rel: &str) -> PathBuf {
    let p = kinematics::project_path(rel);
    p.canonicalize()
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The processes of the emulated set, and `dexctl` (which reports healthy
/// once it has started them all and watches).
pub const SET_AND_SUPERVISOR: [&str; 5] =
    ["hw_emu", "tactile_ctl", "hand_ctl", "arm_bridge", "dexctl"];

/// Waits until every process of `processes` reports healthy on
/// `system/health` of `prefix` — the records `dexctl status` shows, not a
/// line a process printed; false after `timeout`.
pub fn wait_healthy(prefix: &str, processes: &[&str], timeout: Duration) -> bool {
    use shm_layout::health::{Health, ProcessState};
    let deadline = Instant::now() + timeout;
    // The set creates the prefix's services: retry until they exist.
    let (_ipc, health) = loop {
        let opened = dex_runtime::ipc::Ipc::open("test_health", prefix).and_then(|ipc| {
            let sub = ipc.subscriber::<Health>(&shm_layout::services::SYSTEM_HEALTH)?;
            Ok((ipc, sub))
        });
        match opened {
            Ok(o) => break o,
            Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(50)),
            Err(_) => return false,
        }
    };
    let mut healthy = vec![false; processes.len()];
    wait_until(deadline.saturating_duration_since(Instant::now()), || {
        while let Ok(Some(h)) = health.receive() {
            if let Some(i) = processes.iter().position(|p| *p == h.process.as_str()) {
                healthy[i] = h.state == ProcessState::Healthy.as_u8();
            }
        }
        healthy.iter().all(|&ok| ok)
    })
}

/// `dexctl up --world W` under a prefix of its own, healthy; stopped (SIGINT
/// to `dexctl up`, which stops the set) when dropped.
pub struct EmulatedSet {
    /// The set's iceoryx2 prefix.
    pub prefix: String,
    /// The `dexctl up` process.
    pub up: Proc,
    _dir: tempfile::TempDir,
    _guard: PrefixGuard,
}

impl EmulatedSet {
    /// Starts the set on `world` (a path in the project) and waits until
    /// every process is healthy (20 s at most).
    pub fn up(tag: &str, world: &str) -> EmulatedSet {
        Self::up_as(&unique_prefix(tag), world)
    }

    /// As [`EmulatedSet::up`] under a prefix the caller chose (from
    /// [`unique_prefix`]).
    pub fn up_as(prefix: &str, world: &str) -> EmulatedSet {
        let prefix = prefix.to_string();
        let guard = PrefixGuard(prefix.clone());
        let dir = tempfile::tempdir().expect("tmp");
        let world = project_path(world).display().to_string();
        let up = Proc::spawn("dexctl", &["up", "--world", &world], &prefix, dir.path());
        assert!(
            wait_healthy(&prefix, &SET_AND_SUPERVISOR, Duration::from_secs(20)),
            "the set on {world} was not healthy; stdout:\n{}\nstderr:\n{}",
            up.stdout(),
            up.stderr()
        );
        EmulatedSet {
            prefix,
            up,
            _dir: dir,
            _guard: guard,
        }
    }
}

impl Drop for EmulatedSet {
    fn drop(&mut self) {
        self.up.signal(nix::sys::signal::Signal::SIGINT);
        let _ = self.up.wait_exit(Duration::from_secs(10));
    }
}

/// Whether `python3` can import `modules` (e.g. `"can, can_cannelloni"`):
/// `Err` says why not, with the `pip install` line in `install`.
pub fn python_modules(modules: &str, install: &str) -> Result<(), String> {
    let out = std::process::Command::new("python3")
        .args(["-c", &format!("import {modules}")])
        .output()
        .map_err(|e| format!("python3 cannot be run: {e}"))?;
    if out.status.success() {
        return Ok(());
    }
    Err(format!(
        "{install} is not installed (pip install {install}): {}",
        String::from_utf8_lossy(&out.stderr)
            .lines()
            .last()
            .unwrap_or("")
    ))
}

/// A test that cannot run on this machine for `why` (a package or device
/// it needs is missing). Where that thing is provided — `CI` or
/// `require_var` is set (to anything but `0`), as `.ci/run` does — this is a
/// failure, so CI cannot go green without running the test; elsewhere it
/// prints `SKIPPED: why` for the run's output and the caller returns.
pub fn skip_unless_required(require_var: &str, why: &str) {
    let set = |v: &str| std::env::var_os(v).is_some_and(|x| !x.is_empty() && x != "0");
    if set(require_var) || set("CI") {
        panic!("{why}; {require_var} or CI is set, so this test must run here");
    }
    println!("SKIPPED: {why} (set {require_var}=1 to make this a failure)");
}

/// The uid the tests play a stranger as (`nobody`).
pub const STRANGER_UID: u32 = 65534;

/// `python3 -c script args…` as another local user ([`STRANGER_UID`], no
/// groups) through `setpriv`; `None` (after [`skip_unless_required`] with
/// `DEX_REQUIRE_OTHER_UID`) where this process cannot play another user
/// (only root can).
pub fn as_stranger(script: &str, args: &[&str]) -> Option<Command> {
    // SAFETY: geteuid has no preconditions and cannot fail.
    if unsafe { libc::geteuid() } != 0 {
        skip_unless_required(
            "DEX_REQUIRE_OTHER_UID",
            "playing another user (setpriv --reuid) needs root",
        );
        return None;
    }
    let mut c = Command::new("setpriv");
    c.args([
        format!("--reuid={STRANGER_UID}"),
        format!("--regid={STRANGER_UID}"),
        "--clear-groups".into(),
    ])
    // The system's Python: root's own (pyenv and the like) is often in a
    // home directory another user cannot enter.
    .args(["/usr/bin/python3", "-c", script])
    .args(args);
    Some(c)
}

/// A stranger's UDP sender for [`as_stranger`]: binds `127.0.0.1:PORT`
/// (argv[1], 0 for any), prints `bound PORT`, then sends the hex datagrams
/// argv[5…] (arguments: a test's files are not the stranger's to read) to
/// `127.0.0.1:argv[2]`, `argv[3]` ms apart, `argv[4]` rounds, prints
/// `sent N`, and keeps its socket a moment.
pub const STRANGER_UDP_SENDER: &str = r#"
import socket, sys, time
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", int(sys.argv[1])))
print("bound", s.getsockname()[1], flush=True)
to = ("127.0.0.1", int(sys.argv[2]))
gap, rounds, n = float(sys.argv[3]) / 1000, int(sys.argv[4]), 0
grams = [bytes.fromhex(g) for g in sys.argv[5:]]
for _ in range(rounds):
    for g in grams:
        try:
            s.sendto(g, to); n += 1
        except OSError:
            pass
        time.sleep(gap)
print("sent", n, flush=True)
time.sleep(0.3)
"#;

/// Bytes as the lower-case hex [`STRANGER_UDP_SENDER`] reads.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
