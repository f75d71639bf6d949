"""Evaluation protocol: the one episode loop, score calibration, evaluating a trained agent, the demo job
(docs/architecture.md §9)."""

from kgm3po.eval.calibration import load_calibration, normalized_score

__all__ = ["load_calibration", "normalized_score"]
