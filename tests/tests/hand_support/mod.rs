//! Shared set-up of the hand tests: the real hand_ctl binary on one end of a
//! cannelloni (UDP, loopback) hand bus and the finger-node emulator on the
//! other, run in the test process over a real `World` (the code hw_emu runs),
//! so tests can assert what the emulator measured: joint angles, tendon
//! tensions, contact depths, when the watchdog tripped.
#![allow(dead_code)]

use std::f64::consts::PI;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use dex_runtime::ipc::Ipc;
use dex_tests::{PrefixGuard, Proc, free_udp_port, unique_prefix, wait_until};
use hw_emu::finger_nodes::{self, Handle, NodeReport};
use hw_emu::world::World;
use kinematics::Robot;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use shm_layout::hand::{HandCommand, HandState, RequestStatus};
use shm_layout::services;

/// The workspace's models directory.
pub fn models() -> PathBuf {
    dex_tests::project_path("models")
}

/// The shipped robot model.
pub fn robot() -> Robot {
    Robot::from_urdf_file(&models().join("dexhand_puma560.urdf")).expect("robot model")
}

/// A shipped world file on the shipped robot.
pub fn world(name: &str) -> World {
    hw_emu::process::load_world(
        &models().join("worlds").join(name),
        &models().join("dexhand_puma560.urdf"),
    )
    .expect("world")
}

/// Where thumb and index pinch, in the palm frame (m).
pub const PINCH_IN_PALM: [f64; 3] = [0.03, -0.0225, 0.195];
/// Arm joints away from singularities, for the arm IK to start from.
pub const ARM_SEED: [f64; 6] = [0.2, 0.3, -2.9, 0.0, -0.3, 0.0];

/// Arm joints that put the palm pointing straight down with the pinch point
/// at `at` (base frame): damped least squares on the six arm joints.
pub fn arm_over(robot: &Robot, at: Vector3<f64>) -> [f64; 6] {
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI);
    let target = Isometry3::from_parts(
        Translation3::from(at - down * Vector3::from(PINCH_IN_PALM)),
        down,
    );
    let mut seed = vec![0.0; robot.dof()];
    seed[..6].copy_from_slice(&ARM_SEED);
    robot
        .palm_ik(&target, &seed)
        .unwrap_or_else(|e| panic!("arm over {at}: {e}"))
}

/// hand_ctl and the finger nodes of one test.
pub struct HandRig {
    pub prefix: String,
    pub dir: tempfile::TempDir,
    pub hand: Option<Proc>,
    pub world: Arc<Mutex<World>>,
    pub nodes: Handle,
    pub ipc: Ipc,
    state: iceoryx2::port::subscriber::Subscriber<dex_runtime::ipc::IpcService, HandState, ()>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<Result<(), finger_nodes::FingerNodeError>>>,
    pub candump: PathBuf,
    /// hand_ctl's arguments, for [`HandRig::restart_hand`].
    args: Vec<String>,
    /// hand_ctl's and the finger nodes' UDP ports on loopback.
    pub host_port: u16,
    pub node_port: u16,
    _guard: PrefixGuard,
}

impl HandRig {
    /// Starts the finger nodes over `world` (fingers at `initial`, rad) and
    /// hand_ctl with `extra` arguments; waits for the first `hand/state`.
    pub fn start(world: World, initial: [[f64; 4]; 4], extra: &[&str]) -> HandRig {
        Self::start_at(250.0, world, initial, extra)
    }

    /// As [`HandRig::start`] at servo rate `rate_hz`. Tests with many contacts
    /// run at 100 Hz: a debug build's world step takes several ms with contacts.
    pub fn start_at(rate_hz: f64, world: World, initial: [[f64; 4]; 4], extra: &[&str]) -> HandRig {
        Self::start_with(rate_hz, world, initial, extra, |_| {})
    }

    /// As [`HandRig::start_at`], with the finger nodes' configuration
    /// changed by `tweak` first (nodes that disagree with the model).
    pub fn start_with(
        rate_hz: f64,
        world: World,
        initial: [[f64; 4]; 4],
        extra: &[&str],
        tweak: impl FnOnce(&mut finger_nodes::Config),
    ) -> HandRig {
        let prefix = unique_prefix("hand");
        let guard = PrefixGuard(prefix.clone());
        let dir = tempfile::tempdir().expect("tmp");
        let (a, b) = (free_udp_port(), free_udp_port());
        let host_bus = format!("cannelloni:127.0.0.1:{a}@127.0.0.1:{b}");
        let node_bus = format!("cannelloni:127.0.0.1:{b}@127.0.0.1:{a}");
        let world = Arc::new(Mutex::new(world));
        let mut config = finger_nodes::Config::new(rate_hz, Some(&robot()));
        config.initial_rad = initial;
        tweak(&mut config);
        let nodes = config.handle.clone();
        let stop = Arc::new(AtomicBool::new(false));
        let bus = finger_nodes::NodeBus::open(&node_bus).expect("node bus");
        let thread = {
            let (world, stop) = (world.clone(), stop.clone());
            std::thread::spawn(move || {
                // Like the real nodes, the emulator must answer within the cycle even on a
                // loaded machine: ask for SCHED_FIFO (best effort; it works as root).
                let param = libc::sched_param { sched_priority: 60 };
                // SAFETY: plain system call on the calling thread with a valid sched_param.
                let _ = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
                finger_nodes::serve(bus, world, config, &stop)
            })
        };
        let candump = dir.path().join("bus.log");
        let models = models();
        let mut args = vec![
            "--bus".to_string(),
            host_bus,
            "--model".to_string(),
            models.join("dexhand_puma560.urdf").display().to_string(),
            "--poses".to_string(),
            models.join("poses.toml").display().to_string(),
            "--candump".to_string(),
            candump.display().to_string(),
            "--rate-hz".to_string(),
            rate_hz.to_string(),
        ];
        args.extend(extra.iter().map(|s| s.to_string()));
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        let hand = Proc::spawn("hand_ctl", &argv, &prefix, dir.path());
        let ipc = Ipc::open("hand_test", &prefix).expect("ipc");
        let state = ipc
            .subscriber::<HandState>(&services::HAND_STATE)
            .expect("hand/state");
        let rig = HandRig {
            prefix,
            dir,
            hand: Some(hand),
            world,
            nodes,
            ipc,
            state,
            stop,
            thread: Some(thread),
            candump,
            args,
            host_port: a,
            node_port: b,
            _guard: guard,
        };
        assert!(
            wait_until(Duration::from_secs(20), || rig
                .latest()
                .is_some_and(|s| s.cycle > 10)),
            "no hand/state from hand_ctl; stderr:\n{}",
            rig.stderr()
        );
        rig
    }

    /// Kills hand_ctl (SIGKILL, as a crash would) and starts it again with
    /// the same arguments on the same bus.
    pub fn restart_hand(&mut self) {
        if let Some(mut h) = self.hand.take() {
            h.signal(nix::sys::signal::Signal::SIGKILL);
            let _ = h.wait_exit(Duration::from_secs(3));
        }
        let argv: Vec<&str> = self.args.iter().map(String::as_str).collect();
        self.hand = Some(Proc::spawn(
            "hand_ctl",
            &argv,
            &self.prefix,
            self.dir.path(),
        ));
    }

    /// hand_ctl's stderr so far.
    pub fn stderr(&self) -> String {
        self.hand.as_ref().map(|h| h.stderr()).unwrap_or_default()
    }

    /// The newest `hand/state` sample, if any arrived since the last call.
    pub fn latest(&self) -> Option<HandState> {
        let mut last = None;
        while let Ok(Some(s)) = self.state.receive() {
            last = Some(*s);
        }
        last
    }

    /// Waits for the next `hand/state` sample.
    pub fn next_state(&self) -> HandState {
        let mut got = None;
        assert!(
            wait_until(Duration::from_secs(5), || {
                got = self.latest();
                got.is_some()
            }),
            "hand/state stopped; stderr:\n{}",
            self.stderr()
        );
        got.expect("state")
    }

    /// Sends a request and waits for its outcome (as `dexctl hand` does).
    pub fn send(&self, cmd: HandCommand, timeout_s: f64) -> RequestStatus {
        match hand_ctl::cli::send_and_wait(&self.prefix, cmd, Duration::from_secs_f64(timeout_s)) {
            Ok(s) => s,
            Err(e) => panic!("{e:#}; hand_ctl stderr:\n{}", self.stderr()),
        }
    }

    /// The emulated nodes as the emulator sees them.
    pub fn emu(&self) -> [NodeReport; 4] {
        self.nodes.reports()
    }

    /// Deepest penetration of any finger link into anything (m).
    pub fn deepest_contact_m(&self) -> f64 {
        let w = self.world.lock().expect("world");
        w.contacts().iter().map(|c| c.depth_m).fold(0.0, f64::max)
    }

    /// Stops the emulator thread and returns what it returned.
    pub fn stop_nodes(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            match t.join() {
                Ok(r) => r.expect("finger nodes"),
                Err(_) => panic!("finger node thread panicked"),
            }
        }
    }
}

impl Drop for HandRig {
    fn drop(&mut self) {
        if let Some(mut h) = self.hand.take() {
            h.signal(nix::sys::signal::Signal::SIGTERM);
            let _ = h.wait_exit(Duration::from_secs(3));
        }
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Whether finger `f`'s tactile pad touches something: a contact on the
/// finger's distal link, which carries the pad (cheap enough to run beside
/// the emulator, unlike rendering the pad image in a debug build).
pub fn pad_touches(w: &World, f: usize) -> bool {
    w.contacts()
        .iter()
        .any(|c| c.finger == f && w.hand().links[c.link].name.contains("distal"))
}

/// Degrees to rad for a finger's four joints.
pub fn deg(v: [f64; 4]) -> [f64; 4] {
    v.map(f64::to_radians)
}
