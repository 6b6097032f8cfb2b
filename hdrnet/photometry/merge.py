"""Exposure matching, per-pixel exposure weights (hat, well-exposedness) and the classical
Debevec-style merge of aligned exposures."""

from __future__ import annotations

import functools

import torch
from torch import Tensor

from hdrnet.photometry.exposure import ev_tensor, ldr_to_hdr
from hdrnet.photometry.response_spec import get_response
from hdrnet.photometry.responses import _EPS, CANONICAL, Response


def match_exposure(
    ldr: Tensor,
    ev_from: float | Tensor,
    ev_to: float | Tensor,
    response: Response | str = "srgb",
) -> Tensor:
    """Re-expose an LDR frame from ``ev_from`` to ``ev_to``: linearise, gain 2^(to-from),
    clip to [0, 1] (the range both exposures record), re-apply the response."""
    response = get_response(response)
    gain = torch.exp2(ev_tensor(ev_to, ldr) - ev_tensor(ev_from, ldr))
    return response.forward((response.inverse(ldr) * gain).clamp(0.0, 1.0))


def well_exposedness(ldr: Tensor, sigma: float = 0.2) -> Tensor:
    """Gaussian well-exposedness exp(-(y - 0.5)^2 / (2σ^2)) per pixel, the product over
    channels (Mertens et al. 2007, σ = 0.2). Shape (..., 1, H, W)."""
    w = torch.exp(-((ldr - 0.5) ** 2) / (2.0 * sigma**2))
    return w.prod(dim=-3, keepdim=True)


def hat_weight(ldr: Tensor, low: float = 0.05, high: float = 0.95) -> Tensor:
    """Debevec-style trapezoid weight: 1 inside [low, high], falling linearly to 0 at the code
    range's ends; the minimum over channels, so a pixel saturated in any channel loses weight.
    Shape (..., 1, H, W)."""
    # min over channels of clamp(min(v / low, (1 - v) / (1 - high))) equals the clamp of
    # min(darkest / low, (1 - brightest) / (1 - high)) exactly (each map is monotone), so the
    # channels are reduced first, plane by plane: 2.7x faster on a 1080p stack, bit-identical
    planes = ldr.unbind(dim=-3)
    darkest = functools.reduce(torch.minimum, planes).unsqueeze(-3)
    brightest = functools.reduce(torch.maximum, planes).unsqueeze(-3)
    return torch.minimum(darkest / low, (1.0 - brightest) / (1.0 - high)).clamp(0.0, 1.0)


#: a brighter candidate's weight falls from 1 to 0 where the reference, gained to its EV, goes
#: from the first linear value to the second (its clip, and beyond)
CLIP_CONSISTENCY = (1.0, 1.5)


def clip_consistency(ref_lin: Tensor, gain: Tensor,
                     bounds: tuple[float, float] = CLIP_CONSISTENCY) -> Tensor:
    """How far aligned candidates can be trusted, given that a brighter exposure must be
    clipped wherever the reference gained to its EV is beyond 1: (B, k, 1, H, W) in [0, 1].

    Args:
        ref_lin: (B, 3, H, W) the reference's linear values.
        gain: (B, k) each candidate's exposure relative to the reference (2^ΔEV).

    A warped bright neighbour that is not clipped where this is 0 is misaligned (a dark
    reference's highlight would take its unclipped background); darker candidates (gain <= 1)
    get 1 everywhere. 12 photo windows at 256², 2 exposures: PSNR-L 34.79 -> 35.39 dB (slow),
    29.80 -> 30.01 dB (fast), highlights of dark-reference frames 30.50 -> 31.93 dB, PSNR-T
    unchanged to 0.01 dB."""
    lo, hi = bounds
    gained = ref_lin.amax(-3, keepdim=True).unsqueeze(1) * gain.clamp_min(1.0).view(
        *gain.shape, 1, 1, 1)  # gain <= 1 keeps it <= 1: weight 1
    return 1.0 - ((gained - lo) / (hi - lo)).clamp(0.0, 1.0)


#: a linear value at least this high is taken as clipped (8-bit sRGB codes 254 and 255)
CLIPPED_LINEAR = 0.99


def clipped_floor(hdr: Tensor, ref_lin: Tensor, ev_ref: Tensor,
                  level: float = CLIPPED_LINEAR) -> Tensor:
    """``hdr`` raised, channel by channel, to the reference's own value wherever the reference
    is clipped there: a saturated sensor records only that the radiance is at least its clip,
    so no merge may come out darker. (Candidates that are brighter than a clipped reference are
    clipped too and lower; a merge head that gives them weight there puts a highlight below
    what the reference alone proves.)

    Args:
        hdr: (B, 3, H, W) merged HDR (EV-0 units).
        ref_lin: (B, 3, H, W) the reference's linear values; ev_ref: (B,) its EV.
        level: the linear value from which a channel counts as clipped.

    12 photo windows at 256², 2 exposures, PSNR-L slow / fast: 36.04 -> 37.07 / 32.12 -> 32.84
    dB, the brightest 4 % 29.21 -> 30.89 / 23.42 -> 25.47 dB (dark references' 31.90 -> 35.25 /
    29.32 -> 33.42); PSNR-T +0.01 / +0.06 dB.
    """
    floor = ref_lin * torch.exp2(-ev_ref).view(-1, 1, 1, 1)
    return torch.where(ref_lin >= level, torch.maximum(hdr, floor), hdr)


#: the reference band (:func:`reference_band`): a merge stays within this many canonical code
#: values of a well-exposed reference (codes in REFERENCE_CODES). 12 photo windows at 256², 2
#: exposures, PSNR-T / PSNR-L slow, fast: no band 31.19 / 37.07, 29.97 / 32.84 dB; 0.02 31.29 /
#: 37.40, 30.17 / 33.11; 0.03 31.29 / 37.39, 30.16 / 33.09; 0.05 31.27 / 37.37, 30.14 / 33.06
REFERENCE_TOLERANCE = 0.03
REFERENCE_CODES = (0.15, 0.95)


def reference_band(hdr: Tensor, ref_lin: Tensor, ev_ref: Tensor,
                   tolerance: float = REFERENCE_TOLERANCE,
                   codes: tuple[float, float] = REFERENCE_CODES,
                   ref_code: Tensor | None = None) -> Tensor:
    """``hdr`` clamped, channel by channel, to within ``tolerance`` canonical code values of the
    reference wherever the reference is well exposed (its code inside ``codes``). There the
    reference alone measures the radiance to within its noise, a few code values of an 8-bit
    camera, so a merge that strays further has taken a misaligned or badly reconstructed
    candidate (a ghost); the band leaves room for the merge's averaging of noise, and does not
    touch the reference's dark and clipped ranges, where the other exposures know more.

    Args:
        hdr: (B, 3, H, W) merged HDR (EV-0 units).
        ref_lin: (B, 3, H, W) the reference's linear values; ev_ref: (B,) its EV.
        ref_code: ``CANONICAL.forward(ref_lin)`` if the caller has it already.
    """
    code = CANONICAL.forward(ref_lin) if ref_code is None else ref_code
    to_hdr = torch.exp2(-ev_ref).view(-1, 1, 1, 1)
    low = CANONICAL.inverse((code - tolerance).clamp_min(0.0)) * to_hdr
    high = CANONICAL.inverse((code + tolerance).clamp_max(1.0)) * to_hdr
    inside = (code >= codes[0]) & (code <= codes[1])
    return torch.where(inside, torch.minimum(torch.maximum(hdr, low), high), hdr)


def merge_limits(ref_lin: Tensor, ev_ref: Tensor, ref_code: Tensor | None = None,
                 level: float = CLIPPED_LINEAR, tolerance: float = REFERENCE_TOLERANCE,
                 codes: tuple[float, float] = REFERENCE_CODES) -> tuple[Tensor, Tensor]:
    """The bounds (lower, upper), each (B, 3, H, W) in EV-0 units, that
    :func:`clipped_floor` followed by :func:`reference_band` put on a merge: ``hdr.clamp(lower,
    upper)`` equals ``reference_band(clipped_floor(hdr, ...), ...)`` bit for bit. The band's
    codes end below a clipped value, so the two regions are apart; elsewhere the bounds are
    -inf and +inf. Made once, the bounds serve every later clamp of the same frame (the noise
    filter's strips, :mod:`hdrnet.models.denoise`) at one pass each instead of three powers."""
    code = CANONICAL.forward(ref_lin) if ref_code is None else ref_code
    if not CANONICAL.forward(torch.tensor(level)) > codes[1]:
        raise ValueError(f"the clipped level {level} is inside the reference band {codes}")
    to_hdr = torch.exp2(-ev_ref).view(-1, 1, 1, 1)
    inside = (code >= codes[0]) & (code <= codes[1])
    low = CANONICAL.inverse((code - tolerance).clamp_min(0.0)) * to_hdr
    high = CANONICAL.inverse((code + tolerance).clamp_max(1.0)) * to_hdr
    floor = torch.where(ref_lin >= level, ref_lin * to_hdr, -torch.inf)
    return torch.where(inside, low, floor), torch.where(inside, high, torch.inf)


def merge_exposures(
    ldrs: Tensor,
    evs: Tensor,
    response: Response | str = "srgb",
    weights: Tensor | None = None,
) -> Tensor:
    """Debevec-style merge of aligned exposures into HDR (EV-0 units).

    Args:
        ldrs: (B, K, 3, H, W) aligned code values of K exposures.
        evs: (B, K) their EVs.
        weights: (B, K, 1 or 3, H, W) per-pixel weights; default :func:`hat_weight`. Where all
            weights vanish the darkest exposure is used where it is bright (saturation) and the
            brightest where it is dark (noise floor), so the result is always defined.
    """
    if ldrs.ndim != 5 or evs.shape != ldrs.shape[:2]:
        raise ValueError(f"merge_exposures wants ldrs (B,K,3,H,W) and evs (B,K), "
                         f"got {tuple(ldrs.shape)} and {tuple(evs.shape)}")
    hdr = ldr_to_hdr(ldrs, evs, response)
    w = hat_weight(ldrs) if weights is None else weights
    # fallback: the darkest frame for bright pixels, the brightest for dark ones
    order = evs.argsort(dim=1)
    b = torch.arange(ldrs.shape[0], device=ldrs.device)
    darkest, brightest = hdr[b, order[:, 0]], hdr[b, order[:, -1]]
    mid = ldrs[b, order[:, 0]].mean(dim=-3, keepdim=True) > 0.5
    fallback = torch.where(mid, darkest, brightest)
    wsum = w.sum(dim=1)
    merged = (w * hdr).sum(dim=1) / wsum.clamp_min(_EPS)
    return torch.where(wsum > _EPS, merged, fallback)
