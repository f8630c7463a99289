//! Scenario tests of the world: loading world files, grasping and
//! releasing, the bulb's socket, contact loads and pad images, all on the
//! small gripper rig so they do not depend on the robot model's finger
//! layout.

mod files;
mod invariants;
mod loads;
mod outcome;
mod pads;
mod push;
mod robot;
mod robot_task;
mod scenarios;

use super::hand::finger_joint;
use super::rig::rig_model;
use super::{JointVector, World};

/// A world from text on the test rig.
pub(super) fn rig_world(text: &str) -> World {
    match World::from_toml_str(text, rig_model()) {
        Ok(w) => w,
        Err(e) => panic!("world text does not load: {e}"),
    }
}

/// Rig joints: palm at `palm` (m), twist `twist` (rad), thumb and index
/// MCP flexed by `close` (rad), middle and ring straight.
pub(super) fn pinch(palm: [f64; 3], twist: f64, close: f64) -> JointVector {
    let mut q = [0.0; 22];
    q[..3].copy_from_slice(&palm);
    q[3] = twist;
    q[finger_joint(0, 1)] = close;
    q[finger_joint(1, 1)] = close;
    q
}

/// Steps `n` times at the 250 Hz servo rate.
pub(super) fn run(world: &mut World, n: usize) {
    for _ in 0..n {
        world.step(0.004);
    }
}
