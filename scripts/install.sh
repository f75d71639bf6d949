#!/usr/bin/env bash
# One-command set-up: Mesa's EGL/OSMesa libraries for headless rendering and Chromium for the viewer's
# browser test (Debian/Ubuntu, when missing), a virtual environment in .venv, the exact versions of
# requirements.lock (PyTorch 2.13.0, CPU build; re-lock with scripts/lock.sh) and kgm3po with its test tools.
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
# uv installs the lock's exact versions (hash-checked); PyTorch's CPU build comes from this machine's wheel
# folder where there is one, else from PyTorch's CPU index
UV_VERSION=$(sed -n 's/^uv==\([0-9.]*\).*/\1/p' requirements.lock)
python -m pip install -q "uv==$UV_VERSION"
TORCH_SOURCE=(--extra-index-url https://download.pytorch.org/whl/cpu)
[ -d /opt/wheels ] && TORCH_SOURCE=(--find-links /opt/wheels)
# bytecode compiled once here: where PYTHONDONTWRITEBYTECODE is set, every new process would otherwise compile
# torch, numba and the rest from source again (BENCHMARKS.md, "Test suite")
uv pip install -q --python .venv/bin/python --require-hashes --compile-bytecode "${TORCH_SOURCE[@]}" -r requirements.lock
uv pip install -q --python .venv/bin/python --no-deps -e .
python -m compileall -q src >/dev/null
python scripts/check_lock.py requirements.lock
python -c "import kgm3po, mujoco; print('kgm3po', kgm3po.__version__, 'mujoco', mujoco.__version__)"
