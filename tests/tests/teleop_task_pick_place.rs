//! Pick and place with tilt for height, judged by the world: the committed
//! trace `models/traces/pick_place_tilt.trace` pinches the block with thumb
//! and index, raises it by tilting the device (`/dexctl/accel`), carries it
//! 0.2 m over a 50 mm step, lowers it with a shorter tilt and opens the
//! fingers. Replayed through UDP into `dexctl teleop` on the emulated set
//! of `models/worlds/pick_and_place_step.toml`, the block must end at rest
//! on the step, let go, its bottom-face centre within 1 cm of the goal
//! (0.50, 0.10, 0.15) m.

mod teleop_task_common;

#[test]
fn the_block_pinched_raised_by_tilt_and_carried_rests_on_the_step_within_1_cm() {
    let run = teleop_task_common::run_task(
        "ttp",
        "models/worlds/pick_and_place_step.toml",
        "models/traces/pick_place_tilt.trace",
        "models/traces/pick_place_tilt.toml",
    );
    assert_eq!(
        run.scrolled(),
        0,
        "the region scrolled: the trace is off its script"
    );
    let why = format!(
        "objects: {}; mapper cycles: {}",
        run.positions(),
        run.holds()
    );
    let goal = [0.50, 0.10, 0.15];
    let block = run.object("block");
    let p = block.position_m;
    let miss =
        ((p[0] - goal[0]).powi(2) + (p[1] - goal[1]).powi(2) + (p[2] - goal[2]).powi(2)).sqrt();
    println!(
        "pick and place: the block is {:.1} mm from its goal; {why}",
        miss * 1e3
    );
    assert!(
        block.held_by == 0 && block.on_table == 0,
        "the block is held ({:#b}) or on the table ({}); {why}",
        block.held_by,
        block.on_table
    );
    assert!(
        miss < 0.01,
        "the block rests {:.1} mm from its goal (want < 10 mm); {why}",
        miss * 1e3
    );
    // It was carried, not pushed: it stands on the step's top.
    assert!(
        (p[2] - 0.15).abs() < 0.002,
        "the block's bottom is at {:.1} mm (the step's top: 150 mm); {why}",
        p[2] * 1e3
    );
}
