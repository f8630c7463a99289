//! The shipped VAL-II files (models/val2) against the emulated controller:
//! every location is reachable, and each task's programs run in order to
//! completion, ending where they should.

use super::*;
use arm_bridge::protocol::parse_where;

fn shipped() -> Library {
    let mut lib = Library::default();
    lib.load_path(&kinematics::project_path("models/val2"))
        .unwrap();
    lib
}

#[test]
fn every_shipped_location_is_reachable_from_the_power_up_configuration() {
    let lib = shipped();
    let ready = READY_JOINTS_DEG.map(f64::to_radians);
    let flip = puma560::config_of(&ready);
    assert_eq!(flip.name(), "RIGHTY ABOVE FLIP");
    let home = lib.locations["final_arm_pos"].to_pose();
    assert!((puma560::forward(&ready).translation.vector - home.translation.vector).norm() < 0.001);
    for (name, loc) in &lib.locations {
        let cfg = if name == "pour_pos" {
            Config {
                noflip: true,
                ..flip
            }
        } else {
            flip
        };
        let q =
            puma560::inverse(&loc.to_pose(), cfg, &ready).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(puma560::within_limits(&q), "{name}");
    }
    for p in [
        "move_to_object",
        "relocate_object",
        "get_top",
        "lift_top",
        "to_grasp",
        "pour_pit",
        "retract_arm",
        "to_bulb",
        "twist_wrist",
        "twist_cw",
    ] {
        assert!(lib.programs.contains_key(p), "program {p} missing");
    }
}

/// Runs `line` to its prompt on a simulated clock; returns the output lines.
fn run(c: &mut Controller, t: &mut f64, line: &str) -> Vec<String> {
    for b in line.bytes().chain([b'\r']) {
        *t += 0.001;
        c.input(b, *t);
    }
    let mut out = Vec::new();
    let limit = *t + 120.0;
    loop {
        while let Some(chunk) = c.take_output() {
            out.extend(chunk);
        }
        if out.ends_with(b"\r\n.") || *t > limit {
            break;
        }
        *t += 0.004;
        c.tick(*t);
    }
    let text = String::from_utf8_lossy(&out).into_owned();
    let mut lines: Vec<String> = text.split("\r\n").map(String::from).collect();
    lines.remove(0);
    lines.pop();
    lines
}

fn at(c: &mut Controller, t: &mut f64, lib: &Library, name: &str) {
    let w = parse_where(&run(c, t, "WHERE")).unwrap();
    let want = lib.locations[name];
    for i in 0..3 {
        assert!(
            (w.location.pos_mm[i] - want.pos_mm[i]).abs() < 0.5,
            "{name}: {:?}",
            w.location
        );
    }
    let dr = w
        .location
        .to_pose()
        .rotation
        .angle_to(&want.to_pose().rotation);
    assert!(dr.to_degrees() < 0.1, "{name}: {dr}");
}

#[test]
fn the_three_tasks_programs_run_to_completion_in_order() {
    let lib = shipped();
    let ready = READY_JOINTS_DEG.map(f64::to_radians);
    let tasks: &[&[(&str, Option<&str>)]] = &[
        &[
            ("move_to_object", Some("block_grasp")),
            ("relocate_object", Some("block_place")),
            ("retract_arm", Some("final_arm_pos")),
        ],
        &[
            ("get_top", Some("lid_grasp")),
            ("lift_top", Some("lid_place")),
            ("to_grasp", Some("pitcher_grasp")),
            ("pour_pit", Some("pitcher_grasp")),
            ("retract_arm", Some("final_arm_pos")),
        ],
        &[
            ("to_bulb", Some("bulb_grasp")),
            ("twist_wrist", Some("bulb_ccw90")),
            ("twist_CW", Some("bulb_grasp")),
            ("twist_wrist", Some("bulb_ccw90")),
            ("twist_CW", Some("bulb_grasp")),
            ("twist_wrist", None),
            ("retract_arm", Some("final_arm_pos")),
        ],
    ];
    for task in tasks {
        let mut c = Controller::new(lib.clone(), ready, 50.0);
        let mut t = 0.0;
        while c.take_output().is_some() {}
        for (prog, end) in task.iter() {
            let out = run(&mut c, &mut t, &format!("EX {prog}"));
            assert_eq!(
                out.last().map(String::as_str),
                Some("PROGRAM COMPLETED"),
                "{prog}: {out:?}"
            );
            if let Some(end) = end {
                at(&mut c, &mut t, &lib, end);
            }
        }
    }
}

#[test]
fn the_closed_form_kinematics_agree_with_the_urdf_model() {
    let robot =
        kinematics::Robot::from_urdf_file(&kinematics::Robot::default_model_path()).unwrap();
    let mut q = vec![0.0; robot.dof()];
    let mut seed = 0x9e37_79b9_7f4a_7c15u64;
    for _ in 0..500 {
        let mut arm = [0.0; 6];
        for (i, (lo, hi)) in puma560::LIMITS_DEG.iter().enumerate() {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            let u = (seed >> 11) as f64 / (1u64 << 53) as f64;
            arm[i] = (lo + (hi - lo) * u).to_radians();
        }
        q[..6].copy_from_slice(&arm);
        let urdf = *robot.forward(&q).link(robot.flange_link());
        let ours = puma560::forward(&arm);
        let dp = (urdf.translation.vector - ours.translation.vector).norm();
        assert!(dp < 1e-4, "{dp} m at {arm:?}");
        assert!(urdf.rotation.angle_to(&ours.rotation) < 1e-6, "{arm:?}");
    }
}

#[test]
fn the_line_is_paced_at_its_baud_rate() {
    use arm_bridge::link::SerialLink;
    use arm_bridge::val2::Val2;
    use std::sync::atomic::AtomicBool;
    use std::time::{Duration, Instant};

    struct Sink;
    impl ArmWorld for Sink {
        fn set_arm_joints(&mut self, _q: &[f64; 6]) {}
    }
    for baud in [9600u32, 115_200] {
        let (master, slave) = serialport::TTYPort::pair().unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let config = PumaConfig {
            baud,
            val2: Vec::new(),
            ..PumaConfig::default()
        };
        let s = stop.clone();
        let t = std::thread::spawn(move || serve(master, Arc::new(Mutex::new(Sink)), &config, &s));
        let mut v = Val2::new(SerialLink::from_port(slave), baud);
        v.sync(Duration::from_secs(2)).unwrap();
        let start = Instant::now();
        v.where_now().unwrap();
        let took = start.elapsed();
        // "WHERE\r" in, its echo and three lines of output back: at least
        // 6 + 6 + 3 × 62 + 1 bytes cross the line one way or the other, and
        // the output alone (193 bytes) must take its line time.
        let floor = arm_bridge::protocol::byte_time(baud) * 193;
        assert!(
            took >= floor,
            "{baud} baud: WHERE took {took:?}, the line needs {floor:?}"
        );
        stop.store(true, std::sync::atomic::Ordering::SeqCst);
        t.join().unwrap().unwrap();
    }
}
