"""Quality metrics of shared/DESIGN.md: PSNR-T, PSNR-L, SSIM-T on normalised HDR, flow EPE.

All return one value per frame (B,); report means over frames.
"""

from __future__ import annotations

import torch
from kornia.metrics import ssim as kornia_ssim
from torch import Tensor

from hdrnet.photometry import normalize_hdr, tonemapped

__all__ = ["psnr", "psnr_t", "psnr_l", "ssim_t", "epe", "hdr_metrics", "psnr_l_brightest"]

#: SSIM window (Wang et al. 2004 use an 11x11 Gaussian)
SSIM_WINDOW = 11
#: MSE floor: caps PSNR at 100 dB for identical images
_MSE_FLOOR = 1e-10


def psnr(pred: Tensor, target: Tensor) -> Tensor:
    """PSNR with peak 1 per image, (B, C, H, W) -> (B,)."""
    mse = (pred - target).pow(2).flatten(1).mean(1)
    return -10.0 * torch.log10(mse.clamp_min(_MSE_FLOOR))


def psnr_l(pred: Tensor, target: Tensor, ev_min: Tensor | float) -> Tensor:
    """PSNR of linear HDR normalised by the saturation point 2^(-EV_min)."""
    return psnr(normalize_hdr(pred, ev_min), normalize_hdr(target, ev_min))


def psnr_t(pred: Tensor, target: Tensor, ev_min: Tensor | float) -> Tensor:
    """PSNR of the μ-law tone-mapped normalised HDR."""
    return psnr(tonemapped(pred, ev_min), tonemapped(target, ev_min))


def ssim_t(pred: Tensor, target: Tensor, ev_min: Tensor | float) -> Tensor:
    """SSIM of the μ-law tone-mapped normalised HDR, mean over pixels and channels."""
    return kornia_ssim(tonemapped(pred, ev_min), tonemapped(target, ev_min), SSIM_WINDOW).flatten(1).mean(1)


def epe(flow: Tensor, target: Tensor, valid: Tensor | None = None) -> Tensor:
    """Mean end-point error in pixels per flow field, (B, 2, H, W) -> (B,); ``valid`` (B, 1, H, W)
    restricts the mean (e.g. to non-occluded pixels)."""
    err = (flow - target).pow(2).sum(1, keepdim=True).sqrt()
    if valid is None:
        return err.flatten(1).mean(1)
    return (err * valid).flatten(1).sum(1) / valid.flatten(1).sum(1).clamp_min(1.0)


@torch.no_grad()
def hdr_metrics(pred: Tensor, target: Tensor, ev_min: Tensor | float) -> dict[str, Tensor]:
    """PSNR-T, PSNR-L and SSIM-T per frame, as a dict of (B,) tensors."""
    return {
        "psnr_t": psnr_t(pred, target, ev_min),
        "psnr_l": psnr_l(pred, target, ev_min),
        "ssim_t": ssim_t(pred, target, ev_min),
    }


#: share of the ground truth's brightest pixels that :func:`psnr_l_brightest` scores: where
#: clipped highlights must come from the darker neighbours (most of the squared linear error)
BRIGHTEST_FRACTION = 0.04


def psnr_l_brightest(pred: Tensor, target: Tensor, ev_min: Tensor | float,
                     fraction: float = BRIGHTEST_FRACTION, weight: Tensor | None = None) -> Tensor:
    """PSNR-L over the ``fraction`` brightest pixels of the target (by max channel), (B,).
    ``weight`` (B, 1, H, W): those pixels' squared errors averaged with these weights (e.g.
    1 where a pixel is visible, 0 where it is not)."""
    a, b = normalize_hdr(pred, ev_min), normalize_hdr(target, ev_min)
    key = b.amax(1).flatten(1)  # [B, H*W]
    count = max(1, int(round(fraction * key.shape[1])))
    idx = key.topk(count, dim=1).indices  # [B, count]
    err = (a - b).pow(2).mean(1).flatten(1).gather(1, idx)
    if weight is None:
        mse = err.mean(1)
    else:
        w = weight.flatten(1).gather(1, idx)
        mse = (err * w).sum(1) / w.sum(1).clamp_min(1e-12)
    return -10.0 * torch.log10(mse.clamp_min(_MSE_FLOOR))
