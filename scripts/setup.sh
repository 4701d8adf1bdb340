#!/usr/bin/env bash
# Set up everything PAWS Studio needs on a fresh Debian machine: system packages (when root),
# a virtual environment in .venv and the project with its test and bench extras.
set -euo pipefail
cd "$(dirname "$0")/.."

# postgresql: the tests run the store's tests on PostgreSQL too, on a throwaway cluster of their
# own (its binaries are all they use: no system cluster is started).
APT_PACKAGES=(libegl1 libopengl0 libegl-mesa0 libgl1-mesa-dri libosmesa6 chromium postgresql)

missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = "0" ]; then
    echo "installing Debian packages: ${missing[*]}"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  else
    echo "missing Debian packages: ${missing[*]}" >&2
    echo "run as root, or: sudo apt-get install ${missing[*]}" >&2
    exit 1
  fi
fi

PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/pip install -q --upgrade pip 2>&1 | grep -v '^WARNING: Location' || true
# torch first, pinned to the CPU build this machine carries; the project's range then keeps it.
.venv/bin/python -c "import torch" 2>/dev/null || .venv/bin/pip install -q "torch==2.13.0" 2>&1 | grep -v '^WARNING: Location' || true
.venv/bin/pip install -q -e ".[test,bench]" 2>&1 | grep -v '^WARNING: Location' || true
.venv/bin/python -c "import torch, mujoco, metaworld, fastapi, sqlmodel" || { echo "installation failed" >&2; exit 1; }
touch .venv/.installed
