"""The pipeline's layering (docs/architecture.md §1): each stage imports only the stages before it."""

from __future__ import annotations

import ast
from pathlib import Path

import kgm3po

STAGES = (
    "sim",
    "tasks",
    "envs",
    "knowledge",
    "models",
    "agents",
    "eval",
    "measure",
    "train",
    "reproduce",
    "report",
    "view",
    "cli",
)
"""The pipeline in order; ``settings`` and ``provenance`` sit outside it and import no stage."""
OUTSIDE = ("settings", "provenance")
ROOT = Path(kgm3po.__file__).parent


def _imports(path: Path) -> set[str]:
    """The ``kgm3po`` sub-packages / modules a file imports, at any depth (function-level imports too)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        out |= {n.split(".")[1] for n in names if n.startswith("kgm3po.")}
    return out


def test_every_package_is_a_stage_or_outside_the_chain():
    found = {p.name for p in ROOT.iterdir() if p.is_dir() and (p / "__init__.py").is_file()}
    found |= {p.stem for p in ROOT.glob("*.py") if p.stem != "__init__"}
    assert found == set(STAGES) | set(OUTSIDE)


def test_a_stage_imports_only_the_stages_before_it():
    upward = []
    for path in sorted(ROOT.rglob("*.py")):
        part = path.relative_to(ROOT).parts[0].removesuffix(".py")
        if part == "__init__":
            continue
        rank = STAGES.index(part) if part in STAGES else -1
        for dep in _imports(path) - {part}:
            if dep in OUTSIDE and part not in OUTSIDE:
                continue
            if dep not in STAGES or STAGES.index(dep) > rank:
                upward.append(f"{path.relative_to(ROOT)} imports kgm3po.{dep}")
    assert not upward, "\n".join(upward)
