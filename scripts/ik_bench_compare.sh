#!/usr/bin/env bash
# One whole-body IK step, Rust against pink, in one run: the criterion
# benchmark of WholeBodyIk::step (4 fingertips, 22 joints; it also times
# 10,000 steps one by one and writes the problem and its figures to
# target/ik_bench/whole_body.json), then pink on the same URDF, contact
# points and targets, with the ratio.
#
#   scripts/ik_bench_compare.sh [RUNS]       (pink steps timed, default 10000)
#
# Needs pink and a QP solver for it: python3 -m pip install pin-pink daqp
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${1:-10000}"
json="$PWD/target/ik_bench/whole_body.json"
IK_BENCH_JSON="$json" cargo bench -p kinematics --bench whole_body 2>&1 |
  grep -E "whole_body|time:|residual|written" || true
python3 scripts/ik_pink_compare.py "$json" --runs "$runs" 2> >(grep -v "UserWarning\|warnings.warn" >&2)
