"""RunLogger: metrics.csv rows, resume truncation, crash repair and TensorBoard events."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from kgm3po.train.run_log import RunLogger, read_metrics

HEADER = "step,return,success,normalized_score,seed"


def _scalars(run_dir: Path, tag: str) -> list[tuple[int, float]]:
    acc = EventAccumulator(str(run_dir / "tensorboard"))
    acc.Reload()
    return [(e.step, e.value) for e in acc.Scalars(tag)]


def test_eval_rows_append_and_read_back(tmp_path: Path) -> None:
    log = RunLogger(tmp_path, tensorboard=False)
    log.eval_row(100, 1.5, 0.25, 0.1, 7)
    log.eval_row(200, np.float32(2.5), 1.0, np.float64(0.3), np.int64(7))
    log.close()
    lines = (tmp_path / "metrics.csv").read_text().splitlines()
    assert lines[0] == HEADER
    assert len(lines) == 3
    assert read_metrics(tmp_path) == [
        {"step": 100, "return": 1.5, "success": 0.25, "normalized_score": 0.1, "seed": 7},
        {"step": 200, "return": 2.5, "success": 1.0, "normalized_score": 0.3, "seed": 7},
    ]
    assert not (tmp_path / "tensorboard").exists()


def test_new_logger_appends_without_second_header(tmp_path: Path) -> None:
    RunLogger(tmp_path, tensorboard=False).eval_row(1, 0.0, 0.0, 0.0, 0)
    RunLogger(tmp_path, tensorboard=False).eval_row(2, 0.0, 0.0, 0.0, 0)
    text = (tmp_path / "metrics.csv").read_text()
    assert text.count("step,") == 1
    assert [r["step"] for r in read_metrics(tmp_path)] == [1, 2]


def test_extra_columns_are_fixed_by_the_first_row(tmp_path: Path) -> None:
    log = RunLogger(tmp_path, tensorboard=False)
    log.eval_row(1, 1.0, 0.0, 0.5, 3, task="pick")
    log.eval_row(2, 1.0, 0.0, 0.5, 3)
    with pytest.raises(ValueError, match="unknown column"):
        log.eval_row(3, 1.0, 0.0, 0.5, 3, robot="ur5e")
    assert (tmp_path / "metrics.csv").read_text().splitlines()[0] == HEADER + ",task"
    assert [r["task"] for r in read_metrics(tmp_path)] == ["pick", None]


def test_resume_drops_rows_after_the_resume_step(tmp_path: Path) -> None:
    log = RunLogger(tmp_path, tensorboard=False)
    for step in (100, 200, 300, 400):
        log.eval_row(step, float(step), 0.0, 0.0, 1)
    RunLogger(tmp_path, resume_step=200, tensorboard=False).eval_row(300, -1.0, 0.0, 0.0, 1)
    rows = read_metrics(tmp_path)
    assert [(r["step"], r["return"]) for r in rows] == [(100, 100.0), (200, 200.0), (300, -1.0)]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.csv"]


def test_partial_last_line_from_a_crash_is_dropped(tmp_path: Path) -> None:
    path = tmp_path / "metrics.csv"
    path.write_text(f"{HEADER}\n100,1.0,0.0,0.5,1\n200,2.0,0.")
    assert [r["step"] for r in read_metrics(tmp_path)] == [100]
    RunLogger(tmp_path, tensorboard=False).eval_row(200, 2.0, 1.0, 0.5, 1)
    assert path.read_text() == f"{HEADER}\n100,1.0,0.0,0.5,1\n200,2.0,1.0,0.5,1\n"


def test_unexpected_header_is_refused(tmp_path: Path) -> None:
    (tmp_path / "metrics.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="unexpected header"):
        RunLogger(tmp_path, tensorboard=False)


def test_rows_are_fsynced(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    synced: list[int] = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(fd), real(fd)))
    log = RunLogger(tmp_path, tensorboard=False)
    log.eval_row(1, 0.0, 0.0, 0.0, 0)
    log.eval_row(2, 0.0, 0.0, 0.0, 0)
    assert len(synced) >= 2


def test_read_metrics_without_file(tmp_path: Path) -> None:
    assert read_metrics(tmp_path) == []


def test_tensorboard_scalars_are_written(tmp_path: Path) -> None:
    with RunLogger(tmp_path) as log:
        log.scalars(10, {"loss": 0.5, "entropy": 1.25})
        log.scalars(20, {"loss": 0.25}, prefix="eval/pick")
    assert list((tmp_path / "tensorboard").glob("events.out.tfevents.*"))
    assert _scalars(tmp_path, "train/loss") == [(10, 0.5)]
    assert _scalars(tmp_path, "train/entropy") == [(10, 1.25)]
    assert _scalars(tmp_path, "eval/pick/loss") == [(20, 0.25)]


def test_tensorboard_resume_hides_events_after_the_resume_step(tmp_path: Path) -> None:
    with RunLogger(tmp_path) as log:
        for step in range(1, 9):
            log.scalars(step, {"loss": float(step)})
    with RunLogger(tmp_path, resume_step=5) as log:
        log.scalars(6, {"loss": 60.0})
        log.scalars(7, {"loss": 70.0})
    assert _scalars(tmp_path, "train/loss") == [(1, 1.0), (2, 2.0), (3, 3.0), (4, 4.0), (5, 5.0), (6, 60.0), (7, 70.0)]
