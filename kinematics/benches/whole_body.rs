//! Timing of one whole-body IK step with all four fingertips active on the
//! 22-joint tree (what the teleoperation mapper runs per touch frame): the
//! criterion distribution, then 10,000 steps timed one by one with their
//! median, p99 and max printed. The start pose and the 100 target sets are
//! written to `target/ik_bench/whole_body.json` (or `$IK_BENCH_JSON`) with
//! those figures, so `scripts/ik_pink_compare.py` times pink on the same
//! URDF, contact points and targets and prints the ratio.
//! Run: `cargo bench -p kinematics --bench whole_body`.

use std::fmt::Write as _;
use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use kinematics::{FINGERS, Limiter, Robot, WholeBodyIk, WholeBodyOptions};
use nalgebra::Point3;

/// Target sets cycled through (contact points of poses near the start).
const SETS: usize = 100;
/// Steps timed one by one for the percentiles.
const TIMED: usize = 10_000;
/// The mapper's cycle (s).
const DT: f64 = 0.01;

struct Problem {
    robot: Robot,
    q0: Vec<f64>,
    targets: Vec<[Option<Point3<f64>>; FINGERS]>,
}

/// The arm at the emulator's READY pose, fingers half bent; targets are the
/// contact points of poses up to ±0.01 rad (arm) / ±0.03 rad (fingers) away,
/// 1–10 mm per fingertip: one 100 Hz touch frame of brisk finger motion,
/// which neither this solver's nor pink's speed limits cut short.
fn problem() -> Problem {
    let robot = match Robot::from_urdf_file(&Robot::default_model_path()) {
        Ok(r) => r,
        Err(e) => panic!("shipped model: {e}"),
    };
    let mut q0: Vec<f64> = [0.0f64, 49.2, -203.7, 0.0, -25.5, 0.0]
        .map(f64::to_radians)
        .to_vec();
    for _ in 0..FINGERS {
        q0.extend_from_slice(&[0.0, 0.6, 0.5, 0.3]);
    }
    let ik = solver(&robot);
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut uniform = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let targets = (0..SETS)
        .map(|_| {
            let mut q: Vec<f64> = q0
                .iter()
                .enumerate()
                .map(|(j, x)| x + uniform() * if j < 6 { 0.01 } else { 0.03 })
                .collect();
            robot.clamp(&mut q);
            std::array::from_fn(|f| Some(ik.contact_point(&q, f)))
        })
        .collect();
    Problem { robot, q0, targets }
}

fn solver(robot: &Robot) -> WholeBodyIk {
    match WholeBodyIk::new(robot, WholeBodyOptions::default()) {
        Ok(ik) => ik,
        Err(e) => panic!("default options: {e}"),
    }
}

fn benches(c: &mut Criterion) {
    let p = problem();
    let mut ik = solver(&p.robot);
    let mut q = p.q0.clone();
    let mut k = 0;
    c.bench_function("whole_body step (4 fingertips, 22 joints)", |b| {
        b.iter(|| {
            q.copy_from_slice(&p.q0);
            k = (k + 1) % SETS;
            black_box(ik.step(&mut q, black_box(&p.targets[k]), DT)).is_ok()
        })
    });
    percentiles_and_export(&p, &mut ik);
}

/// Times TIMED single steps, prints the percentiles, writes the JSON.
fn percentiles_and_export(p: &Problem, ik: &mut WholeBodyIk) {
    let mut q = p.q0.clone();
    let mut ns = Vec::with_capacity(TIMED);
    let mut residuals = vec![0.0; SETS];
    let mut before = vec![0.0; SETS];
    let mut limited = [0usize; 5];
    for i in 0..TIMED {
        q.copy_from_slice(&p.q0);
        let t = &p.targets[i % SETS];
        let start = Instant::now();
        let r = ik.step(&mut q, t, DT);
        ns.push(start.elapsed().as_nanos() as f64);
        if let Ok(r) = r {
            residuals[i % SETS] = r
                .residual_m
                .iter()
                .flatten()
                .map(|x| x * x)
                .sum::<f64>()
                .sqrt();
            before[i % SETS] = r.residual_before_m;
            let k = match r.limited_by {
                None => 0,
                Some(Limiter::Velocity) => 1,
                Some(Limiter::JointLimit) => 2,
                Some(Limiter::Singularity) => 3,
                Some(Limiter::Descent) => 4,
            };
            limited[k] += 1;
        }
    }
    ns.sort_by(f64::total_cmp);
    let pct = |x: f64| ns[((ns.len() - 1) as f64 * x).round() as usize] / 1e3;
    let (p50, p99, max) = (pct(0.5), pct(0.99), pct(1.0));
    println!(
        "whole_body step, {TIMED} steps timed one by one: median {p50:.2} µs, p99 {p99:.2} µs, max {max:.2} µs (goal < 50 µs)"
    );
    let median = |v: &[f64]| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    println!(
        "residual over the 4 tips, median: {:.2} mm before, {:.3} mm after one step; steps limited by nothing / speed / joint limit / singularity / descent: {limited:?}",
        median(&before) * 1e3,
        median(&residuals) * 1e3
    );
    let mut json = String::from("{\n  \"urdf\": \"models/dexhand_puma560.urdf\",\n");
    let _ = writeln!(json, "  \"dt_s\": {DT},");
    let _ = writeln!(
        json,
        "  \"joint_names\": [{}],",
        list((0..p.robot.dof()).map(|j| format!("\"{}\"", p.robot.joint_name(j))),)
    );
    let _ = writeln!(
        json,
        "  \"q0\": [{}],",
        list(p.q0.iter().map(|x| format!("{x:e}")))
    );
    let contacts = (0..FINGERS).map(|f| {
        let (link, pt) = ik.contact_link_point(f);
        format!(
            "{{\"link\": \"{}\", \"point\": [{:e}, {:e}, {:e}]}}",
            p.robot.link_name(link),
            pt.x,
            pt.y,
            pt.z
        )
    });
    let _ = writeln!(json, "  \"contacts\": [{}],", list(contacts));
    let sets = p.targets.iter().map(|t| {
        let pts = t
            .iter()
            .flatten()
            .map(|v| format!("[{:e}, {:e}, {:e}]", v.x, v.y, v.z));
        format!("[{}]", list(pts))
    });
    let _ = writeln!(
        json,
        "  \"targets\": [\n    {}\n  ],",
        sets.collect::<Vec<_>>().join(",\n    ")
    );
    let _ = writeln!(
        json,
        "  \"rust_residual_after_one_step_m\": [{}],",
        list(residuals.iter().map(|x| format!("{x:e}")))
    );
    let _ = writeln!(
        json,
        "  \"rust_step_us\": {{\"median\": {p50}, \"p99\": {p99}, \"max\": {max}, \"steps\": {TIMED}}}\n}}"
    );
    let path = std::env::var_os("IK_BENCH_JSON")
        .map(PathBuf::from)
        .unwrap_or_else(|| kinematics::project_path("target/ik_bench/whole_body.json"));
    let written = path
        .parent()
        .map_or(Ok(()), std::fs::create_dir_all)
        .and_then(|()| std::fs::write(&path, json));
    match written {
        Ok(()) => println!("problem and figures written to {}", path.display()),
        Err(e) => eprintln!("cannot write {}: {e}", path.display()),
    }
}

fn list(items: impl Iterator<Item = String>) -> String {
    items.collect::<Vec<_>>().join(", ")
}

criterion_group!(whole_body, benches);
criterion_main!(whole_body);
