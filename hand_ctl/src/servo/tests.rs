//! The primitives against a small plant: joints that follow their targets
//! with a first-order lag and stop at "walls" that load their flexors.

use proptest::prelude::*;
use shm_layout::hand::{ContactKind, HandCommand, HandCommandKind, Outcome};

use super::*;

const K_WALL: f64 = 8.0;
const TAU_MAX: f64 = 0.4;
const ARM: f64 = 0.008;

struct Plant {
    q: FingerJoints,
    wall: [[Option<f64>; 4]; 4],
    faulted: [bool; 4],
    bits: [u8; 4],
    blocked: [[bool; 4]; 4],
    tactile: [bool; 4],
    estop: bool,
}

impl Plant {
    fn new() -> Self {
        Self {
            q: [[0.0, 0.1, 0.1, 0.1]; 4],
            wall: [[None; 4]; 4],
            faulted: [false; 4],
            bits: [0; 4],
            blocked: [[false; 4]; 4],
            tactile: [false; 4],
            estop: false,
        }
    }
    fn load(&self, f: usize, j: usize) -> f64 {
        self.wall[f][j].map_or(0.0, |w| (K_WALL * (self.q[f][j] - w)).max(0.0))
    }
    fn inputs(&self) -> Inputs {
        Inputs {
            joint_rad: self.q,
            flexor_n: core::array::from_fn(|f| {
                core::array::from_fn(|j| 5.0 + self.load(f, j) / ARM)
            }),
            extensor_n: [[5.0; 4]; 4],
            faulted: self.faulted,
            fault_bits: self.bits,
            tactile_contact: self.tactile,
            estop: self.estop,
        }
    }
    fn follow(&mut self, d: &FingerJoints) {
        for f in 0..4 {
            if self.faulted[f] {
                continue;
            }
            for j in 0..4 {
                if self.blocked[f][j] {
                    continue;
                }
                let mut q = self.q[f][j] + 0.3 * (d[f][j] - self.q[f][j]);
                if let Some(w) = self.wall[f][j] {
                    q = q.min(w + TAU_MAX / K_WALL);
                }
                self.q[f][j] = q;
            }
        }
    }
}

fn servo(p: &Plant) -> Servo {
    let robot = Robot::from_urdf_file(&Robot::default_model_path()).expect("model");
    let poses = PoseLibrary::load_for(&PoseLibrary::default_path(), &robot).expect("poses");
    Servo::new(ServoConfig::default(), robot, poses, &p.q)
}

fn run(s: &mut Servo, p: &mut Plant, cycles: usize) {
    for _ in 0..cycles {
        let inp = p.inputs();
        let d = *s.step(&inp);
        p.follow(&d);
    }
}

fn run_until_done(s: &mut Servo, p: &mut Plant, id: u64, max: usize) -> RequestStatus {
    for _ in 0..max {
        run(s, p, 1);
        if s.last_done().request_id == id {
            return *s.last_done();
        }
    }
    panic!(
        "request {id} did not end in {max} cycles: active {:?}",
        s.active()
    );
}

fn cmd(id: u64, kind: HandCommandKind) -> HandCommand {
    HandCommand::new(id, kind)
}

#[test]
fn grasp_closes_until_every_monitored_pair_is_over_threshold() {
    let mut p = Plant::new();
    p.wall[1][1] = Some(0.6);
    p.wall[2][1] = Some(0.8);
    let mut s = servo(&p);
    let mut c = cmd(1, HandCommandKind::Grasp);
    c.joint_mask = 0x0660;
    c.tendon_mask = 0x0220;
    c.force_threshold_n = 2.0;
    s.accept(&c, &p.inputs());
    let done = run_until_done(&mut s, &mut p, 1, 2000);
    assert_eq!(done.outcome, Outcome::Grasped.as_u8(), "{:?}", done.message);
    let inp = p.inputs();
    assert!(inp.diff(1, 1) > 2.0 && inp.diff(2, 1) > 2.0);
    // Stopped at the walls: the joints pressed in no further than the torque limit allows.
    assert!(p.q[1][1] <= 0.6 + TAU_MAX / K_WALL + 1e-9);
}

#[test]
fn grasp_fails_when_a_finger_closes_to_its_limit_without_contact() {
    let mut p = Plant::new();
    p.wall[1][1] = Some(0.6);
    let mut s = servo(&p);
    let mut c = cmd(2, HandCommandKind::Grasp);
    c.joint_mask = 0x0660;
    c.tendon_mask = 0x0220;
    c.force_threshold_n = 2.0;
    s.accept(&c, &p.inputs());
    let done = run_until_done(&mut s, &mut p, 2, 5000);
    assert_eq!(done.outcome, Outcome::Failed.as_u8());
    assert_eq!(
        done.message.as_str(),
        "grasp_force: finger 2 closed to its limit without contact"
    );
}

#[test]
fn grasp_fails_at_once_when_every_finger_stopped_but_a_monitored_pair_stays_unloaded() {
    // The contact loads joint 1 only; joint 2's pair is monitored too, so the
    // grasp can never complete: it says which pair instead of hanging.
    let mut p = Plant::new();
    p.wall[1][1] = Some(0.6);
    p.wall[2][1] = Some(0.6);
    let mut s = servo(&p);
    let mut c = cmd(3, HandCommandKind::Grasp);
    c.joint_mask = 0x0660;
    c.tendon_mask = 0x0660;
    c.force_threshold_n = 2.0;
    s.accept(&c, &p.inputs());
    let done = run_until_done(&mut s, &mut p, 3, 5000);
    assert_eq!(done.outcome, Outcome::Failed.as_u8());
    assert!(
        done.message.as_str().starts_with(
            "grasp_force: fingers stopped on contact; finger 1 joint 2 pair stays at 0.00 N < 2.00 N"
        ),
        "{}",
        done.message.as_str()
    );
    // ... and within a second of stopping (250 Hz), not at a caller's timeout.
    assert!(done.ended_cycle - done.accepted_cycle < 1000, "{done:?}");
}

#[test]
fn guarded_force_move_stops_the_touching_finger_and_the_other_goes_on() {
    let mut p = Plant::new();
    p.wall[1][2] = Some(0.5);
    let mut s = servo(&p);
    let mut c = cmd(3, HandCommandKind::Guarded);
    c.contact = ContactKind::Force.as_u8();
    c.finger_mask = 0b0110;
    c.target_rad = [
        [0.0, 0.1, 0.1, 0.1],
        [0.0, 0.1, 1.2, 0.1],
        [0.0, 0.1, 1.2, 0.1],
        [0.0, 0.1, 0.1, 0.1],
    ];
    c.duration_s = 2.0;
    s.accept(&c, &p.inputs());
    let done = run_until_done(&mut s, &mut p, 3, 1000);
    assert_eq!(done.outcome, Outcome::Contact.as_u8());
    assert_eq!(done.finger_outcome[1], Outcome::Contact.as_u8());
    assert_eq!(done.finger_outcome[2], Outcome::Reached.as_u8());
    assert!(
        p.q[1][2] < 0.6,
        "finger 1 stopped near the wall: {}",
        p.q[1][2]
    );
    assert!(
        (p.q[2][2] - 1.2).abs() < 0.01,
        "finger 2 went on: {}",
        p.q[2][2]
    );
}

#[test]
fn guarded_tactile_move_stops_on_the_pad_flag() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    let mut c = cmd(4, HandCommandKind::Guarded);
    c.contact = ContactKind::Tactile.as_u8();
    c.finger_mask = 0b0001;
    c.target_rad = [[0.0, 1.0, 1.0, 0.5]; 4];
    c.duration_s = 1.0;
    s.accept(&c, &p.inputs());
    run(&mut s, &mut p, 100);
    p.tactile[0] = true;
    let at = p.q[0];
    let done = run_until_done(&mut s, &mut p, 4, 10);
    assert_eq!(done.finger_outcome[0], Outcome::Contact.as_u8());
    run(&mut s, &mut p, 50);
    for j in 0..4 {
        assert!(
            (p.q[0][j] - at[j]).abs() < 0.02,
            "held where contact was sensed"
        );
    }
}

#[test]
fn position_contact_is_the_tip_lagging_its_target() {
    let mut p = Plant::new();
    p.wall[3][1] = Some(0.4);
    let mut s = servo(&p);
    let mut c = cmd(5, HandCommandKind::Guarded);
    c.contact = ContactKind::Position.as_u8();
    c.finger_mask = 0b1000;
    c.target_rad = [[0.0, 1.4, 0.1, 0.1]; 4];
    c.duration_s = 2.0;
    s.accept(&c, &p.inputs());
    let done = run_until_done(&mut s, &mut p, 5, 1000);
    assert_eq!(done.finger_outcome[3], Outcome::Contact.as_u8());
}

#[test]
fn limp_joints_follow_a_push_and_the_others_hold() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    let mut c = cmd(6, HandCommandKind::Limp);
    c.joint_mask = 0x0020;
    s.accept(&c, &p.inputs());
    run(&mut s, &mut p, 5);
    p.q[1][1] += 0.3;
    p.q[2][1] += 0.3;
    run(&mut s, &mut p, 50);
    assert!(
        (p.q[1][1] - 0.4).abs() < 0.01,
        "limp joint stayed where pushed: {}",
        p.q[1][1]
    );
    assert!(
        (p.q[2][1] - 0.1).abs() < 0.01,
        "held joint went back: {}",
        p.q[2][1]
    );
}

#[test]
fn a_stale_stream_holds_and_newest_target_wins() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    let mut c = cmd(7, HandCommandKind::Stream);
    c.finger_mask = 0b0010;
    c.target_rad = [[0.0, 0.5, 0.5, 0.5]; 4];
    s.accept(&c, &p.inputs());
    run(&mut s, &mut p, 1);
    let mut c2 = c;
    c2.request_id = 8;
    c2.target_rad = [[0.0, 0.6, 0.6, 0.6]; 4];
    s.accept(&c2, &p.inputs());
    let stale = s.config().stream_stale_cycles as usize;
    // 30 ms at 250 Hz: a 100 Hz refresh (every 2.5 cycles) keeps it going.
    assert_eq!(stale, 8);
    run(&mut s, &mut p, stale);
    assert_eq!(s.desired()[1], [0.0, 0.6, 0.6, 0.6]);
    assert_eq!(s.active().request_id, 8);
    run(&mut s, &mut p, 2);
    assert_eq!(s.last_done().request_id, 8);
    assert!(s.last_done().message.as_str().starts_with("stream stale"));
    assert_eq!(s.desired()[1], p.q[1]);
}

#[test]
fn estop_holds_the_measured_position_within_one_cycle_and_refuses_requests() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    let mut c = cmd(9, HandCommandKind::TrajectoryJoint);
    c.target_rad = [[0.0, 1.0, 1.0, 1.0]; 4];
    c.duration_s = 1.0;
    s.accept(&c, &p.inputs());
    run(&mut s, &mut p, 60);
    p.estop = true;
    let at = p.q;
    let d = *s.step(&p.inputs());
    assert_eq!(d, at);
    assert_eq!(s.last_done().outcome, Outcome::Failed.as_u8());
    assert_eq!(s.last_done().message.as_str(), "emergency stop");
    s.accept(&cmd(10, HandCommandKind::GotoPose), &p.inputs());
    s.step(&p.inputs());
    assert_eq!(s.last_done().request_id, 10);
    assert_eq!(s.last_done().outcome, Outcome::Failed.as_u8());
}

#[test]
fn a_faulted_finger_holds_while_the_others_go_on() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    let mut c = cmd(11, HandCommandKind::TrajectoryJoint);
    c.target_rad = [[0.0, 1.0, 1.0, 1.0]; 4];
    c.duration_s = 1.0;
    s.accept(&c, &p.inputs());
    run(&mut s, &mut p, 50);
    p.faulted[2] = true;
    let held = p.q[2];
    let done = run_until_done(&mut s, &mut p, 11, 400);
    // The others went on to the end; the move fails and names the finger that held.
    assert!((p.q[1][1] - 1.0).abs() < 0.01);
    assert!((p.q[3][1] - 1.0).abs() < 0.01);
    assert_eq!(s.desired()[2], held);
    assert_eq!(done.outcome, Outcome::Failed.as_u8());
    assert_eq!(done.finger_outcome[2], Outcome::Failed.as_u8());
    let m = done.message.as_str();
    assert!(m.starts_with("finger 2 faulted and held"), "{m:?}");
    assert!(m.contains("trajectory ended"), "{m:?}");
}

#[test]
fn goto_pose_arrives_and_unknown_poses_are_refused_with_the_list() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    let mut c = cmd(12, HandCommandKind::GotoPose);
    c.pose.set("3_fing_preshape");
    s.accept(&c, &p.inputs());
    let done = run_until_done(&mut s, &mut p, 12, 500);
    assert_eq!(done.outcome, Outcome::Reached.as_u8());
    let mut c = cmd(13, HandCommandKind::GotoPose);
    c.pose.set("nope");
    s.accept(&c, &p.inputs());
    s.step(&p.inputs());
    assert_eq!(s.last_done().outcome, Outcome::Failed.as_u8());
    let m = s.last_done().message.as_str().to_string();
    assert!(m.contains("open_hand"), "{m:?}");
    // Whole names only, and what did not fit is counted, not cut.
    let listed = m.split("the library has").nth(1).unwrap_or("");
    let words: Vec<&str> = listed.split_whitespace().collect();
    let (names, rest) = match words.iter().position(|w| w.starts_with('+')) {
        Some(i) => (&words[..i], &words[i..]),
        None => (&words[..], &words[words.len()..]),
    };
    let library: Vec<String> =
        PoseLibrary::load(&PoseLibrary::default_path(), &|_, _| (-10.0, 10.0))
            .expect("poses")
            .names()
            .map(str::to_string)
            .collect();
    assert!(
        names.iter().all(|n| library.iter().any(|l| l == n)),
        "{m:?}"
    );
    if names.len() < library.len() {
        assert_eq!(
            rest,
            [format!("+{}", library.len() - names.len()).as_str(), "more"],
            "{m:?}"
        );
    }
    assert!(!m.ends_with(' '), "{m:?}");
}

#[test]
fn a_paused_trajectory_stands_while_a_grasp_goes_on_and_resumes_where_it_stopped() {
    let mut p = Plant::new();
    p.wall[2][1] = Some(0.6);
    let mut s = servo(&p);
    // Finger 1 on a 1 s joint trajectory (250 cycles), finger 2 grasping.
    let mut t = cmd(30, HandCommandKind::TrajectoryJoint);
    t.finger_mask = 0b0010;
    t.target_rad[1] = [0.0, 1.0, 1.0, 0.5];
    t.duration_s = 1.0;
    s.accept(&t, &p.inputs());
    let mut g = cmd(31, HandCommandKind::Grasp);
    g.joint_mask = 0x0600;
    g.tendon_mask = 0x0200;
    g.force_threshold_n = 2.0;
    s.accept(&g, &p.inputs());
    run(&mut s, &mut p, 100);
    let before = s.desired()[1];
    let grasp_before = s.desired()[2][1];
    s.accept(&cmd(32, HandCommandKind::Pause), &p.inputs());
    run(&mut s, &mut p, 1);
    assert_eq!(s.last_done().request_id, 32);
    assert_eq!(s.last_done().outcome, Outcome::Reached.as_u8());
    assert_eq!(s.paused(), FingerMask::ALL);
    let at_pause = s.desired()[1];
    run(&mut s, &mut p, 200);
    // The trajectory stood (1 s of pause: it would have ended), the grasp went on.
    assert_eq!(s.desired()[1], at_pause, "moved while paused");
    assert_eq!(
        at_pause, before,
        "the pause takes effect in the cycle it arrives"
    );
    assert!(at_pause[1] > 0.2 && at_pause[1] < 0.9, "{at_pause:?}");
    assert!(s.desired()[2][1] > grasp_before, "the grasp stood too");
    s.accept(&cmd(33, HandCommandKind::Resume), &p.inputs());
    run(&mut s, &mut p, 1);
    assert_eq!(s.paused(), FingerMask::NONE);
    // The rest of the trajectory takes the rest of its time: 150 cycles more.
    run(&mut s, &mut p, 140);
    // 100 cycles before the pause, 141 after: where 241 of 250 cycles put it.
    let expected = 0.1 + 0.9 * super::trajectory::min_jerk(241.0 / 250.0);
    assert!(
        (s.desired()[1][1] - expected).abs() < 1e-9 && expected < 0.9999,
        "{:?} vs {expected}",
        s.desired()[1]
    );
    let done = run_until_done(&mut s, &mut p, 30, 30);
    assert_eq!(done.outcome, Outcome::Reached.as_u8(), "{:?}", done.message);
    assert!((s.desired()[1][1] - 1.0).abs() < 1e-9);
}

#[test]
fn a_pause_of_some_fingers_leaves_the_others_trajectories_running() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    for (id, f) in [(50, 1usize), (51, 2)] {
        let mut t = cmd(id, HandCommandKind::TrajectoryJoint);
        t.finger_mask = 1 << f;
        t.target_rad[f] = [0.0, 1.0, 1.0, 0.5];
        t.duration_s = 0.4;
        s.accept(&t, &p.inputs());
    }
    run(&mut s, &mut p, 20);
    let mut pause = cmd(52, HandCommandKind::Pause);
    pause.finger_mask = 0b0010;
    s.accept(&pause, &p.inputs());
    let at_pause = s.desired()[1];
    // Finger 2's motion ends on time; finger 1's stands.
    let done = run_until_done(&mut s, &mut p, 51, 100);
    assert_eq!(done.outcome, Outcome::Reached.as_u8());
    assert!(done.ended_cycle - done.accepted_cycle <= 101, "{done:?}");
    assert_eq!(s.desired()[1], at_pause);
    s.accept(&cmd(53, HandCommandKind::Resume), &p.inputs());
    let done = run_until_done(&mut s, &mut p, 50, 100);
    assert_eq!(done.outcome, Outcome::Reached.as_u8());
}

#[test]
fn a_new_motion_request_ends_a_pause_left_behind() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    s.accept(&cmd(40, HandCommandKind::Pause), &p.inputs());
    run(&mut s, &mut p, 1);
    let mut c = cmd(41, HandCommandKind::TrajectoryPose);
    c.pose.set("open_hand");
    c.duration_s = 0.2;
    s.accept(&c, &p.inputs());
    assert_eq!(s.paused(), FingerMask::NONE);
    let done = run_until_done(&mut s, &mut p, 41, 200);
    assert_eq!(done.outcome, Outcome::Reached.as_u8());
}

#[test]
fn fingertip_trajectory_targets_lie_on_the_straight_line() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    let q0 = p.q[1];
    let a = s.tip(1, &q0);
    let b = s.tip(1, &[0.05, 0.5, 0.4, 0.3]);
    let mut c = cmd(14, HandCommandKind::TrajectoryTip);
    c.finger_mask = 0b0010;
    c.tip_m[1] = [b.x, b.y, b.z];
    c.duration_s = 1.0;
    s.accept(&c, &p.inputs());
    let dir = (b - a).normalize();
    for _ in 0..260 {
        run(&mut s, &mut p, 1);
        let t = s.tip(1, &s.desired()[1]);
        let off = (t - a) - dir * (t - a).dot(&dir);
        assert!(off.norm() < 6e-4, "{} m off the line", off.norm());
    }
    assert_eq!(s.last_done().outcome, Outcome::Reached.as_u8());
    assert!((s.tip(1, &s.desired()[1]) - b).norm() < 6e-4);
}

#[test]
fn duplicates_are_ignored_and_a_newer_request_preempts() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    let mut c = cmd(20, HandCommandKind::TrajectoryJoint);
    c.target_rad = [[0.0, 1.0, 1.0, 1.0]; 4];
    c.duration_s = 1.0;
    s.accept(&c, &p.inputs());
    run(&mut s, &mut p, 10);
    s.accept(&c, &p.inputs());
    assert_eq!(s.active().accepted_cycle, 0);
    s.accept(&cmd(21, HandCommandKind::Hold), &p.inputs());
    // Hold ends at once; the trajectory it replaced was preempted on the way,
    // and each outcome is shown for a cycle of its own.
    s.step(&p.inputs());
    assert_eq!(s.last_done().request_id, 20);
    assert_eq!(s.last_done().outcome, Outcome::Preempted.as_u8());
    s.step(&p.inputs());
    assert_eq!(s.last_done().request_id, 21);
    assert_eq!(s.active().request_id, 0);
}

#[test]
fn guarded_moves_of_two_fingers_run_side_by_side() {
    let mut p = Plant::new();
    p.wall[0][2] = Some(0.4);
    p.wall[1][2] = Some(0.7);
    let mut s = servo(&p);
    let mut c = cmd(30, HandCommandKind::Guarded);
    c.contact = ContactKind::Force.as_u8();
    c.finger_mask = 0b0001;
    c.target_rad = [[0.0, 0.1, 1.2, 0.1]; 4];
    c.duration_s = 2.0;
    s.accept(&c, &p.inputs());
    run(&mut s, &mut p, 50);
    let mut c1 = c;
    c1.request_id = 31;
    c1.finger_mask = 0b0010;
    s.accept(&c1, &p.inputs());
    let mut ended = Vec::new();
    for _ in 0..1000 {
        run(&mut s, &mut p, 1);
        let d = *s.last_done();
        if d.request_id != 0
            && !ended
                .iter()
                .any(|e: &RequestStatus| e.request_id == d.request_id)
        {
            ended.push(d);
        }
        if ended.len() == 2 {
            break;
        }
    }
    assert_eq!(ended.len(), 2, "{ended:?}");
    assert_eq!(ended[0].request_id, 30);
    assert_eq!(ended[0].finger_outcome[0], Outcome::Contact.as_u8());
    assert_eq!(ended[1].finger_outcome[1], Outcome::Contact.as_u8());
    assert!(
        p.q[0][2] < 0.5 && p.q[1][2] > 0.65 && p.q[1][2] < 0.8,
        "{:?}",
        p.q
    );
}

#[test]
fn tendon_limit_stops_further_flexion() {
    let mut p = Plant::new();
    p.wall[1][1] = Some(0.3);
    let mut s = servo(&p);
    let mut inp = p.inputs();
    inp.flexor_n[1][1] = 500.0;
    let mut c = cmd(22, HandCommandKind::Goto);
    c.finger_mask = 0b0010;
    c.target_rad = [[0.0, 1.2, 0.1, 0.1]; 4];
    s.accept(&c, &inp);
    let d = *s.step(&inp);
    assert_eq!(d[1][1], p.q[1][1]);
    assert!(s.tendon_limit_hits > 0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn commands_never_leave_the_joint_limits(
        targets in prop::array::uniform16(-10.0f64..10.0),
        kind in 0u8..11,
        mask in any::<u16>(),
    ) {
        let mut p = Plant::new();
        let mut s = servo(&p);
        let mut c = HandCommand::new(1, HandCommandKind::try_from(kind).unwrap_or(HandCommandKind::Goto));
        c.target_rad = core::array::from_fn(|f| core::array::from_fn(|j| targets[4 * f + j]));
        c.joint_mask = mask;
        c.tendon_mask = mask;
        c.finger_mask = (mask & 0xF) as u8;
        c.force_threshold_n = 1.0;
        c.duration_s = 0.1;
        c.pose.set("fist");
        s.accept(&c, &p.inputs());
        for _ in 0..60 {
            let inp = p.inputs();
            let d = *s.step(&inp);
            for f in 0..4 {
                for j in 0..4 {
                    let (lo, hi) = s.limits()[f][j];
                    prop_assert!(d[f][j] >= lo && d[f][j] <= hi, "f{f} j{j} = {}", d[f][j]);
                }
            }
            p.follow(&d);
        }
    }
}

/// The reproduction: close finger 1's PIP (0x0040) while watching its
/// MCP pair (0x0020), with the PIP blocked: nothing loads the watched pair.
fn blocked_pip_grasp(id: u64) -> (Plant, HandCommand) {
    let mut p = Plant::new();
    p.blocked[1][2] = true;
    let mut c = cmd(id, HandCommandKind::Grasp);
    c.joint_mask = 0x0040;
    c.tendon_mask = 0x0020;
    c.force_threshold_n = 3.0;
    (p, c)
}

#[test]
fn grasp_fails_when_a_closing_joint_stalls_short_of_its_target_without_the_monitored_contact() {
    let (mut p, c) = blocked_pip_grasp(40);
    let mut s = servo(&p);
    s.accept(&c, &p.inputs());
    let done = run_until_done(&mut s, &mut p, 40, 5000);
    assert_eq!(done.outcome, Outcome::Failed.as_u8(), "{:?}", done.message);
    let m = done.message.as_str();
    assert!(
        m.starts_with("grasp_force: finger 1 joint 2 stalled")
            && m.contains("no monitored contact"),
        "{m}"
    );
    // Within a second of the stall (250 Hz), not at a caller's timeout.
    assert!(done.ended_cycle - done.accepted_cycle < 250, "{done:?}");
}

#[test]
fn a_grasp_fails_at_its_time_limit() {
    // The request's own limit (duration_s) is shorter than the stall rule's 0.5 s.
    let (mut p, mut c) = blocked_pip_grasp(41);
    c.duration_s = 0.2;
    let mut s = servo(&p);
    s.accept(&c, &p.inputs());
    let done = run_until_done(&mut s, &mut p, 41, 5000);
    assert_eq!(done.outcome, Outcome::Failed.as_u8());
    assert_eq!(
        done.message.as_str(),
        "grasp_force: no grasp within its 0.2 s limit"
    );
    assert_eq!(done.ended_cycle - done.accepted_cycle, 50);
    assert_eq!(GRASP_TIME_LIMIT_S, 10.0);
}

#[test]
fn a_finger_back_from_a_dropout_rejoins_its_trajectory_and_the_move_succeeds() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    let mut c = cmd(42, HandCommandKind::TrajectoryJoint);
    c.target_rad = [[0.0, 1.0, 1.0, 1.0]; 4];
    c.duration_s = 1.0;
    s.accept(&c, &p.inputs());
    run(&mut s, &mut p, 50);
    p.faulted[2] = true;
    run(&mut s, &mut p, 60);
    let held = p.q[2];
    assert_eq!(s.desired()[2], held, "held while out");
    assert_eq!(s.finger_flags(2).frozen, 1);
    p.faulted[2] = false;
    run(&mut s, &mut p, 1);
    // It steps to where the motion is now, not back to where it stopped.
    assert!(s.desired()[2][1] > held[1] + 0.05, "{:?}", s.desired()[2]);
    let done = run_until_done(&mut s, &mut p, 42, 400);
    assert_eq!(done.outcome, Outcome::Reached.as_u8(), "{:?}", done.message);
    assert!((p.q[2][1] - 1.0).abs() < 0.01, "{:?}", p.q[2]);
    assert_eq!(s.finger_flags(2).frozen, 0);
}

#[test]
fn a_finger_still_out_when_its_motion_ends_fails_it() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    let mut c = cmd(43, HandCommandKind::TrajectoryJoint);
    c.target_rad = [[0.0, 1.0, 1.0, 1.0]; 4];
    c.duration_s = 0.5;
    s.accept(&c, &p.inputs());
    run(&mut s, &mut p, 20);
    p.faulted[1] = true;
    let done = run_until_done(&mut s, &mut p, 43, 400);
    assert_eq!(done.outcome, Outcome::Failed.as_u8());
    assert!(
        done.message
            .as_str()
            .starts_with("finger 1 faulted and held")
    );
}

#[test]
fn a_finger_back_in_a_guarded_position_move_gives_no_false_contact() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    let mut c = cmd(44, HandCommandKind::Guarded);
    c.contact = ContactKind::Position.as_u8();
    c.finger_mask = 0b0010;
    c.target_rad = [[0.0, 1.2, 1.2, 0.6]; 4];
    c.duration_s = 1.5;
    s.accept(&c, &p.inputs());
    run(&mut s, &mut p, 60);
    p.faulted[1] = true;
    run(&mut s, &mut p, 150);
    p.faulted[1] = false;
    let done = run_until_done(&mut s, &mut p, 44, 1000);
    assert_eq!(done.outcome, Outcome::Reached.as_u8(), "{:?}", done.message);
    assert_eq!(done.finger_outcome[1], Outcome::Reached.as_u8());
    assert!((p.q[1][1] - 1.2).abs() < 0.02, "{:?}", p.q[1]);
}

#[test]
fn a_real_contact_after_rejoining_a_guarded_move_is_still_seen() {
    let mut p = Plant::new();
    p.wall[1][1] = Some(0.9);
    let mut s = servo(&p);
    let mut c = cmd(45, HandCommandKind::Guarded);
    c.contact = ContactKind::Position.as_u8();
    c.finger_mask = 0b0010;
    c.target_rad = [[0.0, 1.4, 0.1, 0.1]; 4];
    c.duration_s = 2.0;
    s.accept(&c, &p.inputs());
    run(&mut s, &mut p, 40);
    p.faulted[1] = true;
    run(&mut s, &mut p, 40);
    p.faulted[1] = false;
    let done = run_until_done(&mut s, &mut p, 45, 1000);
    assert_eq!(done.finger_outcome[1], Outcome::Contact.as_u8(), "{done:?}");
}

#[test]
fn an_over_force_bit_holds_its_finger_and_the_outcome_names_it() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    let mut c = cmd(46, HandCommandKind::TrajectoryJoint);
    c.target_rad = [[0.0, 1.0, 1.0, 1.0]; 4];
    c.duration_s = 1.0;
    s.accept(&c, &p.inputs());
    run(&mut s, &mut p, 60);
    p.bits[1] = fault_bit::OVER_FORCE;
    run(&mut s, &mut p, 1);
    let held = p.q[1];
    let done = run_until_done(&mut s, &mut p, 46, 400);
    assert_eq!(s.desired()[1], held);
    assert_eq!(s.finger_flags(1).held_for, fault_bit::OVER_FORCE);
    assert_eq!(done.outcome, Outcome::Failed.as_u8());
    assert_eq!(
        done.message.as_str(),
        "finger 1 faulted and held (over-force (bit 1)); the others: trajectory ended"
    );
    assert!((p.q[2][1] - 1.0).abs() < 0.01, "the others went on");
}

#[test]
fn bits_left_by_a_gone_condition_are_cleared_when_a_request_starts() {
    let mut p = Plant::new();
    p.bits = [fault_bit::COMMAND_TIMEOUT, 0, fault_bit::OVER_FORCE, 0];
    let mut s = servo(&p);
    run(&mut s, &mut p, 2);
    // Over-force holds finger 2 while nothing runs.
    assert_eq!(s.finger_flags(2).held_for, fault_bit::OVER_FORCE);
    assert_eq!(s.take_clear().bits(), 0);
    let mut c = cmd(47, HandCommandKind::TrajectoryJoint);
    c.target_rad = [[0.0, 0.6, 0.6, 0.6]; 4];
    c.duration_s = 0.5;
    s.accept(&c, &p.inputs());
    // The flag goes to the nodes that report bits; the process sends it.
    assert_eq!(s.take_clear().bits(), 0b0101);
    assert_eq!(s.take_clear().bits(), 0);
    // The nodes report the bits gone: finger 2 moves with the others.
    p.bits = [0; 4];
    let done = run_until_done(&mut s, &mut p, 47, 400);
    assert_eq!(done.outcome, Outcome::Reached.as_u8(), "{:?}", done.message);
    assert!((p.q[2][1] - 0.6).abs() < 0.01);
}

#[test]
fn a_bit_that_comes_back_after_the_clear_holds_the_finger() {
    let mut p = Plant::new();
    p.bits[3] = fault_bit::OVER_TEMPERATURE;
    let mut s = servo(&p);
    let mut c = cmd(48, HandCommandKind::TrajectoryJoint);
    c.target_rad = [[0.0, 0.8, 0.8, 0.8]; 4];
    c.duration_s = 1.0;
    s.accept(&c, &p.inputs());
    assert_eq!(s.take_clear().bits(), 0b1000);
    // The node is still hot: after the grace the bit holds the finger.
    let done = run_until_done(&mut s, &mut p, 48, 400);
    assert_eq!(done.outcome, Outcome::Failed.as_u8());
    assert!(
        done.message
            .as_str()
            .starts_with("finger 3 faulted and held (over-temperature (bit 3))"),
        "{:?}",
        done.message
    );
    assert!(p.q[3][1] < 0.5, "held after the grace: {:?}", p.q[3]);
}

#[test]
fn clear_sends_the_flag_and_reports_bits_that_stay() {
    let mut p = Plant::new();
    p.bits = [fault_bit::COMMAND_TIMEOUT; 4];
    let mut s = servo(&p);
    s.accept(&cmd(49, HandCommandKind::Clear), &p.inputs());
    assert_eq!(s.take_clear().bits(), 0xF);
    p.bits = [0; 4];
    let done = run_until_done(&mut s, &mut p, 49, 100);
    assert_eq!(done.outcome, Outcome::Reached.as_u8());
    assert_eq!(done.message.as_str(), "fault bits cleared");
    p.bits[3] = fault_bit::OVER_TEMPERATURE;
    s.accept(&cmd(50, HandCommandKind::Clear), &p.inputs());
    assert_eq!(s.take_clear().bits(), 0xF);
    let done = run_until_done(&mut s, &mut p, 50, 200);
    assert_eq!(done.outcome, Outcome::Failed.as_u8());
    assert_eq!(
        done.message.as_str(),
        "finger 3 still reports over-temperature (bit 3)"
    );
}

#[test]
fn clear_does_not_stop_a_running_motion() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    let mut c = cmd(51, HandCommandKind::TrajectoryJoint);
    c.target_rad = [[0.0, 0.8, 0.8, 0.8]; 4];
    c.duration_s = 0.5;
    s.accept(&c, &p.inputs());
    run(&mut s, &mut p, 10);
    s.accept(&cmd(52, HandCommandKind::Clear), &p.inputs());
    let done = run_until_done(&mut s, &mut p, 51, 400);
    assert_eq!(done.outcome, Outcome::Reached.as_u8(), "{:?}", done.message);
}

#[test]
fn hold_puts_the_nodes_in_hold_mode_until_the_next_request() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    s.accept(&cmd(53, HandCommandKind::Hold), &p.inputs());
    run(&mut s, &mut p, 1);
    assert_eq!(s.modes(), &[NodeMode::Hold; 4]);
    let mut c = cmd(54, HandCommandKind::Goto);
    c.finger_mask = 0b0010;
    c.target_rad = [[0.0, 0.3, 0.3, 0.3]; 4];
    s.accept(&c, &p.inputs());
    run(&mut s, &mut p, 1);
    assert_eq!(
        s.modes(),
        &[
            NodeMode::Hold,
            NodeMode::Servo,
            NodeMode::Hold,
            NodeMode::Hold
        ]
    );
}

#[test]
fn a_goto_beyond_the_joint_limits_says_it_was_clamped() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    let hi = s.limits()[1][2].1;
    let mut c = cmd(55, HandCommandKind::Goto);
    c.finger_mask = 0b0010;
    c.target_rad = [[0.0, 0.3, 3.0, 0.3]; 4];
    s.accept(&c, &p.inputs());
    let done = run_until_done(&mut s, &mut p, 55, 500);
    assert_eq!(done.outcome, Outcome::Reached.as_u8());
    assert_eq!(
        done.message.as_str(),
        format!(
            "arrived; finger 1 joint 2 target clamped to its limit {:.1}°",
            hi.to_degrees()
        )
    );
    // Targets of fingers the request does not drive are not reported.
    let mut c = cmd(56, HandCommandKind::Goto);
    c.finger_mask = 0b0010;
    c.target_rad = [[9.0; 4], [0.0, 0.3, 0.3, 0.3], [9.0; 4], [9.0; 4]];
    s.accept(&c, &p.inputs());
    let done = run_until_done(&mut s, &mut p, 56, 500);
    assert_eq!(done.message.as_str(), "arrived");
}

#[test]
fn a_goto_beyond_the_limits_at_several_joints_names_every_one() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    let mut c = cmd(58, HandCommandKind::Goto);
    c.finger_mask = 0b0110;
    c.target_rad = [
        [9.0; 4],
        [0.0, 0.3, 3.0, 3.0],
        [-3.0, 0.3, 0.3, 0.3],
        [9.0; 4],
    ];
    s.accept(&c, &p.inputs());
    let done = run_until_done(&mut s, &mut p, 58, 500);
    assert_eq!(done.outcome, Outcome::Reached.as_u8(), "{:?}", done.message);
    assert_eq!(
        done.message.as_str(),
        "arrived; clamped to limits: f1 j23, f2 j0"
    );
    // All sixteen fit in the message, whatever note comes before.
    let mut c = cmd(59, HandCommandKind::TrajectoryJoint);
    c.target_rad = [[9.0; 4]; 4];
    c.duration_s = 0.1;
    s.accept(&c, &p.inputs());
    let done = run_until_done(&mut s, &mut p, 59, 500);
    assert_eq!(
        done.message.as_str(),
        "trajectory ended; clamped to limits: f0 j0123, f1 j0123, f2 j0123, f3 j0123"
    );
}

#[test]
fn a_goto_that_arrives_inside_the_clear_grace_is_held_and_fails_naming_the_bits() {
    let mut p = Plant::new();
    p.bits[1] = fault_bit::OVER_FORCE | fault_bit::JOINT_LIMIT;
    let mut s = servo(&p);
    // To where finger 1 is: without the grace it arrives in the first cycle.
    let mut c = cmd(60, HandCommandKind::Goto);
    c.finger_mask = 0b0010;
    c.target_rad[1] = p.q[1];
    s.accept(&c, &p.inputs());
    assert_eq!(s.take_clear().bits(), 0b0010);
    // The node goes on reporting the bits: the goto is held, then fails.
    let done = run_until_done(&mut s, &mut p, 60, 400);
    assert_eq!(done.outcome, Outcome::Failed.as_u8(), "{:?}", done.message);
    assert_eq!(
        done.message.as_str(),
        "finger 1 faulted and held (over-force (bit 1), joint limit (bit 2)); the others: arrived"
    );
    assert_eq!(done.finger_outcome[1], Outcome::Failed.as_u8());
    assert_eq!(
        s.finger_flags(1).held_for,
        fault_bit::OVER_FORCE | fault_bit::JOINT_LIMIT
    );
    assert_eq!(s.finger_flags(1).frozen, 1);
    let grace = (CLEAR_GRACE_S * s.config().rate_hz).round() as u64;
    assert!(
        done.ended_cycle - done.accepted_cycle >= grace,
        "ended {} cycles after it was accepted, inside the {grace}-cycle grace",
        done.ended_cycle - done.accepted_cycle
    );
    // The same goto on a node whose bits go when cleared arrives.
    let mut c = cmd(61, HandCommandKind::Goto);
    c.finger_mask = 0b0010;
    c.target_rad[1] = p.q[1];
    s.accept(&c, &p.inputs());
    p.bits[1] = 0;
    let done = run_until_done(&mut s, &mut p, 61, 400);
    assert_eq!(done.outcome, Outcome::Reached.as_u8(), "{:?}", done.message);
    assert_eq!(done.message.as_str(), "arrived");
}

#[test]
fn a_goto_held_by_the_tendon_limit_says_so() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    let mut c = cmd(57, HandCommandKind::Goto);
    c.finger_mask = 0b0010;
    c.target_rad = [[0.0, 1.2, 0.1, 0.1]; 4];
    c.duration_s = 0.2;
    let over = |p: &Plant| {
        let mut i = p.inputs();
        i.flexor_n[1][1] = 500.0;
        i
    };
    s.accept(&c, &over(&p));
    let mut done = None;
    for _ in 0..200 {
        let d = *s.step(&over(&p));
        p.follow(&d);
        if s.last_done().request_id == 57 {
            done = Some(*s.last_done());
            break;
        }
        assert_eq!(s.finger_flags(1).tendon_held, 0b0010);
    }
    let done = done.expect("the goto ended");
    assert_eq!(done.outcome, Outcome::Failed.as_u8());
    let m = done.message.as_str();
    assert!(
        m.starts_with("goto held by the tendon force limit: finger 1 joint 1 stopped"),
        "{m}"
    );
}

#[test]
fn measured_angles_beyond_the_model_limits_are_flagged() {
    let mut p = Plant::new();
    let mut s = servo(&p);
    run(&mut s, &mut p, 1);
    assert_eq!(s.finger_flags(2).beyond_limits, 0);
    let hi = s.limits()[2][3].1;
    p.q[2][3] = hi + 0.2;
    let inp = p.inputs();
    s.step(&inp);
    assert_eq!(s.finger_flags(2).beyond_limits, 0b1000);
    // ... and the command goes back inside: that is a clamp.
    assert_eq!(s.finger_flags(2).clamped, 0);
}

#[test]
fn nan_negative_and_absurd_numbers_are_refused_naming_the_field() {
    let p = Plant::new();
    let mut s = servo(&p);
    let guarded = |id: u64, threshold: f64, duration_s: f64| {
        let mut c = cmd(id, HandCommandKind::Guarded);
        c.contact = ContactKind::Force.as_u8();
        c.finger_mask = 0b0010;
        c.target_rad = [[0.0, 0.5, 0.5, 0.1]; 4];
        c.force_threshold_n = threshold;
        c.duration_s = duration_s;
        c
    };
    for (id, c, starts) in [
        (
            60,
            guarded(60, f64::NAN, 1.0),
            "force_threshold_n NaN N is not a finite number",
        ),
        (
            61,
            guarded(61, -1.0, 1.0),
            "force_threshold_n -1 N is negative",
        ),
        (
            62,
            guarded(62, 1e300, 1.0),
            "force_threshold_n 1e300 N is over the 1000 N limit",
        ),
        (
            63,
            guarded(63, 1.0, f64::NAN),
            "duration_s NaN s is not a finite number",
        ),
        (
            64,
            guarded(64, 1.0, 1e300),
            "duration_s 1e300 s is over the 600 s limit",
        ),
        (
            65,
            guarded(65, 1.0, f64::INFINITY),
            "duration_s inf s is not a finite number",
        ),
    ] {
        s.accept(&c, &p.inputs());
        s.step(&p.inputs());
        let d = s.last_done();
        assert_eq!(d.request_id, id);
        assert_eq!(d.outcome, Outcome::Failed.as_u8());
        assert_eq!(d.message.as_str(), starts);
    }
    assert!(s.active().request_id == 0, "nothing runs");
}
