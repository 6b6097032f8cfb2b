"""Backward warping with kornia, and flow resizing.

Flow convention (shared/DESIGN.md): (B, 2, H, W) in pixels, channel 0 = x (right), 1 = y (down);
``flow_a_to_b`` holds for each pixel of a the displacement to its match in b, so
``backward_warp(b, flow_a_to_b) ≈ a``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from kornia.core.check import KORNIA_CHECK_SHAPE
from kornia.geometry import create_meshgrid
from kornia.geometry.transform import remap
from torch import Tensor

from hdrnet.models.layers import upsample_to

__all__ = ["backward_warp", "resize_flow", "sample_coords"]


def sample_coords(flow: Tensor) -> tuple[Tensor, Tensor]:
    """Absolute sampling positions p + flow(p) as two planar maps x, y, each (B, H, W) in
    pixels (planar: adding the flow's channels to the grid's reads them contiguously, where
    an interleaved (B, H, W, 2) sum would transpose the flow first, ~4x slower at 1080p)."""
    KORNIA_CHECK_SHAPE(flow, ["B", "2", "H", "W"])
    _, _, h, w = flow.shape
    grid = create_meshgrid(h, w, normalized_coordinates=False, device=flow.device,
                           dtype=flow.dtype)  # [1, H, W, 2]
    return grid[..., 0] + flow[:, 0], grid[..., 1] + flow[:, 1]


def _normalized_coords(flow: Tensor) -> tuple[Tensor, Tensor]:
    """:func:`sample_coords` in grid_sample's normalised units (align_corners=True: -1 and 1
    are the outermost pixel centres), each map made in one pass: the grid's coordinate plus
    the flow times 2 / (side - 1). Normalising the pixel maps afterwards, as kornia's remap
    does for pixel coordinates, takes several more full-resolution passes (a 3-channel 1080p
    warp: 105 -> 41 ms on two threads)."""
    _, _, h, w = flow.shape
    xs = torch.linspace(-1.0, 1.0, w, dtype=flow.dtype, device=flow.device)
    ys = torch.linspace(-1.0, 1.0, h, dtype=flow.dtype, device=flow.device)
    map_x = torch.add(xs.view(1, 1, w), flow[:, 0], alpha=2.0 / max(w - 1, 1))
    map_y = torch.add(ys.view(1, h, 1), flow[:, 1], alpha=2.0 / max(h - 1, 1))
    return map_x, map_y


def backward_warp(image: Tensor, flow: Tensor, padding_mode: str = "border",
                  mode: str = "bilinear") -> Tensor:
    """Warp ``image`` (the frame b) onto the frame a with ``flow`` a->b.

    Args:
        image: (B, C, H, W).
        flow: (B, 2, H, W) in pixels.
        padding_mode: what out-of-frame samples read: "border" (nearest edge pixel) or "zeros".
            Out-of-frame pixels are flagged by :func:`hdrnet.models.occlusion.out_of_frame`.
        mode: "bilinear", or "bicubic" (grid_sample's cubic convolution, a = -0.75: sharper
            at sub-pixel shifts, where a bilinear sample blurs, but it can overshoot an edge
            by up to ~10 % of its step, so the caller clamps a bounded image).

    Returns:
        (B, C, H, W): ``image`` sampled at p + flow(p) (align_corners=True).

    Example:
        >>> img = torch.rand(1, 3, 8, 8)
        >>> torch.allclose(backward_warp(img, torch.zeros(1, 2, 8, 8)), img, atol=1e-5)
        True
    """
    KORNIA_CHECK_SHAPE(image, ["B", "C", "H", "W"])
    if flow.shape[-2:] != image.shape[-2:] or flow.shape[0] != image.shape[0]:
        raise ValueError(f"flow {tuple(flow.shape)} does not match image {tuple(image.shape)}")
    if mode not in ("bilinear", "bicubic"):
        raise ValueError(f"mode must be 'bilinear' or 'bicubic', got {mode!r}")
    map_x, map_y = _normalized_coords(flow)
    return remap(image, map_x, map_y, mode=mode, padding_mode=padding_mode,
                 align_corners=True, normalized_coordinates=True)


def resize_flow(flow: Tensor, size: tuple[int, int]) -> Tensor:
    """Resize a flow field to ``size`` = (H, W), scaling its vectors to the new pixel units.

    The grids are related as a pyramid is (pixel edges aligned, ``align_corners=False``), so a
    vector scales by exactly W/w and H/h: a 1-px motion at 1/2 resolution is 2 px at full.

    Args:
        flow: (B, 2, h, w) in pixels of the (h, w) grid.

    Returns:
        (B, 2, H, W) in pixels of the (H, W) grid.
    """
    h, w = flow.shape[-2:]
    if (h, w) == tuple(size):
        return flow
    scale = torch.tensor([size[1] / w, size[0] / h], dtype=flow.dtype,
                         device=flow.device).view(1, 2, 1, 1)
    if size[0] * size[1] > h * w:  # interpolation is linear: scale on the smaller grid
        return upsample_to(flow * scale, size)
    return F.interpolate(flow, size=size, mode="bilinear", align_corners=False) * scale
