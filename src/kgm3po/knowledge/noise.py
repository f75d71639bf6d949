"""Node-box noise for the perception-quality ablation (docs/architecture.md §5), applied to the tensors before encoding.

Per node and per step: centre ``+ N(0, (alpha_c * mean_extent)^2)`` per axis, extent ``* (1 + eps)`` with
``eps ~ N(0, sigma_e^2)`` per axis, orientation ``R <- exp([w]x) R`` with ``w ~ N(0, sigma_r^2 I_3)`` (a full
SO(3) perturbation, which is why node orientations are stored as 6-D rotations). The belief itself and the
relations are left clean; only what the network sees is perturbed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kgm3po.settings import unknown


@dataclass(frozen=True)
class NoiseConfig:
    """One noise level."""

    centre: float = 0.0
    """alpha_c: centre std as a fraction of the node's mean extent."""
    extent: float = 0.0
    """sigma_e: relative extent std."""
    rotation_deg: float = 0.0
    """sigma_r: std of each rotation-vector component, degrees."""

    @property
    def clean(self) -> bool:
        return self.centre == 0.0 and self.extent == 0.0 and self.rotation_deg == 0.0


NOISE_PRESETS: dict[str, NoiseConfig] = {
    "clean": NoiseConfig(),
    "low": NoiseConfig(0.02, 0.05, 5.0),
    "high": NoiseConfig(0.05, 0.10, 5.0),
}


def noise_preset(name: str) -> NoiseConfig:
    if name not in NOISE_PRESETS:
        raise unknown("graph noise preset", name, NOISE_PRESETS, "presets")
    return NOISE_PRESETS[name]


def rotation_from_vectors(w: np.ndarray) -> np.ndarray:
    """Rodrigues: (n, 3) rotation vectors -> (n, 3, 3) matrices."""
    theta = np.linalg.norm(w, axis=1)[:, None, None]
    k = np.zeros((len(w), 3, 3))
    x, y, z = w[:, 0], w[:, 1], w[:, 2]
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 0], k[:, 1, 2], k[:, 2, 0], k[:, 2, 1] = -z, y, z, -x, -y, x
    safe = np.where(theta > 1e-12, theta, 1.0)
    a = np.where(theta > 1e-12, np.sin(theta) / safe, 1.0)
    b = np.where(theta > 1e-12, (1.0 - np.cos(theta)) / safe**2, 0.5)
    return np.eye(3) + a * k + b * (k @ k)


def perturb(
    centre: np.ndarray, extent: np.ndarray, rotation: np.ndarray, cfg: NoiseConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noisy copies of (n, 3) centres, (n, 3) extents and (n, 3, 3) rotations; ``clean`` returns the inputs."""
    if cfg.clean:
        return centre, extent, rotation
    n = len(centre)
    scale = cfg.centre * extent.mean(axis=1, keepdims=True)
    c = centre + rng.standard_normal((n, 3)) * scale
    e = extent * (1.0 + cfg.extent * rng.standard_normal((n, 3)))
    w = np.deg2rad(cfg.rotation_deg) * rng.standard_normal((n, 3))
    return c, np.abs(e), rotation_from_vectors(w) @ rotation
