"""``kgm3po report``: the reference's tables and curves from run directories or committed compact results.

A run is any directory holding ``config.json``, ``metrics.csv`` and its final evaluation (``eval.json`` or
``summary.json``; ``eval-novel.json`` where present); a run still in progress is left out. Runs are grouped
by (agent, obs, task, robot, graph noise) and pool only like with like: a run whose training settings differ
from the grid's frozen ones (``train.frozen.frozen_for``: curriculum, reward-weight, agent or graph overrides) is shown
apart, its agent labelled with the settings that differ (``run_variant``), and so is a run of a task revised
since it trained (``train.revisions``). A cell's figure is the mean over
its seeds with a 95 % bootstrap interval, and aggregates over tasks are rliable's IQM, mean and optimality
gap with stratified-bootstrap intervals, plus the probability that camera+kg improves on camera. Every cell
says its n; a cell with no run says ``not run``. The output (Markdown, LaTeX, CSV, PNG, ``index.html``)
depends only on the runs, so regenerating it from the same files gives the same bytes. Protocol:
docs/architecture.md §9.
"""

from __future__ import annotations

import csv
import html
import io
import json
from collections import Counter, defaultdict
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from rliable import library as rly
from rliable import metrics

from kgm3po.agents import agent_config
from kgm3po.knowledge.config import kg_config
from kgm3po.reproduce.plans import BASELINES, CONTROL_TASKS, CONTROLS
from kgm3po.tasks import TASK_ORDER, task_class
from kgm3po.train.frozen import frozen_for
from kgm3po.train.revisions import outdated_label
from kgm3po.train.run_dir import load_config, read_json
from kgm3po.train.run_log import read_metrics
from kgm3po.train.summary import run_summary
from kgm3po.train.trainer import SHAPINGS, training_reward_weights

THRESHOLD = 600.0
BOOTSTRAP_REPS = 2000
PAIR = (("m3po", "camera"), ("kg-m3po", "camera+kg"))
COMPACT_FILES = (
    "config.json",
    "settings.json",
    "metrics.csv",
    "eval.json",
    "summary.json",
    "eval-novel.json",
    "demos.json",
)
"""What a committed result keeps of a run directory besides ``scalars.json`` and ``policy.pt`` (no checkpoints, no
TensorBoard event files)."""


@dataclass
class Run:
    path: Path
    agent: str
    obs: str
    task: str
    robot: str
    seed: int
    noise: str
    rows: list[dict[str, Any]]
    summary: dict[str, Any] = field(default_factory=dict)
    novel: dict[str, Any] | None = None
    variant: str = ""
    """The training settings that differ from the trainer's defaults (``run_variant``)."""

    @property
    def label(self) -> str:
        """The agent, with the settings that differ from the grid's frozen ones where they do."""
        main = frozen_variant(self.agent, self.task)
        return self.agent if self.variant == main else f"{self.agent} [{self.variant or 'trainer defaults'}]"

    @property
    def group(self) -> tuple[str, str, str, str, str]:
        return self.label, self.obs, self.task, self.robot, self.noise


def run_variant(cfg: dict[str, Any]) -> str:
    """The training settings of a run's ``config.json`` that differ from the trainer's defaults, as
    ``key=value`` joined by ``, `` (empty: none): the curriculum, agent overrides, graph overrides other than
    the noise level (a table of its own), the shaping whose weights the run has, and reward weights beyond it
    (``trainer.training_reward_weights``)."""
    parts = [] if cfg.get("curriculum", "default") == "default" else [f"curriculum={cfg['curriculum']}"]
    overrides = cfg.get("agent_config") or {}
    try:
        built, default = agent_config(cfg["agent"], overrides), agent_config(cfg["agent"], {})
    except (ValueError, TypeError, KeyError):
        built = default = None
    if built is not None:  # an override equal to the default changes nothing
        mine, base = _flat(asdict(built)), _flat(asdict(default))
        parts += [f"{k}={v}" for k, v in sorted(mine.items()) if base.get(k) != v]
    graph = {k: v for k, v in (cfg.get("kg") or {}).items() if k != "noise"}
    if graph:  # as the settings built, so that two spellings of one switch are one variant
        try:
            mine, base = _flat(asdict(kg_config(graph))), _flat(asdict(kg_config(None)))
            parts += [f"kg.{k}={v}" for k, v in sorted(mine.items()) if base.get(k) != v]
        except (ValueError, TypeError, KeyError):
            parts += [f"kg.{k}={v}" for k, v in sorted(graph.items())]
    gamma = getattr(built, "gamma", None)
    tasks = list(TASK_ORDER) if cfg.get("task") == "all" else [cfg.get("task", "")]
    weights = cfg.get("reward_weights") or {}
    if gamma is not None and tasks[0] in TASK_ORDER:  # weights of a named shaping are named by it
        base = training_reward_weights(gamma, tasks)
        for shaping in SHAPINGS[1:]:
            named = training_reward_weights(gamma, tasks, shaping)
            if all(weights.get(k) == v for k, v in named.items()):
                base = named
                parts.append(f"shaping={shaping}")
                break
        parts += [f"reward.{k}={v}" for k, v in sorted(weights.items()) if base.get(k) != v]
    return ", ".join(parts)


def _flat(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested config as ``dotted.key: value``."""
    out: dict[str, Any] = {}
    for k, v in tree.items():
        out |= _flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v}
    return out


def frozen_variant(agent: str, task: str) -> str:
    """``run_variant`` of a run at the grid's frozen settings of its cell (``train.frozen.frozen_for``)."""
    return run_variant({"agent": agent, "task": task, **frozen_for(agent, task)})


def finished(run: Path) -> bool:
    """The run wrote its final evaluation (a run in progress has neither file)."""
    return (run / "summary.json").is_file() or (run / "eval.json").is_file()


def load_runs(paths: list[Path]) -> list[Run]:
    """Every run directory at or below ``paths`` (sorted, so the report does not depend on the walk)."""
    dirs = sorted({p.parent for root in paths for p in Path(root).rglob("config.json")} | {
        Path(root) for root in paths if (Path(root) / "config.json").is_file()
    })  # fmt: skip
    runs = []
    for d in dirs:
        if not (d / "metrics.csv").is_file() or not finished(d):
            continue
        cfg = load_config(d)
        rows = read_metrics(d)
        if not rows:
            continue
        summary = read_json(d / "summary.json") if (d / "summary.json").is_file() else {}
        if summary and "resumed_from" not in summary and (d / "eval.json").is_file():  # written before it had one
            summary["resumed_from"] = read_json(d / "eval.json").get("resumed_from", [])
        if not summary:
            per_task = run_summary(d, THRESHOLD)
            final = read_json(d / "eval.json") if (d / "eval.json").is_file() else {}
            summary = {"success": final.get("success_rate"), "tasks": per_task, "wall_s": final.get("wall_s"),
                       "resumed_from": final.get("resumed_from", [])}  # fmt: skip
        novel = read_json(d / "eval-novel.json") if (d / "eval-novel.json").is_file() else None
        noise = (cfg.get("kg") or {}).get("noise", "clean") if cfg.get("obs") == "camera+kg" else ""
        runs.append(
            Run(d, cfg["agent"], cfg.get("obs", ""), cfg["task"], cfg["robot"], int(cfg["seed"]), noise, rows,
                summary, novel, ", ".join(filter(None, (run_variant(cfg), outdated_label(d)))))
        )  # fmt: skip
    return runs


# ---------------------------------------------------------------- statistics
def mean_ci(values: list[float]) -> tuple[float, float, float]:
    """Mean and its 95 % bootstrap interval over seeds (rliable, fixed seed: the same input, the same output)."""
    x = np.asarray(values, dtype=float).reshape(-1, 1)
    if len(x) == 1:
        v = float(x[0, 0])
        return v, v, v
    np.random.seed(0)
    point, ci = rly.get_interval_estimates({"x": x}, metrics.aggregate_mean, reps=BOOTSTRAP_REPS)
    lo, hi = np.ravel(ci["x"])  # rliable gives the interval as a (2, 1) array for one metric
    return float(point["x"]), float(lo), float(hi)


def aggregates(matrix: np.ndarray) -> dict[str, tuple[float, float, float]]:
    """IQM, mean and optimality gap of a (runs × tasks) matrix of scores in [0, 1], stratified bootstrap."""

    def fn(x: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x), metrics.aggregate_optimality_gap(x)])

    np.random.seed(0)
    point, ci = rly.get_interval_estimates({"a": matrix}, fn, reps=BOOTSTRAP_REPS)
    names = ("iqm", "mean", "optimality_gap")
    return {n: (float(point["a"][i]), float(ci["a"][0][i]), float(ci["a"][1][i])) for i, n in enumerate(names)}


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """P(X > Y) of two (runs × tasks) score matrices with its stratified-bootstrap interval."""
    np.random.seed(0)
    point, ci = rly.get_interval_estimates(
        {"p": (x, y)}, metrics.probability_of_improvement, reps=BOOTSTRAP_REPS
    )  # fmt: skip
    return float(point["p"]), float(np.ravel(ci["p"])[0]), float(np.ravel(ci["p"])[1])


def _fmt(stat: tuple[float, float, float] | None, n: int, scale: float = 1.0, digits: int = 0) -> str:
    if stat is None or n == 0:
        return "not run"
    m, lo, hi = (v * scale for v in stat)
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}] (n={n})"


# ---------------------------------------------------------------- tables
Table = tuple[str, list[str], list[list[str]]]
"""(title, header, rows) of one report table."""


def _by_group(runs: list[Run]) -> dict[tuple[str, str, str, str, str], list[Run]]:
    groups: dict[tuple[str, str, str, str, str], list[Run]] = defaultdict(list)
    for r in runs:
        groups[r.group].append(r)
    return groups


def _task_stat(runs: list[Run], task: str, key: str) -> list[float]:
    out = []
    for r in runs:
        if key == "success":
            v = r.summary.get("success")
            out += [] if v is None else [100.0 * float(v)]
        else:
            v = (r.summary.get("tasks") or {}).get(task, {}).get(key)
            out += [] if v is None else [float(v)]
    return out


def horizon_table(runs: list[Run], robot: str) -> Table:
    """Per task: Succ (%), Final, AUC, Steps-to-600 of M3PO and KG-M3PO (the reference's main table)."""
    groups = _by_group(runs)
    steps_key = f"steps_to_{THRESHOLD:.0f}"
    header = ["task", "horizon", "obs", "agent", "Succ. %", "Final", "AUC", f"Steps to {THRESHOLD:.0f}"]
    rows = []
    for task in TASK_ORDER:
        cls = task_class(task)
        for agent, obs in PAIR:
            cell = groups.get((agent, obs, task, robot, "clean" if obs == "camera+kg" else ""), [])
            row = [task, str(cls.horizon), "PO" if cls.partially_observable else "FO", agent]
            for key in ("success", "final_score", "auc"):
                vals = _task_stat(cell, task, key)
                row.append(_fmt(mean_ci(vals) if vals else None, len(vals)))
            reached = _task_stat(cell, task, steps_key)
            if not cell:
                row.append("not run")
            elif not reached:
                row.append(f"N/A (0 of {len(cell)} reached)")
            else:
                row.append(f"{_fmt(mean_ci(reached), len(reached))}, {len(reached)} of {len(cell)} reached")
            rows.append(row)
    return f"Short- and long-horizon performance, {robot} (mean [95 % CI] over seeds)", header, rows


def _score_matrix(cells: dict[str, list[Run]]) -> np.ndarray | None:
    """(seeds × tasks) final scores / 1000 over the tasks with runs, the same number of seeds per task."""
    n = min((len(v) for v in cells.values()), default=0)
    if n == 0:
        return None
    cols = [[float(r.summary["tasks"][t]["final_score"]) / 1000 for r in sorted(v, key=lambda r: r.seed)[:n]]
            for t, v in sorted(cells.items())]  # fmt: skip
    return np.array(cols).T


def aggregate_table(runs: list[Run], robot: str) -> tuple[Table, dict[tuple[str, str], np.ndarray]]:
    """rliable aggregates of every (agent, obs) over the single tasks it ran, and P(camera+kg > camera)."""
    groups = _by_group(r for r in runs if r.task != "all" and r.noise in ("", "clean"))  # type: ignore[arg-type]
    pairs = sorted({(a, o) for a, o, _, rb, _ in groups if rb == robot})
    mats: dict[tuple[str, str], np.ndarray] = {}
    rows = []
    for agent, obs in pairs:
        cells = {t: g for (a, o, t, rb, _), g in groups.items() if (a, o, rb) == (agent, obs, robot)}
        mat = _score_matrix(cells)
        if mat is None:
            continue
        mats[(agent, obs)] = mat
        agg = aggregates(mat)
        rows.append([agent, obs, str(mat.shape[1]), str(mat.shape[0]),
                     *(_fmt(agg[k], mat.size, 1000.0) for k in ("iqm", "mean", "optimality_gap"))])  # fmt: skip
    header = ["agent", "obs", "tasks", "seeds", "IQM", "mean", "optimality gap"]
    return (f"Aggregate final score over tasks, {robot} (rliable, stratified bootstrap)", header, rows), mats


def improvement_table(mats: dict[tuple[str, str], np.ndarray], robot: str) -> Table:
    rows = []
    for (kg_agent, kg_obs), (cam_agent, cam_obs) in [
        (("kg-m3po", "camera+kg"), ("m3po", "camera")),
        *(((a, "camera+kg"), (a, "camera")) for a in BASELINES),
    ]:
        x, y = mats.get((kg_agent, kg_obs)), mats.get((cam_agent, cam_obs))
        if x is None or y is None or x.shape[1] != y.shape[1]:
            continue
        n = min(len(x), len(y))
        rows.append([f"{kg_agent} ({kg_obs})", f"{cam_agent} ({cam_obs})",
                     _fmt(probability_of_improvement(x[:n], y[:n]), n, 1.0, 2)])  # fmt: skip
    return f"Probability of improvement of camera+kg over camera, {robot}", ["X", "Y", "P(X > Y)"], rows


def noise_table(runs: list[Run]) -> Table:
    groups = _by_group([r for r in runs if r.agent == "kg-m3po" and r.task == "open-cabinet"])
    rows = []
    for noise in ("clean", "low", "high"):
        for robot in sorted({r.robot for r in runs}) or ["franka"]:
            cell = groups.get(("kg-m3po", "camera+kg", "open-cabinet", robot, noise), [])
            succ, fin = _task_stat(cell, "open-cabinet", "success"), _task_stat(cell, "open-cabinet", "final_score")
            rows.append([noise, robot, _fmt(mean_ci(succ) if succ else None, len(succ)),
                         _fmt(mean_ci(fin) if fin else None, len(fin))])  # fmt: skip
    return "Graph-noise ablation, KG-M3PO on open-cabinet", ["noise", "robot", "Succ. %", "Final"], rows


def generalisation_table(runs: list[Run]) -> Table:
    rows = []
    for (agent, obs, task, robot, _), cell in sorted(_by_group([r for r in runs if r.novel]).items()):
        train = [100 * float(r.summary["success"]) for r in cell if r.summary.get("success") is not None]
        novel = [100 * float(r.novel["success_rate"]) for r in cell if r.novel]
        rows.append([agent, obs, task, robot, _fmt(mean_ci(train) if train else None, len(train)),
                     _fmt(mean_ci(novel) if novel else None, len(novel))])  # fmt: skip
    return "Generalisation: success on the train and novel splits", ["agent", "obs", "task", "robot", "train %",
                                                                     "novel %"], rows  # fmt: skip


def stage_table(runs: list[Run]) -> Table:
    """Per task and cell: the share of final-evaluation episodes that reached each of the task's stages, mean
    over the seeds whose evaluation recorded stages, and the share that ended by the task's failure (an object
    off the table; "–" where no seed's evaluation recorded it)."""
    rows = []
    for (agent, obs, task, robot, noise), cell in sorted(_by_group(runs).items()):
        if task not in TASK_ORDER:
            continue
        shares = [s for r in cell if (s := (r.summary.get("stages") or {}).get(task))]
        if not shares:
            continue
        names = [s.name for s in task_class(task).stages]
        cells = " · ".join(f"{n} {np.mean([s.get(n, 0.0) for s in shares]):.2f}" for n in names)
        failed = [f for r in cell if (f := (r.summary.get("failures") or {}).get(task)) is not None]
        rows.append([task, agent, obs if not noise or noise == "clean" else f"{obs} ({noise})", robot,
                     str(len(shares)), cells, f"{np.mean(failed):.2f}" if failed else "–"])  # fmt: skip
    header = [
        "task",
        "agent",
        "obs",
        "robot",
        "n",
        "episodes reaching each stage (final evaluation)",
        "ended by failure",
    ]
    return "Where runs get stuck: stages reached", header, rows


def controls_table(runs: list[Run]) -> Table:
    """Per control task and robot, each control's success and final score (mean [95 % CI], n seeds): what the
    graph's memory, its updates, its edges and its training each add (docs/architecture.md §5)."""
    rows = []
    clean = [r for r in runs if r.noise in ("", "clean")]  # the noise ablation has its own table
    for task in CONTROL_TASKS:
        for robot in sorted({r.robot for r in runs}) or ["franka"]:
            for c in CONTROLS:
                agent, obs, extra = c.agent, c.obs, c.switch
                key = (agent, obs, task, robot, ", ".join(p for p in (frozen_variant(agent, task), extra) if p))
                cell = [r for r in clean if (r.agent, r.obs, r.task, r.robot, r.variant) == key]
                succ, fin = _task_stat(cell, task, "success"), _task_stat(cell, task, "final_score")
                label = f"{agent} [{extra}]" if extra else agent
                rows.append([task, robot, label, c.takes_away, _fmt(mean_ci(succ) if succ else None, len(succ)),
                             _fmt(mean_ci(fin) if fin else None, len(fin))])  # fmt: skip
    header = ["task", "robot", "agent", "takes away", "Succ. %", "Final"]
    return "Controls: what each part of the graph adds", header, rows


def provenance_line(runs: list[Run]) -> str:
    """The commits, MuJoCo versions and machines of the runs a report is made of."""

    def values(get: Any) -> str:
        found = sorted({str(v) for r in runs if (v := get(r.summary))})
        missing = sum(1 for r in runs if not get(r.summary))
        return ", ".join(found + ([f"unrecorded ({missing})"] if missing else [])) or "none"

    mujoco = values(lambda s: ((s.get("provenance") or {}).get("packages") or {}).get("mujoco"))
    return (f"Provenance: commits {values(lambda s: s.get('commit'))}; MuJoCo {mujoco}; machines "
            f"{values(lambda s: s.get('machine'))}.")  # fmt: skip


ALONE_CPU_SHARE = 1.2
"""A run without a recorded ``shared`` ran alone when its CPU time exceeds this multiple of its elapsed time (one
run uses more than a core of a 2-core machine; two side by side about one each)."""


def company(summary: dict) -> str | None:
    """Whether a run had the machine to itself: ``"shared"`` / ``"alone"`` as recorded (``summary.json``
    ``shared``), else ``"alone"`` where its CPU time says so, else None (not known)."""
    if summary.get("shared") is not None:
        return "shared" if summary["shared"] else "alone"
    cpu, elapsed = summary.get("cpu_hours"), summary.get("elapsed_s")
    if cpu is not None and elapsed and cpu * 3600 > ALONE_CPU_SHARE * elapsed:
        return "alone"
    return None


def cost_table(runs: list[Run]) -> Table:
    """Per cell: the mean training wall-clock of the runs that were not resumed (a resumed run's is its last
    segment's; they are named in the last column), the mean elapsed time and measured CPU-hours over every
    segment (``train.cost``) of the runs that recorded them, env-steps/s, and which runs shared the machine
    (``company``)."""
    rows, sps = [], defaultdict(list)
    for (agent, obs, task, robot, _), group in sorted(_by_group(runs).items()):
        cell = [r for r in group if not r.summary.get("resumed_from")]
        resumed = len(group) - len(cell)
        wall = [float(r.summary.get("wall_s") or 0) for r in cell]
        elapsed = [float(r.summary["elapsed_s"]) / 3600 for r in group if r.summary.get("elapsed_s") is not None]
        cpu = [float(r.summary["cpu_hours"]) for r in group if r.summary.get("cpu_hours") is not None]
        rate = [float(r.summary["steps_per_s"]) for r in cell if r.summary.get("steps_per_s")]
        sps[(agent, obs)] += rate
        ran = Counter(company(r.summary) or "not recorded" for r in group)
        rows.append([agent, obs, task, robot, str(len(cell)), f"{np.mean(wall):.0f}" if cell else "n/a",
                     f"{np.mean(elapsed):.2f} (n={len(elapsed)})" if elapsed else "n/a",
                     f"{np.mean(cpu):.2f} (n={len(cpu)})" if cpu else "n/a", f"{np.mean(rate):.0f}" if rate else "n/a",
                     ", ".join(f"{n} {k}" for k, n in sorted(ran.items())),
                     f"{resumed} resumed" if resumed else ""])  # fmt: skip
    for agent in BASELINES:
        cam, kg = sps.get((agent, "camera")), sps.get((agent, "camera+kg"))
        if cam and kg:
            slower = f"{np.mean(cam) / np.mean(kg):.2f}× slower"
            rows.append([agent, "kg / camera", "", "", "", "", "", "", slower, "", ""])
    cam, kg = sps.get(("m3po", "camera")), sps.get(("kg-m3po", "camera+kg"))
    if cam and kg:
        rows.append(["kg-m3po / m3po", "", "", "", "", "", "", "", f"{np.mean(cam) / np.mean(kg):.2f}× slower", "", ""])
    header = ["agent", "obs", "task", "robot", "n", "wall s", "elapsed h", "CPU-h", "env-steps/s", "ran", "left out"]
    return "Cost per run (training wall-clock, elapsed and measured CPU time, throughput, company)", header, rows


# ---------------------------------------------------------------- curves
def curve_plot(runs: list[Run], task: str, robot: str, out: Path) -> Path | None:
    """Normalised score vs env steps for every (agent, obs) on one task: IQM over seeds, 95 % band."""
    groups = {k: v for k, v in _by_group(runs).items() if k[2] == task and k[3] == robot and k[4] in ("", "clean")}
    if not groups:
        return None
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for (agent, obs, *_), cell in sorted(groups.items()):
        steps = sorted({r["step"] for run in cell for r in run.rows if (r.get("task") or run.task) in (task, "all")})
        curves = []
        for run in cell:
            by_step = {r["step"]: float(r["normalized_score"]) for r in run.rows if (r.get("task") or task) == task}
            curves.append([by_step.get(s, np.nan) for s in steps])
        mat = np.array(curves)
        ok = ~np.isnan(mat).any(axis=0)
        if not ok.any():
            continue
        xs, mat = np.array(steps)[ok], mat[:, ok] / 1000
        np.random.seed(0)
        point, ci = rly.get_interval_estimates(  # evaluation points as rliable's "tasks": one IQM per point
            {"c": mat}, lambda x: np.array([metrics.aggregate_iqm(x[:, [j]]) for j in range(x.shape[1])]), reps=200
        )
        line = ax.plot(xs, point["c"] * 1000, label=f"{agent} ({obs}), n={len(cell)}")[0]
        ax.fill_between(xs, ci["c"][0] * 1000, ci["c"][1] * 1000, color=line.get_color(), alpha=0.2)
    ax.set(xlabel="env steps", ylabel="normalised score (IQM)", ylim=(-10, 1010), title=f"{task} / {robot}")
    return _save(fig, ax, out)


def profile_plot(mats: dict[tuple[str, str], np.ndarray], robot: str, out: Path) -> Path | None:
    """rliable performance profiles: the fraction of runs whose final score exceeds τ, with 95 % bands."""
    if not mats:
        return None
    taus = np.linspace(0.0, 1.0, 41)
    scores = {f"{a} ({o})": m for (a, o), m in sorted(mats.items())}
    np.random.seed(0)
    dists, cis = rly.create_performance_profile(scores, taus, reps=BOOTSTRAP_REPS // 4)
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for name in scores:
        line = ax.plot(taus * 1000, dists[name], label=f"{name}, {scores[name].size} runs")[0]
        ax.fill_between(taus * 1000, cis[name][0], cis[name][1], color=line.get_color(), alpha=0.2)
    ax.set(xlabel="final normalised score τ", ylabel="fraction of runs with score > τ", ylim=(-0.02, 1.02),
           title=f"Performance profiles, {robot}")  # fmt: skip
    return _save(fig, ax, out)


def _save(fig: Any, ax: Any, out: Path) -> Path:
    """Grid, legend, and a PNG without a software / date stamp (so the same runs give the same bytes)."""
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=100, metadata={"Software": None})
    plt.close(fig)
    return out


# ---------------------------------------------------------------- output
def _markdown(table: Table) -> str:
    title, header, rows = table
    lines = [f"### {title}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows] or ["| " + " | ".join(["no runs"] * len(header)) + " |"]
    return "\n".join(lines) + "\n"


def _latex(table: Table) -> str:
    title, header, rows = table

    def esc(s: str) -> str:
        return s.replace("%", r"\%").replace("_", r"\_").replace("&", r"\&").replace("×", r"$\times$")

    lines = [r"\begin{table}[t]", r"\centering\scriptsize", rf"\caption{{{esc(title)}}}",
             r"\begin{tabular}{" + "l" * len(header) + "}", r"\toprule", " & ".join(map(esc, header)) + r" \\",
             r"\midrule", *(" & ".join(map(esc, r)) + r" \\" for r in rows), r"\bottomrule", r"\end{tabular}",
             r"\end{table}"]  # fmt: skip
    return "\n".join(lines) + "\n"


def _csv(table: Table) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(table[1])
    w.writerows(table[2])
    return buf.getvalue()


def build_report(paths: list[Path], out: Path) -> dict[str, Any]:
    """Write the report of the runs under ``paths`` to ``out``; returns what it holds."""
    runs = load_runs(paths)
    out.mkdir(parents=True, exist_ok=True)
    robots = sorted({r.robot for r in runs}) or ["franka"]
    tables: list[tuple[str, Table]] = []
    plots = []
    for robot in robots:
        tables.append((f"horizon-{robot}", horizon_table(runs, robot)))
        agg, mats = aggregate_table(runs, robot)
        tables += [(f"aggregate-{robot}", agg), (f"improvement-{robot}", improvement_table(mats, robot))]
        png = profile_plot(mats, robot, out / f"profiles-{robot}.png")
        if png is not None:
            plots.append(png.name)
    tables += [("noise", noise_table(runs)), ("generalisation", generalisation_table(runs)), ("cost", cost_table(runs))]
    tables += [("stages", stage_table(runs)), ("controls", controls_table(runs))]
    for robot in robots:
        for task in (*TASK_ORDER, "all"):
            png = curve_plot(runs, task, robot, out / f"curve-{task}-{robot}.png")
            if png is not None:
                plots.append(png.name)
    md = [f"# Reproduction report\n\n{len(runs)} runs. Cells: mean [95 % CI] (n seeds); `not run` = no run yet.\n",
          provenance_line(runs) + "\n"]  # fmt: skip
    for name, table in tables:
        md.append(_markdown(table))
        (out / f"{name}.csv").write_text(_csv(table))
    md += [f"![{p}]({p})\n" for p in plots]
    (out / "report.md").write_text("\n".join(md))
    (out / "report.tex").write_text("\n".join(_latex(t) for _, t in tables))
    body = "".join(f"<h3>{html.escape(t[0])}</h3>{_html_table(t)}" for _, t in tables)
    body += "".join(f'<figure><img src="{p}"><figcaption>{p}</figcaption></figure>' for p in plots)
    (out / "index.html").write_text(f"<!doctype html><meta charset=utf-8><title>kgm3po report</title>"
                                    f"<h1>Reproduction report</h1><p>{len(runs)} runs.</p>{body}\n")  # fmt: skip
    index = {"runs": len(runs), "tables": [n for n, _ in tables], "plots": plots}
    (out / "report.json").write_text(json.dumps(index, indent=1) + "\n")
    return index


def _html_table(table: Table) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in table[1])
    rows = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in table[2])
    return f"<table border=1 cellpadding=3><tr>{head}</tr>{rows}</table>"


def export_compact(runs_root: Path, dest: Path, policies: bool = True, partial: bool = False) -> list[Path]:
    """Copy the compact files of every finished run under ``runs_root`` to ``dest`` (same relative layout),
    its TensorBoard series as ``scalars.json`` (``report.scalars``) and, with ``policies``, its trained weights
    (``policy.pt``, no optimiser: 2-3 MB for M3PO and KG-M3PO), so that every committed cell replays. A run
    still in progress is left out (its cell stays ``not run`` until it finishes) unless ``partial``: then it
    is copied as far as it got, with its latest checkpoint's weights (a lever stopped early)."""
    from kgm3po.report.scalars import SCALARS_NAME, write_scalars
    from kgm3po.train.trainer import POLICY_NAME, export_policy

    written = []
    for cfg in sorted(Path(runs_root).rglob("config.json")):
        run = cfg.parent
        if not (finished(run) or partial):
            continue
        target = Path(dest) / run.relative_to(runs_root)
        target.mkdir(parents=True, exist_ok=True)
        for name in COMPACT_FILES:
            if (run / name).is_file():
                (target / name).write_bytes((run / name).read_bytes())
        write_scalars(run, target / SCALARS_NAME)
        if policies:
            if (run / "checkpoints").is_dir() and any((run / "checkpoints").iterdir()):
                export_policy(run, target / POLICY_NAME)
            elif (run / POLICY_NAME).is_file():
                (target / POLICY_NAME).write_bytes((run / POLICY_NAME).read_bytes())
        written.append(target)
    return written
