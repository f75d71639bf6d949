"""``scalars.json``: a run's TensorBoard series kept in a committed result."""

from __future__ import annotations

import json
from pathlib import Path

from torch.utils.tensorboard import SummaryWriter

from kgm3po.report.scalars import read_scalars, write_scalars


def _log(run: Path, points: dict[str, dict[int, float]], purge_step: int | None = None) -> None:
    writer = SummaryWriter(log_dir=str(run / "tensorboard"), purge_step=purge_step)
    for tag, series in points.items():
        for step, value in series.items():
            writer.add_scalar(tag, value, step)
    writer.close()


def test_scalars_keep_eval_reward_and_latent_series_and_a_resume_replaces_what_it_purged(tmp_path: Path):
    run = tmp_path / "run"
    _log(run, {"eval/pick-cube/stage/reach": {100: 0.25, 200: 0.5, 300: 0.75}, "train/reward/success": {100: 1.0},
               "train/loss": {100: 3.0}, "train/latent_std": {100: 0.125}})  # fmt: skip
    _log(run, {"eval/pick-cube/stage/reach": {200: 0.6}}, purge_step=200)  # resumed from step 200's checkpoint
    scalars = read_scalars(run)
    assert scalars == {"eval/pick-cube/stage/reach": {"100": 0.25, "200": 0.6}, "train/reward/success": {"100": 1.0},
                       "train/latent_std": {"100": 0.125}}  # fmt: skip
    assert write_scalars(run, tmp_path / "scalars.json")
    assert json.loads((tmp_path / "scalars.json").read_text()) == scalars


def test_a_run_without_tensorboard_writes_no_scalars(tmp_path: Path):
    assert read_scalars(tmp_path) == {}
    assert not write_scalars(tmp_path, tmp_path / "scalars.json") and not (tmp_path / "scalars.json").exists()
