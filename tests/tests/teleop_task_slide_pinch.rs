//! Sliding a block 0.2 m by a pinch, judged by the world: the committed
//! trace `models/traces/slide_pinch.trace` (with its `[teleop]` table
//! `models/traces/slide_pinch.toml`) lowers thumb and index round the
//! block by tilting the device, pinches it, slides it 0.2 m along the table
//! and opens the fingers. Replayed through UDP into `dexctl teleop` on the
//! emulated set of `models/worlds/slide_pinch.toml`, the block must end at
//! rest on the table, let go, its bottom-face centre within 1 cm of the
//! target (0.50, 0.10) m — having been held on the way and never lifted
//! more than a few millimetres off the table.

mod teleop_task_common;

/// Where the block must end (bottom-face centre, base_link x, y, m).
const TARGET: [f64; 2] = [0.50, 0.10];
/// The table's top (m).
const TABLE_TOP_M: f64 = 0.10;
/// The most the block's bottom may rise above the table on the way (m):
/// slid, not carried.
const LIFT_MAX_M: f64 = 0.005;

#[test]
fn the_block_pinched_and_slid_along_the_table_rests_within_1_cm_of_the_target() {
    let run = teleop_task_common::run_task(
        "tsp",
        "models/worlds/slide_pinch.toml",
        "models/traces/slide_pinch.trace",
        "models/traces/slide_pinch.toml",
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
    let block = run.object("block");
    let p = block.position_m;
    let miss = (p[0] - TARGET[0]).hypot(p[1] - TARGET[1]);
    let (highest, held) = run.peaks["block"];
    println!(
        "slide by a pinch: the block rests {:.1} mm from the target, at most {:.1} mm \
         above the table on the way; {why}",
        miss * 1e3,
        (highest - TABLE_TOP_M) * 1e3
    );
    assert!(
        block.held_by == 0 && block.on_table == 1,
        "the block is held ({:#b}) or off the table (on_table {}); {why}",
        block.held_by,
        block.on_table
    );
    assert!(
        miss < 0.01,
        "the block rests at ({:.4}, {:.4}) m, {:.1} mm from the target (want < 10 mm); {why}",
        p[0],
        p[1],
        miss * 1e3
    );
    // Pinched, not pushed: thumb (finger 0) and index (1) held it.
    assert!(
        held & 0b11 == 0b11,
        "thumb and index never held the block together (held_by bits {held:#b}); {why}"
    );
    // Slid along the table, not lifted and set down.
    assert!(
        highest - TABLE_TOP_M < LIFT_MAX_M,
        "the block's bottom rose {:.1} mm above the table (want < {:.0} mm); {why}",
        (highest - TABLE_TOP_M) * 1e3,
        LIFT_MAX_M * 1e3
    );
}
