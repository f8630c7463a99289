//! The hand primitives process to process: `dexctl up --world guarded.toml`
//! starts the real hw_emu (finger nodes, tactile board and world) and the
//! real hand_ctl on a cannelloni hand bus over loopback, each test drives a
//! primitive with the real `dexctl hand …` command line, and the outcome is
//! judged by what the emulator measured: the joint angles and tendon forces
//! the emulated nodes report over the bus (`hand/state`) and the world
//! hw_emu steps (`emu/world`). Unlike the `hand_*.rs` tests, nothing of the
//! emulator runs inside the test process.
//!
//! In guarded.toml the hand points down with a 16 mm post midway between
//! the extended thumb (finger 0) and index (finger 1) pads; the middle and
//! ring fingers are straight and clear of it.
// Joint-by-joint comparisons of [finger][joint] arrays read best indexed.
#![allow(clippy::needless_range_loop)]

use std::f64::consts::PI;
use std::path::PathBuf;
use std::process::ExitStatus;
use std::time::Duration;

use dex_runtime::ipc::{Ipc, IpcService};
use dex_tests::{EmulatedSet, project_path, run, wait_until};
use hand_ctl::poses::PoseLibrary;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use serde_json::Value;
use shm_layout::emu::{EmuControl, EmuControlKind, ObjectState, WorldState};
use shm_layout::hand::HandState;
use shm_layout::services;

/// The post's radius in guarded.toml, m.
const POST_RADIUS_M: f64 = 0.008;
/// How far a pad may sink into the post (the world's contacts are
/// compliant): more means the finger went into the object, m.
const MAX_SINK_M: f64 = 0.001;

fn project(rel: &str) -> PathBuf {
    project_path(rel)
}

fn deg(rad: f64) -> f64 {
    rad.to_degrees()
}

/// A set up on guarded.toml, with this test's view of its shared memory;
/// stopped (SIGINT to `dexctl up`) when dropped.
struct Set {
    prefix: String,
    state: Subscriber<IpcService, HandState, ()>,
    world: Subscriber<IpcService, WorldState, ()>,
    control: Publisher<IpcService, EmuControl, ()>,
    _ipc: Ipc,
    /// Last: the set stops after this test's ports are closed.
    set: EmulatedSet,
}

impl Set {
    fn up() -> Set {
        let set = EmulatedSet::up("hwemu", "models/worlds/guarded.toml");
        let prefix = set.prefix.clone();
        let ipc = Ipc::open("hand_hw_emu_test", &prefix).expect("ipc");
        let state = ipc
            .subscriber::<HandState>(&services::HAND_STATE)
            .expect("hand/state");
        let world_sub = ipc
            .subscriber::<WorldState>(&services::EMU_WORLD)
            .expect("emu/world");
        let control = ipc
            .publisher::<EmuControl>(&services::EMU_CONTROL)
            .expect("emu/control");
        let set = Set {
            prefix,
            state,
            world: world_sub,
            control,
            _ipc: ipc,
            set,
        };
        // The servo is cycling and the world stepping before a test starts.
        let s = set.hand_state();
        assert!(s.cycle > 0, "hand/state cycle {}", s.cycle);
        let _ = set.post();
        set
    }

    /// The set's stderr, for failure messages.
    fn log(&self) -> String {
        self.set.up.stderr()
    }

    /// `dexctl hand --json ARGS…`: exit status, the outcome document, stderr.
    fn hand(&self, args: &[&str]) -> (ExitStatus, Value, String) {
        let mut argv = vec!["hand", "--json", "--timeout-s", "15"];
        argv.extend_from_slice(args);
        let (st, out, err) = run("dexctl", &argv, &self.prefix);
        let doc: Value = serde_json::from_str(out.trim()).unwrap_or_else(|e| {
            panic!(
                "dexctl {}: no JSON outcome ({e}); exit {st}; stdout:\n{out}\nstderr:\n{err}\nset stderr:\n{}",
                argv.join(" "),
                self.log()
            )
        });
        (st, doc, err)
    }

    /// `dexctl hand ARGS…`, which must succeed with `outcome`.
    fn hand_ok(&self, args: &[&str], outcome: &str) -> Value {
        let (st, doc, err) = self.hand(args);
        assert!(
            st.success() && doc["outcome"] == outcome,
            "dexctl hand {}: exit {st}, expected outcome {outcome}, got {doc}; stderr:\n{err}\nset stderr:\n{}",
            args.join(" "),
            self.log()
        );
        doc
    }

    /// A `hand/state` sample published after this call was made.
    fn hand_state(&self) -> HandState {
        while let Ok(Some(_)) = self.state.receive() {}
        let mut got = None;
        assert!(
            wait_until(Duration::from_secs(5), || {
                while let Ok(Some(s)) = self.state.receive() {
                    got = Some(*s);
                }
                got.is_some()
            }),
            "no hand/state; set stderr:\n{}",
            self.log()
        );
        got.expect("hand/state")
    }

    /// An `emu/world` sample published after this call was made.
    fn world(&self) -> WorldState {
        while let Ok(Some(_)) = self.world.receive() {}
        let mut got = None;
        assert!(
            wait_until(Duration::from_secs(5), || {
                while let Ok(Some(s)) = self.world.receive() {
                    got = Some(*s);
                }
                got.is_some()
            }),
            "no emu/world; set stderr:\n{}",
            self.log()
        );
        got.expect("emu/world")
    }

    /// The post as hw_emu last stepped it.
    fn post(&self) -> ObjectState {
        let w = self.world();
        *w.objects
            .iter()
            .take(w.n_objects as usize)
            .find(|o| o.name.as_str() == "post")
            .unwrap_or_else(|| panic!("no post in {}", w.world_file))
    }

    /// Pushes finger `f` joint `j` by `rad` through `emu/control`, as a
    /// person moving the finger would.
    fn push(&self, f: u8, j: u8, rad: f64) {
        self.control
            .send_copy(EmuControl {
                request_id: 1,
                kind: EmuControlKind::PushJoint.as_u8(),
                finger: f,
                joint: j,
                _pad: [0; 5],
                value: rad,
            })
            .expect("publish emu/control");
    }
}

/// Flexor − extensor of finger `f` joint `j`, N: the torque-carrying tendon
/// differential the emulated node measured.
fn pair_n(s: &HandState, f: usize, j: usize) -> f64 {
    s.flexor_n[f][j] - s.extensor_n[f][j]
}

/// Distance the post moved between two samples, m.
fn moved_m(a: &ObjectState, b: &ObjectState) -> f64 {
    (0..3)
        .map(|i| (a.position_m[i] - b.position_m[i]).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// The post's axis in the palm frame: a line along the palm's z (the hand
/// points down at an upright post) at palm y midway between the thumb and
/// index pads of the starting hand (where guarded.toml puts it). Returns
/// that y, m.
fn post_axis_y(start: &HandState) -> f64 {
    (start.tip_m[0][1] + start.tip_m[1][1]) / 2.0
}

#[test]
fn a_named_pose_arrives_at_its_angles_as_the_emulated_nodes_measure_them() {
    let set = Set::up();
    // 3_fing_preshape leaves thumb and index extended round the post and
    // tucks the ring: a pose that moves a finger far without meeting the post.
    let lib =
        PoseLibrary::load(&project("models/poses.toml"), &|_, _| (-PI, PI)).expect("pose library");
    let pose = *lib.get("3_fing_preshape").expect("3_fing_preshape");
    let before = set.hand_state();
    let post0 = set.post();
    let far = (0..4)
        .flat_map(|f| (0..4).map(move |j| (f, j)))
        .map(|(f, j)| (pose[f][j] - before.joint_rad[f][j]).abs())
        .fold(0.0, f64::max);
    assert!(
        deg(far) > 45.0,
        "the pose is only {:.1}° from where the hand starts: nothing to arrive at",
        deg(far)
    );
    let doc = set.hand_ok(&["pose", "3_fing_preshape"], "reached");
    assert_eq!(doc["kind"], "goto_pose", "{doc}");
    let after = set.hand_state();
    for f in 0..4 {
        for j in 0..4 {
            let err = deg(after.joint_rad[f][j] - pose[f][j]);
            assert!(
                err.abs() < 1.0,
                "finger {f} joint {j} measured {:.2}°, pose {:.2}° (started at {:.2}°)",
                deg(after.joint_rad[f][j]),
                deg(pose[f][j]),
                deg(before.joint_rad[f][j])
            );
        }
    }
    let post = set.post();
    assert!(
        post.held_by == 0 && post.on_table == 1 && moved_m(&post0, &post) < 1e-4,
        "the pose disturbed the post: {post:?}"
    );
}

#[test]
fn grasp_with_force_closes_thumb_and_index_on_the_post_over_threshold_without_moving_it() {
    let set = Set::up();
    let start = set.hand_state();
    let post0 = set.post();
    assert_eq!(post0.held_by, 0, "held before the grasp: {post0:?}");
    // emu/world carries the table as guarded.toml places it (the mapper's
    // scene takes it from there).
    let w = set.world();
    assert_eq!(
        (w.table_top_m, w.table_size_m, w.table_centre_m),
        (0.10, [0.9, 1.2], [0.55, 0.0])
    );
    for f in 0..2 {
        assert!(
            pair_n(&start, f, 1).abs() < 1.0,
            "finger {f} MCP pair loaded before the grasp: {:.2} N",
            pair_n(&start, f, 1)
        );
    }
    // Close MCP and PIP of thumb and index (0x0066), watch their MCP pairs
    // (0x0022), 200 cN = 2 N.
    let doc = set.hand_ok(&["grasp", "0x0066", "0x0022", "200"], "grasped");
    assert_eq!(doc["kind"], "grasp", "{doc}");
    let s = set.hand_state();
    for f in 0..2 {
        assert!(
            pair_n(&s, f, 1) > 2.0,
            "finger {f} MCP pair at {:.2} N (flexor {:.2}, extensor {:.2}) after the grasp",
            pair_n(&s, f, 1),
            s.flexor_n[f][1],
            s.extensor_n[f][1]
        );
    }
    // The fingers stopped at the post's surface, not in it: each pad's tip
    // is at least the post's radius (less the contact's give) from its axis,
    // on its own side.
    let axis = post_axis_y(&start);
    for (f, side) in [(0, -1.0), (1, 1.0)] {
        let off = (s.tip_m[f][1] - axis) * side;
        assert!(
            off > POST_RADIUS_M - MAX_SINK_M,
            "finger {f} pad tip {:.1} mm from the post's axis (radius {:.1} mm): inside the post",
            off * 1e3,
            POST_RADIUS_M * 1e3
        );
        assert!(
            off < POST_RADIUS_M + 0.002,
            "finger {f} pad tip {:.1} mm from the post's axis: not touching it",
            off * 1e3
        );
    }
    let post = set.post();
    assert_eq!(
        post.held_by, 0b0011,
        "the world does not see thumb and index holding the post: {post:?}"
    );
    assert!(
        moved_m(&post0, &post) < 1e-3,
        "the grasp pushed the post {:.2} mm: {post:?}",
        moved_m(&post0, &post) * 1e3
    );
}

#[test]
fn a_tactile_guarded_thumb_stops_on_the_post_and_the_free_middle_finger_reaches_its_target() {
    let set = Set::up();
    let start = set.hand_state();
    let post0 = set.post();
    // Thumb to MCP 30°, PIP 30° over 2 s: the post is in the way.
    let doc = set.hand_ok(
        &["guarded", "tactile", "0", "0", "3000", "3000", "0"],
        "contact",
    );
    assert_eq!(doc["finger_outcome"][0], "contact", "{doc}");
    let s = set.hand_state();
    for j in [1, 2] {
        assert!(
            deg(s.joint_rad[0][j]) < 30.0 - 15.0,
            "thumb joint {j} at {:.1}°: not stopped well short of its 30° target",
            deg(s.joint_rad[0][j])
        );
    }
    // It stopped where the post is, not on a spurious contact in free space.
    let off = post_axis_y(&start) - s.tip_m[0][1];
    assert!(
        off > POST_RADIUS_M - MAX_SINK_M && off < POST_RADIUS_M + 0.002,
        "the thumb pad stopped {:.1} mm from the post's axis (radius {:.1} mm)",
        off * 1e3,
        POST_RADIUS_M * 1e3
    );
    assert!(
        moved_m(&post0, &set.post()) < 1e-3,
        "the guarded thumb pushed the post"
    );
    // The middle finger, clear of the post, runs its whole move.
    let doc = set.hand_ok(
        &["guarded", "tactile", "2", "0", "3000", "3000", "0"],
        "reached",
    );
    assert_eq!(doc["finger_outcome"][2], "reached", "{doc}");
    let s2 = set.hand_state();
    for j in [1, 2] {
        assert!(
            (deg(s2.joint_rad[2][j]) - 30.0).abs() < 1.0,
            "middle joint {j} at {:.2}°, target 30°",
            deg(s2.joint_rad[2][j])
        );
    }
    // The thumb held where it stopped meanwhile.
    for j in 0..4 {
        assert!(
            (s2.joint_rad[0][j] - s.joint_rad[0][j]).abs() < 0.02,
            "thumb joint {j} drifted from {:.2}° to {:.2}°",
            deg(s.joint_rad[0][j]),
            deg(s2.joint_rad[0][j])
        );
    }
}

#[test]
fn a_limp_joint_follows_a_push_through_emu_control_while_a_held_one_springs_back() {
    let set = Set::up();
    // Middle (2) and ring (3) start straight, clear of the post; only the
    // middle's MCP (bit 4·2 + 1) goes limp.
    let doc = set.hand_ok(&["limp", "0x0200"], "running");
    assert_eq!(doc["kind"], "limp", "{doc}");
    let before = set.hand_state();
    let push = 0.4;
    set.push(2, 1, push);
    set.push(3, 1, push);
    let want = before.joint_rad[2][1] + push;
    let mut last = before;
    let followed = wait_until(Duration::from_secs(3), || {
        last = set.hand_state();
        (last.joint_rad[2][1] - want).abs() < 0.02 && (last.desired_rad[2][1] - want).abs() < 0.02
    });
    assert!(
        followed,
        "the limp middle MCP did not stay where pushed: measured {:.2}°, desired {:.2}°, pushed to {:.2}°",
        deg(last.joint_rad[2][1]),
        deg(last.desired_rad[2][1]),
        deg(want)
    );
    // Long enough for a held joint to have gone back (it does within ~100 ms).
    std::thread::sleep(Duration::from_millis(500));
    let s = set.hand_state();
    assert!(
        (s.joint_rad[2][1] - want).abs() < 0.02,
        "the limp middle MCP crept back to {:.2}° from {:.2}°",
        deg(s.joint_rad[2][1]),
        deg(want)
    );
    assert!(
        (s.joint_rad[3][1] - before.joint_rad[3][1]).abs() < 0.02,
        "the held ring MCP at {:.2}°, held at {:.2}° (pushed by {:.1}°)",
        deg(s.joint_rad[3][1]),
        deg(before.joint_rad[3][1]),
        deg(push)
    );
    for f in [0, 1, 3] {
        for j in 0..4 {
            assert!(
                (s.desired_rad[f][j] - before.desired_rad[f][j]).abs() < 1e-9,
                "finger {f} joint {j} desired moved during LIMP of the middle MCP"
            );
        }
    }
}

#[test]
fn hold_and_relax_succeed_and_a_failing_primitive_exits_non_zero_with_its_reason() {
    let set = Set::up();
    set.hand_ok(&["relax"], "reached");
    // The emulated nodes report relaxed (state 1) in their STATUS frames.
    let mut s = set.hand_state();
    assert!(
        wait_until(Duration::from_secs(2), || {
            s = set.hand_state();
            s.node.iter().all(|n| n.state == 1)
        }),
        "nodes not relaxed after RELAX: {:?}",
        s.node.map(|n| n.state)
    );
    set.hand_ok(&["hold"], "reached");
    // HOLD puts the nodes in hold mode (CONTROL mode 2): they report state 3.
    assert!(
        wait_until(Duration::from_secs(2), || {
            s = set.hand_state();
            s.node.iter().all(|n| n.state == 3)
        }),
        "nodes not holding after HOLD: {:?}",
        s.node.map(|n| n.state)
    );
    // HOLD keeps the measured position: a push on a held joint springs back.
    let held = s.joint_rad[2][1];
    set.push(2, 1, 0.3);
    std::thread::sleep(Duration::from_millis(500));
    let s = set.hand_state();
    assert!(
        (s.joint_rad[2][1] - held).abs() < 0.02,
        "middle MCP at {:.2}° after a push, held at {:.2}°",
        deg(s.joint_rad[2][1]),
        deg(held)
    );

    let (st, doc, _) = set.hand(&["pose", "no_such_pose"]);
    assert!(!st.success(), "an unknown pose exited {st}: {doc}");
    assert_eq!(doc["outcome"], "failed", "{doc}");
    let why = doc["message"].as_str().unwrap_or("");
    assert!(
        why.contains("unknown pose") && why.contains("no_such_pose"),
        "the failure does not say why: {doc}"
    );
    // Without --json the reason is printed too.
    let (st, out, _) = run("dexctl", &["hand", "pose", "no_such_pose"], &set.prefix);
    assert!(
        !st.success() && out.contains("failed") && out.contains("no_such_pose"),
        "exit {st}, stdout:\n{out}"
    );
}
