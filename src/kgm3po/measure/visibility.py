"""How much a partially observable task hides: per policy, success and when the target is in the wrist view.

Three policies per task (and a trained one with ``run``): ``random``, the scripted ``expert`` (privileged
state), and a ``memoryless`` scripted policy that knows the task's layout distribution but keeps nothing
from earlier views, so it acts on the current image only. Its success is the task's *memoryless ceiling*:
what a policy without memory can reach (docs/architecture.md §3). The target counts as in view at a step
when at least ``min_pixels`` (4, as the perception counts an object seen) of its pixels are in the wrist
camera's instance mask before the action.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from kgm3po.envs.manip_env import ManipulationEnv
from kgm3po.envs.registry import env_id, make_env
from kgm3po.eval.rollouts import Transition, play, policy_fn
from kgm3po.knowledge.perception import PerceptionConfig
from kgm3po.sim.backend import MujocoBackend
from kgm3po.sim.geometry import quat_yaw
from kgm3po.sim.scene import WRIST_CAMERA
from kgm3po.tasks.base import Expert, ScriptedExpert
from kgm3po.tasks.skills import CLOSED, OPEN, Hold, MoveTo, Offset, Skill, body_yaw, grasp

MIN_PIXELS = PerceptionConfig().min_pixels
POLICIES = ("random", "expert", "memoryless")


def target_pixels(env: ManipulationEnv) -> int:
    """Pixels of the goal's target in the wrist camera's instance mask now."""
    target = env.sim.scene.instance_id(env.task.cube_names[env.task.target])
    mask = env.sim.render(WRIST_CAMERA, rgb=False, segmentation=True).segmentation
    return int(np.count_nonzero(mask == target))


class LookThenAct(Expert):
    """Run ``first`` (skills), then ask ``decide(sim)`` for the rest: what the wrist view shows decides."""

    def __init__(self, first: Callable[[MujocoBackend], list[Skill]], decide: Callable[[MujocoBackend], list[Skill]]):
        self.first, self.decide = first, decide
        self.reset()

    def reset(self) -> None:
        self.inner = ScriptedExpert(self.first)
        self.decided = False

    def act(self, sim: MujocoBackend, task: Any) -> np.ndarray:
        action = self.inner.act(sim, task)
        if not self.decided and self.inner.phase == "done":
            self.decided = True
            rest = self.decide(sim)
            self.inner = ScriptedExpert(lambda s: rest or [Hold(lambda s: s.tcp_pose()[0], lambda s: 0.0, CLOSED)])
            action = self.inner.act(sim, task)
        return action


def _po_pick(env: ManipulationEnv, rng: np.random.Generator) -> Expert:
    """Over the wall's centre, look; grasp the named cube if it is in view, else hold still."""
    task = env.task
    travel = 2 * task.config.wall_half[2] + 0.06

    def look(sim: MujocoBackend) -> list[Skill]:
        wall = sim.data.mocap_pos[sim.model.body_mocapid[task.wall_body]]
        above = np.array([wall[0], wall[1], travel])
        heading = lambda s: quat_yaw(s.controller.target_quat)  # noqa: E731 - keep the current heading
        return [MoveTo(lambda s: above, heading, OPEN, tol=0.02), Hold(lambda s: above, heading, OPEN, steps=1)]

    def decide(sim: MujocoBackend) -> list[Skill]:
        if target_pixels(env) < MIN_PIXELS:
            return []
        yaw = body_yaw(task.target_body)
        lift = Offset(lambda s: np.array([0.0, 0.0, task.config.lift_height + 0.04]), yaw, CLOSED)
        return [*grasp(task.target_pos, yaw, travel_z=travel), lift]

    return LookThenAct(look, decide)


def _shell_pick(env: ManipulationEnv, rng: np.random.Generator) -> Expert:
    """Lift a uniformly chosen cover; pick the cube under it if it is the named one, else hold still."""
    return env.task.uncover_then_pick(lambda: int(rng.integers(len(env.task.cover_bodies))), pick_any=False)


def _po_pick_place(env: ManipulationEnv, rng: np.random.Generator) -> Expert:
    """The task's one cover always hides the target, so knowing the layouts is enough: the expert's script."""
    return env.task.expert()


MEMORYLESS: dict[str, Callable[[ManipulationEnv, np.random.Generator], Expert]] = {
    "po-pick": _po_pick,
    "po-pick-place": _po_pick_place,
    "shell-pick": _shell_pick,
}
"""The memoryless scripted policy of each partially observable task."""


def _policy(env: ManipulationEnv, policy: str, seed: int, agent: Any) -> tuple[Callable, Callable]:
    if agent is not None:
        return agent, (lambda: None)
    if policy == "memoryless":
        expert = MEMORYLESS[env.task.task_id](env, np.random.default_rng(seed))
        return (lambda _obs: expert.act(env.sim, env.task)), expert.reset
    act, on_reset = policy_fn(env, policy, seed)
    return (lambda _obs: act()), on_reset


def measure(env: ManipulationEnv, policy: str, seeds: list[int], agent: Any = None) -> dict[str, Any]:
    """Success, first step with the target in view (median, p90, share never) and share of steps in view."""
    act, on_reset = _policy(env, policy, seeds[0], agent)
    first: list[int] = []
    seen_steps = total_steps = 0

    def before_action(e: ManipulationEnv, t: Transition) -> None:
        nonlocal seen_steps, total_steps
        if t.step == 0:
            first.append(-1)
        if t.done:
            return  # no action follows this view
        seen = target_pixels(e) >= MIN_PIXELS
        seen_steps += seen
        total_steps += 1
        if seen and first[-1] < 0:
            first[-1] = t.step

    stats = play(env, act, seeds, on_reset, before_action)
    at = np.array(first)
    hit = at[at >= 0]
    return {
        "success_rate": float(np.mean(stats.successes)),
        "first_in_view_median": float(np.median(hit)) if len(hit) else None,
        "first_in_view_p90": float(np.percentile(hit, 90)) if len(hit) else None,
        "never_in_view": float(np.mean(at < 0)),
        "steps_in_view": float(seen_steps / max(total_steps, 1)),
        "mean_length": float(np.mean(stats.lengths)),
    }


def visibility(
    task: str,
    robot: str,
    episodes: int,
    seed: int = 0,
    trained: Callable[[], tuple[ManipulationEnv, Callable, str]] | None = None,
    **env_kwargs: Any,
) -> dict[str, Any]:
    """The three scripted policies on seeds ``seed..``, and a trained one where ``trained()`` gives its env,
    its policy and its name (``kgm3po visibility --run``)."""
    if task not in MEMORYLESS:
        raise ValueError(f"visibility needs a partially observable task: {', '.join(MEMORYLESS)}; got {task!r}")
    seeds = [seed + k for k in range(episodes)]
    env = make_env(task, robot, obs_mode="state", **env_kwargs)
    out: dict[str, Any] = {"env_id": env_id(task, robot), "episodes": episodes, "seed": seed, "policies": {}}
    for policy in POLICIES:
        out["policies"][policy] = measure(env, policy, seeds)
    env.close()
    if trained is not None:
        env, policy, name = trained()
        out["policies"]["trained"] = {"run": name, **measure(env, "trained", seeds, policy)}
        env.close()
    out["memoryless_ceiling"] = out["policies"]["memoryless"]["success_rate"]
    return out
