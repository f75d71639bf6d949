"""The one MPPI (``agents/planner.py``) that M3PO and TD-MPC2 share: for fixed seeds both agents' plans equal
the outputs recorded in ``tests/data/mppi-golden.pt`` (made by the two planners the agents had before they
shared one), warm-started, deterministic and drawn. Equal bit for bit on the CPU that recorded them; another
CPU's float rounding moves them by a few 1e-6 (4e-6 at most on an AVX2-only AMD EPYC), which the tolerance
absorbs; scaling the discount by 0.999 moves them by 2e-5 to 2e-3, which it does not."""

from __future__ import annotations

from pathlib import Path

import torch

from kgm3po.agents import make_agent
from kgm3po.agents.planner import mppi
from kgm3po.models import obs_to_torch
from tests.models.fakes import make_space, random_obs

GOLDEN = Path(__file__).parents[1] / "data" / "mppi-golden.pt"
TDMPC2_TINY = {"size": "tiny", "rollout": 4, "batch_size": 4, "learning_starts": 8, "capacity": 256}


def plans(m3po_plan, tdmpc2_mppi) -> dict[str, torch.Tensor]:
    """Every case's outputs; ``m3po_plan(model, z, e, cfg, gamma)`` and ``tdmpc2_mppi(model, z, e, cfg, gamma,
    prev, deterministic)`` are the planners under test."""
    out: dict[str, torch.Tensor] = {}
    torch.manual_seed(0)
    m3po = make_agent("m3po", make_space(graph=False), 7, 5, {"size": "tiny"})
    tdmpc2 = make_agent("tdmpc2", make_space(graph=False), 7, 5, TDMPC2_TINY)
    for agent in (m3po, tdmpc2):
        for p in agent.model.parameters():  # a trained-looking model: heads that are not zero at init
            torch.nn.init.normal_(p, std=0.3 if p.dim() > 1 else 0.1)
    g = torch.Generator().manual_seed(1)
    A = m3po.model.log_std.shape[0]
    with torch.no_grad():
        z3, e3 = m3po.model.encode(obs_to_torch(random_obs(3, graph=False)))
        zt, et = tdmpc2.model.encode(obs_to_torch(random_obs(3, seed=1, graph=False)))
        for it in (1, 3):
            torch.manual_seed(10 + it)
            cfg = type(m3po.cfg.plan)(iterations=it)
            out[f"m3po-it{it}"] = m3po_plan(m3po.model, z3, e3, cfg, 0.9)
        cfg = tdmpc2.cfg.plan
        prev = torch.randn(3, cfg.horizon, A, generator=g).clamp(-1, 1)
        for det in (True, False):
            for warm in (None, prev):
                torch.manual_seed(20 + det)
                a, mean = tdmpc2_mppi(tdmpc2.model, zt, et, cfg, 0.95, warm, det)
                key = f"tdmpc2-{'det' if det else 'draw'}-{'warm' if warm is not None else 'cold'}"
                out[key], out[key + "-mean"] = a, mean
    return out


def test_both_agents_plan_as_before():
    golden = torch.load(GOLDEN, weights_only=True)
    now = plans(
        lambda model, z, e, cfg, gamma: mppi(model, z, e, cfg, gamma)[0],
        lambda model, z, e, cfg, gamma, prev, det: mppi(model, z, e, cfg, gamma, prev, draw=not det),
    )
    assert set(now) == set(golden)
    for key, value in golden.items():
        torch.testing.assert_close(now[key], value, rtol=1e-5, atol=1e-5, msg=lambda m, k=key: f"{k}: {m}")
