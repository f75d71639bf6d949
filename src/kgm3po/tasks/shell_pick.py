"""shell-pick: three identical covers, three cubes; pick up the one of the named colour.

Task:
    Three cubes of different colours stand on the table, each under one of three identical cone-shaped
    covers; the goal names one colour. Lift the right cover off (or push it aside), then grasp that cube and
    lift it. The scan views of the reset are taken before the covers come down, so the scene graph knows
    which cover hides which cube; no wrist view can tell the covers apart until one is moved. Partially
    observable in the strong sense: what locates the target is in memory only.
Randomisation:
    The three covered cubes and a free spot (where a lifted cover is set down) laid out uniformly in the
    split's region with clearances; cube colours, which cube is the target (so which cover hides it), cover
    and cube yaws, the goal template. ``novel``: held-out colours, 4.8 cm cubes, the target outside the
    ``train`` region.
Success:
    The target is held by both fingers with its bottom at least ``lift_height`` (5 cm) above the table.
    Failure: a cube or a cover leaves the table. Horizon 40: time for one cover and the pick (the scripted
    expert's median is about 31 steps), not for a second cover before it (at least 42).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import mujoco
import numpy as np

from kgm3po.sim.backend import MujocoBackend
from kgm3po.sim.scene import SceneBuilder
from kgm3po.tasks.base import Expert, ObjectInfo, ScriptedExpert
from kgm3po.tasks.cubes import CubeTask, CubeTaskConfig, off_table
from kgm3po.tasks.layout import LayoutRegion
from kgm3po.tasks.objects import CoverSpec, add_cover
from kgm3po.tasks.rewards import RewardTerm, default_terms
from kgm3po.tasks.skills import CLOSED, OPEN, Hold, MoveTo, Offset, body_yaw, grasp
from kgm3po.tasks.stages import PICK, UNCOVER, after

COVERS = 3
PARKED_Z = -0.3
"""Where the covers wait during the reset's scan: under the table top, out of every scan view."""


@dataclass
class ShellPickConfig(CubeTaskConfig):
    clear_margin: float = 0.01
    """The target's cover counts as moved once its rim stands this far (xy, m) outside the target cube's
    footprint (``CoverSpec.clearance``), wherever the cube now is: pushing the cover along with the cube
    inside it clears nothing."""


class ShellPick(CubeTask):
    __doc__ = __doc__
    task_id = "shell-pick"
    task_index = 5
    revision = 2  # 2: the cover is cleared when off the cube, not when moved from its start
    objects: ClassVar[dict[str, ObjectInfo]] = {
        f"cover_{i}": ObjectInfo("cone cover", frozenset({"graspable", "movable", "container"})) for i in range(COVERS)
    }
    env_name = "ShellPick"
    horizon = 40
    partially_observable = True
    changes_after_scan = True
    num_cubes = COVERS
    stages = (*UNCOVER, *after("cleared", PICK))
    config_cls = ShellPickConfig
    config: ShellPickConfig
    goal_templates = (
        "pick up the {colour} cube under a cover",
        "find the {colour} cube under the cones and lift it",
        "lift the {colour} cube hidden under a cover",
    )

    def build_extras(self, builder: SceneBuilder) -> None:
        h = self.config.half
        # light covers with rubber knobs, so that a cover carried across the table stays in the grip
        self.cover_spec = CoverSpec(
            bottom_radius=h * np.sqrt(2) + 0.025, height=2 * h + 0.04, piece_mass=0.006, knob_friction=2.0
        )
        for i in range(COVERS):
            add_cover(builder, f"cover_{i}", self.cover_spec)

    def bind(self, sim: MujocoBackend) -> None:
        super().bind(sim)
        self.cover_bodies = [sim.model.body(f"cover_{i}").id for i in range(COVERS)]
        self.cover_masks = [sim.geoms_of(f"cover_{i}") for i in range(COVERS)]
        self.cover_starts = np.zeros((COVERS, 3))
        self.cover_yaws = np.zeros(COVERS)
        self.free_spot = np.zeros(2)
        self.cleared = False

    def default_reward_terms(self) -> list[RewardTerm]:
        return default_terms({"cover_grasped": 0.5, "cleared": 1.0, "grasped": 1.0, "lifted": 1.0})

    def layout_regions(self) -> list[LayoutRegion]:
        cover_r = self.cover_spec.bottom_radius + 0.01
        low, high, forbid = self.config.region()
        # wider than the cube tasks' region sideways and away from the robot, not towards it: covers close to
        # the base were tipped over more often when the UR5e took them
        pad_low, pad_high = np.array([-0.04, 0.06]), np.array([0.08, 0.06])
        radii = [cover_r] * COVERS + [cover_r + 0.03]  # the covered cubes (target first), the free spot
        return [LayoutRegion.of("covered cubes, free spot", radii, low - pad_low, high + pad_high, forbid)]

    # ---------------------------------------------------------------- reset
    def reset(self, sim: MujocoBackend, rng: np.random.Generator) -> None:
        (region,) = self.layout_regions()
        xy = region.sample(rng)
        self.place_cubes(sim, rng, xy[0], xy[1:COVERS])
        self.free_spot = xy[COVERS]
        self.cover_yaws = rng.uniform(-np.pi, np.pi, size=COVERS)
        others = iter(xy[1:COVERS])
        for i, body in enumerate(self.cover_bodies):  # cover i hides cube i, so the target's cover is random
            cube = xy[0] if i == self.target else next(others)
            self.cover_starts[i] = [cube[0], cube[1], 0.0]
            self.set_free_pose(sim, body, np.array([cube[0], cube[1], PARKED_Z]), self.cover_yaws[i])
        self.cleared = False

    def after_scan(self, sim: MujocoBackend) -> None:
        """Lower each cover onto its cube."""
        for i, body in enumerate(self.cover_bodies):
            self.set_free_pose(sim, body, self.cover_starts[i], self.cover_yaws[i])
        mujoco.mj_forward(sim.model, sim.data)

    # ---------------------------------------------------------------- state
    def knob_point(self, sim: MujocoBackend, cover: int) -> np.ndarray:
        """Where the TCP takes a cover: 2 mm below the knob's top (lower, the fingers met the cap's rim and the
        cover slipped out when carried)."""
        return sim.data.xpos[self.cover_bodies[cover]] + np.array([0.0, 0.0, self.cover_spec.height + 0.028])

    def evaluate(self, sim: MujocoBackend) -> dict[str, float]:
        q = self.cube_quantities(sim)
        cover = sim.data.xpos[self.cover_bodies[self.target]]
        cube = sim.data.xpos[self.cube_bodies[self.target]]
        clearance = self.cover_spec.clearance(cover, cube, self.config.half)
        self.cleared = self.cleared or clearance >= self.config.clear_margin
        lift = self.config.lift_height
        grasped = bool(q["grasped"])
        to_goal = max(0.0, lift - q["target_height"]) if grasped else lift
        tcp, _ = sim.tcp_pose()
        q.update(
            tcp_to_cover=float(np.linalg.norm(tcp - self.knob_point(sim, self.target))),
            cover_clearance=clearance,
            cover_grasped=float(sim.grasping(self.cover_masks[self.target])),
            cleared=float(self.cleared),
            lifted=float(grasped and q["target_height"] >= 0.4 * lift),
            target_to_goal=to_goal,
            success=float(grasped and q["target_height"] >= lift),
        )
        q["failure"] = float(q["failure"] or any(off_table(sim.data.xpos[b]) for b in self.cover_bodies))
        if self.cleared:
            q["potential"] = -q["tcp_to_target"] - to_goal
        else:  # below every cleared value, so moving the right cover raises the potential
            q["potential"] = -1.0 - q["tcp_to_cover"] - max(0.0, self.config.clear_margin - clearance)
        return q

    def extra_state(self, sim: MujocoBackend) -> np.ndarray:
        return np.concatenate([np.r_[sim.data.xpos[b], sim.data.xquat[b]] for b in self.cover_bodies])

    # ---------------------------------------------------------------- experts
    def uncover_then_pick(self, choose_cover: Callable[[], int], pick_any: bool = True) -> Expert:
        """Lift the cover ``choose_cover()`` names (asked at the episode's first step) off and set it on the
        free spot, then pick the cube it hid when that cube is the target or ``pick_any``; else hold still."""

        def plan(sim: MujocoBackend):
            cover = choose_cover()
            spec = self.cover_spec
            knob_yaw = body_yaw(self.cover_bodies[cover])
            set_down = lambda s: np.array([*self.free_spot, spec.height + 0.035])  # noqa: E731 - dropped from 2 cm
            steps = [
                *grasp(lambda s: self.knob_point(s, cover), knob_yaw, hover=0.05),
                Offset(lambda s: np.array([0.0, 0.0, 0.10]), knob_yaw, CLOSED),
                # carried high enough that the cover's rim clears the other covers' knobs
                MoveTo(set_down, knob_yaw, CLOSED, tol=0.02, travel_z=2 * spec.height + 0.06, max_steps=14),
                Hold(set_down, knob_yaw, OPEN, steps=2),
                Offset(lambda s: np.array([0.0, 0.0, 0.04]), knob_yaw, OPEN),
            ]
            if pick_any or cover == self.target:
                body = self.cube_bodies[cover]
                yaw = body_yaw(body)
                steps += [
                    *grasp(lambda s: s.data.xpos[body].copy(), yaw, hover=0.05, travel_z=spec.height + 0.06),
                    Offset(lambda s: np.array([0.0, 0.0, self.config.lift_height + 0.04]), yaw, CLOSED),
                ]
            return steps

        return ScriptedExpert(plan)

    def expert(self) -> Expert:
        """The scripted expert knows which cover hides the target: it lifts that one and picks the cube."""
        return self.uncover_then_pick(lambda: self.target)
