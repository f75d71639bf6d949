"""Provenance: the versions, commit and machine that every run and the calibration record."""

from __future__ import annotations

import json
import logging
import os

import mujoco
import torch

from kgm3po.eval.calibration import load_calibration
from kgm3po.provenance import provenance


def test_provenance_names_the_installed_versions_and_the_machine():
    p = provenance()
    assert p["packages"]["mujoco"] == mujoco.__version__
    assert p["packages"]["torch"] == torch.__version__
    assert set(p["packages"]) == {"torch", "mujoco", "numpy", "gymnasium", "ray"}
    assert p["kgm3po"]["commit"] and p["kgm3po"]["dirty"] in (True, False, None)
    assert p["machine"]["cores"] == os.cpu_count() and p["machine"]["cpu"]


def test_calibration_from_another_mujoco_warns_once_in_one_line(tmp_path, caplog):
    path = tmp_path / "cal.json"
    row = {"R_rand": 0.0, "R_exp": 1.0, "mujoco": "0.0.1"}
    path.write_text(json.dumps({"format_version": 1, "envs": {"kgm3po/A-v0": row}}))
    with caplog.at_level(logging.WARNING, logger="kgm3po"):
        load_calibration(path)
        load_calibration(path)
    (record,) = caplog.records
    assert "MuJoCo 0.0.1" in record.message and mujoco.__version__ in record.message and "\n" not in record.message


def test_the_shipped_calibration_matches_the_installed_mujoco(caplog):
    with caplog.at_level(logging.WARNING, logger="kgm3po"):
        table = load_calibration()
    assert {row["mujoco"] for row in table.values()} == {mujoco.__version__}
    assert not caplog.records
