//! The tactile board is unplugged while a pad is pressed: `tactile/scan`
//! says so at once — link down, no contact on any pad — instead of
//! repeating the last contact, and keeps saying it while the board is gone.

use std::os::fd::AsRawFd;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use dex_runtime::ipc::Ipc;
use dex_tests::{PrefixGuard, Proc, unique_prefix, wait_until};
use hw_emu::tactile_board::{self, BoardConfig, BoardError, PadImages, PadSource};
use serialport::{SerialPort, TTYPort};
use shm_layout::services;
use shm_layout::tactile::TactileScan;

#[derive(Debug, Clone)]
struct Finger(Arc<AtomicBool>);

#[derive(Debug, Clone, Copy)]
struct Scene(bool);

impl PadSource for Finger {
    type Scene = Scene;
    fn pad_scene(&self) -> Scene {
        Scene(self.0.load(Ordering::SeqCst))
    }
}

impl PadImages for Scene {
    fn pad_depth(&self, finger: usize) -> [[f32; 16]; 16] {
        let mut d = [[0.0; 16]; 16];
        if self.0 && finger == 1 {
            for row in d.iter_mut().skip(5).take(5) {
                for v in row.iter_mut().skip(5).take(5) {
                    *v = 0.002;
                }
            }
        }
        d
    }
}

struct Board {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<Result<(), BoardError>>,
}

fn board_at(link: &Path, press: Arc<AtomicBool>) -> Board {
    let (master, slave) = TTYPort::pair().expect("pty pair");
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
    std::os::unix::fs::symlink(&target, link).expect("symlink");
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let thread = std::thread::spawn(move || {
        tactile_board::serve(
            master,
            Arc::new(Mutex::new(Finger(press))),
            &s,
            BoardConfig::default(),
        )
    });
    Board { stop, thread }
}

#[test]
fn an_unplugged_board_is_published_at_once_as_link_down_without_contact() {
    let prefix = unique_prefix("tactdown");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().expect("temp dir");
    let link = dir.path().join("tactile");
    let press = Arc::new(AtomicBool::new(false));
    let board = board_at(&link, press.clone());
    let ctl = Proc::spawn(
        "tactile_ctl",
        &["--port", link.to_str().expect("utf-8"), "--rate", "100"],
        &prefix,
        dir.path(),
    );
    let ipc = Ipc::open("tactile_down_test", &prefix).expect("ipc");
    let scans = ipc
        .subscriber::<TactileScan>(&services::TACTILE_SCAN)
        .expect("subscriber");
    let mut last: Option<TactileScan> = None;
    let poll = |last: &mut Option<TactileScan>| {
        while let Ok(Some(s)) = scans.receive() {
            *last = Some(*s);
        }
    };
    assert!(
        wait_until(Duration::from_secs(20), || {
            poll(&mut last);
            last.is_some_and(|s| s.link_up == 1 && s.seq > 30)
        }),
        "no scans: {:?}\n{}",
        last.map(|s| s.seq),
        ctl.stderr()
    );
    press.store(true, Ordering::SeqCst);
    assert!(
        wait_until(Duration::from_secs(5), || {
            poll(&mut last);
            last.is_some_and(|s| s.pads[1].contact == 1)
        }),
        "no contact on pad 1"
    );

    // Unplug.
    board.stop.store(true, Ordering::SeqCst);
    assert!(board.thread.join().expect("board thread").is_ok());
    let unplugged = Instant::now();
    assert!(
        wait_until(Duration::from_secs(2), || {
            poll(&mut last);
            last.is_some_and(|s| s.link_up == 0)
        }),
        "no link-down scan; stderr:\n{}",
        ctl.stderr()
    );
    let took = unplugged.elapsed();
    let s = last.expect("a scan");
    assert!(
        s.pads.iter().all(|p| p.contact == 0),
        "contact while unplugged"
    );
    assert!(
        took < Duration::from_millis(500),
        "the loss took {took:?} to show"
    );
    // And it stays said: fresh link-down samples keep coming.
    let seen_at = s.publish_ns;
    assert!(
        wait_until(Duration::from_secs(2), || {
            poll(&mut last);
            last.is_some_and(|s| s.link_up == 0 && s.publish_ns > seen_at)
        }),
        "the loss is not republished"
    );
}
