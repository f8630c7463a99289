//! The recorded touch traces of four of the paper's teleoperation tasks,
//! generated reproducibly from scripted finger paths ([`TraceBuilder`]):
//!
//! - `task_c.trace` (world `models/worlds/task_c.toml`): push three blocks
//!   until they touch;
//! - `pick_place_tilt.trace` (`pick_and_place_step.toml`): pinch a block,
//!   raise it by tilting the device, carry it over a step, lower it onto
//!   the step and let go;
//! - `slide_pinch.trace` (`slide_pinch.toml`): pinch a block and slide it
//!   0.2 m along the table to a target, then let go;
//! - `task_a.trace` (`task_a.toml`): move the hand from left to right
//!   around the blocks without touching them.
//!
//! Each trace is replayed with the `[teleop]` table of the file of the same
//! name beside it (`task_c.toml`, …), which places the control region; the
//! scripts below are written in base_link metres and turned into surface
//! coordinates through that same table, so a trace and its table agree.
//!
//! ```sh
//! cargo run -p supervisor --example task_traces_abc            # writes models/traces/
//! cargo run -p supervisor --example task_traces_abc -- --check # fails if they differ
//! ```

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use supervisor::teleop::builder::{Stroke, TraceBuilder};
use supervisor::teleop::config::TeleopConfig;
use supervisor::teleop::trace::write_trace;

/// The source name of every frame (`name@address`, as TUIO 1.1 has it).
const SOURCE: &str = "tasks@127.0.0.1";

/// The fingertip contact points (base_link x, y, m) with the arm at the
/// emulator's READY joints and the fingers straight (every world here
/// starts there), thumb first: touching down exactly where these map makes
/// the targets start on the fingertips, with no jump.
const START_TIPS: [[f64; 2]; 4] = [
    [0.4362, -0.2041],
    [0.4227, -0.1591],
    [0.4497, -0.1591],
    [0.4767, -0.1591],
];

/// Seconds between placing one finger and the next (thumb first).
const PLACE_GAP_S: f64 = 0.05;

/// Base_link metres ↔ normalized surface coordinates under a `[teleop]`
/// table (`yaw_deg = 0`: the surface's top along +x, its right along −y).
struct Surface {
    origin: [f64; 2],
    size: [f64; 2],
}

impl Surface {
    fn of(cfg: &TeleopConfig, name: &str) -> anyhow::Result<Self> {
        let origin = cfg
            .region_origin_m
            .with_context(|| format!("{name}: the [teleop] table must set region_origin_m"))?;
        anyhow::ensure!(
            cfg.yaw_deg == Some(0.0),
            "{name}: the scripts assume yaw_deg = 0, found {:?}",
            cfg.yaw_deg
        );
        Ok(Self {
            origin,
            size: [
                cfg.region_size_m[0] * cfg.scale,
                cfg.region_size_m[1] * cfg.scale,
            ],
        })
    }

    /// The surface point (x right, y down, 0..1) that maps to base (x, y).
    fn at(&self, x: f64, y: f64) -> (f32, f32) {
        let sx = 0.5 - (y - self.origin[1]) / self.size[0];
        let sy = 0.5 - (x - self.origin[0]) / self.size[1];
        assert!(
            (0.0..=1.0).contains(&sx) && (0.0..=1.0).contains(&sy),
            "({x}, {y}) m maps off the surface: ({sx}, {sy})"
        );
        (sx as f32, sy as f32)
    }
}

/// One finger's path in base_link metres: (t s, x, y) waypoints.
struct Path2 {
    points: Vec<(f64, f64, f64)>,
}

impl Path2 {
    fn from(t: f64, xy: [f64; 2]) -> Self {
        Self {
            points: vec![(t, xy[0], xy[1])],
        }
    }

    fn last(&self) -> (f64, f64, f64) {
        *self.points.last().expect("a path has a start")
    }

    /// Moves by (dx, dy) m, arriving at `t`.
    fn by(mut self, t: f64, dx: f64, dy: f64) -> Self {
        let (_, x, y) = self.last();
        self.points.push((t, x + dx, y + dy));
        self
    }

    /// Moves to (x, y) m, arriving at `t`.
    fn to(mut self, t: f64, x: f64, y: f64) -> Self {
        self.points.push((t, x, y));
        self
    }

    /// Stays until `t`.
    fn hold(mut self, t: f64) -> Self {
        let (_, x, y) = self.last();
        self.points.push((t, x, y));
        self
    }

    fn stroke(&self, session: i32, s: &Surface) -> Stroke {
        self.points
            .iter()
            .fold(Stroke::new(session), |st, &(t, x, y)| {
                let (sx, sy) = s.at(x, y);
                st.at(t, sx, sy)
            })
    }
}

/// The four fingers placed one after another on their start tips from
/// `t0`, then moved together by `moves` ((t, dx, dy) per segment), then
/// lifted together at `lift_s`.
fn whole_hand(t0: f64, moves: &[(f64, f64, f64)], lift_s: f64) -> [Path2; 4] {
    core::array::from_fn(|f| {
        let down = t0 + PLACE_GAP_S * f as f64;
        let start = t0 + PLACE_GAP_S * 4.0;
        let p = Path2::from(down, START_TIPS[f]).hold(start);
        moves
            .iter()
            .fold(p, |p, &(t, dx, dy)| p.by(t, dx, dy))
            .hold(lift_s)
    })
}

fn build(paths: &[Path2], tilts: &[(f64, f64, f64)], s: &Surface) -> TraceBuilder {
    let mut b = TraceBuilder::new(SOURCE)
        .period(std::time::Duration::from_millis(20))
        .tail(0.3);
    for (i, p) in paths.iter().enumerate() {
        b = b.stroke(p.stroke(i as i32 + 1, s));
    }
    for &(from, to, pitch) in tilts {
        b = b.tilt(from, to, pitch);
    }
    b
}

/// Task C: the hand comes down on the −y side of the row of blocks, its
/// index, middle and ring fingertips a wall across x centred on the
/// blocks, and pushes along +y until the first block has closed both
/// 20 mm gaps (and 4 mm more, so the three move together at the end).
fn task_c(s: &Surface) -> TraceBuilder {
    // Middle fingertip onto the blocks' line x = 0.50 while descending by
    // tilting the device down (the height stops at the table-clamped
    // minimum of the [teleop] table), then the push: the fingertips'
    // front (9 mm radius) from y = −0.150 to −0.036.
    let dx = 0.50 - START_TIPS[2][0];
    let paths = whole_hand(
        0.2,
        &[
            (2.5, dx, 0.0),
            (6.5, 0.0, 0.0),
            (11.0, 0.0, 0.114),
            (12.0, 0.0, 0.0),
        ],
        12.0,
    );
    build(&paths, &[(0.8, 6.5, -30.0)], s)
}

/// When a pinch's fingers do what (s): the hand slides along +y from
/// `carry.0` to `carry.1`, thumb and index open from `open.0` to `open.1`,
/// and every finger stays down until `end`.
struct PinchTimes {
    carry: (f64, f64),
    open: (f64, f64),
    end: f64,
}

/// Thumb and index pinch the block at (0.50, −0.10) m (its 20 mm side
/// along x, the pinch across its 30 mm along y), the middle and ring
/// fingers down too and moving with the index (so the index never closes
/// on its neighbour); they come round it by 2.5 s, close on it from 7.5 to
/// 8.5 s, carry it `carry` m along +y and open.
fn pinch_paths(carry: f64, at: &PinchTimes) -> [Path2; 4] {
    // The block is 30 mm along y. The thumb's contact point is on its
    // outer face (18 mm beyond its pad), the index's on its pad; they open
    // 3 mm clear of the block's faces, close 2 mm into them.
    let (bx, by, half) = (0.50, -0.10, 0.015);
    let (thumb_x, index_x) = (bx + 0.005, bx - 0.004);
    let thumb = |gap: f64| by - half - 0.018 - gap;
    let index = |gap: f64| by + half + gap;
    let thumb_path = Path2::from(0.2, START_TIPS[0])
        .hold(0.4)
        .to(2.5, thumb_x, thumb(0.003))
        .hold(7.5)
        .to(8.5, thumb_x, thumb(-0.002))
        .hold(at.carry.0)
        .by(at.carry.1, 0.0, carry)
        .hold(at.open.0)
        .by(at.open.1, 0.0, -0.006)
        .hold(at.end);
    // The index's way; the middle and ring follow it at their start offsets.
    let index_way = |f: usize| {
        let d = [
            START_TIPS[f][0] - START_TIPS[1][0],
            START_TIPS[f][1] - START_TIPS[1][1],
        ];
        Path2::from(0.2 + PLACE_GAP_S * f as f64, START_TIPS[f])
            .hold(0.4)
            .to(2.5, index_x + d[0], index(0.003) + d[1])
            .hold(7.5)
            .to(8.5, index_x + d[0], index(-0.002) + d[1])
            .hold(at.carry.0)
            .by(at.carry.1, 0.0, carry)
            .hold(at.open.0)
            .by(at.open.1, 0.0, 0.006)
            .hold(at.end)
    };
    [thumb_path, index_way(1), index_way(2), index_way(3)]
}

/// Pick and place with tilt for height: thumb and index pinch the block
/// ([`pinch_paths`]); the device's tilt raises it to the height ceiling of
/// the [teleop] table, the hand carries it 0.2 m along +y over the step, a
/// shorter tilt lowers it to 5 mm above the step's top, and thumb and
/// index open.
fn pick_place_tilt(s: &Surface) -> TraceBuilder {
    let at = PinchTimes {
        carry: (13.5, 21.5),
        open: (25.5, 26.0),
        end: 29.0,
    };
    build(
        &pinch_paths(0.2, &at),
        &[
            // Down to the floor (contact points 25 mm above the table).
            (2.5, 7.0, -30.0),
            // Up to the ceiling (115 mm): the block's bottom 90 mm up.
            (9.0, 13.5, 30.0),
            // Down 35 mm at 0.025 m/s: the bottom 5 mm above the step.
            (23.0, 24.4, -30.0),
            // Up again, away from the block.
            (27.0, 28.5, 30.0),
        ],
        s,
    )
}

/// Sliding by a pinch: thumb and index pinch the block ([`pinch_paths`])
/// at the height floor of the [teleop] table (contact points 25 mm above
/// the table), the hand slides it 0.2 m along +y with its bottom on the
/// table (never raised), thumb and index open and a tilt up takes the
/// fingers away.
fn slide_pinch(s: &Surface) -> TraceBuilder {
    let at = PinchTimes {
        carry: (9.5, 18.5),
        // Two seconds still before opening: the arm catches up with the
        // targets (it lags them while carrying).
        open: (20.5, 21.0),
        end: 24.0,
    };
    build(
        &pinch_paths(0.2, &at),
        &[
            // Down to the floor (contact points 25 mm above the table).
            (2.5, 7.0, -30.0),
            // Up, away from the block once the fingers are open.
            (22.0, 23.5, 30.0),
        ],
        s,
    )
}

/// Task A: the hand goes round the far side of the three blocks, low
/// (the fingertip contact points 40 mm above the table, the 80 mm blocks'
/// lower half), from left (y ≈ −0.16 m) to right (y ≈ +0.20 m), touching
/// nothing. The blocks' slalom (near, far, near, 40 mm gaps between the
/// rows) is narrower than the hand held flat (its four fingertips span
/// 72 mm along x and 63 mm along y), so the hand passes behind the far
/// block, 34 mm clear of it, rather than between them.
fn task_a(s: &Surface) -> TraceBuilder {
    // The hand's reference: the middle fingertip (the index and ring are
    // 27 mm either side along x, the thumb 45 mm towards −y).
    let far_x = 0.64 - START_TIPS[2][0];
    let span_y = 0.20 - START_TIPS[2][1];
    let back_x = 0.45 - 0.64;
    let paths = whole_hand(
        0.2,
        &[
            // Out along +x while the tilt lowers the hand (left of every
            // block: the fingertips stay at y < -0.15 m).
            (3.0, far_x, 0.0),
            (5.5, 0.0, 0.0),
            // Left to right behind the far block.
            (12.5, 0.0, span_y),
            // Back in towards the base, right of every block.
            (15.0, back_x, 0.0),
            (15.5, 0.0, 0.0),
        ],
        15.5,
    );
    build(&paths, &[(0.8, 5.5, -30.0)], s)
}

struct Task {
    name: &'static str,
    script: fn(&Surface) -> TraceBuilder,
}

const TASKS: &[Task] = &[
    Task {
        name: "task_c",
        script: task_c,
    },
    Task {
        name: "pick_place_tilt",
        script: pick_place_tilt,
    },
    Task {
        name: "slide_pinch",
        script: slide_pinch,
    },
    Task {
        name: "task_a",
        script: task_a,
    },
];

fn run(dir: &Path, check: bool) -> anyhow::Result<bool> {
    let mut same = true;
    for task in TASKS {
        let table = dir.join(format!("{}.toml", task.name));
        let cfg = supervisor::launch::manifest::load(&table)?
            .manifest
            .teleop
            .with_context(|| format!("{}: no [teleop] table", table.display()))?;
        let surface = Surface::of(&cfg, &table.display().to_string())?;
        let records = (task.script)(&surface).build();
        let bytes = write_trace(Vec::new(), &records)?;
        let out = dir.join(format!("{}.trace", task.name));
        if check {
            let now = std::fs::read(&out).with_context(|| format!("read {}", out.display()))?;
            if now != bytes {
                eprintln!("{}: differs from what its script generates", out.display());
                same = false;
            }
        } else {
            std::fs::write(&out, &bytes).with_context(|| format!("write {}", out.display()))?;
            eprintln!("{}: {} datagrams", out.display(), records.len());
        }
    }
    Ok(same)
}

fn main() -> ExitCode {
    let mut check = false;
    let mut dir: Option<PathBuf> = None;
    for a in std::env::args().skip(1) {
        match a.as_str() {
            "--check" => check = true,
            "-h" | "--help" => {
                eprintln!("usage: task_traces_abc [--check] [DIR (default models/traces)]");
                return ExitCode::SUCCESS;
            }
            d => dir = Some(PathBuf::from(d)),
        }
    }
    let dir = dir.unwrap_or_else(|| kinematics::project_path("models/traces"));
    match run(&dir, check) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("task_traces_abc: {e:#}");
            ExitCode::from(2)
        }
    }
}
