"""Exposure: EVs and exposure times, sensor noise, quantisation, rendering an LDR exposure of HDR
and its inverse (linearisation)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import torch
from torch import Tensor

from hdrnet.photometry.response_spec import get_response
from hdrnet.photometry.responses import Response


def ev_tensor(ev: float | Tensor, like: Tensor) -> Tensor:
    """Broadcast ``ev`` (float, or shape ``like.shape[:-3]``) against an image tensor."""
    ev = torch.as_tensor(ev, dtype=like.dtype, device=like.device)
    if ev.ndim == 0:
        return ev
    if tuple(ev.shape) != tuple(like.shape[: ev.ndim]):
        raise ValueError(f"ev of shape {tuple(ev.shape)} does not match images {tuple(like.shape)}")
    return ev.reshape(*ev.shape, *([1] * (like.ndim - ev.ndim)))


def ev_from_exposure_time(
    times: Sequence[float] | Tensor, reference: float | None = None
) -> Tensor:
    """EV = log2(t / t_ref). By default t_ref is the geometric mean of the distinct times,
    so a two-exposure pattern is centred on EV 0 (e.g. 1/400 s and 1/50 s -> -1.5, +1.5)."""
    t = torch.as_tensor(times, dtype=torch.float64)
    if not torch.isfinite(t).all() or (t <= 0).any():
        raise ValueError("exposure times must be positive and finite")
    if reference is None:
        distinct = torch.unique(t)
        reference = float(torch.exp(torch.log(distinct).mean()))
    if not (reference > 0 and math.isfinite(reference)):
        raise ValueError(f"reference exposure time must be positive, got {reference}")
    return torch.log2(t / reference).to(torch.float32)


def exposure_time_from_ev(ev: float | Tensor, reference: float = 1.0) -> Tensor:
    """t = t_ref * 2**EV."""
    return reference * torch.exp2(torch.as_tensor(ev, dtype=torch.float64))


@dataclass(frozen=True)
class NoiseModel:
    """Poisson-Gaussian sensor noise on the linear exposure x in [0, 1] (full well = 1).

    variance = shot * x + read**2. ``shot`` = 1 / (electrons at full well); ``read`` is the
    read-noise standard deviation in the same units. Defaults are a mid-range phone sensor.
    """

    shot: float = 1e-3
    read: float = 2e-3

    def sample(self, x: Tensor, generator: torch.Generator | None = None) -> Tensor:
        std = (self.shot * x.clamp_min(0.0) + self.read**2).sqrt()
        noise = torch.randn(x.shape, generator=generator, device=x.device, dtype=x.dtype)
        return x + std * noise


def quantize(y: Tensor, bits: int | None) -> Tensor:
    """Round code values to ``bits`` bits (8, 10, 12 or 16); straight-through gradient."""
    if bits is None:
        return y
    if bits not in (8, 10, 12, 16):
        raise ValueError(f"bit depth must be 8, 10, 12 or 16, got {bits}")
    levels = float(2**bits - 1)
    q = torch.round(y * levels) / levels
    return y + (q - y).detach()


def expose(
    hdr: Tensor,
    ev: float | Tensor,
    response: Response | str = "srgb",
    noise: NoiseModel | None = None,
    bits: int | None = 8,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Render an LDR exposure of an HDR image.

    Args:
        hdr: linear HDR in EV-0 units, (..., 3, H, W), >= 0.
        ev: exposure in stops, float or shape ``hdr.shape[:-3]``.
        response: camera response (object or spec for :func:`get_response`).
        noise: sensor noise added to the linear exposure before clipping; None = noiseless.
        bits: quantisation depth; None keeps continuous codes.
        generator: torch RNG for the noise (deterministic rendering).

    Returns:
        Code values in [0, 1], same shape as ``hdr``.
    """
    response = get_response(response)
    x = hdr * torch.exp2(ev_tensor(ev, hdr))
    if noise is not None:
        x = noise.sample(x, generator)
    y = response.forward(x.clamp(0.0, 1.0))
    return quantize(y, bits)


def linearize(ldr: Tensor, response: Response | str = "srgb") -> Tensor:
    """Linear exposure x = f^-1(y) of code values."""
    return get_response(response).inverse(ldr)


def ldr_to_hdr(ldr: Tensor, ev: float | Tensor, response: Response | str = "srgb") -> Tensor:
    """HDR estimate in EV-0 units of one LDR frame: f^-1(y) / 2**ev."""
    return linearize(ldr, response) * torch.exp2(-ev_tensor(ev, ldr))


def match_gains(ev_a: Tensor, ev_b: Tensor) -> tuple[Tensor, Tensor]:
    """Exposure matching of a pair, (B,) each: the darker frame's gain up to the brighter
    one's EV, and 1 for the brighter."""
    return torch.exp2((ev_b - ev_a).clamp_min(0.0)), torch.exp2((ev_a - ev_b).clamp_min(0.0))
