"""Smoke tests of the real command line with tiny budgets (JSON keys are a public contract)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest


def kgm3po(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-m", "kgm3po.cli.main", *args], capture_output=True, text=True, timeout=600)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def test_envs_lists_ids():
    out = kgm3po("envs").stdout.split()
    assert len(out) == 12 and "kgm3po/PickCube-Franka-v0" in out and "kgm3po/ShellPick-UR5e-v0" in out
    assert "kgm3po/POPickPlace-UR5e-v0" in out


@pytest.mark.parametrize("task", ["pick-place", "open-cabinet", "po-pick", "po-pick-place"])
def test_every_task_is_accepted(task):
    d = json.loads(kgm3po("expert", "--task", task, "--robot", "franka", "--episodes", "1", "--json").stdout)
    assert d["env_id"].startswith("kgm3po/") and d["episodes"] == 1


@pytest.mark.parametrize("policy", ["expert", "random"])
def test_rollout_json(policy):
    d = json.loads(
        kgm3po(policy, "--task", "pick-cube", "--robot", "ur5e", "--episodes", "3", "--seed", "4", "--json").stdout
    )
    assert {"success_rate", "mean_return", "episodes"} <= set(d)
    assert d["episodes"] == 3 and 0.0 <= d["success_rate"] <= 1.0


def test_bench_env_json():
    d = json.loads(
        kgm3po(
            "bench",
            "env",
            "--task",
            "pick-cube",
            "--robot",
            "franka",
            "--obs",
            "camera",
            "--num-envs",
            "2",
            "--steps",
            "5",
            "--no-breakdown",
            "--json",
        ).stdout
    )
    assert {"steps_per_s", "num_envs", "obs", "render_mode", "cores"} <= set(d)
    assert d["num_envs"] == 2 and d["obs"] == "camera" and d["render_mode"] == "fast" and d["steps_per_s"] > 0


def test_render_png_and_video(tmp_path: Path):
    png, mp4 = tmp_path / "view.png", tmp_path / "episode.mp4"
    kgm3po("render", "--task", "pick-cube", "--robot", "franka", "--seed", "1", "--out", str(png), "--video", str(mp4))
    import imageio.v2 as imageio

    img = imageio.imread(png)
    assert img.shape == (256, 512, 3)
    assert mp4.stat().st_size > 1000


def test_demo_writes_a_run_directory(tmp_path: Path):
    out = tmp_path / "demo"
    kgm3po("demo", "--episodes", "2", "--out", str(out))
    assert {p.name for p in out.iterdir()} == {"report.md", "summary.json", "expert.mp4"}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["expert"]["episodes"] == 2
    assert not list(tmp_path.glob(".demo.*"))  # no temp dir left behind


def test_graph_writes_json_per_step_and_pictures(tmp_path: Path):
    out = tmp_path / "g"
    kgm3po("graph", "--task", "po-pick", "--seed", "1", "--steps", "5", "--out", str(out))
    files = sorted(p.name for p in out.glob("graph_*.json"))
    assert files == [f"graph_{i:03d}.json" for i in range(6)]
    doc = json.loads((out / "graph_000.json").read_text())
    assert doc["step"] == 0 and {"key", "label", "centre", "extent", "visible"} <= set(doc["nodes"][0])
    assert any(e["relation"] == "on" for e in doc["edges"])
    assert (out / "graph_first.png").stat().st_size > 10_000 and (out / "graph_last.png").is_file()


def test_graph_eval_json():
    d = json.loads(kgm3po("graph-eval", "--task", "pick-place", "--episodes", "1", "--json").stdout)
    assert {"centre_err_m", "box_iou", "update_ms", "relations", "node_recall"} <= set(d)
    assert set(d["relations"]["on"]) == {"precision", "recall", "support"}


def test_bench_env_with_the_graph_reports_its_share():
    d = json.loads(kgm3po("bench", "env", "--obs", "camera+kg", "--num-envs", "2", "--steps", "5", "--json").stdout)
    kg = d["kg"]
    assert d["obs"] == "camera+kg" and kg["kg_step_ms"] > 0 and "kg_overhead_pct" in kg
    assert {"depth_and_mask_pass_ms", "update_ms", "reset_build_ms"} <= set(kg["split_ms_per_step"])
    assert kg["render_floor_ms_per_step"] > 0  # measured, not compared: timings of a shared machine vary


@pytest.mark.parametrize(
    "args,needle",
    [
        (["expert", "--task", "fold-laundry"], "valid tasks: pick-cube, pick-place, open-cabinet"),
        (["random", "--robot", "kuka"], "valid robots: franka, ur5e"),
        (["bench", "env", "--obs", "lidar"], "valid obs modes: camera, state, camera+kg"),
        (["graph-eval", "--set", "kg.source=lidar"], "unknown graph source 'lidar'; valid sources: perception, gro"),
        (["graph", "--set", "kg.noise=loud", "--out", "x"], "unknown graph noise preset 'loud'; valid presets: clean"),
        (["graph-eval", "--set", "gamma=0.9"], "graph commands take only kg.* settings, got gamma"),
        (["graph-eval", "--set", "kg.perception.stale_share=x"], "perception.stale_share: expected a number, got"),
        (["train", "--set", "kg.source=lidar"], "unknown graph source 'lidar'"),
        (["expert", "--episodes", "-3"], "positive integer"),
        (["train", "--agent", "dqn"], "valid agents: m3po, kg-m3po, ppo, sac, impala"),
        (["train", "--agent", "ppo", "--obs", "lidar"], "valid obs modes: camera, state, camera+kg"),
        (["train", "--agent", "m3po", "--obs", "camera+kg"], "use --agent kg-m3po for obs camera+kg"),
        (["train", "--agent", "ppo", "--set", "horizon=3"], "unknown ppo setting 'horizon'"),
        (["train", "--set", "gamma=abc"], "gamma: expected a number, got 'abc'"),
        (["train", "--set", "gamma=1.5"], "gamma = 1.5 is out of range; allowed 0.0..1.0"),
        (["train", "--set", "plan.horizon=0"], "plan.horizon = 0 is out of range"),
        (["train", "--set", "plan.depth=3"], "unknown kg-m3po setting 'plan.depth'; valid under plan:"),
        (["train", "--set", "kg.noise=loud"], "unknown graph noise preset 'loud'"),
        (["train", "--agent", "m3po", "--set", "kg.noise=high"], "graph settings (kg.*) need obs camera+kg"),
        (["graph", "--seed", "-1", "--out", "x"], "--seed: must be a non-negative integer, got '-1'"),
        (["train", "--seed", "-1"], "seed = -1 is out of range; allowed 0..inf"),
        (["train", "--workers", "9"], "workers must be in 0..8 (num_envs), got 9"),
        (["bench", "env", "--num-envs", "100000"], "--num-envs 100000 with obs camera needs about"),
        (["train", "--num-envs", "100000"], "at most about"),
        (["reproduce", "nope"], "unknown plan 'nope'; valid plans: single-task, multi-task, po, noise"),
        (["reproduce", "po", "--agents", "dqn"], "unknown agent 'dqn'; valid agents: m3po, kg-m3po"),
        (["reproduce", "po", "--budget", "huge"], "valid budgets: smoke, cpu, paper"),
        (["report", "/nonexistent/runs", "--out", "x"], "/nonexistent/runs: no such run directory or folder"),
        (["eval", "--run", "/nonexistent/run"], "/nonexistent/run: run directory not found"),
        (["train", "--set", "planer=false"], "unknown kg-m3po setting 'planer'"),
        (["train", "--reward-weight", "colision=-0.1"], "unknown reward term(s) colision for pick-cube"),
        (["train", "--reward-weight", "collision=big"], "--reward-weight needs TERM=NUMBER"),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(args, needle, cli):
    code, err = cli(*args)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], err


def test_bad_input_through_the_installed_entry_point():
    proc = kgm3po("train", "--set", "gamma=1.5", check=False)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "gamma = 1.5 is out of range" in lines[0], proc.stderr


def test_a_failed_collector_is_one_line_and_exit_code_1(monkeypatch, capsys):
    from kgm3po.cli.main import main
    from kgm3po.train.collect import CollectorError

    def fail(*args, **kwargs):
        raise CollectorError("IMPALA actor 1 of 2 failed: ActorDiedError: the actor died")

    monkeypatch.setattr("kgm3po.train.trainer.train", fail)
    assert main(["train", "--agent", "impala", "--num-envs", "2"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "IMPALA actor 1 of 2 failed" in err[0] and "--resume" in err[0]
