"""The real ``kgm3po train`` / ``kgm3po eval`` CLI on tiny budgets: run directory, resume after SIGKILL,
corrupted checkpoints, config mismatches."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from kgm3po.train.checkpoint import load_checkpoint

FAST = ["--workers", "0", "--set", "rollout=8", "--set", "size=tiny", "--update-threads", "1", "--no-overlap"]
"""Tiny-run settings; overlapped collection is left to ``test_overlap.py`` (Ray's start-up would dominate)."""
TINY = ["--num-envs", "2", "--eval-episodes", "1", *FAST]


def kgm3po(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-m", "kgm3po.cli.main", *args], capture_output=True, text=True, timeout=900)
    if check:
        assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


@pytest.mark.parametrize("agent", ["kg-m3po", "m3po"])
def test_train_then_eval(tmp_path: Path, agent: str, cli):
    run = tmp_path / agent
    out = kgm3po(
        "train",
        "--agent",
        agent,
        "--steps",
        "32",
        "--eval-every",
        "16",
        "--checkpoint-every",
        "16",
        "--final-eval-episodes",
        "2",
        "--out",
        str(run),
        *TINY,
    ).stdout
    assert f"results in {run}" in out
    for name in ("config.json", "metrics.csv", "eval.json", "eval.mp4"):
        assert (run / name).is_file(), name
    assert list((run / "tensorboard").iterdir()) and len(list((run / "checkpoints").glob("ckpt_*.pt"))) == 2
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["agent"] == agent and cfg["obs"] == ("camera+kg" if agent == "kg-m3po" else "camera")
    tree = json.loads((run / "settings.json").read_text())  # every setting, defaults filled in
    assert tree["agent"]["size"] == "tiny" and tree["agent"]["rollout"] == 8 and tree["agent"]["plan"]["horizon"] >= 1
    assert (tree["graph"] is not None) == (agent == "kg-m3po") and tree["run"]["steps"] == 32
    assert tree["env"]["reward_weights"] == cfg["reward_weights"] and tree["curriculum"]
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    assert [r["step"] for r in rows] == ["16", "32"] and set(rows[0]) >= {"step", "return", "success", "seed"}
    summary = json.loads((run / "eval.json").read_text())
    assert summary["step"] == 32 and summary["tasks"]["pick-cube"]["episodes"] == 2
    assert list(summary["tasks"]["pick-cube"]["stages"]) == ["reach", "grasp", "lift"]  # share per stage
    record = json.loads((run / "summary.json").read_text())
    assert record["stages"]["pick-cube"] == summary["tasks"]["pick-cube"]["stages"]
    assert record["failures"]["pick-cube"] == summary["tasks"]["pick-cube"]["failure_rate"] in (0.0, 0.5, 1.0)
    assert record["provenance"]["packages"]["mujoco"] == tree["provenance"]["packages"]["mujoco"]
    shares = summary["time_shares"]  # env stepping, acting, planning, updates
    assert set(shares) == {"env", "act", "plan", "update"} and abs(sum(shares.values()) - 1) < 0.01
    assert shares["plan"] > 0 and json.loads((run / "summary.json").read_text())["time_shares"] == shares
    code, err = cli("train", "--agent", agent, "--steps", "32", "--out", str(run), *TINY)
    assert code == 2 and "--resume" in err  # an existing run is never overwritten
    ev = json.loads(kgm3po("eval", "--run", str(run), "--episodes", "1", "--json").stdout)
    assert {"success_rate", "mean_return", "normalized_score"} <= set(ev) and 0 <= ev["normalized_score"] <= 1000


def kill_after_two_checkpoints(args: list[str], ckpts: Path) -> list[int]:
    """Start ``kgm3po *args`` on a budget it cannot reach, SIGKILL it once ``ckpts`` holds two checkpoints
    (or after 300 s); the saved checkpoints' steps, ascending (at least one)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "kgm3po.cli.main", *args, "--steps", "1000000"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 300
    while time.time() < deadline and len(list(ckpts.glob("ckpt_*.pt"))) < 2:
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    saved = sorted(int(p.stem.split("_")[1]) for p in ckpts.glob("ckpt_*.pt"))
    assert saved, "no checkpoint before the kill"
    return saved


def test_resume_after_sigkill_and_corrupted_checkpoint(tmp_path: Path, cli):
    run = tmp_path / "run"
    args = [
        "train",
        "--agent",
        "kg-m3po",
        "--eval-every",
        "1000",
        "--checkpoint-every",
        "16",
        "--final-eval-episodes",
        "1",
        "--no-video",
        "--out",
        str(run),
        *TINY,
    ]
    ckpts = run / "checkpoints"
    saved = kill_after_two_checkpoints(args, ckpts)
    end = saved[-1] + 32
    args += ["--steps", str(end)]
    # a kill mid-write can leave a partial temp file: resume must ignore it
    (ckpts / f".ckpt_{end}.pt.k1ll3d.tmp").write_bytes(b"partial")
    # resuming with another config is refused
    code, err = cli(*[a if a != "kg-m3po" else "m3po" for a in args], "--resume")
    assert code == 2 and "agent" in err and len(err.strip().splitlines()) == 1
    kgm3po(*args, "--resume")
    summary = json.loads((run / "eval.json").read_text())
    assert summary["step"] == end and summary["resumed_from"] == [saved[-1]]  # lost < one checkpoint interval
    before = load_checkpoint(ckpts / f"ckpt_{saved[-1]:010d}.pt")["spent"]  # the killed segment's cost so far
    spent = summary["spent"]  # both segments: the first's from the checkpoint, plus this one's
    assert before["wall_s"] > 0 and spent["wall_s"] == pytest.approx(before["wall_s"] + summary["wall_s"], abs=0.02)
    assert spent["cpu_s"] > before["cpu_s"] > 0 and spent["elapsed_s"] > spent["wall_s"]
    record = json.loads((run / "summary.json").read_text())
    assert record["cpu_hours"] == round(spent["cpu_s"] / 3600, 3) and record["resumed_from"] == [saved[-1]]
    assert spent["others_cpu_s"] >= before["others_cpu_s"] >= 0 and record["shared"] in (True, False)
    assert json.loads((run / "config.json").read_text())["steps"] == end
    # a corrupted newest checkpoint gives one clear line naming the file
    newest = sorted(ckpts.glob("ckpt_*.pt"))[-1]
    newest.write_bytes(newest.read_bytes()[:1000])
    res = kgm3po(*args, "--resume", check=False)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and newest.name in lines[0], res.stderr


def test_multi_task_training_evaluates_every_task(tmp_path: Path):
    run = tmp_path / "mt"
    kgm3po(
        "train",
        "--task",
        "all",
        "--agent",
        "m3po",
        "--steps",
        "40",
        "--eval-every",
        "1000",
        "--final-eval-episodes",
        "1",
        "--no-video",
        "--out",
        str(run),
        "--num-envs",
        "6",
        *FAST,
    )
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    tasks = ["pick-cube", "pick-place", "open-cabinet", "po-pick", "po-pick-place", "shell-pick"]
    assert [r["task"] for r in rows] == tasks
    summary = json.loads((run / "eval.json").read_text())
    assert set(summary["tasks"]) == {r["task"] for r in rows}


def test_training_envs_weight_the_level_terms_by_the_agents_discount_unless_overridden():
    from kgm3po.train.trainer import LEVEL_SHARE, TrainConfig

    for agent, gamma in (("ppo", 0.8), ("kg-m3po", 0.8), ("sac", 0.99)):
        w = TrainConfig(agent=agent).reward_weights
        assert w["proximity"] == w["holding"] == pytest.approx(LEVEL_SHARE * 10 * (1 - gamma) / 2)
        assert (w["proximity"] + w["holding"]) / (1 - gamma) < 10  # hovering forever stays below succeeding
    assert TrainConfig(agent="ppo", agent_config={"gamma": 0.9}).reward_weights["proximity"] == pytest.approx(0.25)
    cfg = TrainConfig(reward_weights={"proximity": 0.0, "collision": -0.05})
    assert cfg.reward_weights == {"proximity": 0.0, "holding": 0.5, "collision": -0.05}
    assert TrainConfig(**{**vars(cfg)}).reward_weights == cfg.reward_weights  # a resumed config is unchanged
    staged = TrainConfig(task="pick-place", shaping="staged")
    assert staged.reward_weights == {"proximity": 0.5, "holding": 0.0, "events": 0.0, "staged": 0.5}
    assert TrainConfig(**{**vars(staged)}).reward_weights == staged.reward_weights
    with pytest.raises(ValueError, match="unknown shaping 'dense'; valid shapings: levels, staged"):
        TrainConfig(shaping="dense")


def test_task_slots_are_recorded_and_bounded():
    from kgm3po.tasks import TASK_ORDER
    from kgm3po.train.trainer import TrainConfig

    assert TrainConfig().task_slots == len(TASK_ORDER)  # fixed when the run is made, written to config.json
    assert TrainConfig(task="pick-place", task_slots=2).task_slots == 2
    assert TrainConfig(task="all", task_slots=3).tasks == list(TASK_ORDER[:3])
    with pytest.raises(ValueError, match=r"task_slots must be in 2\.\.") as err:
        TrainConfig(task="pick-place", task_slots=1)
    assert len(str(err.value).splitlines()) == 1


def test_a_run_made_before_task_slots_resumes_and_replays_with_five(tmp_path: Path):
    run = tmp_path / "old"
    args = ["train", "--agent", "m3po", "--eval-every", "16", "--checkpoint-every", "16", "--no-video",
            "--final-eval-episodes", "1", "--out", str(run), *TINY]  # fmt: skip
    kgm3po(*args, "--steps", "16")
    cfg = json.loads((run / "config.json").read_text())
    del cfg["task_slots"]  # as written before the field existed, by networks with five task slots
    from kgm3po.train.checkpoint import load_checkpoint, save_checkpoint

    for ckpt in (run / "checkpoints").glob("ckpt_*.pt"):
        state = load_checkpoint(ckpt)
        weights = state["agent"]["model"]
        six = weights["task_emb.weight"].shape
        weights["task_emb.weight"] = weights["task_emb.weight"][:5]
        for moments in state["agent"]["optim"]["state"].values():  # Adam's moments of that weight too
            for k, v in moments.items():
                if getattr(v, "shape", None) == six:
                    moments[k] = v[:5]
        save_checkpoint(ckpt, state)
    (run / "config.json").write_text(json.dumps(cfg))
    kgm3po(*args, "--steps", "32", "--resume")
    assert json.loads((run / "config.json").read_text())["task_slots"] == 5
    ev = json.loads(kgm3po("eval", "--run", str(run), "--episodes", "1", "--json").stdout)
    assert 0 <= ev["normalized_score"] <= 1000


def test_stop_at_success_ends_training_at_the_first_evaluation_that_reaches_it(tmp_path: Path):
    from kgm3po.train.trainer import TrainConfig, train

    agent_config = {"rollout": 8, "size": "tiny"}
    common = dict(agent="m3po", num_envs=2, workers=0, eval_episodes=1, final_eval_episodes=1, video=False)
    cfg = TrainConfig(steps=160, eval_every=16, update_threads=1, overlap=False, agent_config=agent_config, **common)
    cfg.stop_at_success = 0.0  # every evaluation reaches it
    run = train(cfg, out=tmp_path / "stop", progress=False)
    steps = [int(r["step"]) for r in csv.DictReader((run / "metrics.csv").open())]
    assert steps == [16, 16]  # the periodic evaluation that stopped it, then the final one
    assert json.loads((run / "eval.json").read_text())["step"] == 16
    with pytest.raises(ValueError, match="stop_at_success"):
        TrainConfig(stop_at_success=1.5)


def test_the_graph_ablations_and_the_memory_train_evaluate_and_resume(tmp_path: Path):
    """``kg.updates=static``, ``kg.relations=none``, ``freeze_gnn=true`` and ``memory=gru`` together: recorded
    in settings.json (so the report keeps such runs apart), trained, resumed and evaluated through the real CLI."""
    run = tmp_path / "ablations"
    switches = ["--set", "kg.updates=static", "--set", "kg.relations=none", "--set", "freeze_gnn=true"]
    switches += ["--set", "memory=gru"]
    args = ["train", "--agent", "kg-m3po", "--checkpoint-every", "16", "--no-video", "--out", str(run), *switches]
    kgm3po(*args, "--steps", "32", *TINY)
    tree = json.loads((run / "settings.json").read_text())
    assert tree["graph"]["updates"] == "static" and tree["graph"]["relations"]["enabled"] is False
    assert tree["agent"]["freeze_gnn"] is True and tree["agent"]["memory"] == "gru"
    kgm3po(*args, "--steps", "48", "--resume", *TINY)
    summary = json.loads((run / "eval.json").read_text())
    assert summary["step"] == 48 and summary["resumed_from"] == [32]
    ev = json.loads(kgm3po("eval", "--run", str(run), "--episodes", "1", "--json").stdout)
    assert 0 <= ev["normalized_score"] <= 1000


def test_a_run_learning_from_demonstrations_plays_the_experts_episodes_and_replays_them_on_resume(tmp_path: Path):
    """``demo_episodes`` / ``demo_coef``: the trainer plays the scripted expert before training, records how many
    episodes succeeded in demos.json, the update logs its imitation loss, and a resume plays the same ones."""
    run = tmp_path / "demos"
    demo = ["--set", "demo_episodes=2", "--set", "demo_coef=0.1", "--set", "demo_batch=4"]
    args = ["train", "--agent", "kg-m3po", "--checkpoint-every", "16", "--no-video", "--out", str(run), *demo]
    kgm3po(*args, "--steps", "32", *TINY)
    first = json.loads((run / "demos.json").read_text())
    assert first["episodes"] == 2 and first["successful"] >= 1 and first["transitions"] >= 5
    from kgm3po.report.scalars import read_scalars

    assert read_scalars(run, ("train/demo_loss",))["train/demo_loss"]
    kgm3po(*args, "--steps", "48", "--resume", *TINY)
    assert json.loads((run / "demos.json").read_text()) == first
    assert json.loads((run / "eval.json").read_text())["resumed_from"] == [32]
    from kgm3po.report.build import export_compact

    (exported,) = export_compact(tmp_path, tmp_path / "compact", policies=False)
    assert json.loads((exported / "demos.json").read_text()) == first


def test_settings_record_the_revision_of_each_task_trained_on():
    from kgm3po.tasks import TASK_ORDER, task_class
    from kgm3po.train.trainer import TrainConfig

    assert TrainConfig(task="shell-pick").settings_tree()["task_revisions"] == {"shell-pick": 2}
    assert TrainConfig(task="all").settings_tree()["task_revisions"] == {t: task_class(t).revision for t in TASK_ORDER}


def test_settings_record_the_frozen_defaults_and_what_a_run_departs_from():
    from kgm3po.train.frozen import FROZEN_ON
    from kgm3po.train.trainer import TrainConfig

    assert TrainConfig().settings_tree()["frozen"] == {"on": FROZEN_ON, "differs": []}
    staged = TrainConfig(shaping="staged", kg={"updates": "static"}).settings_tree()["frozen"]["differs"]
    assert staged == ["shaping", "reward_weights", "kg"]
    assert TrainConfig(agent="m3po", agent_config={"memory": "gru"}).settings_tree()["frozen"]["differs"] == [
        "agent_config"
    ]


def test_a_task_s_frozen_agent_settings_reach_the_grid_the_report_and_the_departures(monkeypatch):
    """A setting frozen for one task (``FROZEN_BY_TASK``) is passed by the grid's runs of that task, counts as
    that cell's main variant in the report, and a run of the task without it departs from the frozen defaults;
    other tasks and the baselines are untouched."""
    from kgm3po.report.build import frozen_variant
    from kgm3po.reproduce.plans import grid
    from kgm3po.train import frozen
    from kgm3po.train.trainer import TrainConfig

    monkeypatch.setitem(frozen.FROZEN_BY_TASK, "shell-pick", {"agent_config": {"gamma": 0.95}})
    specs = {(r.agent, r.task): r for r in grid("single-task", "cpu", seeds=1)}
    runs = {cell: r.train_args(Path("x")) for cell, r in specs.items()}
    assert specs[("kg-m3po", "shell-pick")].name == "kg-m3po-camera-kg-shell-pick-franka-gamma0.95-s0"
    assert specs[("kg-m3po", "pick-cube")].name == "kg-m3po-camera-kg-pick-cube-franka-s0"
    assert "gamma=0.95" in runs[("kg-m3po", "shell-pick")] and "gamma=0.95" in runs[("m3po", "shell-pick")]
    assert "gamma=0.95" not in runs[("kg-m3po", "pick-cube")] and "gamma=0.95" not in runs[("ppo", "shell-pick")]
    assert frozen_variant("kg-m3po", "shell-pick") == "gamma=0.95" and frozen_variant("kg-m3po", "pick-cube") == ""
    at_frozen = TrainConfig(task="shell-pick", agent_config={"gamma": 0.95}).settings_tree()
    assert at_frozen["frozen"]["differs"] == [] and at_frozen["env"]["reward_weights"]["holding"] == 0.125
    assert TrainConfig(task="shell-pick").settings_tree()["frozen"]["differs"] == ["agent_config"]
    assert TrainConfig(task="pick-cube").settings_tree()["frozen"]["differs"] == []


def test_po_pick_place_trains_at_its_frozen_consistency_weight_and_records_when_it_was_frozen():
    """The one task-level setting frozen today: po-pick-place's M3PO agents train at consistency weight 2 (the
    grid passes it and names the cells by it), ``settings.json`` records the date beside the global one, and a
    po-pick-place run at the agent's default weight departs; the baselines and other tasks are untouched."""
    from kgm3po.reproduce.plans import grid
    from kgm3po.train.frozen import FROZEN_BY_TASK_ON, FROZEN_ON
    from kgm3po.train.trainer import TrainConfig

    specs = {(r.agent, r.task): r for r in grid("single-task", "cpu", seeds=1)}
    spec = specs[("kg-m3po", "po-pick-place")]
    assert spec.name == "kg-m3po-camera-kg-po-pick-place-franka-consistency_coef2.0-s0"
    assert "consistency_coef=2.0" in specs[("m3po", "po-pick-place")].train_args(Path("x"))
    assert "consistency_coef=2.0" not in specs[("tdmpc2", "po-pick-place")].train_args(Path("x"))
    assert "consistency_coef=2.0" not in specs[("kg-m3po", "po-pick")].train_args(Path("x"))
    kept = TrainConfig(agent="m3po", task="po-pick-place", agent_config={"consistency_coef": 2}).settings_tree()
    on = FROZEN_BY_TASK_ON["po-pick-place"]
    assert kept["frozen"] == {"on": FROZEN_ON, "task_on": on, "differs": []}
    assert TrainConfig(task="po-pick-place").settings_tree()["frozen"]["differs"] == ["agent_config"]
    assert "task_on" not in TrainConfig(task="po-pick").settings_tree()["frozen"]


def _frozen_grid(monkeypatch, task: str, cell: dict) -> dict:
    """The ``single-task`` grid's runs by (agent, task), with ``cell`` frozen for ``task`` (``FROZEN_BY_TASK``)."""
    from kgm3po.reproduce.plans import grid
    from kgm3po.train import frozen

    monkeypatch.setitem(frozen.FROZEN_BY_TASK, task, cell)
    return {(r.agent, r.task): r for r in grid("single-task", "cpu", seeds=1)}


def test_a_task_s_frozen_curriculum_reaches_the_grid_the_report_and_the_departures(monkeypatch):
    """A curriculum frozen for one task beside agent settings: the grid's runs of that task pass both and are
    named by both, the report counts that variant as the cell's, and a run without the curriculum departs."""
    from kgm3po.report.build import frozen_variant
    from kgm3po.train import frozen
    from kgm3po.train.trainer import TrainConfig

    specs = _frozen_grid(monkeypatch, "shell-pick", {"curriculum": "cleared-starts", "agent_config": {"gamma": 0.95}})
    spec = specs[("kg-m3po", "shell-pick")]
    assert spec.name == "kg-m3po-camera-kg-shell-pick-franka-cleared-starts-gamma0.95-s0"
    args = spec.train_args(Path("x"))
    assert args[args.index("--curriculum") + 1] == "cleared-starts" and "gamma=0.95" in args
    assert "--curriculum" not in specs[("kg-m3po", "pick-cube")].train_args(Path("x"))
    assert frozen_variant("kg-m3po", "shell-pick") == "curriculum=cleared-starts, gamma=0.95"
    kept = TrainConfig(task="shell-pick", curriculum="cleared-starts", agent_config={"gamma": 0.95})
    assert kept.settings_tree()["frozen"]["differs"] == []
    assert TrainConfig(task="shell-pick", agent_config={"gamma": 0.95}).settings_tree()["frozen"]["differs"] == [
        "curriculum"
    ]
    monkeypatch.setitem(frozen.FROZEN_BY_TASK, "shell-pick", {"shaping": "staged"})
    with pytest.raises(ValueError, match="sets shaping; allowed: curriculum, agent_config, reward_weights"):
        frozen.frozen_for("kg-m3po", "shell-pick")


def test_a_task_s_frozen_reward_weight_reaches_the_grid_the_report_and_the_departures(monkeypatch):
    """A training reward weight frozen for one task with its curriculum: the grid's runs of that task pass it as
    ``--reward-weight`` and are named by it, the report counts that variant as the cell's, and a run of the task
    without the weight departs from the frozen settings in ``reward_weights``."""
    from kgm3po.report.build import frozen_variant
    from kgm3po.train.trainer import TrainConfig

    specs = _frozen_grid(monkeypatch, "pick-place", {"curriculum": "carry-starts", "reward_weights": {"release": 0.5}})
    spec = specs[("kg-m3po", "pick-place")]
    assert spec.name == "kg-m3po-camera-kg-pick-place-franka-carry-starts-release0.5-s0"
    args = spec.train_args(Path("x"))
    assert args[args.index("--reward-weight") + 1] == "release=0.5"
    assert "--reward-weight" not in specs[("kg-m3po", "pick-cube")].train_args(Path("x"))
    assert "--reward-weight" not in specs[("ppo", "pick-place")].train_args(Path("x"))
    assert frozen_variant("kg-m3po", "pick-place") == "curriculum=carry-starts, reward.release=0.5"
    kept = TrainConfig(task="pick-place", curriculum="carry-starts", reward_weights={"release": 0.5})
    assert kept.settings_tree()["frozen"]["differs"] == []
    without = TrainConfig(task="pick-place", curriculum="carry-starts").settings_tree()["frozen"]["differs"]
    assert without == ["reward_weights"]
