"""What the agent tests share: collecting a rollout from a vector env, and the gradient-reach check."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from kgm3po.agents.rollout import Rollout
from kgm3po.models import obs_to_torch


def collect(agent, venv, T: int, rng: np.random.Generator | None = None, seed: int = 0) -> Rollout:
    """T steps of ``agent.act`` on ``venv`` (reset with ``seed``) into a fresh rollout."""
    obs, _ = venv.reset(seed=seed)
    ro = Rollout(T, obs, venv.single_action_space.shape[0])
    for _ in range(T):
        a, extras = agent.act(obs_to_torch(obs), rng=rng)
        nxt, r, te, tr, info = venv.step(a)
        ro.add(obs, a, extras, r, te, tr, nxt, info.get("final_obs"), info.get("_final_obs"))
        obs = nxt
    return ro


def gradient_reach(module: nn.Module, step: Callable[[], object]) -> tuple[set[str], set[str]]:
    """Run ``step`` (e.g. one agent update); the names of ``module``'s parameters that got no non-zero
    gradient, and of those whose value did not change. Both empty: the loss reaches and moves every one."""
    before = {n: p.detach().clone() for n, p in module.named_parameters()}
    grads = dict.fromkeys(before, 0.0)

    def hook(name: str):
        def record(g: torch.Tensor) -> None:
            grads[name] += g.abs().sum().item()

        return record

    handles = [p.register_hook(hook(n)) for n, p in module.named_parameters()]
    try:
        step()
    finally:
        for h in handles:
            h.remove()
    no_grad = {n for n, g in grads.items() if g == 0}
    unchanged = {n for n, p in module.named_parameters() if torch.equal(p.detach(), before[n])}
    return no_grad, unchanged
