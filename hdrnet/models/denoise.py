"""The graph's last stage: a noise-adaptive, edge-preserving filter of the merged HDR.

A merged pixel averages only a few noisy 8-bit samples (the reference and the warps of its
neighbours), so the HDR keeps much of the cameras' noise, most of all in the shadows, which the
μ-law tone map (shared/DESIGN.md) and a viewer's eye stretch. This stage filters the merged
frame in that tone-mapped domain with a 5x5 bilateral filter whose range scale at each pixel
is :data:`NOISE_MULTIPLE` times the frame's own noise level at that pixel's tone:

- the noise level function is measured on the merged frame itself, per frame: the response of
  Immerkær's 3x3 operator (J. Immerkær, "Fast noise variance estimation", CVIU 1996), which
  cancels constant and linear image content, and its median per tone bin
  (:func:`noise_levels`), so that edges and texture, a minority of a bin's pixels, move it
  little;
- so footage whose only noise is 8-bit quantisation is barely touched, and noisy footage is
  smoothed by as much as its noise, more in the shadows than in the highlights where that is
  what the frame shows;
- edges well above the noise keep their weight apart, as in any bilateral filter, and pixels
  at or beyond the saturation point 2^-EV_min are left as they are;
- given a relative noise map (``rel``: the merge's, from its weights,
  :data:`hdrnet.models.candidates.NOISE_EV_SLOPE`), the level function is read per unit of
  it and each pixel's level is scaled by it: a frame whose merge averaged the brighter warps
  in most places and took the noisier reference alone in others (where the warps are
  occluded) is filtered by each pixel's own noise, not by one level per tone for both.

No weights; ``Ablation(denoise=False)`` is the graph without it (quality.py's ``no_denoise``
row; docs/quality_history.md, "A noise-adaptive filter of the merged HDR").
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterator

import torch
import torch.nn.functional as F
from torch import Tensor

from hdrnet.models.inputs import Frames, window_frame, window_length
from hdrnet.photometry import merge_limits, mu_law_inverse, tonemapped

__all__ = ["NOISE_MULTIPLE", "RADIUS", "SIGMA_SPACE", "TONE_BINS", "noise_levels", "pixel_noise",
           "denoise_hdr", "denoise_merged", "denoise_window"]

#: the bilateral filter's range scale, in multiples of the noise level at a pixel's tone (the
#: noise level as :func:`noise_levels` reads it). 8 pans with an object at 384x256, paired,
#: slow motion, PSNR-T / PSNR-L: off 33.37 / 39.43 dB; 2: 34.76 / 40.28; 4: 36.35 / 40.96;
#: 6: 36.78 / 40.89; 9: 36.85 / 40.40 (a scratch version); 5, as committed: 36.61 / 40.99
#: (docs/quality_history.md)
NOISE_MULTIPLE = 5.0
#: the filter's half-width (a 5x5 window) and its spatial Gaussian's standard deviation
RADIUS = 2
SIGMA_SPACE = 1.0
#: tone bins of the noise level function (equal widths of the μ-law domain [0, 1])
TONE_BINS = 8
#: a bin with fewer pixels takes the nearest filled bin's level
MIN_BIN_PIXELS = 64
#: each bin's median is taken over at most about this many responses (an even subsample)
MEDIAN_SAMPLES = 20000
#: the operator is evaluated on a grid of stride s in each direction, the smallest s that
#: leaves at most this many positions (s = 1 up to 384x341; a 1080p frame: s = 4)
NOISE_POSITIONS = 1 << 17
#: rows per strip of the filter (bounded temporary memory, cache-sized passes)
STRIP_ROWS = 64
#: Immerkær's operator: the difference of two discrete Laplacians; on white noise of standard
#: deviation s its response has standard deviation 6 s (the root of the weights' squares, 36)
_IMMERKAER = ((1.0, -2.0, 1.0), (-2.0, 4.0, -2.0), (1.0, -2.0, 1.0))
#: the median of |N(0, 1)|
_HALF_NORMAL_MEDIAN = math.sqrt(2.0) * 0.4769362762044699  # sqrt(2) erfinv(1/2)


def noise_levels(t: Tensor, bins: int = TONE_BINS, rel: Tensor | None = None) -> Tensor:
    """The noise level function of tone-mapped frames ``t`` (B, C, H, W) in [0, 1]: (B, bins),
    each bin's noise standard deviation, read as the median over the bin's pixels (by their
    channel mean) of the channel mean of |Immerkær response| (on a grid of stride
    :data:`NOISE_POSITIONS` sets), divided by 6 times the median of |N(0, 1)|. (That scale
    is one channel's; for three independent channels the mean reads about 14 % high, which
    :data:`NOISE_MULTIPLE` absorbs.) Bins with fewer than
    :data:`MIN_BIN_PIXELS` pixels take the nearest filled bin's level; a frame too small for
    the operator, or with no filled bin, gets 0 (no filtering). ``rel`` (B, 1, H, W), a
    relative noise map: the responses are divided by it first (levels per unit of it)."""
    b, c, h, w = t.shape
    levels = torch.zeros(b, bins, dtype=t.dtype, device=t.device)
    if h < 3 or w < 3:
        return levels
    t = t.detach()
    s = max(1, math.ceil(math.sqrt((h - 2) * (w - 2) / NOISE_POSITIONS)))
    hs, ws = -(-(h - 2) // s), -(-(w - 2) // s)  # positions 1, 1 + s, ... of each axis

    def tap(dy: int, dx: int) -> Tensor:  # the pixels at offset (dy - 1, dx - 1) of each position
        return t[..., dy:dy + (hs - 1) * s + 1:s, dx:dx + (ws - 1) * s + 1:s]

    # the 3x3 operator as a sum of strided views (a depthwise convolution is 5x slower here)
    response = sum(wt * tap(dy, dx) for dy, row in enumerate(_IMMERKAER) for dx, wt in enumerate(row))
    response = response.abs().mean(1)  # [B, hs, ws]
    if rel is not None:  # per unit of the pixels' relative noise
        at = rel.detach()[:, 0, 1:1 + (hs - 1) * s + 1:s, 1:1 + (ws - 1) * s + 1:s]
        response = response / at.clamp_min(1e-6)
    tone = tap(1, 1).mean(1)
    index = (tone * bins).long().clamp(0, bins - 1)
    scale = 1.0 / (6.0 * _HALF_NORMAL_MEDIAN)
    for i in range(b):
        r, k = response[i].flatten(), index[i].flatten()
        filled = torch.zeros(bins, dtype=torch.bool)
        for j in range(bins):
            sel = r[k == j]
            if sel.numel() >= MIN_BIN_PIXELS:
                sel = sel[:: max(1, sel.numel() // MEDIAN_SAMPLES)]
                levels[i, j] = torch.quantile(sel, 0.5) * scale
                filled[j] = True
        if not bool(filled.any()):
            continue
        full = torch.nonzero(filled).flatten()
        for j in torch.nonzero(~filled).flatten().tolist():
            levels[i, j] = levels[i, full[(full - j).abs().argmin()]]
    return levels


def pixel_noise(t: Tensor, levels: Tensor) -> Tensor:
    """Each pixel's noise level (B, 1, H, W): ``levels`` (B, bins) interpolated linearly between
    the bins' centres at the pixel's tone (its channel mean of ``t``, (B, C, H, W))."""
    bins = levels.shape[1]
    pos = (t.detach().mean(1, keepdim=True) * bins - 0.5).clamp(0.0, bins - 1.0)
    lo = pos.floor().long().clamp(0, bins - 1)
    hi = (lo + 1).clamp(max=bins - 1)
    table = levels.view(levels.shape[0], bins, 1, 1)
    pick = lambda idx: torch.gather(table.expand(-1, -1, *idx.shape[-2:]), 1, idx)  # noqa: E731
    return torch.lerp(pick(lo), pick(hi), pos - lo)


def _bilateral_padded(padded: Tensor, sigma: Tensor, radius: int, sigma_space: float) -> Tensor:
    """The bilateral filter of the centre of ``padded`` (B, C, h + 2r, w + 2r), range scale
    ``sigma`` (B, 1, h, w) on the channels' summed absolute difference. -> (B, C, h, w).

    Worked on the rows laid end to end, so that every neighbour is one contiguous view of the
    flat padded strip (the columns between rows are computed and dropped). A neighbour at
    offset +o and the one at -o share their distances: the distance of each position q to
    q + o, over a span o longer than the centres', read at the centres for +o and o earlier
    for -o. The exponent is clipped at -30 (a weight of 1e-13), as exp of far lower values hits
    denormals, about 12x slower here."""
    r = radius
    b, c, hp, wp = padded.shape
    h, w = hp - 2 * r, wp - 2 * r
    flat = padded.reshape(b, c, hp * wp)
    start, n = r * wp + r, (h - 1) * wp + w  # the first centre, and the span of all centres
    centre = flat[..., start:start + n]
    inv = -0.5 / F.pad(sigma, (0, 2 * r)).reshape(b, 1, h * wp)[..., :n].clamp_min(1e-6).square()
    num, den = centre.clone(), torch.ones_like(inv)
    for dy in range(0, r + 1):
        for dx in range(-r, r + 1):
            o = dy * wp + dx
            if o <= 0:  # each pair once, by its positive offset
                continue
            q = flat[..., start - o:start + n]  # positions q; their neighbours q + o
            sq = functools.reduce(torch.add, (flat[..., start:start + n + o] - q).abs_().unbind(1))
            sq = sq.unsqueeze(1).square_()  # [B, 1, n + o]: squared distance of q to q + o
            space = torch.tensor(-(dx * dx + dy * dy) / (2.0 * sigma_space ** 2), dtype=inv.dtype,
                                 device=inv.device)
            for near, at in ((sq[..., o:], start + o), (sq[..., :n], start - o)):
                weight = torch.addcmul(space, near, inv).clamp_min_(-30.0).exp_()
                den.add_(weight)
                num.addcmul_(weight, flat[..., at:at + n])
    return F.pad(num.div_(den), (0, 2 * r)).reshape(b, c, h, wp)[..., :w]


def _strips(t: Tensor, radius: int, strip_rows: int) -> Iterator[tuple[int, int, Tensor]]:
    """(y0, y1, rows y0 - r .. y1 + r of ``t`` (B, C, H, W)) per strip of ``strip_rows`` rows,
    padded by ``radius`` on every side as the whole frame would be (replicate): only one
    strip's padded copy exists at a time."""
    h = t.shape[-2]
    for y0 in range(0, h, strip_rows):
        y1 = min(y0 + strip_rows, h)
        rows = torch.arange(y0 - radius, y1 + radius, device=t.device).clamp(0, h - 1)
        yield y0, y1, F.pad(t.index_select(-2, rows), (radius, radius, 0, 0), mode="replicate")


def denoise_hdr(hdr: Tensor, ev_min: Tensor, multiple: float = NOISE_MULTIPLE,
                finish: Callable[[Tensor, int, int], Tensor] | None = None,
                rel: Tensor | None = None) -> Tensor:
    """``hdr`` (B, 3, H, W, EV-0 units) filtered in the μ-law domain of its saturation point
    2^-ev_min (``ev_min`` (B,)) by the bilateral filter with range scale ``multiple`` times the
    frame's noise level at each pixel's tone; pixels at or beyond the saturation point keep
    their value. Strip by strip after the noise level function (a 4K frame: two frame-sized
    tensors besides ``hdr``, the tone-mapped frame and the result); ``finish(part, y0, y1)``,
    if given, is applied to each strip's rows y0..y1 of the result. ``rel`` (B, 1, H, W): a
    relative noise map, which scales each pixel's level (:func:`noise_levels`)."""
    to_unit = torch.exp2(ev_min).view(-1, 1, 1, 1)
    t = tonemapped(hdr, ev_min)
    rel = None if rel is None else rel.detach()  # as the levels: the filter's strength, not a path
    levels = noise_levels(t, rel=rel)
    # inference writes each strip into the result; autograd gets the strips concatenated
    out, parts = (None, []) if torch.is_grad_enabled() else (torch.empty_like(hdr), None)
    for y0, y1, strip in _strips(t, RADIUS, STRIP_ROWS):
        sigma = multiple * pixel_noise(t[..., y0:y1, :], levels)
        if rel is not None:
            sigma = sigma * rel[..., y0:y1, :]
        filtered = mu_law_inverse(_bilateral_padded(strip, sigma, RADIUS, SIGMA_SPACE)) / to_unit
        own = hdr[..., y0:y1, :]
        part = torch.where(own * to_unit >= 1.0, own, filtered)
        part = part if finish is None else finish(part, y0, y1)
        if out is None:
            parts.append(part)
        else:
            out[..., y0:y1, :] = part
    return torch.cat(parts, -2) if out is None else out


def denoise_merged(hdr: Tensor, ref_lin: Tensor, ev_ref: Tensor, ev_min: Tensor,
                   limits: tuple[Tensor, Tensor] | None = None, rel: Tensor | None = None) -> Tensor:
    """:func:`denoise_hdr` of a merged frame, then the merge's own guarantees again: never below
    what a clipped reference proves, never far from a well-exposed one
    (:func:`~hdrnet.photometry.merge_limits`; ``ref_lin`` (B, 3, H, W), ``ev_ref`` (B,)).
    ``limits``: those bounds of the whole frame, if the caller has them (the merge does);
    else they are made strip by strip. ``rel``: the merge's relative noise map, if any."""
    def finish(part: Tensor, y0: int, y1: int) -> Tensor:
        if limits is None:
            return part.clamp(*merge_limits(ref_lin[..., y0:y1, :], ev_ref))
        return part.clamp(limits[0][..., y0:y1, :], limits[1][..., y0:y1, :])

    return denoise_hdr(hdr, ev_min, finish=finish, rel=rel)


def denoise_window(hdr: Tensor, frames: Frames, rel: Tensor | None = None) -> Tensor:
    """:func:`denoise_merged` of the HDR (B, 3, H, W) merged from the window ``frames``
    (:class:`~hdrnet.models.inputs.Frames`, stacked or per frame; their linear values and EVs),
    with the merge's relative noise map ``rel`` (B, 1, H, W) if given."""
    c = window_length(frames.lin) // 2
    ev = frames.ev
    return denoise_merged(hdr, window_frame(frames.lin, c), ev[:, c], ev.amin(1), rel=rel)
