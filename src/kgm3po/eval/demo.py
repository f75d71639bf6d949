"""The embedded default job: the scripted expert on pick-cube, with a short report and a video."""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from pathlib import Path

import imageio.v2 as imageio
import numpy as np

from kgm3po.envs.manip_env import ManipulationEnv
from kgm3po.envs.registry import make_env
from kgm3po.eval.rollouts import run_episodes


def record_episode(env: ManipulationEnv, policy: str, seed: int, path: Path) -> dict:
    """One episode rendered in full quality (wrist | scan view) to an MP4 at the control rate."""
    frames: list[np.ndarray] = []
    summary = run_episodes(
        env.task.task_id, env.robot_name, policy, 1, seed=seed, env=env, on_step=lambda e, _: frames.append(e.render())
    )
    imageio.mimwrite(path, frames, fps=env.metadata["render_fps"], macro_block_size=1)
    return {"frames": len(frames), "success": summary.successes[0], "return": summary.returns[0]}


def write_run_dir(out: Path, files: dict[str, Path | str]) -> Path:
    """Assemble a run directory in a temp dir beside ``out`` and rename it into place (never half-written)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    for name, content in files.items():
        if isinstance(content, Path):
            shutil.move(str(content), tmp / name)
        else:
            (tmp / name).write_text(content)
    if out.exists():
        shutil.rmtree(out)
    tmp.rename(out)
    return out


def run_demo(
    task: str = "pick-cube",
    robot: str = "franka",
    episodes: int = 50,
    seed: int = 0,
    out: Path | None = None,
    video: bool = True,
    **env_kwargs,
) -> Path:
    """Evaluate the expert and a random policy, record one expert episode, write report + summary."""
    out = out or Path("runs") / f"demo-{task}-{robot}-{time.strftime('%Y%m%d-%H%M%S')}"
    t0 = time.perf_counter()
    expert = run_episodes(task, robot, "expert", episodes, seed=seed, progress=True, **env_kwargs)
    random = run_episodes(task, robot, "random", episodes, seed=seed, progress=True, **env_kwargs)
    files: dict[str, Path | str] = {}
    clip = {}
    if video:
        env = make_env(task, robot, obs_mode="camera", **env_kwargs)
        tmp_video = Path(tempfile.mkstemp(suffix=".mp4")[1])
        clip = record_episode(env, "expert", seed, tmp_video)
        env.close()
        files["expert.mp4"] = tmp_video
    summary = {
        "expert": expert.to_dict(),
        "random": random.to_dict(),
        "video": clip,
        "wall_s": round(time.perf_counter() - t0, 2),
    }
    files["summary.json"] = json.dumps(summary, indent=2)
    files["report.md"] = _report(expert.env_id, summary, episodes)
    return write_run_dir(out, files)


def _report(eid: str, s: dict, episodes: int) -> str:
    e, r = s["expert"], s["random"]
    lines = [
        f"# {eid}: scripted expert vs uniform-random policy",
        "",
        f"{episodes} episodes each (seeds {e['seed']}..{e['seed'] + episodes - 1}), wall-clock {s['wall_s']} s.",
        "",
        "| policy | success rate | mean return | std return | mean length |",
        "|---|---|---|---|---|",
    ]
    for name, d in (("expert", e), ("random", r)):
        lines.append(
            f"| {name} | {d['success_rate']:.2f} | {d['mean_return']:.2f} | {d['std_return']:.2f} | "
            f"{d['mean_length']:.1f} |"
        )
    if s["video"]:
        v = s["video"]
        lines += [
            "",
            f"`expert.mp4`: one expert episode (seed {e['seed']}), {v['frames']} frames, "
            f"success={v['success']}, wrist view | scan view, full render mode.",
        ]
    return "\n".join(lines) + "\n"
