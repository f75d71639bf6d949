"""A run's TensorBoard scalars as one small JSON file (``scalars.json``) that a committed result keeps.

The compact files hold the final evaluation and the training metrics; the share of episodes that reached each
stage at every evaluation, the training reward's terms and the latent's health live only in TensorBoard,
which a committed result leaves out (its event files are large and binary). ``scalars.json`` keeps those
series as ``{tag: {env_step: value}}``, read with TensorBoard's own event reader.
"""

from __future__ import annotations

import json
from pathlib import Path

from kgm3po.train.run_log import TENSORBOARD_DIR

SCALARS_NAME = "scalars.json"
SCALAR_PREFIXES = (
    "eval/",
    "train/reward/",
    "train/latent_std",
    "train/consistency_loss",
    "train/mean_logit_abs_max",
    "train/demo_loss",
)
"""Which TensorBoard tags ``scalars.json`` keeps: every evaluation series (scores, success, stage shares), the
training reward's per-term episode sums, the two series that show a collapsed latent (its spread over the
minibatch, and a consistency loss of exactly 0), and, where ``mean_reg`` is on, how deep into its tanh the
policy mean has gone; where ``demo_coef`` is on, how far the policy is from the expert's actions."""
DIGITS = 4


def read_scalars(run: Path, prefixes: tuple[str, ...] = SCALAR_PREFIXES) -> dict[str, dict[str, float]]:
    """The scalars of ``run``'s TensorBoard folder (``RunLogger`` writes one, a resume purging what it
    replays) whose tags start with one of ``prefixes``, by tag and step. Empty when the run has none."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    folder = Path(run) / TENSORBOARD_DIR
    if not folder.is_dir():
        return {}
    acc = EventAccumulator(str(folder), size_guidance={"scalars": 0})
    acc.Reload()
    return {
        tag: {str(e.step): round(float(e.value), DIGITS) for e in sorted(acc.Scalars(tag), key=lambda e: e.step)}
        for tag in sorted(acc.Tags()["scalars"])
        if tag.startswith(prefixes)
    }


def write_scalars(run: Path, dest: Path) -> bool:
    """Write ``run``'s scalars to ``dest`` (``scalars.json``); False, and nothing written, when it has none."""
    scalars = read_scalars(run)
    if not scalars:
        return False
    Path(dest).write_text(json.dumps(scalars, indent=1) + "\n")
    return True
