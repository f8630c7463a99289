#!/usr/bin/env python3
"""One whole-body IK step in pink, on the problem the Rust benchmark solves.

Reads the JSON that `cargo bench -p kinematics --bench whole_body` writes
(target/ik_bench/whole_body.json, or the path given): the URDF, the start pose
q0, the four contact points (index, middle and ring at their f{F}_tip frames,
the thumb on the outer face of its distal link) and 100 sets of four fingertip
targets. Builds the same model in pinocchio, adds the thumb's outer contact
point as a frame, sets up one position-only FrameTask per contact point and
times one step -- `Configuration.update(q0)` (forward kinematics and Jacobians,
which the Rust step does too) plus `solve_ik` -- over many runs. Prints the
median and p99, the residual after one step next to the Rust solver's, and the
ratio pink / Rust when the JSON carries the Rust figures.

    python3 -m pip install pin-pink daqp
    scripts/ik_pink_compare.py [JSON] [--runs N] [--solver daqp]

`scripts/ik_bench_compare.sh` runs the Rust benchmark and this script in one go.
"""

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def percentile(sorted_values, p):
    i = round((len(sorted_values) - 1) * p)
    return sorted_values[i]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("json", nargs="?", default=str(ROOT / "target/ik_bench/whole_body.json"))
    ap.add_argument("--runs", type=int, default=10000, help="timed steps (default 10000)")
    ap.add_argument("--solver", default="daqp", help="QP solver for pink (default daqp)")
    args = ap.parse_args()

    try:
        import numpy as np
        import pinocchio as pin
        import pink
        from pink.tasks import FrameTask
    except ImportError as e:
        sys.exit(f"ik_pink_compare: {e}; install with `python3 -m pip install pin-pink {args.solver}`")

    path = Path(args.json)
    if not path.is_file():
        sys.exit(f"ik_pink_compare: {path} not found; run `cargo bench -p kinematics --bench whole_body` first")
    problem = json.loads(path.read_text())

    model = pin.buildModelFromUrdf(str(ROOT / problem["urdf"]))
    names = [model.names[i] for i in range(1, model.njoints)]
    if names != problem["joint_names"] or model.nq != len(problem["q0"]):
        sys.exit(f"ik_pink_compare: joint order differs: pinocchio {names} vs Rust {problem['joint_names']}")
    frames = []
    for k, c in enumerate(problem["contacts"]):
        parent = model.getFrameId(c["link"])
        pf = model.frames[parent]
        placement = pf.placement * pin.SE3(np.eye(3), np.array(c["point"]))
        name = f"contact{k}"
        model.addFrame(pin.Frame(name, pf.parentJoint, parent, placement, pin.FrameType.OP_FRAME))
        frames.append(name)
    data = model.createData()
    q0 = np.array(problem["q0"])
    dt = problem["dt_s"]
    targets = [np.array(t) for t in problem["targets"]]

    configuration = pink.Configuration(model, data, q0)
    tasks = [FrameTask(f, position_cost=1.0, orientation_cost=0.0) for f in frames]

    def set_targets(t):
        for task, f, p in zip(tasks, frames, t):
            pose = configuration.get_transform_frame_to_world(f).copy()
            pose.translation = p
            task.set_target(pose)

    # Residual after one step, per target set, like the Rust figure.
    residuals = []
    for t in targets:
        configuration.update(q0)
        set_targets(t)
        v = pink.solve_ik(configuration, tasks, dt, solver=args.solver)
        q1 = pin.integrate(model, q0, v * dt)
        pin.framesForwardKinematics(model, data, q1)
        err = sum(float(np.sum((data.oMf[model.getFrameId(f)].translation - p) ** 2)) for f, p in zip(frames, t))
        residuals.append(err ** 0.5)
    configuration.update(q0)

    full, solve_only = [], []
    for i in range(args.runs):
        t = targets[i % len(targets)]
        configuration.update(q0)
        set_targets(t)
        a = time.perf_counter_ns()
        configuration.update(q0)
        b = time.perf_counter_ns()
        pink.solve_ik(configuration, tasks, dt, solver=args.solver)
        c = time.perf_counter_ns()
        full.append((c - a) / 1e3)
        solve_only.append((c - b) / 1e3)
    full.sort()
    solve_only.sort()
    p50, p99 = percentile(full, 0.5), percentile(full, 0.99)
    print(f"pink {pink.__version__} (pinocchio {pin.__version__}, solver {args.solver}), {args.runs} steps: "
          f"update + solve_ik median {p50:.1f} us, p99 {p99:.1f} us; "
          f"solve_ik alone median {percentile(solve_only, 0.5):.1f} us")
    rust_res = problem.get("rust_residual_after_one_step_m")
    print(f"residual after one step (m), median over {len(targets)} target sets: "
          f"pink {percentile(sorted(residuals), 0.5):.2e}"
          + (f", Rust {percentile(sorted(rust_res), 0.5):.2e}" if rust_res else ""))
    rust = problem.get("rust_step_us")
    if rust:
        print(f"Rust WholeBodyIk::step, {rust['steps']} steps: median {rust['median']:.2f} us, p99 {rust['p99']:.2f} us")
        print(f"ratio pink / Rust: median {p50 / rust['median']:.0f}x, p99 {p99 / rust['p99']:.0f}x")


if __name__ == "__main__":
    main()
