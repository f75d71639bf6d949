"""Agents (docs/architecture.md §7, §8): every agent acts for a batch of envs and learns from the rollouts it
is given. The interface is ``agents.base.Agent``; the registry of names is ``agents.registry``."""

from kgm3po.agents.registry import AGENTS, DEFAULT_OBS, OBS_MODES, AgentSpec, agent_config, agent_obs, make_agent

__all__ = ["AGENTS", "DEFAULT_OBS", "OBS_MODES", "AgentSpec", "agent_config", "agent_obs", "make_agent"]
