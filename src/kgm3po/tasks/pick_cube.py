"""pick-cube: pick up the cube of the named colour among three.

Task:
    Three 4 cm cubes lie on the table; the goal names one colour. Grasp that cube and lift it.
Randomisation:
    Cube positions uniform in x [0.38, 0.62] m, y [-0.16, 0.16] m (robot base frame), at least 7 cm
    apart; yaw uniform in [-pi/4, pi/4]; three distinct colours from the split's palette (``train``:
    red, green, blue, yellow, purple, orange; ``novel``: cyan, pink, white); which cube is the target;
    the goal sentence template.
Success:
    The target is held by both fingers and its bottom is at least ``lift_height`` (5 cm) above the table.
    Failure: any cube leaves the table. Horizon 24 control steps (2.4 s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kgm3po.sim.backend import MujocoBackend
from kgm3po.sim.scene import TABLE_CENTRE, TABLE_HALF, SceneBuilder
from kgm3po.tasks.base import Expert, Task, TaskConfig, sample_separated
from kgm3po.tasks.expert_primitives import move_to, nearest_symmetric_yaw, tcp_yaw
from kgm3po.tasks.palette import NOVEL_COLOURS, TRAIN_COLOURS
from kgm3po.tasks.rewards import RewardTerm, default_terms


@dataclass
class PickCubeConfig(TaskConfig):
    cube_half: float = 0.02
    """Half edge length of every cube (m)."""
    num_cubes: int = 3
    """Target plus distractors."""
    lift_height: float = 0.05
    """Height of the cube's bottom above the table that counts as lifted (m)."""
    xy_low: tuple[float, float] = (0.38, -0.16)
    """Lower corner of the placement region (m)."""
    xy_high: tuple[float, float] = (0.62, 0.16)
    """Upper corner of the placement region (m)."""
    min_separation: float = 0.07
    """Minimum distance between cube centres (m)."""


def off_table(pos: np.ndarray) -> bool:
    """Below the table top or beyond its edges."""
    return bool(pos[2] < -0.02 or np.any(np.abs(pos[:2] - np.array(TABLE_CENTRE[:2])) > np.array(TABLE_HALF[:2])))


class PickCube(Task):
    __doc__ = __doc__
    task_id = "pick-cube"
    env_name = "PickCube"
    horizon = 24
    goal_templates = ("pick up the {colour} cube", "lift the {colour} cube", "grasp the {colour} cube and raise it")
    config_cls = PickCubeConfig
    config: PickCubeConfig

    def build(self, builder: SceneBuilder) -> None:
        h = self.config.cube_half
        self.cube_names = [f"cube_{i}" for i in range(self.config.num_cubes)]
        for i, name in enumerate(self.cube_names):
            builder.add_box(name, (h, h, h), (0.5, 0.5, 0.5, 1.0), pos=(0.5, 0.1 * i, h))

    def bind(self, sim: MujocoBackend) -> None:
        super().bind(sim)
        self.cube_bodies = [sim.model.body(n).id for n in self.cube_names]
        self.cube_geom_masks = [sim.geoms_of(n) for n in self.cube_names]
        self.target = 0
        self.colours = ["red"] * len(self.cube_names)

    def palette(self) -> dict[str, tuple[float, float, float, float]]:
        return NOVEL_COLOURS if self.config.split == "novel" else TRAIN_COLOURS

    def default_reward_terms(self) -> list[RewardTerm]:
        return default_terms({"grasped": 1.0, "lifted": 1.0})

    @classmethod
    def goal_strings(cls) -> list[str]:
        colours = list(TRAIN_COLOURS) + list(NOVEL_COLOURS)
        return [t.format(colour=c) for t in cls.goal_templates for c in colours]

    def reset(self, sim: MujocoBackend, rng: np.random.Generator) -> None:
        cfg = self.config
        xy = sample_separated(
            rng, len(self.cube_bodies), np.array(cfg.xy_low), np.array(cfg.xy_high), cfg.min_separation
        )
        yaws = rng.uniform(-np.pi / 4, np.pi / 4, size=len(self.cube_bodies))
        palette = self.palette()
        names = list(palette)
        picks = rng.choice(len(names), size=len(self.cube_bodies), replace=False)
        self.colours = [names[i] for i in picks]
        for body, name, p, yaw, colour in zip(self.cube_bodies, self.cube_names, xy, yaws, self.colours, strict=True):
            self.set_free_pose(sim, body, np.array([p[0], p[1], cfg.cube_half]), yaw)
            self.set_rgba(sim, name, palette[colour])
        self.target = int(rng.integers(len(self.cube_bodies)))
        template = self.goal_templates[int(rng.integers(len(self.goal_templates)))]
        self.goal = template.format(colour=self.colours[self.target])

    def evaluate(self, sim: MujocoBackend) -> dict[str, float]:
        cfg = self.config
        tcp, _ = sim.tcp_pose()
        target = sim.data.xpos[self.cube_bodies[self.target]]
        reach = float(np.linalg.norm(tcp - target))
        height = float(target[2] - cfg.cube_half)
        grasped = sim.grasping(self.cube_geom_masks[self.target])
        to_goal = max(0.0, cfg.lift_height - height) if grasped else cfg.lift_height
        lifted = grasped and height >= cfg.lift_height
        return {
            "success": float(lifted),
            "failure": float(any(off_table(sim.data.xpos[b]) for b in self.cube_bodies)),
            "grasped": float(grasped),
            "lifted": float(grasped and height >= 0.4 * cfg.lift_height),
            "tcp_to_target": reach,
            "target_to_goal": to_goal,
            "target_height": height,
            "potential": -reach - to_goal,
            "collision": float(sim.arm_collision()),
        }

    def privileged_state(self, sim: MujocoBackend) -> np.ndarray:
        order = [self.target] + [i for i in range(len(self.cube_bodies)) if i != self.target]
        parts = [
            np.concatenate([sim.data.xpos[self.cube_bodies[i]], sim.data.xquat[self.cube_bodies[i]]]) for i in order
        ]
        return np.concatenate(parts)

    def expert(self) -> Expert:
        return PickExpert()


class PickExpert(Expert):
    """Above the target, descend, close, lift — a four-phase script on privileged state."""

    def __init__(self, hover: float = 0.08, grasp_offset: float = 0.0, close_steps: int = 3) -> None:
        self.hover, self.grasp_offset, self.close_steps = hover, grasp_offset, close_steps
        self.reset()

    def reset(self) -> None:
        self.phase = "approach"
        self.closed_for = 0

    def act(self, sim: MujocoBackend, task: Task) -> np.ndarray:
        assert isinstance(task, PickCube)
        body = task.cube_bodies[task.target]
        cube = sim.data.xpos[body].copy()
        w, x, y, z = sim.data.xquat[body]
        cube_yaw = float(np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z)))
        yaw = nearest_symmetric_yaw(cube_yaw, tcp_yaw(sim.controller.target_quat))
        tcp, _ = sim.tcp_pose()
        grasp = cube + np.array([0.0, 0.0, self.grasp_offset])
        if self.phase == "approach":
            above = grasp + np.array([0.0, 0.0, self.hover])
            if np.linalg.norm((tcp - above)[:2]) < 0.012 and abs(tcp[2] - above[2]) < 0.03:
                self.phase = "descend"
            else:
                return move_to(sim, above, yaw, -1.0)
        if self.phase == "descend":
            if np.linalg.norm(tcp - grasp) < 0.008:
                self.phase = "close"
            else:
                return move_to(sim, grasp, yaw, -1.0)
        if self.phase == "close":
            self.closed_for += 1
            if self.closed_for >= self.close_steps:
                self.phase = "lift"
            return move_to(sim, grasp, yaw, 1.0)
        lift = grasp + np.array([0.0, 0.0, task.config.lift_height + 0.04])
        return move_to(sim, lift, yaw, 1.0)
