"""The Gymnasium env: one task on one robot, with the Dict observation of docs/architecture.md §4."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from kgm3po.envs.extensions import World, observation_extension
from kgm3po.envs.language import EMBED_DIM, embed
from kgm3po.settings import unknown
from kgm3po.sim.backend import MujocoBackend
from kgm3po.sim.controller import ControllerConfig, set_home
from kgm3po.sim.rendering import RENDER_MODES
from kgm3po.sim.robots import check_robot
from kgm3po.sim.scene import SCAN_CAMERAS, WRIST_CAMERA, CameraConfig, SceneBuilder, SimConfig
from kgm3po.tasks import TASK_ORDER, TaskConfig, task_class
from kgm3po.tasks.curriculum import CurriculumManager, CurriculumTargets, CurriculumTerm, ExpertStarts, without_pinned
from kgm3po.tasks.curriculum import preset_terms as curriculum_presets
from kgm3po.tasks.events import EventManager, EventTerm
from kgm3po.tasks.rewards import RewardContext, RewardManager
from kgm3po.tasks.stages import stage_index, staged_potential

OBS_MODES = ("camera", "state", "camera+kg")
MAX_ARM_DOF = 7
PROPRIO_DIM = 2 * MAX_ARM_DOF + 3 + 4 + 1
"""Joint positions and velocities (zero-padded to 7), TCP position and quaternion, gripper opening."""


def check_choice(kind: str, value: str, valid: tuple[str, ...] | list[str]) -> None:
    """One-line ``ValueError`` naming the bad value and the valid ones."""
    if value not in valid:
        raise unknown(kind, value, valid)


class ManipulationEnv(gym.Env):
    """``kgm3po/<Task>-<Robot>-v0``.

    Observation (``obs_mode="camera"``): ``rgb`` (3, H, W) uint8 wrist image, ``proprio`` (22,) float32,
    ``goal`` (384,) float32 sentence embedding of the goal, ``task_id`` one-hot (an entry per registered task).
    ``obs_mode="state"`` replaces ``rgb`` by ``state``, the task's privileged state vector (no rendering);
    ``obs_mode="camera+kg"`` adds ``graph``, the padded scene-graph tensors of ``kgm3po.knowledge`` (settings in
    ``kg``: a ``KGConfig`` or a dict such as ``{"source": "ground_truth", "noise": "low"}``).
    Action: (7,) in [-1, 1], see ``kgm3po.sim.controller``. ``info`` has ``success``, ``goal``,
    ``reward_terms`` and ``privileged`` (the task's evaluation quantities, with ``stage``).

    ``randomisation``: a preset (``default``: every domain-randomisation term on; ``none``) or a list of
    ``EventTerm``; ``curriculum``: a preset (``none``, ``default``) or a list of ``CurriculumTerm``, driven
    by ``set_progress(step)``; ``split``: ``train`` or ``novel`` (held-out colours, sizes, layouts);
    ``reward_weights``: overrides of the task's reward-term weights by term name (e.g. ``{"collision": -0.05}``);
    an overridden term is pinned (curriculum terms that schedule its weight are dropped).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        task: str = "pick-cube",
        robot: str = "franka",
        obs_mode: str = "camera",
        render_quality: str = "fast",
        image_size: int = 64,
        render_mode: str | None = None,
        task_config: TaskConfig | None = None,
        controller: ControllerConfig | None = None,
        randomisation: str | list[EventTerm] = "default",
        curriculum: str | list[CurriculumTerm] = "none",
        split: str | None = None,
        kg: Any = None,
        reward_weights: Mapping[str, float] | None = None,
    ) -> None:
        check_robot(robot)
        check_choice("obs mode", obs_mode, OBS_MODES)
        check_choice("render mode", render_quality, RENDER_MODES)
        if render_mode not in (None, "rgb_array"):
            raise unknown("render_mode", render_mode, ["rgb_array"], "")
        if not 16 <= image_size <= 512:
            raise ValueError(f"image_size {image_size} out of range; allowed 16..512")
        cls = task_class(task)
        if split is not None:  # shorthand for task_config=<Task config>(split=...)
            if task_config is not None:
                raise ValueError("give split either directly or inside task_config, not both")
            task_config = cls.config_cls(split=split)
        self.task = cls(task_config)
        self.robot_name, self.obs_mode, self.render_quality = robot, obs_mode, render_quality
        self.render_mode = render_mode
        builder = SceneBuilder(robot, SimConfig(camera=CameraConfig(width=image_size, height=image_size)))
        self.task.build(builder)
        scene = set_home(builder.compile(), np.array(self.task.home_tcp_pos), self.task.home_tcp_quat)
        self.sim = MujocoBackend(scene, controller)
        self.task.bind(self.sim)
        self.rewards = RewardManager(self.task.reward_terms())
        self._best: dict[str, float] = {}
        """Each milestone event's best value this episode (the ``milestones`` reward term reads it)."""
        for name, weight in (reward_weights or {}).items():
            self.rewards.set_weight(name, weight)
        terms = self.task.event_terms(randomisation) if isinstance(randomisation, str) else list(randomisation)
        self.events = EventManager(
            terms,
            self.sim,
            self.task.randomised_bodies(self.sim),
            self.task.free_bodies(self.sim),
            self.task.recoloured_geoms(self.sim),
        )
        cterms = curriculum_presets(curriculum) if isinstance(curriculum, str) else list(curriculum)
        cterms = without_pinned(cterms, tuple(reward_weights or {}))
        self.expert_starts = ExpertStarts()
        """Share of resets that hand over at an expert's state (0 unless a curriculum term sets it)."""
        self.curriculum = CurriculumManager(
            cterms, CurriculumTargets(self.task, self.rewards, self.events, self.expert_starts)
        )
        self.randomisation = randomisation if isinstance(randomisation, str) else "custom"
        self.horizon = self.task.horizon
        self._wrist = scene.model.camera(WRIST_CAMERA).id
        self._task_onehot = np.zeros(len(TASK_ORDER), np.float32)
        self._task_onehot[TASK_ORDER.index(self.task.task_id)] = 1.0
        spaces: dict[str, gym.Space] = {}
        if kg is not None and obs_mode != "camera+kg":
            raise ValueError(f"graph settings (kg=...) need obs_mode='camera+kg', not {obs_mode!r}")
        self.world = World(self.sim, self.task, self.events.observe)
        """What an observation extension (the scene graph) may read of this env."""
        self.kg = observation_extension("kg")(self.world, kg) if obs_mode == "camera+kg" else None
        if obs_mode in ("camera", "camera+kg"):
            spaces["rgb"] = gym.spaces.Box(0, 255, (3, image_size, image_size), np.uint8)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (7,), np.float32)
        spaces["proprio"] = gym.spaces.Box(-np.inf, np.inf, (PROPRIO_DIM,), np.float32)
        spaces["goal"] = gym.spaces.Box(-1.0, 1.0, (EMBED_DIM,), np.float32)
        spaces["task_id"] = gym.spaces.Box(0.0, 1.0, (len(TASK_ORDER),), np.float32)
        self._steps = 0
        self._goal_vec = np.zeros(EMBED_DIM, np.float32)
        self._eval: dict[str, float] = {}
        if obs_mode == "state":
            self.sim.reset(scene.home_qpos)
            self.task.reset(self.sim, np.random.default_rng(0))
            n = self.task.privileged_state(self.sim).shape[0]
            spaces["state"] = gym.spaces.Box(-np.inf, np.inf, (n,), np.float32)
        if self.kg is not None:
            spaces["graph"] = self.kg.space
        self.defer_graph = False
        """When set, ``step`` leaves the graph update pending and its observation without ``graph``:
        ``finish_graph_steps`` completes several envs' steps at once."""
        self._pending_frame: Any = None
        self.observation_space = gym.spaces.Dict(spaces)

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._pending_frame = None  # a step's graph update left pending is void: the graph is rebuilt
        self._reset_scene(seeded=seed is not None)
        share = self.expert_starts.share
        if share > 0.0 and self.np_random.random() < share and not self._expert_start():
            self._reset_scene(seeded=False)  # the expert failed before the drawn stage: the task's own reset
        self._steps = 0
        self._goal_vec = embed(self.task.goal).astype(np.float32)
        self._best = {}
        self._eval = self._evaluate()
        return self._observation(reset=True), self._info({})

    def _reset_scene(self, seeded: bool) -> None:
        """The task's reset: robot home, layout, randomisation, and the scans of a task that changes after them."""
        self.sim.reset(self.sim.scene.home_qpos)
        self.task.reset(self.sim, self.np_random)
        self.events.reset(self.np_random, seeded=seeded)  # after the task's layout; runs mj_forward
        self.sim.controller.reset(self.sim.data)
        if self.task.changes_after_scan:
            if self.kg is not None:
                self.kg.prescan()  # the scan views see the scene before the task changes it
            self.task.after_scan(self.sim)

    def _expert_start(self) -> bool:
        """Play the scripted expert from the reset until it first reaches a stage drawn uniformly among all but
        the last, from ``expert_starts.first_stage`` on where set, and, when it drew that first stage, on for a
        drawn number of steps up to ``expert_starts.within_stage`` while it stays there (physics only: no
        rendering, no randomisation events); False if it failed, succeeded or ran out of steps first. The
        episode then starts there with its full horizon."""
        stages = self.task.stages
        first = self.expert_starts.first_stage
        low = 1 if first is None else 1 + [s.name for s in stages].index(first)
        goal = int(self.np_random.integers(low, len(stages)))
        within = self.expert_starts.within_stage
        further = int(self.np_random.integers(0, within + 1)) if within and goal == low else 0  # into the stage
        expert = self.task.expert()
        for _ in range(self.expert_starts.max_steps_factor * self.horizon):
            q = self.task.evaluate(self.sim)
            if q["failure"] or q["success"]:
                return False
            reached = stage_index(stages, q)
            if reached > goal or (reached == goal and further == 0):
                return True
            if reached == goal:
                further -= 1
            self.sim.step(np.clip(expert.act(self.sim, self.task), -1.0, 1.0))
        return False

    def _evaluate(self) -> dict[str, float]:
        """The task's quantities plus ``stage`` (``stage_index``), ``staged_potential`` and the number of
        ``stages`` (what the ``staged`` reward term reads)."""
        q = self.task.evaluate(self.sim)
        term = self.rewards.terms.get("milestones")
        for k in term.params if term is not None else ():  # each event's best value this episode
            self._best[k] = max(self._best.get(k, float(q[k])), float(q[k]))
            q[f"ever_{k}"] = self._best[k]
        stages = self.task.stages
        q["stage"] = float(stage_index(stages, q))
        q["staged_potential"] = staged_potential(stages, q)
        q["stages"] = float(len(stages))
        return q

    def step(self, action):
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (7,):
            raise ValueError(f"action must have shape (7,), got {np.shape(action)}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action contains NaN or inf: {a.tolist()}")
        a = np.clip(a, -1.0, 1.0)
        q_prev = self.sim.arm_qpos()
        prev = self._eval
        self.events.step(self._steps)
        self.sim.step(a)
        self._steps += 1
        self._eval = self._evaluate()
        ctx = RewardContext(prev=prev, cur=self._eval, action=a, q_prev=q_prev, q_cur=self.sim.arm_qpos())
        reward, terms = self.rewards.compute(ctx)
        terminated = bool(self._eval["success"] or self._eval["failure"])
        truncated = bool(self._steps >= self.horizon and not terminated)
        return self._observation(), reward, terminated, truncated, self._info(terms)

    def render(self):
        """Wrist view and the first scan view side by side, full quality (``rgb_array``)."""
        size = 256
        views = [self.sim.render(cam, size, size, "full").rgb for cam in (WRIST_CAMERA, SCAN_CAMERAS[0])]
        return np.concatenate(views, axis=1)

    def set_progress(self, step: int) -> dict[str, float]:
        """Training progress for the curriculum; returns the values its terms set."""
        return self.curriculum.update(step)

    def close(self) -> None:
        self.sim.close()

    # ------------------------------------------------------------------ helpers
    def _proprio(self) -> np.ndarray:
        out = np.zeros(PROPRIO_DIM, np.float32)
        dof = len(self.sim.arm_qadr)
        out[:dof] = self.sim.arm_qpos()
        out[MAX_ARM_DOF : MAX_ARM_DOF + dof] = self.sim.arm_qvel()
        pos, quat = self.sim.tcp_pose()
        out[2 * MAX_ARM_DOF : 2 * MAX_ARM_DOF + 3] = pos
        out[2 * MAX_ARM_DOF + 3 : 2 * MAX_ARM_DOF + 7] = quat
        out[-1] = self.sim.gripper_opening()
        return out

    def _observation(self, reset: bool = False) -> dict[str, Any]:
        obs: dict[str, Any] = {}
        if self.kg is not None:  # one render: RGB for the policy, depth + masks for the graph
            frame = self.sim.render(self._wrist, mode=self.render_quality, depth=True, segmentation="objects")
            frame.depth = self.events.observe("depth", frame.depth)
            if reset:
                self.kg.reset(frame, self.np_random)
            elif self.defer_graph:
                self._pending_frame = frame  # ``finish_graph_steps`` updates the graph and adds its entry
            else:
                self.kg.step(frame)
            obs["rgb"] = np.ascontiguousarray(self.events.observe("rgb", frame.rgb).transpose(2, 0, 1))
        elif self.obs_mode == "camera":
            rgb = self.events.observe("rgb", self.sim.render(self._wrist, mode=self.render_quality).rgb)
            obs["rgb"] = np.ascontiguousarray(rgb.transpose(2, 0, 1))
        else:
            obs["state"] = self.task.privileged_state(self.sim).astype(np.float32)
        obs["proprio"] = self._proprio()
        obs["goal"] = self._goal_vec.copy()
        obs["task_id"] = self._task_onehot.copy()
        if self.kg is not None and self._pending_frame is None:
            obs["graph"] = self.kg.observation()
        return obs

    @staticmethod
    def finish_graph_steps(envs: Sequence[ManipulationEnv], observations: Sequence[dict[str, Any]]) -> None:
        """The graph updates that ``step`` left pending under ``defer_graph``, for several envs in one call of
        the extension's ``step_many`` (a vector env's worker batches its envs' graphs so), each observation then
        given its ``graph`` entry. Envs without a pending update are skipped."""
        pending = [(env, obs) for env, obs in zip(envs, observations, strict=True) if env._pending_frame is not None]
        if not pending:
            return
        graphs = [env.kg for env, _ in pending]
        frames = [env._pending_frame for env, _ in pending]
        step_many = getattr(type(graphs[0]), "step_many", None)
        if step_many is not None and all(type(g) is type(graphs[0]) for g in graphs):
            step_many(graphs, frames)
        else:
            for graph, frame in zip(graphs, frames, strict=True):
                graph.step(frame)
        for env, obs in pending:
            env._pending_frame = None
            obs["graph"] = env.kg.observation()

    def _info(self, terms: dict[str, float]) -> dict[str, Any]:
        return {
            "success": bool(self._eval["success"]),
            "goal": self.task.goal,
            "reward_terms": terms,
            "privileged": dict(self._eval),
        }
