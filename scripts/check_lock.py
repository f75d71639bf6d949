"""Check that the installed distributions are exactly the versions ``requirements.lock`` lists (one line per
mismatch, exit 1): what ``scripts/install.sh`` runs last, so a fresh install that drifted from the lock fails."""

from __future__ import annotations

import re
import sys
from importlib import metadata
from pathlib import Path

PIN = re.compile(r"^([A-Za-z0-9_.-]+)==([^\s\\;]+)")


def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def main(lock: str) -> int:
    wanted = {canonical(m[1]): m[2] for line in Path(lock).read_text().splitlines() if (m := PIN.match(line))}
    have = {canonical(d.metadata["Name"]): d.version for d in metadata.distributions()}
    bad = [
        f"{n}: locked {v}, installed {have.get(n, 'nothing')}" for n, v in sorted(wanted.items()) if have.get(n) != v
    ]
    for line in bad:
        print(f"lock mismatch: {line}", file=sys.stderr)
    if not bad:
        print(f"lock: the {len(wanted)} locked packages are installed at their locked versions")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else "requirements.lock"))
