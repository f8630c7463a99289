//! The paper's sliding tasks, judged by the world: the emulated set runs
//! the task's world (`dexctl up --world`), `dexctl teleop` runs the mapper,
//! and the task's committed touch trace (`models/traces/`, made by
//! `cargo run -p supervisor --example task_traces`) is replayed into it
//! through UDP in real time. The test then reads `emu/world`: the block
//! must rest on the table, held by no finger, within 1 cm of the target
//! the world file names.

use std::time::{Duration, Instant};

use dex_runtime::ipc::Ipc;
use dex_tests::{EmulatedSet, Proc, free_udp_port, project_path, wait_until};
use shm_layout::emu::{ObjectState, WorldState};
use shm_layout::services;
use supervisor::teleop::trace::{load_trace, replay};

/// Where the block must end (bottom-face centre, base_link x, y, m).
const TARGET: [f64; 2] = [0.50, 0.10];
/// How close it must rest (m).
const TOLERANCE_M: f64 = 0.01;

/// The newest `emu/world` sample's object `name`.
fn block(
    sub: &iceoryx2::port::subscriber::Subscriber<dex_runtime::ipc::IpcService, WorldState, ()>,
    name: &str,
) -> Option<ObjectState> {
    let mut last = None;
    while let Ok(Some(w)) = sub.receive() {
        let n = (w.n_objects as usize).min(w.objects.len());
        last = w.objects[..n]
            .iter()
            .find(|o| o.name.as_str() == name)
            .copied();
    }
    last
}

/// Runs `trace` into `dexctl teleop` on the set of `world`; returns where
/// the block came to rest and a summary of the mapper's holds.
fn slide(tag: &str, world: &str, trace: &str) -> (ObjectState, String) {
    let set = EmulatedSet::up(tag, world);
    let dir = tempfile::tempdir().expect("tmp");
    let addr = format!("127.0.0.1:{}", free_udp_port());
    let mut teleop = Proc::spawn(
        "dexctl",
        &["teleop", "--tuio", &addr, "--json"],
        &set.prefix,
        dir.path(),
    );
    assert!(
        wait_until(Duration::from_secs(20), || teleop
            .stdout()
            .contains("clutch open")),
        "no mapper cycles: {}",
        teleop.stderr()
    );
    let ipc = Ipc::open("slide_test", &set.prefix).expect("ipc");
    let world_sub = ipc
        .subscriber::<WorldState>(&services::EMU_WORLD)
        .expect("emu/world");
    let records = load_trace(&project_path(trace)).expect("the committed trace");
    replay(&records, addr.parse().expect("addr")).expect("replay");
    // At rest: on the table, held by nobody, still for half a second.
    let mut rest: Option<(Instant, [f64; 3])> = None;
    let mut last = None;
    let settled = wait_until(Duration::from_secs(10), || {
        let Some(b) = block(&world_sub, "block") else {
            return false;
        };
        last = Some(b);
        let still = b.on_table == 1 && b.held_by == 0;
        match rest {
            Some((since, at))
                if still && (0..3).all(|k| (b.position_m[k] - at[k]).abs() < 1e-4) =>
            {
                since.elapsed() > Duration::from_millis(500)
            }
            _ => {
                rest = still.then(|| (Instant::now(), b.position_m));
                false
            }
        }
    });
    teleop.signal(nix::sys::signal::Signal::SIGINT);
    let _ = teleop.wait_exit(Duration::from_secs(5));
    let mut holds = std::collections::BTreeMap::<String, usize>::new();
    for l in teleop.stdout().lines() {
        if let Ok(v) = serde_json::from_str::<serde_json::Value>(l) {
            let key = v["hold"]
                .as_str()
                .or(v["eased"].as_str().map(|_| "eased"))
                .unwrap_or("moved")
                .to_string();
            *holds.entry(key).or_default() += 1;
        }
    }
    let b = last.expect("emu/world shows the block");
    assert!(
        settled,
        "the block never came to rest: {b:?}; mapper cycles {holds:?}"
    );
    (b, format!("{holds:?}"))
}

fn assert_on_target(b: &ObjectState, cycles: &str) {
    let [x, y, _] = b.position_m;
    let d = (x - TARGET[0]).hypot(y - TARGET[1]);
    assert!(
        d < TOLERANCE_M,
        "the block rests at ({x:.4}, {y:.4}) m, {:.1} mm from the target ({}, {}); \
         it started at (0.50, -0.10); mapper cycles {cycles}",
        d * 1e3,
        TARGET[0],
        TARGET[1]
    );
}

#[test]
fn pinning_slides_the_block_to_within_a_centimetre_of_the_target() {
    let (b, cycles) = slide(
        "slpin",
        "models/worlds/slide_pin.toml",
        "models/traces/slide_pin.trace",
    );
    assert_on_target(&b, &cycles);
}

#[test]
fn gathering_slides_the_block_to_within_a_centimetre_of_the_target() {
    let (b, cycles) = slide(
        "slgat",
        "models/worlds/slide_gather.toml",
        "models/traces/slide_gather.trace",
    );
    assert_on_target(&b, &cycles);
}
