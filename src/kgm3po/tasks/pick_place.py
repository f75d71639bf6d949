"""pick-place: put the named cube into the square bin.

Task:
    A target cube, one distractor cube and an open-top square bin (the "square peg" receptacle, 12 cm
    inside, 5 cm rim) stand on the table; the goal names the cube's colour. Place the cube in the bin.
Randomisation:
    Cube and bin positions uniform in the split's region (as pick-cube; the bin's footprint kept clear of
    the cubes), cube yaws, colours, target choice, goal template. ``novel``: held-out colours, 4.8 cm
    cubes, target outside the ``train`` region.
Success:
    The target's centre is inside the bin footprint, its bottom below rim + 1 cm, and the gripper has let
    go of it. Failure: a cube leaves the table. Horizon 24.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from kgm3po.sim.backend import MujocoBackend
from kgm3po.sim.scene import SceneBuilder
from kgm3po.tasks.base import Expert, ObjectInfo, ScriptedExpert
from kgm3po.tasks.cubes import CubeTask, CubeTaskConfig
from kgm3po.tasks.layout import LayoutRegion
from kgm3po.tasks.objects import BinSpec, add_bin, set_fixture_pose
from kgm3po.tasks.rewards import RewardTerm, default_terms
from kgm3po.tasks.skills import CLOSED, Offset, body_yaw, grasp, place
from kgm3po.tasks.stages import PLACE


@dataclass
class PickPlaceConfig(CubeTaskConfig):
    rim_tolerance: float = 0.01
    """The target's bottom must be below rim + this (m)."""
    carry_height: float = 0.06
    """Expert: carry the cube this far above the rim (m)."""


class BinMixin:
    """The bin and its success test, shared with po-pick-place."""

    objects: ClassVar[dict[str, ObjectInfo]] = {"bin": ObjectInfo("bin", frozenset({"container"}))}

    bin_spec = BinSpec()

    def add_bin(self, builder: SceneBuilder) -> None:
        add_bin(builder, "bin", self.bin_spec)

    def bind_bin(self, sim: MujocoBackend) -> None:
        self.bin_body = sim.model.body("bin").id

    def place_bin(self, sim: MujocoBackend, xy: np.ndarray) -> None:
        set_fixture_pose(sim, self.bin_body, np.array([xy[0], xy[1], 0.0]))

    def bin_centre(self, sim: MujocoBackend) -> np.ndarray:
        return sim.data.mocap_pos[sim.model.body_mocapid[self.bin_body]].copy()

    def drop_point(self, sim: MujocoBackend, cube_half: float, above: float = 0.02) -> np.ndarray:
        """Where the TCP releases the cube: over the bin centre, the cube's bottom ``above`` over the rim."""
        return self.bin_centre(sim) + np.array([0.0, 0.0, self.bin_spec.wall_height + cube_half + above])

    def place_quantities(self, sim: MujocoBackend, q: dict[str, float]) -> dict[str, float]:
        """Add the place stage to a cube task's quantities ``q``: ``above_bin`` (the target's centre over the
        footprint, held or not), ``over_bin`` (held above the footprint),
        ``in_bin`` (inside, below rim + tolerance, released), ``release_ready`` (= ``over_bin``: where the
        ``release`` reward term pays for opening), ``target_to_bin`` and its staged potential
        ``place_potential`` (reach the cube, then bring it to the drop point)."""
        half, grasped = self.config.half, bool(q["grasped"])
        pos = self.target_pos(sim)
        drop = self.drop_point(sim, half)
        over = bool(np.all(np.abs(pos[:2] - drop[:2]) <= self.bin_spec.inner_half))
        low = pos[2] - half <= self.bin_spec.wall_height + self.config.rim_tolerance
        q["above_bin"] = float(over)
        q["over_bin"] = float(over and grasped)
        q["in_bin"] = float(over and low and not grasped)
        q["release_ready"] = q["over_bin"]
        q["target_to_bin"] = float(np.linalg.norm(pos - drop))
        q["place_potential"] = -q["tcp_to_target"] - (q["target_to_bin"] if grasped or q["in_bin"] else 0.4)
        return q


class PickPlace(BinMixin, CubeTask):
    __doc__ = __doc__
    task_id = "pick-place"
    task_index = 1
    env_name = "PickPlace"
    horizon = 24
    num_cubes = 2
    stages = PLACE
    goal_templates = (
        "put the {colour} cube in the bin",
        "place the {colour} cube into the square bin",
        "drop the {colour} cube in the box",
    )
    config_cls = PickPlaceConfig
    config: PickPlaceConfig

    def build_extras(self, builder: SceneBuilder) -> None:
        self.add_bin(builder)

    def bind(self, sim: MujocoBackend) -> None:
        super().bind(sim)
        self.bind_bin(sim)

    def default_reward_terms(self) -> list[RewardTerm]:
        return default_terms({"grasped": 1.0, "over_bin": 1.0})

    def layout_regions(self) -> list[LayoutRegion]:
        return [self.cube_region([self.bin_spec.radius + 0.01], "cubes and bin")]

    def reset(self, sim: MujocoBackend, rng: np.random.Generator) -> None:
        (region,) = self.layout_regions()
        xy = region.sample(rng)
        self.place_cubes(sim, rng, xy[0], xy[1:-1])
        self.place_bin(sim, xy[-1])

    def evaluate(self, sim: MujocoBackend) -> dict[str, float]:
        q = self.place_quantities(sim, self.cube_quantities(sim))
        q["potential"] = q["place_potential"]
        q["success"] = q["in_bin"]
        return q

    def extra_state(self, sim: MujocoBackend) -> np.ndarray:
        return self.bin_centre(sim)

    def expert(self) -> Expert:
        def plan(sim: MujocoBackend):
            yaw = body_yaw(self.target_body)
            travel = self.bin_spec.wall_height + self.config.half * 2 + self.config.carry_height
            drop = lambda s: self.drop_point(s, self.config.half)  # noqa: E731
            up = Offset(lambda s: np.array([0.0, 0.0, 0.06]), yaw, CLOSED)
            return [*grasp(self.target_pos, yaw), up, *place(drop, yaw, travel_z=travel)]

        return ScriptedExpert(plan)
