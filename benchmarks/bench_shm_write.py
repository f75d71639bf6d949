"""Writing one env's observation into the vector env's shared memory: Gymnasium's writer against views made once.

    python benchmarks/bench_shm_write.py --json benchmarks/results/env-speed/F.json

One process, the two writers interleaved round by round on the same observation (pick-cube, Franka, after a
reset), ``camera`` and ``camera+kg``: ``gymnasium.vector.utils.write_to_shared_memory`` (what a worker used to
call per env and step) and ``kgm3po.envs.vector._write_views`` through the NumPy views that a worker makes
once with ``read_from_shared_memory``. The best of ``--repeat`` timings of ``--number`` writes each, in
microseconds per write; both writers' bytes are checked equal.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import timeit
from pathlib import Path

import numpy as np
from gymnasium.vector.utils import create_shared_memory, read_from_shared_memory, write_to_shared_memory

from kgm3po.envs import make_env
from kgm3po.envs.vector import _write_views
from kgm3po.provenance import provenance


def _equal(a, b) -> bool:
    if isinstance(a, dict):
        return all(_equal(a[k], b[k]) for k in a)
    return bool(np.array_equal(a, b))


def _measure(obs_mode: str, number: int, repeat: int, rounds: int) -> dict:
    env = make_env("pick-cube", "franka", obs_mode=obs_mode)
    obs, _ = env.reset(seed=0)
    space = env.observation_space
    shm = create_shared_memory(space, n=4, ctx=mp.get_context("forkserver"))
    views = read_from_shared_memory(space, shm, n=4)
    arms = {
        "gymnasium": lambda: write_to_shared_memory(space, 1, obs, shm),
        "views": lambda: _write_views(views, 2, obs),
    }
    us: dict[str, list[float]] = {k: [] for k in arms}
    for r in range(rounds):
        for name in list(arms)[r % 2 :] + list(arms)[: r % 2]:  # each writer first in turn
            us[name].append(min(timeit.repeat(arms[name], number=number, repeat=repeat)) / number * 1e6)
    batch = read_from_shared_memory(space, shm, n=4)
    env.close()
    return {
        "us_per_write": {k: float(np.median(v)) for k, v in us.items()},
        "rounds": us,
        "equal": _equal({k: v[1] for k, v in _flat(batch)}, {k: v[2] for k, v in _flat(batch)}),
    }


def _flat(batch, prefix: str = ""):
    if isinstance(batch, dict):
        for k, v in batch.items():
            yield from _flat(v, f"{prefix}{k}/")
    else:
        yield prefix, batch


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--number", type=int, default=2000, help="writes per timing")
    p.add_argument("--repeat", type=int, default=3, help="timings per round (the best counts)")
    p.add_argument("--rounds", type=int, default=4)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    out = {mode: _measure(mode, args.number, args.repeat, args.rounds) for mode in ("camera", "camera+kg")}
    for mode, r in out.items():
        w = r["us_per_write"]
        print(f"{mode:10s} gymnasium {w['gymnasium']:7.1f} us  views {w['views']:6.1f} us  equal={r['equal']}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"results": out, "provenance": provenance()}, indent=2) + "\n")


if __name__ == "__main__":
    main()
