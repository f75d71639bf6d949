"""po-pick-place: lift a cone-shaped cover off the target, then put the target into the bin.

Task:
    The target cube sits under a hollow cone-shaped cover (an occluder with a knob on top); a distractor
    cube and the square bin stand nearby. Take the cover off and set it aside, then pick the named cube
    and place it in the bin (partially observable: the target is invisible until the cover is moved).
Randomisation:
    Target (with its cover), distractor, bin and the free spot for the cover laid out uniformly in the
    split's region with clearances; yaws, colours, target choice and goal template as pick-cube.
    ``novel``: held-out colours, 4.8 cm cubes, target outside the ``train`` region.
Success:
    The cover's rim has stood ``clear_margin`` (1 cm) outside the target's footprint (the cube where it
    then was, so pushing both together does not count), and then the pick-place condition holds (target in
    the bin footprint, below rim + 1 cm, released). Failure: a cube or the cover leaves the table. Horizon 48.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from kgm3po.sim.backend import MujocoBackend
from kgm3po.sim.scene import SceneBuilder
from kgm3po.tasks.base import Expert, ObjectInfo, ScriptedExpert
from kgm3po.tasks.cubes import CubeTask, off_table
from kgm3po.tasks.layout import LayoutRegion
from kgm3po.tasks.objects import CoverSpec, add_cover
from kgm3po.tasks.pick_place import BinMixin, PickPlaceConfig
from kgm3po.tasks.rewards import RewardTerm, default_terms
from kgm3po.tasks.skills import CLOSED, OPEN, Hold, MoveTo, Offset, body_yaw, grasp, place
from kgm3po.tasks.stages import PLACE, UNCOVER, after


@dataclass
class POPickPlaceConfig(PickPlaceConfig):
    clear_margin: float = 0.01
    """The cover counts as moved once its rim stands this far (xy, m) outside the target cube's footprint
    (``CoverSpec.clearance``), wherever the cube now is."""


class POPickPlace(BinMixin, CubeTask):
    __doc__ = __doc__
    task_id = "po-pick-place"
    task_index = 4
    revision = 2  # 2: the cover is cleared when off the cube, not when moved from its start
    objects: ClassVar[dict[str, ObjectInfo]] = {
        "cover": ObjectInfo("cone cover", frozenset({"graspable", "movable", "container"}))
    }
    env_name = "POPickPlace"
    horizon = 48
    partially_observable = True
    num_cubes = 2
    stages = (*UNCOVER, *after("cleared", PLACE))
    config_cls = POPickPlaceConfig
    config: POPickPlaceConfig
    goal_templates = (
        "put the {colour} cube under the cone in the bin",
        "uncover the {colour} cube and bin it",
        "find the {colour} cube and place it in the bin",
    )

    def build_extras(self, builder: SceneBuilder) -> None:
        self.add_bin(builder)
        h = self.config.half
        self.cover_spec = CoverSpec(bottom_radius=h * np.sqrt(2) + 0.025, height=2 * h + 0.04)
        add_cover(builder, "cover", self.cover_spec)

    def bind(self, sim: MujocoBackend) -> None:
        super().bind(sim)
        self.bind_bin(sim)
        self.cover_body = sim.model.body("cover").id
        self.cover_mask = sim.geoms_of("cover")
        self.cover_start = np.zeros(3)
        self.cover_spot = np.zeros(2)
        self.cleared = False

    def default_reward_terms(self) -> list[RewardTerm]:
        return default_terms({"cover_grasped": 0.5, "cleared": 1.0, "grasped": 1.0, "over_bin": 1.0})

    def layout_regions(self) -> list[LayoutRegion]:
        cover_r = self.cover_spec.bottom_radius + 0.01
        low, high, forbid = self.config.region()
        # target (under the cover), distractor, bin, free spot for the cover
        radii = [cover_r, self.config.cube_clearance, self.bin_spec.radius + 0.01, cover_r + 0.03]
        pad_low, pad_high = np.array([0.02, 0.05]), np.array([0.04, 0.05])
        return [
            LayoutRegion.of(
                "covered target, distractor, bin, cover spot", radii, low - pad_low, high + pad_high, forbid
            )
        ]

    def reset(self, sim: MujocoBackend, rng: np.random.Generator) -> None:
        (region,) = self.layout_regions()
        xy = region.sample(rng)
        self.place_cubes(sim, rng, xy[0], xy[1:2])
        self.place_bin(sim, xy[2])
        self.cover_start = np.array([xy[0][0], xy[0][1], 0.0])
        self.cover_spot = xy[3]
        self.set_free_pose(sim, self.cover_body, self.cover_start, rng.uniform(-np.pi, np.pi))
        self.cleared = False

    def knob_point(self, sim: MujocoBackend) -> np.ndarray:
        return sim.data.xpos[self.cover_body] + np.array([0.0, 0.0, self.cover_spec.height + 0.012])

    def evaluate(self, sim: MujocoBackend) -> dict[str, float]:
        q = self.cube_quantities(sim)
        cover = sim.data.xpos[self.cover_body]
        clearance = self.cover_spec.clearance(cover, sim.data.xpos[self.target_body], self.config.half)
        self.cleared = self.cleared or clearance >= self.config.clear_margin
        self.place_quantities(sim, q)
        tcp, _ = sim.tcp_pose()
        q["tcp_to_cover"] = float(np.linalg.norm(tcp - self.knob_point(sim)))
        q["cover_clearance"] = clearance
        q["cover_grasped"] = float(sim.grasping(self.cover_mask))
        q["cleared"] = float(self.cleared)
        q["failure"] = float(q["failure"] or off_table(cover))
        if self.cleared:
            q["potential"] = q["place_potential"]
        else:  # stage 0 is always below stage 1, so clearing the cover raises the potential
            q["potential"] = -1.0 - q["tcp_to_cover"] - max(0.0, self.config.clear_margin - clearance)
        q["success"] = float(self.cleared and q["in_bin"])
        return q

    def extra_state(self, sim: MujocoBackend) -> np.ndarray:
        return np.concatenate([self.bin_centre(sim), sim.data.xpos[self.cover_body], sim.data.xquat[self.cover_body]])

    def expert(self) -> Expert:
        def plan(sim: MujocoBackend):
            h, spec = self.config.half, self.cover_spec
            knob_yaw = body_yaw(self.cover_body)
            cube_yaw = body_yaw(self.target_body)
            travel = self.bin_spec.wall_height + 2 * h + self.config.carry_height
            set_down = lambda s: np.array([*self.cover_spot, spec.height + 0.02])  # noqa: E731
            drop = lambda s: self.drop_point(s, h)  # noqa: E731
            return [
                *grasp(self.knob_point, knob_yaw, hover=0.05),
                Offset(lambda s: np.array([0.0, 0.0, 0.06]), knob_yaw, CLOSED),
                MoveTo(set_down, knob_yaw, CLOSED, tol=0.02, travel_z=spec.height + 0.08),
                Hold(set_down, knob_yaw, OPEN, steps=2),
                Offset(lambda s: np.array([0.0, 0.0, 0.05]), knob_yaw, OPEN),
                *grasp(self.target_pos, cube_yaw, hover=0.05, travel_z=spec.height + 0.06),
                Offset(lambda s: np.array([0.0, 0.0, 0.06]), cube_yaw, CLOSED),
                *place(drop, cube_yaw, travel_z=travel),
            ]

        return ScriptedExpert(plan)
