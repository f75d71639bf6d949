"""Named colours for task objects. Issue-3's held-out split draws from ``NOVEL_COLOURS`` only."""

from __future__ import annotations

TRAIN_COLOURS: dict[str, tuple[float, float, float, float]] = {
    "red": (0.85, 0.12, 0.10, 1.0),
    "green": (0.15, 0.70, 0.20, 1.0),
    "blue": (0.12, 0.30, 0.85, 1.0),
    "yellow": (0.92, 0.82, 0.12, 1.0),
    "purple": (0.55, 0.20, 0.75, 1.0),
    "orange": (0.95, 0.50, 0.10, 1.0),
}
NOVEL_COLOURS: dict[str, tuple[float, float, float, float]] = {
    "cyan": (0.10, 0.80, 0.85, 1.0),
    "pink": (0.95, 0.45, 0.70, 1.0),
    "white": (0.92, 0.92, 0.92, 1.0),
}
ALL_COLOURS = {**TRAIN_COLOURS, **NOVEL_COLOURS}
