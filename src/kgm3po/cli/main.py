"""``kgm3po`` command line. Command names and JSON keys are a public contract.

Bad input (unknown task, robot, mode; out-of-range numbers) prints one line naming what was wrong and
what is allowed, and exits with code 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import signal
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from kgm3po.envs.manip_env import OBS_MODES
from kgm3po.settings import field_docs, parse_pairs, parse_value
from kgm3po.sim.rendering import RENDER_MODES
from kgm3po.sim.robots import ROBOTS
from kgm3po.tasks import SPLITS, TASKS
from kgm3po.tasks.curriculum import PRESETS as CURRICULUM_PRESETS
from kgm3po.tasks.events import PRESETS as EVENT_PRESETS

EXIT_USAGE = 2


class UsageError(Exception):
    """Bad command-line input."""


def _choice(kind: str, valid: list[str] | tuple[str, ...]):
    def parse(value: str) -> str:
        if value not in valid:
            raise argparse.ArgumentTypeError(f"unknown {kind} {value!r}; valid {kind}s: {', '.join(valid)}")
        return value

    parse.__name__ = kind
    return parse


def _fraction(value: str) -> float:
    try:
        x = float(value)
    except ValueError:
        x = -1.0
    if not 0.0 <= x <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a success rate in 0..1, got {value!r}")
    return x


def _list(kind: str, valid: list[str]):
    def parse(value: str) -> list[str]:
        items = [v.strip() for v in value.split(",") if v.strip()]
        bad = [v for v in items if v not in valid]
        if bad or not items:
            raise argparse.ArgumentTypeError(
                f"unknown {kind} {', '.join(bad) or value!r}; valid {kind}s: {', '.join(valid)}"
            )
        return items

    return parse


def _seed(value: str) -> int:
    try:
        n = int(value)
    except ValueError:
        n = -1
    if n < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {value!r}")
    return n


def _port(value: str) -> int:
    try:
        port = int(value)
    except ValueError:
        port = 0
    if not 1024 <= port <= 65534:
        raise argparse.ArgumentTypeError(f"must be an integer in 1024..65534, got {value!r}")
    return port


def _config_options(parser: argparse.ArgumentParser, cls: type) -> Callable[..., None]:
    """``option(field, type)`` adds ``--field-name`` to ``parser`` with the dataclass field's default and its
    docstring as help, so a setting has one default, one description and one range check (the config's)."""
    docs = field_docs(cls)
    defaults = {f.name: f.default for f in dataclasses.fields(cls)}

    def option(name: str, type_: Callable[[str], Any], **kw: Any) -> None:
        default = None if defaults[name] == "" else defaults[name]  # argparse would parse a "" default
        help_ = " ".join(docs.get(name, "").split()).replace("%", "%%")
        help_ += f" (default: {default})" if default is not None else ""
        parser.add_argument("--" + name.replace("_", "-"), type=type_, default=default, help=help_, **kw)

    return option


def _positive(name: str):
    def parse(value: str) -> int:
        try:
            n = int(value)
        except ValueError:
            n = 0
        if n < 1:
            raise argparse.ArgumentTypeError(f"must be a positive integer, got {value!r}")
        return n

    return parse


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2
        raise UsageError(message)


def _task_robot(p: argparse.ArgumentParser, default_task: str | None = "pick-cube") -> None:
    p.add_argument("--task", type=_choice("task", list(TASKS)), default=default_task, help=f"one of {', '.join(TASKS)}")
    p.add_argument("--robot", type=_choice("robot", list(ROBOTS)), default="franka", help=f"one of {', '.join(ROBOTS)}")
    p.add_argument(
        "--randomisation",
        type=_choice("randomisation preset", list(EVENT_PRESETS)),
        default="default",
        help="domain randomisation: default (every term on) or none",
    )
    p.add_argument(
        "--split",
        type=_choice("split", list(SPLITS)),
        default="train",
        help="train, or novel (held-out colours, sizes, layouts)",
    )


def _graph_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", action="append", default=[], metavar="kg.KEY=VALUE",
                   help="a scene-graph setting, spelled as for train (kg.source=ground_truth, kg.noise=low, "
                   "kg.perception.stale_share=0.5)")  # fmt: skip


def _graph_settings(pairs: list[str]) -> dict:
    """``--set kg.*`` pairs of ``graph`` / ``graph-eval``, built and checked once into the graph's settings."""
    from kgm3po.knowledge.config import kg_config

    agent, kg = _settings(pairs)
    if agent:
        raise UsageError(f"graph commands take only kg.* settings, got {', '.join(agent)}")
    kg_config(kg)  # a bad key or value: one line, before any env is built
    return kg


def _env_kwargs(args: argparse.Namespace) -> dict:
    return {"randomisation": args.randomisation, "split": args.split}


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="kgm3po", description="Knowledge-guided multi-task robot manipulation.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sub.add_parser("envs", help="list the env ids, one per line")

    for name in ("expert", "random"):
        what = "scripted expert" if name == "expert" else "uniform-random policy"
        p = sub.add_parser(name, help=f"roll out the {what}")
        _task_robot(p)
        p.add_argument("--episodes", type=_positive("--episodes"), default=100)
        p.add_argument("--seed", type=_seed, default=0)
        p.add_argument("--json", action="store_true", help="print one JSON object")
        p.add_argument("--per-episode", action="store_true", help="include per-episode returns and successes")

    bench = sub.add_parser("bench", help="speed benchmarks")
    bsub = bench.add_subparsers(dest="what", required=True, parser_class=_Parser)
    be = bsub.add_parser("env", help="env-steps per second of the batched vector env")
    _task_robot(be)
    be.add_argument("--obs", type=_choice("obs mode", list(OBS_MODES)), default="camera")
    be.add_argument("--num-envs", type=_positive("--num-envs"), default=8)
    be.add_argument("--steps", type=_positive("--steps"), default=200, help="vector steps (each steps every env)")
    be.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core; 0: inline)")
    be.add_argument("--render-mode", type=_choice("render mode", RENDER_MODES), default="fast")
    be.add_argument("--seed", type=_seed, default=0)
    be.add_argument("--no-breakdown", action="store_true", help="skip the physics / IK / render breakdown")
    be.add_argument("--json", action="store_true")

    r = sub.add_parser("render", help="save a wrist | scan image (full mode) or an expert-episode video")
    _task_robot(r)
    r.add_argument("--seed", type=_seed, default=0)
    r.add_argument("--out", type=Path, help="PNG file: wrist view and one scan view side by side")
    r.add_argument("--video", type=Path, help="MP4 file: one scripted-expert episode")

    d = sub.add_parser("demo", help="the default job: expert vs random on a task, report and video")
    _task_robot(d)
    d.add_argument("--episodes", type=_positive("--episodes"), default=50)
    d.add_argument("--seed", type=_seed, default=0)
    d.add_argument("--out", type=Path, default=None, help="run directory (default runs/demo-<task>-<robot>-<time>)")
    d.add_argument("--no-video", action="store_true")

    c = sub.add_parser("calibrate", help="measure R_rand and R_exp per env and write the calibration file")
    c.add_argument("--episodes", type=_positive("--episodes"), default=100)
    c.add_argument("--seed", type=_seed, default=1000)
    c.add_argument("--out", type=Path, default=None, help="output JSON (default: the file shipped in the package)")
    c.add_argument("--tasks", type=_choice("task", list(TASKS)), nargs="+", default=None)
    c.add_argument("--robots", type=_choice("robot", list(ROBOTS)), nargs="+", default=None)

    gr = sub.add_parser("graph", help="record the online scene graph of one expert episode (JSON per step, pictures)")
    _task_robot(gr)
    gr.add_argument("--seed", type=_seed, default=0)
    gr.add_argument("--steps", type=_positive("--steps"), default=48, help="at most this many steps")
    gr.add_argument("--out", type=Path, required=True, help="output directory")
    _graph_args(gr)
    ge = sub.add_parser("graph-eval", help="scene-graph quality against simulator ground truth")
    _task_robot(ge)
    ge.add_argument("--episodes", type=_positive("--episodes"), default=20)
    ge.add_argument("--seed", type=_seed, default=0)
    ge.add_argument("--policy", type=_choice("policy", ["expert", "random"]), default="expert")
    ge.add_argument("--json", action="store_true")
    _graph_args(ge)

    from kgm3po.agents import AGENTS
    from kgm3po.train.trainer import SHAPINGS, TrainConfig

    tr = sub.add_parser("train", help="train an agent; writes a run directory (config, CSV, TensorBoard, checkpoints)")
    option = _config_options(tr, TrainConfig)  # defaults and help from the config; its bounds check the ranges
    option("task", _choice("task", [*TASKS, "all"]))
    option("robot", _choice("robot", list(ROBOTS)))
    option("agent", _choice("agent", list(AGENTS)))
    option("obs", _choice("obs mode", list(OBS_MODES)))
    for name in ("steps", "num_envs", "workers", "seed", "eval_every", "eval_episodes", "final_eval_episodes"):
        option(name, int)
    option("checkpoint_every", int)
    option("stop_at_success", float, metavar="RATE")
    option("randomisation", _choice("randomisation preset", ["default", "none"]))
    option("curriculum", _choice("curriculum preset", list(CURRICULUM_PRESETS)))
    tr.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a setting, dotted keys into nested ones: agent settings (planner=false, plan.horizon=3) or the "
        "scene graph's under kg. (kg.noise=high, kg.source=ground_truth)",
    )
    option("shaping", _choice("shaping", list(SHAPINGS)))
    tr.add_argument(
        "--reward-weight",
        action="append",
        default=[],
        metavar="TERM=W",
        help="training envs' reward-term weight, e.g. collision=-0.05 (evaluation keeps the task's weights)",
    )
    option("split", _choice("split", list(SPLITS)))
    tr.add_argument("--no-video", action="store_true", help="do not record eval.mp4")
    option("update_threads", int)
    overlap = tr.add_mutually_exclusive_group()
    overlap.add_argument(
        "--overlap",
        action="store_true",
        default=None,
        help="ppo / m3po / kg-m3po (default): collect the next rollout in a Ray actor while updating on the last",
    )
    overlap.add_argument("--no-overlap", dest="overlap", action="store_false", help="collect and update in turn")
    tr.add_argument(
        "--ray-address", default=None, help="impala and overlap: the Ray cluster to join (default: a local one)"
    )
    tr.add_argument("--out", type=Path, default=None, help="run directory (default runs/<agent>-<task>-<robot>-<time>)")
    tr.add_argument("--resume", action="store_true", help="continue the run in --out from its newest checkpoint")
    ev = sub.add_parser("eval", help="evaluate a run's newest checkpoint (deterministic policy)")
    ev.add_argument("--run", type=Path, required=True)
    ev.add_argument("--episodes", type=_positive("--episodes"), default=50)
    ev.add_argument(
        "--split",
        type=_choice("split", list(SPLITS)),
        default=None,
        help="evaluate on this split (default: the run's; novel = the generalisation test)",
    )
    ev.add_argument("--json", action="store_true")

    from kgm3po.reproduce.plans import BUDGETS, PLANS

    rp = sub.add_parser("reproduce", help="run the missing and partial runs of a named plan (Ray tasks, resumable)")
    rp.add_argument("plan", type=_choice("plan", list(PLANS)), help=f"one of {', '.join(PLANS)}")
    rp.add_argument("--budget", type=_choice("budget", list(BUDGETS)), default="cpu", help="smoke, cpu or paper")
    rp.add_argument("--seeds", type=_positive("--seeds"), default=3, help="seeds 0..N-1")
    rp.add_argument("--robot", type=_choice("robot", list(ROBOTS)), default="franka")
    rp.add_argument("--tasks", type=_list("task", [*TASKS, "all"]), default=None, help="comma-separated filter")
    rp.add_argument("--agents", type=_list("agent", list(AGENTS)), default=None, help="comma-separated filter")
    rp.add_argument("--out", type=Path, default=Path("runs/reproduce"), help="where the run directories go")
    rp.add_argument("--dry-run", action="store_true", help="print the grid, each run's state and core-hours")
    rp.add_argument("--ray-address", default=None, help="a Ray cluster to run on (default: a local instance)")
    rp.add_argument("--max-parallel", type=_positive("--max-parallel"), default=None, help="runs at once")

    rep = sub.add_parser("report", help="the reference's tables and curves from run directories or compact results")
    rep.add_argument("runs", type=Path, nargs="+", help="run directories, or folders holding them")
    rep.add_argument("--out", type=Path, required=True, help="output folder (report.md, .tex, .csv, .png, index.html)")
    rep.add_argument(
        "--export",
        type=Path,
        default=None,
        help="also copy the runs' compact files (config, settings, metrics, eval, summary), TensorBoard series "
        "(scalars.json) and trained weights (policy.pt) here, keeping their layout under the first RUNS folder",
    )
    rep.add_argument("--partial", action="store_true", help="with --export, also copy runs that have not finished "
                     "(as far as they got, with their latest checkpoint's weights)")  # fmt: skip

    vis = sub.add_parser("visibility", help="how much a PO task hides: success and target-in-view per policy")
    _task_robot(vis, default_task="shell-pick")
    vis.add_argument("--episodes", type=_positive("--episodes"), default=50)
    vis.add_argument("--seed", type=_seed, default=0)
    vis.add_argument("--run", type=Path, default=None, help="also a trained run's policy (its newest checkpoint)")
    vis.add_argument("--json", action="store_true", help="print one JSON object")

    vw = sub.add_parser("view", help="record episodes and their scene graph for Rerun's viewer (.rrd, or --serve)")
    vw.add_argument("--task", type=_choice("task", list(TASKS)), default=None, help="default: pick-cube, or the run's")
    vw.add_argument("--robot", type=_choice("robot", list(ROBOTS)), default=None, help="default: franka, or the run's")
    vw.add_argument("--policy", default="expert", help="expert, random, or a run directory (its trained policy)")
    vw.add_argument("--run", type=Path, default=None, help="a run directory: one evaluation episode of its newest "
                    "checkpoint, with the run's learning curves")  # fmt: skip
    vw.add_argument("--seed", type=_seed, default=None, help="first episode's seed (default 0; a trained policy: "
                    "the evaluation seeds)")  # fmt: skip
    vw.add_argument("--episodes", type=_positive("--episodes"), default=1, help="one recording each")
    vw.add_argument("--obs", type=_choice("obs mode", ["camera", "camera+kg"]), default="camera+kg",
                    help="expert / random: camera+kg records the graph's belief, camera does not")  # fmt: skip
    vw.add_argument("--out", type=Path, default=None, help="the .rrd file (default under runs/view/, or RUN/view.rrd)")
    vw.add_argument("--serve", action="store_true", help="serve the web viewer on localhost and print its URL")
    vw.add_argument("--port", type=_port, default=None, help="with --serve: HTTP port (default 9090; gRPC on P + 1)")

    g = sub.add_parser("embed-goals", help="rebuild the shipped goal-embedding table from every task's templates")
    g.add_argument("--out", type=Path, default=None)
    return parser


def _cmd_envs(args: argparse.Namespace) -> None:
    from kgm3po.envs.registry import env_ids

    print("\n".join(env_ids()))


def _cmd_rollout(args: argparse.Namespace) -> None:
    from kgm3po.eval.rollouts import run_episodes

    s = run_episodes(
        args.task, args.robot, args.command, args.episodes, seed=args.seed, progress=not args.json, **_env_kwargs(args)
    )
    d = s.to_dict(with_episodes=args.per_episode)
    if args.json:
        print(json.dumps(d))
    else:
        print(
            f"{s.env_id} {s.policy}: success {s.success_rate:.2f}, mean return {s.mean_return:.2f} "
            f"over {s.episodes} episodes"
        )


def _cmd_bench(args: argparse.Namespace) -> None:
    from kgm3po.measure.speed import bench_env

    if args.workers is not None and not 0 <= args.workers <= args.num_envs:
        raise UsageError(f"--workers must be in 0..{args.num_envs}, got {args.workers}")
    res = bench_env(
        args.task,
        args.robot,
        args.obs,
        args.num_envs,
        args.steps,
        num_workers=args.workers,
        render_quality=args.render_mode,
        seed=args.seed,
        breakdown=not args.no_breakdown,
        **_env_kwargs(args),
    )
    print(json.dumps(res) if args.json else "\n".join(f"{k}: {v}" for k, v in res.items()))


def _cmd_render(args: argparse.Namespace) -> None:
    import imageio.v2 as imageio

    from kgm3po.envs.registry import make_env
    from kgm3po.eval.demo import record_episode

    if args.out is None and args.video is None:
        raise UsageError("render needs --out FILE.png and/or --video FILE.mp4")
    env = make_env(args.task, args.robot, obs_mode="camera", **_env_kwargs(args))
    if args.out is not None:
        env.reset(seed=args.seed)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        imageio.imwrite(args.out, env.render())
        print(f"wrote {args.out} (goal: {env.task.goal!r})")
    if args.video is not None:
        args.video.parent.mkdir(parents=True, exist_ok=True)
        clip = record_episode(env, "expert", args.seed, args.video)
        print(f"wrote {args.video} ({clip['frames']} frames, success={clip['success']})")
    env.close()


def _cmd_demo(args: argparse.Namespace) -> None:
    from kgm3po.eval.demo import run_demo

    out = run_demo(
        args.task, args.robot, args.episodes, seed=args.seed, out=args.out, video=not args.no_video, **_env_kwargs(args)
    )
    print(f"wrote {out}/report.md")
    print((out / "report.md").read_text())


def _cmd_calibrate(args: argparse.Namespace) -> None:
    from kgm3po.eval.calibration import calibrate, merge_calibration, shipped_path, write_calibration

    data = calibrate(args.episodes, seed=args.seed, tasks=args.tasks, robots=args.robots)
    path = args.out or shipped_path()
    path = write_calibration(merge_calibration(path, data), path)
    for eid, row in data["envs"].items():
        print(
            f"{eid:34s} R_rand {row['R_rand']:7.2f}  R_exp {row['R_exp']:7.2f}  "
            f"success rand {row['success_rand']:.2f} exp {row['success_exp']:.2f}"
        )
    print(f"wrote {path}")


def _cmd_graph(args: argparse.Namespace) -> None:
    from kgm3po.measure.graph_quality import record_graph

    kg = _graph_settings(args.set)
    res = record_graph(args.task, args.robot, args.seed, args.steps, args.out, kg=kg, **_env_kwargs(args))
    print(
        f"wrote {res['steps'] + 1} graphs and graph_first.png / graph_last.png to {res['out']} (goal: {res['goal']!r})"
    )


def _cmd_graph_eval(args: argparse.Namespace) -> None:
    from kgm3po.measure.graph_quality import evaluate_graph

    kg = _graph_settings(args.set)
    res = evaluate_graph(
        args.task, args.robot, args.episodes, args.seed, args.policy, kg=kg, progress=not args.json, **_env_kwargs(args)
    )
    if args.json:
        print(json.dumps(res))
        return
    print(f"{res['env_id']} ({res['source']}, {res['episodes']} episodes, {res['steps']} steps)")
    for key in ("centre_err_m", "centre_err_p90_m", "box_iou", "table_centre_err_m", "node_recall", "update_ms"):
        print(f"  {key}: {res[key]}")
    for name, row in res["relations"].items():
        print(f"  {name:12s} precision {row['precision']}  recall {row['recall']}  (support {row['support']})")


def _settings(pairs: list[str]) -> tuple[dict, dict]:
    """``--set`` pairs split into (agent settings, scene-graph settings under ``kg.``); values parsed from
    text here, typed and range-checked against the config dataclasses later (``kgm3po.settings``)."""
    agent, kg = {}, {}
    for key, raw in parse_pairs(pairs).items():
        value = parse_value(raw)
        if key.startswith("kg."):
            kg[key[3:]] = value
        else:
            agent[key.removeprefix("agent.")] = value
    return agent, kg


def _reward_weights(pairs: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        try:
            out[key] = float(raw) if sep else float("nan")
        except ValueError:
            out[key] = float("nan")
        if out[key] != out[key]:
            raise UsageError(f"--reward-weight needs TERM=NUMBER, got {pair!r}")
    return out


def _cmd_train(args: argparse.Namespace) -> None:
    import logging

    from kgm3po.train.trainer import TrainConfig, train

    logging.getLogger("torchrl").setLevel(logging.WARNING)  # its INFO lines would break the progress bar

    if args.resume and args.out is None:
        raise UsageError("--resume needs --out RUN_DIR (the run to continue)")
    agent_settings, kg_settings = _settings(args.set)
    cfg = TrainConfig(
        task=args.task,
        robot=args.robot,
        agent=args.agent,
        obs=args.obs or "",
        steps=args.steps,
        num_envs=args.num_envs,
        workers=args.workers,
        seed=args.seed,
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes,
        final_eval_episodes=args.final_eval_episodes,
        checkpoint_every=args.checkpoint_every,
        stop_at_success=args.stop_at_success,
        randomisation=args.randomisation,
        curriculum=args.curriculum,
        video=not args.no_video,
        update_threads=args.update_threads,
        agent_config=agent_settings,
        kg=kg_settings,
        split=args.split,
        shaping=args.shaping,
        reward_weights=_reward_weights(args.reward_weight),
        ray_address=args.ray_address,
        overlap=TrainConfig.overlap if args.overlap is None else args.overlap,
    )
    run = train(cfg, out=args.out, resume=args.resume)
    summary = json.loads((run / "eval.json").read_text())
    print(
        f"{cfg.agent} on {cfg.task} / {cfg.robot}: {summary['step']} env steps, final success "
        f"{summary['success_rate']:.2f}, normalised score {summary['normalized_score']:.0f} "
        f"({cfg.final_eval_episodes} episodes per task)"
    )
    files = ["metrics.csv", "eval.json", "summary.json", *(["eval.mp4"] if (run / "eval.mp4").is_file() else [])]
    print(f"results in {run}: {', '.join(files)}, tensorboard/, checkpoints/")


def _cmd_eval(args: argparse.Namespace) -> None:
    from kgm3po.eval.agent import evaluate_agent
    from kgm3po.train.trainer import load_run

    cfg, agent = load_run(args.run)
    split = args.split or cfg.split
    settings = replace(cfg, split=split).env_settings
    res = {t: evaluate_agent(agent, t, cfg.robot, args.episodes, cfg.obs, settings) for t in cfg.tasks}
    out = {
        "run": str(args.run),
        "split": split,
        "episodes": args.episodes,
        "success_rate": sum(r["success_rate"] for r in res.values()) / len(res),
        "mean_return": sum(r["mean_return"] for r in res.values()) / len(res),
        "normalized_score": sum(r["normalized_score"] for r in res.values()) / len(res),
        "tasks": res,
    }
    if args.json:
        print(json.dumps(out))
    else:
        for r in res.values():
            print(
                f"{r['env_id']}: success {r['success_rate']:.2f}, return {r['mean_return']:.2f}, "
                f"score {r['normalized_score']:.0f}"
            )


def _cmd_visibility(args: argparse.Namespace) -> None:
    from kgm3po.measure.visibility import visibility

    trained = None
    if args.run is not None:
        from kgm3po.envs.registry import make_env
        from kgm3po.eval.agent import AgentPolicy
        from kgm3po.train.trainer import load_run

        cfg, agent = load_run(args.run)
        if args.task not in cfg.tasks or args.robot != cfg.robot:
            raise UsageError(f"the run {args.run} was trained on {', '.join(cfg.tasks)} / {cfg.robot}")
        trained = lambda: (  # noqa: E731
            make_env(args.task, cfg.robot, obs_mode=cfg.obs, **cfg.env_settings),
            AgentPolicy(agent),
            str(args.run),
        )
    out = visibility(args.task, args.robot, args.episodes, args.seed, trained, **_env_kwargs(args))
    if args.json:
        print(json.dumps(out))
        return
    print(f"{out['env_id']}, {args.episodes} episodes: memoryless ceiling {out['memoryless_ceiling']:.2f}")
    for name, r in out["policies"].items():
        median = "never" if r["first_in_view_median"] is None else f"step {r['first_in_view_median']:.0f}"
        print(
            f"  {name:10s} success {r['success_rate']:.2f}; target first in view {median} (median), "
            f"never in {r['never_in_view']:.0%} of episodes, in view {r['steps_in_view']:.0%} of steps"
        )


def _cmd_view(args: argparse.Namespace) -> None:
    from kgm3po.view.viewer import record, serve, stop

    if args.port is not None and not args.serve:
        raise UsageError("--port goes with --serve")
    policy = str(args.run) if args.run is not None else args.policy
    if args.run is not None and args.policy != "expert":
        raise UsageError("give --run or --policy, not both")
    if args.out is not None:
        out = args.out
    elif args.run is not None:
        out = args.run / "view.rrd"
    else:
        name = Path(policy).name if policy not in ("expert", "random") else policy
        out = Path("runs/view") / f"{args.task or 'pick-cube'}-{args.robot or 'franka'}-{name}-s{args.seed or 0}.rrd"
    rec = record(out, policy, args.task, args.robot, args.seed, args.episodes, args.obs, curves_of=args.run)
    wins = sum(rec.successes)
    print(f"{rec.policy} on {rec.env_id}: {rec.episodes} episode(s), {wins} succeeded, steps {rec.steps}")
    print(f"recording in {rec.path}; open it with: rerun {rec.path}")
    if args.serve:
        proc, url = serve(rec.path, args.port or 9090)
        print(f"web viewer at {url}  (Ctrl-C stops it)", flush=True)
        signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))  # a kill ends the viewer binary too
        try:
            proc.wait()
        except KeyboardInterrupt:
            pass
        finally:
            stop(proc)


def _cmd_embed_goals(args: argparse.Namespace) -> None:
    from kgm3po.envs.language import encode_with_model, shipped_table_path, write_table

    strings = sorted({s for t in TASKS.values() for s in t.goal_strings()})
    path = args.out or shipped_table_path()
    write_table(path, dict(zip(strings, encode_with_model(strings), strict=True)))
    print(f"wrote {len(strings)} goal embeddings to {path}")


def _cmd_reproduce(args: argparse.Namespace) -> None:
    from kgm3po.reproduce.grid import GridBusyError, dry_run, evaluate_novel, run_grid
    from kgm3po.reproduce.plans import grid

    if args.plan == "generalisation":
        if args.dry_run:
            runs = sorted(p.parent for p in args.out.rglob("summary.json"))
            for run in runs:
                print(f"{'done' if (run / 'eval-novel.json').is_file() else 'missing':8s} {run}")
            print(f"{len(runs)} finished runs under {args.out}")
            return
        failed = evaluate_novel(args.out)
    else:
        specs = grid(args.plan, args.budget, args.seeds, args.robot, args.tasks, args.agents)
        if not specs:
            raise UsageError(f"the filters leave no run of plan {args.plan}")
        if args.dry_run:
            print("\n".join(dry_run(specs, args.out)))
            return
        try:
            failed = run_grid(specs, args.out, args.ray_address, args.max_parallel)
        except GridBusyError as exc:
            raise UsageError(str(exc)) from None
        except KeyboardInterrupt:
            raise SystemExit(
                "kgm3po: interrupted; the runs stopped with their checkpoints, run again to resume"
            ) from None
    if failed:
        raise SystemExit(f"kgm3po: {len(failed)} run(s) failed: {', '.join(failed)} (their logs are beside them)")


def _cmd_report(args: argparse.Namespace) -> None:
    from kgm3po.report.build import build_report, export_compact

    for path in args.runs:
        if not path.exists():
            raise UsageError(f"{path}: no such run directory or folder")
    if args.partial and args.export is None:
        raise UsageError("--partial needs --export DEST (it says which runs --export copies)")
    if args.export is not None:
        copied = export_compact(args.runs[0], args.export, partial=args.partial)
        print(f"copied {len(copied)} runs' compact files to {args.export}")
    index = build_report(args.runs, args.out)
    print(f"wrote {args.out}/report.md, report.tex, index.html: {index['runs']} runs, {len(index['plots'])} plots")


COMMANDS = {
    "envs": _cmd_envs,
    "expert": _cmd_rollout,
    "random": _cmd_rollout,
    "bench": _cmd_bench,
    "calibrate": _cmd_calibrate,
    "render": _cmd_render,
    "demo": _cmd_demo,
    "embed-goals": _cmd_embed_goals,
    "graph": _cmd_graph,
    "graph-eval": _cmd_graph_eval,
    "train": _cmd_train,
    "eval": _cmd_eval,
    "reproduce": _cmd_reproduce,
    "report": _cmd_report,
    "view": _cmd_view,
    "visibility": _cmd_visibility,
}


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        COMMANDS[args.command](args)
    except UsageError as exc:
        print(f"kgm3po: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except ValueError as exc:  # bad values found deeper down (env kwargs, sizes)
        print(f"kgm3po: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except RuntimeError as exc:
        from kgm3po.train.collect import CollectorError

        if not isinstance(exc, CollectorError):
            raise
        print(f"kgm3po: error: {exc} (the run keeps its last checkpoint; --resume continues)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
