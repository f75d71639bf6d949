"""Agents (DESIGN §7, §8): M3PO / KG-M3PO so far; every agent acts for a batch of envs and learns."""

from __future__ import annotations

from dataclasses import fields, replace
from typing import Any

import gymnasium as gym

from kgm3po.agents.m3po import M3PO, M3POConfig

AGENTS: dict[str, tuple[type, type, str]] = {
    "m3po": (M3PO, M3POConfig, "camera"),
    "kg-m3po": (M3PO, M3POConfig, "camera+kg"),
}
"""name -> (agent class, config class, observation regime it implies)."""


def agent_obs(name: str) -> str:
    """The observation mode an agent trains on (``kg-m3po`` implies ``camera+kg``)."""
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; valid agents: {', '.join(AGENTS)}")
    return AGENTS[name][2]


def make_agent(
    name: str, obs_space: gym.spaces.Dict, action_dim: int, num_tasks: int, overrides: dict[str, Any] | None = None
):
    """Build an agent with its default config, top-level fields overridden by ``overrides``."""
    agent_obs(name)
    cls, cfg_cls, _ = AGENTS[name]
    overrides = dict(overrides or {})
    valid = {f.name for f in fields(cfg_cls)}
    unknown = sorted(set(overrides) - valid)
    if unknown:
        raise ValueError(f"unknown {name} setting(s) {', '.join(unknown)}; valid: {', '.join(sorted(valid))}")
    cfg = replace(cfg_cls(), **overrides)
    agent = cls(obs_space, action_dim, num_tasks, cfg)
    agent.name = name
    return agent


__all__ = ["AGENTS", "M3PO", "M3POConfig", "agent_obs", "make_agent"]
