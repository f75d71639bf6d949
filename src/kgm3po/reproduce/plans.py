"""Named experiment plans and budgets of the reproduction grid (docs/architecture.md §9).

A plan is one row of ``PLANS``: the tasks, the (agent, obs) pairs and, for the noise ablation, the graph
noise levels it crosses; a budget (``BUDGETS``) says how long each run trains and how it is evaluated.
``grid()`` expands a plan into ``RunSpec`` s, one ``kgm3po train`` call each, filtered by seeds, robot, tasks
and agents. The ``generalisation`` plan trains nothing: it evaluates finished runs on the ``novel`` split.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from kgm3po.settings import unknown
from kgm3po.tasks import TASK_ORDER, task_class
from kgm3po.train.frozen import frozen_by_task

PO_TASKS = tuple(t for t in TASK_ORDER if task_class(t).partially_observable)
BASELINES = ("ppo", "sac", "impala", "tdmpc2", "dreamerv3")
TINY_AGENT_SETTINGS = {
    "m3po": ("size=tiny",),
    "kg-m3po": ("size=tiny",),
    "tdmpc2": ("size=tiny", "learning_starts=16", "batch_size=8"),
    "dreamerv3": ("size=tiny", "learning_starts=16", "batch_size=2", "seq_len=8"),
}
"""Per-agent ``--set`` values of the smoke budget (the smallest model where an agent has sizes)."""


@dataclass(frozen=True)
class Budget:
    """How long each run of a plan trains and how it is evaluated."""

    name: str
    steps: int
    """Env steps of a single-task run."""
    multi_task_steps: int
    """Env steps of a multi-task run (all tasks of a robot in one agent)."""
    num_envs: int
    eval_every: int
    eval_episodes: int
    final_eval_episodes: int
    checkpoint_every: int
    cost_fraction: float
    """Runs of the ``cost`` plan train for this fraction of ``steps`` (throughput is what they measure)."""
    train_args: tuple[str, ...] = ()
    """Extra ``kgm3po train`` arguments of every run."""
    tiny: bool = False
    """Use each agent's smallest model (tests)."""
    cpus_per_run: float = 2.0
    """Cores one run occupies (its env workers), for Ray's scheduling."""


BUDGETS: dict[str, Budget] = {
    b.name: b
    for b in (
        Budget(
            "smoke",
            64,
            64,
            2,
            32,
            1,
            2,
            32,
            0.5,
            ("--set", "rollout=8", "--workers", "0", "--no-video", "--no-overlap"),
            True,
            1.0,
        ),
        Budget("cpu", 500_000, 500_000, 16, 50_000, 20, 50, 25_000, 0.04, ("--update-threads", "1", "--no-video")),
        Budget("paper", 400_000_000, 400_000_000, 64, 4_000_000, 20, 100, 1_000_000, 0.01),
    )
}
"""``smoke``: seconds per run (tests); ``cpu``: at most 500k env steps, about an hour per run on 2 cores;
``paper``: the reference's 400M env steps per run, for GPU or cluster users."""


@dataclass(frozen=True)
class Plan:
    """One experiment: tasks × (agent, obs) × noise levels × seeds."""

    name: str
    tasks: tuple[str, ...]
    agents: tuple[tuple[str, str], ...]
    """(agent, obs) pairs."""
    noise: tuple[str, ...] = ("",)
    """Graph noise levels (``""``: the default); only the noise plan crosses several."""
    cost: bool = False
    """Short runs that measure throughput."""
    evaluate_only: bool = False
    """Train nothing: evaluate finished runs on the ``novel`` split."""
    about: str = ""


@dataclass(frozen=True)
class Control:
    """One control of the graph: an agent with one switch beyond the frozen settings (none: the grid's own cell,
    the reference the others are read against), and how many seeds each task gets."""

    agent: str
    obs: str
    switch: str
    """A ``--set`` value (``""``: none); also how the report names the run's variant (``run_variant``)."""
    tag: str
    """The switch in run directory names (``kg-m3po-camera-kg-shell-pick-franka-static-s0``)."""
    takes_away: str
    """What the switch removes, in the controls table."""
    seeds: tuple[tuple[str, int], ...]
    """(task, seeds) the plan runs; a task not named is not run (the table still has the row)."""


CONTROL_TASKS = ("shell-pick", "pick-place")
"""Where the controls run: shell-pick (only memory finds the target) and pick-place (the grasped cube moves)."""
CONTROLS: tuple[Control, ...] = (
    Control("kg-m3po", "camera+kg", "", "", "nothing: the live graph, its edges, the GNN trained end to end",
            (("shell-pick", 3), ("pick-place", 3))),
    Control("kg-m3po", "camera+kg", "kg.updates=static", "static",
            "the updates: the reset's graph for the whole episode", (("shell-pick", 1), ("pick-place", 3))),
    Control("kg-m3po", "camera+kg", "kg.relations.enabled=False", "no-relations", "the edges: nodes only",
            (("shell-pick", 1),)),
    Control("kg-m3po", "camera+kg", "freeze_gnn=True", "frozen-gnn",
            "the GNN's training: frozen at its initialisation", (("shell-pick", 1),)),
    Control("kg-m3po", "camera+kg", "kg.source=ground_truth", "ground-truth", "perception: simulator boxes instead",
            ()),
    Control("m3po", "camera", "memory=gru", "gru", "the graph, for a GRU memory over the camera stream",
            (("shell-pick", 3),)),
    Control("m3po", "camera", "", "", "the graph and every memory", (("shell-pick", 3),)),
)  # fmt: skip
"""The controls of the graph and the runs the ``controls`` plan makes of them (``kgm3po reproduce controls``)."""

M3PO_PAIR = (("m3po", "camera"), ("kg-m3po", "camera+kg"))
ALL_PAIRS = M3PO_PAIR + tuple((a, o) for a in BASELINES for o in ("camera", "camera+kg"))
PLANS: dict[str, Plan] = {
    p.name: p
    for p in (
        Plan("single-task", TASK_ORDER, ALL_PAIRS, about="every task, M3PO vs KG-M3PO and the baselines × regimes"),
        Plan(
            "multi-task",
            ("all",),
            (
                ("m3po", "camera"),
                ("impala", "camera"),
                ("ppo", "camera"),
                ("sac", "camera"),
                ("tdmpc2", "camera"),
                ("dreamerv3", "camera"),
                ("kg-m3po", "camera+kg"),
            ),
            about="one agent on all tasks of a robot",
        ),
        Plan("po", PO_TASKS, M3PO_PAIR, about="the partially observable tasks, M3PO vs KG-M3PO"),
        Plan("noise", ("open-cabinet",), (("kg-m3po", "camera+kg"),), ("clean", "low", "high"), about="graph noise"),
        Plan("generalisation", (), (), evaluate_only=True, about="finished runs evaluated on the novel split"),
        Plan("cost", ("pick-cube",), ALL_PAIRS, cost=True, about="throughput and wall-clock per agent and regime"),
        Plan("controls", CONTROL_TASKS, M3PO_PAIR, about="what the graph's memory, updates, edges and training add"),
    )
}


@dataclass(frozen=True)
class RunSpec:
    """One training run of a plan; its directory name says what it is."""

    plan: str
    agent: str
    obs: str
    task: str
    robot: str
    seed: int
    budget: Budget
    steps: int
    noise: str = ""
    switch: str = ""
    """A control's ``--set`` value (``Control.switch``)."""
    tag: str = ""
    """The control's name in the directory name."""
    extra: tuple[str, ...] = field(default=(), compare=False)

    @property
    def frozen(self) -> dict[str, object]:
        """The agent settings frozen for this run's task (``train.frozen.FROZEN_BY_TASK``; mostly none)."""
        return frozen_by_task(self.agent, self.task).get("agent_config", {})

    @property
    def frozen_curriculum(self) -> str | None:
        """The curriculum preset frozen for this run's task (None: the trainer's default)."""
        return frozen_by_task(self.agent, self.task).get("curriculum")

    @property
    def frozen_reward_weights(self) -> dict[str, float]:
        """The training reward weights frozen for this run's task (``--reward-weight``; mostly none)."""
        return frozen_by_task(self.agent, self.task).get("reward_weights", {})

    @property
    def name(self) -> str:
        """What the run is; a task's frozen settings are part of it, so that a run made before they were frozen
        never stands for the cell (``kg-m3po-camera-kg-shell-pick-franka-cleared-starts-gamma0.95-s0``)."""
        noise = f"-noise-{self.noise}" if self.noise else ""
        frozen = f"-{self.frozen_curriculum}" if self.frozen_curriculum else ""
        frozen += "".join(f"-{k}{v}" for k, v in sorted({**self.frozen, **self.frozen_reward_weights}.items()))
        tag = f"-{self.tag}" if self.tag else ""
        return f"{self.agent}-{self.obs.replace('+', '-')}-{self.task}-{self.robot}{noise}{frozen}{tag}-s{self.seed}"

    def directory(self, out: Path) -> Path:
        return Path(out) / self.plan / self.name

    def train_args(self, run_dir: Path) -> list[str]:
        """``kgm3po train`` arguments of this run (without ``--resume``)."""
        b = self.budget
        args = ["train", "--agent", self.agent, "--task", self.task, "--robot", self.robot, "--seed", str(self.seed)]
        if self.agent not in ("m3po", "kg-m3po"):
            args += ["--obs", self.obs]
        args += ["--steps", str(self.steps), "--num-envs", str(b.num_envs), "--eval-every", str(b.eval_every)]
        args += ["--eval-episodes", str(b.eval_episodes), "--final-eval-episodes", str(b.final_eval_episodes)]
        args += ["--checkpoint-every", str(b.checkpoint_every), *b.train_args]
        if b.tiny:
            for value in TINY_AGENT_SETTINGS.get(self.agent, ()):
                args += ["--set", value]
        if self.frozen_curriculum:
            args += ["--curriculum", self.frozen_curriculum]
        for key, value in sorted(self.frozen.items()):
            args += ["--set", f"{key}={value}"]  # the cell's frozen settings (``train.frozen``)
        for term, weight in sorted(self.frozen_reward_weights.items()):
            args += ["--reward-weight", f"{term}={weight}"]
        if self.noise:
            args += ["--set", f"kg.noise={self.noise}"]
        if self.switch:
            args += ["--set", self.switch]
        return [*args, *self.extra, "--out", str(run_dir)]


def grid(
    plan: str,
    budget: str = "cpu",
    seeds: int = 3,
    robot: str = "franka",
    tasks: list[str] | None = None,
    agents: list[str] | None = None,
) -> list[RunSpec]:
    """The runs of ``plan`` at ``budget``: seeds ``0..seeds-1`` (for ``controls``, at most each control's own
    count), filtered by ``tasks`` and agent names."""
    if plan not in PLANS:
        raise unknown("plan", plan, PLANS)
    if budget not in BUDGETS:
        raise unknown("budget", budget, BUDGETS)
    if seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {seeds}")
    p, b = PLANS[plan], BUDGETS[budget]
    for name in agents or []:
        if name not in {a for a, _ in ALL_PAIRS}:
            raise unknown("agent", name, dict(ALL_PAIRS))
    for name in tasks or []:
        if name not in (*TASK_ORDER, "all"):
            raise unknown("task", name, TASK_ORDER)
    steps = b.multi_task_steps if p.tasks == ("all",) else b.steps
    if p.cost:
        steps = max(int(b.steps * b.cost_fraction), b.num_envs * 8)
    out = []
    if plan == "controls":
        for c in CONTROLS:
            for task, n in c.seeds:
                if (tasks and task not in tasks) or (agents and c.agent not in agents):
                    continue
                for seed in range(min(n, seeds)):
                    out.append(RunSpec(plan, c.agent, c.obs, task, robot, seed, b, steps, switch=c.switch, tag=c.tag))
        return out
    for task in p.tasks:
        if tasks and task not in tasks and not (task == "all" and tasks):
            continue
        for agent, obs in p.agents:
            if agents and agent not in agents:
                continue
            for noise in p.noise:
                for seed in range(seeds):
                    out.append(RunSpec(plan, agent, obs, task, robot, seed, b, steps, noise))
    return out
