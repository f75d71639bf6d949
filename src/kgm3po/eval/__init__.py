"""Evaluation: rollouts, speed measurements, reports (DESIGN §9)."""
