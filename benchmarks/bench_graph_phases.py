"""Where one worker's camera+kg env step goes: wall time inside the graph's functions, per env step.

    python benchmarks/bench_graph_phases.py --envs 8 --steps 400 --json benchmarks/results/graph-speed/F.json

One process, one worker's envs inline (``num_workers=0``), uniform-random actions after a warm-up. Each named
function is wrapped in an accumulating ``perf_counter`` timer (nested ones count inside their callers too),
so the figures say which phase takes what share of the env step; ``share`` divides by the whole step's wall
time, which makes two commits comparable on a busy machine when their runs are interleaved.
"""

from __future__ import annotations

import argparse
import collections
import functools
import json
import time
from pathlib import Path

import numpy as np

from kgm3po.envs import manip_env
from kgm3po.envs.vector import make_vector_env
from kgm3po.knowledge import online, perception, sources, tensors
from kgm3po.provenance import provenance

PHASES = (
    (manip_env.ManipulationEnv, "finish_graph_steps"),
    (online.OnlineGraph, "reset"),
    (sources.PerceptionSource, "step_many"),
    (sources.GraphSource, "view"),
    (sources.PerceptionSource, "_carry"),
    (perception.PointFusion, "track_many"),
    (perception.PointFusion, "_decide"),
    (sources.PerceptionSource, "_update"),
    (online.OnlineGraph, "_apply"),
    (online.OnlineGraph, "_refresh"),
    (online.OnlineGraph, "_relations"),
    (tensors.GraphTensors, "write_states"),
    (tensors.GraphTensors, "write_state"),
    (perception.PointFusion, "observe"),
    (perception.ObjectCloud, "add"),
    (perception.ObjectCloud, "box"),
    (manip_env.ManipulationEnv, "_observation"),
)
"""(owner, function) pairs timed: the batched step, the reset build, and their parts (``_observation`` is the
whole observation, the wrist render that camera-only pays too included)."""
MODULE_PHASES = (
    (online, "compute_relations"),
    (sources, "complete"),
    (sources, "fit_box"),
    (perception, "fit_box"),
)
"""(module, function) pairs timed where they are imported: the relations, amodal completion and box fits."""


def _timer(fn, label: str, spent: dict[str, float]):
    """``fn`` wrapped so that its wall time accumulates in ``spent[label]``."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[label] += time.perf_counter() - t0

    return wrapper


def _timed(owner: type, name: str, spent: dict[str, float]) -> None:
    raw = owner.__dict__[name]
    static = isinstance(raw, staticmethod)
    wrapper = _timer(raw.__func__ if static else raw, f"{owner.__name__}.{name}", spent)
    setattr(owner, name, staticmethod(wrapper) if static else wrapper)


def _timed_function(module, name: str, spent: dict[str, float]) -> None:
    label = f"{module.__name__.rsplit('.', 1)[-1]}.{name}"
    setattr(module, name, _timer(getattr(module, name), label, spent))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="pick-cube")
    p.add_argument("--envs", type=int, default=8, help="envs of the one worker (16 envs on 2 workers: 8)")
    p.add_argument("--steps", type=int, default=400, help="timed worker steps, after 50 of warm-up")
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    spent: dict[str, float] = collections.defaultdict(float)
    for owner, name in PHASES:
        _timed(owner, name, spent)
    for module, name in MODULE_PHASES:
        _timed_function(module, name, spent)
    venv = make_vector_env(args.task, "franka", num_envs=args.envs, num_workers=0, obs_mode="camera+kg")
    actions = np.random.default_rng(0).uniform(-1, 1, (50 + args.steps, args.envs, 7))
    venv.reset(seed=0)
    for a in actions[:50]:
        venv.step(a)
    spent.clear()
    t0 = time.perf_counter()
    for a in actions[50:]:
        venv.step(a)
    wall = time.perf_counter() - t0
    venv.close()
    n = args.steps * args.envs
    result = {
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "command": "python benchmarks/bench_graph_phases.py "
        + f"--task {args.task} --envs {args.envs} --steps {args.steps}",
        "provenance": provenance(),
        "ms_per_env_step": round(wall / n * 1e3, 4),
        "phases_us_per_env_step": {k: round(v / n * 1e6, 1) for k, v in sorted(spent.items(), key=lambda kv: -kv[1])},
        "share": {k: round(v / wall, 4) for k, v in sorted(spent.items(), key=lambda kv: -kv[1])},
    }
    text = json.dumps(result, indent=1)
    print(text)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
