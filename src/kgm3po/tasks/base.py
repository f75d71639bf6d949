"""The task interface: scene contents, randomisation, evaluation, reward terms and a scripted expert.

A task adds its objects to a ``SceneBuilder``; at every reset it randomises them and draws a language
goal; ``evaluate()`` returns success plus every quantity the reward and the expert read. Tasks never
touch the env or the observation: they see the simulation through ``MujocoBackend`` only.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import mujoco
import numpy as np

from kgm3po.settings import unknown
from kgm3po.sim.backend import MujocoBackend
from kgm3po.sim.geometry import yaw_quat
from kgm3po.sim.scene import DOWN_QUAT, SceneBuilder
from kgm3po.tasks.events import EventTerm, preset_terms
from kgm3po.tasks.layout import LayoutRegion
from kgm3po.tasks.rewards import RewardTerm
from kgm3po.tasks.skills import Skill
from kgm3po.tasks.stages import Stage

SPLITS = ("train", "novel")


def check_split(split: str) -> str:
    """``split`` when it names a split; else ``ValueError`` listing them (the one split check)."""
    if split not in SPLITS:
        raise unknown("split", split, SPLITS)
    return split


AFFORDANCES = ("graspable", "openable", "movable", "container")
"""Affordance flags a scene object can carry (scene-graph node features)."""


@dataclass(frozen=True)
class ObjectInfo:
    """What a task says about one scene instance: its semantic label and affordances."""

    label: str
    """Natural-language label, e.g. ``red cube`` (what the graph embeds and goal queries match)."""
    affordances: frozenset[str] = frozenset()
    """Subset of ``AFFORDANCES``."""


TASKS: dict[str, type[Task]] = {}
"""Every task class by id, filled as each task module is imported (``Task.__init_subclass__``), in the order of
their ``task_index``: see ``kgm3po.tasks.TASKS``."""


@dataclass
class TaskConfig:
    """Per-task settings; tasks subclass it with their own fields."""

    split: str = "train"
    """``train`` or ``novel`` (held-out colours, sizes and layouts)."""
    reward_terms: list[RewardTerm] | None = None
    """Override the task's default reward terms (None: the task's defaults)."""

    def __post_init__(self) -> None:
        check_split(self.split)


class Expert(ABC):
    """A scripted policy with privileged state; ``act`` returns a 7-d action in [-1, 1]."""

    def reset(self) -> None:  # noqa: B027 - optional hook
        """Forget per-episode state."""

    @abstractmethod
    def act(self, sim: MujocoBackend, task: Task) -> np.ndarray: ...


class ScriptedExpert(Expert):
    """Runs a chain of skills built fresh each episode (``plan(sim)`` is called at the first step)."""

    def __init__(self, plan: Callable[[MujocoBackend], list[Skill]]) -> None:
        self.plan = plan
        self.reset()

    def reset(self) -> None:
        self.skills: list[Skill] | None = None
        self.index = 0
        self.last = np.zeros(7)

    @property
    def phase(self) -> str:
        if self.skills is None:
            return "not started"
        return type(self.skills[self.index]).__name__ if self.index < len(self.skills) else "done"

    def act(self, sim: MujocoBackend, task: Task) -> np.ndarray:
        if self.skills is None:
            self.skills = self.plan(sim)
            self.skills[0].start(sim)
        while self.index < len(self.skills):
            action = self.skills[self.index].act(sim)
            if action is not None:
                self.last = action
                return action
            self.index += 1
            if self.index < len(self.skills):
                self.skills[self.index].start(sim)
        hold = np.zeros(7)
        hold[6] = self.last[6]
        return hold


class Task(ABC):
    """Base class of the tasks (see each subclass's docstring for Task / Randomisation / Success)."""

    task_id: ClassVar[str]
    """CLI / registry name, e.g. ``pick-cube``; a class that sets it registers itself in ``TASKS``."""
    task_index: ClassVar[int]
    """Position in the ``task_id`` one-hot (fixed per task: trained agents depend on it)."""
    revision: ClassVar[int] = 1
    """Raised whenever the task's reward, success or stage tests change meaning; every run records the
    revisions it trained on, and a run of an older one is no longer a cell of the grid (``train.revisions``)."""
    objects: ClassVar[dict[str, ObjectInfo]] = {"table": ObjectInfo("table")}
    """Labels and affordances of the instances this task class adds, by instance name; a subclass's entries
    join those of its bases (``object_info``)."""
    env_name: ClassVar[str]
    """CamelCase name used in env ids, e.g. ``PickCube``."""
    horizon: ClassVar[int]
    partially_observable: ClassVar[bool] = False
    changes_after_scan: ClassVar[bool] = False
    """True when ``after_scan`` changes the scene between the reset's scan views and the first observation."""
    goal_templates: ClassVar[tuple[str, ...]]
    stages: ClassVar[tuple[Stage, ...]]
    """The task's milestones in order, tested on ``evaluate()``'s quantities; the last is success
    (``kgm3po.tasks.stages``)."""
    config_cls: ClassVar[type[TaskConfig]] = TaskConfig
    home_tcp_pos: ClassVar[tuple[float, float, float]] = (0.45, 0.0, 0.22)
    home_tcp_quat: ClassVar[np.ndarray] = DOWN_QUAT

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "task_id" in cls.__dict__:
            if cls.task_id in TASKS and TASKS[cls.task_id] is not cls:
                raise ValueError(
                    f"task id {cls.task_id!r} is registered twice ({TASKS[cls.task_id].__name__}, {cls.__name__})"
                )
            taken = {t.task_index: t.task_id for t in TASKS.values() if t is not cls}
            if cls.task_index in taken:
                raise ValueError(
                    f"task {cls.task_id!r}: task_index {cls.task_index} is taken by {taken[cls.task_index]!r}"
                )
            TASKS[cls.task_id] = cls

    @classmethod
    def object_info(cls) -> dict[str, ObjectInfo]:
        """``objects`` of this class and all its bases (the subclass's entry wins)."""
        out: dict[str, ObjectInfo] = {}
        for klass in reversed(cls.__mro__):
            out.update(getattr(klass, "__dict__", {}).get("objects", {}))
        return out

    def __init__(self, config: TaskConfig | None = None) -> None:
        self.config = config or self.config_cls()
        self.goal = ""
        self.goal_target = ""
        """Label of the object the goal is about (set by ``reset``), e.g. ``red cube``; graph queries use it."""

    # ---------------------------------------------------------------- construction
    @abstractmethod
    def build(self, builder: SceneBuilder) -> None:
        """Add this task's objects to the scene."""

    def bind(self, sim: MujocoBackend) -> None:
        """Called once the scene is compiled; cache ids here (tasks get ``sim`` in every call, never keep it).
        Subclasses call ``super().bind(sim)``: it checks that every layout region can hold its objects."""
        for region in self.layout_regions():
            region.check(self.task_id)

    def layout_regions(self) -> list[LayoutRegion]:
        """The regions ``reset`` lays objects out in, at their tightest (checked once, when the env is built)."""
        return []

    @abstractmethod
    def default_reward_terms(self) -> list[RewardTerm]: ...

    def reward_terms(self) -> list[RewardTerm]:
        return self.config.reward_terms or self.default_reward_terms()

    # ---------------------------------------------------------------- episode
    @abstractmethod
    def reset(self, sim: MujocoBackend, rng: np.random.Generator) -> None:
        """Randomise the scene (the robot is already at home) and set ``self.goal``."""

    def after_scan(self, sim: MujocoBackend) -> None:  # noqa: B027 - optional hook
        """Change the scene after the scene graph's scan views and before the first observation (a task with
        ``changes_after_scan``; shell-pick lowers its covers here)."""

    @abstractmethod
    def evaluate(self, sim: MujocoBackend) -> dict[str, float]:
        """``success``, ``failure``, ``potential``, ``collision`` and the quantities they are made of."""

    @abstractmethod
    def privileged_state(self, sim: MujocoBackend) -> np.ndarray:
        """Flat float vector of the task-relevant true state (target first)."""

    @abstractmethod
    def expert(self) -> Expert: ...

    def randomised_bodies(self, sim: MujocoBackend) -> list[int]:
        """Bodies domain randomisation acts on (mass, friction, colour): every registered task object."""
        return list(sim.scene.object_bodies.values())

    def free_bodies(self, sim: MujocoBackend) -> list[int]:
        """The randomised bodies that move freely (pushes act on these)."""
        m = sim.model
        return [
            b
            for b in self.randomised_bodies(sim)
            if m.body_jntnum[b] and m.jnt_type[m.body_jntadr[b]] == mujoco.mjtJoint.mjJNT_FREE
        ]

    def scene_objects(self, sim: MujocoBackend) -> dict[str, ObjectInfo]:
        """Label and affordances of every scene instance except the robot (labels may change per episode)."""
        info = self.object_info()
        return {name: info[name] for name in sim.scene.instances if name != "robot"}

    def recoloured_geoms(self, sim: MujocoBackend) -> list[int]:
        """Geoms whose colour ``reset`` sets every episode."""
        return []

    def event_terms(self, preset: str) -> list[EventTerm]:
        """The domain-randomisation terms of a preset for this task (override to change them)."""
        return preset_terms(preset)

    @classmethod
    @abstractmethod
    def goal_strings(cls) -> list[str]:
        """Every goal string this task can draw (the goal-embedding table is built from these)."""

    # ---------------------------------------------------------------- helpers for subclasses
    @staticmethod
    def set_free_pose(sim: MujocoBackend, body: int, pos: np.ndarray, yaw: float) -> None:
        """Place a free body at ``pos`` with heading ``yaw`` (zero velocity)."""
        model = sim.model
        joint = model.body_jntadr[body]
        qadr, dadr = model.jnt_qposadr[joint], model.jnt_dofadr[joint]
        sim.data.qpos[qadr : qadr + 3] = pos
        sim.data.qpos[qadr + 3 : qadr + 7] = yaw_quat(yaw)
        sim.data.qvel[dadr : dadr + 6] = 0.0

    @staticmethod
    def set_rgba(sim: MujocoBackend, geom_name: str, rgba: tuple[float, ...]) -> None:
        sim.model.geom_rgba[mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, geom_name)] = rgba
