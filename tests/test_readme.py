"""README's task table shows the shipped calibration's success figures, so the two cannot drift apart."""

from __future__ import annotations

import json
import re
from pathlib import Path

from kgm3po.eval.calibration import shipped_path
from kgm3po.tasks import TASKS

README = Path(__file__).parent.parent / "README.md"


def test_task_table_matches_the_shipped_calibration():
    envs = json.loads(Path(shipped_path()).read_text())["envs"]
    rows = {
        m.group(1): m.group(2) for m in re.finditer(r"^\| `([a-z-]+)` \|.*\| ([^|]+) \|$", README.read_text(), re.M)
    }
    for task_id, cls in TASKS.items():
        f, u = envs[f"kgm3po/{cls.env_name}-Franka-v0"], envs[f"kgm3po/{cls.env_name}-UR5e-v0"]
        want = f"{f['success_exp']:.2f}, {u['success_exp']:.2f} / {f['success_rand']:.2f}, {u['success_rand']:.2f}"
        assert rows.get(task_id, "").strip() == want, task_id
