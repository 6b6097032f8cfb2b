"""The global motion fits where the reference is the darker frame of a pair.

Exposure-matched to a brighter neighbour, a dark reference's shadows are its noise gained up,
and there the local search's flows go astray: on the slow 2-exposure pans (384×256) they were
0.74 px off in the dark reference's shadows, where OpenCV DIS is 0.42 px off. The camera's
motion does not: fitted to the same flow over the whole frame by a homography and refined on
the pair's images (as :mod:`hdrnet.models.global_motion` does for a bright reference), it is
a small fraction of a pixel off there. So each flow from the reference to a brighter adjacent
frame takes that fit wherever the fit's warp matches the exposure-matched pair nearly as
well as the own flow's: its box-averaged code difference
(:func:`~hdrnet.models.hypotheses.match_error`) at most :data:`BRIGHTER_TOLERANCE` (a tenth)
above the own flow's. A margin, because the own flow is the per-pixel optimum of a noisy
cost: it matches a little better than the true motion does, by more the more noise it fits,
hence a relative margin (an absolute one that suits full noise is too loose at a quarter of
it, and the reverse). An object that moves on its own matches worse than that by far under the
camera's motion and keeps its own flow.

What is left as it was, each measured (docs/quality_history.md, "A dark reference's flows
take the camera's motion"):
- the neighbours' flows back to the reference, which carry the occlusion test: fitted too,
  they cost the dark references of the fast pans with an object (noise × 0.25) 0.25 dB PSNR-T;
- flows to frames two away (3 exposures), which span twice the motion: fitted too, the
  3-exposure pans lost 0.15 dB PSNR-L (slow);
- a bright reference's windows (every neighbour darker): there the fits already fill the
  clipped regions (:func:`~hdrnet.models.global_motion.fill_global_motion`), and this
  candidate elsewhere cost PSNR-L.
No weights; the choice is a hard mask without gradients, and the training gradients reach the
own flows wherever they are kept.
"""

from __future__ import annotations

import torch
from torch import Tensor

from hdrnet.models.alignment import ALIGN_BLUR, align_homography
from hdrnet.models.global_motion import ALIGN_DARK, FIT_SCALE, FIT_STEP, fit_homography
from hdrnet.models.homography import _on_grid, motion_field
from hdrnet.models.hypotheses import match_error
from hdrnet.models.layers import upsample_to
from hdrnet.models.unseen import downsampled
from hdrnet.models.warp import resize_flow
from hdrnet.photometry import CANONICAL

__all__ = ["fit_brighter_flows", "BRIGHTER_TOLERANCE"]

#: the fit replaces the own flow where its box-averaged code difference is at most this
#: fraction above the own flow's. 2 exposures, 384×256, dark references, PSNR-T, slow pans /
#: pans with an object at a quarter of the noise: without the fits 37.41 / 41.15 dB; a margin
#: of 0.0025, 0.005, 0.01: 37.80 / 41.42, 38.17 / 41.28, 38.20 / 41.05; this fraction 0.1:
#: 38.26 / 41.43; 0.2: 38.27 / 41.33 (docs/quality_history.md)
BRIGHTER_TOLERANCE = 0.1


def _code(lin: Tensor) -> Tensor:
    """Linear values -> canonical codes, clipped."""
    return CANONICAL.forward(lin.clamp(0.0, 1.0))


def fit_brighter_flows(lin: list[Tensor], ev: Tensor, ref_to: list[Tensor], grid: int,
                       tolerance: float = BRIGHTER_TOLERANCE) -> list[Tensor]:
    """A window's reference flows, those to brighter adjacent frames replaced by their global
    motion fit wherever that matches within ``tolerance`` of them (a fraction of their
    box-averaged code difference; module docstring).

    Each such flow, on the flow grid, is fitted by a homography over the whole frame
    (:func:`~hdrnet.models.global_motion.fit_homography`, every pixel counted, the robust weights
    leaving independent motion out), which is then refined on the pair's luminance
    (:func:`~hdrnet.models.alignment.align_homography`), both frames at the neighbour's exposure.

    Args:
        lin: the N frames' linear values (B, 3, H, W), the reference in the middle.
        ev: (B, N) their exposures.
        ref_to: the N flows (B, 2, H, W) from the reference (its own, zero, included).
        grid: the flow grid's pixels (the fits and the test run there).

    Returns:
        the N flows; those of rows whose neighbour is not brighter unchanged.
    """
    c = len(lin) // 2
    brighter = ev > ev[:, c:c + 1]  # (B, N)
    out = list(ref_to)
    todo = [i for i in (c - 1, c + 1) if bool(brighter[:, i].any())]  # adjacent frames only
    small_ref = downsampled((lin[c].detach().float(),), grid)[0] if todo else None
    for i in todo:
        with torch.no_grad():
            # both frames at the brighter one's exposure (the reference gained up and clipped),
            # averaged onto the grid and then coded (a third of the time of coding the frames
            # at full resolution first, as the flow CNN's inputs are)
            up = torch.exp2(ev[:, i] - ev[:, c]).clamp_min(1.0).view(-1, 1, 1, 1).float()
            src = _code(small_ref * up)
            dst = _code(downsampled((lin[i].detach().float(),), grid)[0])
            hw, size = tuple(src.shape[-2:]), tuple(lin[c].shape[-2:])
            own = resize_flow(ref_to[i].detach().float(), hw)
            samples = own[..., ::FIT_STEP, ::FIT_STEP]
            hom = fit_homography(samples, torch.ones_like(samples[:, :1]), FIT_STEP, FIT_SCALE)
            luma_src, luma_dst = src.mean(1, keepdim=True), dst.mean(1, keepdim=True)
            well = ((luma_src > ALIGN_DARK) & (luma_src < 1.0 - ALIGN_DARK)
                    & (luma_dst < 1.0 - ALIGN_DARK)).float()  # neither clipped nor black
            hom = align_homography(luma_src, luma_dst, hom, well, blur=ALIGN_BLUR / grid)
            fit = motion_field(_on_grid(hom, grid, inverse=True), size)
            fit_err, own_err = match_error(src, dst, resize_flow(fit, hw)), match_error(src, dst, own)
            take = fit_err <= own_err * (1.0 + tolerance)
            take = (take & brighter[:, i].view(-1, 1, 1, 1)).float()
            take = take if hw == size else upsample_to(take, size)
            step = (take * (fit - ref_to[i].detach().float())).to(ref_to[i].dtype)
        out[i] = ref_to[i] + step  # gradients reach the own flow where it is kept
    return out
