"""What no rewrite of the graph's Python removes: its extra render passes and its compiled kernels, per env step.

    python benchmarks/bench_graph_floor.py --envs 8 --rounds 6 --steps 60 --json benchmarks/results/graph-speed/F.json

One process, one worker's envs inline (``num_workers=0``), two arms interleaved round by round on the same
seeded actions, each first in turn, after a warm-up round: ``camera`` and ``camera+kg`` with the worker's
batched graph update (what training runs). Inside both arms ``Renderer.render`` is timed, and inside the graph
arm the numba kernels of the point fusion and tracking (``kgm3po.knowledge.kernels``, as ``perception`` calls
them) and the box fits (``fit_box``, numpy and GEOS). The graph's *floor* is the camera step plus what its
renders add (the wrist's depth read-back and mask pass every step, the four scan views per reset) plus the
kernels' time: a graph step whose Python cost nothing would still take that. Medians over rounds, ms per env
step, perf_counter; the ratios to the camera step are what carries over between machines.
"""

from __future__ import annotations

import collections
import statistics
import time

import numpy as np
from bench_graph_batch import emit, worker_args, worker_header
from bench_graph_phases import _timer

from kgm3po.envs.vector import make_vector_env
from kgm3po.knowledge import perception, sources
from kgm3po.sim import rendering

KERNELS = (
    "gather_fresh",
    "gather_fresh_many",
    "id_counts",
    "id_counts_many",
    "see_through_many",
    "median_nn_runs",
    "offset_candidates",
)
"""The compiled kernels, by the names ``perception`` imports them under."""


def main() -> None:
    args = worker_args(__doc__)
    spent: dict[str, float] = collections.defaultdict(float)
    rendering.Renderer.render = _timer(rendering.Renderer.render, "render", spent)
    for name in KERNELS:
        setattr(perception, name, _timer(getattr(perception, name), "kernels", spent))
    for module in (perception, sources):
        module.fit_box = _timer(module.fit_box, "fits", spent)
    arms = {}
    for obs in ("camera", "camera+kg"):
        arms[obs] = make_vector_env(args.task, "franka", num_envs=args.envs, num_workers=0, obs_mode=obs)
        arms[obs].reset(seed=0)
    rng = np.random.default_rng(0)
    for venv in arms.values():  # warm-up: the kernels load from numba's cache, the renderers allocate
        for a in rng.uniform(-1, 1, (args.steps, args.envs, 7)):
            venv.step(a)
    rows: dict[str, list[float]] = collections.defaultdict(list)
    names = list(arms)
    n = args.steps * args.envs
    for r in range(args.rounds):
        actions = rng.uniform(-1, 1, (args.steps, args.envs, 7))
        for name in names[r % 2 :] + names[: r % 2]:  # each arm takes each position in turn
            venv = arms[name]
            spent.clear()
            t0 = time.perf_counter()
            for a in actions:
                venv.step(a)
            rows[f"{name} step"].append(1e3 * (time.perf_counter() - t0) / n)
            rows[f"{name} render"].append(1e3 * spent["render"] / n)
            if name == "camera+kg":
                rows["kernels"].append(1e3 * spent["kernels"] / n)
                rows["fits"].append(1e3 * spent["fits"] / n)
    for venv in arms.values():
        venv.close()
    # per round, so that both arms of a ratio saw the same machine
    cam, kg = rows["camera step"], rows["camera+kg step"]
    extra_render = [k - c for k, c in zip(rows["camera+kg render"], rows["camera render"], strict=True)]
    floor = [(c + e + k) / c for c, e, k in zip(cam, extra_render, rows["kernels"], strict=True)]
    floor_fits = [f + x / c for f, x, c in zip(floor, rows["fits"], cam, strict=True)]
    med = {k: statistics.median(v) for k, v in rows.items()}
    result = {
        **worker_header("bench_graph_floor.py", args),
        "ms_per_env_step": {k: round(v, 4) for k, v in med.items()},
        "extra_render_ms": round(statistics.median(extra_render), 4),
        "kg_over_camera": round(statistics.median([k / c for k, c in zip(kg, cam, strict=True)]), 3),
        "floor_over_camera": round(statistics.median(floor), 3),
        "floor_with_fits_over_camera": round(statistics.median(floor_fits), 3),
        "ms_per_round": {k: [round(x, 4) for x in v] for k, v in rows.items()},
    }
    emit(result, args)


if __name__ == "__main__":
    main()
