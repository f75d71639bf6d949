"""Score calibration (docs/architecture.md §9): R_rand and R_exp per env, and the normalised score.

    s = clip((R - R_rand) / (R_exp - R_rand), 0, 1) x 1000

``kgm3po calibrate`` measures both with ``run_episodes`` (uniform-random policy and scripted expert,
100 episodes each by default, the env's default randomisation) and writes a versioned JSON file; the
copy shipped in the package (``kgm3po/data/calibration.json``) is what ``load_calibration`` reads unless
given another path. Bump ``ENV_VERSION`` of an env when its reward or dynamics change, and recalibrate. Each
env row records the MuJoCo version and the commit that measured it (a partial run merges rows of several),
and ``load_calibration`` warns once when the installed MuJoCo is another: contact numerics change between
releases, and with them R_rand and R_exp (docs/install.md).
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from kgm3po.envs.registry import env_id
from kgm3po.eval.rollouts import run_episodes
from kgm3po.provenance import code_version, package_version
from kgm3po.sim.robots import ROBOTS
from kgm3po.tasks import TASKS

FORMAT_VERSION = 1
SCORE_SCALE = 1000.0
_warned: set[str] = set()


def shipped_path() -> Path:
    return Path(str(resources.files("kgm3po") / "data" / "calibration.json"))


def _measure(args: tuple[str, str, int, int]) -> tuple[str, dict[str, Any]]:
    task, robot, episodes, seed = args
    rand = run_episodes(task, robot, "random", episodes, seed=seed)
    expert = run_episodes(task, robot, "expert", episodes, seed=seed)
    code = code_version()
    return env_id(task, robot), {
        "R_rand": rand.mean_return,
        "R_exp": expert.mean_return,
        "R_rand_std": rand.std_return,
        "R_exp_std": expert.std_return,
        "success_rand": rand.success_rate,
        "success_exp": expert.success_rate,
        "episodes": episodes,
        "seed": seed,
        "mujoco": package_version("mujoco"),
        "commit": code["commit"] + ("+dirty" if code["dirty"] else ""),
    }


def calibrate(
    episodes: int = 100,
    seed: int = 1000,
    tasks: list[str] | None = None,
    robots: list[str] | None = None,
    workers: int | None = None,
    progress: bool = True,
) -> dict:
    """Measure every task x robot (seeds ``seed .. seed + episodes - 1``, disjoint from test seeds)."""
    jobs = [(t, r, episodes, seed) for t in (tasks or list(TASKS)) for r in (robots or list(ROBOTS))]
    workers = workers or min(len(jobs), os.cpu_count() or 1)
    envs: dict[str, dict] = {}
    t0 = time.perf_counter()
    with ProcessPoolExecutor(workers) as pool:
        from tqdm import tqdm

        for eid, row in tqdm(pool.map(_measure, jobs), total=len(jobs), desc="calibrate", disable=not progress):
            envs[eid] = row
    return {
        "format_version": FORMAT_VERSION,
        "created": time.strftime("%Y-%m-%d"),
        "wall_s": round(time.perf_counter() - t0, 1),
        "mujoco": package_version("mujoco"),
        "commit": code_version()["commit"],
        "protocol": f"{episodes} episodes per policy, randomisation 'default', seeds {seed}..{seed + episodes - 1}"
        " (each env row records its own episodes and seed)",
        "envs": dict(sorted(envs.items())),
    }


def merge_calibration(path: Path, data: dict) -> dict:
    """``data`` with the envs it did not measure carried over from the file at ``path`` (if any), so a
    partial run (``--tasks`` / ``--robots``) updates those envs without dropping the others."""
    if not Path(path).is_file():
        return data
    old = json.loads(Path(path).read_text())
    if old.get("format_version") != FORMAT_VERSION:
        return data
    envs = {**old.get("envs", {}), **data["envs"]}
    return {**data, "envs": dict(sorted(envs.items()))}


def write_calibration(data: dict, path: Path) -> Path:
    """Write atomically: a crash never leaves a half-written calibration file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".json")
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)
    return path


@lru_cache(maxsize=8)
def _load(path: str) -> dict[str, dict[str, float]]:
    data = json.loads(Path(path).read_text())
    if data.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{path}: calibration format {data.get('format_version')!r}, expected {FORMAT_VERSION}")
    _warn_if_other_mujoco(path, data["envs"])
    return data["envs"]


def _warn_if_other_mujoco(path: str, envs: dict[str, dict[str, Any]]) -> None:
    """One line, once per file, when rows were measured with a MuJoCo other than the installed one."""
    installed = package_version("mujoco")
    made = sorted({str(row.get("mujoco", "an unrecorded version")) for row in envs.values()})
    if made == [installed] or path in _warned:
        return
    _warned.add(path)
    logging.getLogger("kgm3po").warning(
        f"kgm3po: calibration {Path(path).name} was measured with MuJoCo {' and '.join(made)}, installed is "
        f"{installed}: normalised scores may shift (recalibrate with `kgm3po calibrate`)"
    )


def load_calibration(path: str | Path | None = None) -> dict[str, dict[str, float]]:
    """``{env_id: {"R_rand": float, "R_exp": float, ...}}`` from the shipped file (or ``path``)."""
    return dict(_load(str(path or shipped_path())))


def normalized_score(eid: str, mean_return: float | np.ndarray, path: str | Path | None = None):
    """``clip((R - R_rand) / (R_exp - R_rand), 0, 1) * 1000`` for an env id."""
    table = load_calibration(path)
    if eid not in table:
        raise ValueError(f"no calibration for {eid!r}; calibrated envs: {', '.join(table)}")
    lo, hi = table[eid]["R_rand"], table[eid]["R_exp"]
    if hi <= lo:
        raise ValueError(f"calibration of {eid!r} is degenerate (R_exp {hi} <= R_rand {lo})")
    score = np.clip((np.asarray(mean_return, dtype=float) - lo) / (hi - lo), 0.0, 1.0) * SCORE_SCALE
    return float(score) if np.ndim(score) == 0 else score
