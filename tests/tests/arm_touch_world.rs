//! Move until touch against the emulated world itself: the PUMA emulator
//! drives the arm joints of an `hw_emu::world::World` (the URDF hand, the
//! table of models/worlds/pick_and_place.toml); a test-side hand publishes
//! `hand/state` tendon differentials from the world's contact torques
//! (fingers held in `3_fing_preshape`). The bridge stops the descent when the
//! fingertips press on the table, within 2 mm of its surface.

mod arm_common;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use arm_common::{Client, bridge, command, outcome, root};
use dex_runtime::ipc::Ipc;
use dex_tests::{PrefixGuard, unique_prefix};
use hw_emu::puma::PumaConfig;
use hw_emu::world::{HandModel, World};
use kinematics::Robot;
use serialport::{SerialPort, TTYPort};
use shm_layout::arm::{ArmCommandKind, ArmOutcome, TouchSense};
use shm_layout::hand::HandState;
use shm_layout::services;

/// `3_fing_preshape` of models/poses.toml, deg.
const PRESHAPE_DEG: [[f64; 4]; 4] = [
    [10.0, 20.0, 15.0, 10.0],
    [-5.0, 20.0, 15.0, 10.0],
    [5.0, 20.0, 15.0, 10.0],
    [0.0, 60.0, 70.0, 50.0],
];
/// Tendon pulley radius that turns a joint torque into a tendon differential, m.
const PULLEY_M: f64 = 0.01;

fn lowest_tip(robot: &Robot, world: &World) -> f64 {
    let frames = robot.forward(&world.joints()[..]);
    (0..4)
        .map(|f| frames.link(robot.tip_link(f)).translation.z)
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn move_until_touch_stops_on_the_world_table() {
    let prefix = unique_prefix("armworld");
    let _guard = PrefixGuard(prefix.clone());
    let dir = tempfile::tempdir().unwrap();
    let robot = Robot::from_urdf_file(&Robot::default_model_path()).unwrap();
    let hand = HandModel::from_robot(robot.clone()).unwrap();
    let mut world =
        World::from_file(&root().join("models/worlds/pick_and_place.toml"), hand).unwrap();
    for (f, p) in PRESHAPE_DEG.iter().enumerate() {
        world.set_finger_joints(f, &p.map(f64::to_radians));
    }
    let top = world.table().top_height;
    let world = Arc::new(Mutex::new(world));

    let (master, slave) = TTYPort::pair().unwrap();
    let link = dir.path().join("arm");
    std::os::unix::fs::symlink(slave.name().unwrap(), &link).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let emu = {
        let (w, s) = (world.clone(), stop.clone());
        let config = PumaConfig {
            val2: vec![root().join("models/val2")],
            ..PumaConfig::default()
        };
        std::thread::spawn(move || hw_emu::puma::serve(master, w, &config, &s).unwrap())
    };
    // The test's hand: steps the world (no finger nodes here) and reports
    // the contact torques as tendon differentials.
    let sim = {
        let (w, s, p) = (world.clone(), stop.clone(), prefix.clone());
        std::thread::spawn(move || {
            let ipc = Ipc::open("handsim", &p).unwrap();
            let publisher = ipc.publisher::<HandState>(&services::HAND_STATE).unwrap();
            let mut h = HandState::EMPTY;
            while !s.load(Ordering::Relaxed) {
                let torques = {
                    let mut w = w.lock().unwrap();
                    w.step(0.004);
                    w.joint_contact_torques()
                };
                for (f, row) in torques.iter().enumerate() {
                    for (j, tq) in row.iter().enumerate() {
                        h.flexor_n[f][j] = tq.max(0.0) / PULLEY_M;
                        h.extensor_n[f][j] = (-tq).max(0.0) / PULLEY_M;
                    }
                }
                h.cycle += 1;
                h.time_ns = shm_layout::monotonic_ns();
                publisher.send_copy(h).unwrap();
                std::thread::sleep(Duration::from_millis(4));
            }
        })
    };
    let _bridge = bridge(&prefix, &link, dir.path());
    let mut c = Client::new(&prefix);
    c.wait_link();
    let s = c.request(
        command(ArmCommandKind::MoveTo, "block_place"),
        Duration::from_secs(60),
    );
    assert_eq!(outcome(&s), ArmOutcome::Done, "{}", s.message);
    let start = lowest_tip(&robot, &world.lock().unwrap());
    assert!(
        start - top > 0.02,
        "the fingertips start {start} m, the table is at {top} m"
    );

    std::thread::sleep(Duration::from_millis(50));
    assert!(
        !world
            .lock()
            .unwrap()
            .contacts()
            .iter()
            .any(|c| c.body == hw_emu::world::Body::Table),
        "the hand touches the table before the descent"
    );
    let mut t = command(ArmCommandKind::MoveUntilTouch, "");
    t.touch_sense = TouchSense::Force.as_u8();
    t.touch_tendon_mask = 0x0666;
    t.touch_threshold_n = 0.5;
    t.touch_speed_m_s = 0.01;
    let s = c.request(t, Duration::from_secs(60));
    assert_eq!(outcome(&s), ArmOutcome::Touched, "{}", s.message);
    // The world's own geometry: the hand's solids touch the table top and
    // have not pressed more than 2 mm into it.
    let depth = world
        .lock()
        .unwrap()
        .contacts()
        .iter()
        .filter(|c| c.body == hw_emu::world::Body::Table)
        .map(|c| c.depth_m)
        .fold(0.0, f64::max);
    assert!(
        depth > 0.0 && depth < 0.002,
        "table contact depth {depth} m after the stop ({})",
        s.message
    );
    let wrist = arm_bridge::puma560::forward(&{
        let q = world.lock().unwrap().joints()[..6].to_vec();
        [q[0], q[1], q[2], q[3], q[4], q[5]]
    })
    .translation
    .z;
    assert!(
        (s.touch_height_m - wrist).abs() < 0.0005,
        "{} vs {wrist}",
        s.touch_height_m
    );
    stop.store(true, Ordering::Relaxed);
    sim.join().unwrap();
    emu.join().unwrap();
}
