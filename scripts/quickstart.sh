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
.venv/bin/vita-bench eval --policy vita --task PushT --obs state --preset cpu --episodes 50
.venv/bin/vita-bench leaderboard
phase_done "main job"
