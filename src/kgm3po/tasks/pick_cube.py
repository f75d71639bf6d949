"""pick-cube: pick up the cube of the named colour among three.

Task:
    Three cubes lie on the table; the goal names one colour. Grasp that cube and lift it.
Randomisation:
    Cube xy uniform in x [0.38, 0.60] m, y [-0.15, 0.15] m (robot base frame), centres at least 7 cm
    apart; yaw uniform in [-pi/4, pi/4]; three distinct colours; which cube is the target; the goal
    template. ``novel`` split: cyan / pink / white cubes of 4.8 cm (``train``: six other colours, 4 cm),
    the target placed in x [0.32, 0.64], y [-0.22, 0.22] outside the ``train`` region.
Success:
    The target is held by both fingers with its bottom at least ``lift_height`` (5 cm) above the table.
    Failure: a cube leaves the table. Horizon 24 control steps (2.4 s).
"""

from __future__ import annotations

import numpy as np

from kgm3po.sim.backend import MujocoBackend
from kgm3po.tasks.base import Expert, ScriptedExpert
from kgm3po.tasks.cubes import CubeTask
from kgm3po.tasks.layout import LayoutRegion
from kgm3po.tasks.rewards import RewardTerm, default_terms
from kgm3po.tasks.skills import CLOSED, Offset, body_yaw, grasp
from kgm3po.tasks.stages import PICK


class PickCube(CubeTask):
    __doc__ = __doc__
    task_id = "pick-cube"
    task_index = 0
    env_name = "PickCube"
    horizon = 24
    stages = PICK
    goal_templates = ("pick up the {colour} cube", "lift the {colour} cube", "grasp the {colour} cube and raise it")

    def default_reward_terms(self) -> list[RewardTerm]:
        return default_terms({"grasped": 1.0, "lifted": 1.0})

    def layout_regions(self) -> list[LayoutRegion]:
        return [self.cube_region([])]

    def reset(self, sim: MujocoBackend, rng: np.random.Generator) -> None:
        xy = self.cube_region([]).sample(rng)
        self.place_cubes(sim, rng, xy[0], xy[1:])

    def evaluate(self, sim: MujocoBackend) -> dict[str, float]:
        q = self.cube_quantities(sim)
        lift = self.config.lift_height
        grasped = bool(q["grasped"])
        to_goal = max(0.0, lift - q["target_height"]) if grasped else lift
        q.update(
            success=float(grasped and q["target_height"] >= lift),
            lifted=float(grasped and q["target_height"] >= 0.4 * lift),
            target_to_goal=to_goal,
            potential=-q["tcp_to_target"] - to_goal,
        )
        return q

    def expert(self) -> Expert:
        def plan(sim: MujocoBackend):
            yaw = body_yaw(self.target_body)
            lift = Offset(lambda s: np.array([0.0, 0.0, self.config.lift_height + 0.04]), yaw, CLOSED)
            return [*grasp(self.target_pos, yaw), lift]

        return ScriptedExpert(plan)
