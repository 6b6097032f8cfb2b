"""The merge over a window's candidates (seed Fig. 3, last stage): the reference, the refined
missing exposure(s) and the warped neighbours, weighted by a hand-made prior (hat weights times
visibility) that the learned merge head (:class:`~hdrnet.models.heads.MergeHead`) adjusts."""

from __future__ import annotations

import torch
from torch import Tensor

from hdrnet.models.denoise import denoise_merged
from hdrnet.models.heads import MergeHead
from hdrnet.models.occlusion import warp_agreement
from hdrnet.photometry import CANONICAL, clip_consistency, hat_weight, merge_limits

__all__ = ["merge_candidates", "merge_true_exposures", "mean_where_clipped", "merge_noise",
           "DARK_TIE_BREAK", "DARK_TIE_SHARPNESS", "CLIPPED_MEAN_CODES", "EXPOSURE_WEIGHT"]

#: merge prior: a tiny weight for the darker candidates, so that where every candidate is
#: saturated the darkest one (which clips highest) wins; it falls by 2^-4 per stop brighter
DARK_TIE_BREAK = 1e-3
DARK_TIE_SHARPNESS = 4.0
#: where the reference's brightest channel's code rises from the first value to the second (it
#: is clipped), the merge moves to the plain mean of each darker exposure's two warps
#: (:func:`mean_where_clipped`)
CLIPPED_MEAN_CODES = (0.95, 0.99)
#: a candidate brighter than the reference by ΔEV > 0 has its prior weight times 2^(this x ΔEV):
#: where both are well exposed it measures the same radiance with 2^ΔEV times the signal, so a
#: shot-noise-limited estimate's inverse variance is that much higher. The reference and the
#: darker candidates keep the hat prior: weighting those down too (a bright reference over its
#: darker neighbours) cost its frames 0.4 dB PSNR-T. 8 pans with an object at 384x256, paired,
#: 2 exposures, PSNR-T slow / fast 33.26 / 32.70 -> 33.37 / 32.78 dB (dark-reference frames
#: 34.29 -> 34.50 slow); 1: 33.37, 2: 33.36 (slow). After the noise filter
#: (:mod:`hdrnet.models.denoise`) a tie for 2 exposures; for 3, slow, +0.31 dB PSNR-T and
#: -0.35 dB PSNR-L (docs/quality_history.md)
EXPOSURE_WEIGHT = 1.0
#: the noise filter's level follows the merge at each pixel (``noise_map``, :func:`merge_noise`):
#: a capture's noise at a radiance, relative to the reference's, is taken as 2^(-this x (EV -
#: EV_ref)) (read noise alike in every exposure's codes: 1; shot noise alone: 1/2). 12 layered
#: windows at 256², 2 exposures, PSNR-T / PSNR-L slow, fast, the refined exposures counted as
#: captures of their own: no map 34.28 / 39.19, 33.80 / 35.49; 0.5: 34.79 / 39.24, 34.18 /
#: 35.46; 1: 35.33 / 39.18, 34.35 / 35.44 (docs/quality_history.md)
NOISE_EV_SLOPE = 1.0


def merge_noise(shares: Tensor, evs: Tensor, ev_ref: Tensor, refine: Tensor | None = None) -> Tensor:
    """The merge's noise relative to the reference's, per pixel (B, 1, H, W): the root of the
    sum of squares of each capture's total weight times its noise (:data:`NOISE_EV_SLOPE`).

    ``shares`` (B, M, H, W): the merge head's blend weights over [ref, L_1..L_k, a_1..a_k,
    b_1..b_k] (EVs ``evs`` (B, M)). ``refine`` (B, k, 3, H, W): the refinement head's weights
    over [a_g, b_g, the matched reference], what each L_g is made of; then the reference's
    total weight is w_ref + sum_g w_L_g r_g and warp a_g's w_a_g + w_L_g a_g (so where both warps
    are occluded and L_g is the re-exposed reference, it counts as the reference). None: each
    L_g counts as a capture of its own at its EV."""
    k = (shares.shape[1] - 1) // 3
    n = torch.exp2(-NOISE_EV_SLOPE * (evs - ev_ref.unsqueeze(1))).view(*evs.shape, 1, 1)
    w_ref, w_l = shares[:, :1], shares[:, 1:1 + k]
    w_a, w_b = shares[:, 1 + k:1 + 2 * k], shares[:, 1 + 2 * k:]
    n_k = n[:, 1 + k:1 + 2 * k]  # a_g, b_g and L_g share their EV
    if refine is None:  # L_g as a capture of its own
        own = w_ref.square() + ((w_l.square() + w_a.square() + w_b.square()) * n_k.square()).sum(1, True)
        return own.sqrt()
    c_ref = w_ref + (w_l * refine[:, :, 2]).sum(1, keepdim=True)
    c_a, c_b = w_a + w_l * refine[:, :, 0], w_b + w_l * refine[:, :, 1]
    return (c_ref.square() + ((c_a.square() + c_b.square()) * n_k.square()).sum(1, True)).sqrt()


def merge_candidates(head: MergeHead, ref_lin: Tensor, ev_ref: Tensor, missing: Tensor,
                     code_a: Tensor, code_b: Tensor, occ_a: Tensor, occ_b: Tensor, ev_k: Tensor, *,
                     learned: bool = True, scale: int | None = None,
                     linear: tuple[Tensor, Tensor] | None = None, clipped_mean: bool = False,
                     exposure_weight: bool = True, denoise: Tensor | None = None,
                     noise_map: bool = True, return_noise: bool = False,
                     refine_weights: Tensor | None = None) -> Tensor | tuple[Tensor, Tensor | None]:
    """``head`` over the candidates [ref, L_1..L_k, warps a_1..a_k, b_1..b_k].

    Shapes: ref_lin (B, 3, H, W), ev_ref (B,), the rest (B, k, C, H, W) and ev_k (B, k).
    ``learned=False`` merges with the prior alone (a hat-weighted merge); ``scale`` is the
    head's resolution divisor (default its own). ``linear``: the warps' linear values
    (B, k, 3, H, W) each, whose codes ``code_a``, ``code_b`` are; given, the candidates'
    HDR comes from them instead of decoding the codes again. The result is never below a
    clipped reference's own value (:func:`hdrnet.photometry.clipped_floor`) and stays
    within a few code values of a well-exposed one (:func:`~hdrnet.photometry.reference_band`).
    ``clipped_mean``: where the reference is clipped, the mean of the darker neighbours' warps
    (:func:`mean_where_clipped`). ``exposure_weight``: candidates brighter than the reference
    weigh 2^ΔEV times more (:data:`EXPOSURE_WEIGHT`). ``denoise``: the window's darkest EV
    (B,), to end with the noise filter (:func:`hdrnet.models.denoise.denoise_merged`, which
    keeps the same guarantees; its bounds made once for both); None: no filter. ``noise_map``:
    the filter's noise level at each pixel scaled by the merge's relative noise there
    (:data:`NOISE_EV_SLOPE`), so that pixels the merge took from the reference alone (where the
    brighter warps are occluded or clipped) are filtered by their own, higher, noise.
    ``return_noise``: also return that map (B, 1, H, W; None without ``noise_map``), for a
    caller that filters later (the tiles of a large frame, :mod:`hdrnet.models.tiling`).
    ``refine_weights``: the refinement head's weights, (B, k, 3, H, W), for the map
    (:func:`merge_noise`).
    """
    ref_code = CANONICAL.forward(ref_lin)
    # candidates kept as lists of (B, 3, H, W): no (B, M, 3, H, W) stacks at full resolution
    codes = [ref_code, *missing.unbind(1), *code_a.unbind(1), *code_b.unbind(1)]
    evs = torch.cat([ev_ref.unsqueeze(1), ev_k, ev_k, ev_k], 1)  # [B, M]
    if linear is None:
        lins = [CANONICAL.inverse(c) for c in codes]
    else:  # no code -> linear round trip for the values that are linear already
        lins = [ref_lin, *(CANONICAL.inverse(m) for m in missing.unbind(1)),
                *linear[0].unbind(1), *linear[1].unbind(1)]
    agree = warp_agreement(code_a, code_b)  # a ghost in one warp: neither is trusted
    seen = clip_consistency(ref_lin, torch.exp2(ev_k - ev_ref.unsqueeze(1))) * agree  # [B, k, 1, H, W]
    vis = torch.cat([torch.ones_like(occ_a[:, :1]), torch.ones_like(occ_a),
                     (1.0 - occ_a) * seen, (1.0 - occ_b) * seen], 1).squeeze(2)
    darkness = torch.exp2(-DARK_TIE_SHARPNESS * (evs - evs.amin(1, keepdim=True)))
    darkness = darkness.view(*evs.shape, 1, 1)
    hats = torch.cat([hat_weight(c) for c in codes], 1)  # [B, M, H, W]
    prior = hats * vis
    if exposure_weight:  # a brighter exposure measures the same radiance with less noise
        prior = prior * torch.exp2(EXPOSURE_WEIGHT * (evs - ev_ref.unsqueeze(1)).clamp_min(0.0)
                                   ).view(*evs.shape, 1, 1)
    prior = prior + DARK_TIE_BREAK * darkness
    gaps = (ev_k - ev_ref.unsqueeze(1)) / 4.0  # [B, k]
    feats = [  # concatenated by the head at its own resolution
        ref_code,
        missing.flatten(1, 2),
        torch.cat([occ_a, occ_b], 1).flatten(1, 2),
        gaps.view(*gaps.shape, 1, 1).expand(-1, -1, *ref_code.shape[-2:]),
    ]
    want_map = (denoise is not None or return_noise) and noise_map  # the filter's noise map
    hdr = head(lins, prior, feats, learned=learned, scale=scale, gains=torch.exp2(-evs), weights=want_map)
    hdr, rel = (hdr[0], merge_noise(hdr[1], evs, ev_ref, refine_weights)) if want_map else (hdr, None)
    if clipped_mean:
        k = ev_k.shape[1]
        hdr = mean_where_clipped(hdr, ref_code, ev_ref, lins[1 + k:1 + 2 * k], lins[1 + 2 * k:],
                                 code_a, code_b, occ_a, occ_b, ev_k, agree=agree)
    # never below what a clipped reference proves, never far from a well-exposed one
    limits = merge_limits(ref_lin, ev_ref, ref_code)
    del ref_code, codes, lins, feats, prior
    hdr = hdr.clamp(*limits)
    if denoise is not None:
        hdr = denoise_merged(hdr, ref_lin, ev_ref, denoise, limits=limits, rel=rel)
    return (hdr, rel) if return_noise else hdr


def mean_where_clipped(hdr: Tensor, ref_code: Tensor, ev_ref: Tensor, lin_a: list[Tensor],
                       lin_b: list[Tensor], code_a: Tensor, code_b: Tensor, occ_a: Tensor,
                       occ_b: Tensor, ev_k: Tensor, agree: Tensor | None = None) -> Tensor:
    """A merged ``hdr`` (B, 3, H, W, EV-0 units) moved, where the reference is clipped (its
    brightest channel's code ``ref_code`` rising over :data:`CLIPPED_MEAN_CODES`), to the mean
    of each darker exposure's two warps ``lin_a[g]``, ``lin_b[g]`` (B, 3, H, W linear, their
    codes and occlusion masks (B, k, C, H, W)), weighted per exposure by how far the two agree
    (:func:`warp_agreement`), are visible and are well exposed (hat weights). There the
    reference says nothing, and two aligned warps of one exposure are two equally good
    samples of it: their mean is the estimate with the least noise, where the learned merge
    also mixes in the refined exposure, which is noisier there. Elsewhere ``hdr`` is returned
    as it is. quality.py's ``no_clipped_mean`` row is the merge without it (docs/
    quality_history.md, "The darker warps' mean where a bright reference is clipped").
    ``agree``: ``warp_agreement(code_a, code_b)`` (B, k, 1, H, W), if the caller has it."""
    darker = ev_k < ev_ref.unsqueeze(1)  # [B, k]
    if not bool(darker.any()):
        return hdr
    lo, hi = CLIPPED_MEAN_CODES
    gate = ((ref_code.amax(1, keepdim=True) - lo) / (hi - lo)).clamp(0.0, 1.0)  # [B, 1, H, W]
    if not bool(gate.any()):
        return hdr
    agree = warp_agreement(code_a, code_b) if agree is None else agree
    num = den = None
    for g in range(ev_k.shape[1]):
        w = (gate * darker[:, g].view(-1, 1, 1, 1) * agree[:, g]
             * (1.0 - occ_a[:, g]) * (1.0 - occ_b[:, g])
             * torch.minimum(hat_weight(code_a[:, g]), hat_weight(code_b[:, g])))
        mean = 0.5 * (lin_a[g] + lin_b[g]) * torch.exp2(-ev_k[:, g]).view(-1, 1, 1, 1)
        num, den = (w * mean, w) if num is None else (num + w * mean, den + w)
    return torch.lerp(hdr, num / den.clamp_min(1e-6), den.clamp(max=1.0))


def merge_true_exposures(head: MergeHead, ref_lin: Tensor, ev_ref: Tensor, true_lin: Tensor,
                         true_ev: Tensor, *, learned: bool = True, scale: int | None = None,
                         exposure_weight: bool = True) -> Tensor:
    """``head``'s merge of the reference with the true missing exposure(s) of the same instant
    (B, k, 3, H, W, linear; EVs (B, k)), standing in for the refined exposures and both warps,
    perfectly aligned and nothing occluded: what the merge reaches when alignment and refinement
    are perfect (the quality benchmark's oracle rows; ``HDRVideoModule(oracle_merge=True)``
    trains a merge head on it). ``exposure_weight=False`` with ``learned=False``: the classical
    hat-weighted merge."""
    code = CANONICAL.forward(true_lin)
    unoccluded = torch.zeros_like(code[:, :, :1])
    return merge_candidates(head, ref_lin, ev_ref, code, code, code, unoccluded, unoccluded,
                            true_ev, learned=learned, scale=scale, exposure_weight=exposure_weight)
