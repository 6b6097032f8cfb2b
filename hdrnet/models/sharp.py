"""Sharp warps where a bright reference clips: there the darker neighbours' warps are all the
merge has, and a bilinear sample at a sub-pixel shift blurs their detail (a half-pixel shift
halves the amplitude at 1/3 of the sampling rate; grid_sample's cubic convolution keeps 0.9
of it). Elsewhere the bilinear warps stay: their averaging of the noise is worth more there.

Only the pixels near clipping are sampled again, so the cost follows their area (a bright
reference clips a third to a half of the benchmark's frames). At 1080p with 45 % of the frame
near clipping, two 3-channel warps and their gate took 0.27-0.30 s this way and 0.38-0.44 s
as whole-frame cubic warps blended by the weight (grid_sample's cubic warp costs the same
per pixel either way).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from hdrnet.models.occlusion import warp_agreement
from hdrnet.photometry import CANONICAL

__all__ = ["SHARP_CODES", "clipped_weight", "sharpen_clipped"]

#: the reference's max-channel canonical code over which its darker neighbours' warps turn
#: from bilinear (first value) to bicubic (second; the merge's hat weight is 0 from 0.95)
SHARP_CODES = (0.85, 0.95)


def clipped_weight(ref_lin: Tensor) -> Tensor:
    """How clipped a reference (B, 3, H, W) linear values is, per pixel: 0 below
    :data:`SHARP_CODES`'s first code of its brightest channel, rising to 1 at the second.
    -> (B, 1, H, W)."""
    lo, hi = SHARP_CODES
    code = CANONICAL.forward(ref_lin.amax(1, keepdim=True))
    return ((code - lo) / (hi - lo)).clamp_(0.0, 1.0)


#: the sampled pixels go to grid_sample as rows of this many (it shares its work out by
#: output rows: one row of them all would run on one thread)
_ROW = 512


def _cubic_at(image: Tensor, flow: Tensor, idx: Tensor) -> Tensor:
    """``image`` (C, H, W) sampled bicubically (border padding, clamped to [0, 1]) at p + flow(p)
    for the flat pixel indices ``idx`` (P,) of a (2, H, W) ``flow``, -> (C, P): the values
    :func:`~hdrnet.models.warp.backward_warp` with ``mode="bicubic"`` gives those pixels."""
    h, w = image.shape[-2:]
    ys, xs = torch.div(idx, w, rounding_mode="floor"), idx % w
    gx = (xs.to(flow.dtype) + flow[0].flatten()[idx]) * (2.0 / max(w - 1, 1)) - 1.0
    gy = (ys.to(flow.dtype) + flow[1].flatten()[idx]) * (2.0 / max(h - 1, 1)) - 1.0
    p = idx.numel()
    rows = -(-p // _ROW)
    grid = F.pad(torch.stack([gx, gy], -1), (0, 0, 0, rows * _ROW - p)).view(1, rows, _ROW, 2)
    out = F.grid_sample(image[None], grid, mode="bicubic", padding_mode="border",
                        align_corners=True)
    return out[0].flatten(1)[:, :p].clamp(0.0, 1.0)


def sharpen_clipped(warp_a: Tensor, warp_b: Tensor, image_a: Tensor, image_b: Tensor,
                    flow_a: Tensor, flow_b: Tensor, weight: Tensor) -> tuple[Tensor, Tensor]:
    """Two darker neighbours' bilinear warps (B, C, H, W) in [0, 1], ``warp_x =
    backward_warp(image_x, flow_x)``, made bicubic (clamped to [0, 1]) by ``weight``
    (B, 1, H, W) in [0, 1] (e.g. :func:`clipped_weight`) times their agreement
    (:func:`~hdrnet.models.occlusion.warp_agreement` of their codes: where they disagree one is
    misaligned, and a blurred guess errs less than a sharp one).

    Only the pixels with a weight above 0 are sampled again, and rows without any are left as
    they are (the inputs themselves are returned when nothing changes). The result is
    differentiable in the images, flows and warps."""
    out_a, out_b = warp_a, warp_b
    c = warp_a.shape[1]
    for r in range(warp_a.shape[0]):
        idx = weight[r, 0].flatten().nonzero().squeeze(1)
        if idx.numel() == 0:
            continue
        wa, wb = warp_a[r].flatten(1)[:, idx], warp_b[r].flatten(1)[:, idx]  # [C, P]
        agree = warp_agreement(CANONICAL.forward(wa.view(c, 1, -1)),
                               CANONICAL.forward(wb.view(c, 1, -1))).view(1, -1)
        s = weight[r, 0].flatten()[idx].view(1, -1) * agree
        new_a = torch.lerp(wa, _cubic_at(image_a[r], flow_a[r], idx), s)
        new_b = torch.lerp(wb, _cubic_at(image_b[r], flow_b[r], idx), s)
        if out_a is warp_a:  # copied once something changes
            out_a, out_b = warp_a.clone(), warp_b.clone()
        out_a[r] = out_a[r].flatten(1).index_copy(1, idx, new_a).view_as(warp_a[r])
        out_b[r] = out_b[r].flatten(1).index_copy(1, idx, new_b).view_as(warp_b[r])
    return out_a, out_b
