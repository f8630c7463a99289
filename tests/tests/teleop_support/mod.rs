//! Shared by the teleoperation process tests that drive `dexctl teleop`
//! from outside: the mapper on a free loopback port of an emulated set with
//! its per-cycle JSON, where the hand's own fingertips map on the surface,
//! and the hand's joints as `hand/state` shows them.
#![allow(dead_code)] // each test file uses its part

use std::net::SocketAddr;
use std::path::Path;
use std::time::Duration;

use dex_runtime::ipc::{Ipc, IpcService};
use dex_tests::{EmulatedSet, Proc, free_udp_port, wait_until};
use iceoryx2::port::subscriber::Subscriber;
use serde_json::Value;
use shm_layout::hand::HandState;
use shm_layout::services;

/// The default control region (`teleop.region_size_m`), m: across the
/// surface (its x, along base −y) and up it (its −y, along base +x).
const REGION_M: [f64; 2] = [0.3, 0.2];

/// `dexctl teleop --json` listening on a free loopback port.
pub struct Teleop {
    pub proc: Proc,
    pub addr: SocketAddr,
}

impl Teleop {
    /// Starts the mapper on `set` and waits until it cycles (holding with
    /// its clutch open).
    pub fn start(set: &EmulatedSet, dir: &Path) -> Teleop {
        let addr: SocketAddr = format!("127.0.0.1:{}", free_udp_port())
            .parse()
            .expect("addr");
        let proc = Proc::spawn(
            "dexctl",
            &["teleop", "--tuio", &addr.to_string(), "--json"],
            &set.prefix,
            dir,
        );
        assert!(
            wait_until(Duration::from_secs(15), || proc
                .stdout()
                .contains("clutch open")),
            "no mapper cycles: {}",
            proc.stderr()
        );
        Teleop { proc, addr }
    }

    /// Every JSON line printed so far.
    pub fn lines(&self) -> Vec<Value> {
        self.proc
            .stdout()
            .lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect()
    }

    /// The newest JSON line.
    pub fn last(&self) -> Option<Value> {
        let out = self.proc.stdout();
        out.lines().rev().find_map(|l| serde_json::from_str(l).ok())
    }

    /// Waits (up to 30 s) until the mapper has applied `frames` TUIO
    /// frames; otherwise the newest line's `tuio` member, for the message.
    pub fn wait_frames(&self, frames: u64) -> Result<(), String> {
        let applied = wait_until(Duration::from_secs(30), || {
            self.last()
                .is_some_and(|l| l["tuio"]["frames"].as_u64() == Some(frames))
        });
        if applied {
            return Ok(());
        }
        Err(self
            .last()
            .map_or("no line".into(), |l| l["tuio"].to_string()))
    }

    /// Whether the process still runs.
    pub fn running(&mut self) -> bool {
        matches!(self.proc.child.try_wait(), Ok(None))
    }

    /// SIGINT; asserts it exits cleanly; returns every JSON line.
    pub fn stop(mut self) -> (Vec<Value>, String) {
        self.proc.signal(nix::sys::signal::Signal::SIGINT);
        let status = self.proc.wait_exit(Duration::from_secs(10));
        assert!(
            status.is_some_and(|s| s.success()),
            "dexctl teleop did not exit cleanly ({status:?}): {}",
            self.proc.stderr()
        );
        (self.lines(), self.proc.stderr())
    }
}

/// Where each fingertip of a cycle line (`tips_m`) lies on the surface,
/// normalized (x right, y down), in the default region centred on
/// `origin_xy_m` (yaw 0: up is base +x, right is base −y).
pub fn surface_of_tips(line: &Value) -> [[f32; 2]; 4] {
    let ox = line["origin_xy_m"][0].as_f64().expect("origin x");
    let oy = line["origin_xy_m"][1].as_f64().expect("origin y");
    std::array::from_fn(|f| {
        let x = line["tips_m"][f][0].as_f64().expect("tip x");
        let y = line["tips_m"][f][1].as_f64().expect("tip y");
        [
            (0.5 - (y - oy) / REGION_M[0]) as f32,
            (0.5 - (x - ox) / REGION_M[1]) as f32,
        ]
    })
}

/// The `tuio` member of a cycle line: a counter of bad input by name.
pub fn counter(line: &Value, name: &str) -> u64 {
    line["tuio"]["counters"][name]
        .as_u64()
        .unwrap_or_else(|| panic!("no counter {name} in {}", line["tuio"]))
}

/// The registered fingers of a cycle line: (finger, source, session).
pub fn fingers(line: &Value) -> Vec<(String, String, i64)> {
    line["tuio"]["fingers"]
        .as_array()
        .expect("tuio.fingers")
        .iter()
        .map(|f| {
            (
                f["finger"].as_str().expect("finger").to_string(),
                f["source"].as_str().expect("source").to_string(),
                f["session"].as_i64().expect("session"),
            )
        })
        .collect()
}

/// The current fseq of source `name` in a cycle line.
pub fn source_fseq(line: &Value, name: &str) -> Option<i64> {
    line["tuio"]["sources"]
        .as_array()?
        .iter()
        .find(|s| s["name"] == name)?["fseq"]
        .as_i64()
}

/// The hand's joints as `hand/state` shows them.
pub struct HandWatch {
    sub: Subscriber<IpcService, HandState, ()>,
    last: Option<HandState>,
    _ipc: Ipc,
}

impl HandWatch {
    /// Subscribes on the set's prefix and waits for a first state.
    pub fn open(prefix: &str) -> HandWatch {
        let ipc = Ipc::open("teleop_test_hand", prefix).expect("ipc");
        let sub = ipc
            .subscriber::<HandState>(&services::HAND_STATE)
            .expect("hand/state");
        let mut h = HandWatch {
            sub,
            last: None,
            _ipc: ipc,
        };
        assert!(
            wait_until(Duration::from_secs(5), || h.newest().is_some()),
            "no hand/state"
        );
        h
    }

    /// The newest state.
    pub fn newest(&mut self) -> Option<HandState> {
        while let Ok(Some(s)) = self.sub.receive() {
            self.last = Some(*s);
        }
        self.last
    }

    /// Measured joints of finger `f`, rad.
    pub fn joints(&mut self, f: usize) -> [f64; 4] {
        self.newest().expect("hand/state").joint_rad[f]
    }

    /// Commanded (desired) joints of finger `f`, rad.
    pub fn desired(&mut self, f: usize) -> [f64; 4] {
        self.newest().expect("hand/state").desired_rad[f]
    }
}

/// Sum of |a − b| over a finger's joints, rad.
pub fn change(a: [f64; 4], b: [f64; 4]) -> f64 {
    a.iter().zip(&b).map(|(x, y)| (x - y).abs()).sum()
}
