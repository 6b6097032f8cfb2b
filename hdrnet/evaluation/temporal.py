"""Temporal stability: how much consecutive outputs differ where the scene did not change.

For consecutive frames t-1, t of a clip, the previous output is backward-warped onto frame t
by a flow (any flow: a dataset's ground-truth flow, or, as :class:`EvaluationWriter` does since
none of the benchmark datasets ships flow, :func:`estimate_flow` on the ground-truth HDR frames
with OpenCV's DIS flow), and the tone-mapped difference is averaged over pixels with a
reliable match (forward-backward consistent and inside the frame):

    E_t = sum_p v(p) |T(h_t(p)) - T(warp(h_{t-1}, F_{t->t-1})(p))| / sum_p v(p)

T is the μ-law tone map of :mod:`hdrnet.evaluation.protocol`, both outputs normalised by the
same divisor (frame t's GT divisor), so a global gain between the two frames counts as
flicker. The same number on the ground truth (``temporal_err_gt``) is the floor that flow
errors and real content change give; flicker is the excess of the output's over it. This is
the warping error of Lai et al. (ECCV 2018) with an L1 tone-mapped distance.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from hdrnet.evaluation.protocol import gt_divisor
from hdrnet.models.occlusion import occlusion_mask
from hdrnet.models.warp import backward_warp
from hdrnet.photometry import mu_law

__all__ = ["estimate_flow", "temporal_error"]

#: Pixels whose soft occlusion is below this count as reliably matched.
VISIBLE_BELOW = 0.5


def _grey8(hdr: Tensor, divisor: Tensor) -> np.ndarray:
    """μ-law tone-mapped luminance as 8-bit codes, (3, H, W) -> (H, W) uint8."""
    t = mu_law((hdr / divisor).clamp(0.0, 1.0)).mean(0)
    return (t * 255.0 + 0.5).clamp(0, 255).to(torch.uint8).cpu().numpy()


def estimate_flow(cur: Tensor, prev: Tensor) -> tuple[Tensor, Tensor]:
    """DIS flow (OpenCV, medium preset) between two HDR frames, both directions.

    Both frames are tone-mapped with ``cur``'s GT divisor first.

    Returns:
        ``(flow_cur_to_prev, flow_prev_to_cur)``, each (1, 2, H, W) in pixels.

    Shape:
        - cur, prev: (3, H, W).
    """
    import cv2

    d = gt_divisor(cur[None])[0]
    a, b = _grey8(cur, d), _grey8(prev, d)
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    fwd = dis.calc(a, b, None)  # [H, W, 2], x then y
    bwd = dis.calc(b, a, None)
    as_t = lambda f: torch.from_numpy(f).permute(2, 0, 1)[None].float()  # noqa: E731
    return as_t(fwd), as_t(bwd)


@torch.no_grad()
def temporal_error(cur: Tensor, prev: Tensor, flow_cur_to_prev: Tensor,
                   flow_prev_to_cur: Tensor, divisor: Tensor | float) -> Tensor:
    """Mean tone-mapped L1 difference between ``cur`` and ``prev`` warped onto it.

    Args:
        cur, prev: two consecutive HDR frames (outputs or ground truth), dataset units.
        flow_cur_to_prev, flow_prev_to_cur: their flows in pixels.
        divisor: the normalisation of both (frame t's :func:`gt_divisor`).

    Returns:
        A 0-dim tensor; 0 for identical static frames.

    Shape:
        - cur, prev: (3, H, W); flows (1, 2, H, W).
    """
    d = torch.as_tensor(divisor, dtype=torch.float32)
    t_cur = mu_law((cur.float() / d).clamp(0.0, 1.0))[None]
    t_prev = mu_law((prev.float() / d).clamp(0.0, 1.0))[None]
    warped = backward_warp(t_prev, flow_cur_to_prev.float())
    visible = (occlusion_mask(flow_cur_to_prev.float(), flow_prev_to_cur.float())
               < VISIBLE_BELOW).float()  # [1, 1, H, W]
    err = (t_cur - warped).abs().mean(1, keepdim=True)
    return (err * visible).sum() / visible.sum().clamp_min(1.0)
