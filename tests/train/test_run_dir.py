"""Run directories: creation rules, atomic JSON, config round trip and resume checks."""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest

from kgm3po.train.run_dir import (
    RunDirError,
    atomic_write_bytes,
    check_resume,
    is_run_dir,
    load_config,
    make_run_dir,
    read_json,
    save_config,
    write_json,
)


def test_default_run_dir_is_named_and_unique(tmp_path: Path) -> None:
    a = make_run_dir(None, "ppo-pick", root=tmp_path / "runs")
    b = make_run_dir(None, "ppo-pick", root=tmp_path / "runs")
    assert a.is_dir() and b.is_dir() and a != b
    assert a.parent == tmp_path / "runs"
    assert re.fullmatch(r"ppo-pick-\d{8}-\d{6}", a.name)
    with pytest.raises(ValueError, match="invalid run name"):
        make_run_dir(None, "a/b", root=tmp_path)


def test_explicit_out_rules(tmp_path: Path) -> None:
    new = make_run_dir(tmp_path / "new" / "run", "x")
    assert new == tmp_path / "new" / "run" and new.is_dir()
    (tmp_path / "empty").mkdir()
    assert make_run_dir(tmp_path / "empty", "x") == tmp_path / "empty"

    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="not a run directory") as info:
        make_run_dir(junk, "x")
    assert str(junk) in str(info.value) and "\n" not in str(info.value)

    save_config(tmp_path / "run", {"task": "pick"})
    assert is_run_dir(tmp_path / "run")
    assert make_run_dir(tmp_path / "run", "x") == tmp_path / "run"

    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="not a directory"):
        make_run_dir(tmp_path / "file", "x")


def test_write_json_round_trip_with_numpy_and_paths(tmp_path: Path) -> None:
    obj = {"a": np.float32(0.5), "b": np.arange(3), "p": Path("x/y"), "t": (1, 2), "s": {3, 1}}
    write_json(tmp_path / "o.json", obj)
    assert read_json(tmp_path / "o.json") == {"a": 0.5, "b": [0, 1, 2], "p": "x/y", "t": [1, 2], "s": [1, 3]}


def test_atomic_write_crash_keeps_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "eval.json"
    write_json(path, {"v": 1})

    def boom(*args: object) -> None:
        raise OSError("killed")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="killed"):
        write_json(path, {"v": 2})
    monkeypatch.undo()
    assert read_json(path) == {"v": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eval.json"]
    atomic_write_bytes(path, b"{}")
    assert read_json(path) == {}


def test_read_json_errors_are_one_line(tmp_path: Path) -> None:
    with pytest.raises(RunDirError, match="not found") as info:
        read_json(tmp_path / "missing.json")
    assert "missing.json" in str(info.value)
    (tmp_path / "bad.json").write_text('{"a": 1,')
    with pytest.raises(RunDirError, match="corrupt JSON") as info:
        read_json(tmp_path / "bad.json")
    assert "bad.json" in str(info.value) and "\n" not in str(info.value)


def test_config_round_trip_and_errors(tmp_path: Path) -> None:
    save_config(tmp_path, {"task": "pick", "seed": 3, "lr": 3e-4})
    assert load_config(tmp_path) == {"task": "pick", "seed": 3, "lr": 3e-4}
    (tmp_path / "config.json").write_text("[1, 2]")
    with pytest.raises(RunDirError, match="expected a JSON object"):
        load_config(tmp_path)
    with pytest.raises(RunDirError, match="not found"):
        load_config(tmp_path / "nope")


def test_check_resume_accepts_matching_config(tmp_path: Path) -> None:
    save_config(tmp_path, {"task": "pick", "tasks": ("pick", "push"), "env": {"robot": "ur5e"}, "steps": 10})
    check_resume(
        tmp_path,
        {"task": "pick", "tasks": ["pick", "push"], "env": {"robot": "ur5e"}, "steps": 99},
        ["task", "tasks", "env.robot"],
    )


def test_check_resume_lists_every_mismatch(tmp_path: Path) -> None:
    save_config(tmp_path, {"task": "pick", "seed": 1, "lr": 0.1, "env": {"robot": "ur5e"}, "deterministic": True})
    given = {"task": "push", "seed": 2, "lr": 0.1, "env": {"robot": "franka"}, "deterministic": 1, "new": 5}
    with pytest.raises(RunDirError) as info:
        check_resume(tmp_path, given, ["task", "seed", "lr", "env.robot", "deterministic", "new"])
    msg = str(info.value)
    assert "\n" not in msg and str(tmp_path) in msg
    for key in ("task (saved 'pick', given 'push')", "seed (saved 1, given 2)", "env.robot", "deterministic", "new"):
        assert key in msg
    assert "lr" not in msg
