"""``kgm3po reproduce``: run the missing and partial runs of a plan as Ray tasks, each one resumable.

Every run is a ``kgm3po train`` subprocess in its own directory ``OUT/<plan>/<run name>/``; a partial run
(config written, no final ``summary.json``) continues from its newest checkpoint with ``--resume``, so a
killed worker loses at most one checkpoint interval, and a finished run is skipped. Ray schedules the runs
by the cores each occupies (a local instance sized to this machine by default, ``--ray-address`` joins a
cluster). The child is tied to its Ray worker (it dies with it), so stopping ``reproduce`` (Ctrl-C or SIGTERM) stops
the runs, each keeping its last checkpoint.
The ``generalisation`` plan evaluates every finished run of ``OUT`` on the ``novel`` split instead. One grid
runs per ``OUT`` at a time (``grid_lock``), and a finished run counts for its cell wherever it lies under
``OUT`` (``locate``: runs of one cell made by another plan), unless its task was revised since it trained:
then the grid sets it aside under ``superseded/`` and trains the cell again.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from kgm3po.reproduce.plans import PLANS, RunSpec
from kgm3po.train.revisions import outdated
from kgm3po.train.run_dir import write_json

SUPERSEDED = "superseded"
"""Where, beside a plan's runs, the grid keeps the runs it trained again because their task was revised."""

SPS_2_CORES = {
    ("kg-m3po", "camera+kg"): 170.0,
    ("m3po", "camera"): 230.0,
    ("ppo", "camera"): 350.0,
    ("ppo", "camera+kg"): 250.0,
    ("sac", "camera"): 150.0,
    ("sac", "camera+kg"): 110.0,
    ("impala", "camera"): 300.0,
    ("impala", "camera+kg"): 220.0,
    ("tdmpc2", "camera"): 110.0,
    ("tdmpc2", "camera+kg"): 85.0,
    ("dreamerv3", "camera"): 110.0,
    ("dreamerv3", "camera+kg"): 85.0,
}
"""Training env-steps/s of one run alone on a 2-core machine, for the core-hour estimates of ``--dry-run``
where ``SPS_SIDE_BY_SIDE`` has no figure. Measured with ``benchmarks/bench_train.py`` where BENCHMARKS.md has
a figure, else scaled from the env throughput of the regime; an estimate, not a promise."""
SPS_SIDE_BY_SIDE = {
    ("kg-m3po", "open-cabinet"): 59.0,
    ("m3po", "open-cabinet"): 73.8,
    ("kg-m3po", "pick-cube"): 90.0,
    ("m3po", "pick-cube"): 117.4,
    ("kg-m3po", "pick-place"): 82.0,
    ("m3po", "pick-place"): 105.5,
    ("kg-m3po", "po-pick"): 84.6,
    ("m3po", "po-pick"): 103.7,
    ("kg-m3po", "po-pick-place"): 89.8,
    ("m3po", "po-pick-place"): 154.0,
    ("kg-m3po", "shell-pick"): 59.4,
    ("m3po", "shell-pick"): 86.7,
}
"""Measured training env-steps/s of the committed ``cpu``-budget runs, by (agent, task): the median over
seeds of runs made two side by side on 2 cores, so each held one core
(``python benchmarks/bench_grid_cost.py`` prints them; BENCHMARKS.md "Reproduction grid")."""
EVAL_OVERHEAD = 1.04
"""Elapsed time over training wall-clock of a ``cpu``-budget run (its evaluations): 1.02-1.06 in the grid's
logs."""
NOVEL_EPISODES = 50


LOCK_NAME = ".reproduce.lock"
"""The file under ``OUT`` a running grid holds locked (its pid and plan inside, for the refusal message)."""


class GridBusyError(RuntimeError):
    """Another ``kgm3po reproduce`` holds ``OUT``."""


@contextlib.contextmanager
def grid_lock(out: Path, plan: str) -> Iterator[None]:
    """Hold ``OUT``'s grid lock (an exclusive ``flock``, released when this process ends, however it ends);
    ``GridBusyError`` at once, naming the grid that holds it, when another process has it."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_NAME
    f = path.open("a+")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.seek(0)
        holder = f.read().strip() or "another process"
        f.close()
        msg = f"{out} is in use by a running grid ({holder}); wait for it or choose another --out"
        raise GridBusyError(msg) from None
    try:
        f.seek(0)
        f.truncate()
        f.write(f"kgm3po reproduce {plan}, pid {os.getpid()}, since {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
        f.flush()
        yield
    finally:
        fcntl.flock(f, fcntl.LOCK_UN)
        f.close()


def locate(spec: RunSpec, out: Path) -> Path:
    """The run's directory: its own under ``OUT/<plan>/`` unless that one is not done and a finished run of
    the same name lies elsewhere under ``OUT`` (the same cell made by another plan)."""
    own = spec.directory(out)
    if run_state(own) == "done" or not Path(out).is_dir():
        return own
    found = sorted(p for p in Path(out).glob(f"*/{spec.name}") if p != own and run_state(p) == "done")
    return found[0] if found else own


def run_state(run_dir: Path) -> str:
    """``done`` (final ``summary.json`` written), ``outdated`` (done, on a task revised since:
    ``train.revisions``), ``partial`` (a run was started there) or ``missing``."""
    if (run_dir / "summary.json").is_file():
        return "outdated" if outdated(run_dir) else "done"
    if (run_dir / "config.json").is_file():
        return "partial"
    return "missing"


def core_hours(spec: RunSpec) -> float:
    """Estimated core-hours of one run: at its (agent, task)'s measured throughput on one core of two
    (``SPS_SIDE_BY_SIDE``; a task without a figure: the agent's median there), else alone on 2 cores."""
    side = [v for (agent, _), v in SPS_SIDE_BY_SIDE.items() if agent == spec.agent]
    sps = SPS_SIDE_BY_SIDE.get((spec.agent, spec.task))
    if sps is None and side:
        sps = sorted(side)[len(side) // 2]
    if sps is not None:
        return spec.steps / sps * EVAL_OVERHEAD / 3600
    return spec.steps / SPS_2_CORES.get((spec.agent, spec.obs), 150.0) * 2 * EVAL_OVERHEAD / 3600


def dry_run(specs: list[RunSpec], out: Path) -> list[str]:
    """One line per run: state, estimated core-hours, directory; then the totals."""
    lines, todo, done = [], 0.0, 0
    for spec in specs:
        where = locate(spec, out)
        state = run_state(where)
        hours = core_hours(spec)
        done += state == "done"
        todo += 0.0 if state == "done" else hours
        lines.append(f"{state:8s} {hours:8.2f} core-h  {where}")
    lines.append(f"{len(specs)} runs: {done} done, {len(specs) - done} to run, about {todo:.1f} core-hours left "
                 f"(about {todo / 2:.1f} h two side by side on 2 cores)")  # fmt: skip
    return lines


def _die_with_parent() -> None:
    """In the child: get SIGKILL when the Ray worker that started it exits (Linux prctl PR_SET_PDEATHSIG)."""
    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)


def train_subprocess(args: list[str], log: Path) -> dict[str, Any]:
    """Run ``kgm3po <args>`` with its output in ``log``; returns the exit code and the last stderr line."""
    log.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with log.open("a") as f:
        proc = subprocess.run(
            [sys.executable, "-m", "kgm3po.cli.main", *args],
            stdout=f,
            stderr=subprocess.STDOUT,
            preexec_fn=_die_with_parent,
            check=False,
        )
    tail = ""
    if proc.returncode:
        text = log.read_text(errors="replace").strip().splitlines()
        tail = text[-1] if text else ""
    return {"returncode": proc.returncode, "seconds": time.perf_counter() - t0, "last_line": tail}


def set_aside(run_dir: Path) -> Path:
    """Move an outdated run to ``superseded/<name>.<tasks and revisions>`` beside it (kept, never deleted), so
    that its cell is trained again in its place; returns where it went."""
    label = "-".join(f"{t}-r{old}" for t, (old, _) in sorted(outdated(run_dir).items()))
    dest = run_dir.parent / SUPERSEDED / f"{run_dir.name}.{label}"
    dest.parent.mkdir(parents=True, exist_ok=True)
    if dest.exists():
        raise FileExistsError(f"{dest} exists already: move it away before the grid sets {run_dir.name} aside")
    run_dir.rename(dest)
    log = run_dir.parent / f"{run_dir.name}.log"
    if log.is_file():
        log.rename(dest.parent / f"{dest.name}.log")
    return dest


def _task_args(spec: RunSpec, out: Path) -> list[str]:
    run_dir = spec.directory(out)
    if run_state(run_dir) == "outdated":
        set_aside(run_dir)
    args = spec.train_args(run_dir)
    return [*args, "--resume"] if run_state(run_dir) == "partial" else args


def run_grid(
    specs: list[RunSpec],
    out: Path,
    ray_address: str | None = None,
    max_parallel: int | None = None,
    report: Callable[[str], None] = print,
) -> list[str]:
    """Run every run of ``specs`` that is not done, as Ray tasks; one progress line per finished run.
    Returns the names of the runs that failed. Refused at once (``GridBusyError``) while another grid runs on
    ``out``."""
    out = Path(out).resolve()  # Ray workers need not share this process's working directory
    with grid_lock(out, specs[0].plan if specs else "?"):
        return _run_grid(specs, out, ray_address, max_parallel, report)


def _run_grid(
    specs: list[RunSpec], out: Path, ray_address: str | None, max_parallel: int | None, report: Callable[[str], None]
) -> list[str]:
    import ray

    from kgm3po.train.ray_collect import NORMAL_PRIORITY

    todo = [s for s in specs if run_state(locate(s, out)) != "done"]
    for s in specs:
        if s not in todo:
            report(f"skip     {s.name} (done in {locate(s, out).parent.name}/)")
    if not todo:
        return []

    def stop(signum: int, frame: Any) -> None:  # SIGTERM (a job manager, kill) stops the grid as Ctrl-C does
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)
    started = False
    if not ray.is_initialized():
        if ray_address:
            ray.init(address=ray_address, log_to_driver=False, logging_level="WARNING")
        else:
            ray.init(address="local", num_cpus=os.cpu_count() or 1, include_dashboard=False, log_to_driver=False,
                     logging_level="WARNING")  # fmt: skip
        started = True
    failed: list[str] = []
    try:
        cpus = float(ray.cluster_resources().get("CPU", 1.0))
        need = min(todo[0].budget.cpus_per_run, cpus)
        if max_parallel:  # the user's cap wins: that many runs share the cores
            need = min(need, cpus / max_parallel)
        # at niceness 0: a run must not starve beside other jobs on the machine
        remote = ray.remote(num_cpus=need, max_retries=0, runtime_env=NORMAL_PRIORITY)(train_subprocess)
        limit = max_parallel or max(int(cpus // need), 1)
        pending: dict[Any, RunSpec] = {}
        queue, finished = list(todo), 0
        while queue or pending:
            while queue and len(pending) < limit:
                spec = queue.pop(0)
                log = spec.directory(out).parent / f"{spec.name}.log"
                pending[remote.remote(_task_args(spec, out), log)] = spec
            ready, _ = ray.wait(list(pending), num_returns=1)
            spec = pending.pop(ready[0])
            finished += 1
            try:
                res = ray.get(ready[0])
            except ray.exceptions.RayError as exc:
                res = {"returncode": -1, "seconds": 0.0, "last_line": str(exc).splitlines()[0]}
            report(_progress_line(spec, out, res, finished, len(todo)))
            if res["returncode"] or run_state(spec.directory(out)) != "done":
                failed.append(spec.name)
    finally:
        if started:
            ray.shutdown()
        signal.signal(signal.SIGTERM, previous)
    return failed


def _progress_line(spec: RunSpec, out: Path, res: dict[str, Any], k: int, n: int) -> str:
    summary = spec.directory(out) / "summary.json"
    if res["returncode"] == 0 and summary.is_file():
        s = json.loads(summary.read_text())
        return (
            f"[{k}/{n}] done     {spec.name}: success {s['success']:.2f}, final score {s['final_score']:.0f}, "
            f"{res['seconds']:.0f} s"
        )
    return f"[{k}/{n}] failed   {spec.name} (exit {res['returncode']}): {res['last_line']}"


def evaluate_novel(out: Path, report: Callable[[str], None] = print, episodes: int = NOVEL_EPISODES) -> list[str]:
    """The ``generalisation`` plan: every finished run under ``out`` evaluated on the ``novel`` split into
    ``eval-novel.json`` (skipped where it exists). Returns the runs that failed."""
    failed = []
    runs = sorted(p.parent for p in Path(out).rglob("summary.json"))
    for k, run in enumerate(runs, 1):
        target = run / "eval-novel.json"
        if target.is_file():
            report(f"skip     {run.name} (evaluated)")
            continue
        proc = subprocess.run(
            [sys.executable, "-m", "kgm3po.cli.main", "eval", "--run", str(run), "--split", "novel",
             "--episodes", str(episodes), "--json"],
            capture_output=True, text=True, check=False,
        )  # fmt: skip
        if proc.returncode:
            failed.append(run.name)
            report(f"[{k}/{len(runs)}] failed   {run.name}: {proc.stderr.strip().splitlines()[-1:]}")
            continue
        res = json.loads(proc.stdout)
        write_json(target, res)
        report(f"[{k}/{len(runs)}] done     {run.name}: novel success {res['success_rate']:.2f}")
    return failed


__all__ = [
    "PLANS",
    "GridBusyError",
    "core_hours",
    "dry_run",
    "evaluate_novel",
    "grid_lock",
    "locate",
    "run_grid",
    "run_state",
]
