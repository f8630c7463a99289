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
    tactile: [bool; 4],
    estop: bool,
}

impl Plant {
    fn new() -> Self {
        Self {
            q: [[0.0, 0.1, 0.1, 0.1]; 4],
            wall: [[None; 4]; 4],
            faulted: [false; 4],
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
    let lim = |f: usize, j: usize| {
        let l = robot.limits(Robot::finger_joint(f, j));
        (l.lower, l.upper)
    };
    let poses = PoseLibrary::load(&PoseLibrary::default_path(), &lim).expect("poses");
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
    c.threshold = 2.0;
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
    c.threshold = 2.0;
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
    c.threshold = 2.0;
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
    run(&mut s, &mut p, 2);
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
    g.threshold = 2.0;
    s.accept(&g, &p.inputs());
    run(&mut s, &mut p, 100);
    let before = s.desired()[1];
    let grasp_before = s.desired()[2][1];
    s.accept(&cmd(32, HandCommandKind::Pause), &p.inputs());
    run(&mut s, &mut p, 1);
    assert_eq!(s.last_done().request_id, 32);
    assert_eq!(s.last_done().outcome, Outcome::Reached.as_u8());
    assert_eq!(s.paused(), 0xF);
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
    assert_eq!(s.paused(), 0);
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
    assert_eq!(s.paused(), 0);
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
        c.threshold = 1.0;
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
