"""Checkpoints: atomic round trips, corruption detection, rotation, fallback and RNG capture."""

from __future__ import annotations

import logging
import os
import random
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from kgm3po.train import checkpoint as ck
from kgm3po.train.checkpoint import (
    CheckpointError,
    CheckpointManager,
    capture_rng,
    load_checkpoint,
    restore_rng,
    save_checkpoint,
)


def _model_and_optim(seed: int = 0) -> tuple[nn.Module, torch.optim.Optimizer]:
    torch.manual_seed(seed)
    model = nn.Sequential(nn.Linear(3, 4), nn.Tanh(), nn.Linear(4, 2))
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    return model, opt


def _train(model: nn.Module, opt: torch.optim.Optimizer, steps: int) -> None:
    gen = torch.Generator().manual_seed(123)
    for _ in range(steps):
        x = torch.randn(8, 3, generator=gen)
        loss = model(x).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()


def _state(model: nn.Module, opt: torch.optim.Optimizer, step: int = 1234) -> dict:
    return {
        "model": model.state_dict(),
        "optim": opt.state_dict(),
        "normaliser": {"mean": np.arange(3, dtype=np.float64), "var": np.ones(3, np.float32), "count": np.int64(7)},
        "curriculum": {"stage": 2, "weights": [0.25, 0.75], "tasks": ("pick", "push"), "done": None},
        "rng": capture_rng(),
        "trainer_rng": np.random.default_rng(5).bit_generator.state,
        "step": step,
    }


def test_round_trip_resumes_training_exactly(tmp_path: Path) -> None:
    model, opt = _model_and_optim()
    _train(model, opt, 3)
    path = save_checkpoint(tmp_path / "c.pt", _state(model, opt))
    loaded = load_checkpoint(path)

    assert loaded["step"] == 1234
    assert loaded["curriculum"] == {"stage": 2, "weights": [0.25, 0.75], "tasks": ("pick", "push"), "done": None}
    np.testing.assert_array_equal(loaded["normaliser"]["mean"], np.arange(3.0))
    assert loaded["normaliser"]["var"].dtype == np.float32
    assert loaded["normaliser"]["count"] == 7
    gen = np.random.default_rng()
    gen.bit_generator.state = loaded["trainer_rng"]
    assert gen.integers(1 << 40) == np.random.default_rng(5).integers(1 << 40)

    model2, opt2 = _model_and_optim(seed=99)
    model2.load_state_dict(loaded["model"])
    opt2.load_state_dict(loaded["optim"])
    _train(model, opt, 2)
    _train(model2, opt2, 2)
    for a, b in zip(model.parameters(), model2.parameters(), strict=True):
        assert torch.equal(a, b)


def test_rng_states_round_trip_through_a_file(tmp_path: Path) -> None:
    random.seed(1)
    np.random.seed(2)
    torch.manual_seed(3)
    save_checkpoint(tmp_path / "rng.pt", {"rng": capture_rng()})
    expected = (random.random(), np.random.rand(), torch.rand(1).item(), np.random.normal())
    random.seed(10)
    np.random.seed(20)
    torch.manual_seed(30)
    restore_rng(load_checkpoint(tmp_path / "rng.pt")["rng"])
    assert (random.random(), np.random.rand(), torch.rand(1).item(), np.random.normal()) == expected


class Opaque:
    """A class the safe loader would refuse."""


def test_unsupported_objects_are_refused_at_save_time(tmp_path: Path) -> None:
    class Local:
        pass

    with pytest.raises(TypeError, match="Opaque"):
        save_checkpoint(tmp_path / "c.pt", {"obj": Opaque()})
    with pytest.raises(TypeError, match="cannot be serialised"):
        save_checkpoint(tmp_path / "c.pt", {"obj": Local()})
    with pytest.raises(TypeError, match="dict"):
        save_checkpoint(tmp_path / "c.pt", [1, 2])  # type: ignore[arg-type]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("keep_bytes", [0, 5, ck.HEADER_SIZE - 1, ck.HEADER_SIZE + 10, -1])
def test_truncated_file_raises_naming_the_file(tmp_path: Path, keep_bytes: int) -> None:
    path = save_checkpoint(tmp_path / "ckpt_0000000100.pt", {"x": torch.arange(100)})
    data = path.read_bytes()
    path.write_bytes(data[:keep_bytes])
    with pytest.raises(CheckpointError, match="truncated") as info:
        load_checkpoint(path)
    assert "ckpt_0000000100.pt" in str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("where", ["payload_start", "payload_end", "digest"])
def test_bit_flip_raises_naming_the_file(tmp_path: Path, where: str) -> None:
    path = save_checkpoint(tmp_path / "ckpt_0000000100.pt", {"x": torch.arange(100)})
    data = bytearray(path.read_bytes())
    index = {"payload_start": ck.HEADER_SIZE + 40, "payload_end": len(data) - 3, "digest": ck.HEADER_SIZE - 1}[where]
    data[index] ^= 0x04
    path.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="corrupted") as info:
        load_checkpoint(path)
    assert "ckpt_0000000100.pt" in str(info.value)


def test_foreign_file_and_missing_file(tmp_path: Path) -> None:
    foreign = tmp_path / "model.pt"
    torch.save({"x": 1}, foreign)
    with pytest.raises(CheckpointError, match="not a kgm3po checkpoint"):
        load_checkpoint(foreign)
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope.pt")


def test_wrong_version_raises(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ck, "FORMAT_VERSION", 7)
    path = save_checkpoint(tmp_path / "c.pt", {"x": 1})
    monkeypatch.undo()
    with pytest.raises(CheckpointError, match="format version 7") as info:
        load_checkpoint(path)
    assert "c.pt" in str(info.value)


def test_missing_keys_raise(tmp_path: Path) -> None:
    path = save_checkpoint(tmp_path / "c.pt", {"model": {}, "step": 3})
    assert load_checkpoint(path, required_keys=["model", "step"])["step"] == 3
    with pytest.raises(CheckpointError, match=r"missing keys \['optim'\]"):
        load_checkpoint(path, required_keys=["model", "optim"])


def test_manager_keeps_only_newest(tmp_path: Path) -> None:
    mgr = CheckpointManager(tmp_path / "ckpts", keep=2)
    for step in (100, 200, 300, 400, 500):
        path = mgr.save(step, {"step": step})
        assert path.name == f"ckpt_{step:010d}.pt"
    assert [s for s, _ in mgr.checkpoints()] == [400, 500]
    assert mgr.latest() == tmp_path / "ckpts" / "ckpt_0000000500.pt"
    assert mgr.load_latest() == {"step": 500}
    assert mgr.loaded is not None and mgr.loaded.step == 500


def test_manager_empty_dir_and_bad_args(tmp_path: Path) -> None:
    mgr = CheckpointManager(tmp_path / "missing")
    assert mgr.latest() is None
    assert mgr.load_latest() is None
    with pytest.raises(ValueError):
        CheckpointManager(tmp_path, keep=0)
    with pytest.raises(ValueError):
        mgr.save(-1, {})


def test_latest_ignores_temp_and_stray_files_and_save_cleans_temps(tmp_path: Path) -> None:
    mgr = CheckpointManager(tmp_path)
    mgr.save(5, {"step": 5})
    (tmp_path / ".ckpt_0000000099.pt.abc123.tmp").write_bytes(b"partial")
    (tmp_path / "ckpt_0000000098.pt.tmp").write_bytes(b"partial")
    (tmp_path / "notes.txt").write_text("hi")
    assert mgr.latest() == tmp_path / "ckpt_0000000005.pt"
    assert mgr.load_latest() == {"step": 5}
    mgr.save(6, {"step": 6})
    assert not (tmp_path / ".ckpt_0000000099.pt.abc123.tmp").exists()
    assert (tmp_path / "notes.txt").exists()


def test_corrupted_newest_raises_unless_fallback(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    mgr = CheckpointManager(tmp_path)
    mgr.save(10, {"step": 10})
    newest = mgr.save(20, {"step": 20})
    newest.write_bytes(newest.read_bytes()[:-5])
    with pytest.raises(CheckpointError, match=r"ckpt_0000000020\.pt"):
        mgr.load_latest()
    with caplog.at_level(logging.WARNING, logger=ck.__name__):
        assert mgr.load_latest(fallback=True) == {"step": 10}
    assert "ckpt_0000000020.pt" in caplog.text
    assert mgr.loaded is not None and mgr.loaded.step == 10


def test_fallback_with_nothing_loadable_raises(tmp_path: Path) -> None:
    mgr = CheckpointManager(tmp_path)
    for step in (1, 2):
        mgr.save(step, {"step": step}).write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="none of the 2 checkpoints"):
        mgr.load_latest(fallback=True)


def test_save_after_resuming_older_checkpoint_drops_the_abandoned_future(tmp_path: Path) -> None:
    mgr = CheckpointManager(tmp_path, keep=5)
    for step in (10, 20, 30):
        mgr.save(step, {"step": step})
    mgr.save(15, {"step": 15})
    assert [s for s, _ in mgr.checkpoints()] == [10, 15]


def test_crash_mid_save_keeps_previous_checkpoint(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    mgr = CheckpointManager(tmp_path)
    mgr.save(10, {"step": 10, "w": torch.ones(10)})

    def boom(*args: object, **kwargs: object) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        mgr.save(20, {"step": 20, "w": torch.zeros(10)})
    monkeypatch.undo()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt_0000000010.pt"]
    state = mgr.load_latest()
    assert state is not None and state["step"] == 10


_WRITER = """
import os, signal, sys
import torch
from kgm3po.train import run_dir
from kgm3po.train.checkpoint import CheckpointManager

directory, where, kill_at = sys.argv[1], sys.argv[2], int(sys.argv[3])
step = 0


def killing(real):
    def wrapper(*args):
        if step == kill_at and where == "after_replace":
            real(*args)
        if step == kill_at:
            os.kill(os.getpid(), signal.SIGKILL)
        return real(*args)

    return wrapper


if where == "mid_write":
    os.fsync = killing(os.fsync)  # the temp file is written but not yet renamed
else:
    run_dir.fsync_dir = killing(run_dir.fsync_dir)  # the rename is done, the directory not yet synced
mgr = CheckpointManager(directory, keep=3)
for step in range(1, 100):
    mgr.save(step, {"step": step, "w": torch.full((1000,), float(step))})
"""


@pytest.mark.parametrize(("where", "steps"), [("mid_write", [2, 3, 4]), ("after_replace", [2, 3, 4, 5])])
def test_sigkill_mid_save_loses_at_most_one_checkpoint(tmp_path: Path, where: str, steps: list[int]) -> None:
    """A real SIGKILL inside save: every ckpt_*.pt still loads; killed after the rename, pruning just waits."""
    proc = subprocess.run([sys.executable, "-c", _WRITER, str(tmp_path), where, "5"], timeout=120, check=False)
    assert proc.returncode == -signal.SIGKILL
    mgr = CheckpointManager(tmp_path, keep=3)
    assert [s for s, _ in mgr.checkpoints()] == steps
    newest = steps[-1]
    for step, path in mgr.checkpoints():
        state = load_checkpoint(path)
        assert state["step"] == step
        assert torch.equal(state["w"], torch.full((1000,), float(step)))
    resumed = mgr.load_latest()
    assert resumed is not None and resumed["step"] == newest
    mgr.save(newest + 1, resumed)
    assert not list(tmp_path.glob(".*.tmp"))
