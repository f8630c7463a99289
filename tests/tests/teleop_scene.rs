//! The manifest's scene (`[teleop.scene]`) honoured where the mapper reads
//! no `emu/world` — as on real hardware: `scene_source = "manifest"` makes
//! `dexctl teleop` check against the manifest's table and objects only,
//! even though the emulated set publishes a world. The four fingers slide
//! 12 cm up the surface (from the thumb toward the fingers) on two fresh
//! sets of the same world (a table, nothing on it). With the manifest's
//! table only the motion is taken; with a wall 8 cm ahead of the
//! fingertips' centre in the manifest, the mapper holds with
//! `collision: <link>–wall` (in its JSON), and the hand stops short of
//! where it went without the wall. Judged by the mapper's per-cycle JSON
//! and its start line, which names the scene it checks against.

use std::time::Duration;

use dex_tests::{EmulatedSet, Proc, free_udp_port, wait_until};
use serde_json::Value;
use supervisor::teleop::builder::{Stroke, TraceBuilder};
use supervisor::teleop::trace::replay;

/// A world with the table only (the default world's table), so nothing in
/// the emulation stands in the hand's way.
const WORLD: &str = "[table]\ntop_height = 0.10\nsize = [0.9, 1.2]\ncentre = [0.55, 0.0]\n";

/// The manifest's scene: the world's table, and `objects` after it.
fn config(objects: &str) -> String {
    format!(
        "[teleop]\nscene_source = \"manifest\"\n\n[teleop.scene.table]\ntop_height = 0.10\nsize = [0.9, 1.2]\ncentre = [0.55, 0.0]\n{objects}"
    )
}

/// How far the slide asks the fingertips to go (m): 0.6 of the default
/// region's 0.2 m height.
const SLIDE_M: f64 = 0.12;

/// One run: a fresh set, `dexctl teleop --config` on `cfg`, the slide
/// replayed; returns the mapper's JSON lines and its stderr.
fn run(tag: &str, cfg: &str) -> (Vec<Value>, String) {
    let dir = tempfile::tempdir().expect("tmp");
    let world = dir.path().join("table_only.toml");
    std::fs::write(&world, WORLD).expect("write the world");
    let set = EmulatedSet::up(tag, world.to_str().expect("utf-8 path"));
    let manifest = dir.path().join("lab.toml");
    std::fs::write(&manifest, cfg).expect("write the manifest");
    let addr = format!("127.0.0.1:{}", free_udp_port());
    let mut teleop = Proc::spawn(
        "dexctl",
        &[
            "teleop",
            "--config",
            manifest.to_str().expect("utf-8 path"),
            "--tuio",
            &addr,
            "--json",
        ],
        &set.prefix,
        dir.path(),
    );
    assert!(
        wait_until(Duration::from_secs(15), || teleop
            .stdout()
            .contains("clutch open")),
        "no mapper cycles: {}",
        teleop.stderr()
    );
    // Thumb first, then index, middle and ring (each target starts where
    // its fingertip stands); all four slide up the surface together over
    // 2 s and stay there for a second.
    // (Clear of the 0.05 edge margins from start to end: no scrolling.)
    let down = [(1, 0.5, 0.9), (2, 0.4, 0.7), (3, 0.5, 0.7), (4, 0.6, 0.7)];
    let mut trace = TraceBuilder::new("scene@127.0.0.1");
    for (k, &(s, x, y)) in down.iter().enumerate() {
        let dy = (SLIDE_M / 0.2) as f32;
        trace = trace.stroke(
            Stroke::new(s)
                .at(0.1 * k as f64, x, y)
                .hold_until(0.5)
                .at(2.5, x, y - dy)
                .hold_until(3.5),
        );
    }
    replay(&trace.build(), addr.parse().expect("addr")).expect("replay");
    // Let the last cycles print: 20 more (0.2 s of the 100 Hz tick), the
    // newest holding (the trace ends with every finger lifted).
    let sent = teleop.stdout().lines().count();
    assert!(
        wait_until(Duration::from_secs(10), || {
            let out = teleop.stdout();
            out.lines().count() >= sent + 20
                && out
                    .lines()
                    .last()
                    .and_then(|l| serde_json::from_str::<Value>(l).ok())
                    .is_some_and(|l| !l["hold"].is_null())
        }),
        "the mapper did not settle: {}",
        teleop.stderr()
    );
    teleop.signal(nix::sys::signal::Signal::SIGINT);
    assert!(
        teleop
            .wait_exit(Duration::from_secs(10))
            .is_some_and(|s| s.success()),
        "dexctl teleop did not exit cleanly: {}",
        teleop.stderr()
    );
    let lines = teleop
        .stdout()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    (lines, teleop.stderr())
}

fn tips(line: &Value) -> [[f64; 3]; 4] {
    std::array::from_fn(|f| {
        std::array::from_fn(|k| line["tips_m"][f][k].as_f64().expect("tip coordinate"))
    })
}

fn centre(t: &[[f64; 3]; 4]) -> [f64; 2] {
    [0, 1].map(|k| t.iter().map(|p| p[k]).sum::<f64>() / 4.0)
}

/// On the table plane, the unit vector from the thumb's tip toward the
/// other three's centre (the surface's "up" by default).
fn up(t: &[[f64; 3]; 4]) -> [f64; 2] {
    let d = [0, 1].map(|k| (t[1][k] + t[2][k] + t[3][k]) / 3.0 - t[0][k]);
    let l = d[0].hypot(d[1]);
    [d[0] / l, d[1] / l]
}

/// How far the fingertips' centre went along `dir` over the run.
fn advance(lines: &[Value], dir: [f64; 2]) -> f64 {
    let a = centre(&tips(&lines[0]));
    let b = centre(&tips(lines.last().expect("lines")));
    (b[0] - a[0]) * dir[0] + (b[1] - a[1]) * dir[1]
}

fn holds(lines: &[Value]) -> std::collections::BTreeMap<String, usize> {
    let mut out = std::collections::BTreeMap::new();
    for l in lines {
        *out.entry(l["hold"].as_str().unwrap_or("-").to_string())
            .or_default() += 1;
    }
    out
}

#[test]
fn a_wall_in_the_manifests_scene_holds_the_hand_without_emu_world_and_without_it_the_slide_is_taken()
 {
    // Without the wall: the slide is taken.
    let (free, stderr) = run("tscene0", &config(""));
    assert!(
        stderr
            .contains("scene: the manifest's [teleop.scene]: table top z = 0.100 m; objects: none"),
        "the start line names the scene: {stderr}"
    );
    assert!(free.len() > 50, "{} cycles: {stderr}", free.len());
    let start = tips(&free[0]);
    let dir = up(&start);
    let went = advance(&free, dir);
    assert!(
        went > 0.75 * SLIDE_M,
        "without the wall the hand went {went:.3} m of {SLIDE_M} m; holds: {:?}",
        holds(&free)
    );

    // A wall across the way, 8 cm ahead of the fingertips' centre, 2 cm
    // thick, 20 cm wide, square to the slide, from the table to 6 cm above
    // the fingertips (the phalanges and the palm meet it; the arm, higher
    // up, does not stand in it at the start).
    let c = centre(&start);
    let at = [c[0] + 0.08 * dir[0], c[1] + 0.08 * dir[1]];
    let yaw_deg = dir[1].atan2(dir[0]).to_degrees();
    let tip_z = start.iter().map(|p| p[2]).sum::<f64>() / 4.0;
    let height = tip_z + 0.06 - 0.10;
    eprintln!("start tips {start:?}, up {dir:?}, wall at {at:?}, {height:.3} m tall");
    let wall = format!(
        "\n[[teleop.scene.objects]]\nkind = \"block\"\nname = \"wall\"\nsize = [0.02, 0.2, {height:.4}]\nposition = [{:.4}, {:.4}, 0.10]\nyaw_deg = {yaw_deg:.2}\n",
        at[0], at[1]
    );
    let (walled, stderr) = run("tscene1", &config(&wall));
    assert!(
        stderr
            .contains("scene: the manifest's [teleop.scene]: table top z = 0.100 m; objects: wall"),
        "the start line names the wall: {stderr}"
    );
    // The same start (the same world, fresh set): the wall stands where it
    // was placed from.
    let start1 = tips(&walled[0]);
    for f in 0..4 {
        let d = (0..3)
            .map(|k| (start1[f][k] - start[f][k]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(
            d < 0.002,
            "finger {f} started {d} m from the first run's start"
        );
    }
    let held: Vec<&str> = walled
        .iter()
        .filter_map(|l| l["hold"].as_str())
        .filter(|h| h.starts_with("collision: ") && h.ends_with("–wall"))
        .collect();
    assert!(
        !held.is_empty(),
        "no cycle held on the wall; holds: {:?}",
        holds(&walled)
    );
    // It moved toward the wall first: the hold came from the slide, not
    // from a wall that stood in the arm at the start.
    let first_move = walled.iter().position(|l| l["moved"] == true);
    let first_hold = walled.iter().position(|l| {
        l["hold"]
            .as_str()
            .is_some_and(|h| h.starts_with("collision: ") && h.ends_with("–wall"))
    });
    assert!(
        matches!((first_move, first_hold), (Some(m), Some(h)) if m < h),
        "first move at cycle {first_move:?}, first hold on the wall at {first_hold:?}; holds: {:?}",
        holds(&walled)
    );
    let stopped = advance(&walled, dir);
    eprintln!(
        "without the wall the fingertips went {went:.3} m, with it {stopped:.3} m; holds with it: {:?}",
        holds(&walled)
    );
    assert!(
        stopped > 0.005 && stopped < went - 0.02,
        "the hand went {stopped:.3} m toward the wall (without it {went:.3} m); holds: {:?}",
        holds(&walled)
    );
}
