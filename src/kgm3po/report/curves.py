"""Learning curves of run directories (``metrics.csv``) as one PNG (docs/architecture.md §9)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.ticker import FuncFormatter

from kgm3po.train.run_dir import load_config
from kgm3po.train.run_log import read_metrics


def run_label(cfg: dict, task: str) -> str:
    """``agent (obs) / task [training reward weights] {--set overrides}`` of a run's config."""
    weights = ", ".join(f"{k} {v:g}" for k, v in sorted((cfg.get("reward_weights") or {}).items()))
    sets = ", ".join(f"{k}={v}" for k, v in sorted((cfg.get("agent_config") or {}).items()))
    label = f"{cfg['agent']} ({cfg.get('obs', '?')}) / {task}" + (f" [{weights}]" if weights else "")
    return label + (f" {{{sets}}}" if sets else "")


def plot_curves(runs: list[Path], out: Path, title: str = "") -> Path:
    """One line per run and task (labelled by ``run_label``), success (left) and normalised score (right)."""
    fig, (ax_s, ax_n) = plt.subplots(1, 2, figsize=(10, 3.6))
    for run in runs:
        cfg = load_config(run)
        rows = read_metrics(run)
        if not rows:
            continue
        for task in sorted({r.get("task") or cfg["task"] for r in rows}):
            mine = [r for r in rows if (r.get("task") or cfg["task"]) == task]
            label = run_label(cfg, task)
            steps = [r["step"] for r in mine]
            ax_s.plot(steps, [r["success"] for r in mine], marker="o", ms=3, label=label)
            ax_n.plot(steps, [r["normalized_score"] for r in mine], marker="o", ms=3, label=label)
    ax_s.set(xlabel="env steps", ylabel="success rate (deterministic eval)", ylim=(-0.02, 1.02))
    ax_n.set(xlabel="env steps", ylabel="normalised score", ylim=(-10, 1010))
    for ax in (ax_s, ax_n):
        ax.grid(alpha=0.3)
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1000:.0f}k"))
    handles, labels = ax_s.get_legend_handles_labels()
    # below both panels, one line per run: ablation labels are longer than a panel is wide
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), fontsize=8, frameon=False)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out
