"""A run's cost: what the rest of the machine used is measured, and unknown where a segment did not measure it."""

from __future__ import annotations

import time

from kgm3po.train.cost import COST_KEYS, RunCost


def test_the_rest_of_the_machine_is_measured_and_unknown_after_an_older_checkpoint():
    fresh = RunCost.fresh()
    end = time.process_time() + 0.05
    while time.process_time() < end:  # this process's own work does not count as the machine's others
        pass
    total = fresh.total()
    assert set(total) == set(COST_KEYS) and total["cpu_s"] >= 0.04 and total["others_cpu_s"] >= 0.0
    older = RunCost({"wall_s": 10.0, "elapsed_s": 12.0, "cpu_s": 11.0})  # a checkpoint from before the measure
    later = older.total()
    assert later["cpu_s"] >= 11.0 and later["others_cpu_s"] is None
    assert RunCost(None).total() is None
