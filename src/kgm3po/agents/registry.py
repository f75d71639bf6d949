"""The agent registry: name -> where the agent and its config live, and the observation regime it implies.

Agents are imported on first use (SAC pulls in torchrl, IMPALA Ray). To add an agent, add its entry to
``AGENTS`` (README, "Adding an agent").
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

import gymnasium as gym

from kgm3po.envs.manip_env import OBS_MODES
from kgm3po.settings import override, unknown


@dataclass(frozen=True)
class AgentSpec:
    module: str
    """Module under ``kgm3po.agents`` (imported on first use: SAC pulls in torchrl, IMPALA Ray)."""
    cls: str
    config: str
    obs: str | None
    """The observation regime the agent implies, or None when ``--obs`` chooses it."""

    def load(self) -> tuple[type, type]:
        mod = importlib.import_module(f"kgm3po.agents.{self.module}")
        return getattr(mod, self.cls), getattr(mod, self.config)


AGENTS: dict[str, AgentSpec] = {
    "m3po": AgentSpec("m3po", "M3PO", "M3POConfig", "camera"),
    "kg-m3po": AgentSpec("m3po", "M3PO", "M3POConfig", "camera+kg"),
    "ppo": AgentSpec("ppo", "PPO", "PPOConfig", None),
    "sac": AgentSpec("sac", "SAC", "SACConfig", None),
    "impala": AgentSpec("impala", "IMPALA", "IMPALAConfig", None),
    "tdmpc2": AgentSpec("tdmpc2", "TDMPC2", "TDMPC2Config", None),
    "dreamerv3": AgentSpec("dreamerv3", "DreamerV3", "DreamerV3Config", None),
}
"""name -> where the agent and its config live, and the observation regime it implies."""

DEFAULT_OBS = "camera"
"""The regime of a baseline trained without ``--obs`` (the unadorned baseline)."""


def agent_obs(name: str, obs: str | None = None) -> str:
    """The observation mode an agent trains on: ``kg-m3po`` implies ``camera+kg``, ``m3po`` ``camera``;
    the baselines take ``obs`` (default ``camera``)."""
    if name not in AGENTS:
        raise unknown("agent", name, AGENTS)
    if obs is not None and obs not in OBS_MODES:
        raise unknown("obs mode", obs, OBS_MODES, "")
    fixed = AGENTS[name].obs
    if fixed is not None:
        if obs is not None and obs != fixed:
            other = "kg-m3po" if name == "m3po" else "m3po"
            raise ValueError(f"agent {name} always uses obs {fixed}; use --agent {other} for obs {obs}")
        return fixed
    return obs or DEFAULT_OBS


def agent_config(name: str, overrides: dict[str, Any] | None = None):
    """The agent's default config with ``overrides`` applied (dotted keys reach nested settings, e.g.
    ``plan.horizon``; string values are parsed to the field's type); a bad key or value is a one-line
    ``SettingError`` (``kgm3po.settings``)."""
    agent_obs(name)
    _, cfg_cls = AGENTS[name].load()
    return override(cfg_cls(), overrides, what=name)


def make_agent(
    name: str,
    obs_space: gym.spaces.Dict,
    action_dim: int,
    num_tasks: int,
    overrides: dict[str, Any] | None = None,
    config: Any = None,
):
    """Build an agent from its config: ``config`` when given (already built), else its defaults with
    ``overrides`` applied."""
    cfg = config if config is not None else agent_config(name, overrides)
    agent = AGENTS[name].load()[0](obs_space, action_dim, num_tasks, cfg)
    agent.name = name
    return agent
