"""Environments: the Gymnasium env, the batched vector env and the registry (docs/architecture.md §4)."""

from kgm3po.envs.registry import env_id, env_ids, make_env, register_all

__all__ = ["env_id", "env_ids", "make_env", "register_all"]
