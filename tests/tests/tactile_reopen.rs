//! The tactile board goes away and comes back, as when hw_emu restarts: the
//! PTY behind the link path closes, tactile_ctl reports itself degraded
//! with the reason, and when a new PTY appears at the same path it reopens
//! it, tares and starts the new board, and publishes again.

use std::os::fd::AsRawFd;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use dex_runtime::ipc::Ipc;
use dex_tests::{PrefixGuard, Proc, unique_prefix, wait_until};
use hw_emu::tactile_board::{self, BoardConfig, BoardError, PadImages, PadSource};
use nix::sys::signal::Signal;
use serialport::{SerialPort, TTYPort};
use shm_layout::health::{Health, ProcessState};
use shm_layout::services;
use shm_layout::tactile::TactileScan;

#[derive(Debug, Clone, Copy)]
struct Nothing;

impl PadSource for Nothing {
    type Scene = Nothing;
    fn pad_scene(&self) -> Nothing {
        Nothing
    }
}

impl PadImages for Nothing {
    fn pad_depth(&self, _finger: usize) -> [[f32; 16]; 16] {
        [[0.0; 16]; 16]
    }
}

struct Board {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<Result<(), BoardError>>,
}

/// A board on a new PTY whose slave is linked at `link`.
fn board_at(link: &Path, seed: u64) -> Board {
    let (master, slave) = TTYPort::pair().expect("pty pair");
    // posix_openpt gives no O_CLOEXEC: without it tactile_ctl, spawned by
    // this process, would inherit the master and keep the PTY alive.
    // SAFETY: F_SETFD on a descriptor we own changes only its flags.
    unsafe {
        nix::libc::fcntl(
            master.as_raw_fd(),
            nix::libc::F_SETFD,
            nix::libc::FD_CLOEXEC,
        )
    };
    let target = slave.name().expect("slave name");
    drop(slave);
    let _ = std::fs::remove_file(link);
    std::os::unix::fs::symlink(&target, link).expect("symlink");
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let mut config = BoardConfig::default();
    config.sensor.seed = seed;
    let thread = std::thread::spawn(move || {
        tactile_board::serve(master, Arc::new(Mutex::new(Nothing)), &s, config)
    });
    Board { stop, thread }
}

impl Board {
    fn power_off(self) {
        self.stop.store(true, Ordering::Relaxed);
        assert!(self.thread.join().expect("board thread").is_ok());
    }
}

#[test]
fn tactile_ctl_reopens_the_link_when_the_board_comes_back() {
    let prefix = unique_prefix("tactreopen");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("temp dir");
    let link = dir.path().join("tactile");
    let board = board_at(&link, 1);
    let mut ctl = Proc::spawn(
        "tactile_ctl",
        &[
            "--port",
            link.to_str().expect("utf-8 path"),
            "--rate",
            "100",
        ],
        &prefix,
        dir.path(),
    );
    let ipc = Ipc::open("tactile_test", &prefix).expect("ipc");
    let scans = ipc
        .subscriber::<TactileScan>(&services::TACTILE_SCAN)
        .expect("subscriber");
    let health = ipc
        .subscriber::<Health>(&services::SYSTEM_HEALTH)
        .expect("health subscriber");
    let mut state = (ProcessState::Starting, String::new());
    let poll_health = |state: &mut (ProcessState, String)| {
        while let Ok(Some(h)) = health.receive() {
            if h.process.as_str() == "tactile_ctl"
                && let Ok(s) = ProcessState::try_from(h.state)
            {
                *state = (s, h.fault_text.as_str().to_string());
            }
        }
    };
    let mut last_seq = 0;
    let poll_scans = |last: &mut u32| {
        let mut n = 0;
        while let Ok(Some(s)) = scans.receive() {
            *last = s.seq;
            n += 1;
        }
        n
    };

    assert!(
        wait_until(Duration::from_secs(20), || {
            poll_health(&mut state);
            poll_scans(&mut last_seq);
            state.0 == ProcessState::Healthy && last_seq > 20
        }),
        "not healthy with scans: {state:?}, seq {last_seq}\n{}",
        ctl.stderr()
    );

    // The board goes away: tactile_ctl says so and keeps running.
    board.power_off();
    assert!(
        wait_until(Duration::from_secs(10), || {
            poll_health(&mut state);
            state.0 == ProcessState::Degraded
        }),
        "{state:?}"
    );
    assert!(state.1.contains("tactile"), "fault text: {:?}", state.1);
    let _ = poll_scans(&mut last_seq);
    let before = last_seq;
    assert!(before > 20);

    // A new board at the same path: scans resume, numbered from 1 again.
    let board = board_at(&link, 2);
    let mut renumbered = false;
    assert!(
        wait_until(Duration::from_secs(20), || {
            poll_health(&mut state);
            let n = poll_scans(&mut last_seq);
            if n > 0 && last_seq < before {
                renumbered = true;
            }
            state.0 == ProcessState::Healthy && renumbered
        }),
        "did not come back: {state:?}, seq {last_seq} (before {before})\n{}",
        ctl.stderr()
    );
    assert!(ctl.child.try_wait().expect("try_wait").is_none());

    ctl.signal(Signal::SIGTERM);
    let status = ctl
        .wait_exit(Duration::from_secs(10))
        .expect("tactile_ctl exits");
    assert!(status.success(), "{}", ctl.stderr());
    board.power_off();
}
