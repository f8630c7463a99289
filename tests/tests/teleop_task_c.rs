//! The paper's Task C, judged by the world: push three blocks until they
//! touch. The committed trace `models/traces/task_c.trace` (four fingers
//! down, the device tilted to lower them beside the first block, then a
//! push along the row) is replayed through UDP into `dexctl teleop` on the
//! emulated set of `models/worlds/task_c.toml`; the blocks start 20 mm
//! apart, and the world must report the middle one touching both others
//! (within its `touch_distance`, 1 mm), none of them held or knocked off.

mod teleop_task_common;

#[test]
fn pushing_the_first_block_along_the_row_makes_the_three_blocks_touch() {
    let run = teleop_task_common::run_task(
        "ttc",
        "models/worlds/task_c.toml",
        "models/traces/task_c.trace",
        "models/traces/task_c.toml",
    );
    assert_eq!(
        run.scrolled(),
        0,
        "the region scrolled: the trace is off its script"
    );
    let why = format!(
        "blocks: {}; mapper cycles: {}",
        run.positions(),
        run.holds()
    );
    let gaps = {
        let y = |n: &str| run.object(n).position_m[1];
        // Centre distances less the 40 mm block width: the gaps, mm.
        [
            (y("b") - y("a") - 0.04) * 1e3,
            (y("c") - y("b") - 0.04) * 1e3,
        ]
    };
    println!(
        "task C: gaps a-b {:.2} mm, b-c {:.2} mm; {why}",
        gaps[0], gaps[1]
    );
    let b = run.touching("b");
    assert!(
        b.iter().any(|n| n == "a") && b.iter().any(|n| n == "c"),
        "b touches {b:?}, gaps a-b {:.1} mm, b-c {:.1} mm (want both within 1 mm); {why}",
        gaps[0],
        gaps[1]
    );
    for name in ["a", "b", "c"] {
        let o = run.object(name);
        assert!(
            o.on_table == 1 && o.held_by == 0,
            "{name} is not standing on the table; {why}"
        );
    }
    // The push moved them: the first block closed both gaps (40 mm).
    let a = run.object("a").position_m[1];
    assert!(
        a > -0.06 + 0.035,
        "a moved only {:.1} mm; {why}",
        (a + 0.06) * 1e3
    );
}
