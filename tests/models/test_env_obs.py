"""The encoder on a real ``camera+kg`` observation of the env (built once)."""

from __future__ import annotations

import torch

from kgm3po.envs import make_env
from kgm3po.models import EncoderConfig, ObservationEncoder, obs_to_torch


def test_real_env_observation() -> None:
    env = make_env("pick-cube", "franka", obs_mode="camera+kg")
    try:
        obs, _ = env.reset(seed=0)
        enc = ObservationEncoder(env.observation_space, EncoderConfig())
        t = obs_to_torch(obs, add_batch_dim=True)
        out = enc(t)
        assert out.shape == (1, enc.out_dim) and torch.isfinite(out).all()
        camera = ObservationEncoder(env.observation_space, EncoderConfig(use_graph=False))
        assert camera(t).shape == (1, camera.out_dim) and camera.out_dim == enc.out_dim - 32
    finally:
        env.close()
