#!/usr/bin/env bash
# Install vita-bench into ./.venv and run the main job: scripted PushT demos, a CPU-preset VITA
# trained on state observations, a 50-episode evaluation, and the leaderboard CSV.
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL="${MUJOCO_GL:-egl}"
python3 -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade "pip>=23"
.venv/bin/python -m pip install --quiet -e ".[test]"
.venv/bin/vita-bench eval --policy vita --task PushT --obs state --preset cpu --episodes 50
.venv/bin/vita-bench leaderboard
