"""Object layouts on the table: checked once when a task is built, sampled at every reset.

A ``LayoutRegion`` names the footprint radii of the objects a task lays out and the rectangle they go in.
``check`` proves at construction that the region can hold them (a deterministic lattice packing) and
raises a clear error if not; ``sample`` draws a uniform layout by rejection, restarts the draw if the
first objects block the rest, and as a last resort returns the checked packing, so a valid region never
fails a reset. Every draw comes from the episode's generator: the seed fixes the layout bit for bit.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

Box = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True)
class LayoutRegion:
    """Footprints of the objects to lay out, the rectangle they go in, and a box the first must avoid."""

    name: str
    """What the region holds, for error messages (e.g. ``cubes and bin``)."""
    radii: tuple[float, ...]
    """Footprint radius of each object (m); two centres are at least the sum of their radii apart."""
    low: tuple[float, float]
    """Lower xy corner of the rectangle the centres go in (m, robot base frame)."""
    high: tuple[float, float]
    """Upper xy corner."""
    forbid: Box | None = None
    """``(low, high)`` of a box the first object's centre stays out of (held-out layouts), or None."""

    @classmethod
    def of(
        cls,
        name: str,
        radii: list[float] | tuple[float, ...],
        low: np.ndarray,
        high: np.ndarray,
        forbid: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> LayoutRegion:
        """Build a region from arrays (what the task configs hand out)."""
        box = None if forbid is None else (_pair(forbid[0]), _pair(forbid[1]))
        return cls(name, tuple(float(r) for r in radii), _pair(low), _pair(high), box)

    def check(self, task_id: str) -> None:
        """Raise ``ValueError`` naming the task and the region if no placement of the objects exists."""
        if any(h < lo for lo, h in zip(self.low, self.high, strict=True)):
            raise ValueError(f"{task_id}: layout region {self.name!r} is empty ({self.low}..{self.high})")
        if packing(self) is None:
            raise ValueError(
                f"{task_id}: layout region {self.name!r} ({self.low}..{self.high}) cannot hold "
                f"{len(self.radii)} objects of radii {list(self.radii)}; enlarge the region or shrink the clearances"
            )

    def sample(self, rng: np.random.Generator, tries: int = 5000, restarts: int = 200) -> np.ndarray:
        """``[len(radii), 2]`` centres, uniform in the rectangle, pairwise clear, the first outside ``forbid``."""
        low, high = np.array(self.low), np.array(self.high)
        # one long greedy pass first: the layout every seed has always drawn when it succeeds
        points = self._greedy(rng, low, high, tries, give_up_per_object=None)
        for _ in range(restarts):  # a bad first placement can block the rest: start again
            if points is not None:
                return points
            points = self._greedy(rng, low, high, tries=50 * len(self.radii), give_up_per_object=50)
        if points is not None:
            return points
        fallback = packing(self)
        if fallback is None:
            raise ValueError(f"layout region {self.name!r} cannot hold its objects (radii {list(self.radii)})")
        return fallback.copy()

    def _greedy(
        self, rng: np.random.Generator, low: np.ndarray, high: np.ndarray, tries: int, give_up_per_object: int | None
    ) -> np.ndarray | None:
        points: list[np.ndarray] = []
        misses = 0
        for _ in range(tries):
            i = len(points)
            p = rng.uniform(low, high)
            if self._clear(i, p, points):
                points.append(p)
                misses = 0
                if len(points) == len(self.radii):
                    return np.array(points)
            else:
                misses += 1
                if give_up_per_object is not None and misses >= give_up_per_object:
                    return None
        return None

    def _clear(self, i: int, p: np.ndarray, points: list[np.ndarray]) -> bool:
        if i == 0 and self.forbid is not None and np.all(p >= self.forbid[0]) and np.all(p <= self.forbid[1]):
            return False
        return all(np.linalg.norm(p - q) >= self.radii[i] + self.radii[j] for j, q in enumerate(points))


@functools.cache
def packing(region: LayoutRegion, step: float = 0.0025) -> np.ndarray | None:
    """A deterministic placement on a lattice (first fit in 16 point orders, largest objects first), or None."""
    low, high = np.array(region.low), np.array(region.high)
    xs = np.linspace(low[0], high[0], int(np.ceil((high[0] - low[0]) / step)) + 1)  # both edges on the lattice
    ys = np.linspace(low[1], high[1], int(np.ceil((high[1] - low[1]) / step)) + 1)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    radii = np.array(region.radii)
    rest = sorted(range(1, len(radii)), key=lambda k: -radii[k])
    order = [0, *rest]
    allowed0 = np.ones(len(grid), bool)
    if region.forbid is not None:
        lo, hi = np.array(region.forbid[0]), np.array(region.forbid[1])
        allowed0 = ~np.all((grid >= lo) & (grid <= hi), axis=1)
    # rank the lattice points: edges and corners first (what tight packings need), or plain row order;
    # ties broken from each corner along either axis
    rim = -np.round(np.abs(grid - (low + high) / 2).max(axis=1) / step)
    for primary in (rim, np.zeros(len(grid))):
        for sx in (1.0, -1.0):
            for sy in (1.0, -1.0):
                for x_major in (True, False):
                    ties = (sy * grid[:, 1], sx * grid[:, 0]) if x_major else (sx * grid[:, 0], sy * grid[:, 1])
                    rank = np.lexsort((*ties, primary))  # the last key sorts first
                    out = _first_fit(grid[rank], allowed0[rank], radii, order)
                    if out is not None:
                        return out
    return None


def _first_fit(grid: np.ndarray, ok0: np.ndarray, radii: np.ndarray, order: list[int]) -> np.ndarray | None:
    out = np.zeros((len(radii), 2))
    free = np.ones((len(radii), len(grid)), bool)
    free[0] &= ok0
    for i in order:
        idx = np.flatnonzero(free[i])
        if idx.size == 0:
            return None
        out[i] = grid[idx[0]]
        dist = np.linalg.norm(grid - out[i], axis=1)
        for j in range(len(radii)):
            free[j] &= dist >= radii[i] + radii[j] - 1e-9
    return out


def _pair(x: np.ndarray | tuple[float, ...]) -> tuple[float, float]:
    a = np.asarray(x, dtype=np.float64).reshape(2)
    return float(a[0]), float(a[1])
