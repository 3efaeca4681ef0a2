#!/usr/bin/env bash
# Sets up a fresh machine: Debian packages (offscreen GL, Chromium for browser tests), then a
# virtual environment at .venv with the exact stack in constraints.txt. Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."

debian_packages=(libegl1 libgl1-mesa-dri libosmesa6 chromium)
missing=()
for package in "${debian_packages[@]}"; do
  dpkg -s "$package" >/dev/null 2>&1 || missing+=("$package")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${missing[*]}"
  sudo_cmd=""; [ "$(id -u)" -eq 0 ] || sudo_cmd="sudo"
  $sudo_cmd apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq "${missing[@]}" >/dev/null
fi

if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv"
  python3 -m venv .venv
fi
# torch first, as the CPU build (any other request pulls a multi-GB CUDA build on these machines).
.venv/bin/pip install -q --disable-pip-version-check "torch==2.13.0" 2>&1 | grep -v '^WARNING: Location' || true
.venv/bin/pip install -q --disable-pip-version-check -c constraints.txt -e ".[test,realsense,ray]" 2>&1 \
  | grep -v '^WARNING: Location' || true
.venv/bin/python -c "import mujoco, pinocchio, torch, viser, rerun, cv2" \
  || { echo "setup: the Python stack did not import" >&2; exit 1; }
echo "setup: ready (.venv)"
