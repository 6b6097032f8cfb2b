"""Flow where the reference sees nothing: filled from the flow between the two neighbours.

Where the reference is clipped (a bright reference's highlights, or a dark reference gained up to
a brighter neighbour's EV), the exposure-matched pair the flow CNN sees is flat white in both
images, and the reference's flows there are guesses. The two neighbours c - d and c + K - d of a
missing exposure share one exposure, so the flow between them is well posed exactly there (a
dark pair sees the highlights). Assuming constant velocity v over the K frames between them:

    flow_a->b = K v (at a's pixel),  flow_b->a = -K v (at b's pixel),
    flow_ref->a = -d v,  flow_ref->b = (K - d) v  (at the reference's pixel),
    flow_a->ref = d v,   flow_b->ref = -(K - d) v.

For a symmetric pair (K = 2, d = 1) that is half the neighbours' flow. The backward flows from
a and b onto the reference are exact scalings of the neighbour flow on their own grids; the
reference's flows need the neighbour flow at the reference's pixel, which lies between the two
grids: one fixed-point step (sample flow_b->a where the reference pixel lands in b) removes most
of that offset.

A neighbour flow is trusted only where it is forward-backward consistent and where it aligns
the two neighbours: they share one exposure and are not clipped where the reference is, so
their box-averaged difference after the warp (:func:`match_gate`) tells a right flow from a
wrong one exactly in the regions the fill is for. Fast motion (twice the per-frame motion
between the two) often puts that flow out of the flow CNN's reach.

Where the reference can match nothing, its own flows may still be right (the CNN and the search
carry motion in from the well-exposed surroundings), and at fast motion the neighbours' flow, over
twice the per-frame motion, is often the worse one. The two neighbours decide that too: warped
onto the reference by the right pair of flows, they agree with each other, clipped reference or
not. So the reference's fill is kept only where its substitute flows make them agree at least as
well as its own flows do (:func:`pair_agreement`).

The substitutes are fractions of the flow that aligns a and b, so wherever that flow is
right they make a and b agree by construction, whether or not the reference lies where
constant velocity puts it. The test therefore also asks the reference: a and b, warped onto it
and matched to its exposure, must clip where it clips (:func:`reference_disagreement`), which
tells flows apart at the edges of the clipped region and where it is only partly clipped.

What the neighbours' test cannot see is an error that moves both substitutes alike: on a curved or
accelerating path the reference lies off the straight line between a and b, yet a and b warped
by the constant-velocity flows still agree. Over three frames (K = 3) that error won: since the
search propagates flows into clipped regions, the shipped 3-exposure model scores better on
every benchmark row with the fill off (README, "The 3-exposure model without the unseen fill").

Masks are soft and computed from the linear values the flow CNN's inputs come from, so nothing
here has weights, and the whole step stays differentiable.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor

from hdrnet.models.hypotheses import box_difference, match_error
from hdrnet.models.occlusion import fb_inconsistency
from hdrnet.models.warp import backward_warp, resize_flow
from hdrnet.photometry import CANONICAL

__all__ = ["grid_size", "downsampled", "unseen_mask", "clip_agreement", "neighbour_flows_to_ref",
           "fill_unseen", "match_gate", "pair_agreement", "reference_disagreement", "unseen_fields",
           "NEIGHBOUR_SEARCH_ROUNDS", "UNSEEN_FILL_MAX_SCALE"]

#: the fill runs where the flow grid is at most this many times coarser than the frame (up to
#: 720p). On coarser grids (1080p and up) the global motion fits do its work, and it cost
#: there: 2 exposures, 1080p, 6 windows, PSNR-T / PSNR-L slow, fast: with it 31.82 / 36.91,
#: 31.41 / 35.34 dB; without it 31.82 / 37.15, 31.42 / 35.39 (at 720p, 8 windows, it gains
#: 0.06 / 0.56 dB on slow motion; docs/quality_history.md, "The unseen fill only up to 720p")
UNSEEN_FILL_MAX_SCALE = 2

#: a matched linear value counts as clipped from CLIP_LO (partly) to CLIP_HI (fully): the flow
#: CNN's inputs are clipped at 1, and the last few percent below it carry little texture in
#: 8-bit codes after the inverse response
CLIP_LO = 0.80
CLIP_HI = 0.97
#: forward-backward bounds of the neighbours' flow (full-resolution px^2): looser than the
#: occlusion test's (Sundaram et al.: 0.01, 0.5 px^2), since the fill only needs the rough motion
#: of a region the reference cannot see at all; a 2 px round-trip error still passes
FB_ALPHA1 = 0.05
FB_ALPHA2 = 4.0
#: the neighbours' box-averaged mean absolute code difference after the warp by their flow
#: (:func:`match_gate`): trusted fully below MATCH_LO, not at all above MATCH_HI. 12 photo
#: windows at 256², 2 exposures, PSNR-T / PSNR-L slow, fast: no gate 31.00 / 36.15, 28.21 /
#: 29.87 dB; (0.03, 0.08) 31.05 / 36.12, 28.31 / 29.97; (0.02, 0.05) 31.09 / 36.04,
#: 28.34 / 30.00; (0.015, 0.04) 31.10 / 35.92, 28.36 / 30.01
MATCH_LO = 0.02
MATCH_HI = 0.05
#: rounds of the local search (each scoring every shift within ±2 px, ±1 on the finest two
#: grids, coarse to fine, no densification) on the neighbours' flow. Photo windows, 2
#: exposures, PSNR-T (PSNR-L) slow /
#: fast, 256² (12 windows): two rounds 31.21 (35.97) / 29.33 (31.19) dB, one 31.21 (35.98) /
#: 29.41 (31.37); 1080p (6): two 31.06 (35.41) / 29.01 (29.96), one 31.06 (35.37) / 29.05
#: (29.98); one round less: 1080p 1.86, 1.84 -> 1.80, 1.81 s per 2-exposure frame, mean over
#: cycles (3 exposures 3.42, 3.48 -> 3.31, 3.36), side by side
#: Before those rounds, :meth:`~hdrnet.models.network.HDRNet.between_flows` runs the flow CNN
#: with its coarse hypothesis, for the twice per-frame motion between the neighbours. Without /
#: with it, 2 exposures, PSNR-T (PSNR-L) slow / fast: 256² (12) 31.73 (37.61) / 30.99 (34.01)
#: and 31.73 (37.59) / 31.01 (34.20) dB; 720p (8) 30.80 (36.39) / 30.20 (31.71) and 30.79
#: (36.41) / 30.22 (31.83); 384×256 paired 32.19 (38.17) / 30.79 (32.06) and 32.19 (38.16) /
#: 30.81 (32.17). With densification as well: 256² 31.75 (37.95) / 30.84 (33.35), not kept.
NEIGHBOUR_SEARCH_ROUNDS = 1
#: the reference's fill is kept fully where its substitutes align the two neighbours at least as
#: well as its own flows do (:func:`pair_agreement`), and not at all where they are worse by this
#: much (box-averaged mean absolute code difference). 12 photo windows at 256², 2 exposures,
#: PSNR-T / PSNR-L slow, fast: fill without the test 31.16 / 36.05, 29.77 / 31.65 dB; with it
#: (0.005) 31.18 / 36.04, 29.91 / 32.12 (0.002: 31.18 / 36.03, 29.92 / 32.12; 0.02: 31.17 /
#: 36.05, 29.88 / 32.05); no fill at all 31.11 / 34.83, 29.94 / 32.23. The test's reference
#: term (:func:`reference_disagreement`, added to the neighbours' term; 2026-12-21, 2
#: exposures, PSNR-T / PSNR-L, without -> with it): 256² (12 windows) slow 32.13 / 37.88 ->
#: 32.24 / 37.84, fast 31.34 / 34.19 -> 31.38 / 34.34; 384×256 paired slow 32.58 / 38.58 ->
#: 32.60 / 38.48, fast 31.14 / 32.62 -> 31.22 / 32.84 (docs/quality_history.md)
AGREEMENT_MARGIN = 0.005
#: the mask is widened and softened by a box filter of this size (pixels), so that the fill
#: also covers the blurred rim of a clipped region and does not switch abruptly
MASK_BLUR = 5


def grid_size(size: tuple[int, int], scale: int) -> tuple[int, int]:
    """(H, W) of a frame of ``size`` at 1/``scale`` (rounded up, as the flow grid is)."""
    return size if scale <= 1 else (-(-size[0] // scale), -(-size[1] // scale))


def downsampled(images: tuple[Tensor, ...], scale: int) -> tuple[Tensor, ...]:
    """(B, C, H, W) images area-downsampled to :func:`grid_size` (as they are at scale 1)."""
    small = grid_size(tuple(images[0].shape[-2:]), scale)
    if small == tuple(images[0].shape[-2:]):
        return tuple(images)
    return tuple(F.interpolate(x, size=small, mode="area") for x in images)


def unseen_mask(lin: Tensor, gain: Tensor) -> Tensor:
    """Soft mask (B, 1, H, W) in [0, 1] of pixels a frame cannot match after exposure matching.

    Args:
        lin: (B, 3, H, W) linear values of the frame.
        gain: (B,) the gain it gets in exposure matching (1 for the brighter frame of a pair).
    """
    x = lin * gain.view(-1, 1, 1, 1)
    clipped = _clip_ramp(x).mean(1, keepdim=True)
    if MASK_BLUR > 1:
        clipped = F.max_pool2d(clipped, MASK_BLUR, stride=1, padding=MASK_BLUR // 2)
        clipped = F.avg_pool2d(clipped, MASK_BLUR, stride=1, padding=MASK_BLUR // 2,
                               count_include_pad=False)
    return clipped


def _clip_ramp(x: Tensor) -> Tensor:
    """How far matched linear values are clipped, elementwise: 0 below CLIP_LO to 1 from CLIP_HI."""
    return ((x - CLIP_LO) / (CLIP_HI - CLIP_LO)).clamp(0.0, 1.0)


def clip_agreement(lin_ref: Tensor, warps: Sequence[Tensor], gain: Tensor) -> Tensor:
    """(B, 1, H, W) in [0, 1]: 0 where the reference is clipped and a darker neighbour's warp
    onto it, matched to its exposure (times ``gain``, (B,) >= 1), is not clipped; 1 elsewhere.
    A clipped reference proves its pixel at least that bright, so a warp that brings a darker
    pixel there lands elsewhere (e.g. on the static background behind a small bright object
    that moves on its own, where both neighbours agree all the same).

    Args:
        lin_ref: (B, 3, H, W) the reference's linear values; warps: the warped neighbours
            (B, 3, H, W linear, their own exposure), all on one grid.
    """
    g = gain.view(-1, 1, 1, 1).to(lin_ref.dtype)
    level = functools.reduce(torch.minimum, [_clip_ramp((g * w).amax(1, keepdim=True)) for w in warps])
    return 1.0 - _clip_ramp(lin_ref.amax(1, keepdim=True)) * (1.0 - level)


def neighbour_flows_to_ref(flow_ab: Tensor, flow_ba: Tensor, frac_a: Tensor
                           ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """The four flows between the reference and its neighbours a = c - d, b = c + K - d, from
    the neighbours' flows alone (constant velocity).

    Args:
        flow_ab, flow_ba: (B, 2, H, W) flows a->b and b->a.
        frac_a: (B,) d / K, the fraction of the a->b interval between a and the reference.

    Returns:
        ref->a, ref->b, a->ref, b->ref, each (B, 2, H, W).
    """
    ta = frac_a.view(-1, 1, 1, 1).to(flow_ab.dtype)
    tb = 1.0 - ta
    # the reference's pixel p lands in b near p - tb * flow_ba(p): sample flow_ba there (one
    # fixed-point step), and likewise flow_ab where p lands in a; both estimate K v at p
    g = backward_warp(flow_ba, -tb * flow_ba)  # ~ -K v
    h = backward_warp(flow_ab, -ta * flow_ab)  # ~ +K v
    kv = 0.5 * (h - g)  # [B, 2, H, W]
    return -ta * kv, tb * kv, ta * flow_ab, tb * flow_ba


def fill_unseen(flow: Tensor, substitute: Tensor, mask: Tensor) -> Tensor:
    """``flow`` where the mask is 0, ``substitute`` where it is 1, blended in between."""
    return flow + mask * (substitute - flow)


def match_gate(code_a: Tensor, code_b: Tensor, flow_ab: Tensor) -> Tensor:
    """Soft trust (B, 1, H, W) in [0, 1] of ``flow_ab`` on a's grid: 1 where b warped onto a by
    it matches a (box-averaged mean absolute difference of canonical codes at most
    :data:`MATCH_LO`), 0 from :data:`MATCH_HI` on. ``code_a``, ``code_b``: (B, 3, H, W) of one
    exposure."""
    err = match_error(code_a, code_b, flow_ab)
    return 1.0 - ((err - MATCH_LO) / (MATCH_HI - MATCH_LO)).clamp(0.0, 1.0)


def pair_agreement(code_a: Tensor, code_b: Tensor, to_a: Tensor, to_b: Tensor) -> Tensor:
    """How badly (B, 1, H, W) the neighbours a and b, warped onto the reference by the flows
    ref->a ``to_a`` and ref->b ``to_b`` (B, 2, H, W), disagree: their box-averaged mean absolute
    code difference. ``code_a``, ``code_b``: (B, 3, H, W) of one exposure."""
    return box_difference(backward_warp(code_a, to_a), backward_warp(code_b, to_b))


def reference_disagreement(code_ref: Tensor, lin_a: Tensor, lin_b: Tensor, gain: Tensor,
                           to_a: Tensor, to_b: Tensor) -> Tensor:
    """How badly (B, 1, H, W) the neighbours a and b, warped onto the reference by the flows
    ref->a ``to_a`` and ref->b ``to_b`` and matched to its exposure (times ``gain``, (B,),
    clipped at 1 as the reference is), differ from the reference ``code_ref`` (B, 3, H, W
    canonical codes): the mean of their box-averaged mean absolute code differences. Deep in
    a clipped region every flow that lands on pixels as bright scores 0; near its edge, and
    where the reference is only partly clipped, a flow that puts the neighbours' bright region
    elsewhere does not. ``lin_a``, ``lin_b``: (B, 3, H, W) linear values."""
    g = gain.view(-1, 1, 1, 1).to(lin_a.dtype)
    return 0.5 * sum(
        box_difference(code_ref, CANONICAL.forward((g * backward_warp(lin, flow)).clamp(0.0, 1.0)))
        for lin, flow in ((lin_a, to_a), (lin_b, to_b)))


def unseen_fields(lin_ref: Tensor, lin_a: Tensor, lin_b: Tensor, between: Tensor, frac_a: Tensor,
                  darker: Tensor, gain: Tensor, scale: int = 1,
                  own: tuple[Tensor, Tensor] | None = None,
                  small_images: tuple[Tensor, Tensor, Tensor] | None = None
                  ) -> tuple[tuple[Tensor, ...], tuple[Tensor, Tensor, Tensor]]:
    """The substitute flows and the masks of the unseen fill for one missing exposure.

    Args:
        lin_ref, lin_a, lin_b: (B, 3, H, W) linear values of the reference and the neighbours.
        between: (B, 2, 2, H, W) flows a->b and b->a.
        frac_a: (B,) d / K (see :func:`neighbour_flows_to_ref`).
        darker: (B,) bool, the neighbours are darker than the reference (else no fill).
        gain: (B,) the neighbours' gain in exposure matching to the reference.
        scale: compute at 1/scale of the frame (the flow CNN's own resolution; the flows are
            smooth there) and upsample: the full-resolution work is then only the blend.
        own: the reference's own flows ref->a and ref->b (B, 2, H, W): the reference's fill is
            then kept only where its substitutes align a and b with each other
            (:func:`pair_agreement`) and with the reference (:func:`reference_disagreement`)
            at least as well, summed (:data:`AGREEMENT_MARGIN`); None: no such test.
        small_images: ``lin_ref``, ``lin_a``, ``lin_b`` already area-downsampled to 1/scale
            (:func:`downsampled`), if the caller has them.

    Returns:
        (ref->a, ref->b, a->ref, b->ref) substitutes and the masks (m_ref, m_a, m_b), all at
        (H, W).
    """
    size = tuple(lin_ref.shape[-2:])
    small = grid_size(size, scale)
    small_ref, small_a, small_b = small_images or downsampled((lin_ref, lin_a, lin_b), scale)
    ab, ba = resize_flow(between[:, 0], small), resize_flow(between[:, 1], small)
    subs = neighbour_flows_to_ref(ab, ba, frac_a)
    # thresholds in the small grid's pixels
    a2 = FB_ALPHA2 * (small[1] / size[1]) ** 2
    ok = darker.to(lin_ref.dtype).view(-1, 1, 1, 1)
    # trusted where consistent both ways and where it aligns the neighbours (both of one
    # exposure, not clipped where the reference is)
    code_a = CANONICAL.forward(small_a.clamp(0.0, 1.0))
    code_b = CANONICAL.forward(small_b.clamp(0.0, 1.0))
    fb_a = ok * (1.0 - fb_inconsistency(ab, ba, FB_ALPHA1, a2))  # a's grid
    fb_b = ok * (1.0 - fb_inconsistency(ba, ab, FB_ALPHA1, a2))  # b's grid
    match_a, match_b = match_gate(code_a, code_b, ab), match_gate(code_b, code_a, ba)
    ok_a, ok_b = fb_a * match_a, fb_b * match_b
    # the reference's pixel: the match gates where it lands in a and in b
    match_ref = 0.5 * (backward_warp(match_a, subs[0]) + backward_warp(match_b, subs[1]))
    m_ref = 0.5 * (fb_a + fb_b) * match_ref * unseen_mask(small_ref, torch.ones_like(gain))
    if own is not None:
        own_small = tuple(resize_flow(f, small) for f in own)
        code_ref = CANONICAL.forward(small_ref.clamp(0.0, 1.0))
        worse = (pair_agreement(code_a, code_b, *subs[:2])
                 - pair_agreement(code_a, code_b, *own_small)
                 + reference_disagreement(code_ref, small_a, small_b, gain, *subs[:2])
                 - reference_disagreement(code_ref, small_a, small_b, gain, *own_small))
        m_ref = m_ref * (1.0 - worse / AGREEMENT_MARGIN).clamp(0.0, 1.0)
    masks = (m_ref, ok_a * unseen_mask(small_a, gain), ok_b * unseen_mask(small_b, gain))
    if small != size:
        subs = tuple(resize_flow(f, size) for f in subs)
        masks = tuple(F.interpolate(m, size=size, mode="bilinear", align_corners=False)
                      for m in masks)
    return subs, masks
