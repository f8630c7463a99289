//! The paper's Task A, judged by the world: move the hand from left to
//! right around the blocks on the table without touching them. The
//! committed trace `models/traces/task_a.trace` (four fingers down, the
//! device tilted to lower the hand to the blocks' lower half, then round
//! the far side of the three blocks) is replayed through UDP into `dexctl
//! teleop` on the emulated set of `models/worlds/task_a.toml`. The wrist
//! (`arm/state`) must start left of every block and end right of every
//! block, and the world must report that no robot link touched any block
//! (`touched_by_robot`) or the table, and that none moved.

mod teleop_task_common;

/// The blocks' extent along y (left to right), m: centres at −0.1 and
/// +0.1, 40 mm wide.
const BLOCKS_Y: [f64; 2] = [-0.12, 0.12];

#[test]
fn the_hand_goes_from_left_to_right_round_the_blocks_touching_none() {
    let run = teleop_task_common::run_task(
        "tta",
        "models/worlds/task_a.toml",
        "models/traces/task_a.trace",
        "models/traces/task_a.toml",
    );
    assert_eq!(
        run.scrolled(),
        0,
        "the region scrolled: the trace is off its script"
    );
    let why = format!(
        "blocks: {}; table touches {}; mapper cycles: {}",
        run.positions(),
        run.world.table_touches,
        run.holds()
    );
    let (first, last) = (
        run.wrist_m.first().expect("arm/state samples"),
        run.wrist_m.last().expect("arm/state samples"),
    );
    let lowest = run
        .wrist_m
        .iter()
        .map(|w| w[2])
        .fold(f64::INFINITY, f64::min);
    println!(
        "task A: wrist y {:.3} -> {:.3} m, lowest wrist z {lowest:.3} m; {why}",
        first[1], last[1]
    );
    assert!(
        first[1] < BLOCKS_Y[0] && last[1] > BLOCKS_Y[1],
        "the wrist went from y = {:.3} to {:.3} m (want from < {} to > {}); {why}",
        first[1],
        last[1],
        BLOCKS_Y[0],
        BLOCKS_Y[1]
    );
    for (name, at) in [
        ("left", [0.45, -0.1]),
        ("middle", [0.55, 0.0]),
        ("right", [0.45, 0.1]),
    ] {
        let o = run.object(name);
        let moved = ((o.position_m[0] - at[0]).powi(2) + (o.position_m[1] - at[1]).powi(2)).sqrt();
        assert!(
            o.touched_by_robot == 0 && moved < 1e-6,
            "block {name} was touched ({}) or moved {:.2} mm; {why}",
            o.touched_by_robot,
            moved * 1e3
        );
    }
    assert_eq!(
        run.world.table_touches, 0,
        "the hand touched the table; {why}"
    );
}
