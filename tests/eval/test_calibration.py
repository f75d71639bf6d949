"""The shipped calibration covers every env; the normalised score follows docs/architecture.md §9."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from kgm3po.envs import env_ids
from kgm3po.eval import load_calibration, normalized_score


def test_shipped_calibration_covers_every_env():
    table = load_calibration()
    assert set(table) == set(env_ids()) and len(table) == 12
    for eid, row in table.items():
        assert row["R_exp"] > row["R_rand"], eid
        assert row["success_exp"] >= 0.8 and row["success_rand"] <= 0.05, eid


def test_normalized_score():
    eid = "kgm3po/PickCube-Franka-v0"
    row = load_calibration()[eid]
    assert normalized_score(eid, row["R_rand"]) == 0.0
    assert normalized_score(eid, row["R_exp"]) == pytest.approx(1000.0)
    mid = (row["R_rand"] + row["R_exp"]) / 2
    assert normalized_score(eid, mid) == pytest.approx(500.0)
    assert normalized_score(eid, row["R_exp"] + 100) == 1000.0
    assert normalized_score(eid, row["R_rand"] - 100) == 0.0
    np.testing.assert_allclose(normalized_score(eid, np.array([row["R_rand"], row["R_exp"]])), [0.0, 1000.0])
    with pytest.raises(ValueError, match="no calibration"):
        normalized_score("kgm3po/Juggle-Franka-v0", 1.0)


def test_calibrate_command_writes_a_versioned_file(tmp_path):
    out = tmp_path / "cal.json"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "kgm3po.cli.main",
            "calibrate",
            "--episodes",
            "3",
            "--tasks",
            "pick-cube",
            "open-cabinet",
            "--robots",
            "franka",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    assert data["format_version"] == 1
    assert set(data["envs"]) == {"kgm3po/PickCube-Franka-v0", "kgm3po/OpenCabinet-Franka-v0"}
    assert load_calibration(out)["kgm3po/PickCube-Franka-v0"]["episodes"] == 3


def test_partial_calibration_keeps_the_other_envs(tmp_path):
    from kgm3po.eval.calibration import merge_calibration

    out = tmp_path / "cal.json"
    out.write_text(json.dumps({"format_version": 1, "envs": {"kgm3po/A-v0": {"R_rand": 0, "R_exp": 1}}}))
    merged = merge_calibration(out, {"format_version": 1, "envs": {"kgm3po/B-v0": {"R_rand": 0, "R_exp": 2}}})
    assert set(merged["envs"]) == {"kgm3po/A-v0", "kgm3po/B-v0"}
