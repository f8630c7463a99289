//! Move until touch over the real-time path mode: the bridge lowers the arm
//! in 28 ms increments until `hand/state` shows a tendon differential (or
//! `tactile/scan` a pad in contact), and the emulated fingertips stop within
//! 2 mm of the table of models/worlds/pick_and_place.toml. The hand's
//! sensing is a test-side publisher: from the emulated arm joints and the
//! robot model (kinematics crate) it computes the open hand's fingertip
//! heights and reports contact force once a tip reaches the table top, with
//! the world's default contact stiffness. Reaching the floor limit without
//! contact fails with a clear message.

mod arm_common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use arm_common::{Setup, command, outcome};
use dex_runtime::ipc::Ipc;
use kinematics::Robot;
use shm_layout::arm::{ArmCommandKind, ArmOutcome, TouchSense};
use shm_layout::hand::HandState;
use shm_layout::services;
use shm_layout::tactile::TactileScan;

/// Contact stiffness of the world files' default `[contact]`, N/m.
const STIFFNESS_N_M: f64 = 2000.0;

fn table_top() -> f64 {
    let path = arm_common::root().join("models/worlds/pick_and_place.toml");
    hw_emu::world::WorldSpec::from_file(&path)
        .unwrap()
        .table
        .top_height
}

/// The lowest fingertip of the open hand for arm joints `arm` (m, base frame).
fn lowest_tip(robot: &Robot, arm: &[f64; 6]) -> f64 {
    let mut q = vec![0.0; robot.dof()];
    q[..6].copy_from_slice(arm);
    let frames = robot.forward(&q);
    (0..4)
        .map(|f| frames.link(robot.tip_link(f)).translation.z)
        .fold(f64::INFINITY, f64::min)
}

/// Publishes `hand/state` and `tactile/scan` at 250 Hz from the emulated arm.
fn sensing(prefix: String, emu: Arc<std::sync::Mutex<arm_common::Joints>>, stop: Arc<AtomicBool>) {
    let robot = Robot::from_urdf_file(&Robot::default_model_path()).unwrap();
    let top = table_top();
    let ipc = Ipc::open("handsim", &prefix).unwrap();
    let hand = ipc.publisher::<HandState>(&services::HAND_STATE).unwrap();
    let tactile = ipc
        .publisher::<TactileScan>(&services::TACTILE_SCAN)
        .unwrap();
    let mut h = HandState::EMPTY;
    let mut scan = TactileScan::EMPTY;
    // A preload that is not contact: the bridge watches the change.
    h.flexor_n[1][1] = 1.0;
    while !stop.load(Ordering::Relaxed) {
        let arm = emu.lock().unwrap().q;
        let depth = (top - lowest_tip(&robot, &arm)).max(0.0);
        h.cycle += 1;
        h.time_ns = shm_layout::monotonic_ns();
        h.extensor_n[1][1] = STIFFNESS_N_M * depth;
        scan.seq += 1;
        scan.publish_ns = shm_layout::monotonic_ns();
        scan.pads[1].contact = u8::from(depth > 0.0);
        scan.pads[1].area_taxels = if depth > 0.0 { 12 } else { 0 };
        hand.send_copy(h).unwrap();
        tactile.send_copy(scan).unwrap();
        std::thread::sleep(Duration::from_millis(4));
    }
}

#[test]
fn move_until_touch_stops_on_the_table_and_the_floor_limit_fails() {
    let mut setup = Setup::start("armtouch", |_| vec![]);
    let Setup {
        prefix,
        emu,
        bridge,
        client: c,
        ..
    } = &mut setup;
    let stop = Arc::new(AtomicBool::new(false));
    let sim = {
        let (p, j, s) = (prefix.clone(), emu.joints.clone(), stop.clone());
        std::thread::spawn(move || sensing(p, j, s))
    };
    let robot = Robot::from_urdf_file(&Robot::default_model_path()).unwrap();
    let top = table_top();
    let long = Duration::from_secs(60);

    for sense in [TouchSense::Force, TouchSense::Tactile] {
        // Over the place location: the open fingertips about 28 mm above the table.
        let s = c.request(command(ArmCommandKind::MoveTo, "block_place"), long);
        assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
        let start = lowest_tip(&robot, &emu.q());
        assert!(
            start - top > 0.02,
            "starts {start} m, the table is at {top} m"
        );

        let mut t = command(ArmCommandKind::MoveUntilTouch, "");
        t.touch_sense = sense.as_u8();
        t.touch_tendon_mask = 0x0020; // finger 1, joint 1
        t.touch_threshold_n = 0.5;
        t.touch_area_taxels = 4;
        t.touch_speed_m_s = 0.01;
        let s = c.request(t, long);
        assert_eq!(
            outcome(&s),
            ArmOutcome::Touched,
            "{sense:?}: {}\narm_bridge stderr:\n{}",
            s.message,
            bridge.stderr()
        );
        let tip = lowest_tip(&robot, &emu.q());
        assert!(
            (tip - top).abs() < 0.002,
            "{sense:?}: the lowest fingertip stopped at {tip} m, the table top is at {top} m"
        );
        let wrist = arm_bridge::puma560::forward(&emu.q()).translation.z;
        assert!(
            (s.touch_height_m - wrist).abs() < 0.0005,
            "reported {} m, the wrist is at {wrist} m",
            s.touch_height_m
        );
        assert_eq!(s.alter_mode, 0);
    }

    // Lift 50 mm and descend with a floor only 20 mm down: no contact, a clear failure.
    let s = c.request(command(ArmCommandKind::Monitor, "DO DEPARTS 50"), long);
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    let z = arm_bridge::puma560::forward(&emu.q()).translation.z;
    let mut t = command(ArmCommandKind::MoveUntilTouch, "");
    t.touch_sense = TouchSense::Force.as_u8();
    t.touch_speed_m_s = 0.02;
    t.touch_floor_m = z - 0.02;
    let s = c.request(t, long);
    assert_eq!(outcome(&s), ArmOutcome::Failed);
    assert!(s.message.as_str().contains("floor limit"), "{}", s.message);
    let end = arm_bridge::puma560::forward(&emu.q()).translation.z;
    assert!(
        end > z - 0.025 && end < z - 0.015,
        "stopped at {end}, floor {}",
        z - 0.02
    );

    stop.store(true, Ordering::Relaxed);
    sim.join().unwrap();
    emu.shutdown();
}
