"""``kgm3po view``: record episodes of a policy to an ``.rrd`` file and, on request, serve Rerun's web viewer.

Each episode is its own recording (its own ``step`` timeline), all in one file: Rerun's viewer lists them
side by side. A trained run adds its learning curves on an ``env_step`` timeline (docs/viewer.md).
"""

from __future__ import annotations

import csv
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

import rerun as rr

from kgm3po.envs.registry import env_id, make_env
from kgm3po.eval.agent import EVAL_SEED, AgentPolicy
from kgm3po.eval.rollouts import POLICIES, Transition, play, policy_fn
from kgm3po.train.run_dir import is_run_dir
from kgm3po.train.trainer import load_run
from kgm3po.view.record import EpisodeRecorder, blueprint

APPLICATION = "kgm3po"
SERVE_TIMEOUT_S = 60.0


@dataclass
class Recorded:
    """What ``record`` wrote."""

    path: Path
    env_id: str
    policy: str
    episodes: int
    steps: list[int]
    """Env steps per episode (each recording holds ``steps + 1`` time points: the reset and every step)."""
    successes: list[bool]


def _env_and_policy(
    task: str | None, robot: str | None, policy: str, obs: str, seed: int
) -> tuple[Any, Any, Any, str, Path | None]:
    """(env, act, on_reset, policy name, run dir or None) for a named policy or a run directory."""
    if policy in POLICIES:
        env = make_env(task or "pick-cube", robot or "franka", obs_mode=obs)
        act, on_reset = policy_fn(env, policy, seed)
        return env, (lambda _obs: act()), on_reset, policy, None
    run = Path(policy)
    if not is_run_dir(run):
        raise ValueError(f"--policy must be {', '.join(POLICIES)} or a run directory; {policy!r} is neither")
    cfg, agent = load_run(run)
    task = task or cfg.tasks[0]
    if task not in cfg.tasks:
        raise ValueError(f"the run {run} was trained on {', '.join(cfg.tasks)}, not {task}")
    if robot not in (None, cfg.robot):
        raise ValueError(f"the run {run} was trained on robot {cfg.robot}, not {robot}")
    env = make_env(task, cfg.robot, obs_mode=cfg.obs, **cfg.env_settings)
    return env, AgentPolicy(agent), (lambda: None), f"{cfg.agent}@{run.name}", run


def record(
    out: Path,
    policy: str,
    task: str | None = None,
    robot: str | None = None,
    seed: int | None = None,
    episodes: int = 1,
    obs: str = "camera+kg",
    curves_of: Path | None = None,
) -> Recorded:
    """Record ``episodes`` episodes (seeds ``seed..``; a trained policy defaults to the evaluation seeds) of
    ``policy`` (``expert``, ``random`` or a run directory) to ``out``; ``curves_of`` adds that run's learning
    curves to every recording."""
    if episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {episodes}")
    env, act, on_reset, name, run = _env_and_policy(task, robot, policy, obs, seed or 0)
    first = seed if seed is not None else (EVAL_SEED if run is not None else 0)
    eid = env_id(env.task.task_id, env.robot_name)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent, prefix=".view-") as tmp:
        parts = [Path(tmp) / f"episode-{k}.rrd" for k in range(episodes)]
        state: dict[str, Any] = {}

        def on_step(e: Any, t: Transition) -> None:
            if t.step == 0:
                _close(state)
                rec = rr.RecordingStream(APPLICATION, recording_id=f"{eid}-{name}-seed{first + t.episode}")
                rec.save(parts[t.episode], default_blueprint=blueprint())
                if curves_of is not None:
                    log_curves(rec, curves_of)
                state["rec"], state["recorder"] = rec, EpisodeRecorder(rec, e)
                state["recorder"].reset(t.obs, t.info)
            else:
                state["recorder"].step(t.step, t.obs, t.action, t.reward, t.info, getattr(act, "value", None))

        try:
            stats = play(env, act, [first + k for k in range(episodes)], on_reset, on_step)
        finally:
            _close(state)
            env.close()
        _merge(parts, out)
    return Recorded(out, eid, name, episodes, stats.lengths, stats.successes)


def _close(state: dict[str, Any]) -> None:
    rec = state.pop("rec", None)
    if rec is not None:
        rec.flush()
        rec.disconnect()


def _merge(parts: list[Path], out: Path) -> None:
    """One ``.rrd`` holding every episode's recording (Rerun's own ``rrd merge``), moved into place atomically."""
    tmp = out.with_name(f".{out.name}.tmp")
    if len(parts) == 1:
        os.replace(parts[0], tmp)
    else:
        cmd = [sys.executable, "-m", "rerun", "rrd", "merge", *map(str, parts), "-o", str(tmp)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"rerun rrd merge failed: {proc.stderr.strip().splitlines()[-1:]}")
    os.replace(tmp, out)


def log_curves(rec: rr.RecordingStream, run: Path) -> None:
    """The run's evaluations (``metrics.csv``) as ``learning/<task>/{normalized_score,success}`` series on the
    ``env_step`` timeline."""
    path = Path(run) / "metrics.csv"
    if not path.is_file():
        return
    with path.open() as f:
        for row in csv.DictReader(f):
            rec.set_time("env_step", sequence=int(row["step"]))
            for column in ("normalized_score", "success"):
                if row.get(column) not in (None, ""):
                    rec.log(f"learning/{row['task']}/{column}", rr.Scalars(float(row[column])))
    rec.reset_time()


def viewer_url(port: int, grpc_port: int) -> str:
    """The web viewer's address, pointed at the gRPC server that holds the recording."""
    return f"http://127.0.0.1:{port}/?url=" + quote(f"rerun+http://127.0.0.1:{grpc_port}/proxy", safe="")


def serve(path: Path, port: int = 9090) -> tuple[subprocess.Popen, str]:
    """Serve ``path`` with Rerun's web viewer on localhost (HTTP on ``port``, its gRPC server on ``port + 1``);
    returns the server process and the URL once the viewer answers."""
    if not Path(path).is_file():
        raise ValueError(f"no recording at {path}")
    grpc_port = port + 1
    for p in (port, grpc_port):
        if not port_free(p):
            raise ValueError(f"port {p} on 127.0.0.1 is in use; pick another --port (the viewer takes P and P + 1)")
    cmd = [
        sys.executable,
        "-m",
        "rerun",
        str(path),
        "--serve-web",
        "--bind",
        "127.0.0.1",
        "--web-viewer-port",
        str(port),
        "--port",
        str(grpc_port),
    ]
    # its own process group: ``python -m rerun`` starts the viewer binary as a child, and ``stop`` ends both
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + SERVE_TIMEOUT_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            err = (proc.stderr.read() if proc.stderr else "").strip().splitlines()
            raise RuntimeError(f"the Rerun server exited ({proc.returncode}): {err[-1] if err else 'no output'}")
        if not port_free(port):  # the viewer's HTTP server is listening
            return proc, viewer_url(port, grpc_port)
        time.sleep(0.3)
    stop(proc)
    raise RuntimeError(f"the Rerun web viewer did not answer on port {port} within {SERVE_TIMEOUT_S:.0f} s")


def stop(proc: subprocess.Popen) -> None:
    """End a server started by ``serve`` and everything it started."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=10)
    except ProcessLookupError:
        return
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def port_free(port: int) -> bool:
    """True if nothing listens on ``127.0.0.1:port``."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True
