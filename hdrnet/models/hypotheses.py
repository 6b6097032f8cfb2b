"""Flow hypotheses: the flow CNN at its own resolution and at half of it, chosen per pixel.

The CNN's correlation reaches ±``max_displacement`` pixels at 1/8 of its input (±32 px at
full resolution with the default 4), so motion beyond that is out of its reach; run at half
the resolution, it reaches twice as far but resolves less detail. Each pixel keeps the
hypothesis whose warp of the other (exposure-matched) frame matches its own neighbourhood
best: the mean absolute difference of canonical codes over a (2r+1)² box. A tie keeps the
first (finer) hypothesis, so where the frames cannot tell (flat or clipped regions) nothing
changes. The choice is made on the flow CNN's input grid, and the chosen flow is upsampled from
there to full resolution: no full-resolution work is added.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from hdrnet.models.warp import backward_warp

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
    side = 2 * radius + 1
    padded = F.pad(err, (radius,) * 4, mode="replicate")  # the box as two 1-D passes
    return F.avg_pool2d(F.avg_pool2d(padded, (1, side), stride=1), (side, 1), stride=1)


def select_flows(imgs: Tensor, flows: list[Tensor], radius: int = SELECT_RADIUS) -> Tensor:
    """Per pixel, the flow hypothesis with the lowest :func:`match_error`.

    Args:
        imgs: (2B, 3, h, w) the pair's flow inputs on the grid the flows are given on (the
            flow CNN's input resolution), frame a in the first B rows and frame b in the rest.
        flows: hypotheses on the same grid, each (2B, 2, h, w) (a->b rows, then b->a), finest
            first (it wins ties).
        radius: :data:`SELECT_RADIUS`.

    Returns:
        (2B, 2, h, w) the chosen flows.
    """
    if len(flows) == 1:
        return flows[0]
    b = imgs.shape[0] // 2
    other = torch.cat([imgs[b:], imgs[:b]], 0)  # the frame each row's flow points into
    chosen, best = flows[0], match_error(imgs, other, flows[0], radius)
    for f in flows[1:]:  # a running minimum (argmin over a short dim is slow on the CPU)
        err = match_error(imgs, other, f, radius)
        better = err < best  # strict: ties keep the earlier, finer hypothesis
        chosen, best = torch.where(better, f, chosen), torch.minimum(err, best)
    return chosen
