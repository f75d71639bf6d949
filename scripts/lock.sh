#!/usr/bin/env bash
# Re-lock: resolve pyproject.toml (runtime and dev dependencies) to exact versions with hashes in
# requirements.lock, for CPython 3.11 on x86_64 Linux, with PyTorch's CPU build. After a re-lock: install
# (scripts/install.sh), recalibrate (kgm3po calibrate), run the suite, and record what moved (docs/install.md).
# Extra arguments go to `uv pip compile`, e.g. --upgrade-package mujoco.
set -euo pipefail
cd "$(dirname "$0")/.."
UV=${UV:-.venv/bin/uv}
command -v "$UV" >/dev/null 2>&1 || UV=uv
TORCH_SOURCE=(--extra-index-url https://download.pytorch.org/whl/cpu)
[ -d /opt/wheels ] && TORCH_SOURCE=(--find-links /opt/wheels)
"$UV" pip compile pyproject.toml --extra dev --generate-hashes --python-version 3.11 \
  --python-platform x86_64-manylinux_2_28 "${TORCH_SOURCE[@]}" --no-header --quiet \
  -o requirements.lock "$@"
grep -q '^torch==2.13.0+cpu' requirements.lock || { echo "lock: expected torch 2.13.0+cpu, see scripts/lock.sh" >&2; exit 1; }
echo "wrote requirements.lock ($(grep -c '^[a-z0-9]' requirements.lock) packages)"
