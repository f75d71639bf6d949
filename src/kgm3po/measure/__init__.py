"""Measurements of the envs and the scene graph under scripted policies: env speed, graph quality against
ground truth, and how much a partially observable task hides."""
