"""What the four cube tasks share: coloured cubes, their layout per split, grasp state, goal strings."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from kgm3po.sim.backend import MujocoBackend
from kgm3po.sim.scene import TABLE_CENTRE, TABLE_HALF, SceneBuilder
from kgm3po.tasks.base import ObjectInfo, Task, TaskConfig
from kgm3po.tasks.layout import LayoutRegion
from kgm3po.tasks.palette import ALL_COLOURS, NOVEL_COLOURS, TRAIN_COLOURS


@dataclass
class CubeTaskConfig(TaskConfig):
    cube_half: float = 0.02
    """Half edge of every cube in the ``train`` split (m): 4 cm cubes."""
    novel_cube_half: float = 0.024
    """Half edge in the ``novel`` split (m): 4.8 cm cubes, never drawn in ``train``."""
    lift_height: float = 0.05
    """Height of the target's bottom above the table that counts as lifted (m)."""
    region_low: tuple[float, float] = (0.38, -0.15)
    """Lower corner of the placement region in ``train`` (m, robot base frame)."""
    region_high: tuple[float, float] = (0.60, 0.15)
    """Upper corner of that region."""
    novel_region_low: tuple[float, float] = (0.32, -0.22)
    """``novel``: objects anywhere in this larger region, the target outside the ``train`` region."""
    novel_region_high: tuple[float, float] = (0.64, 0.22)
    """Upper corner of the novel region."""
    cube_clearance: float = 0.035
    """Footprint radius of a cube for layout sampling (centres >= 2x this apart)."""

    @property
    def half(self) -> float:
        return self.novel_cube_half if self.split == "novel" else self.cube_half

    def region(self) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray] | None]:
        """(low, high, forbidden box for the target) of the split."""
        train = (np.array(self.region_low), np.array(self.region_high))
        if self.split == "novel":
            return np.array(self.novel_region_low), np.array(self.novel_region_high), train
        return train[0], train[1], None


def off_table(pos: np.ndarray) -> bool:
    """Below the table top or beyond its edges."""
    return bool(pos[2] < -0.02 or np.any(np.abs(pos[:2] - np.array(TABLE_CENTRE[:2])) > np.array(TABLE_HALF[:2])))


class CubeTask(Task):
    """Base of pick-cube, pick-place, po-pick, po-pick-place: ``num_cubes`` cubes, one of them the target."""

    num_cubes: ClassVar[int] = 3
    config_cls = CubeTaskConfig
    config: CubeTaskConfig

    def build(self, builder: SceneBuilder) -> None:
        h = self.config.half
        self.cube_names = [f"cube_{i}" for i in range(self.num_cubes)]
        for i, name in enumerate(self.cube_names):
            builder.add_box(name, (h, h, h), (0.5, 0.5, 0.5, 1.0), pos=(0.5, 0.1 * i, h))
        self.build_extras(builder)

    def build_extras(self, builder: SceneBuilder) -> None:
        """Add the task's other objects (bin, wall, cover)."""

    def bind(self, sim: MujocoBackend) -> None:
        super().bind(sim)
        self.cube_bodies = [sim.model.body(n).id for n in self.cube_names]
        self.cube_geom_masks = [sim.geoms_of(n) for n in self.cube_names]
        self.target = 0
        self.colours = ["red"] * self.num_cubes

    def recoloured_geoms(self, sim: MujocoBackend) -> list[int]:
        return [sim.model.geom(n).id for n in self.cube_names]

    def palette(self) -> dict[str, tuple[float, float, float, float]]:
        return NOVEL_COLOURS if self.config.split == "novel" else TRAIN_COLOURS

    @classmethod
    def goal_strings(cls) -> list[str]:
        return [t.format(colour=c) for t in cls.goal_templates for c in ALL_COLOURS]

    # ---------------------------------------------------------------- reset
    def place_cubes(
        self,
        sim: MujocoBackend,
        rng: np.random.Generator,
        xy_target: np.ndarray,
        xy_others: np.ndarray,
        target_yaw: float = np.pi / 4,
    ) -> None:
        """Colours, target choice and poses; the target goes to ``xy_target`` (yaw within +-``target_yaw``),
        the others to ``xy_others``."""
        names = list(self.palette())
        self.colours = [names[i] for i in rng.choice(len(names), size=self.num_cubes, replace=False)]
        self.target = int(rng.integers(self.num_cubes))
        others = iter(xy_others)
        yaws = rng.uniform(-np.pi / 4, np.pi / 4, size=self.num_cubes)
        yaws[self.target] *= target_yaw / (np.pi / 4)
        for i, body in enumerate(self.cube_bodies):
            xy = xy_target if i == self.target else next(others)
            self.set_free_pose(sim, body, np.array([xy[0], xy[1], self.config.half]), yaws[i])
            self.set_rgba(sim, self.cube_names[i], self.palette()[self.colours[i]])
        template = self.goal_templates[int(rng.integers(len(self.goal_templates)))]
        self.goal = template.format(colour=self.colours[self.target])
        self.goal_target = f"{self.colours[self.target]} cube"

    def scene_objects(self, sim: MujocoBackend) -> dict[str, ObjectInfo]:
        cube = frozenset({"graspable", "movable"})
        labels = {n: ObjectInfo(f"{c} cube", cube) for n, c in zip(self.cube_names, self.colours, strict=True)}
        info = self.object_info()
        return {n: labels.get(n) or info[n] for n in sim.scene.instances if n != "robot"}

    def cube_region(self, extra_radii: list[float], name: str = "cubes") -> LayoutRegion:
        """Target first, then the other cubes, then objects of ``extra_radii``, in the split's region."""
        low, high, forbid = self.config.region()
        r = self.config.cube_clearance
        return LayoutRegion.of(name, [r] * self.num_cubes + extra_radii, low, high, forbid)

    # ---------------------------------------------------------------- state
    @property
    def target_body(self) -> int:
        return self.cube_bodies[self.target]

    def target_pos(self, sim: MujocoBackend) -> np.ndarray:
        return sim.data.xpos[self.target_body].copy()

    def cube_quantities(self, sim: MujocoBackend) -> dict[str, float]:
        """Reach distance, target height above the table, grasp, and failure (a cube off the table)."""
        tcp, _ = sim.tcp_pose()
        target = sim.data.xpos[self.target_body]
        return {
            "tcp_to_target": float(np.linalg.norm(tcp - target)),
            "target_height": float(target[2] - self.config.half),
            "grasped": float(sim.grasping(self.cube_geom_masks[self.target])),
            "failure": float(any(off_table(sim.data.xpos[b]) for b in self.cube_bodies)),
            "collision": float(sim.arm_collision()),
        }

    def privileged_state(self, sim: MujocoBackend) -> np.ndarray:
        order = [self.target] + [i for i in range(self.num_cubes) if i != self.target]
        parts = [
            np.concatenate([sim.data.xpos[self.cube_bodies[i]], sim.data.xquat[self.cube_bodies[i]]]) for i in order
        ]
        return np.concatenate([*parts, self.extra_state(sim)])

    def extra_state(self, sim: MujocoBackend) -> np.ndarray:
        """Poses of the task's other objects (bin, wall, cover) for the state observation."""
        return np.zeros(0)
