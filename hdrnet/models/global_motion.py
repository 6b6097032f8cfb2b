"""A global motion hypothesis for the regions a bright reference cannot see.

Where the reference is clipped, its flows are guesses: the search finds nothing to match there
and carries motion in from the surroundings, and the unseen fill's neighbour flow, over twice
the per-frame motion, is often wrong at fast motion (:mod:`hdrnet.models.unseen`). Much of a
clipped region moves as the camera does, though (the sky, lamps and windows of a panning shot).
So each reference -> neighbour flow gets a second hypothesis: one affine motion, fitted to that
flow where the reference is well exposed (:func:`fit_affine`, robust least squares over the
whole frame, before any tiling).

The two darker neighbours of the missing exposure decide between the hypotheses, as the unseen
fill's agreement test does: they share one exposure and see what the reference cannot, and the
right pair of flows makes them agree once warped onto the reference. The affine pair replaces
the reference's own flows where the reference is clipped and the warped neighbours agree
better by :data:`MARGIN`, agree well in absolute terms (:data:`AGREE_MAX`), and both warps stay
inside the frame. The neighbours' backward flows at the same pixels become the affine motion's
exact inverse, so the occlusion test passes there.

The same fit serves the flow search everywhere else (:func:`with_global_candidate`): after the
local search, each pixel of a pair's flow takes the flow's own affine fit where that matches
the exposure-matched frames better, as patch searches try a global candidate.

Nothing here has weights. The choice is a hard mask computed without gradients; the training
gradients reach the own flows wherever they are kept.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from hdrnet.models.hypotheses import box_difference, select_flows
from hdrnet.models.occlusion import out_of_frame
from hdrnet.models.unseen import downsampled, grid_size, unseen_mask
from hdrnet.models.warp import backward_warp, resize_flow
from hdrnet.photometry import CANONICAL

__all__ = ["fit_affine", "fit_motions", "affine_field", "inverse_motion",
           "inverse_affine_field", "shift_motion",
           "with_global_candidate", "fill_global_motion", "FIT_CLIPPED_MAX", "MARGIN", "AGREE_MAX"]

#: the fit reads pixels whose :func:`~hdrnet.models.unseen.unseen_mask` is below this (well
#: exposed, away from the clipped regions' blurred rims)
FIT_CLIPPED_MAX = 0.05
#: the fit's samples lie this many flow-grid pixels apart (a sparse grid is plenty for six
#: parameters)
FIT_STEP = 4
#: reweighted least-squares rounds of the fit, and the Cauchy weights' scale in flow-grid
#: pixels: a pixel whose flow is this far off the current fit counts half (independently
#: moving objects fall out of it)
FIT_ROUNDS = 5
FIT_SCALE = 1.0
#: fewer weighted samples than this: no fit (the motion stays zero, which the test below may
#: still pick where the scene is static)
FIT_MIN_WEIGHT = 20.0
#: the affine pair must make the two warped neighbours agree better than the own flows by
#: this much (box-averaged mean absolute code difference) ...
MARGIN = 0.002
#: ... and agree within this, absolutely. 2 exposures, photo windows, PSNR-T / PSNR-L, slow
#: then fast, 256² (12 windows): without the test 32.15 / 37.92, 31.14 / 33.73 dB; 0.03
#: 32.14 / 37.77, 31.25 / 34.27; 0.05 32.14 / 37.80, 31.26 / 34.33; 0.08 32.14 / 37.79,
#: 31.26 / 34.35 (without the global motion 32.13 / 37.71, 31.24 / 34.19)
AGREE_MAX = 0.05


def fit_affine(flow: Tensor, weight: Tensor, step: int = 1, scale: float = FIT_SCALE) -> Tensor:
    """Affine motions (B, 2, 3), ``flow(x, y) ~ A @ [x, y, 1]`` in pixel coordinates, fitted by
    reweighted least squares (Cauchy weights) to samples of a flow.

    Args:
        flow: (B, 2, h, w) samples of a flow in pixels, taken every ``step`` pixels from
            (0, 0) (``full[..., ::step, ::step]``).
        weight: (B, 1, h, w) how much each sample counts (0 leaves it out).
        step: the samples' spacing in pixels.
        scale: the Cauchy weights' scale in pixels.
    """
    # float64, and outside any autocast region (a matmul there would run in half precision)
    with torch.no_grad(), torch.autocast(flow.device.type, enabled=False):
        f = flow.double()
        w0 = weight.double().flatten(1)  # [B, P]
        h, w = f.shape[-2:]
        ys = torch.arange(h, dtype=torch.float64, device=flow.device) * step
        xs = torch.arange(w, dtype=torch.float64, device=flow.device) * step
        yy, xx = torch.meshgrid(ys, xs, indexing="ij")
        x = torch.stack([xx.flatten(), yy.flatten(), torch.ones_like(xx).flatten()], 1)  # [P, 3]
        target = f.flatten(2).transpose(1, 2)  # [B, P, 2]
        eye = torch.eye(3, dtype=torch.float64, device=flow.device)
        motion = torch.zeros(f.shape[0], 3, 2, dtype=torch.float64, device=flow.device)
        wt = w0
        ok = w0.sum(1) >= FIT_MIN_WEIGHT
        for _ in range(FIT_ROUNDS):
            xtw = x.T[None] * wt[:, None]  # [B, 3, P]
            # a tiny ridge keeps degenerate samplings (one row of pixels) solvable
            solved = torch.linalg.solve(xtw @ x + 1e-6 * eye, xtw @ target)  # [B, 3, 2]
            motion = torch.where(ok[:, None, None], solved, motion)
            residual = (x @ motion - target).norm(dim=-1)  # [B, P]
            wt = w0 / (1.0 + (residual / scale) ** 2)
        return motion.transpose(1, 2).to(_at_least_float32(flow.dtype))


def fit_motions(ref: Tensor, ref_to: list[Tensor], grid: int = 1) -> Tensor:
    """Affine fits (B, M, 2, 3) of the reference's flows to M frames over the whole frame,
    where the reference is well exposed (its :func:`~hdrnet.models.unseen.unseen_mask` on the
    flow grid below :data:`FIT_CLIPPED_MAX`).

    Args:
        ref: (B, 3, H, W) the reference's linear values.
        ref_to: M flows (B, 2, H, W) from the reference.
        grid: the flow grid's pixels (the samples are FIT_STEP of them apart).
    """
    with torch.no_grad():
        (lo,) = downsampled((ref,), grid)
        clipped = unseen_mask(lo, torch.ones(ref.shape[0], dtype=ref.dtype, device=ref.device))
        weight = (clipped[..., ::FIT_STEP, ::FIT_STEP] < FIT_CLIPPED_MAX).to(ref.dtype)
        step = FIT_STEP * grid
        return torch.stack([fit_affine(f[..., ::step, ::step][..., :weight.shape[-2],
                                                              :weight.shape[-1]],
                                       weight, step, FIT_SCALE * grid) for f in ref_to], 1)


def _at_least_float32(dtype: torch.dtype) -> torch.dtype:
    """Pixel coordinates need float32: a half-precision 1919 is off by a pixel."""
    return torch.promote_types(dtype, torch.float32)


def affine_field(motion: Tensor, size: tuple[int, int]) -> Tensor:
    """The flow (B, 2, H, W) of affine motions (B, 2, 3) over a frame of ``size``: each
    channel an outer sum of a row and a column, one full-resolution pass (at least float32)."""
    h, w = size
    motion = motion.to(_at_least_float32(motion.dtype))
    xs = torch.arange(w, dtype=motion.dtype, device=motion.device)
    ys = torch.arange(h, dtype=motion.dtype, device=motion.device)
    rows = motion[..., 0, None] * xs  # [B, 2, W]
    cols = motion[..., 1, None] * ys + motion[..., 2, None]  # [B, 2, H]
    return rows[..., None, :] + cols[..., :, None]


def inverse_motion(motion: Tensor) -> Tensor:
    """Affine motions (B, 2, 3) whose field is the backward flow of ``motion``'s: at q, the
    p - q with p + A @ [p, 1] = q, i.e. (M⁻¹ - I) q - M⁻¹ t for M = I + A[:, :2]."""
    m = motion.double()
    det = (1.0 + m[:, 0, 0]) * (1.0 + m[:, 1, 1]) - m[:, 0, 1] * m[:, 1, 0]
    inv = torch.stack([torch.stack([1.0 + m[:, 1, 1], -m[:, 0, 1]], -1),
                       torch.stack([-m[:, 1, 0], 1.0 + m[:, 0, 0]], -1)], -2) / det[:, None, None]
    eye = torch.eye(2, dtype=torch.float64, device=motion.device)
    shift = -(inv * m[:, None, :, 2]).sum(-1, keepdim=True)  # -M⁻¹ t, elementwise (no matmul)
    return torch.cat([inv - eye, shift], -1).to(_at_least_float32(motion.dtype))


def inverse_affine_field(motion: Tensor, size: tuple[int, int]) -> Tensor:
    """The backward flow (B, 2, H, W) of affine motions (B, 2, 3) (:func:`inverse_motion`)."""
    return affine_field(inverse_motion(motion), size)


def shift_motion(motion: Tensor, x0: int, y0: int) -> Tensor:
    """Affine motions (..., 2, 3) in the coordinates of a crop whose origin is (x0, y0)."""
    offset = motion[..., 0:1] * float(x0) + motion[..., 1:2] * float(y0)  # elementwise
    return torch.cat([motion[..., :2], motion[..., 2:] + offset], -1)


def with_global_candidate(imgs: Tensor, flow: Tensor) -> Tensor:
    """``flow`` replaced by its own affine fit (:func:`fit_affine`, every pixel counted, the
    robust weights leaving independent motion out) wherever that fit's warp matches better
    (:func:`~hdrnet.models.hypotheses.select_flows`: strictly lower box error): the global
    candidate a patch search ends with, for regions the search got wrong as a whole.

    Args:
        imgs: (2B, 3, h, w) the pair's flow inputs (rows a, then b); flow: (2B, 2, h, w) on
            the same grid (a->b rows, then b->a), each row fitted on its own.
    """
    with torch.no_grad():
        found = flow.detach()
        samples = found[..., ::FIT_STEP, ::FIT_STEP]
        motion = fit_affine(samples, torch.ones_like(samples[:, :1]), FIT_STEP, FIT_SCALE)
        fit = affine_field(motion, tuple(found.shape[-2:])).to(found.dtype)
        chosen = select_flows(imgs, [found, fit])
    return flow + (chosen - found)  # gradients reach the flow it started from


def fill_global_motion(ref: Tensor, lin_a: Tensor, lin_b: Tensor, flows: tuple[Tensor, ...],
                       motion_a: Tensor, motion_b: Tensor, darker: Tensor, scale: int = 1,
                       small_images: tuple[Tensor, Tensor, Tensor] | None = None
                       ) -> tuple[Tensor, ...]:
    """The reference's flows and its neighbours' backward flows with the affine hypothesis
    where the neighbours pick it (module docstring).

    Args:
        ref, lin_a, lin_b: (B, 3, H, W) linear values of the reference and the two neighbours
            of one missing exposure.
        flows: (ref->a, ref->b, a->ref, b->ref), each (B, 2, H, W).
        motion_a, motion_b: (B, 2, 3) affine fits of ref->a and ref->b in this frame's (or
            crop's) pixel coordinates (:func:`shift_motion`).
        darker: (B,) bool, the neighbours are darker than the reference (else nothing changes).
        scale: test at 1/scale of the frame (the flow grid) and upsample the masks.
        small_images: ``ref``, ``lin_a``, ``lin_b`` already area-downsampled to 1/scale
            (:func:`~hdrnet.models.unseen.downsampled`), if the caller has them.

    Returns:
        the four flows, replaced where picked.
    """
    size = tuple(ref.shape[-2:])
    small = grid_size(size, scale)
    small_ref, small_a, small_b = small_images or downsampled((ref, lin_a, lin_b), scale)
    fa, fb, fa_back, fb_back = flows
    ga, gb = affine_field(motion_a, size).to(fa.dtype), affine_field(motion_b, size).to(fa.dtype)
    with torch.no_grad():
        ga_s, gb_s = resize_flow(ga, small), resize_flow(gb, small)
        fa_s, fb_s = resize_flow(fa.detach(), small), resize_flow(fb.detach(), small)
        code_a = CANONICAL.forward(small_a.clamp(0.0, 1.0))
        code_b = CANONICAL.forward(small_b.clamp(0.0, 1.0))
        own = box_difference(backward_warp(code_a, fa_s), backward_warp(code_b, fb_s))
        agree = box_difference(backward_warp(code_a, ga_s), backward_warp(code_b, gb_s))
        better = (agree < own - MARGIN) & (agree < AGREE_MAX)
        pick = (darker.view(-1, 1, 1, 1) & better).to(ref.dtype)
        pick = pick * unseen_mask(small_ref, torch.ones_like(darker, dtype=ref.dtype))
        pick = pick * (1.0 - out_of_frame(ga_s)) * (1.0 - out_of_frame(gb_s))
        if not bool(pick.amax() > 0):
            return flows
        ia = inverse_affine_field(motion_a, size).to(fa.dtype)
        ib = inverse_affine_field(motion_b, size).to(fa.dtype)
        # the same pixels on each neighbour's grid: where the inverse motion lands in the pick
        masks = [pick, backward_warp(pick, resize_flow(ia, small)),
                 backward_warp(pick, resize_flow(ib, small))]
        if small != size:
            masks = [F.interpolate(m, size=size, mode="bilinear", align_corners=False)
                     for m in masks]
    m_ref, m_a, m_b = masks
    return (torch.lerp(fa, ga, m_ref), torch.lerp(fb, gb, m_ref),
            torch.lerp(fa_back, ia, m_a), torch.lerp(fb_back, ib, m_b))
