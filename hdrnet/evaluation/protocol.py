"""The evaluation protocol of the field's HDR video benchmarks, per frame.

Every metric works on HDR in the dataset's own units (e.g. DeepHDRVideo's darkest-exposure
units), normalised as the published test scripts do:

- d = max(GT) if max(GT) > 1 else 1 (over all pixels and channels); both the prediction and
  the ground truth are divided by the same d and clipped to [0, 1]: h = clip(H / d, 0, 1).
- PSNR-T: PSNR (peak 1) of the μ-law tone map T(h) = log(1 + μh) / log(1 + μ), μ = 5000.
- PSNR-L: PSNR (peak 1) of h.
- SSIM-T: SSIM of T(h) (torchmetrics: 11x11 Gaussian window, σ = 1.5, data range 1), the mean
  over pixels and channels.
- PU21-PSNR: PSNR (peak 256) of PU21-encoded absolute values h * L_peak, L_peak =
  :data:`DISPLAY_PEAK` cd/m^2 (the GT's maximum shown at the peak of an HDR display).

Means are over frames (one value per frame first), never over the pixels of a whole set.
These are not :mod:`hdrnet.metrics`' training metrics, which normalise by the saturation
point 2^(-EV_min) of shared/DESIGN.md instead of the ground truth's maximum.
"""

from __future__ import annotations

import torch
from torch import Tensor
from torchmetrics.functional.image import structural_similarity_index_measure

from hdrnet.evaluation.pu21 import PU21_PEAK, pu21_encode
from hdrnet.metrics import psnr
from hdrnet.photometry import hat_weight, ldr_to_hdr, mu_law

__all__ = [
    "DISPLAY_PEAK",
    "METRICS",
    "frame_metrics",
    "gt_divisor",
    "normalise_pair",
    "psnr_l",
    "psnr_t",
    "pu21_psnr",
    "replace_well_exposed",
    "ssim_t",
]

#: Peak luminance (cd/m^2) the normalised HDR is shown at for PU21: the HDR display of the
#: PU21 reference implementation's example (gfxdisp/pu21 README, ``L_peak = 4000``).
DISPLAY_PEAK = 4000.0
#: SSIM's Gaussian window (Wang et al. 2004): 11x11, σ = 1.5 (torchmetrics' defaults).
SSIM_KERNEL = 11
SSIM_SIGMA = 1.5
#: The per-frame metrics, in results.csv's column order.
METRICS = ("psnr_t", "psnr_l", "ssim_t", "pu21_psnr")


def _check(pred: Tensor, gt: Tensor) -> None:
    if pred.ndim != 4 or pred.shape != gt.shape or pred.shape[1] != 3:
        raise ValueError(f"pred and gt must both be (B, 3, H, W), got {tuple(pred.shape)} and "
                         f"{tuple(gt.shape)}")


def gt_divisor(gt: Tensor) -> Tensor:
    """d = max(GT) where it exceeds 1, else 1, per frame.

    Shape:
        - gt: (B, 3, H, W); output (B,).
    """
    peak = gt.flatten(1).amax(1)
    return torch.where(peak > 1.0, peak, torch.ones_like(peak))


def normalise_pair(pred: Tensor, gt: Tensor) -> tuple[Tensor, Tensor]:
    """Both divided by the GT's divisor :func:`gt_divisor` and clipped to [0, 1].

    Shape:
        - pred, gt: (B, 3, H, W); outputs the same.
    """
    _check(pred, gt)
    d = gt_divisor(gt).view(-1, 1, 1, 1)
    return (pred / d).clamp(0.0, 1.0), (gt / d).clamp(0.0, 1.0)


def psnr_t(pred: Tensor, gt: Tensor) -> Tensor:
    """PSNR-T (dB) per frame: PSNR of the μ-law tone-mapped normalised HDR. (B,3,H,W) -> (B,)."""
    p, g = normalise_pair(pred, gt)
    return psnr(mu_law(p), mu_law(g))


def psnr_l(pred: Tensor, gt: Tensor) -> Tensor:
    """PSNR-L (dB) per frame: PSNR of the normalised linear HDR. (B,3,H,W) -> (B,)."""
    p, g = normalise_pair(pred, gt)
    return psnr(p, g)


def ssim_t(pred: Tensor, gt: Tensor) -> Tensor:
    """SSIM-T per frame: SSIM of the μ-law tone-mapped normalised HDR. (B,3,H,W) -> (B,)."""
    p, g = normalise_pair(pred, gt)
    return structural_similarity_index_measure(
        mu_law(p).double(), mu_law(g).double(), gaussian_kernel=True, sigma=SSIM_SIGMA,
        kernel_size=SSIM_KERNEL, data_range=1.0, reduction="none").float()


def pu21_psnr(pred: Tensor, gt: Tensor, display_peak: float = DISPLAY_PEAK) -> Tensor:
    """PU21-PSNR (dB) per frame: PSNR (peak 256) of PU21 values of h * display_peak.

    Shape:
        - pred, gt: (B, 3, H, W); output (B,).
    """
    p, g = normalise_pair(pred, gt)
    a, b = pu21_encode(p.double() * display_peak), pu21_encode(g.double() * display_peak)
    mse = (a - b).pow(2).flatten(1).mean(1)
    return psnr_from_mse(mse, PU21_PEAK).float()


def psnr_from_mse(mse: Tensor, peak: float) -> Tensor:
    """10 log10(peak^2 / mse), capped where mse vanishes as :func:`hdrnet.metrics.psnr` is."""
    floor = (peak**2) * 1e-10  # the same 100 dB cap as hdrnet.metrics.psnr
    return 10.0 * torch.log10(peak**2 / mse.clamp_min(floor))


@torch.no_grad()
def frame_metrics(pred: Tensor, gt: Tensor) -> dict[str, Tensor]:
    """Every metric of :data:`METRICS` per frame, as (B,) tensors (float64 arithmetic).

    Shape:
        - pred, gt: (B, 3, H, W) HDR in the dataset's units.
    """
    pred, gt = pred.double(), gt.double()
    return {"psnr_t": psnr_t(pred, gt).float(), "psnr_l": psnr_l(pred, gt).float(),
            "ssim_t": ssim_t(pred, gt), "pu21_psnr": pu21_psnr(pred, gt)}


def replace_well_exposed(pred: Tensor, ref_ldr: Tensor, ref_lin: Tensor, ref_ev: Tensor,
                         hdr_scale: Tensor | float = 1.0) -> Tensor:
    """The practice of some published test scripts: the prediction replaced by the linearised
    reference frame wherever that frame is well exposed. Only for the separately reported
    ``*_replaced`` columns, never for the main figures.

    Well exposed: every channel's code inside [0.05, 0.95], i.e. where
    :func:`hdrnet.photometry.hat_weight` (the project's Debevec-style weight) is 1.

    Args:
        pred: prediction in the dataset's units.
        ref_ldr: the reference frame's codes.
        ref_lin: its linearisation (``linearize(ref_ldr, response)``).
        ref_ev: its EV.
        hdr_scale: dataset units per EV-0 unit.

    Shape:
        - pred, ref_ldr, ref_lin: (B, 3, H, W); ref_ev: (B,); output (B, 3, H, W).
    """
    ref_hdr = ldr_to_hdr(ref_lin, ref_ev.to(ref_lin.dtype), "linear")  # lin / 2^EV
    scale = torch.as_tensor(hdr_scale, dtype=pred.dtype, device=pred.device).reshape(-1, 1, 1, 1)
    ref_hdr = ref_hdr.to(pred.dtype) * scale
    well = hat_weight(ref_ldr) >= 1.0  # [B, 1, H, W]
    return torch.where(well, ref_hdr, pred)
