"""Small building blocks shared by the networks."""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["conv", "pad_to_multiple", "crop_to", "downsample", "upsample_to"]

#: negative slope of the LeakyReLU used throughout (FlowNet's choice)
LEAKY_SLOPE = 0.1


def conv(cin: int, cout: int, stride: int = 1, kernel: int = 3, act: bool = True) -> nn.Sequential:
    """3x3 (by default) convolution followed by LeakyReLU."""
    layers: list[nn.Module] = [nn.Conv2d(cin, cout, kernel, stride, kernel // 2)]
    if act:
        layers.append(nn.LeakyReLU(LEAKY_SLOPE, inplace=True))
    return nn.Sequential(*layers)


def pad_to_multiple(x: Tensor, multiple: int) -> tuple[Tensor, tuple[int, int]]:
    """Replicate-pad the last two dims of x (..., H, W) up to multiples of ``multiple``.

    Returns the padded tensor and the original (H, W) for :func:`crop_to`.
    """
    h, w = x.shape[-2:]
    ph, pw = (-h) % multiple, (-w) % multiple
    if ph == 0 and pw == 0:
        return x, (h, w)
    shape = x.shape
    flat = x.reshape(-1, *shape[-3:]) if x.ndim > 4 else x
    flat = F.pad(flat, (0, pw, 0, ph), mode="replicate")
    return flat.reshape(*shape[:-2], h + ph, w + pw), (h, w)


def crop_to(x: Tensor, size: tuple[int, int]) -> Tensor:
    """Crop the last two dims of x to ``size`` (H, W) from the top left."""
    return x[..., : size[0], : size[1]]


def downsample(x: Tensor, factor: int) -> Tensor:
    """Area (box) downsampling by an integer factor; H and W must be multiples of it."""
    if factor == 1:
        return x
    return F.avg_pool2d(x, factor)


def upsample_to(x: Tensor, size: tuple[int, int]) -> Tensor:
    """Bilinear upsampling to ``size`` (H, W)."""
    if tuple(x.shape[-2:]) == tuple(size):
        return x
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False)
