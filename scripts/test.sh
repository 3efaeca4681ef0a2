#!/usr/bin/env bash
# Sets up (scripts/setup.sh), then runs every check: ruff, then the whole pytest suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}"
.venv/bin/ruff check .
.venv/bin/python -m pytest -q "$@"
