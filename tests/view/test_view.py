"""``kgm3po view``: the recording read back with Rerun's own API against an independent replay of the episode,
the web viewer in headless Chromium, and the viewer on a freshly trained run."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rerun.chunk import RrdReader

from kgm3po.envs.registry import make_env
from kgm3po.eval.rollouts import Transition, play, policy_fn
from kgm3po.view.viewer import record, serve, stop

SEED = 3


def _rows(path: Path, entity: str, recording: Any = None) -> dict[Any, dict[str, Any]]:
    """``step`` (None for static rows) -> the row's columns, for one entity of one recording."""
    reader = RrdReader(path)
    out: dict[Any, dict[str, Any]] = {}
    for chunk in reader.stream(store=recording).to_chunks():
        if chunk.entity_path != entity:
            continue
        cols = chunk.to_record_batch().to_pydict()
        steps = cols.get("step", [None] * chunk.num_rows)
        for i, step in enumerate(steps):
            out.setdefault(step, {}).update({k: v[i] for k, v in cols.items()})
    return out


def _replay(task: str, seed: int) -> list[dict[str, Any]]:
    """The same episode played again: per step, the graph's node labels, triples and whether it refreshed."""
    env = make_env(task, "franka", obs_mode="camera+kg")
    act, on_reset = policy_fn(env, "expert", seed)
    seen: list[dict[str, Any]] = []

    def on_step(e: Any, t: Transition) -> None:
        g = e.kg.graph
        seen.append(
            {
                "labels": [g.nodes[i].label for i in g.present()],
                "triples": g.triples(),
                "refresh": t.step == 0 or g.step % e.kg.cfg.refresh_every == 0,
            }
        )

    play(env, lambda _obs: act(), [seed], on_reset, on_step)
    env.close()
    return seen


@pytest.fixture(scope="module")
def po_pick(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("view") / "po-pick.rrd"
    rec = record(out, "expert", task="po-pick", robot="franka", seed=SEED, episodes=1)
    assert rec.successes == [True]
    return out


def test_the_recording_holds_every_step_the_graph_and_the_images(po_pick: Path):
    truth = _replay("po-pick", SEED)
    steps = list(range(len(truth)))
    for entity in ("/wrist/rgb", "/wrist/depth", "/wrist/mask", "/world/truth", "/world/ee", "/world/belief/nodes"):
        timed = sorted(k for k in _rows(po_pick, entity) if k is not None)
        assert timed == steps, entity  # one time point per step, reset included
    nodes, edges = _rows(po_pick, "/world/belief/nodes"), _rows(po_pick, "/belief/edges")
    refreshes = 0
    for step, want in enumerate(truth):
        labels = [label.split(" [")[0] for label in nodes[step]["Boxes3D:labels"]]
        assert labels == want["labels"], step  # a box per graph node, labelled as the graph labels it
        assert len(nodes[step]["Boxes3D:centers"]) == len(want["labels"])
        if want["refresh"]:
            refreshes += 1
            got = list(zip(edges[step]["subject"], edges[step]["relation"], edges[step]["object"], strict=True))
            assert got == want["triples"], step
    assert refreshes >= 2 and any(t["triples"] for t in truth)
    for entity in ("/wrist/rgb", "/wrist/depth", "/wrist/mask"):
        rows = [row for step, row in _rows(po_pick, entity).items() if step is not None]
        assert all(row[next(k for k in row if k.endswith(":buffer"))] for row in rows), entity
    for cam in ("scan_front_left", "scan_front_right", "scan_side_left", "scan_side_right"):
        assert None in _rows(po_pick, f"/scan/{cam}")  # the four scan views, static
    rewards = _rows(po_pick, "/reward/total")
    assert sorted(rewards) == steps[1:] and _rows(po_pick, "/action/grip") and _rows(po_pick, "/status/success")
    assert _rows(po_pick, "/status/stage") and _rows(po_pick, "/status/stage_name")


def test_every_episode_is_its_own_recording(tmp_path: Path):
    out = record(tmp_path / "two.rrd", "random", task="pick-cube", robot="franka", seed=0, episodes=2).path
    recordings = RrdReader(out).recordings()
    assert [r.recording_id for r in recordings] == [
        "kgm3po/PickCube-Franka-v0-random-seed0",
        "kgm3po/PickCube-Franka-v0-random-seed1",
    ]
    for r in recordings:
        assert 0 in _rows(out, "/world/belief/nodes", r)


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    pytest.fail("Chromium is missing: install Debian's chromium package (scripts/install.sh does)")


def test_the_web_viewer_shows_the_recording_in_headless_chromium(po_pick: Path, tmp_path: Path):
    """Not blank, and showing this recording: most colours of a logged scan view appear in the screenshot
    (the loading splash, or a viewer showing another recording, shares almost none of them)."""
    from PIL import Image
    from playwright.sync_api import sync_playwright

    (row,) = _rows(po_pick, "/scan/scan_front_left").values()
    scan = np.asarray(row["Image:buffer"], np.uint8).reshape(-1, 3)
    wanted = {tuple(c) for c in scan}
    proc, url = serve(po_pick, port=9610)
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=_chromium(),
                args=["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"],
            )
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(url)
            shot, shown = tmp_path / "viewer.png", 0.0
            for _ in range(30):  # the wasm viewer loads, then streams the recording in
                page.wait_for_timeout(2000)
                page.screenshot(path=str(shot), timeout=120_000)  # software GL on a busy machine is slow
                pixels = np.asarray(Image.open(shot).convert("RGB")).reshape(-1, 3)
                shown = len(wanted & {tuple(c) for c in pixels}) / len(wanted)
                if shown > 0.5:
                    break
            title = page.title()
            browser.close()
    finally:
        stop(proc)
    assert "Rerun" in title and pixels.std() > 20
    assert shown > 0.5, f"only {shown:.0%} of the scan view's colours on screen: the viewer did not show it"


def test_view_replays_a_freshly_trained_run(tmp_path: Path):
    run = tmp_path / "run"
    fast = ["--workers", "0", "--num-envs", "2", "--set", "rollout=8", "--set", "size=tiny", "--update-threads", "1"]
    fast += ["--no-overlap"]
    train = ["train", "--steps", "16", "--eval-every", "16", "--eval-episodes", "1", "--final-eval-episodes", "1"]
    subprocess.run([sys.executable, "-m", "kgm3po.cli.main", *train, *fast, "--out", str(run)], check=True,
                   capture_output=True, timeout=600)  # fmt: skip
    proc = subprocess.run(
        [sys.executable, "-m", "kgm3po.cli.main", "view", "--run", str(run)], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    path = run / "view.rrd"
    assert f"recording in {path}" in proc.stdout
    assert _rows(path, "/learning/pick-cube/normalized_score") and _rows(path, "/status/value")
    assert json.loads((run / "config.json").read_text())["agent"] == "kg-m3po"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--port", "9100"], "--port goes with --serve"),
        (["--port", "80", "--serve"], "--port: must be an integer in 1024..65534"),
        (["--policy", "nowhere"], "--policy must be expert, random or a run directory"),
        (["--episodes", "0"], "--episodes"),
    ],
)
def test_bad_view_input_is_one_line(args: list[str], message: str, cli):
    code, err = cli("view", *args)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
