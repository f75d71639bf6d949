"""Digests of the graph tensors along the graph-quality episodes: the check that a rewrite keeps them bit for bit.

    python benchmarks/bench_graph_digest.py --out A.json             # record (every task, clean and low noise)
    python benchmarks/bench_graph_digest.py --compare A.json B.json  # equal, or the first episode that differs

Scripted-expert episodes (seeds 0..episodes-1, Franka, default randomisation, the perception source) run
through the vector env inline, ``--envs`` at a time, so a worker's batched graph update is what is recorded.
Each episode's digest is the SHA-256 of every step's ``graph`` entry (nodes, mask, edges, goal node), the
reset's and the final one included. Digests are equal only on one machine: another CPU may round differently.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

from kgm3po.envs.vector import make_vector_env
from kgm3po.provenance import provenance

TASKS = ("pick-cube", "pick-place", "open-cabinet", "po-pick", "po-pick-place", "shell-pick")
NOISES = ("clean", "low")


def _feed(h: hashlib._Hash, graph: dict[str, np.ndarray]) -> None:
    for key in sorted(graph):
        h.update(np.ascontiguousarray(graph[key]).tobytes())


def digests(task: str, noise: str, episodes: int, envs: int) -> list[str]:
    """One digest per episode (seeds 0..episodes-1)."""
    out: list[str] = []
    for first in range(0, episodes, envs):
        n = min(envs, episodes - first)
        venv = make_vector_env(task, "franka", num_envs=n, num_workers=0, obs_mode="camera+kg", kg={"noise": noise})
        members = venv._local.envs
        experts = [env.task.expert() for env in members]
        obs, _ = venv.reset(seed=first)
        hashes = [hashlib.sha256() for _ in range(n)]
        for i in range(n):
            experts[i].reset()
            _feed(hashes[i], {k: v[i] for k, v in obs["graph"].items()})
        open_ = list(range(n))
        while open_:
            actions = np.stack([experts[i].act(env.sim, env.task) for i, env in enumerate(members)])
            obs, _r, term, trunc, info = venv.step(actions)
            for i in list(open_):
                if term[i] or trunc[i]:
                    _feed(hashes[i], info["final_obs"][i]["graph"])
                    open_.remove(i)
                else:
                    _feed(hashes[i], {k: v[i] for k, v in obs["graph"].items()})
            for i in range(n):
                if term[i] or trunc[i]:
                    experts[i].reset()
        venv.close()
        out += [h.hexdigest() for h in hashes]
    return out


def compare(a: Path, b: Path) -> int:
    da, db = json.loads(a.read_text())["digests"], json.loads(b.read_text())["digests"]
    differ = 0
    for key in da:
        bad = [i for i, (x, y) in enumerate(zip(da[key], db.get(key, []), strict=False)) if x != y]
        if len(da[key]) != len(db.get(key, [])) or bad:
            differ += 1
            print(f"{key}: episodes {bad} differ" if bad else f"{key}: episode counts differ")
        else:
            print(f"{key}: {len(da[key])} episodes equal")
    return 1 if differ else 0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path)
    p.add_argument("--compare", type=Path, nargs=2)
    p.add_argument("--tasks", default=",".join(TASKS))
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--envs", type=int, default=4)
    args = p.parse_args()
    if args.compare:
        sys.exit(compare(*args.compare))
    if args.out is None:
        p.error("give --out FILE to record, or --compare A B")
    t0 = time.time()
    result: dict = {
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "command": "python benchmarks/bench_graph_digest.py "
        + f"--tasks {args.tasks} --episodes {args.episodes} --envs {args.envs}",
        "provenance": provenance(),
        "digests": {},
    }
    for task in args.tasks.split(","):
        for noise in NOISES:
            result["digests"][f"{task}/{noise}"] = digests(task, noise, args.episodes, args.envs)
            print(f"{task}/{noise}: {args.episodes} episodes, {time.time() - t0:.0f} s", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
