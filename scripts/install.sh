#!/usr/bin/env bash
# One-command set-up: Mesa's EGL/OSMesa libraries for headless rendering and Chromium for the viewer's
# browser test (Debian/Ubuntu, when missing), a virtual environment in .venv, and kgm3po with its test tools.
# PyTorch is pinned to 2.13.0 (CPU).
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null 2>&1 || PY=python3

need_gl() { ! ldconfig -p 2>/dev/null | grep -q "libEGL.so.1" || ! ldconfig -p 2>/dev/null | grep -q "libOSMesa.so"; }
need_chromium() { ! command -v chromium >/dev/null 2>&1 && ! command -v chromium-browser >/dev/null 2>&1; }
if (need_gl || need_chromium) && command -v apt-get >/dev/null 2>&1; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  PKGS=""
  if need_gl; then PKGS="libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 libosmesa6"; fi
  if need_chromium; then PKGS="$PKGS chromium"; fi
  # shellcheck disable=SC2086
  $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $PKGS >/dev/null
fi

[ -d .venv ] || "$PY" -m venv .venv
. .venv/bin/activate
python -m pip install -q --upgrade pip
python -m pip install -q torch==2.13.0
python -m pip install -q -e ".[dev]"
python -c "import kgm3po, mujoco; print('kgm3po', kgm3po.__version__, 'mujoco', mujoco.__version__)"
