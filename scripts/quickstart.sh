#!/usr/bin/env bash
# Install vita-bench into ./.venv and run the main job: scripted PushT demos, a CPU-preset VITA
# trained on state observations, a 50-episode evaluation, and the leaderboard CSV.
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL="${MUJOCO_GL:-egl}"
phase_start=$SECONDS
phase_done() {  # the time of each phase, so that a slower step shows in a CI log
    echo "quickstart: $1 took $(( (SECONDS - phase_start) / 60 )) min $(( (SECONDS - phase_start) % 60 )) s"
    phase_start=$SECONDS
}
python3 -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade "pip>=23"
.venv/bin/python -m pip install --quiet -e ".[test]"
phase_done install
# The main job has the machine to itself, so it trains on every core (at most 4: the state model is
# small). On the 2-core EPYC the state VITA step took 59 ms with two threads against 88 ms with the
# one thread of the busy-machine rule (docs/results/2026-12-17-training-step.md). An
# OMP_NUM_THREADS already set is kept.
OMP_NUM_THREADS="${OMP_NUM_THREADS:-$(( $(nproc) < 4 ? $(nproc) : 4 ))}" \
    .venv/bin/vita-bench eval --policy vita --task PushT --obs state --preset cpu --episodes 50
.venv/bin/vita-bench leaderboard
phase_done "main job"
