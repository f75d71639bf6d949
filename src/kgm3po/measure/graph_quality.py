"""Scene-graph quality against simulator ground truth, and a picture of a graph over the scene.

``evaluate_graph`` runs episodes with the graph under test (default: perception) and, on the same wrist
frames, a ground-truth graph refreshed every step; ``QualityTally`` compares them step by step.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw
from tqdm import tqdm

from kgm3po.envs.registry import env_id, make_env
from kgm3po.eval.rollouts import policy_fn
from kgm3po.knowledge.config import KGConfig, kg_config
from kgm3po.knowledge.graph import SceneGraph
from kgm3po.knowledge.online import OnlineGraph
from kgm3po.knowledge.quality import QualityTally
from kgm3po.knowledge.relations import RELATIONS
from kgm3po.sim.rendering import camera_pose, intrinsics
from kgm3po.sim.scene import SCAN_CAMERAS


def reference_graph(env: Any) -> OnlineGraph:
    """A ground-truth graph on ``env``'s scene (simulator geometry, refreshed every step), fed the env's wrist
    frames; it takes the env's graph settings where the env has a graph."""
    base = env.kg.cfg if env.kg is not None else KGConfig()
    cfg = replace(base, source="ground_truth", noise="clean", refresh_every=1)
    return OnlineGraph(env.world, cfg)


def evaluate_graph(
    task: str,
    robot: str,
    episodes: int,
    seed: int = 0,
    policy: str = "expert",
    kg: Any = None,
    progress: bool = False,
    **env_kwargs: Any,
) -> dict[str, Any]:
    """Graph quality over ``episodes`` episodes (seeds ``seed..``) and the graph's update time per step."""
    cfg = kg_config(kg)
    env = make_env(task, robot, obs_mode="camera+kg", kg=cfg, **env_kwargs)
    ref = reference_graph(env)
    tally = QualityTally()
    act, on_reset = policy_fn(env, policy, seed)
    steps = 0
    for ep in tqdm(range(episodes), desc=f"graph-eval {task}", disable=not progress):
        env.reset(seed=seed + ep)
        on_reset()
        ref.reset(env.kg.last_frame, np.random.default_rng(seed + ep))
        tally.add(env.kg.graph, _exact(ref))
        done = False
        while not done:
            _, _, term, trunc, _ = env.step(act())
            ref.step(env.kg.last_frame)
            tally.add(env.kg.graph, _exact(ref), fresh=env.kg.graph.step % env.kg.cfg.refresh_every == 0)
            steps += 1
            done = term or trunc
    t = env.kg.timing
    env.close()
    out: dict[str, Any] = {
        "env_id": env_id(task, robot),
        "source": cfg.source,
        "noise": cfg.noise,
        "policy": policy,
        "episodes": episodes,
        "steps": steps,
        **tally.summary(),
        "update_ms": round(1e3 * (t["update_s"] + t["refresh_s"]) / max(t["steps"], 1), 4),
    }
    return out


def _exact(ref: OnlineGraph) -> SceneGraph:
    """The reference with every relation recomputed from its current boxes."""
    ref._relations(None)
    return ref.graph


# ---------------------------------------------------------------- picture
_PALETTE = [
    (230, 25, 75),
    (60, 180, 75),
    (255, 225, 25),
    (0, 130, 200),
    (245, 130, 48),
    (145, 30, 180),
    (70, 240, 240),
    (240, 50, 230),
    (210, 245, 60),
    (250, 190, 212),
    (0, 128, 128),
    (170, 110, 40),
]
_BOX_EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)]
_DRAWN = ("on", "inside", "in_front_of", "left_of")  # one of each inverse pair; "near" would clutter


def draw_graph(env: Any, graph: SceneGraph, camera: str = SCAN_CAMERAS[0], size: int = 480) -> Image.Image:
    """The scene from ``camera`` (full quality) with every node's box, label and the drawn relations, plus
    a side panel listing all edges."""
    sim = env.sim
    cam = sim.model.camera(camera).id
    img = Image.fromarray(sim.render(cam, size, size, "full").rgb)
    K, pose = intrinsics(sim.model, cam, size, size), camera_pose(sim.data, cam)

    def project(p: np.ndarray) -> np.ndarray:
        c = (np.atleast_2d(p) - pose[:3, 3]) @ pose[:3, :3]
        z = np.maximum(c[:, 2], 1e-3)
        return np.stack([K[0, 0] * c[:, 0] / z + K[0, 2], K[1, 1] * c[:, 1] / z + K[1, 2]], 1)

    draw = ImageDraw.Draw(img)
    for i in graph.present():
        node = graph.nodes[i]
        colour = _PALETTE[i % len(_PALETTE)]
        uv = project(node.box.corners())  # type: ignore[union-attr]
        width = 2 if node.visible else 1  # type: ignore[union-attr]
        for a, b in _BOX_EDGES:
            draw.line([tuple(uv[a]), tuple(uv[b])], fill=colour, width=width)
        top = project(node.box.centre + np.array([0.0, 0.0, node.box.extent[2] / 2]))[0]  # type: ignore[union-attr]
        draw.text((top[0] + 3, top[1] - 12), node.label, fill=colour)  # type: ignore[union-attr]
    for name in _DRAWN:
        r = RELATIONS.index(name)
        for i, j in zip(*np.nonzero(graph.edges[r]), strict=True):
            a = project(graph.nodes[i].box.centre)[0]  # type: ignore[union-attr]
            b = project(graph.nodes[j].box.centre)[0]  # type: ignore[union-attr]
            draw.line([tuple(a), tuple(b)], fill=(255, 255, 255), width=1)
            mid = 0.5 * (a + b)
            draw.text((mid[0], mid[1]), name, fill=(255, 255, 255))
    panel = Image.new("RGB", (300, size), (24, 24, 28))
    pd = ImageDraw.Draw(panel)
    pd.text((8, 6), f"step {graph.step}: {len(graph)} nodes", fill=(255, 255, 255))
    lines = [f"{a} {r} {b}" for a, r, b in graph.triples() if r != "near"]
    for k, line in enumerate(lines[: (size - 30) // 12]):
        pd.text((8, 24 + 12 * k), line, fill=(200, 200, 200))
    out = Image.new("RGB", (size + 300, size))
    out.paste(img, (0, 0))
    out.paste(panel, (size, 0))
    return out


def record_graph(
    task: str,
    robot: str,
    seed: int,
    steps: int,
    out: Path,
    policy: str = "expert",
    kg: Any = None,
    **env_kwargs: Any,
) -> dict[str, Any]:
    """Run one episode for up to ``steps`` steps; write ``graph_<step>.json`` per step and ``graph_first.png``
    / ``graph_last.png`` into ``out``. Returns a summary."""
    import json

    out.mkdir(parents=True, exist_ok=True)
    env = make_env(task, robot, obs_mode="camera+kg", kg=kg_config(kg), **env_kwargs)
    env.reset(seed=seed)
    act, on_reset = policy_fn(env, policy, seed)
    on_reset()

    def dump() -> None:
        path = out / f"graph_{env.kg.graph.step:03d}.json"
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(env.kg.graph.to_json(), indent=1))
        tmp.replace(path)

    dump()
    draw_graph(env, env.kg.graph).save(out / "graph_first.png")
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(act())
        dump()
        if term or trunc:
            break
    draw_graph(env, env.kg.graph).save(out / "graph_last.png")
    g = env.kg.graph
    summary = {"env_id": env_id(task, robot), "seed": seed, "steps": g.step, "goal": env.task.goal, "out": str(out)}
    env.close()
    return summary
