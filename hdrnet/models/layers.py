"""Small building blocks shared by the networks."""

from __future__ import annotations

import torch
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
    """Bilinear upsampling to ``size`` (H, W) (pixel edges aligned: ``align_corners=False``).

    On the CPU, outside autograd, an upsampling by whole factors (the flows' and the heads'
    weights' way to full resolution) runs as :func:`_upsample_by_phases`: the same values, in
    a fraction of ``F.interpolate``'s time."""
    h, w = x.shape[-2:]
    if (h, w) == tuple(size):
        return x
    fy, fx = size[0] // h, size[1] // w
    if (x.ndim == 4 and x.device.type == "cpu" and fy * h == size[0] and fx * w == size[1]
            and fy >= 1 and fx >= 1 and not (torch.is_grad_enabled() and x.requires_grad)):
        return _upsample_by_phases(_upsample_by_phases(x, fx, -1), fy, -2)
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False)


def _upsample_by_phases(x: Tensor, factor: int, dim: int) -> Tensor:
    """Bilinear upsampling of (B, C, H, W) by a whole ``factor`` along ``dim`` (-1 or -2), as
    ``F.interpolate(align_corners=False)`` does it: output sample ``factor * i + p`` lies at
    input position ``i + (p + 0.5) / factor - 0.5``, so each phase p is one interpolation
    between two shifted copies of the input at a fixed weight, written into every
    ``factor``-th output sample (edges replicated, as interpolate clamps). From 272x480 to
    1088x1920 on two threads (glibc tuned as the stream tunes it): a 2-channel flow 2.7 ms and
    7 weight maps 14.5 ms, against 6.0 and 20.1 ms for ``F.interpolate``."""
    if factor == 1:
        return x
    b, c, h, w = x.shape
    n = x.shape[dim]
    padded = F.pad(x, (1, 1, 0, 0) if dim == -1 else (0, 0, 1, 1), mode="replicate")
    before, here, after = (padded.narrow(dim, i, n) for i in range(3))
    out = x.new_empty((b, c, h, w, factor) if dim == -1 else (b, c, h, factor, w))
    for p in range(factor):
        frac = (p + 0.5) / factor - 0.5
        dst = out[..., p] if dim == -1 else out[:, :, :, p]
        if frac < 0:
            torch.lerp(here, before, -frac, out=dst)
        elif frac > 0:
            torch.lerp(here, after, frac, out=dst)
        else:
            dst.copy_(here)
    return out.view(b, c, h, w * factor) if dim == -1 else out.view(b, c, h * factor, w)
