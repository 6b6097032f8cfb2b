"""Occlusion masks from forward-backward flow consistency and out-of-frame tests, and the seed's
occlusion fixing (Fig. 4): an occluded region of one warped neighbour is filled from the other.

Masks are soft (sigmoids of a margin) so the whole graph stays differentiable; 1 = occluded.
"""

from __future__ import annotations

import torch
from kornia.core.check import KORNIA_CHECK_SHAPE
from torch import Tensor

from hdrnet.models.warp import backward_warp, sample_coords

__all__ = ["fb_inconsistency", "out_of_frame", "occlusion_mask", "fill_occlusions",
           "warp_with_mask"]

#: forward-backward thresholds |f_ab + f_ba(p + f_ab)|^2 > α1 (|f_ab|^2 + |f_ba|^2) + α2,
#: from Sundaram et al. (ECCV 2010), as used by UnFlow (Meister et al., AAAI 2018).
FB_ALPHA1 = 0.01
FB_ALPHA2 = 0.5
#: softness of the consistency test, in px^2 of squared flow error: a consistent pixel
#: (error 0, bound >= α2) scores sigmoid(-α2 / T) < 0.01
FB_TEMPERATURE = 0.1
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
    KORNIA_CHECK_SHAPE(flow_ab, ["B", "2", "H", "W"])
    KORNIA_CHECK_SHAPE(flow_ba, ["B", "2", "H", "W"])
    if back is None:
        back = backward_warp(flow_ba, flow_ab)  # f_ba at p + f_ab(p), [B, 2, H, W]
    err = (flow_ab + back).pow(2).sum(1, keepdim=True)
    bound = alpha1 * (flow_ab.pow(2).sum(1, keepdim=True) + back.pow(2).sum(1, keepdim=True)) + alpha2
    return torch.sigmoid((err - bound) / temperature)


def out_of_frame(flow: Tensor, temperature: float = OOF_TEMPERATURE,
                 margin: float = OOF_MARGIN) -> Tensor:
    """Soft mask (B, 1, H, W) of pixels whose match p + flow(p) falls outside the frame."""
    _, _, h, w = flow.shape
    x, y = sample_coords(flow)  # [B, H, W] each
    # signed distance inside the frame [0, w-1] x [0, h-1]; negative outside
    inside = torch.minimum(torch.minimum(x, (w - 1) - x), torch.minimum(y, (h - 1) - y))
    return torch.sigmoid(-(inside + margin) / temperature).unsqueeze(1)


def occlusion_mask(flow_ab: Tensor, flow_ba: Tensor, back: Tensor | None = None) -> Tensor:
    """Pixels of a with no reliable match in b: FB inconsistent or out of frame (soft union).
    ``back`` as for :func:`fb_inconsistency`."""
    fb = fb_inconsistency(flow_ab, flow_ba, back=back)
    oof = out_of_frame(flow_ab)
    return 1.0 - (1.0 - fb) * (1.0 - oof)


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


def warp_with_mask(image: Tensor, flow_ab: Tensor, flow_ba: Tensor) -> tuple[Tensor, Tensor]:
    """``image`` (frame b) warped onto a by ``flow_ab``, and the occlusion mask of ``flow_ab``.

    The image and the backward flow the consistency test needs are sampled at the same
    positions, so they are warped in one call (the values are those of two separate warps).

    Returns:
        (B, C, H, W) warped image, (B, 1, H, W) mask (1 = occluded).
    """
    c = image.shape[1]
    both = backward_warp(torch.cat([image, flow_ba], 1), flow_ab)
    return both[:, :c], occlusion_mask(flow_ab, flow_ba, back=both[:, c:])
