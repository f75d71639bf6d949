"""The reproduction grid: plans expand as declared, smoke runs go through a local Ray instance, finished
runs are skipped, a killed grid resumes, and the report is rebuilt byte for byte from compact results."""

from __future__ import annotations

import filecmp
import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from kgm3po.reproduce.grid import (
    EVAL_OVERHEAD,
    SPS_SIDE_BY_SIDE,
    GridBusyError,
    _task_args,
    core_hours,
    dry_run,
    grid_lock,
    locate,
    run_state,
    set_aside,
)
from kgm3po.reproduce.plans import PLANS, grid
from kgm3po.tasks import task_class
from kgm3po.train.revisions import outdated_label, task_revisions
from tests.train.processes import descendants, is_ray, wait_gone

SMOKE = ["single-task", "--budget", "smoke", "--seeds", "1", "--tasks", "pick-cube", "--agents", "m3po,kg-m3po"]


def test_plans_expand_to_the_declared_grid():
    runs = grid("single-task", "cpu", seeds=3)
    assert len(runs) == 6 * 12 * 3 and {r.steps for r in runs} == {500_000}  # 6 tasks × 12 (agent, obs) pairs
    assert len({r.name for r in runs}) == len(runs)
    noise = grid("noise", "cpu", seeds=3)
    assert sorted({r.noise for r in noise}) == ["clean", "high", "low"] and len(noise) == 9
    assert "kg.noise=clean" in noise[0].train_args(Path("x"))
    assert {r.task for r in grid("multi-task", "smoke", seeds=1)} == {"all"}
    assert [r.agent for r in grid("po", "smoke", seeds=1, tasks=["po-pick"])] == ["m3po", "kg-m3po"]
    assert set(PLANS) == {"single-task", "multi-task", "po", "noise", "generalisation", "cost", "controls"}
    with pytest.raises(ValueError, match="unknown budget 'huge'; valid budgets: smoke, cpu, paper"):
        grid("po", "huge")


def test_the_controls_plan_runs_each_switch_on_its_tasks_and_seeds():
    runs = grid("controls", "cpu", seeds=3)
    count = Counter((r.task, r.agent, r.tag) for r in runs)
    assert count == {
        ("shell-pick", "kg-m3po", ""): 3, ("pick-place", "kg-m3po", ""): 3,
        ("shell-pick", "kg-m3po", "static"): 1, ("pick-place", "kg-m3po", "static"): 3,
        ("shell-pick", "kg-m3po", "no-relations"): 1, ("shell-pick", "kg-m3po", "frozen-gnn"): 1,
        ("shell-pick", "m3po", "gru"): 3, ("shell-pick", "m3po", ""): 3,
    }  # fmt: skip
    assert len({r.name for r in runs}) == len(runs) == 18
    single = {r.name: r.train_args(Path("x")) for r in grid("single-task", "cpu", seeds=3)}
    for r in runs:  # a switch travels as a --set value; a run without one is the single-task grid's own cell
        args = r.train_args(Path("x"))
        assert (r.switch in args) if r.switch else (args == single.get(r.name))
        assert (f"-{r.tag}-s" in r.name) == bool(r.tag)
    assert len(grid("controls", "cpu", seeds=1, tasks=["pick-place"])) == 2


def test_dry_run_reports_state_and_core_hours(tmp_path: Path):
    specs = grid("po", "cpu", seeds=1)
    (specs[0].directory(tmp_path)).mkdir(parents=True)
    (specs[0].directory(tmp_path) / "config.json").write_text("{}")
    lines = dry_run(specs, tmp_path)
    assert lines[0].startswith("partial") and lines[1].startswith("missing") and "core-h" in lines[0]
    assert lines[-1].startswith("6 runs: 0 done, 6 to run, about")  # 3 PO tasks × {M3PO, KG-M3PO}
    assert run_state(tmp_path / "nowhere") == "missing"
    one = {(s.agent, s.task): s for s in grid("single-task", "cpu", seeds=1)}
    measured = SPS_SIDE_BY_SIDE[("kg-m3po", "pick-cube")]  # one core of two, at the measured throughput
    assert core_hours(one[("kg-m3po", "pick-cube")]) == pytest.approx(500_000 / measured * EVAL_OVERHEAD / 3600)
    assert core_hours(one[("sac", "pick-cube")]) > 0  # no side-by-side figure: alone on 2 cores


def test_a_finished_run_counts_wherever_it_lies_under_out(tmp_path: Path):
    (spec,) = [s for s in grid("single-task", "cpu", seeds=1, tasks=["shell-pick"], agents=["kg-m3po"])]
    elsewhere = tmp_path / "po" / spec.name
    elsewhere.mkdir(parents=True)
    (elsewhere / "config.json").write_text("{}")
    assert locate(spec, tmp_path) == spec.directory(tmp_path)  # a partial run elsewhere is not this cell's
    (elsewhere / "summary.json").write_text("{}")
    assert locate(spec, tmp_path) == elsewhere and dry_run([spec], tmp_path)[0].startswith("done")


def test_a_run_of_a_revised_task_is_set_aside_and_its_cell_trained_again(tmp_path: Path):
    (spec,) = grid("po", "cpu", seeds=1, tasks=["shell-pick"], agents=["kg-m3po"])
    run = spec.directory(tmp_path)
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"agent": "kg-m3po", "task": "shell-pick"}))
    (run / "summary.json").write_text("{}")
    (run / "settings.json").write_text("{}")  # written before runs recorded revisions: revision 1
    assert task_class("shell-pick").revision > 1 and run_state(run) == "outdated"
    assert dry_run([spec], tmp_path)[0].startswith("outdated")
    assert outdated_label(run) == f"task shell-pick r1 (now r{task_class('shell-pick').revision})"
    args = _task_args(spec, tmp_path)
    moved = tmp_path / "po" / "superseded" / f"{spec.name}.shell-pick-r1"
    assert (moved / "summary.json").is_file() and not run.exists() and "--resume" not in args
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"agent": "kg-m3po", "task": "shell-pick"}))
    (run / "summary.json").write_text("{}")
    (run / "settings.json").write_text(json.dumps({"task_revisions": task_revisions(["shell-pick"])}))
    assert run_state(run) == "done" and locate(spec, tmp_path) == run
    with pytest.raises(FileExistsError, match="move it away"):
        (run / "settings.json").write_text("{}")
        set_aside(run)


def test_a_second_grid_on_the_same_out_is_refused_at_once(tmp_path: Path):
    with grid_lock(tmp_path, "single-task"):
        proc = subprocess.Popen(
            [sys.executable, "-c", "from pathlib import Path; from kgm3po.reproduce.grid import grid_lock\n"
             f"with grid_lock(Path({str(tmp_path)!r}), 'po'): pass"],
            stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        _, err = proc.communicate(timeout=60)
        assert proc.returncode != 0 and "GridBusyError" in err and "kgm3po reproduce single-task, pid" in err
        # flock: a second open file of this process is refused too
        with pytest.raises(GridBusyError, match="in use by a running grid"), grid_lock(tmp_path, "po"):
            pass
    with grid_lock(tmp_path, "po"):  # released with the first grid
        pass


def _interruptible() -> None:
    """In the child: Ctrl-C's default action. A suite started as a background job inherits SIGINT ignored, and
    Python then installs no KeyboardInterrupt handler, so the interrupt below would be lost."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _reproduce(out: Path, *extra: str, kill_when=None) -> tuple[int, str, dict[int, str]]:
    """Run ``kgm3po reproduce``, watching its process tree; ``kill_when(out)`` true sends it SIGINT."""
    log = out.parent / f"reproduce-{time.monotonic_ns()}.txt"
    with log.open("w") as f:
        proc = subprocess.Popen(
            [sys.executable, "-m", "kgm3po.cli.main", "reproduce", *SMOKE, "--out", str(out), *extra],
            stdout=f,
            stderr=subprocess.STDOUT,
            preexec_fn=_interruptible,
        )
        seen: dict[int, str] = {}
        deadline = time.time() + 600
        while proc.poll() is None and time.time() < deadline:
            seen.update(descendants(proc.pid))
            if kill_when is not None and kill_when(out):
                proc.send_signal(signal.SIGINT)
                kill_when = None
            time.sleep(0.2)
        proc.wait(timeout=60)
    return proc.returncode, log.read_text(), seen


def test_smoke_grid_runs_on_ray_skips_done_runs_resumes_and_reports(tmp_path: Path):
    out = tmp_path / "grid"
    first = grid("single-task", "smoke", seeds=1, tasks=["pick-cube"], agents=["m3po"])[0].directory(out)
    # killed once the first run has a checkpoint: its runs stop with it, nothing of Ray is left
    rc, text, seen = _reproduce(out, kill_when=lambda o: any((first / "checkpoints").glob("ckpt_*.pt")))
    assert rc != 0 and "run again to resume" in text, text[-2000:]
    assert any(is_ray(c) for c in seen.values()), "no Ray process was started"
    assert not wait_gone(seen), "processes left behind after the interrupt"
    assert run_state(first) == "partial"
    rc, text, seen = _reproduce(out)
    assert rc == 0, text[-3000:]
    assert text.count("done ") == 2 and "m3po-camera-pick-cube-franka-s0: success" in text
    assert not wait_gone(seen)
    summary = (first / "summary.json").read_text()
    assert '"final_score"' in summary and '"core_hours"' in summary and '"commit"' in summary
    rc, text, _ = _reproduce(out)
    assert rc == 0 and text.count("skip ") == 2, text[-2000:]
    # a run still in progress (config and metrics, no final evaluation) is neither reported nor exported
    partial = out / "single-task" / "m3po-camera-pick-place-franka-s0"
    partial.mkdir()
    (partial / "config.json").write_text((first / "config.json").read_text().replace('"pick-cube"', '"pick-place"'))
    (partial / "metrics.csv").write_text((first / "metrics.csv").read_text().replace("pick-cube", "pick-place"))
    # the report from compact copies equals the one from the run directories
    compact, a, b = tmp_path / "compact", tmp_path / "report-a", tmp_path / "report-b"
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    for args in (
        ["report", str(out), "--out", str(a), "--export", str(compact)],
        ["report", str(compact), "--out", str(b)],
    ):
        proc = subprocess.run([sys.executable, "-m", "kgm3po.cli.main", *args], capture_output=True, text=True, env=env)
        assert proc.returncode == 0, proc.stderr[-2000:]
    kept = compact / "single-task" / first.name
    assert not (compact / "single-task" / partial.name).exists()
    assert (kept / "summary.json").is_file() and not (kept / "checkpoints").exists()
    assert sorted(p.name for p in compact.rglob("*.pt")) == ["policy.pt", "policy.pt"]  # weights only, one per run
    scalars = json.loads((kept / "scalars.json").read_text())
    assert any(tag.startswith("eval/pick-cube/stage/") for tag in scalars), sorted(scalars)
    # --partial also copies a run that has not finished, as far as it got
    export = ["report", str(out), "--out", str(tmp_path / "r"), "--export", str(tmp_path / "with-partial"), "--partial"]
    rc = subprocess.run([sys.executable, "-m", "kgm3po.cli.main", *export], capture_output=True, text=True)
    assert rc.returncode == 0, rc.stderr[-2000:]
    assert (tmp_path / "with-partial" / "single-task" / partial.name / "metrics.csv").is_file()
    replay = subprocess.run([sys.executable, "-m", "kgm3po.cli.main", "eval", "--run", str(kept), "--episodes", "1",
                             "--json"], capture_output=True, text=True)  # fmt: skip
    assert replay.returncode == 0 and '"success_rate"' in replay.stdout, replay.stderr[-2000:]
    names = sorted(p.name for p in a.iterdir())
    assert "report.md" in names and "index.html" in names and "report.tex" in names
    assert names == sorted(p.name for p in b.iterdir())
    _, mismatch, errors = filecmp.cmpfiles(a, b, names, shallow=False)
    assert not mismatch and not errors, mismatch
    md = (a / "report.md").read_text()
    assert "| pick-place | 24 | FO | m3po | not run |" in md and "(n=1)" in md


def test_mean_ci_of_several_seeds_is_a_bootstrap_interval_around_the_mean():
    from kgm3po.report.build import mean_ci

    assert mean_ci([5.0]) == (5.0, 5.0, 5.0)
    m, lo, hi = mean_ci([1.0, 3.0])
    assert m == 2.0 and lo == 1.0 and hi == 3.0  # two seeds: the bootstrap means span the two values
    m, lo, hi = mean_ci([0.0, 1.0, 2.0, 3.0, 10.0])
    assert m == 3.2 and 0.0 <= lo < m < hi <= 10.0 and mean_ci([0.0, 1.0, 2.0, 3.0, 10.0]) == (m, lo, hi)
