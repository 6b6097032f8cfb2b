"""Occlusion masks from forward-backward flow consistency and out-of-frame tests, and the seed's
occlusion fixing (Fig. 4): an occluded region of one warped neighbour is filled from the other.

Masks are soft (sigmoids of a margin) so the whole graph stays differentiable; 1 = occluded.
"""

from __future__ import annotations

import torch
from kornia.core.check import KORNIA_CHECK_SHAPE
from torch import Tensor

from hdrnet.models.layers import crop_to, pad_to_multiple, upsample_to
from hdrnet.models.warp import backward_warp, resize_flow, sample_coords

__all__ = ["fb_inconsistency", "out_of_frame", "occlusion_mask", "fill_occlusions",
           "warp_with_mask", "fb_tolerance", "warp_agreement"]

#: forward-backward thresholds |f_ab + f_ba(p + f_ab)|^2 > α1 (|f_ab|^2 + |f_ba|^2) + α2,
#: from Sundaram et al. (ECCV 2010), as used by UnFlow (Meister et al., AAAI 2018).
FB_ALPHA1 = 0.01
FB_ALPHA2 = 0.5
#: softness of the consistency test, in px^2 of squared flow error: a consistent pixel
#: (error 0, bound >= α2) scores sigmoid(-α2 / T) < 0.01
FB_TEMPERATURE = 0.1
#: the consistency test's α2 and softness for a reference's brighter neighbours, times these
#: (:func:`fb_tolerance`). A brighter neighbour's warp fills a dark reference's shadows, and
#: where its flow is flagged the refinement falls back to the reference itself, gained up and
#: noisy; at slow motion most such flags are the flows' sub-pixel noise (12 photo windows at
#: 256², 2 exposures, PSNR-T slow / fast: 31.42 / 30.96 dB as before, 31.50 / 30.96 with 4x,
#: 31.56 / 30.94 with 16x; occlusion fixing off altogether 31.48 / 30.00). A darker neighbour
#: keeps the strict test: its warp brings the highlights, where a wrong pixel costs most
BRIGHTER_TOLERANCE = 16.0
#: the merge's trust in two warped neighbours of one exposure: exp(-(d / WARP_AGREEMENT)²) of
#: their mean absolute code difference d (:func:`warp_agreement`). Where one of them is
#: misaligned they differ, and the merge takes that pixel from the reference and the refined
#: exposure instead of averaging a ghost in. 12 photo windows at 256², PSNR-T / PSNR-L slow,
#: fast: 2 exposures without 31.56 / 37.43, 30.94 / 33.83 dB; 0.1: 31.67 / 37.52, 30.98 /
#: 33.83; 0.05: 31.73 / 37.56, 31.00 / 33.83; 0.025: 31.74 / 37.57, 30.97 / 33.83 (SSIM-T
#: 0.885 against 0.887); 3 exposures without 36.16 / 36.33, 32.46 / 29.47; 0.05: 36.26 /
#: 36.33, 32.48 / 29.48
WARP_AGREEMENT = 0.05
#: softness of the out-of-frame test, in pixels
OOF_TEMPERATURE = 0.25
#: a match counts as inside the frame up to this far past the outermost pixel centre, so border
#: pixels with zero flow score sigmoid(-1 / 0.25) < 0.02
OOF_MARGIN = 1.0


def fb_inconsistency(flow_ab: Tensor, flow_ba: Tensor, alpha1: float = FB_ALPHA1,
                     alpha2: float = FB_ALPHA2, temperature: float = FB_TEMPERATURE,
                     back: Tensor | None = None) -> Tensor:
    """Soft forward-backward inconsistency of ``flow_ab``, (B, 1, H, W) in [0, 1].

    A pixel p of a is consistent when following f_ab to b and f_ba back returns to p.
    ``back``: f_ba already warped by f_ab, where the caller warped it with other channels.
    """
    return torch.sigmoid(_fb_logit(flow_ab, flow_ba, alpha1, alpha2, temperature, back))


def _fb_logit(flow_ab: Tensor, flow_ba: Tensor, alpha1: float, alpha2: float,
              temperature: float, back: Tensor | None) -> Tensor:
    """:func:`fb_inconsistency` before its sigmoid."""
    KORNIA_CHECK_SHAPE(flow_ab, ["B", "2", "H", "W"])
    KORNIA_CHECK_SHAPE(flow_ba, ["B", "2", "H", "W"])
    if back is None:
        back = backward_warp(flow_ba, flow_ab)  # f_ba at p + f_ab(p), [B, 2, H, W]
    err = (flow_ab + back).pow(2).sum(1, keepdim=True)
    bound = alpha1 * (flow_ab.pow(2).sum(1, keepdim=True) + back.pow(2).sum(1, keepdim=True)) + alpha2
    return (err - bound) / temperature


def out_of_frame(flow: Tensor, temperature: float = OOF_TEMPERATURE,
                 margin: float = OOF_MARGIN) -> Tensor:
    """Soft mask (B, 1, H, W) of pixels whose match p + flow(p) falls outside the frame."""
    return torch.sigmoid(_oof_logit(flow, temperature, margin))


def _oof_logit(flow: Tensor, temperature: float, margin: float,
               extent: tuple[float, float, float, float] | None = None) -> Tensor:
    """:func:`out_of_frame` before its sigmoid. ``extent``: the frame's outermost pixel centres
    (x0, x1, y0, y1) in the flow grid's coordinates (default: the grid's own, 0..w-1, 0..h-1)."""
    _, _, h, w = flow.shape
    x0, x1, y0, y1 = (0.0, w - 1.0, 0.0, h - 1.0) if extent is None else extent
    x, y = sample_coords(flow)  # [B, H, W] each
    # signed distance inside the frame [x0, x1] x [y0, y1]; negative outside
    inside = torch.minimum(torch.minimum(x - x0, x1 - x), torch.minimum(y - y0, y1 - y))
    return (-(inside + margin) / temperature).unsqueeze(1)


def fb_tolerance(darker: Tensor) -> Tensor:
    """Per row (B,) of a reference's neighbours: whether they are darker than it -> the factor
    (B, 1, 1, 1) on the consistency test's α2 and softness (:data:`BRIGHTER_TOLERANCE` for
    brighter neighbours, 1 for darker ones)."""
    one = torch.ones((), dtype=torch.float32, device=darker.device)
    return torch.where(darker, one, BRIGHTER_TOLERANCE * one).view(-1, 1, 1, 1)


def occlusion_mask(flow_ab: Tensor, flow_ba: Tensor, back: Tensor | None = None,
                   tolerance: Tensor | float = 1.0) -> Tensor:
    """Pixels of a with no reliable match in b: FB inconsistent or out of frame (soft union).
    ``back`` as for :func:`fb_inconsistency`; ``tolerance`` (a number or (B, 1, 1, 1)) scales
    the consistency test's α2 and softness (:func:`fb_tolerance`)."""
    fb = fb_inconsistency(flow_ab, flow_ba, FB_ALPHA1, FB_ALPHA2 * tolerance,
                          FB_TEMPERATURE * tolerance, back=back)
    oof = out_of_frame(flow_ab)
    return 1.0 - (1.0 - fb) * (1.0 - oof)


def _grid_occlusion_mask(flow_ab: Tensor, flow_ba: Tensor, scale: int,
                         tolerance: Tensor | float = 1.0) -> Tensor:
    """:func:`occlusion_mask` of full-resolution flows that are smooth at 1/scale: both tests'
    logits computed there (the flows, edge-padded to a multiple of ``scale``, resized back to
    that grid; the bounds in frame pixels, and the frame's outermost pixel centres where they
    fall on the grid), upsampled, and only the sigmoids and their union at full resolution, as
    sharp as the full-resolution test."""
    size = flow_ab.shape[-2:]
    ab, ba = pad_to_multiple(flow_ab, scale)[0], pad_to_multiple(flow_ba, scale)[0]
    small = (ab.shape[-2] // scale, ab.shape[-1] // scale)
    ab, ba = resize_flow(ab, small), resize_flow(ba, small)
    # frame pixel p lies at grid position (p + 0.5) / scale - 0.5
    extent = tuple((p + 0.5) / scale - 0.5 for p in (0, size[1] - 1, 0, size[0] - 1))
    logits = torch.cat([
        _fb_logit(ab, ba, FB_ALPHA1, FB_ALPHA2 * tolerance / scale**2,
                  FB_TEMPERATURE * tolerance / scale**2, None),
        _oof_logit(ab, OOF_TEMPERATURE / scale, OOF_MARGIN / scale, extent)], 1)
    keep = torch.sigmoid(crop_to(upsample_to(logits, (small[0] * scale, small[1] * scale)),
                                 size).neg_())  # 1 - mask, per test
    return 1.0 - keep[:, :1] * keep[:, 1:]


def fill_occlusions(warp_a: Tensor, warp_b: Tensor, occ_a: Tensor, occ_b: Tensor
                    ) -> tuple[Tensor, Tensor]:
    """Occlusion fixing (seed Fig. 4): fill each warped neighbour where it is occluded from the
    other one, where that one is visible; where both are occluded the original is kept.

    Args:
        warp_a, warp_b: (B, C, H, W) two neighbours of the same exposure warped onto the reference.
        occ_a, occ_b: (B, 1, H, W) their occlusion masks.
    """
    fixed_a = warp_a + occ_a * (1.0 - occ_b) * (warp_b - warp_a)
    fixed_b = warp_b + occ_b * (1.0 - occ_a) * (warp_a - warp_b)
    return fixed_a, fixed_b


def warp_agreement(code_a: Tensor, code_b: Tensor) -> Tensor:
    """How far (0..1) two warped neighbours of one exposure agree, per pixel: exp(-(d / s)²)
    of their mean absolute difference d over channels (dim -3), s = :data:`WARP_AGREEMENT`.
    (..., C, H, W) canonical codes each -> (..., 1, H, W)."""
    d = (code_a - code_b).abs().mean(-3, keepdim=True)
    return torch.exp(-(d / WARP_AGREEMENT).square())


def warp_with_mask(image: Tensor, flow_ab: Tensor, flow_ba: Tensor, scale: int = 1,
                   tolerance: Tensor | float = 1.0) -> tuple[Tensor, Tensor]:
    """``image`` (frame b) warped onto a by ``flow_ab``, and the occlusion mask of ``flow_ab``.

    ``scale`` > 1: the flows are smooth at 1/scale of the frame (the flow CNN's grid, whence
    they were upsampled), and the tests run there (:func:`_grid_occlusion_mask`): the warp
    moves the image's channels alone, and only the masks' sigmoids run at full resolution.
    At ``scale`` 1 the image and the backward flow the consistency test needs are sampled at
    the same positions, so they are warped in one call (the values are those of two separate
    warps).

    ``tolerance``: as for :func:`occlusion_mask`.

    Returns:
        (B, C, H, W) warped image, (B, 1, H, W) mask (1 = occluded).
    """
    if scale > 1:
        return (backward_warp(image, flow_ab),
                _grid_occlusion_mask(flow_ab, flow_ba, scale, tolerance))
    c = image.shape[1]
    both = backward_warp(torch.cat([image, flow_ba], 1), flow_ab)
    return both[:, :c], occlusion_mask(flow_ab, flow_ba, back=both[:, c:], tolerance=tolerance)
