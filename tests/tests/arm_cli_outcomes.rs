//! `dexctl arm` against the bridge binary and the emulated controller,
//! judged by the emulated arm's joints: an `ex` client whose program is
//! aborted by another client gets its outcome at once; a client that gives
//! up (its timeout, SIGTERM) aborts what it started and the arm stops,
//! unless `--detach` leaves it running; and an arm_bridge that restarts
//! while a program is pending fails the client at once, naming the restart.

mod arm_common;

use std::path::Path;
use std::time::{Duration, Instant};

use arm_common::{Client, Emu, bridge, command, outcome};
use dex_tests::{PrefixGuard, Proc, run, unique_prefix, wait_until};
use nix::sys::signal::Signal;
use shm_layout::arm::{ArmCommandKind, ArmOutcome};

/// The emulated controller, the bridge on it at SPEED 10, and a client.
struct Rig {
    prefix: String,
    dir: tempfile::TempDir,
    link: std::path::PathBuf,
    emu: Emu,
    bridge: Proc,
    _guard: PrefixGuard,
}

impl Rig {
    fn start(tag: &str) -> Rig {
        let prefix = unique_prefix(tag);
        let guard = PrefixGuard(prefix.clone());
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("arm");
        let emu = Emu::start(&link, &[]);
        let bridge = bridge(&prefix, &link, dir.path());
        let mut c = Client::new(&prefix);
        c.wait_link();
        let s = c.request(
            command(ArmCommandKind::Monitor, "SPEED 10"),
            Duration::from_secs(10),
        );
        assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
        Rig {
            prefix,
            dir,
            link,
            emu,
            bridge,
            _guard: guard,
        }
    }

    fn cli(&self, args: &[&str]) -> Proc {
        let mut argv = vec!["arm"];
        argv.extend_from_slice(args);
        Proc::spawn("dexctl", &argv, &self.prefix, self.dir.path())
    }

    fn dir(&self) -> &Path {
        self.dir.path()
    }

    /// Waits until the arm moves.
    fn wait_moving(&self, cli: &Proc) {
        let q0 = self.emu.q();
        assert!(
            wait_until(Duration::from_secs(10), || self.emu.q() != q0),
            "the arm never moved; dexctl stderr:\n{}\nbridge stderr:\n{}",
            cli.stderr(),
            self.bridge.stderr()
        );
    }

    /// Asserts that the arm stays still for 0.6 s.
    fn assert_still(&self) {
        let q = self.emu.q();
        let t = Instant::now();
        while t.elapsed() < Duration::from_millis(600) {
            assert_eq!(self.emu.q(), q, "the arm went on moving");
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

#[test]
fn an_ex_client_whose_program_is_aborted_gets_its_outcome_at_once() {
    let rig = Rig::start("armexabort");
    let mut ex = rig.cli(&["ex", "move_to_object", "--timeout-s", "60"]);
    rig.wait_moving(&ex);
    let (status, out, err) = run("dexctl", &["arm", "abort"], &rig.prefix);
    assert!(status.success(), "abort: {out}{err}");
    let aborted = Instant::now();
    let status = ex.wait_exit(Duration::from_secs(10)).unwrap_or_else(|| {
        panic!(
            "the ex client still waits {:?} after the ABORT",
            aborted.elapsed()
        )
    });
    assert!(
        aborted.elapsed() < Duration::from_secs(3),
        "the ex client got its outcome only {:?} after the ABORT",
        aborted.elapsed()
    );
    assert!(!status.success(), "an aborted program is a failure");
    let out = ex.stdout();
    assert!(out.contains("arm: failed:"), "{out}{}", ex.stderr());
    assert!(out.contains("Aborted"), "{out}");
    rig.assert_still();
}

#[test]
fn an_arm_client_that_times_out_aborts_its_move_and_the_arm_stops() {
    let rig = Rig::start("armtimeout");
    let mut mv = rig.cli(&["move", "block_place", "--timeout-s", "1.5"]);
    let status = mv
        .wait_exit(Duration::from_secs(10))
        .expect("dexctl arm exits");
    assert!(!status.success());
    let err = mv.stderr();
    assert!(err.contains("has no outcome after 1.5 s"), "{err}");
    assert!(err.contains("cancelled it: ABORT sent"), "{err}");
    rig.assert_still();
    // Short of its target: the ABORT stopped it, not the end of the move.
    let mut c = Client::new(&rig.prefix);
    let s = c.request(
        command(ArmCommandKind::Monitor, "WHERE"),
        Duration::from_secs(10),
    );
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    let target = {
        let mut lib = hw_emu::puma::Library::default();
        lib.load_path(&arm_common::root().join("models/val2"))
            .unwrap();
        lib.locations["block_place"].to_pose().translation.vector
    };
    let reached = arm_bridge::puma560::forward(&rig.emu.q())
        .translation
        .vector;
    assert!((reached - target).norm() > 0.01, "the move had ended");
}

#[test]
fn an_ex_client_stopped_by_sigterm_aborts_its_program() {
    let rig = Rig::start("armsigterm");
    let mut ex = rig.cli(&["ex", "move_to_object", "--timeout-s", "60"]);
    rig.wait_moving(&ex);
    ex.signal(Signal::SIGTERM);
    let status = ex
        .wait_exit(Duration::from_secs(5))
        .expect("dexctl arm exits on SIGTERM");
    assert!(!status.success());
    let err = ex.stderr();
    assert!(err.contains("interrupted (SIGINT/SIGTERM)"), "{err}");
    assert!(err.contains("cancelled it: ABORT sent"), "{err}");
    rig.assert_still();
}

#[test]
fn a_detached_arm_client_that_times_out_leaves_the_move_running() {
    let rig = Rig::start("armdetach");
    let mut mv = rig.cli(&["move", "block_place", "--timeout-s", "1", "--detach"]);
    let status = mv
        .wait_exit(Duration::from_secs(10))
        .expect("dexctl arm exits");
    assert!(!status.success());
    let err = mv.stderr();
    assert!(err.contains("left running (--detach)"), "{err}");
    let q = rig.emu.q();
    assert!(
        wait_until(Duration::from_secs(2), || rig.emu.q() != q),
        "the detached move stopped"
    );
}

#[test]
fn an_arm_bridge_restart_fails_the_pending_ex_client_at_once_naming_it() {
    let mut rig = Rig::start("armrestart");
    let mut ex = rig.cli(&["ex", "move_to_object", "--timeout-s", "60"]);
    rig.wait_moving(&ex);
    let killed = Instant::now();
    rig.bridge.signal(Signal::SIGKILL);
    let _ = rig.bridge.wait_exit(Duration::from_secs(3));
    rig.bridge = bridge(&rig.prefix, &rig.link, rig.dir());
    let status = ex.wait_exit(Duration::from_secs(10)).unwrap_or_else(|| {
        panic!(
            "dexctl arm ex still waits {:?} after arm_bridge restarted",
            killed.elapsed()
        )
    });
    let waited = killed.elapsed();
    assert!(!status.success());
    let err = ex.stderr();
    assert!(err.contains("arm_bridge restarted (epoch"), "{err}");
    assert!(err.contains("the request is lost"), "{err}");
    assert!(
        waited < Duration::from_secs(3),
        "the client failed {waited:?} after the kill"
    );
}
