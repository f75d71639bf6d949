"""Node-box noise presets: stated magnitudes (statistically), clean changes nothing, seeded."""

from __future__ import annotations

import numpy as np
import pytest

from kgm3po.envs import make_env
from kgm3po.knowledge.noise import NOISE_PRESETS, perturb, rotation_from_vectors
from kgm3po.knowledge.tensors import GEOMETRY


def _boxes(n: int):
    rng = np.random.default_rng(1)
    centre = rng.uniform(-0.5, 0.5, (n, 3))
    extent = rng.uniform(0.02, 0.3, (n, 3))
    yaw = rng.uniform(-np.pi, np.pi, n)
    rot = rotation_from_vectors(np.stack([np.zeros(n), np.zeros(n), yaw], 1))
    return centre, extent, rot


def test_clean_is_the_identity():
    c, e, r = _boxes(10)
    out = perturb(c, e, r, NOISE_PRESETS["clean"], np.random.default_rng(0))
    assert out[0] is c and out[1] is e and out[2] is r


@pytest.mark.parametrize("preset", ["low", "high"])
def test_noise_has_the_stated_magnitudes(preset):
    cfg = NOISE_PRESETS[preset]
    n = 20000
    c, e, r = _boxes(n)
    nc, ne, nr = perturb(c, e, r, cfg, np.random.default_rng(0))
    z = (nc - c) / (cfg.centre * e.mean(axis=1, keepdims=True))  # standardised centre noise
    assert abs(z.std() - 1.0) < 0.03 and abs(z.mean()) < 0.03
    eps = ne / e - 1.0
    assert abs(eps.std() / cfg.extent - 1.0) < 0.03
    # rotation: angle of R_noise = R' R^T; with w ~ N(0, s^2 I3), E[angle^2] = 3 s^2
    rel = nr @ np.transpose(r, (0, 2, 1))
    angle = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    assert abs(np.sqrt(np.mean(angle**2)) / (np.sqrt(3) * np.deg2rad(cfg.rotation_deg)) - 1.0) < 0.03
    # seeded: the same generator state gives the same noise
    again = perturb(c, e, r, cfg, np.random.default_rng(0))
    np.testing.assert_array_equal(again[0], nc)


def test_env_noise_touches_only_the_box_features():
    obs = {}
    for preset in ("clean", "high"):
        env = make_env("pick-cube", "franka", obs_mode="camera+kg", kg={"source": "ground_truth", "noise": preset})
        obs[preset], _ = env.reset(seed=4)
        env.close()
    clean, noisy = obs["clean"]["graph"], obs["high"]["graph"]
    m = clean["mask"]
    np.testing.assert_array_equal(clean["edges"], noisy["edges"])
    np.testing.assert_array_equal(clean["nodes"][:, GEOMETRY.stop :], noisy["nodes"][:, GEOMETRY.stop :])
    diff = np.abs(clean["nodes"][m, :3] - noisy["nodes"][m, :3])
    assert diff.max() > 1e-4 and diff.max() < 0.2
    assert not np.any(noisy["nodes"][~m])
