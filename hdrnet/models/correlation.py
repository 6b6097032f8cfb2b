"""FlowNet-style correlation layer in pure torch (no compiled extension)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["correlation", "Correlation"]


def correlation(f1: Tensor, f2: Tensor, max_displacement: int = 4) -> Tensor:
    """Cost volume between two feature maps (Dosovitskiy et al., FlowNetC, 1-px kernel, stride 1).

    out[:, k, y, x] = mean_c f1[:, c, y, x] * f2[:, c, y + dy_k, x + dx_k] for the
    (2d+1)^2 displacements k = (dy + d) * (2d+1) + (dx + d) in raster order, d = max_displacement.
    f2 is zero-padded. One padded copy of f2, then one fused multiply-sum per displacement on
    slices (views, no copies). Measured on 2 x 48 x 64 x 64 features, d = 4, 2 CPU threads:
    10 ms, against 114 ms for a single einsum over unfolded windows (the einsum materialises
    the (2d+1)-fold window tensor).

    Args:
        f1, f2: (B, C, H, W).

    Returns:
        (B, (2d+1)^2, H, W).
    """
    if f1.shape != f2.shape:
        raise ValueError(f"correlation needs equal shapes, got {tuple(f1.shape)}, {tuple(f2.shape)}")
    _, c, h, w = f1.shape
    d = max_displacement
    k = 2 * d + 1
    f2p = F.pad(f2, (d, d, d, d))
    costs = [
        (f1 * f2p[:, :, dy:dy + h, dx:dx + w]).sum(1, keepdim=True)
        for dy in range(k)
        for dx in range(k)
    ]
    return torch.cat(costs, 1) / c  # [B, k*k, H, W]


class Correlation(nn.Module):
    """Module wrapper of :func:`correlation`."""

    def __init__(self, max_displacement: int = 4) -> None:
        super().__init__()
        self.max_displacement = max_displacement

    def forward(self, f1: Tensor, f2: Tensor) -> Tensor:
        return correlation(f1, f2, self.max_displacement)


def displacements(max_displacement: int, device: torch.device | None = None,
                  dtype: torch.dtype = torch.float32) -> Tensor:
    """The (2d+1)^2 displacements of :func:`correlation` in its channel order, ((2d+1)^2, 2) as
    (dx, dy) in pixels."""
    r = torch.arange(-max_displacement, max_displacement + 1, device=device, dtype=dtype)
    dy, dx = torch.meshgrid(r, r, indexing="ij")
    return torch.stack([dx.flatten(), dy.flatten()], 1)


def soft_argmax(cost: Tensor, max_displacement: int, sharpness: Tensor | float) -> Tensor:
    """Expected displacement under softmax(sharpness * cost) over the displacements.

    Args:
        cost: (B, (2d+1)^2, H, W) from :func:`correlation`.
        sharpness: inverse temperature (scalar tensor or float).

    Returns:
        (B, 2, H, W) flow in pixels of the cost's grid.
    """
    p = torch.softmax(cost * sharpness, dim=1)  # [B, K, H, W]
    disp = displacements(max_displacement, cost.device, cost.dtype)  # [K, 2]
    return torch.einsum("bkhw,kc->bchw", p, disp)
