"""Image registration by a homography: :func:`align_homography`.

Robust Gauss-Newton on the eight parameters of a homography, coarse to fine over an image
pyramid, in grid_sample's normalised coordinates (the same at every level), with Cauchy
weights of the residual: the forward-additive Lucas-Kanade scheme of image alignment. The
global motion hypothesis (:mod:`hdrnet.models.global_motion`) refines its flow-fitted
homographies with it. Nothing here has weights or gradients.

Both images are first smoothed alike (a Gaussian of :data:`ALIGN_BLUR` px). Bilinear
interpolation averages the warped image's noise by an amount that depends on the sub-pixel
offset (most at half a pixel), so on noisy frames the cost of a warp falls as its offsets
approach half a pixel, whatever the motion: on the darker neighbour of a bright reference,
gained up to it, that bias outweighed the true motion. Smoothed first, the noise the
interpolation averages is already averaged, and the true motion scores best again.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from kornia.filters import gaussian_blur2d
from torch import Tensor

__all__ = ["align_homography", "best_start", "robust_costs", "ALIGN_LEVELS", "ALIGN_ITERS",
           "ALIGN_FINE_ITERS", "ALIGN_SCALE", "ALIGN_BLUR", "smoothed"]

#: pyramid levels (the image and its halvings), Gauss-Newton rounds per level, and the Cauchy
#: weights' scale (code units)
ALIGN_LEVELS = 3
ALIGN_ITERS = 5
#: rounds on the finest level, which costs four times the next (the coarser levels have
#: done the long way by then)
ALIGN_FINE_ITERS = 2
ALIGN_SCALE = 0.03
#: the Gaussian (standard deviation in px) that smooths both images before they are compared
#: (module docstring), on images at the frame's resolution; on a flow grid of g frame px, whose
#: area-downsampling has already averaged g² pixels' noise, the global motion uses ALIGN_BLUR / g.
#: 2 exposures, 384×256 pans with an object, noise × 0.25, slow, the 16 fits of the 8
#: bright-reference windows: without it the true homography cost more than the flow-fitted start
#: in 5 of them, which then stayed 0.15-1.3 px off; with σ 0.7 / 1.0 / 1.5 it cost less in all
#: 16, and the worst fit was 0.21 / 0.24 / 0.26 px off. At 1080p (g = 4) σ 0.7 on the grid cost
#: 0.26 dB PSNR-L (6 layered windows, slow), 0.35 and 0.175 nothing (docs/quality_history.md,
#: "The fits' noise bias")
ALIGN_BLUR = 0.7


def align_homography(src: Tensor, dst: Tensor, hom: Tensor, weight: Tensor,
                     levels: int = ALIGN_LEVELS, iters: int = ALIGN_ITERS,
                     scale: float = ALIGN_SCALE, fine_iters: int = ALIGN_FINE_ITERS,
                     blur: float = ALIGN_BLUR) -> Tensor:
    """Homographies (B, 3, 3) refined so that ``dst`` warped by them matches ``src``: robust
    Gauss-Newton (Cauchy weights of the residual, ``scale``) on the eight parameters, coarse to
    fine over ``levels`` pyramid levels (the images and their halvings, none below 32 px),
    from ``hom`` (``iters`` rounds per level, ``fine_iters`` on the finest). Each row keeps
    the refinement only where its robust cost at full resolution, over the pixels both keep
    inside the frame, is lower. Both images are smoothed first (a Gaussian of ``blur`` px; 0:
    not). The images' sums run in float32, the 8x8 solves and the homographies in float64.

    Args:
        src, dst: (B, 1, h, w) images in one photometric domain (e.g. exposure-matched codes).
        hom: (B, 3, 3) the start, mapping a pixel of ``src`` to its match in ``dst``.
        weight: (B, 1, h, w) how much each pixel of ``src`` counts (0: not at all).
    """
    with torch.no_grad(), torch.autocast(src.device.type, enabled=False):
        b, _, h, w = src.shape
        kw = {"dtype": torch.float64, "device": src.device}
        # grid_sample's normalised coordinates (align_corners=False), the same at every level
        norm = _normalising(h, w, src.device)
        start = norm @ hom.double() @ torch.linalg.inv(norm)
        start = start / start[:, 2:, 2:]
        pyramid = [(smoothed(src.float(), blur), smoothed(dst.float(), blur),
                    _inner(weight.float(), blur))]
        while len(pyramid) < levels and min(pyramid[-1][0].shape[-2:]) >= 32:
            pyramid.append(tuple(F.avg_pool2d(x, 2, ceil_mode=True) for x in pyramid[-1]))
        hn, eye = start, torch.eye(8, **kw)
        for level, (s, d, wt0) in reversed(list(enumerate(pyramid))):
            hl, wl = d.shape[-2:]
            pad = F.pad(d, (1, 1, 1, 1), mode="replicate")  # gradients per normalised unit
            stack = torch.cat([d, (pad[..., 1:-1, 2:] - pad[..., 1:-1, :-2]) * (wl / 4),
                               (pad[..., 2:, 1:-1] - pad[..., :-2, 1:-1]) * (hl / 4)], 1)
            wt0 = wt0.flatten(1)
            for _ in range(fine_iters if level == 0 else iters):
                r, inside, jac = _photometric(hn, s, stack)
                wt = wt0 * inside / (1.0 + (r / scale) ** 2)
                aug = torch.cat([jac, r[..., None]], -1)  # [B, P, 9]: one product for both sides
                normal = ((aug * wt[..., None]).transpose(1, 2) @ aug).double()
                lhs = normal[:, :8, :8]
                lhs = lhs + 1e-6 * torch.diag_embed(lhs.diagonal(dim1=1, dim2=2)) + 1e-12 * eye
                delta = torch.linalg.solve(lhs, normal[:, :8, 8:])[..., 0]
                hn = hn - F.pad(delta, (0, 1)).view(b, 3, 3)
                hn = hn / hn[:, 2:, 2:]
        s, d, wt0 = pyramid[0]
        r0, in0, _ = _photometric(start, s, d)
        r1, in1, _ = _photometric(hn, s, d)
        r0, r1 = r0.double(), r1.double()
        counted = (wt0.flatten(1) * in0 * in1).double()
        cost0 = (counted * torch.log1p((r0 / scale) ** 2)).sum(1)
        cost1 = (counted * torch.log1p((r1 / scale) ** 2)).sum(1)
        keep = (cost1 < cost0) & torch.isfinite(hn).flatten(1).all(1)
        hn = torch.where(keep[:, None, None], hn, start)
        out = torch.linalg.inv(norm) @ hn @ norm
        return (out / out[:, 2:, 2:]).to(torch.promote_types(hom.dtype, torch.float32))


def best_start(src: Tensor, dst: Tensor, candidates: list[Tensor], weight: Tensor,
               scale: float = ALIGN_SCALE, margin: float = 0.0, blur: float = ALIGN_BLUR) -> Tensor:
    """Of several starting homographies (each (B, 3, 3), pixels of ``src`` to ``dst``), per
    row the one whose warp of ``dst`` matches ``src`` best: the lowest :func:`robust_costs`.
    The others must beat the first candidate's cost by the fraction ``margin``. The images as
    for :func:`align_homography`."""
    costs = robust_costs(src, dst, candidates, weight, scale, blur)
    costs[:, 1:] = costs[:, 1:] / (1.0 - margin)
    pick = costs.argmin(1)  # ties: the first
    stacked = torch.stack([c.to(candidates[0].dtype) for c in candidates], 1)
    return stacked[torch.arange(stacked.shape[0], device=src.device), pick]


def robust_costs(src: Tensor, dst: Tensor, candidates: list[Tensor], weight: Tensor,
                 scale: float = ALIGN_SCALE, blur: float = ALIGN_BLUR) -> Tensor:
    """(B, C) float64: the robust cost (Cauchy, ``scale``) of each candidate homography's warp
    of ``dst`` against ``src``, over the pixels of ``weight`` that every candidate keeps inside
    the frame, so that all are scored on the same pixels (inf where not finite), both images
    smoothed alike first (:func:`smoothed`, ``blur``). The images and homographies as for
    :func:`best_start`."""
    with torch.no_grad(), torch.autocast(src.device.type, enabled=False):
        _, _, h, w = src.shape
        norm = _normalising(h, w, src.device)
        s, d = smoothed(src.float(), blur), smoothed(dst.float(), blur)
        residuals, counted = [], _inner(weight.float(), blur).flatten(1).double()
        for hom in candidates:
            hn = norm @ hom.double() @ torch.linalg.inv(norm)
            r, inside, _ = _photometric(hn / hn[:, 2:, 2:], s, d)
            residuals.append(r.double())
            counted = counted * inside.double()
        costs = torch.stack([(counted * torch.log1p((r / scale) ** 2)).sum(1)
                             for r in residuals], 1)  # [B, C]
        return torch.where(torch.isfinite(costs), costs, torch.inf)


def smoothed(x: Tensor, sigma: float) -> Tensor:
    """(B, C, h, w) images smoothed by kornia's separable Gaussian of standard deviation
    ``sigma`` px (taps to 3 sigma, edges replicated); ``sigma`` 0: ``x`` itself."""
    if sigma <= 0:
        return x
    side = 2 * _taps(sigma) + 1
    return gaussian_blur2d(x, (side, side), (sigma, sigma), border_type="replicate")


def _taps(sigma: float) -> int:
    """The radius (px) of :func:`smoothed`'s Gaussian."""
    return max(1, int(3.0 * sigma + 0.5))


def _inner(weight: Tensor, sigma: float) -> Tensor:
    """``weight`` (B, 1, h, w) without the pixels within :func:`smoothed`'s radius of the
    frame's edges, whose smoothed values are made of replicated edge pixels that do not move
    with a warp; unchanged for ``sigma`` 0."""
    if sigma <= 0:
        return weight
    r = _taps(sigma)
    out = torch.zeros_like(weight)
    out[..., r:-r, r:-r] = weight[..., r:-r, r:-r]
    return out


def _normalising(h: int, w: int, device: torch.device) -> Tensor:
    """(3, 3) float64: pixel coordinates of an (h, w) image -> grid_sample's normalised ones
    (align_corners=False), the same at every pyramid level."""
    return torch.tensor([[2.0 / w, 0.0, 1.0 / w - 1.0], [0.0, 2.0 / h, 1.0 / h - 1.0],
                         [0.0, 0.0, 1.0]], dtype=torch.float64, device=device)


def _photometric(hn: Tensor, src: Tensor, stack: Tensor) -> tuple[Tensor, Tensor, Tensor | None]:
    """For :func:`align_homography`: the residuals (B, P) of ``stack``'s first channel warped
    by ``hn`` (normalised coordinates) against ``src``, which warps stay inside the frame
    (B, P), and with gradient channels in ``stack`` the Jacobian (B, P, 8)."""
    b, _, hl, wl = src.shape
    kw = {"dtype": src.dtype, "device": src.device}
    u = ((2 * torch.arange(wl, **kw) + 1) / wl - 1).repeat(hl)
    v = ((2 * torch.arange(hl, **kw) + 1) / hl - 1).repeat_interleave(wl)
    q = hn.to(src.dtype) @ torch.stack([u, v, torch.ones_like(u)])  # [B, 3, P]
    up, vp = q[:, 0] / q[:, 2], q[:, 1] / q[:, 2]
    grid = torch.stack([up, vp], -1).view(b, hl, wl, 2)
    sampled = F.grid_sample(stack, grid, mode="bilinear", padding_mode="border",
                            align_corners=False).flatten(2)
    r = sampled[:, 0] - src.flatten(1)
    inside = ((up.abs() < 1) & (vp.abs() < 1)).to(src.dtype)
    if stack.shape[1] == 1:
        return r, inside, None
    iu, iv = sampled[:, 1], sampled[:, 2]
    radial = iu * up + iv * vp
    jac = torch.stack([iu * u, iu * v, iu, iv * u, iv * v, iv, -radial * u, -radial * v], -1)
    return r, inside, jac / q[:, 2, :, None]
