"""Image encoder ``f_ψ`` (docs/architecture.md §6): a small conv stack for the 64×64 wrist RGB → ``image_dim``."""

from __future__ import annotations

import torch
from torch import nn


class ImageEncoder(nn.Module):
    """Four 3×3 convs (``channels`` each, the first three stride 2, padding 1, ReLU) → flatten → Linear → LayerNorm.

    Input ``(B, C, H, W)``: uint8 in [0, 255] or float already in [0, 1]; it is scaled to [0, 1] and centred
    (``- 0.5``) inside. Any ``H, W >= 32`` works: the flatten size comes from a dummy pass at init
    (64×64 → 8×8×channels).
    """

    def __init__(self, in_shape: tuple[int, int, int], channels: int = 32, out_dim: int = 128) -> None:
        super().__init__()
        c, h, w = in_shape
        if h < 32 or w < 32:
            raise ValueError(f"ImageEncoder needs images of at least 32×32, got {h}×{w}")
        layers: list[nn.Module] = []
        for k, stride in enumerate((2, 2, 2, 1)):
            layers += [
                nn.Conv2d(c if k == 0 else channels, channels, 3, stride=stride, padding=1),
                nn.ReLU(inplace=True),
            ]
        self.convs = nn.Sequential(*layers, nn.Flatten())
        with torch.no_grad():
            flat = self.convs(torch.zeros(1, c, h, w)).shape[1]
        self.head = nn.Sequential(nn.Linear(flat, out_dim), nn.LayerNorm(out_dim))
        self.in_shape, self.out_dim = (c, h, w), out_dim
        # channels-last convs: oneDNN's CPU kernels ran the batch-128 forward + backward 10-30 % faster
        # (BENCHMARKS.md, training throughput); a state dict loads into either layout
        self.convs.to(memory_format=torch.channels_last)

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        x = rgb.float() / 255.0 if rgb.dtype == torch.uint8 else rgb.float()
        return self.head(self.convs((x - 0.5).contiguous(memory_format=torch.channels_last)))
