"""Behaviour kept: a tiny KG-M3PO run gives the recorded metrics.csv for the same seed
(``tests/data/kg-m3po-tiny-metrics.csv``, recorded with six task slots: the sixth task changes the task
embedding's initialisation, while a run with five slots still gives the five-task record to 1e-6)."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np

GOLDEN = Path(__file__).parent.parent / "data" / "kg-m3po-tiny-metrics.csv"
ARGS = [
    "train", "--agent", "kg-m3po", "--steps", "128", "--num-envs", "2", "--workers", "0", "--eval-every", "64",
    "--eval-episodes", "2", "--final-eval-episodes", "2", "--checkpoint-every", "64", "--no-video",
    "--set", "rollout=8", "--set", "size=tiny", "--update-threads", "1", "--no-overlap",
]  # fmt: skip


def _rows(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.open()))


def test_tiny_run_metrics_match_the_recorded_ones(tmp_path: Path):
    run = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "kgm3po.cli.main", *ARGS, "--out", str(run)],
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    got, want = _rows(run / "metrics.csv"), _rows(GOLDEN)
    assert [r["step"] for r in got] == [r["step"] for r in want]
    for key in ("success", "seed", "task"):
        assert [r[key] for r in got] == [r[key] for r in want], key
    # equal on the machine that recorded them; the tolerance only absorbs another CPU's float rounding
    for key in ("return", "normalized_score"):
        np.testing.assert_allclose([float(r[key]) for r in got], [float(r[key]) for r in want], rtol=1e-3, atol=1e-6)
