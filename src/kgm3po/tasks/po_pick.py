"""po-pick: pick-cube with the target hidden behind a wall (partially observable).

Task:
    As pick-cube, but an 18 cm wall stands across the table and the target lies behind it, out of the
    wrist camera's initial view; the distractors lie in front. Reach over the wall, grasp the named cube
    and lift it.
Randomisation:
    Wall x in [0.55, 0.58] m, lateral shift +-4 cm; target 10-13 cm behind the wall, y in [-0.14, 0.14],
    yaw within +-22.5 deg;
    distractors in front of it; colours, target choice and goal template as pick-cube. ``novel``: held-out
    colours and 4.8 cm cubes, the wall at x [0.52, 0.55] and the target further out in y (|y| 0.14-0.2).
Success:
    As pick-cube (target held, bottom >= 5 cm above the table). Failure: a cube leaves the table.
    Horizon 24. The target has zero pixels in the initial wrist image in >= 95 % of resets (a test).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from kgm3po.sim.backend import MujocoBackend
from kgm3po.sim.scene import SceneBuilder
from kgm3po.tasks.base import Expert, ObjectInfo, ScriptedExpert
from kgm3po.tasks.cubes import CubeTaskConfig
from kgm3po.tasks.layout import LayoutRegion
from kgm3po.tasks.objects import add_wall, set_fixture_pose
from kgm3po.tasks.pick_cube import PickCube
from kgm3po.tasks.skills import CLOSED, Offset, body_yaw, grasp


@dataclass
class POPickConfig(CubeTaskConfig):
    wall_half: tuple[float, float, float] = (0.01, 0.25, 0.09)
    """Wall half extents (m): 2 cm thick, 50 cm wide, 18 cm tall."""
    wall_x: tuple[float, float] = (0.55, 0.58)
    """Range of the wall's x (train)."""
    novel_wall_x: tuple[float, float] = (0.52, 0.55)
    """Range of the wall's x (novel)."""
    behind: tuple[float, float] = (0.10, 0.13)
    """Target distance behind the wall's centre plane (m)."""


class POPick(PickCube):
    __doc__ = __doc__
    task_id = "po-pick"
    task_index = 3
    objects: ClassVar[dict[str, ObjectInfo]] = {"wall": ObjectInfo("wall")}
    env_name = "POPick"
    horizon = 24
    partially_observable = True
    config_cls = POPickConfig
    config: POPickConfig
    goal_templates = (
        "pick up the {colour} cube behind the wall",
        "find and lift the {colour} cube",
        "lift the {colour} cube",
    )

    def build_extras(self, builder: SceneBuilder) -> None:
        add_wall(builder, "wall", self.config.wall_half)

    def bind(self, sim: MujocoBackend) -> None:
        super().bind(sim)
        self.wall_body = sim.model.body("wall").id

    def front_region(self, wall_x: float) -> LayoutRegion:
        """Where the distractors go: the split's region in front of a wall at ``wall_x``."""
        cfg = self.config
        low, high, _ = cfg.region()
        front_high = np.array([wall_x - cfg.wall_half[0] - cfg.cube_clearance - 0.01, high[1]])
        return LayoutRegion.of(
            "distractors in front of the wall", [cfg.cube_clearance] * (self.num_cubes - 1), low, front_high
        )

    def layout_regions(self) -> list[LayoutRegion]:
        wall_x = self.config.novel_wall_x if self.config.split == "novel" else self.config.wall_x
        return [self.front_region(min(wall_x))]

    def reset(self, sim: MujocoBackend, rng: np.random.Generator) -> None:
        cfg = self.config
        novel = cfg.split == "novel"
        wx = rng.uniform(*(cfg.novel_wall_x if novel else cfg.wall_x))
        wy = rng.uniform(-0.04, 0.04)
        set_fixture_pose(sim, self.wall_body, np.array([wx, wy, cfg.wall_half[2]]))
        ty = rng.uniform(0.14, 0.2) * rng.choice([-1.0, 1.0]) if novel else rng.uniform(-0.14, 0.14)
        target = np.array([wx + rng.uniform(*cfg.behind), ty])
        others = self.front_region(wx).sample(rng)
        # the target's yaw stays within +-22.5 deg so the hand, long across the fingers, clears the wall
        self.place_cubes(sim, rng, target, others, target_yaw=np.pi / 8)

    def extra_state(self, sim: MujocoBackend) -> np.ndarray:
        return sim.data.mocap_pos[sim.model.body_mocapid[self.wall_body]].copy()

    def expert(self) -> Expert:
        def plan(sim: MujocoBackend):
            yaw = body_yaw(self.target_body)
            travel = 2 * self.config.wall_half[2] + 0.06
            lift = Offset(lambda s: np.array([0.0, 0.0, self.config.lift_height + 0.04]), yaw, CLOSED)
            return [*grasp(self.target_pos, yaw, travel_z=travel), lift]

        return ScriptedExpert(plan)
