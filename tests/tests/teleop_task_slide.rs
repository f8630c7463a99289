//! The paper's sliding tasks, judged by the world: the emulated set runs
//! the task's world (`dexctl up --world`), `dexctl teleop` runs the mapper,
//! and the task's committed touch trace (`models/traces/`, made by
//! `cargo run -p supervisor --example task_traces`) is replayed into it
//! through UDP in real time. The test then reads `emu/world`: the block
//! must rest on the table, held by no finger, within 1 cm of the target
//! the world file names.

mod teleop_task_common;

use shm_layout::emu::ObjectState;

/// Where the block must end (bottom-face centre, base_link x, y, m).
const TARGET: [f64; 2] = [0.50, 0.10];
/// How close it must rest (m).
const TOLERANCE_M: f64 = 0.01;

/// Runs `trace` into `dexctl teleop` (its defaults) on the set of `world`;
/// returns where the block came to rest, on the table and held by no
/// finger, and a summary of the mapper's holds.
fn slide(tag: &str, world: &str, trace: &str) -> (ObjectState, String) {
    let run = teleop_task_common::run_task_with(tag, world, trace, None);
    let b = *run.object("block");
    assert!(
        b.on_table == 1 && b.held_by == 0,
        "the block never came to rest on the table, let go: {b:?}; mapper cycles {}",
        run.holds()
    );
    (b, run.holds())
}

fn assert_on_target(b: &ObjectState, cycles: &str) {
    let [x, y, _] = b.position_m;
    let d = (x - TARGET[0]).hypot(y - TARGET[1]);
    eprintln!("the block rests {:.1} mm from the target", d * 1e3);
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
