//! Shared by the teleop_task_* process tests: one of the paper's tasks as a
//! committed touch trace (`models/traces/`, made by the `task_traces_abc`
//! example) replayed through UDP into `dexctl teleop` on the emulated set
//! of the task's world, with the trace's `[teleop]` table; what the world
//! and the arm did is collected for the test to judge.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use dex_runtime::ipc::Ipc;
use dex_tests::{EmulatedSet, Proc, free_udp_port, project_path, wait_until};
use shm_layout::arm::ArmState;
use shm_layout::emu::{ObjectState, WorldState};
use shm_layout::services;
use supervisor::teleop::trace::{load_trace, replay};

/// What a task run left behind.
pub struct TaskRun {
    /// The world once the objects came to rest after the trace ended.
    pub world: WorldState,
    /// The arm's wrist position (base_link, m) through the run, as
    /// `arm/state` reported it.
    pub wrist_m: Vec<[f64; 3]>,
    /// Per object, the highest its bottom-face centre went (base_link z,
    /// m) and the fingers that held it at some time (`held_by` bits ORed),
    /// from `emu/world` sampled through the run.
    pub peaks: BTreeMap<String, (f64, u8)>,
    /// The mapper's per-cycle JSON lines.
    pub cycles: Vec<serde_json::Value>,
    /// The mapper's stderr.
    pub stderr: String,
}

impl TaskRun {
    /// An object of the world by name.
    pub fn object(&self, name: &str) -> &ObjectState {
        let n = self.world.n_objects as usize;
        self.world.objects[..n]
            .iter()
            .find(|o| o.name.as_str() == name)
            .unwrap_or_else(|| panic!("no object {name:?} in the world"))
    }

    /// The names of the objects `name` touches now (the world's judgement).
    pub fn touching(&self, name: &str) -> Vec<String> {
        let bits = self.object(name).touching;
        (0..self.world.n_objects as usize)
            .filter(|j| bits & (1 << j) != 0)
            .map(|j| self.world.objects[j].name.as_str().to_string())
            .collect()
    }

    /// Every object's position, mm, for assertion messages.
    pub fn positions(&self) -> String {
        let n = self.world.n_objects as usize;
        self.world.objects[..n]
            .iter()
            .map(|o| {
                let p = o.position_m.map(|v| v * 1e3);
                format!(
                    "{} ({:.1}, {:.1}, {:.1}) mm{}{}",
                    o.name.as_str(),
                    p[0],
                    p[1],
                    p[2],
                    if o.held_by != 0 { " held" } else { "" },
                    if o.touched_by_robot != 0 {
                        " touched"
                    } else {
                        ""
                    }
                )
            })
            .collect::<Vec<_>>()
            .join("; ")
    }

    /// Cycles in which the control region scrolled (the task scripts keep
    /// every finger off the surface's margins, so none should).
    pub fn scrolled(&self) -> usize {
        self.cycles
            .iter()
            .filter(|l| !l["scrolling"].is_null())
            .count()
    }

    /// How many cycles held for each reason (and moved), for messages.
    pub fn holds(&self) -> String {
        let mut holds = std::collections::BTreeMap::<String, usize>::new();
        for l in &self.cycles {
            let k = match l["hold"].as_str() {
                Some(h) => h.to_string(),
                None if l["moved"] == true => "moved".to_string(),
                None => "-".to_string(),
            };
            *holds.entry(k).or_default() += 1;
        }
        format!("{holds:?}")
    }
}

fn newest<T: Copy + std::fmt::Debug + iceoryx2::prelude::ZeroCopySend>(
    sub: &iceoryx2::port::subscriber::Subscriber<dex_runtime::ipc::IpcService, T, ()>,
) -> Option<T> {
    let mut last = None;
    while let Ok(Some(s)) = sub.receive() {
        last = Some(*s);
    }
    last
}

/// Runs task `trace` (a path in the project, e.g. `models/traces/task_c.trace`)
/// on the set of `world`, `dexctl teleop` configured by `config`.
pub fn run_task(tag: &str, world: &str, trace: &str, config: &str) -> TaskRun {
    run_task_with(tag, world, trace, Some(config))
}

/// [`run_task`], with the mapper's defaults when `config` is `None`.
pub fn run_task_with(tag: &str, world: &str, trace: &str, config: Option<&str>) -> TaskRun {
    let records = load_trace(&project_path(trace)).expect("the committed trace");
    let set = EmulatedSet::up(tag, world);
    let dir = tempfile::tempdir().expect("tmp");
    let port = free_udp_port();
    let addr = format!("127.0.0.1:{port}");
    let mut args = vec![
        "teleop".to_string(),
        "--tuio".into(),
        addr.clone(),
        "--json".into(),
    ];
    if let Some(c) = config {
        args.extend([
            "--config".to_string(),
            project_path(c).display().to_string(),
        ]);
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut teleop = Proc::spawn("dexctl", &args, &set.prefix, dir.path());
    assert!(
        wait_until(Duration::from_secs(20), || teleop
            .stdout()
            .contains("clutch open")),
        "no mapper cycles: {}",
        teleop.stderr()
    );
    let ipc = Ipc::open("teleop_task_test", &set.prefix).expect("ipc");
    let world_sub = ipc
        .subscriber::<WorldState>(&services::EMU_WORLD)
        .expect("emu/world");
    let arm_sub = ipc
        .subscriber::<ArmState>(&services::ARM_STATE)
        .expect("arm/state");

    let done = Arc::new(AtomicBool::new(false));
    let replay_err = Arc::new(Mutex::new(None));
    let sender = {
        let (done, err) = (done.clone(), replay_err.clone());
        let to = addr.parse().expect("addr");
        std::thread::spawn(move || {
            if let Err(e) = replay(&records, to) {
                *err.lock().unwrap() = Some(e.to_string());
            }
            done.store(true, Ordering::SeqCst);
        })
    };
    let mut wrist_m = Vec::new();
    let mut peaks = BTreeMap::<String, (f64, u8)>::new();
    let mut track = |w: &WorldState| {
        let n = (w.n_objects as usize).min(w.objects.len());
        for o in &w.objects[..n] {
            let p = peaks
                .entry(o.name.as_str().to_string())
                .or_insert((f64::NEG_INFINITY, 0));
            p.0 = p.0.max(o.position_m[2]);
            p.1 |= o.held_by;
        }
    };
    while !done.load(Ordering::SeqCst) {
        if let Some(a) = newest(&arm_sub) {
            wrist_m.push(a.wrist_m);
        }
        if let Some(w) = newest(&world_sub) {
            track(&w);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    sender.join().expect("replay thread");
    if let Some(e) = replay_err.lock().unwrap().take() {
        panic!("replay: {e}");
    }
    // The objects come to rest: two samples 0.3 s apart agree within 0.1 mm.
    let mut last: Option<WorldState> = None;
    let mut settled = None;
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(300));
        if let Some(a) = newest(&arm_sub) {
            wrist_m.push(a.wrist_m);
        }
        let Some(w) = newest(&world_sub) else {
            continue;
        };
        track(&w);
        if let Some(prev) = last {
            let n = w.n_objects as usize;
            let still = (0..n).all(|i| {
                (0..3).all(|k| {
                    (w.objects[i].position_m[k] - prev.objects[i].position_m[k]).abs() < 1e-4
                })
            });
            if still {
                settled = Some(w);
                break;
            }
        }
        last = Some(w);
    }
    teleop.signal(nix::sys::signal::Signal::SIGINT);
    assert!(
        teleop
            .wait_exit(Duration::from_secs(10))
            .is_some_and(|s| s.success()),
        "dexctl teleop did not stop cleanly: {}",
        teleop.stderr()
    );
    // To look into a run: DEX_TASK_CYCLES=FILE keeps the mapper's cycles.
    if let Some(path) = std::env::var_os("DEX_TASK_CYCLES") {
        std::fs::write(&path, teleop.stdout()).expect("write DEX_TASK_CYCLES");
    }
    let world = settled.unwrap_or_else(|| panic!("the objects never came to rest: {last:?}"));
    let cycles = teleop
        .stdout()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    TaskRun {
        world,
        wrist_m,
        peaks,
        cycles,
        stderr: teleop.stderr(),
    }
}
