"""What a run cost: training wall-clock, elapsed time and CPU time, summed over the segments of a resumed run.

CPU time is measured, not inferred from wall-clock × cores: two runs side by side on one machine each pay
for what they used. It counts the trainer and every process below it (env workers, a local Ray instance and
its actors), with what those already reaped, so a worker that ended before the measurement still counts.
What the rest of the machine used meanwhile (its busy CPU time less the run's) says whether the run had the
machine to itself or shared it, e.g. with a second run side by side.
The totals travel in each checkpoint; a run resumed from a checkpoint that carried none has no totals
(``None``), rather than a total that silently covers its last segment only.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import psutil

COST_KEYS = ("wall_s", "elapsed_s", "cpu_s", "others_cpu_s")
"""``wall_s``: training (collect + update) seconds; ``elapsed_s``: everything, evaluations included;
``cpu_s``: CPU seconds of the whole process tree; ``others_cpu_s``: CPU seconds the rest of the machine used
meanwhile (absent from checkpoints written before it was measured: then ``None``)."""


def tree_cpu_s() -> float:
    """CPU seconds (user + system) of this process, its live descendants and the children each reaped."""
    me = psutil.Process()
    total = 0.0
    for proc in [me, *me.children(recursive=True)]:
        try:
            t = proc.cpu_times()
        except psutil.Error:  # ended between the listing and the reading: its parent's reaped time has it
            continue
        total += t.user + t.system + t.children_user + t.children_system
    return total


def machine_cpu_s() -> float:
    """Busy CPU seconds of the whole machine since boot (every core's time outside idle and I/O wait)."""
    t = psutil.cpu_times()
    return sum(getattr(t, k, 0.0) for k in ("user", "nice", "system", "irq", "softirq"))


@dataclass
class RunCost:
    """The cost of the segments before this one (``before``; ``None``: unknown) plus this segment's so far."""

    before: dict[str, float] | None
    busy_s: float = 0.0
    """This segment's training seconds (the trainer adds them as it goes)."""
    _t0: float = field(default_factory=time.perf_counter)
    _cpu0: float = field(default_factory=tree_cpu_s)
    _machine0: float = field(default_factory=machine_cpu_s)

    @classmethod
    def fresh(cls) -> RunCost:
        return cls(dict.fromkeys(COST_KEYS, 0.0))

    def total(self) -> dict[str, float | None] | None:
        """Every segment's cost up to now, rounded to 0.01 s (``None`` where an earlier segment's is unknown)."""
        if self.before is None:
            return None
        cpu = tree_cpu_s() - self._cpu0
        others = max(machine_cpu_s() - self._machine0 - cpu, 0.0)
        now = {"wall_s": self.busy_s, "elapsed_s": time.perf_counter() - self._t0, "cpu_s": cpu, "others_cpu_s": others}
        out: dict[str, float | None] = {k: round(float(self.before.get(k, 0.0)) + now[k], 2) for k in COST_KEYS}
        if "others_cpu_s" not in self.before:  # an earlier segment's was not measured
            out["others_cpu_s"] = None
        return out  # type: ignore[return-value]
