//! The teleoperation drive on the emulated set (`dexctl up`): a finger
//! joint path streamed through `hand/command` is followed by the measured
//! joints of `hand/state`; an arm target 2 cm away, streamed as path-mode
//! increments, is reached by the arm as `arm/state` reports it; holding
//! stops both; with the e-stop latched nothing that moves is sent and the
//! hold says so. Judged by the devices' published states.

mod arm_common;

use std::time::{Duration, Instant};

use arm_bridge::puma560;
use dex_runtime::ipc::Ipc;
use dex_tests::EmulatedSet;
use shm_layout::FingerMask;
use shm_layout::arm::ArmOutcome;
use supervisor::teleop::drive::{Drive, DriveConfig, DriveError, fingers_of};

/// The mapper's period.
const PERIOD: Duration = Duration::from_millis(10);

/// Waits for arm request `id`'s outcome.
fn arm_outcome(d: &mut Drive, id: u64) -> (ArmOutcome, String) {
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        if let Some(o) = d.arm_outcome(id) {
            return o;
        }
        assert!(Instant::now() < deadline, "no outcome of arm request {id}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn streamed_targets_move_the_hand_and_the_arm_and_a_hold_or_the_estop_stops_them() {
    let set = EmulatedSet::up("drive", "models/worlds/default.toml");
    let mut d = Drive::open(&set.prefix, DriveConfig::default()).unwrap();

    // --- The hand: the index finger's joints 1 and 2 along a 1 s ramp.
    let a0 = d.actual();
    assert!(a0.hand_age.is_some_and(|a| a < Duration::from_millis(200)));
    let start = fingers_of(&a0.q);
    let sign: [f64; 4] = std::array::from_fn(|j| if start[1][j] < 0.5 { 1.0 } else { -1.0 });
    let target_at = |s: f64| {
        let mut t = start;
        for j in 1..3 {
            t[1][j] += sign[j] * 0.3 * s.min(1.0);
        }
        t
    };
    let t0 = Instant::now();
    let mut worst_lag = 0.0f64;
    while t0.elapsed() < Duration::from_millis(1500) {
        let s = t0.elapsed().as_secs_f64();
        d.hand(target_at(s), FingerMask::one(1)).unwrap();
        std::thread::sleep(PERIOD);
        if s > 0.3 && s < 1.0 {
            let q = fingers_of(&d.actual().q);
            // Following, not waiting for the end: within 0.15 rad of where
            // the path was 0.2 s ago.
            let behind = (q[1][1] - target_at(s - 0.2)[1][1]).abs();
            worst_lag = worst_lag.max(behind);
        }
    }
    assert!(
        worst_lag < 0.15,
        "the finger lagged the path by {worst_lag} rad"
    );
    let end = target_at(1.0);
    let reached = dex_tests::wait_until(Duration::from_secs(2), || {
        d.hand(end, FingerMask::one(1)).unwrap();
        std::thread::sleep(PERIOD);
        let q = fingers_of(&d.actual().q);
        (1..3).all(|j| (q[1][j] - end[1][j]).abs() < 0.03)
    });
    let q = fingers_of(&d.actual().q);
    assert!(
        reached,
        "the finger did not reach {:?}: at {:?}",
        end[1], q[1]
    );
    // The thumb was not driven: it stayed.
    for j in 0..4 {
        assert!(
            (q[0][j] - start[0][j]).abs() < 0.03,
            "thumb joint {j} moved"
        );
    }

    // --- The arm: a target 2 cm away in x and y.
    let a = d.actual();
    let q_arm: [f64; 6] = a.q[..6].try_into().unwrap();
    let mut goal = puma560::forward(&q_arm);
    goal.translation.vector += nalgebra::Vector3::new(0.014, 0.014, 0.0);
    let q_goal = puma560::inverse(&goal, puma560::config_of(&q_arm), &q_arm).unwrap();
    let id = d.arm_start().unwrap();
    let (o, m) = arm_outcome(&mut d, id);
    assert_eq!(o, ArmOutcome::Done, "{m}");
    assert!(dex_tests::wait_until(Duration::from_secs(2), || {
        d.poll();
        d.arm_streaming()
    }));
    let off = |d: &mut Drive| {
        let q: [f64; 6] = d.actual().q[..6].try_into().unwrap();
        (puma560::forward(&q).translation.vector - goal.translation.vector).norm()
    };
    let reached = dex_tests::wait_until(Duration::from_secs(8), || {
        // The fingers hold their stream meanwhile, as the mapper does.
        d.hand(end, FingerMask::one(1)).unwrap();
        let inc = d.arm(q_goal).unwrap();
        assert!(inc[..3].iter().map(|v| v * v).sum::<f64>().sqrt() <= 0.004 + 1e-9);
        std::thread::sleep(PERIOD);
        off(&mut d) < 0.001
    });
    assert!(
        reached,
        "the arm is {} mm from the target",
        off(&mut d) * 1000.0
    );

    // --- Hold: the hand holds, the arm stream ends, nothing moves.
    let h = d.hold();
    assert!(h.hand.is_some() && h.arm.is_some() && !h.estop, "{h:?}");
    let (o, m) = arm_outcome(&mut d, h.arm.unwrap());
    assert_eq!(o, ArmOutcome::Done, "{m}");
    assert!(dex_tests::wait_until(Duration::from_secs(1), || {
        d.poll();
        !d.arm_streaming()
    }));
    std::thread::sleep(Duration::from_millis(100));
    let before = d.actual();
    std::thread::sleep(Duration::from_millis(400));
    let after = d.actual();
    for i in 0..before.q.len() {
        assert!(
            (after.q[i] - before.q[i]).abs() < 0.01,
            "joint {i} moved after the hold: {} -> {}",
            before.q[i],
            after.q[i]
        );
    }

    // --- The e-stop: no motion sent, the hold reports it.
    let ipc = Ipc::open("drivetest", &set.prefix).unwrap();
    let mut keep = Vec::new();
    arm_common::set_estop(&ipc, &mut keep, true);
    assert!(
        dex_tests::wait_until(Duration::from_secs(2), || d.poll()),
        "the drive does not see the latch"
    );
    assert!(matches!(
        d.hand(start, FingerMask::one(1)),
        Err(DriveError::EStopLatched)
    ));
    assert!(matches!(d.arm_start(), Err(DriveError::EStopLatched)));
    assert!(matches!(d.arm(q_arm), Err(DriveError::EStopLatched)));
    assert_eq!(d.refused_estop(), 3);
    let h = d.hold();
    assert!(h.estop && h.hand.is_none() && h.arm.is_none(), "{h:?}");
    assert!(d.actual().estop);
    let before = d.actual();
    std::thread::sleep(Duration::from_millis(300));
    let after = d.actual();
    for i in 0..before.q.len() {
        assert!(
            (after.q[i] - before.q[i]).abs() < 0.01,
            "joint {i} moved with the e-stop latched"
        );
    }
    assert_eq!(d.publish_failures(), 0);
}
