"""The trainer: vector-env collection, updates, periodic evaluation, logging, checkpoints and resume.

One loop for every agent (``act`` for a batch of envs, ``update`` on each collected rollout; SAC keeps its own
replay, IMPALA's rollouts come from Ray actors through ``collect.py`` / ``ray_collect.py``). A run
directory holds ``config.json``, ``metrics.csv`` (``step, return, success, normalized_score, seed, task``;
one row per evaluation and task), ``tensorboard/``, ``checkpoints/`` (everything needed to resume: agent
state with optimiser and running scales, RNG states, step counters; the training envs' curriculum is a
function of the step count), ``eval.json`` (the final evaluation, >= 50 episodes per task) and ``eval.mp4``
(one evaluation episode).

Resume (``resume=True``) loads the newest checkpoint and continues from its step count; the episodes that
were in flight when the run stopped are restarted (env physics is not checkpointed), so at most one
checkpoint interval of experience is lost.
"""

from __future__ import annotations

import functools
import json
import os
import time
from collections import deque
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from tqdm import tqdm

from kgm3po.agents import AGENTS, agent_config, agent_obs, make_agent
from kgm3po.envs.registry import make_env
from kgm3po.envs.resources import check_fits
from kgm3po.eval.agent import evaluate_agent
from kgm3po.knowledge.config import KGConfig, kg_config
from kgm3po.provenance import provenance
from kgm3po.settings import Bounds, unknown, validate
from kgm3po.tasks import TASK_ORDER, check_split, task_class
from kgm3po.tasks.curriculum import describe, preset_terms, without_pinned
from kgm3po.train.checkpoint import CheckpointManager, capture_rng, load_checkpoint, restore_rng, save_checkpoint
from kgm3po.train.collect import VectorCollector
from kgm3po.train.cost import RunCost
from kgm3po.train.demos import DEMOS_NAME, expert_demos
from kgm3po.train.frozen import FROZEN_BY_TASK_ON, FROZEN_ON, frozen_by_task, frozen_for
from kgm3po.train.revisions import SETTINGS_KEY, task_revisions
from kgm3po.train.run_dir import check_resume, load_config, make_run_dir, save_config, write_json
from kgm3po.train.run_log import RunLogger
from kgm3po.train.summary import run_record

MUST_MATCH = [
    "task",
    "robot",
    "agent",
    "obs",
    "num_envs",
    "seed",
    "randomisation",
    "curriculum",
    "reward_weights",
    "agent_config",
    "kg",
    "split",
    "task_slots",
]

LEGACY_TASK_SLOTS = 5
"""Task slots of a run whose config.json predates ``task_slots``: five tasks existed then."""

SETTINGS_NAME = "settings.json"
"""Every setting of a run with its defaults, nested (``TrainConfig.settings_tree``)."""

LEVEL_SHARE = 0.5
"""What the training envs' dense level terms (``proximity`` and ``holding``, equal weights) are worth together
when held forever at their maximum, as a fraction of the success reward: each weighs
``LEVEL_SHARE * success * (1 - gamma) / 2`` for the agent's discount ``gamma``. A level term gives an agent
whose critic reads the state or the scene graph a dense signal (a potential difference cancels out of its
advantage), and a share below 1 keeps hovering at the goal worth less than succeeding. So the weights follow
the discount: 0.5 each for γ 0.8 (PPO, M3PO), 0.025 each for 0.99 (runs behind it: BENCHMARKS.md)."""


SHAPINGS = ("levels", "staged", "milestones")
"""How the training envs shape the reward (``TrainConfig.shaping``)."""


def training_reward_weights(gamma: float, tasks: list[str], shaping: str = "levels") -> dict[str, float]:
    """The reward weights every training env gets unless ``reward_weights`` overrides them. ``levels``: the
    task's formula plus ``proximity`` and ``holding``, each ``LEVEL_SHARE * success * (1 - gamma) / 2``.
    ``staged``: the ``staged`` level in place of ``holding``, and the event increments off: both pay for a
    grasp while it lasts and take it back at a release, and a release is how a place ends (BENCHMARKS.md,
    "Where runs get stuck"); the potential difference and ``proximity`` keep the reach signal.
    ``milestones``: ``levels`` with each event increment paid once per episode (``milestones``) instead of
    ``events``, so letting go of a cover or of a placed cube takes no event back."""
    if shaping not in SHAPINGS:
        raise unknown("shaping", shaping, SHAPINGS)
    success = min(t.weight for task in tasks for t in task_class(task)().reward_terms() if t.name == "success")
    w = round(LEVEL_SHARE * success * (1.0 - gamma) / 2, 6)
    if shaping == "staged":
        return {"proximity": w, "holding": 0.0, "events": 0.0, "staged": w}
    if shaping == "milestones":
        return {"proximity": w, "holding": w, "events": 0.0, "milestones": 1.0}
    return {"proximity": w, "holding": w}


@dataclass
class TrainConfig:
    """One training run."""

    task: str = "pick-cube"
    """A task id, or ``all`` (one agent on every task of the robot, envs mixed)."""
    robot: str = "franka"
    """``franka`` (Franka Panda) or ``ur5e`` (UR5e with a Robotiq 2F-85)."""
    agent: str = "kg-m3po"
    """``kg-m3po`` (camera + scene graph), ``m3po`` (camera only), or a baseline: ``ppo``, ``sac``, ``tdmpc2``,
    ``dreamerv3``, ``impala`` (``kgm3po.agents.AGENTS``)."""
    steps: int = 20_000
    """Env-step budget (all envs together)."""
    num_envs: int = 8
    """Training envs stepped together (the vector env); ``workers`` of them share each worker process."""
    workers: int | None = None
    """Env worker processes (None: one per core; 0: in this process)."""
    seed: int = 0
    """Seeds torch, the trainer's RNG and the envs' resets (evaluation uses disjoint seeds)."""
    eval_every: int = 10_000
    """Env steps between evaluations."""
    eval_episodes: int = 10
    """Episodes per task at the periodic evaluations."""
    final_eval_episodes: int = 50
    """Episodes per task at the end."""
    checkpoint_every: int = 5_000
    """Env steps between checkpoints."""
    stop_at_success: float | None = None
    """End training at the first periodic evaluation whose success rate (mean over the run's tasks) reaches
    this value, then evaluate and summarise as at the budget's end (None: spend the whole budget). The
    schedules still run over ``steps``, so a stopped run trained exactly as the full one up to that point."""
    randomisation: str = "default"
    """Domain randomisation of the envs: ``default`` (every term on) or ``none``."""
    shaping: str = "levels"
    """Training-reward shaping (``training_reward_weights``): ``levels`` (the task's potential and events plus
    the proximity and holding levels), ``staged`` (the staged level in place of holding, no events) or
    ``milestones`` (as ``levels``, each event paid once per episode and never taken back)."""
    reward_weights: dict[str, float] = field(default_factory=dict)
    """Training envs' reward-term weight overrides by term name, on top of ``training_reward_weights``
    (evaluation keeps the task's weights, so normalised scores stay comparable); the run's config.json
    records the merged weights."""
    curriculum: str = "default"
    """Training-env curriculum preset (``default``: lift / open tolerances tightened and randomisation ramped
    in over the first 200k / 300k env steps, shaping weight faded over 1M; ``expert-starts``: also half the
    resets at first, none from 300k, start at the scripted expert's state at a drawn stage;
    ``cleared-starts``: a fifth, all run long, at or past the cleared cover of the cover tasks;
    ``cleared-spread-starts``: the same, its ``cleared`` starts up to 16 expert steps into that stage;
    ``carry-starts``: a fifth, all run long, carrying the lifted cube or over the bin (pick-and-place tasks);
    ``none``). It is a function of the env-step count, so a resumed run continues it exactly. Evaluation envs
    always use the final task."""
    video: bool = True
    """Record one final evaluation episode to eval.mp4."""
    update_threads: int = 0
    """Torch threads during updates (0: one per core, or 1 when ``overlap`` collects meanwhile: the actor and
    its env workers hold the other cores). Use 1 when other jobs share the machine: OpenMP threads spinning
    against busy cores slow small batches down by orders of magnitude."""
    agent_config: dict[str, Any] = field(default_factory=dict)
    """Overrides of the agent's config fields (e.g. {"planner": False})."""
    obs: str = ""
    """``camera``, ``camera+kg`` or ``state`` for the baselines (empty: ``camera``); implied by ``m3po`` /
    ``kg-m3po``."""
    ray_address: str | None = None
    """IMPALA and ``overlap``: the Ray cluster to join (None: start a local Ray instance)."""
    overlap: bool = True
    """PPO and M3PO / KG-M3PO: collect the next rollout in a Ray actor, with the previous update's weights,
    while the learner updates on the last one (the stored log-probabilities are the acting weights', so the
    lag is one update). Off: collection and updates take turns in this process. Either way a seed fixes the
    run; the two give different runs. Figures: BENCHMARKS.md ("Overlapped collection")."""
    split: str = "train"
    """Split of the training and evaluation envs (``train``; ``novel``: held-out colours, sizes, layouts)."""
    kg: dict[str, Any] = field(default_factory=dict)
    """Scene-graph setting overrides (``KGConfig`` fields, dotted keys: ``{"noise": "high"}``; on the command
    line ``--set kg.noise=high``) of the training and evaluation envs; only with obs ``camera+kg``."""

    task_slots: int = 0
    """Entries of the task one-hot the networks read (0: one per registered task, fixed when the run is made).
    A task added later takes the next slot, so runs made before it still load and act on their tasks."""

    def __post_init__(self) -> None:
        if self.task != "all":
            task_class(self.task)
        self.task_slots = self.task_slots or len(TASK_ORDER)
        needed = max(TASK_ORDER.index(t) for t in self.tasks) + 1
        if not needed <= self.task_slots <= len(TASK_ORDER):
            valid = f"{needed}..{len(TASK_ORDER)}"
            raise ValueError(f"task_slots must be in {valid} for task {self.task}, got {self.task_slots}")
        check_split(self.split)
        self.obs = agent_obs(self.agent, self.obs or None)
        settings = self.agent_settings  # bad settings fail before a run dir exists
        if self.kg:
            if self.obs != "camera+kg":
                raise ValueError(f"graph settings (kg.*) need obs camera+kg; {self.agent} trains on {self.obs}")
            self.kg_settings  # noqa: B018  (built and checked here, not in an env worker or the collection actor)
        shaped = training_reward_weights(settings.gamma, self.tasks, self.shaping)
        self.reward_weights = {**shaped, **self.reward_weights}
        for task in self.tasks:
            terms = [t.name for t in task_class(task)().reward_terms()]
            extra = sorted(set(self.reward_weights) - set(terms))
            if extra:
                raise ValueError(f"unknown reward term(s) {', '.join(extra)} for {task}; terms: {', '.join(terms)}")
        actors = getattr(settings, "actors", 0)
        if actors and self.num_envs % actors:
            raise ValueError(f"--num-envs {self.num_envs} must be a multiple of the {actors} IMPALA actors")
        validate(self)  # every range once, by the fields' bounds (the CLI only parses)
        if self.workers is not None and self.workers > self.num_envs:
            raise ValueError(f"workers must be in 0..{self.num_envs} (num_envs), got {self.workers}")

    bounds: ClassVar[Bounds] = {
        name: (1, None)
        for name in ("steps", "num_envs", "eval_every", "eval_episodes", "final_eval_episodes", "checkpoint_every")
    } | {"workers": (0, None), "seed": (0, None), "update_threads": (0, None), "stop_at_success": (0.0, 1.0)}
    """Inclusive ranges of the numeric settings (``kgm3po.settings``)."""

    @property
    def agent_settings(self) -> Any:
        """The agent's config: its defaults with ``agent_config`` applied (built once)."""
        return _agent_settings(self.agent, json.dumps(self.agent_config, sort_keys=True, default=str))

    @property
    def kg_settings(self) -> KGConfig | None:
        """The scene graph's config (defaults with ``kg`` applied; built once), or None when the run has no
        graph. The envs get this typed config, never the overrides to parse again."""
        if self.obs != "camera+kg":
            return None
        return _kg_settings(json.dumps(self.kg, sort_keys=True, default=str))

    def settings_tree(self) -> dict[str, Any]:
        """Every setting of the run, defaults included, as one nested tree: ``run`` (this config's own fields),
        ``agent`` (its encoder and planner nested), ``graph`` (perception, relations, amodal nested; None
        without a graph), ``env`` and ``curriculum``. Written to ``settings.json`` so a reader sees each value a
        run used without knowing the defaults of the version that made it; ``config.json`` keeps what was
        asked, which is what a resume is checked against."""
        kg = self.kg_settings
        branches = ("agent_config", "kg", "reward_weights", "randomisation", "split", "curriculum")
        own = {k: v for k, v in asdict(self).items() if k not in branches}
        return {
            "run": own,
            "agent": asdict(self.agent_settings),
            "graph": asdict(kg) if kg is not None else None,
            "env": {"randomisation": self.randomisation, "split": self.split, "reward_weights": self.reward_weights},
            "curriculum": describe(without_pinned(preset_terms(self.curriculum), tuple(self.reward_weights))),
            "frozen": self.frozen_departures(),
            SETTINGS_KEY: task_revisions(self.tasks),
        }

    def frozen_departures(self) -> dict[str, Any]:
        """The date the grid's settings were frozen (``frozen.FROZEN_ON``; ``task_on``: when its task's own were,
        ``FROZEN_BY_TASK_ON``) and which of this run's (agent, task) frozen settings (``frozen.frozen_for``) it
        departs from (empty: a run at the frozen defaults)."""
        frozen = frozen_for(self.agent, self.task)
        differs = [k for k in ("curriculum", "shaping") if getattr(self, k) != frozen[k]]
        gamma = self.agent_settings.gamma
        if (
            self.reward_weights
            != training_reward_weights(gamma, self.tasks, frozen["shaping"]) | frozen["reward_weights"]
        ):
            differs.append("reward_weights")
        differs += [k for k in ("agent_config", "kg") if (getattr(self, k) or {}) != frozen[k]]
        task_on = FROZEN_BY_TASK_ON.get(self.task) if frozen_by_task(self.agent, self.task) else None
        return {"on": FROZEN_ON, **({"task_on": task_on} if task_on else {}), "differs": differs}

    @property
    def env_settings(self) -> dict[str, Any]:
        """What every env of the run is built with besides task, robot and obs mode (evaluation envs too)."""
        out: dict[str, Any] = {"randomisation": self.randomisation}
        if self.split != "train":
            out["split"] = self.split
        if self.kg:
            out["kg"] = self.kg_settings
        return out

    @property
    def tasks(self) -> list[str]:
        return list(TASK_ORDER[: self.task_slots]) if self.task == "all" else [self.task]


@functools.lru_cache(maxsize=32)
def _kg_settings(overrides_json: str) -> KGConfig:
    """A graph config from its overrides (as JSON, so it can key the cache); configs are frozen, so shared."""
    return kg_config(json.loads(overrides_json))


@functools.lru_cache(maxsize=32)
def _agent_settings(agent: str, overrides_json: str) -> Any:
    """An agent's config from its overrides (as JSON, so it can key the cache); configs are frozen, so shared."""
    return agent_config(agent, json.loads(overrides_json))


def overlaps(cfg: TrainConfig) -> bool:
    """Whether the run collects in a Ray actor while it learns: ``overlap`` on and an agent that can hand its
    acting weights over (``policy_state``) and is stepped by the trainer (not IMPALA, which has its own)."""
    cls = AGENTS[cfg.agent].load()[0]
    return cfg.overlap and cls.collector == "vector" and hasattr(cls, "policy_state")


def _collector(cfg: TrainConfig, agent_collector: str, seed: int):
    if agent_collector == "ray" or overlaps(cfg):
        from kgm3po.train.ray_collect import RayCollector  # Ray is imported only by the runs that use it

        if agent_collector == "ray":
            return RayCollector(cfg, seed)
        return RayCollector(cfg, seed, actors=1, batch=1, workers=cfg.workers)
    return VectorCollector(cfg, seed)


def train(cfg: TrainConfig, out: Path | None = None, resume: bool = False, progress: bool = True) -> Path:
    """Train; returns the run directory."""
    check_fits(cfg.num_envs, cfg.obs, cfg.workers)  # before a run directory exists
    if resume:
        if out is None or not (out / "config.json").is_file():
            raise ValueError(f"--resume needs the run directory of an earlier run, got {out}")
        # a setting added after the run was made (absent from its config.json) must still have its default
        saved = load_config(out)
        legacy = "task_slots" not in saved
        if legacy:  # made before the field existed: its networks read five task slots
            cfg = replace(cfg, task_slots=LEGACY_TASK_SLOTS)
        given, default = asdict(cfg), asdict(TrainConfig())
        keys = [k for k in MUST_MATCH if k in saved or (given[k] != default[k] and not (legacy and k == "task_slots"))]
        check_resume(out, given, keys)
        run_dir = out
        save_config(run_dir, asdict(cfg))  # the must-match keys agree; the budget may have been extended
    else:
        if out is not None and (out / "config.json").is_file():
            raise ValueError(f"{out} already holds a run; pass --resume to continue it, or choose another --out")
        run_dir = make_run_dir(out, f"{cfg.agent}-{cfg.task}-{cfg.robot}")
        save_config(run_dir, asdict(cfg))
    write_json(run_dir / SETTINGS_NAME, {**cfg.settings_tree(), "provenance": provenance()})
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    return _loop(cfg, run_dir, rng, resume, progress)


@dataclass
class _Progress:
    """Counters a checkpoint carries besides the agent and the RNGs."""

    step: int
    next_eval: int
    next_ckpt: int
    resets: int
    """How often the run was resumed (the collector's seed moves on with it)."""
    resumed_from: list[int] = field(default_factory=list)
    cost: RunCost = field(default_factory=RunCost.fresh)
    """Wall-clock and CPU time so far, this segment and the ones before (``train.cost``)."""


def _loop(cfg: TrainConfig, run_dir: Path, rng, resume: bool, progress: bool) -> Path:
    ckpts = CheckpointManager(run_dir / "checkpoints")
    state = ckpts.load_latest() if resume else None
    prog = _Progress(0, cfg.eval_every, cfg.checkpoint_every, 0)
    if state is not None:
        prog = _Progress(
            state["step"],
            state["next_eval"],
            state["next_ckpt"],
            state["resets"] + 1,
            [*state["resumed_from"], state["step"]],
            RunCost(state.get("spent")),
        )
        restore_rng(state["rng"])
        rng.bit_generator.state = state["trainer_rng"]
    agent_kind = AGENTS[cfg.agent].load()[0].collector
    collector = _collector(cfg, agent_kind, cfg.seed + 10_000 * prog.resets)  # first: it gives the spaces
    try:
        agent = make_agent(
            cfg.agent, collector.observation_space, collector.action_dim, cfg.task_slots, config=cfg.agent_settings
        )
        if state is not None:
            agent.load_state_dict(state["agent"])
            ended = getattr(agent, "episodes_ended", None)
            if ended is not None:  # the in-flight episodes restart (no env physics is saved): per-env state too
                ended(np.ones(cfg.num_envs, dtype=bool))
        demo_episodes = getattr(getattr(agent, "cfg", None), "demo_episodes", 0)
        if demo_episodes:  # the same episodes on a resume: their seeds are the run's own
            demo_obs, demo_actions, demo_lengths, counts = expert_demos(cfg, demo_episodes)
            agent.set_demos(demo_obs, demo_actions, demo_lengths)
            write_json(run_dir / DEMOS_NAME, counts)
        log = RunLogger(run_dir, resume_step=prog.step if resume else None)
        # One intra-op thread while acting: the env workers hold the cores then, and OpenMP threads spinning
        # against busy cores made a batch-2 conv stack 100x slower on 2 cores. During the update the workers
        # wait, so it may use more (``update_threads``; 1 is the safe choice on a busy machine).
        update_threads = cfg.update_threads or (1 if overlaps(cfg) else os.cpu_count() or 1)
        torch.set_num_threads(1)
        timing = _train_until_budget(cfg, agent, collector, log, ckpts, rng, prog, update_threads, progress)
        final = _evaluate(
            agent, cfg, log, prog.step, cfg.final_eval_episodes, video=run_dir / "eval.mp4" if cfg.video else None
        )
        write_json(run_dir / "eval.json", _summary(prog, final, timing, collector.reset_failures))
        log.close()
        write_json(run_dir / "summary.json", run_record(run_dir))
        # saved after the final evaluation: a run killed during it resumes from the previous checkpoint
        ckpts.save(prog.step, _state(agent, rng, prog))
        return run_dir
    finally:
        collector.close()


def _train_until_budget(cfg, agent, collector, log, ckpts, rng, prog: _Progress, update_threads, progress) -> dict:
    """Collect / update / evaluate / checkpoint until the budget is spent; returns the time shares."""
    recent_success: deque[float] = deque(maxlen=50)
    recent_return: deque[float] = deque(maxlen=50)
    recent_terms: deque[dict[str, float]] = deque(maxlen=50)
    bar = tqdm(total=cfg.steps, initial=prog.step, disable=not progress, unit="step", dynamic_ncols=True)
    timing = {"collect_s": 0.0, "env_s": 0.0, "act_s": 0.0, "plan_s": 0.0, "update_s": 0.0, "steps": 0}
    t_start, step_start = time.perf_counter(), prog.step
    while prog.step < cfg.steps:
        # collect
        t0 = time.perf_counter()
        agent.progress = prog.step / cfg.steps
        collector.set_progress(prog.step)
        ro, episodes = collector.collect(agent, rng)
        for ret, succ in episodes:
            recent_return.append(ret)
            recent_success.append(succ)
        recent_terms.extend(collector.term_sums)
        prog.step += ro.T * ro.N
        # update
        t1 = time.perf_counter()
        torch.set_num_threads(update_threads)
        metrics = agent.update(ro)
        torch.set_num_threads(1)
        t2 = time.perf_counter()
        timing["collect_s"] += t1 - t0
        timing["update_s"] += t2 - t1
        timing["env_s"] = collector.env_s
        timing["act_s"] = collector.act_s
        timing["plan_s"] = collector.plan_s
        timing["steps"] = prog.step - step_start
        prog.cost.busy_s = timing["collect_s"] + timing["update_s"]
        sps = (prog.step - step_start) / (time.perf_counter() - t_start)
        metrics.update(
            steps_per_s=sps,
            collect_s=timing["collect_s"],
            act_s=timing["act_s"],
            update_s=timing["update_s"],
            recent_success=float(np.mean(recent_success)) if recent_success else 0.0,
            recent_return=float(np.mean(recent_return)) if recent_return else 0.0,
            reset_failures=collector.reset_failures,
        )
        if recent_terms:  # per-term episode sums of the training reward (Isaac Lab's Episode_Reward/<term>)
            for name in recent_terms[-1]:
                metrics[f"reward/{name}"] = float(np.mean([t.get(name, 0.0) for t in recent_terms]))
        log.scalars(prog.step, metrics)
        bar.update(ro.T * ro.N)
        shares = time_shares(timing)
        bar.set_postfix(
            sps=f"{sps:.0f}",
            success=f"{metrics['recent_success']:.2f}",
            time="/".join(f"{shares[k]:.0%}" for k in SHARE_KEYS),
            refresh=False,
        )
        # evaluate, checkpoint
        if prog.step >= prog.next_eval and prog.step < cfg.steps:
            results = _evaluate(agent, cfg, log, prog.step, cfg.eval_episodes)
            prog.next_eval += cfg.eval_every
            success = float(np.mean([r["success_rate"] for r in results.values()]))
            if cfg.stop_at_success is not None and success >= cfg.stop_at_success:
                break
        if prog.step >= prog.next_ckpt and prog.step < cfg.steps:
            prog.next_ckpt += cfg.checkpoint_every
            ckpts.save(prog.step, _state(agent, rng, prog))
    bar.close()
    return timing


SHARE_KEYS = ("env", "act", "plan", "update")
"""Where a run's time goes, in the progress bar's ``time=`` order: stepping the envs, the policy's forward
pass, the planner, the learning updates."""


def time_shares(timing: dict) -> dict[str, float]:
    """Fractions of the work of collection plus updates: env stepping, acting, planning, updates (they sum to
    1). Taking turns, the work is the wall time; overlapped, collection and updates run side by side and the
    work exceeds it."""
    act = max(timing["act_s"] - timing["plan_s"], 0.0)
    work = max(timing["env_s"] + act + timing["plan_s"] + timing["update_s"], 1e-9)
    return {
        "env": timing["env_s"] / work,
        "act": act / work,
        "plan": timing["plan_s"] / work,
        "update": timing["update_s"] / work,
    }


def _summary(prog: _Progress, final: dict, timing: dict, reset_failures: int) -> dict:
    """``eval.json``: the final evaluation and where this segment's time went (a resumed run's last segment);
    ``spent`` sums every segment's wall-clock, elapsed and CPU time (``train.cost``)."""
    busy = timing["collect_s"] + timing["update_s"]
    return {
        "step": prog.step,
        "resumed_from": prog.resumed_from,
        "tasks": final,
        "success_rate": float(np.mean([r["success_rate"] for r in final.values()])),
        "mean_return": float(np.mean([r["mean_return"] for r in final.values()])),
        "normalized_score": float(np.mean([r["normalized_score"] for r in final.values()])),
        "wall_s": round(busy, 2),
        "collect_s": round(timing["collect_s"], 2),
        "env_s": round(timing["env_s"], 2),
        "act_and_plan_s": round(timing["act_s"], 2),
        "plan_s": round(timing["plan_s"], 2),
        "update_s": round(timing["update_s"], 2),
        "time_shares": {k: round(v, 3) for k, v in time_shares(timing).items()},
        "steps_per_s": round(timing["steps"] / max(busy, 1e-9), 1),
        "spent": prog.cost.total(),
        "reset_failures": reset_failures,
    }


def _evaluate(agent, cfg: TrainConfig, log: RunLogger, step: int, episodes: int, video: Path | None = None) -> dict:
    results = {}
    for k, task in enumerate(cfg.tasks):
        res = evaluate_agent(
            agent,
            task,
            cfg.robot,
            episodes,
            cfg.obs,
            cfg.env_settings,
            video=video if k == 0 else None,
        )
        results[task] = res
        log.eval_row(step, res["mean_return"], res["success_rate"], res["normalized_score"], cfg.seed, task=task)
        log.scalars(step, {"success": res["success_rate"], "normalized_score": res["normalized_score"],
                           "failure": res["failure_rate"]}, f"eval/{task}")  # fmt: skip
        log.scalars(step, res["stages"], f"eval/{task}/stage")
    return results


def _state(agent, rng, prog: _Progress) -> dict:
    return {
        "resumed_from": prog.resumed_from,
        "agent": agent.state_dict(),
        "step": prog.step,
        "next_eval": prog.next_eval,
        "next_ckpt": prog.next_ckpt,
        "resets": prog.resets,
        "spent": prog.cost.total(),
        "rng": capture_rng(),
        "trainer_rng": rng.bit_generator.state,
    }


POLICY_NAME = "policy.pt"
"""A run's trained weights without optimiser state or replay (``export_policy``): what a committed result
keeps so that ``kgm3po eval --run`` replays the agent on a fresh clone."""


def _weights_only(agent_state: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in agent_state.items() if "optim" not in k}


def _acting_only(agent: Any) -> dict[str, Any]:
    """The agent's weights (``_weights_only``) cut to the tensors of ``agent.acting_modules()``, matched by
    storage (DreamerV3's decoder and critics are not needed to act)."""
    acting = {t.data_ptr() for m in agent.acting_modules() for t in m.state_dict().values()}
    return {
        key: {n: t for n, t in value.items() if isinstance(t, torch.Tensor) and t.data_ptr() in acting}
        if isinstance(value, dict)
        else value
        for key, value in _weights_only(agent.state_dict()).items()
    }


def export_policy(run_dir: Path, dest: Path) -> Path:
    """Write the newest checkpoint's agent weights (optimisers dropped; only the modules that act, for an agent
    that names them with ``acting_modules``) to ``dest`` (a checksummed file)."""
    ckpts = CheckpointManager(Path(run_dir) / "checkpoints")
    state = ckpts.load_latest()
    if state is None:
        raise ValueError(f"no checkpoint in {run_dir}/checkpoints to export")
    weights = _weights_only(state["agent"])
    _, agent = _fresh_agent(Path(run_dir))
    if hasattr(agent, "acting_modules"):
        agent.load_state_dict(state["agent"])
        weights = _acting_only(agent)
    return save_checkpoint(dest, {"agent": weights, "step": state["step"]})


def _fresh_agent(run_dir: Path) -> tuple[TrainConfig, Any]:
    """The run's config and a newly initialised agent for its spaces and settings."""
    cfg = TrainConfig(**{"task_slots": LEGACY_TASK_SLOTS, **load_config(run_dir)})
    env = make_env(cfg.tasks[0], cfg.robot, obs_mode=cfg.obs, **cfg.env_settings)
    agent = make_agent(
        cfg.agent, env.observation_space, env.action_space.shape[0], cfg.task_slots, config=cfg.agent_settings
    )
    env.close()
    return cfg, agent


def load_run(run_dir: Path) -> tuple[TrainConfig, Any]:
    """The config and the agent of a run directory: its newest checkpoint, else its exported ``policy.pt``."""
    cfg, agent = _fresh_agent(run_dir)
    state = CheckpointManager(run_dir / "checkpoints").load_latest()
    if state is None and (run_dir / POLICY_NAME).is_file():
        weights = load_checkpoint(run_dir / POLICY_NAME, ("agent",))["agent"]
        fresh = agent.state_dict()  # fresh optimisers, and fresh modules where the export kept only those acting
        merged = {
            k: {**fresh[k], **v} if isinstance(v, dict) and isinstance(fresh.get(k), dict) else v
            for k, v in weights.items()
        }
        state = {"agent": {**fresh, **merged}}
    if state is None:
        raise ValueError(
            f"no checkpoint in {run_dir / 'checkpoints'} and no {POLICY_NAME}; train first or pick another run"
        )
    agent.load_state_dict(state["agent"])
    return cfg, agent
