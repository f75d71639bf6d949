"""One worker's env step with the scene graph: each env updating its own graph vs one batched graph update.

    python benchmarks/bench_graph_batch.py --envs 8 --rounds 6 --steps 60 --json benchmarks/results/graph-speed/F.json

One process, one worker's share of envs run inline (``num_workers=0``), three arms interleaved round by
round on the same seeded actions, each arm first in turn: ``camera`` (no graph), ``camera+kg`` stepping each
env's graph inside its own step, and ``camera+kg`` with the worker's one batched graph update
(``ManipulationEnv.finish_graph_steps``, what training uses). Medians over rounds, ms per env step.
Interleaving makes the ratios usable on a busy machine; the absolute figures are not. The two graph arms'
last observations of each round are checked equal.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

from kgm3po.envs.vector import make_vector_env
from kgm3po.provenance import provenance


def _arm(task: str, envs: int, obs: str, batched: bool):
    venv = make_vector_env(task, "franka", num_envs=envs, num_workers=0, obs_mode=obs)
    if obs == "camera+kg" and not batched:
        for env in venv._local.batched:
            env.defer_graph = False
        venv._local.batched = []
    venv.reset(seed=0)
    return venv


def worker_args(doc: str) -> argparse.Namespace:
    """The arguments of a one-worker interleaved benchmark (``doc``: its module docstring)."""
    p = argparse.ArgumentParser(description=doc.splitlines()[0])
    p.add_argument("--task", default="pick-cube")
    p.add_argument("--envs", type=int, default=8, help="envs of the one worker (16 envs on 2 workers: 8)")
    p.add_argument("--rounds", type=int, default=6)
    p.add_argument("--steps", type=int, default=60, help="vector steps per arm and round")
    p.add_argument("--json", type=Path, default=None)
    return p.parse_args()


def worker_header(script: str, args: argparse.Namespace) -> dict:
    """The date, command and provenance a one-worker benchmark's result starts with."""
    return {
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "command": f"python benchmarks/{script} "
        + f"--task {args.task} --envs {args.envs} --rounds {args.rounds} --steps {args.steps}",
        "provenance": provenance(),
    }


def emit(result: dict, args: argparse.Namespace) -> None:
    """Print the result (without its per-round figures when a file gets them) and write ``--json``."""
    print(
        json.dumps(result if args.json is None else {k: v for k, v in result.items() if k != "ms_per_round"}, indent=1)
    )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1) + "\n")


def main() -> None:
    args = worker_args(__doc__)
    arms = {
        "camera": _arm(args.task, args.envs, "camera", False),
        "camera+kg, each env alone": _arm(args.task, args.envs, "camera+kg", False),
        "camera+kg, batched": _arm(args.task, args.envs, "camera+kg", True),
    }
    rng = np.random.default_rng(0)
    ms: dict[str, list[float]] = {k: [] for k in arms}
    names = list(arms)
    for r in range(args.rounds):
        actions = rng.uniform(-1, 1, (args.steps, args.envs, 7))
        last = {}
        for name in names[r % 3 :] + names[: r % 3]:  # each arm takes each position in turn
            venv = arms[name]
            t0 = time.perf_counter()
            for a in actions:
                obs, *_ = venv.step(a)
            ms[name].append(1e3 * (time.perf_counter() - t0) / (args.steps * args.envs))
            last[name] = obs
        a, b = last["camera+kg, each env alone"]["graph"], last["camera+kg, batched"]["graph"]
        if not all(np.array_equal(a[k], b[k]) for k in a):
            raise SystemExit("the batched graph update gave different observations")
    for venv in arms.values():
        venv.close()
    med = {k: statistics.median(v) for k, v in ms.items()}
    cam = med["camera"]
    result = {
        **worker_header("bench_graph_batch.py", args),
        "ms_per_env_step": {k: round(v, 4) for k, v in med.items()},
        "ms_per_round": {k: [round(x, 4) for x in v] for k, v in ms.items()},
        "kg_over_camera": {k: round(v / cam, 3) for k, v in med.items() if k != "camera"},
        "batched_saves_ms": round(med["camera+kg, each env alone"] - med["camera+kg, batched"], 4),
    }
    emit(result, args)


if __name__ == "__main__":
    main()
