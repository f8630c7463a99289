//! Generates the recorded touch traces of the sliding tasks
//! (`models/traces/slide_*.trace`) from scripted finger paths, so they can
//! be made again after a change and reviewed as code:
//!
//! ```sh
//! cargo run -p supervisor --example task_traces            # writes models/traces/
//! cargo run -p supervisor --example task_traces -- OUT_DIR
//! ```
//!
//! Each script is written in what the fingertips should do on the table
//! (base_link metres) and turned into surface motion the way `dexctl
//! teleop` maps it back with its defaults: the region, its yaw and the
//! anchoring are taken from the start pose of the task's world (its `[arm]`
//! and `[hand]`), through the same [`TeleopConfig::mapping_for`] the mapper
//! uses. Placing the fingers does not move them (each first target is its
//! fingertip), so only the motion matters; the thumb goes down first, then
//! index and middle, as registration names them. Height is the device's
//! tilt: ±30° pitch moves the region at the default 0.03 m/s.

use std::path::{Path, PathBuf};

use anyhow::Context;
use kinematics::{ARM_JOINTS, JOINTS_PER_FINGER, Robot, WholeBodyIk, WholeBodyOptions};
use supervisor::teleop::builder::{Stroke, TraceBuilder};
use supervisor::teleop::config::{StartPose, TeleopConfig};
use supervisor::teleop::mapping::MappingParams;
use supervisor::teleop::trace::write_trace;

/// A task: its trace's name, its world, its script.
type Task = (&'static str, &'static str, fn(&Surface) -> TraceBuilder);

/// The default tilt speed (m/s) at a pitch past the dead zone.
const TILT_SPEED: f64 = 0.03;
/// The pitch the scripts tilt by (degrees; past the ±15° dead zone).
const PITCH: f64 = 30.0;

/// How table motion maps onto the surface for one world's start pose.
struct Surface {
    params: MappingParams,
}

impl Surface {
    fn of_world(world: &Path) -> anyhow::Result<Surface> {
        let text =
            std::fs::read_to_string(world).with_context(|| format!("read {}", world.display()))?;
        let doc: toml::Table =
            toml::from_str(&text).with_context(|| world.display().to_string())?;
        let robot = Robot::from_urdf_file(&Robot::default_model_path())?;
        let mut q = vec![0.0; robot.dof()];
        // The emulator's ready pose unless the world says where the arm starts.
        let mut arm = [0.0, 49.2, -203.7, 0.0, -25.5, 0.0];
        if let Some(a) = doc.get("arm").and_then(|a| a.get("start_deg")) {
            let v: Vec<f64> = a.clone().try_into().context("[arm] start_deg")?;
            arm.copy_from_slice(&v[..ARM_JOINTS]);
        }
        for (j, a) in arm.iter().enumerate() {
            q[j] = a.to_radians();
        }
        for (f, name) in ["thumb", "index", "middle", "ring"].iter().enumerate() {
            if let Some(v) = doc.get("hand").and_then(|h| h.get(*name)) {
                let v: Vec<f64> = v.clone().try_into().context("[hand]")?;
                for (j, a) in v.iter().take(JOINTS_PER_FINGER).enumerate() {
                    q[Robot::finger_joint(f, j)] = a.to_radians();
                }
            }
        }
        let table_z_m = doc
            .get("table")
            .and_then(|t| t.get("top_height"))
            .and_then(toml::Value::as_float)
            .context("[table] top_height")?;
        let ik = WholeBodyIk::new(&robot, WholeBodyOptions::default())?;
        let start = StartPose {
            tips_m: core::array::from_fn(|f| {
                let p = ik.contact_point(&q, f);
                [p.x, p.y, p.z]
            }),
            table_z_m,
        };
        let (params, _) = TeleopConfig::default().mapping_for(&start);
        Ok(Surface { params })
    }

    /// The surface displacement (normalized, y down) that moves the
    /// targets by (dx, dy) on the table (m).
    fn step(&self, dx: f64, dy: f64) -> [f32; 2] {
        let (s, c) = self.params.yaw_rad.sin_cos();
        let [w, h] = self.params.region_size_m.map(|v| v * self.params.scale);
        // Surface up → (c, s), right → (s, −c) (TouchMapping::surface_to_base).
        let up = dx * c + dy * s;
        let right = dx * s - dy * c;
        [(right / w) as f32, (-up / h) as f32]
    }
}

/// Tilt seconds that move the height by `dz` m.
fn tilt_s(dz: f64) -> f64 {
    dz.abs() / TILT_SPEED
}

/// Pinning: index and middle press 2 mm into the block's top and drag it
/// 0.2 m along +y in two strokes (a lift-and-replace clutch between them,
/// the hand holding, still pressing), then rise off it and lift.
fn slide_pin(s: &Surface) -> TraceBuilder {
    let down_m = 0.022; // ends 2 cm above the top, pressed 2 mm in
    let up_m = 0.03;
    // 2 × 0.1025 m: the block slips ~5 mm behind the tips over the run.
    let d = s.step(0.0, 0.1025);
    let place = [(0.50f32, 0.85f32), (0.40, 0.60), (0.55, 0.60)];
    let mut b = TraceBuilder::new("slide_pin@script");
    // Stroke 1 from t1, stroke 2 from t2: each 0.1 m over 4 s.
    let t_down = 0.8;
    let t1 = t_down + tilt_s(down_m) + 0.8;
    let t1_end = t1 + 4.0;
    let t2_place = t1_end + 1.3; // past the 0.5 s re-identification window
    let t2 = t2_place + 0.8;
    let t2_end = t2 + 4.0;
    let t_up = t2_end + 0.5;
    let t_lift = t_up + tilt_s(up_m) + 0.5;
    for (k, &(x, y)) in place.iter().enumerate() {
        let at = 0.2 * k as f64;
        b = b.stroke(
            Stroke::new(1 + k as i32)
                .at(at, x, y)
                .hold_until(t1)
                .at(t1_end, x + d[0], y + d[1])
                .hold_until(t1_end + 0.5),
        );
        let at = t2_place + 0.1 * k as f64;
        b = b.stroke(
            Stroke::new(4 + k as i32)
                .at(at, x, y)
                .hold_until(t2)
                .at(t2_end, x + d[0], y + d[1])
                .hold_until(t_lift),
        );
    }
    b.tilt(t_down, t_down + tilt_s(down_m), -PITCH)
        .tilt(t_up, t_up + tilt_s(up_m), PITCH)
}

/// Gathering: thumb, index, middle and ring go down; the three fingers
/// sweep the block 0.21 m along +y from 1 cm behind it (0.2 m for the
/// block), in two strokes with a lift-and-replace clutch between, then lift.
fn slide_gather(s: &Surface) -> TraceBuilder {
    let d = s.step(0.0, 0.105);
    let place = [(0.50f32, 0.85f32), (0.35, 0.60), (0.50, 0.60), (0.65, 0.60)];
    let mut b = TraceBuilder::new("slide_gather@script");
    let t1 = 1.2;
    let t1_end = t1 + 4.0;
    let t2_place = t1_end + 1.3; // past the 0.5 s re-identification window
    let t2 = t2_place + 0.8;
    let t2_end = t2 + 4.0;
    let t_lift = t2_end + 1.0;
    for (k, &(x, y)) in place.iter().enumerate() {
        let at = 0.2 * k as f64;
        b = b.stroke(
            Stroke::new(1 + k as i32)
                .at(at, x, y)
                .hold_until(t1)
                .at(t1_end, x + d[0], y + d[1])
                .hold_until(t1_end + 0.5),
        );
        let at = t2_place + 0.1 * k as f64;
        b = b.stroke(
            Stroke::new(5 + k as i32)
                .at(at, x, y)
                .hold_until(t2)
                .at(t2_end, x + d[0], y + d[1])
                .hold_until(t_lift),
        );
    }
    b
}

fn main() -> anyhow::Result<()> {
    let out = std::env::args()
        .nth(1)
        .map_or_else(|| kinematics::project_path("models/traces"), PathBuf::from);
    std::fs::create_dir_all(&out)?;
    let tasks: [Task; 2] = [
        ("slide_pin", "models/worlds/slide_pin.toml", slide_pin),
        (
            "slide_gather",
            "models/worlds/slide_gather.toml",
            slide_gather,
        ),
    ];
    for (name, world, script) in tasks {
        let surface = Surface::of_world(&kinematics::project_path(world))?;
        let trace = script(&surface).build();
        let path = out.join(format!("{name}.trace"));
        let file = std::fs::File::create(&path).with_context(|| path.display().to_string())?;
        write_trace(file, &trace)?;
        let span = trace.last().map_or(0, |r| r.t_ns) as f64 * 1e-9;
        println!(
            "{}: {} datagrams over {span:.1} s ({world})",
            path.display(),
            trace.len()
        );
    }
    Ok(())
}
