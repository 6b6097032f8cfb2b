"""Flow hypotheses: the flow CNN at its own resolution and at half of it, chosen per pixel.

The CNN's correlation reaches ±``max_displacement`` pixels at 1/8 of its input (±32 px at
full resolution with the default 4), so motion beyond that is out of its reach; run at half
the resolution, it reaches twice as far but resolves less detail. Each pixel keeps the
hypothesis whose warp of the other (exposure-matched) frame matches its own neighbourhood
best: the mean absolute difference of canonical codes over a (2r+1)² box. A tie keeps the
first (finer) hypothesis, so where the frames cannot tell (flat or clipped regions) nothing
changes. The choice is made at the flow CNN's input resolution and blended with bilinear
weights at full resolution, so it adds no full-resolution warp.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from hdrnet.models.layers import downsample, pad_to_multiple, upsample_to
from hdrnet.models.warp import backward_warp, resize_flow

__all__ = ["match_error", "select_flows"]

#: half side of the box over which the matching error is averaged, in flow-input pixels
SELECT_RADIUS = 4


def match_error(src: Tensor, dst: Tensor, flow: Tensor, radius: int = SELECT_RADIUS) -> Tensor:
    """Box-averaged photometric error of ``dst`` warped onto ``src`` by ``flow`` (src->dst).

    Args:
        src, dst: (B, C, H, W) images of the same exposure (canonical codes).
        flow: (B, 2, H, W) in pixels of this resolution.

    Returns:
        (B, 1, H, W) mean absolute difference over channels, averaged over the box.
    """
    err = (src - backward_warp(dst, flow)).abs().mean(1, keepdim=True)
    if radius == 0:
        return err
    padded = F.pad(err, (radius,) * 4, mode="replicate")
    return F.avg_pool2d(padded, 2 * radius + 1, stride=1)


def select_flows(imgs: Tensor, flows: list[Tensor], scale: int, radius: int = SELECT_RADIUS
                 ) -> Tensor:
    """Per pixel, the flow hypothesis with the lowest :func:`match_error`.

    Args:
        imgs: (2B, 3, H, W) the pair's flow inputs at full resolution, frame a in the first B
            rows and frame b in the rest.
        flows: hypotheses, each (2B, 2, H, W) full-resolution flows (a->b rows, then b->a),
            finest first (it wins ties).
        scale: the resolution divisor at which errors are compared (the flow CNN's).
        radius: :data:`SELECT_RADIUS`.

    Returns:
        (2B, 2, H, W) the chosen flows.
    """
    if len(flows) == 1:
        return flows[0]
    b = imgs.shape[0] // 2
    size = imgs.shape[-2:]
    small, _ = pad_to_multiple(imgs, scale)
    small = downsample(small, scale)[..., : -(-size[0] // scale), : -(-size[1] // scale)]
    other = torch.cat([small[b:], small[:b]], 0)  # the frame each row's flow points into
    errs = torch.cat([match_error(small, other, resize_flow(f, small.shape[-2:]), radius)
                      for f in flows], 1)  # [2B, M, h, w]
    best = errs.argmin(1, keepdim=True)  # first minimum: ties keep the finer hypothesis
    weights = torch.zeros_like(errs).scatter_(1, best, 1.0)
    weights = upsample_to(weights, size)  # bilinear: a soft seam between choices
    return sum(weights[:, i : i + 1] * f for i, f in enumerate(flows))
