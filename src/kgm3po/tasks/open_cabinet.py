"""open-cabinet: pull the cabinet's drawer open by its bar handle.

Task:
    A cabinet (24 x 30 x 16 cm) faces the robot; its drawer slides 16 cm on a prismatic joint and has a
    vertical bar handle. Grasp the handle and pull the drawer open.
Randomisation:
    Cabinet x in [0.60, 0.68] m, y in [-0.10, 0.10] m, yaw in [-0.3, 0.3] rad; drawer starts closed; the
    goal template. Domain randomisation: the default terms without pushes, plus the drawer slide's damping
    and friction loss x U[0.7, 1.3]. ``novel``: yaw in +-[0.3, 0.45] rad and x in [0.56, 0.60] m (never
    drawn in ``train``).
Success:
    The drawer is open at least ``open_fraction`` (75 %) of its range. Failure: none (the cabinet is
    fixed). Horizon 24. The arm touching the cabinet body counts as a collision.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from kgm3po.sim.backend import MujocoBackend
from kgm3po.sim.scene import SceneBuilder
from kgm3po.tasks.base import Expert, ObjectInfo, ScriptedExpert, Task, TaskConfig
from kgm3po.tasks.events import EventTerm, joint_damping, preset_terms
from kgm3po.tasks.objects import CabinetSpec, add_cabinet, set_fixture_pose
from kgm3po.tasks.rewards import RewardTerm, default_terms
from kgm3po.tasks.skills import CLOSED, Offset, body_yaw, grasp
from kgm3po.tasks.stages import Stage, flag, near


@dataclass
class OpenCabinetConfig(TaskConfig):
    open_fraction: float = 0.75
    """Fraction of the drawer's range that counts as open."""
    x_range: tuple[float, float] = (0.60, 0.68)
    """Cabinet centre x (m, robot base frame), ``train``."""
    y_range: tuple[float, float] = (-0.10, 0.10)
    """Cabinet centre y (m), both splits."""
    yaw_range: tuple[float, float] = (-0.3, 0.3)
    """Cabinet yaw (rad), ``train``."""
    novel_x_range: tuple[float, float] = (0.56, 0.60)
    """Cabinet centre x (m), ``novel``."""
    novel_yaw_abs: tuple[float, float] = (0.3, 0.45)
    """|yaw| (rad), ``novel``; the sign is drawn."""


class OpenCabinet(Task):
    __doc__ = __doc__
    task_id = "open-cabinet"
    task_index = 2
    objects: ClassVar[dict[str, ObjectInfo]] = {
        "cabinet": ObjectInfo("cabinet", frozenset({"container"})),
        "drawer": ObjectInfo("drawer", frozenset({"openable", "movable", "container"})),
        "handle": ObjectInfo("drawer handle", frozenset({"graspable", "movable"})),
    }
    env_name = "OpenCabinet"
    horizon = 24
    stages = (
        Stage("reach", near("tcp_to_handle")),
        Stage("grasp", flag("grasped")),
        Stage("moving", lambda q: q["open_progress"] >= 0.1),
        Stage("open", flag("success")),
    )
    goal_templates = ("open the drawer", "pull the cabinet drawer open", "open the {colour} cabinet's drawer")
    config_cls = OpenCabinetConfig
    config: OpenCabinetConfig
    spec = CabinetSpec()
    colours = ("wooden",)

    def build(self, builder: SceneBuilder) -> None:
        add_cabinet(builder, self.spec)

    def bind(self, sim: MujocoBackend) -> None:
        super().bind(sim)
        m = sim.model
        self.cabinet_body = m.body("cabinet").id
        self.handle_body = m.body("handle").id
        self.handle_mask = sim.geoms_of("handle")
        joint = m.joint("drawer_slide")
        self.slide_qadr = joint.qposadr[0]
        self.travel = float(joint.range[1])
        self.yaw = 0.0

    @classmethod
    def goal_strings(cls) -> list[str]:
        return [t.format(colour=c) for t in cls.goal_templates for c in cls.colours]

    def default_reward_terms(self) -> list[RewardTerm]:
        return default_terms({"grasped": 1.0, "open_progress": 2.0})

    def reset(self, sim: MujocoBackend, rng: np.random.Generator) -> None:
        cfg = self.config
        if cfg.split == "novel":
            x = rng.uniform(*cfg.novel_x_range)
            self.yaw = rng.uniform(*cfg.novel_yaw_abs) * rng.choice([-1.0, 1.0])
        else:
            x = rng.uniform(*cfg.x_range)
            self.yaw = rng.uniform(*cfg.yaw_range)
        y = rng.uniform(*cfg.y_range)
        set_fixture_pose(sim, self.cabinet_body, np.array([x, y, self.spec.height / 2]), self.yaw)
        sim.data.qpos[self.slide_qadr] = 0.0
        self.goal = self.goal_templates[int(rng.integers(len(self.goal_templates)))].format(colour=self.colours[0])
        self.goal_target = "drawer"

    def grasp_point(self, sim: MujocoBackend) -> np.ndarray:
        """Upper part of the bar, where the expert's fingers close."""
        return sim.data.xpos[self.handle_body] + np.array([0.0, 0.0, self.spec.handle_half_length - 0.02])

    def evaluate(self, sim: MujocoBackend) -> dict[str, float]:
        tcp, _ = sim.tcp_pose()
        opening = float(sim.data.qpos[self.slide_qadr])
        frac = opening / self.travel
        reach = float(np.linalg.norm(tcp - self.grasp_point(sim)))
        goal = self.config.open_fraction * self.travel
        return {
            "success": float(frac >= self.config.open_fraction),
            "failure": 0.0,
            "grasped": float(sim.grasping(self.handle_mask)),
            "open_progress": frac,
            "drawer_opening": opening,
            "tcp_to_handle": reach,
            "potential": -reach - max(0.0, goal - opening),
            "collision": float(sim.arm_collision()),
        }

    def privileged_state(self, sim: MujocoBackend) -> np.ndarray:
        pos = sim.data.mocap_pos[sim.model.body_mocapid[self.cabinet_body]]
        return np.concatenate(
            [
                pos,
                [np.sin(self.yaw), np.cos(self.yaw)],
                sim.data.xpos[self.handle_body],
                [sim.data.qpos[self.slide_qadr]],
            ]
        )

    def event_terms(self, preset: str) -> list[EventTerm]:
        """The default set without pushes (nothing here is free), plus a stiffer or looser drawer slide."""
        terms = [t for t in preset_terms(preset) if t.name != "push"]
        if preset != "none":
            terms.append(EventTerm("drawer_slide", joint_damping, "reset", {"joints": ["drawer_slide"], "spread": 0.3}))
        return terms

    def expert(self) -> Expert:
        def plan(sim: MujocoBackend):
            # fingers close across the bar (along the cabinet's y); camera side towards the robot
            yaw = body_yaw(self.cabinet_body, period=np.pi, offset=np.pi)
            pull = np.array([-np.cos(self.yaw), -np.sin(self.yaw), 0.0]) * (self.travel + 0.02)
            return [
                *grasp(self.grasp_point, yaw, hover=0.06),
                Offset(lambda s: pull, yaw, CLOSED, max_steps=14, speed=0.3),
            ]

        return ScriptedExpert(plan)
