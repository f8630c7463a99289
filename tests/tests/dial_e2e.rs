//! The reference DIAL scripts end to end on the emulated set: `dexctl up
//! --world W` (hw_emu, hand_ctl, tactile_ctl, arm_bridge on loopback
//! transports, the PUMA at 9600 baud), then `dexctl run SCRIPT --json`, and
//! the task judged by the world's outcome report that `dexctl run` prints at
//! the end (hw_emu's `emu/world`), not by the script's own outcomes.

use std::time::Duration;

use dex_tests::{EmulatedSet, project_path, run};
use serde_json::Value;

fn project(rel: &str) -> String {
    project_path(rel).display().to_string()
}

/// A set up on a world of `models/worlds/`, stopped (SIGINT) when dropped.
struct Set(EmulatedSet);

impl std::ops::Deref for Set {
    type Target = EmulatedSet;
    fn deref(&self) -> &EmulatedSet {
        &self.0
    }
}

impl Set {
    fn up(world: &str) -> Set {
        Set(EmulatedSet::up("e2e", &format!("models/worlds/{world}")))
    }

    /// Runs `scripts/NAME`; returns the run's JSON document.
    fn run(&self, script: &str) -> Value {
        let path = project(&format!("scripts/{script}"));
        let (st, out, err) = run("dexctl", &["run", &path, "--json"], &self.prefix);
        let doc: Value = serde_json::from_str(&out).unwrap_or_else(|e| {
            panic!("dexctl run {script}: no JSON ({e}); stdout:\n{out}\nstderr:\n{err}")
        });
        assert!(
            st.success() && doc["ok"] == true,
            "dexctl run {script} failed: {}\nreport: {}\nset stderr:\n{}",
            doc["error"],
            doc["report"],
            self.up.stderr()
        );
        doc
    }
}

/// The world object `name` of a run's report.
fn object<'a>(doc: &'a Value, name: &str) -> &'a Value {
    let world = &doc["world"];
    let n = world["n_objects"].as_u64().unwrap_or(0) as usize;
    world["objects"]
        .as_array()
        .into_iter()
        .flatten()
        .take(n)
        .find(|o| o["name"] == name)
        .unwrap_or_else(|| panic!("no object {name} in the world: {world}"))
}

fn position(o: &Value) -> [f64; 3] {
    core::array::from_fn(|i| o["position_m"][i].as_f64().expect("position"))
}

fn num(o: &Value, key: &str) -> f64 {
    o[key].as_f64().unwrap_or_else(|| panic!("{key} of {o}"))
}

/// The newest `hand/state` of the set, as `dexctl echo` prints it.
fn hand_state(prefix: &str) -> Value {
    let (st, out, _) = run(
        "dexctl",
        &["echo", "hand/state", "--count", "1", "--json"],
        prefix,
    );
    assert!(st.success(), "dexctl echo hand/state");
    serde_json::from_str(out.lines().next().unwrap_or("")).expect("hand/state")
}

/// Occurrences of `event` in the run's report, in order: (start, end, outcome).
fn occurrences(doc: &Value, event: &str) -> Vec<(u64, u64, String)> {
    let mut v: Vec<(u64, u64, String)> = doc["report"]["executed"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|e| e["event"] == event)
        .map(|e| {
            (
                e["start"].as_u64().unwrap_or(0),
                e["end"].as_u64().unwrap_or(0),
                e["outcome"].as_str().unwrap_or("").to_string(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn pick_and_place_leaves_the_block_on_the_table_at_the_place_location_and_the_hand_open() {
    let set = Set::up("pick_and_place.toml");
    let doc = set.run("pick_and_place.dial");
    let block = object(&doc, "block");
    let [x, y, z] = position(block);
    // block_place puts the grasp centre over (500, 150) mm; the table top is at 100 mm.
    assert!(
        (x - 0.5).abs() < 0.01 && (y - 0.15).abs() < 0.01 && (z - 0.10).abs() < 0.002,
        "block at ({x:.4}, {y:.4}, {z:.4}): {block}"
    );
    assert_eq!(block["on_table"], 1, "{block}");
    assert_eq!(block["held_by"], 0, "the hand let go: {block}");
    assert_eq!(occurrences(&doc, "findtable")[0].2, "contact");
    // The hand ends open: every finger at open_hand's extension, not on the block.
    let hand = hand_state(&set.prefix);
    for f in 0..3 {
        let mcp = hand["joint_rad"][f][1].as_f64().unwrap_or(f64::NAN);
        assert!(
            (mcp - (-10f64).to_radians()).abs() < 0.03,
            "finger {f} MCP {mcp} rad: not open"
        );
    }
}

#[test]
fn the_pitcher_ends_with_the_top_on_the_table_and_the_pitcher_poured_and_back_in_place() {
    let set = Set::up("pitcher.toml");
    let doc = set.run("pitcher.dial");
    let lid = object(&doc, "lid");
    let pitcher = object(&doc, "pitcher");
    let [lx, ly, lz] = position(lid);
    assert!(
        lid["on_table"] == 1 && (lz - 0.10).abs() < 0.002,
        "the top is not on the table: {lid}"
    );
    // lid_place sets it down at (500, -200) mm.
    assert!(
        (lx - 0.5).abs() < 0.01 && (ly + 0.2).abs() < 0.01,
        "top at ({lx:.3}, {ly:.3}): {lid}"
    );
    let [px, py, pz] = position(pitcher);
    assert!(
        pitcher["on_table"] == 1
            && pitcher["held_by"] == 0
            && (px - 0.5).abs() < 0.005
            && py.abs() < 0.005
            && (pz - 0.10).abs() < 0.002,
        "the pitcher is not back in place: {pitcher}"
    );
    let tilt = num(pitcher, "max_tilt_deg");
    assert!(tilt > 90.0, "poured only {tilt:.1} degrees: {pitcher}");
    assert!(
        num(lid, "max_tilt_deg") < 30.0,
        "the top was poured with the pitcher: {lid}"
    );
}

#[test]
fn the_light_bulb_ends_out_of_its_socket_and_held() {
    let set = Set::up("light_bulb.toml");
    let doc = set.run("light_bulb.dial");
    let bulb = object(&doc, "bulb");
    assert_eq!(bulb["in_socket"], 0, "still in its socket: {bulb}");
    assert!(num(bulb, "unscrewed_deg") >= 540.0, "{bulb}");
    let held = bulb["held_by"].as_u64().unwrap_or(0);
    assert!(
        held & 1 != 0 && held & 0b110 != 0,
        "not held by the thumb against a finger: {bulb}"
    );
    // retract_arm lifted it well clear of the socket (top of the socket at 140 mm).
    let [_, _, z] = position(bulb);
    assert!(z > 0.25, "bulb at z = {z:.3} m: {bulb}");
    // Six twists: the sixth frees it.
    assert_eq!(occurrences(&doc, "twist_armCCW").len(), 6);
}

#[test]
fn the_repeat_until_light_bulb_stops_repeating_when_the_bulb_turns_freely() {
    let set = Set::up("light_bulb.toml");
    let doc = set.run("light_bulb_repeat.dial");
    let bulb = object(&doc, "bulb");
    assert_eq!(bulb["in_socket"], 0, "still in its socket: {bulb}");
    let held = bulb["held_by"].as_u64().unwrap_or(0);
    assert!(held & 1 != 0 && held & 0b110 != 0, "not held: {bulb}");
    let [_, _, z] = position(bulb);
    assert!(z > 0.25, "bulb at z = {z:.3} m: {bulb}");
    // The condition came true after the twist that freed it (the sixth),
    // not before and not later: the same run as the copied blocks.
    assert_eq!(occurrences(&doc, "twist_armCCW").len(), 6);
    assert_eq!(doc["report"]["ticks"], 130);
}

#[test]
fn the_guarded_moves_stop_each_finger_at_its_own_contact() {
    let set = Set::up("guarded.toml");
    let doc = set.run("guarded_moves.dial");
    let stop0 = occurrences(&doc, "stop0");
    let stop1 = occurrences(&doc, "stop1");
    assert_eq!(stop0[0].2, "contact", "{stop0:?}");
    assert_eq!(stop1[0].2, "contact", "{stop1:?}");
    // Both stopped short of their targets (thumb MCP 60°, index MCP 80°),
    // each where its own pad met the post, which did not move.
    let hand = hand_state(&set.prefix);
    let mcp = |f: usize| {
        hand["joint_rad"][f][1]
            .as_f64()
            .unwrap_or(f64::NAN)
            .to_degrees()
    };
    assert!(
        mcp(0) < 20.0 && mcp(1) < 20.0,
        "MCP {} / {}",
        mcp(0),
        mcp(1)
    );
    let post = object(&doc, "post");
    let [x, y, _] = position(post);
    assert!(
        (x - 0.5).abs() < 1e-3 && y.abs() < 1e-3,
        "the post was pushed: {post}"
    );
    // ... and each pad touches it (the world's grasp rule sees thumb and index on it).
    let held = post["held_by"].as_u64().unwrap_or(0);
    assert_eq!(held & 0b11, 0b11, "thumb and index on the post: {post}");
}

#[test]
fn a_planned_hand_motion_pauses_while_a_slow_arm_program_stretches_the_clock() {
    // The arm's program needs seconds for its 2 ticks; the hand pose runs
    // ticks 1-10. Tick 2 stretches until the arm is done, the hand's motion
    // stands meanwhile (docs/dial.md §5), and it still arrives.
    let set = Set::up("default.toml");
    let dir = tempfile::tempdir().expect("tmp");
    let script = dir.path().join("pause.dial");
    std::fs::write(
        &script,
        "% park  puma_command \"ex retract_arm\"\n% pose  hand_pose \"fist\"\n\
         park  #=\npose  #=========\n",
    )
    .expect("script");
    let ipc = dex_runtime::ipc::Ipc::open("e2e_watch", &set.prefix).expect("ipc");
    let state = ipc
        .subscriber::<shm_layout::hand::HandState>(&shm_layout::services::HAND_STATE)
        .expect("hand/state");
    let script_path = script.display().to_string();
    let prefix = set.prefix.clone();
    let runner =
        std::thread::spawn(move || run("dexctl", &["run", &script_path, "--json"], &prefix));
    // Index MCP target over time, sampled from hand/state.
    let mut samples: Vec<(f64, f64)> = Vec::new();
    let t0 = std::time::Instant::now();
    while !runner.is_finished() && t0.elapsed() < Duration::from_secs(60) {
        while let Ok(Some(s)) = state.receive() {
            samples.push((t0.elapsed().as_secs_f64(), s.desired_rad[1][1]));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let (st, out, err) = runner.join().expect("runner");
    let doc: Value = serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}\n{err}"));
    assert!(st.success() && doc["ok"] == true, "{}", doc["error"]);
    let stretch = doc["report"]["stretches"][0].clone();
    assert_eq!(
        stretch[0], 2,
        "tick 2 stretches: {}",
        doc["report"]["stretches"]
    );
    let stretch_s = stretch[1]["secs"].as_f64().unwrap_or(0.0)
        + stretch[1]["nanos"].as_f64().unwrap_or(0.0) * 1e-9;
    assert!(stretch_s > 0.5, "the arm program was not slow: {stretch}");
    assert_eq!(occurrences(&doc, "pose")[0].2, "reached");
    // While the clock stood, so did the motion: the longest stretch of
    // unchanged targets between start and goal lasts about as long.
    let goal = 80f64.to_radians();
    let moving: Vec<&(f64, f64)> = samples
        .iter()
        .filter(|(_, q)| *q > 0.01 && (*q - goal).abs() > 1e-3)
        .collect();
    let mut longest = 0.0f64;
    let mut since = None;
    for w in moving.windows(2) {
        if (w[1].1 - w[0].1).abs() < 1e-9 {
            let from = *since.get_or_insert(w[0].0);
            longest = longest.max(w[1].0 - from);
        } else {
            since = None;
        }
    }
    assert!(
        longest > 0.8 * stretch_s,
        "the motion stood {longest:.3} s of a {stretch_s:.3} s stretch"
    );
    let last = samples.last().map_or(0.0, |s| s.1);
    assert!((last - goal).abs() < 1e-6, "ended at {last} rad");
}

#[test]
fn a_grasp_that_closes_on_nothing_fails_naming_the_event_and_the_hand_holds() {
    // The default world has nothing where pick and place reaches for its block.
    let set = Set::up("default.toml");
    let path = project("scripts/pick_and_place.dial");
    let (st, out, err) = run("dexctl", &["run", &path, "--json"], &set.prefix);
    assert!(!st.success(), "the run succeeded on an empty place: {out}");
    let doc: Value = serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}\n{err}"));
    let error = doc["error"].as_str().unwrap_or("");
    assert!(
        error.contains("pick_and_place.dial:9: event `grasp` failed in tick 15")
            && error.contains("closed to its limit without contact"),
        "{error}"
    );
    // The hand holds where it was (two samples 300 ms apart agree) and the arm stands.
    let a = hand_state(&set.prefix);
    std::thread::sleep(Duration::from_millis(300));
    let b = hand_state(&set.prefix);
    for f in 0..4 {
        for j in 0..4 {
            let (qa, qb) = (
                a["desired_rad"][f][j].as_f64().unwrap_or(f64::NAN),
                b["desired_rad"][f][j].as_f64().unwrap_or(f64::NAN),
            );
            assert!((qa - qb).abs() < 1e-6, "finger {f} joint {j}: {qa} → {qb}");
        }
    }
    assert_eq!(b["active"]["outcome"], 0, "nothing runs: {}", b["active"]);
    let (_, out, _) = run(
        "dexctl",
        &["echo", "arm/state", "--count", "1", "--json"],
        &set.prefix,
    );
    let arm: Value = serde_json::from_str(out.lines().next().unwrap_or("")).expect("arm/state");
    assert_eq!(arm["moving"], 0, "{arm}");
}
