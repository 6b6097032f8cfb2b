"""A global motion hypothesis for the regions a bright reference cannot see.

Where the reference is clipped, its flows are guesses: the search finds nothing to match there
and carries motion in from the surroundings, and the unseen fill's neighbour flow, over twice
the per-frame motion, is often wrong at fast motion (:mod:`hdrnet.models.unseen`). Much of a
clipped region moves as the camera does, though (the sky, lamps and windows of a panning shot).
So each reference -> neighbour flow gets a second hypothesis: one homography (the motion of a
camera that turns and moves across a distant scene; affine motion is a special case), fitted
to that flow where the reference is well exposed (:func:`fit_homography`, robust least squares
over the whole frame, before any tiling).

The two darker neighbours of the missing exposure decide between the hypotheses, as the unseen
fill's agreement test does: they share one exposure and see what the reference cannot, and the
right pair of flows makes them agree once warped onto the reference (smoothed alike first, as
in the image alignment, so that noise does not favour sub-pixel offsets). The fitted pair replaces
the reference's own flows where the reference is clipped and the warped neighbours agree
better by :data:`MARGIN`, agree well in absolute terms (:data:`AGREE_MAX`), and both warps stay
inside the frame. The neighbours' backward flows at the same pixels become the homography's
exact inverse, so the occlusion test passes there.

A fit to a flow inherits the flow's errors, and at fast motion these are many (the turning
camera's projective terms especially, which only the frame's far sides pin down). So each fit is
then refined on the images (:func:`~hdrnet.models.alignment.align_homography`: robust
Gauss-Newton on the exposure-matched luminance, coarse to fine, where the reference is well exposed).

A reference mostly clipped, or with an object moving on its own over its well-exposed part,
leaves the fits little to go on; the neighbours see the whole frame, and the motion between
them, divided at the reference, may replace the fits (:func:`neighbour_pair`).

Where exactly one of the two warps leaves the frame (the band a panning camera brings in or
takes out of view), only one neighbour sees the pixel and nothing can test the fit there. The
fit fills that band too, from the neighbour that sees it, where the fits have earned trust:
where both neighbours see the clipped pixels, they agree with the fits at least as well as
with the own flows (within a tolerance for the noise, where both are adjacent frames) at
:data:`TRUST_MIN` of them or more (:func:`motion_trust`, over the whole frame, before any
tiling). In such a frame the fits also replace the own flows wherever they pass that test,
not only where the neighbours agree better by the margin. Where one of the two neighbours is
two frames away (every missing exposure of a 3-exposure cycle), its flow spans twice the
motion, and on scenes whose objects move on their own the agreement test alone lets wrong
fits in; there the fits fill nothing in a frame that has not earned that trust.

The same fit serves the flow search everywhere else (:func:`with_global_candidate`): after the
local search, each pixel of a pair's flow takes the flow's own fit where that matches
the exposure-matched frames better, as patch searches try a global candidate.

A clipped reference proves its pixels bright: where the fitted warps, matched to its exposure,
do not clip there, the fits replace nothing (:func:`~hdrnet.models.unseen.clip_agreement`).
Nothing here has weights; the choice is a hard mask computed without gradients, and the
training gradients reach the own flows wherever they are kept.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from hdrnet.models.alignment import ALIGN_BLUR, align_homography, best_start, robust_costs, smoothed
from hdrnet.models.homography import (
    _at_least_float32,
    _on_grid,
    constant_velocity,
    homography_power,
    inverse_homography,
    motion_field,
)
from hdrnet.models.hypotheses import box_difference, select_flows
from hdrnet.models.occlusion import out_of_frame
from hdrnet.models.unseen import clip_agreement, downsampled, grid_size, unseen_mask
from hdrnet.models.warp import backward_warp, resize_flow
from hdrnet.photometry import CANONICAL

__all__ = ["fit_homography", "fit_motions", "neighbour_pair", "window_motions",
           "with_global_candidate", "motion_trust", "fill_global_motion", "FIT_CLIPPED_MAX",
           "MARGIN", "AGREE_MAX", "TRUST_MIN", "TRUST_TOLERANCE", "NEIGHBOUR_MARGIN"]

#: the fit reads pixels whose :func:`~hdrnet.models.unseen.unseen_mask` is below this (well
#: exposed, away from the clipped regions' blurred rims)
FIT_CLIPPED_MAX = 0.05
#: the fit's samples lie this many flow-grid pixels apart (plenty for eight parameters)
FIT_STEP = 4
#: reweighted least-squares rounds of the fit, and the Cauchy weights' scale in flow-grid
#: pixels: a pixel whose flow is this far off the current fit counts half (independently
#: moving objects fall out of it)
FIT_ROUNDS = 5
FIT_SCALE = 1.0
#: the first round weighs each sample by its distance from the median flow, with this many
#: times the Cauchy scale (3 exposures, fast pans with an object, 384×256, 8 scenes: a fit
#: followed the object, 6-23 px off the pan, in 3 from a least-squares start, in 1 from this)
FIT_START_SCALE = 4.0
#: the projective terms of a homography are kept only where its robust cost is below this
#: fraction of the affine fit's (:func:`fit_homography`)
PROJECTIVE_GAIN = 0.7
#: fewer weighted samples than this: no fit (zero motion, which the test may pick if static)
FIT_MIN_WEIGHT = 20.0
#: the fitted pair must make the two warped neighbours agree better than the own flows by
#: this much (box-averaged mean absolute code difference) ...
MARGIN = 0.002
#: ... and agree within this, absolutely. 2 exposures, 256² photo windows (12), PSNR-T / PSNR-L
#: slow, fast, affine fits: without this test or the out-of-frame one 32.15 / 37.92, 31.14 /
#: 33.73 dB; 0.03 32.14 / 37.77, 31.25 / 34.27; 0.05 32.14 / 37.80, 31.26 / 34.33
AGREE_MAX = 0.05
#: the fits fill the band only one neighbour sees where at least this share of the clipped
#: pixels both see passes the test above with a margin of zero (2 exposures, 384×256 paired,
#: a scratch version: 0.5 and 0.8 gave 38.96 and 38.74 dB PSNR-L on a fast pan; without the
#: test the layered scenes' fast rows lost 0.33 dB PSNR-T at 256²; docs/quality_history.md)
TRUST_MIN = 0.5
#: ... where "at least as well" allows this much (box-averaged code difference), for adjacent
#: neighbours (every 2-exposure window; the fill's own margin in a trusted frame too): where
#: the own flows are a fraction of a px off, the neighbours agree about as well with either
#: pair (or better with the own flows, whose interpolation averages their noise). A pair with
#: a frame two away (3 exposures) gets none: it let wrong fits in on the layered scenes
#: (docs/quality_history.md, "Pans that turn by fractions of a pixel, and the fits' trust ...")
TRUST_TOLERANCE = 0.002
#: a far frame's motion continued from the adjacent frames (:func:`constant_velocity`) must
#: match this fraction better than its own aligned fit to replace it. Cost ratios (3 exposures,
#: pan 384×256, frames two away from a bright reference): 0.99–1.10 at 6 px per frame (own fit
#: 0.10 px from the true flow, the continued 0.17); 0.11–0.94 at 40 px (14 px off, 0.06)
CONTINUE_MARGIN = 0.05
#: the neighbours' motion replaces the fits where they agree this fraction better and the
#: reference matches no worse by more (:func:`neighbour_pair`; docs/quality_history.md)
NEIGHBOUR_MARGIN = 0.1
#: the darkest reference luminance (code) the image alignment reads (darker pixels are the
#: amplified noise of the darker neighbour)
ALIGN_DARK = 0.05


def fit_homography(flow: Tensor, weight: Tensor, step: int = 1,
                   scale: float = FIT_SCALE) -> Tensor:
    """Homographies (B, 3, 3) H with p + flow(p) ~ H [p, 1] in pixel coordinates, fitted by
    reweighted least squares (the linear DLT equations in normalised coordinates, Cauchy
    weights of the geometric residual, the first round's of the distance from the samples'
    median flow) to samples of a flow. An affine motion is the special case with last row
    [0, 0, 1]; a camera that turns about its centre moves the image by a homography, which an
    affine fit misses by about a tenth of the motion at a 60° field of view. Where the samples
    are too few, or the fit would fold the frame (its denominator leaves [0.5, 2] at the
    frame's corners), the identity (no motion).

    Args:
        flow: (B, 2, h, w) samples of a flow in pixels, taken every ``step`` pixels from
            (0, 0) (``full[..., ::step, ::step]``).
        weight: (B, 1, h, w) how much each sample counts (0 leaves it out).
        step: the samples' spacing in pixels.
        scale: the Cauchy weights' scale in pixels.
    """
    # float64, and outside any autocast region (a matmul there would run in half precision)
    with torch.no_grad(), torch.autocast(flow.device.type, enabled=False):
        f, w0 = flow.double(), weight.double().flatten(1)  # w0: [B, P]
        b, _, h, w = f.shape
        kw = {"dtype": torch.float64, "device": flow.device}
        yy, xx = torch.meshgrid(torch.arange(h, **kw) * step, torch.arange(w, **kw) * step,
                                indexing="ij")
        # normalised coordinates (Hartley): centred, unit half-extent
        cx, cy, s = (w - 1) * step / 2, (h - 1) * step / 2, max(max(w, h) * step / 2, 1.0)
        xn, yn = (xx.flatten() - cx) / s, (yy.flatten() - cy) / s  # [P]
        un, vn = xn + f[:, 0].flatten(1) / s, yn + f[:, 1].flatten(1) / s  # [B, P]
        one, zero = torch.ones_like(un), torch.zeros_like(un)
        xb, yb = xn.expand_as(un), yn.expand_as(un)
        rows_u = torch.stack([xb, yb, one, zero, zero, zero, -xb * un, -yb * un], -1)
        rows_v = torch.stack([zero, zero, zero, xb, yb, one, -xb * vn, -yb * vn], -1)
        ok = w0.sum(1) >= FIT_MIN_WEIGHT
        # the first round's weights: Cauchy weights of each sample's distance from the
        # samples' median flow. A least-squares start is pulled toward an object that moves
        # on its own, and the reweighting can then settle on the object
        fx, fy = f[:, 0].flatten(1), f[:, 1].flatten(1)
        counted = w0 > 0
        mx = torch.where(counted, fx, torch.nan).nanmedian(1, keepdim=True).values
        my = torch.where(counted, fy, torch.nan).nanmedian(1, keepdim=True).values
        spread = torch.hypot(fx - mx, fy - my).nan_to_num(0.0)
        start = w0 / (1.0 + (spread / (FIT_START_SCALE * scale)) ** 2)

        def irls(params: int) -> tuple[Tensor, Tensor]:
            """The fit with the first ``params`` unknowns (6: affine), and its robust cost."""
            ru, rv = rows_u[..., :params], rows_v[..., :params]
            wt, eye = start, torch.eye(params, **kw)
            for _ in range(FIT_ROUNDS):
                wu, wv = ru * wt[..., None], rv * wt[..., None]
                lhs = wu.transpose(1, 2) @ ru + wv.transpose(1, 2) @ rv + 1e-9 * eye
                rhs = wu.transpose(1, 2) @ un[..., None] + wv.transpose(1, 2) @ vn[..., None]
                theta = torch.linalg.solve(lhs, rhs)[..., 0]  # [B, params]
                theta = torch.cat([theta, torch.zeros_like(theta[:, :8 - params]),
                                   torch.ones_like(theta[:, :1])], 1)
                norm = theta.view(b, 3, 3)
                q = norm @ torch.stack([xb, yb, one], 1)  # [B, 3, P]
                residual = torch.hypot(q[:, 0] / q[:, 2] - un, q[:, 1] / q[:, 2] - vn) * s
                wt = w0 / (1.0 + (residual / scale) ** 2)
            return norm, (w0 * torch.log1p((residual / scale) ** 2)).sum(1)

        # the projective terms only where they explain the flow clearly better (a model
        # choice: on a camera that only moves and turns in its image plane they fit noise)
        affine, cost_affine = irls(6)
        full, cost_full = irls(8)
        norm = torch.where((cost_full < PROJECTIVE_GAIN * cost_affine)[:, None, None], full, affine)
        t = torch.tensor([[1 / s, 0.0, -cx / s], [0.0, 1 / s, -cy / s], [0.0, 0.0, 1.0]], **kw)
        t_inv = torch.tensor([[s, 0.0, cx], [0.0, s, cy], [0.0, 0.0, 1.0]], **kw)
        hom = t_inv @ norm @ t
        hom = hom / hom[:, 2:, 2:]
        corners = torch.tensor([[0.0, 0.0, 1.0], [w * step, 0.0, 1.0], [0.0, h * step, 1.0],
                                [w * step, h * step, 1.0]], **kw)
        den = hom[:, 2] @ corners.T  # [B, 4]
        ok = ok & (den > 0.5).all(1) & (den < 2.0).all(1) & torch.isfinite(hom).flatten(1).all(1)
        hom = torch.where(ok[:, None, None], hom, torch.eye(3, **kw))
        return hom.to(_at_least_float32(flow.dtype))


def fit_motions(ref: Tensor, ref_to: list[Tensor], grid: int = 1,
                frames: list[Tensor | None] | None = None, gains: Tensor | None = None,
                small: list[Tensor] | None = None, offsets: list[int] | None = None) -> Tensor:
    """Homographies (B, M, 3, 3) fitted to the reference's flows to M frames over the whole
    frame, where the reference is well exposed (its :func:`~hdrnet.models.unseen.unseen_mask`
    on the flow grid below :data:`FIT_CLIPPED_MAX`), each then refined on the images
    (:func:`~hdrnet.models.alignment.align_homography`) where ``frames`` are given.

    Args:
        ref: (B, 3, H, W) the reference's linear values.
        ref_to: M flows (B, 2, H, W) from the reference.
        grid: the flow grid's pixels (the samples are FIT_STEP of them apart).
        frames: the M frames' linear values (B, 3, H, W), None where nothing is to refine
            (the reference itself, whose motion is then the identity).
        gains: (B, M) each frame's exposure ratio to the reference, 2^(EV_ref - EV).
        small: the reference (first) and ``frames`` (None kept) already area-downsampled to
            the flow grid (:func:`~hdrnet.models.unseen.downsampled`), if the caller has them.
        offsets: each frame's distance in frames from the reference (negative: before it).
            Given with ``frames``, the nearest frames are aligned first, and a frame two or
            more away is aligned again from the adjacent frames' motions continued at
            constant velocity (:func:`constant_velocity`) where one of those matches better
            than its own aligned fit (:func:`~hdrnet.models.alignment.best_start`): its flow
            spans twice the motion and more, and is often wrong as a whole where the
            adjacent ones are right.
    """
    with torch.no_grad():
        lo = small[0] if small is not None else downsampled((ref,), grid)[0]
        ones = torch.ones(ref.shape[0], dtype=ref.dtype, device=ref.device)
        clipped = unseen_mask(lo, ones)
        weight = (clipped[..., ::FIT_STEP, ::FIT_STEP] < FIT_CLIPPED_MAX).to(ref.dtype)
        step = FIT_STEP * grid
        identity = torch.eye(3, dtype=_at_least_float32(ref.dtype),
                             device=ref.device).expand(ref.shape[0], 3, 3)
        homs = [identity if frames is not None and frames[i] is None else
                fit_homography(f[..., ::step, ::step][..., :weight.shape[-2], :weight.shape[-1]],
                               weight, step, FIT_SCALE * grid) for i, f in enumerate(ref_to)]
        if frames is not None:
            src, blur = _luma_code(lo), ALIGN_BLUR / grid
            well = ((clipped < FIT_CLIPPED_MAX) & (src > ALIGN_DARK)).to(lo.dtype)
            order = list(range(len(frames)))
            if offsets is not None:  # nearest first: the far frames' starts use them
                order.sort(key=lambda i: abs(offsets[i]))
            for i in order:
                if frames[i] is None:
                    continue
                there = small[1 + i] if small is not None else downsampled((frames[i],), grid)[0]
                dst = _luma_code(there * gains[:, i].view(-1, 1, 1, 1))
                mask = well * (1.0 - unseen_mask(there, ones))
                aligned = align_homography(src, dst, _on_grid(homs[i], grid), mask, blur=blur)
                continued = (constant_velocity(homs, offsets, i)
                             if offsets is not None and abs(offsets[i]) >= 2 else [])
                if continued:  # aligned again from a continued motion that matches better
                    best = best_start(src, dst, [aligned] + [_on_grid(h, grid) for h in continued],
                                      mask, margin=CONTINUE_MARGIN, blur=blur)
                    redo = (best != aligned).flatten(1).any(1)  # [B]
                    if bool(redo.any()):
                        aligned = torch.where(redo[:, None, None],
                                              align_homography(src, dst, best, mask, blur=blur), aligned)
                homs[i] = _on_grid(aligned, grid, inverse=True)
        return torch.stack(homs, 1)


def neighbour_pair(ref: Tensor, lin_a: Tensor, lin_b: Tensor, motion_a: Tensor,
                   motion_b: Tensor, grid: int, gains: tuple[Tensor, Tensor],
                   offsets: tuple[int, int] = (-1, 1)) -> tuple[Tensor, Tensor]:
    """The fits ref->a, ref->b (B, 3, 3, frame pixels) of a missing exposure whose neighbours
    lie ``offsets`` = (d_a, d_b) frames from the reference, replaced per row by the motion
    between the neighbours divided at the reference where that makes them agree better, by
    :data:`NEIGHBOUR_MARGIN`, over the pixels the reference clips (:func:`_agreement`, both
    warps inside the frame), and matches the reference where it is well exposed
    (:func:`~hdrnet.models.alignment.robust_costs`) no worse by more than that fraction:
    agreement cannot tell where a pair places the reference. The neighbours share one
    exposure and see what the reference cannot, so their motion a->b is posed over the whole
    frame: aligned on the images from the fits' own b-after-inverse-a (where a is well exposed
    and b not clipped); a camera that keeps its velocity moves the reference to b by its power
    d_b / (d_b - d_a) (:func:`~hdrnet.models.homography.homography_power`) and to a by the
    inverse of its power -d_a / (d_b - d_a). ``ref``, ``lin_a``, ``lin_b``: (B, 3, h, w)
    linear on the flow grid (``grid`` frame px); ``gains``: (B,) the neighbours' exposure
    ratios to the reference."""
    with torch.no_grad():
        ones = torch.ones(ref.shape[0], dtype=ref.dtype, device=ref.device)
        src, dst, blur = _luma_code(lin_a), _luma_code(lin_b), ALIGN_BLUR / grid
        weight = (((unseen_mask(lin_a, ones) < FIT_CLIPPED_MAX) & (src > ALIGN_DARK)).to(src.dtype)
                  * (1.0 - unseen_mask(lin_b, ones)))
        start = _on_grid(motion_b @ inverse_homography(motion_a), grid)
        a_to_b = _on_grid(align_homography(src, dst, start, weight, blur=blur), grid, inverse=True)
        (d_a, d_b), size, fits = offsets, (ref.shape[-2] * grid, ref.shape[-1] * grid), (motion_a, motion_b)
        pair = (inverse_homography(homography_power(a_to_b, -d_a / (d_b - d_a), size)),
                homography_power(a_to_b, d_b / (d_b - d_a), size))
        small = tuple(ref.shape[-2:])
        old_err, new_err, clipped, oof_a, oof_b = _agreement((ref, lin_a, lin_b), *(
            tuple(motion_field(_on_grid(m, grid), small).to(ref.dtype) for m in ms)
            for ms in (fits, pair)), blur=blur)
        seen = ((clipped > 0.5) & (oof_a < 0.5) & (oof_b < 0.5)).to(ref.dtype)
        old_sum, new_sum = (old_err * seen).flatten(1).sum(1), (new_err * seen).flatten(1).sum(1)
        pick = new_sum < (1.0 - NEIGHBOUR_MARGIN) * old_sum  # [B]; nothing seen: the fits stay
        ref_code = _luma_code(ref)
        well = ((clipped < FIT_CLIPPED_MAX) & (ref_code > ALIGN_DARK)).to(ref.dtype)
        for lin, gain, old, new in zip((lin_a, lin_b), gains, fits, pair):
            costs = robust_costs(ref_code, _luma_code(lin * gain.view(-1, 1, 1, 1)),
                                 [_on_grid(old, grid), _on_grid(new, grid)],
                                 well * (1.0 - unseen_mask(lin, ones)), blur=blur)
            pick = pick & (costs[:, 1] <= (1.0 + NEIGHBOUR_MARGIN) * costs[:, 0])
        return tuple(torch.where(pick[:, None, None], new.to(old.dtype), old)
                     for old, new in zip(fits, pair))


def window_motions(lin: list[Tensor], ev: Tensor, ref_to: list[Tensor], grid: int,
                   groups: tuple[list[int], list[int]], neighbour_motion: bool = True
                   ) -> tuple[Tensor, Tensor]:
    """A window's homographies (B, N, 3, 3), fitted to the reference's flows over the whole
    frame and refined on the images (:func:`fit_motions`), and their trust (B, K-1) per
    missing exposure (:func:`motion_trust`).

    Args:
        lin: the N frames' linear values (B, 3, H, W), the reference in the middle.
        ev: (B, N) their exposures.
        ref_to: the N flows (B, 2, H, W) from the reference (its own, zero, included).
        grid: the flow grid's pixels.
        groups: the window positions (a, b) of each missing exposure's two neighbours.
        neighbour_motion: where those lie on both sides of the reference, the fits may give
            way to the motion between them, divided at the reference (:func:`neighbour_pair`).
    """
    c = len(lin) // 2
    gains = torch.exp2(ev[:, c:c + 1] - ev).to(lin[c].dtype)
    small = downsampled(tuple(lin), grid)  # every frame once on the flow grid
    others = [x if i != c else None for i, x in enumerate(lin)]
    motion = fit_motions(lin[c], ref_to, grid, others, gains,
                         [small[c]] + [x if i != c else None for i, x in enumerate(small)],
                         offsets=[i - c for i in range(len(lin))])
    for i, j in zip(*groups):  # a missing exposure's neighbours on both sides of the reference
        if neighbour_motion and i < c < j:
            motion[:, i], motion[:, j] = neighbour_pair(
                small[c], small[i], small[j], motion[:, i], motion[:, j], grid,
                (gains[:, i], gains[:, j]), (i - c, j - c))
    trust = [motion_trust(lin[c], lin[i], lin[j], (ref_to[i], ref_to[j]), motion[:, i],
                          motion[:, j], grid, (small[c], small[i], small[j]),
                          TRUST_TOLERANCE if abs(i - c) == abs(j - c) == 1 else 0.0)
             for i, j in zip(*groups)]
    return motion, torch.stack(trust, 1)


def _luma_code(lin: Tensor) -> Tensor:
    """(B, 1, h, w): the canonical code of the mean of linear values over channels."""
    return CANONICAL.forward(lin.mean(1, keepdim=True).clamp(0.0, 1.0)).float()


def with_global_candidate(imgs: Tensor, flow: Tensor) -> Tensor:
    """``flow`` replaced by its own fit (:func:`fit_homography`, every pixel counted, the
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
        motion = fit_homography(samples, torch.ones_like(samples[:, :1]), FIT_STEP, FIT_SCALE)
        fit = motion_field(motion, tuple(found.shape[-2:])).to(found.dtype)
        chosen = select_flows(imgs, [found, fit])
    return flow + (chosen - found)  # gradients reach the flow it started from


def _agreement(small: tuple[Tensor, Tensor, Tensor], own: tuple[Tensor, Tensor],
               fits: tuple[Tensor, Tensor], blur: float) -> tuple[Tensor, ...]:
    """On the flow grid: how well the two neighbours agree warped by the own flows and by the
    fitted fields (box-averaged code differences), the reference's clipped mask, and where
    each fitted warp leaves the frame; all (B, 1, h, w). ``small``: the reference and the two
    neighbours there (linear); ``own``, ``fits``: flows ref->a, ref->b there."""
    small_ref, small_a, small_b = small
    code_a = smoothed(CANONICAL.forward(small_a.clamp(0.0, 1.0)), blur)
    code_b = smoothed(CANONICAL.forward(small_b.clamp(0.0, 1.0)), blur)
    own_err = box_difference(backward_warp(code_a, own[0]), backward_warp(code_b, own[1]))
    fit_err = box_difference(backward_warp(code_a, fits[0]), backward_warp(code_b, fits[1]))
    clipped = unseen_mask(small_ref, torch.ones(small_ref.shape[0], dtype=small_ref.dtype,
                                                device=small_ref.device))
    return own_err, fit_err, clipped, out_of_frame(fits[0]), out_of_frame(fits[1])


def _grid_fields(flows: tuple[Tensor, ...], small: tuple[int, int]) -> tuple[Tensor, ...]:
    """Full-resolution flows resized to the flow grid ``small`` (no gradients)."""
    return tuple(resize_flow(f.detach(), small) for f in flows)


def motion_trust(ref: Tensor, lin_a: Tensor, lin_b: Tensor, own: tuple[Tensor, Tensor],
                 motion_a: Tensor, motion_b: Tensor, scale: int = 1,
                 small_images: tuple[Tensor, Tensor, Tensor] | None = None,
                 tolerance: float = TRUST_TOLERANCE) -> Tensor:
    """(B,) the share of the reference's clipped pixels that both neighbours see where they
    agree with the fitted pair at least as well as with the own flows (within ``tolerance``),
    and well (the test of :func:`fill_global_motion` with a margin of minus that tolerance); 0
    where there is no such pixel. Over the whole frame, before any tiling:
    :func:`fill_global_motion` fills the band only one neighbour sees where this is at least
    :data:`TRUST_MIN`.

    Args:
        ref, lin_a, lin_b: (B, 3, H, W) linear values of the reference and the two neighbours.
        own: the flows ref->a and ref->b, each (B, 2, H, W).
        motion_a, motion_b: (B, 3, 3) the homographies fitted to them.
        scale: the flow grid's pixels.
        small_images: ``ref``, ``lin_a``, ``lin_b`` already on the flow grid, if the caller
            has them.
        tolerance: how much worse than the own flows the fits may make the neighbours agree
            (:data:`TRUST_TOLERANCE` for adjacent neighbours, 0 for a pair with a far frame).
    """
    small = grid_size(tuple(ref.shape[-2:]), scale)
    with torch.no_grad():
        fits = tuple(motion_field(_on_grid(m, scale), small).to(ref.dtype)
                     for m in (motion_a, motion_b))
        own_err, fit_err, clipped, oof_a, oof_b = _agreement(
            small_images or downsampled((ref, lin_a, lin_b), scale), _grid_fields(own, small),
            fits, ALIGN_BLUR / scale)
        seen = (clipped > 0.5) & (oof_a < 0.5) & (oof_b < 0.5)
        ok = seen & (fit_err <= own_err + tolerance) & (fit_err < AGREE_MAX)
        return ok.flatten(1).sum(1).to(ref.dtype) / seen.flatten(1).sum(1).clamp_min(1)


def fill_global_motion(ref: Tensor, lin_a: Tensor, lin_b: Tensor, flows: tuple[Tensor, ...],
                       motion_a: Tensor, motion_b: Tensor, darker: Tensor, scale: int = 1,
                       small_images: tuple[Tensor, Tensor, Tensor] | None = None,
                       trust: Tensor | None = None, trusted_only: bool = False,
                       gain: Tensor | None = None) -> tuple[Tensor, ...]:
    """The reference's flows and its neighbours' backward flows with the fitted hypothesis
    where the neighbours pick it (module docstring).

    Args:
        ref, lin_a, lin_b: (B, 3, H, W) linear values of the reference and the two neighbours
            of one missing exposure.
        flows: (ref->a, ref->b, a->ref, b->ref), each (B, 2, H, W).
        motion_a, motion_b: (B, 3, 3) homographies fitted to ref->a and ref->b, in this
            frame's (or crop's) pixel coordinates (:func:`shift_homography`).
        darker: (B,) bool, the neighbours are darker than the reference (else nothing changes).
        scale: test at 1/scale of the frame (the flow grid) and upsample the masks.
        small_images: ``ref``, ``lin_a``, ``lin_b`` already area-downsampled to 1/scale
            (:func:`~hdrnet.models.unseen.downsampled`), if the caller has them.
        trust: (B,) :func:`motion_trust` of the whole frame; where it reaches
            :data:`TRUST_MIN` the fits also fill the band only one neighbour sees, and (not
            ``trusted_only``) the test's margin is minus :data:`TRUST_TOLERANCE` (None: never).
        trusted_only: the fits fill nothing at all in a row whose ``trust`` is below
            :data:`TRUST_MIN`, or in any row without ``trust`` (for a neighbour two or more
            frames away: module docstring).
        gain: (B,) the neighbours' exposure relative to the reference (2^ΔEV); given, the
            fits replace nothing where they do not clip as the reference clips (module docstring).

    Returns:
        the four flows, replaced where picked.
    """
    earned = None
    if trusted_only:  # no trust given: nothing has earned it
        earned = (trust >= TRUST_MIN) if trust is not None else torch.zeros_like(darker)
        if not bool((earned & darker).any()):  # nothing to fill: the tests below are moot
            return flows
    size = tuple(ref.shape[-2:])
    small = grid_size(size, scale)
    small_images = small_images or downsampled((ref, lin_a, lin_b), scale)
    fa, fb, fa_back, fb_back = flows
    ga, gb = motion_field(motion_a, size).to(fa.dtype), motion_field(motion_b, size).to(fa.dtype)
    with torch.no_grad():
        fits, own = _grid_fields((ga, gb), small), _grid_fields((fa, fb), small)
        own_err, fit_err, clipped, oof_a, oof_b = _agreement(small_images, own, fits, ALIGN_BLUR / scale)
        # tested: both warps inside the frame, the neighbours agree well and better (by MARGIN);
        # in a frame whose fits earned trust (adjacent neighbours), at least as well within
        # TRUST_TOLERANCE: the trust's own test, where the own flows are a fraction of a px off
        margin = MARGIN if trust is None or trusted_only else torch.where(
            (trust >= TRUST_MIN).view(-1, 1, 1, 1), -TRUST_TOLERANCE, MARGIN)
        tested = ((fit_err < own_err - margin) & (fit_err < AGREE_MAX)).to(ref.dtype)
        tested = tested * (1.0 - oof_a) * (1.0 - oof_b)
        if gain is not None:
            warps = [backward_warp(x, f) for x, f in zip(small_images[1:], fits)]
            tested = tested * clip_agreement(small_images[0], warps, gain.clamp_min(1.0))
        if earned is not None:
            tested = tested * earned.to(tested.dtype).view(-1, 1, 1, 1)
        # untestable but trusted: exactly one warp leaves the frame; that neighbour's flow stays
        one_sided = torch.zeros_like(tested, dtype=torch.bool)
        if trust is not None:
            one_sided = ((oof_a > 0.5) ^ (oof_b > 0.5)) & (trust >= TRUST_MIN).view(-1, 1, 1, 1)
        gate = darker.view(-1, 1, 1, 1).to(ref.dtype) * clipped
        pick_a = gate * torch.maximum(tested, one_sided * (1.0 - oof_a))
        pick_b = gate * torch.maximum(tested, one_sided * (1.0 - oof_b))
        if not bool(torch.maximum(pick_a, pick_b).amax() > 0):
            return flows
        ia = motion_field(inverse_homography(motion_a), size).to(fa.dtype)
        ib = motion_field(inverse_homography(motion_b), size).to(fa.dtype)
        # the same pixels on each neighbour's grid: where the inverse motion lands in the pick
        masks = [pick_a, pick_b, backward_warp(pick_a, resize_flow(ia, small)),
                 backward_warp(pick_b, resize_flow(ib, small))]
        if small != size:
            masks = [F.interpolate(m, size=size, mode="bilinear", align_corners=False)
                     for m in masks]
    m_ref_a, m_ref_b, m_a, m_b = masks
    return (torch.lerp(fa, ga, m_ref_a), torch.lerp(fb, gb, m_ref_b),
            torch.lerp(fa_back, ia, m_a), torch.lerp(fb_back, ib, m_b))
