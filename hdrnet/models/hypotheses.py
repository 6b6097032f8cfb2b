"""Flow hypotheses: the flow CNN at its own resolution and at half of it, chosen per pixel,
then refined by a local search.

The CNN's correlation reaches ±``max_displacement`` pixels at 1/8 of its input (±32 px at
full resolution with the default 4), so motion beyond that is out of its reach; run at half
the resolution, it reaches twice as far but resolves less detail. Each pixel keeps the
hypothesis whose warp of the other (exposure-matched) frame matches its own neighbourhood
best: the mean absolute difference of canonical codes over a (2r+1)² box. A tie keeps the
first (finer) hypothesis, so where the frames cannot tell (flat or clipped regions) nothing
changes. The choice is made on the flow CNN's input grid, and the chosen flow is upsampled from
there to full resolution: no full-resolution work is added.

The local search (:func:`refine_flows`) is block matching around the chosen flow, as classical
flow methods end with: every integer shift within ±SEARCH_RADIUS px (±FINE_SEARCH_RADIUS on the
finest grids) is scored by the same
box-averaged error, the best gets a sub-pixel offset from a parabola through its neighbours'
errors, and the shifted flow replaces the old one where it matches better. The CNN's flow is
coarse (its finest level is at half its input, then interpolated) and noisy where the
exposure-matched reference is (a dark frame gained up), which a search over 9×9 boxes averages
out. It has no weights either.

Block matching alone picks every pixel's flow on its own, and where the box error cannot tell
(flat, noisy or clipped regions, or texture along one direction only) it keeps whatever the
CNN or the noise gave. So the search ends as DIS's patch search does, with a densification
(:func:`densify`): each pixel's flow becomes the average of its box's flows weighted by how
sharply each one's error rises off its minimum in the last search round (the weaker axis's
curvature, over the error itself), and one more search round starts from there;
DENSE_ITERATIONS times. All of it runs coarse to fine: first on the grid halved three times
(SEARCH_LEVELS), each level's result starting the next, so fast motion comes
within the rounds' reach.

Block matching still fails over whole regions at fast motion, and averaging does not mend a
region whose flows are all wrong. So the densification rounds also propagate, as DIS's and
PatchMatch's searches do (:func:`propagate`): each pixel tries the flows found a few px away to
its left, right, top and bottom and keeps one that matches better, so a flow found around such
a region spreads into it without being averaged across its edges.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from hdrnet.models.warp import backward_warp, resize_flow

__all__ = ["match_error", "box_difference", "select_flows", "refine_flows", "densify",
           "propagate", "variational_refine", "refine_on_finer_grid"]

#: half side of the box over which the matching error is averaged, in flow-input pixels
SELECT_RADIUS = 4
#: the local search tries every integer shift within ±SEARCH_RADIUS px (per axis) around the
#: flow, in SEARCH_ROUNDS rounds, each around the last one's choice. 12 photo windows at 256²,
#: 2 exposures, PSNR-T (PSNR-L) slow / fast: one round of ±2 px 30.87 (34.70) / 28.06 (29.09) dB,
#: one of ±3 px 30.90 (34.79) / 28.14 (29.32), two of ±2 px 30.96 (34.79) / 28.36 (29.80); at
#: 720p, rounds of ±1 px: (1, 1) 29.93 / 26.71, (1, 1, 1) 29.95 / 26.82 dB PSNR-T
SEARCH_RADIUS = 2
SEARCH_ROUNDS = 2
#: ... except on the finest FINE_SEARCH_GRIDS grids of the coarse-to-fine search (not the
#: coarsest one searched), where the coarser grids' result already lies within a pixel and
#: every round tries ±FINE_SEARCH_RADIUS px: 9 shifts instead of 25, a quarter less time per
#: search. 2 exposures, photo windows, PSNR-T (PSNR-L) slow / fast, ±2 everywhere against
#: this: 256² (12) 31.73 (37.56) / 31.00 (33.83) and 31.73 (37.61) / 30.99 (34.01) dB; 720p
#: (8) 30.78 (36.41) / 30.17 (31.62) and 30.80 (36.39) / 30.20 (31.71); 3 exposures 256²
#: 36.26 / 32.48 and 36.19 / 32.37, 720p 36.86 / 34.23 and 36.85 / 34.19. Only the finest
#: grid at ±1: 256² 31.73 / 30.97; every grid but the coarsest: 256² fast 30.90
FINE_SEARCH_RADIUS = 1
FINE_SEARCH_GRIDS = 2
#: per squared pixel of shift added to a shift's error (mean absolute code difference): where
#: every shift matches about equally (flat, clipped or noisy regions) the search keeps the flow
#: it had. 12 photo windows at 256², 2 exposures: 1e-6 / 1e-3 / 4e-3 gave PSNR-T 30.86 / 30.96 /
#: 31.01 dB slow and 28.37 / 28.36 / 28.18 dB fast
SEARCH_TIE_BREAK = 1e-3
#: densification after the search: rounds of (densify, one search round), the box's half side,
#: and the error added to a flow's own before it divides the curvature (the weight of a flow
#: whose error is low but not sharp stays low). Photo windows, 2 exposures, PSNR-T slow / fast,
#: 256² (12 windows), 720p (8) and 1080p (6): without 31.09 / 28.34, 29.48 / 27.25 and 29.76 /
#: 27.24 dB; 2 rounds 31.22 / 28.57, 29.96 / 27.32 and 30.58 / 27.89; 3 rounds 31.22 / 28.71,
#: 30.04 / 27.42 and 30.75 / 28.15; 4 rounds 31.20 / 28.79 (256²) and 30.86 / 28.28 (1080p).
#: Radius 8 (2 rounds): 31.13 / 28.44 (256²), 30.85 / 28.06 (1080p). Each round costs about
#: 4 % of a 1080p frame. Not run on the unseen fill's neighbour flow (no gain there).
DENSE_ITERATIONS = 3
#: the whole search (rounds and densification) runs first on the grid halved this many times,
#: coarsest first, each level's result upsampled to start the next: a round's ±2 px reach ±4 px
#: of the grid from one halving, ±16 px from three. 2 exposures, photo windows, PSNR-T slow /
#: fast, 256² (12), 720p (8), 1080p (6): no halving 31.22 / 28.71, 30.04 / 27.42 and 30.75 /
#: 28.15 dB; one 31.21 / 29.33, 30.28 / 28.17 and 31.04 / 28.98. Later (one neighbour search
#: round, grid occlusion masks), one / two / three: 256² 31.21 / 29.41, 31.18 / 29.68, 31.16 /
#: 29.74; 720p 30.29 / 28.22, 30.38 / 28.81, 30.40 / 29.15; 1080p 31.06 / 29.05, 31.06 / 29.40,
#: 31.00 / 29.70 (PSNR-L fast 29.98, 30.76, 32.43); 3 exposures 256² 34.91 / 29.24, 34.92 /
#: 29.58, 34.88 / 29.70, 720p 34.62 / 29.63, 34.54 / 30.46, 34.42 / 31.60. The third level
#: trades up to 0.12 dB on slow motion (and 0.1-0.2 dB PSNR-L on fast motion at 256²) for
#: 0.1-1.1 dB PSNR-T on fast motion
SEARCH_LEVELS = 3
#: no level below this many px on its shorter side
SEARCH_MIN_SIDE = 32
DENSE_RADIUS = 4
DENSE_EPS = 0.01
#: propagation (:func:`propagate`), as DIS's and PatchMatch's: each pixel tries the flows found
#: this many grid px away along each axis, both ways, and keeps one that matches better; after
#: every densification of the coarse levels and after the last one on the finest grid. Block
#: matching fails over whole regions at fast motion; started from the true flows, the search
#: without it lost 2 dB PSNR-T on 720p fast windows, and propagation lets the flows found
#: around such a region spread into it without averaging across its edges. 2 exposures, photo
#: windows, PSNR-T: 256² fast (12) without 30.16, (8, 2) after every densification 30.91,
#: (16, 8, 4, 2) 30.98, the same on the coarse levels only and once on the finest grid 30.94
#: (30.96 with the margin below); 720p fast (8) 29.49, 30.21 and 30.14 dB for the last two
PROPAGATION_STEPS = (16, 8, 4, 2)
#: ... and keeps it only where its error is lower by more than this (mean absolute code
#: difference): float rounding, e.g. of warps of a flat or clipped region, is no evidence
PROPAGATION_MARGIN = 1e-6
#: the variational refinement (:func:`variational_refine`) that ends the search on its finest
#: grid, as DIS's ends its patch search: the smoothness weight α² (in squared code values per
#: px of flow), the warps (linearisations) and the Jacobi iterations per warp. 12 photo
#: windows at 256², PSNR-T (PSNR-L) slow / fast, 2 exposures: without 31.73 (37.59) / 31.01
#: (34.20) dB; α² 1e-3 30.71 / 29.92, 1e-2 31.85 / 30.81, 3e-2 32.04 / 30.98, 0.1 32.10 /
#: 30.96, 0.3 32.03 / 30.87 (every pixel refined); 0.1 kept only where it matches better 32.05
#: (37.72) / 31.16 (34.17); 10 iterations instead of 5: 32.09 / 30.87. Kept where better:
#: α² 0.05 32.04 / 31.17, 0.2 32.01 / 31.15; 3 warps 32.04 / 31.18; on every coarse level too
#: 32.07 / 31.12 (PSNR-L fast 33.97); robust (IRLS) data weights 1/sqrt(I_t² + ε²), ε 0.02 /
#: 0.05: 31.92 / 31.08, 31.97 / 31.12
VARIATIONAL_SMOOTHNESS = 0.1
VARIATIONAL_WARPS = 2
VARIATIONAL_ITERATIONS = 5
#: ... and the smoothness term's neighbours weighted by exp(-d / VARIATIONAL_EDGE) of their mean
#: absolute code difference d from the pixel (:func:`_neighbour_weights`). Plain 4-neighbour
#: mean: 32.05 / 31.16 dB PSNR-T slow / fast (above); 0.02: 32.08 / 31.21; 0.05: 32.13 / 31.24;
#: 0.1: 32.12 / 31.23
VARIATIONAL_EDGE = 0.05
#: a flow grid this many times coarser than the frame, or more (1080p and up), ends its search
#: on the grid twice as fine (:func:`refine_on_finer_grid`); not the unseen fill's neighbour
#: flow. 1080p photo windows (6), PSNR-T / PSNR-L, without -> with it (2 x 5 iterations): 2
#: exposures slow 31.59 / 36.56 -> 31.78 / 36.66, fast 31.24 / 35.11 -> 31.45 / 35.16; 3 slow
#: 35.34 / 35.70 -> 36.03 / 36.35 (1 x 3: 36.00 / 36.40; the round alone 35.68 / 36.09), fast
#: 32.39 / 32.77 -> 32.79 / 32.97. All the search on the finer grid: 36.55 / 37.16, 3.7x the time
FINER_GRID_MIN_SCALE = 4
FINER_GRID_WARPS = 1
FINER_GRID_ITERATIONS = 3


def match_error(src: Tensor, dst: Tensor, flow: Tensor, radius: int = SELECT_RADIUS) -> Tensor:
    """Box-averaged photometric error of ``dst`` warped onto ``src`` by ``flow`` (src->dst).

    Args:
        src, dst: (B, C, H, W) images of the same exposure (canonical codes).
        flow: (B, 2, H, W) in pixels of this resolution.

    Returns:
        (B, 1, H, W) mean absolute difference over channels, averaged over the box.
    """
    return box_difference(src, backward_warp(dst, flow), radius)


def box_difference(a: Tensor, b: Tensor, radius: int = SELECT_RADIUS) -> Tensor:
    """Mean absolute difference (B, 1, H, W) of two aligned (B, C, H, W) images over channels,
    averaged over a (2r+1)² box."""
    return _box((a - b).abs().mean(1, keepdim=True), radius)


def _box(err: Tensor, radius: int) -> Tensor:
    """Mean over a (2r+1)² box, edges replicated, as two 1-D passes."""
    if radius == 0:
        return err
    side = 2 * radius + 1
    padded = F.pad(err, (radius,) * 4, mode="replicate")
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


def _box_many(err: Tensor, radius: int, scale: float = 1.0) -> Tensor:
    """:func:`_box` of (B, C, H, W) (times ``scale``) as differences of running sums, one axis
    at a time (:func:`_box_sums`), within 2.5e-6 of it (float32 sums along one row or column).
    For 25 error maps on 1080p's flow grid (2 x 25 x 272 x 480), two threads, glibc tuned as
    the stream tunes it: 21 ms, against 28 ms from replicate-padded copies and 33 ms as
    depthwise convolutions."""
    side = 2 * radius + 1
    if min(err.shape[-2:]) < side + 1:  # too small for the edge formulas: pad instead
        return _box(err, radius) * scale  # (_box returns err itself for radius 0)
    return _box_sums(_box_sums(err, radius, -1), radius, -2).mul_(scale / (side * side))


def _box_sums(x: Tensor, radius: int, dim: int) -> Tensor:
    """Sums over windows of 2r+1 samples along ``dim`` (-1 or -2), edges replicated, from one
    running sum c: c[j + r] - c[j - r - 1] inside; at the edges the window's part beyond the
    edge is that many copies of the edge sample. No padded copy is made."""
    n = x.shape[dim]
    r = radius
    run = x.cumsum(dim)
    out = torch.empty_like(x)
    torch.sub(run.narrow(dim, 2 * r + 1, n - 2 * r - 1), run.narrow(dim, 0, n - 2 * r - 1),
              out=out.narrow(dim, r + 1, n - 2 * r - 1))
    shape = [1] * x.ndim
    shape[dim] = r + 1
    # j = 0..r: c[j + r] plus (r - j) copies of x[0]
    left = torch.arange(r, -1, -1, dtype=x.dtype, device=x.device).view(shape)
    torch.addcmul(run.narrow(dim, r, r + 1), x.narrow(dim, 0, 1), left,
                  out=out.narrow(dim, 0, r + 1))
    # j = n-r..n-1: c[n-1] - c[j - r - 1] plus (j + r - n + 1) copies of x[n-1]
    shape[dim] = r
    right = torch.arange(1, r + 1, dtype=x.dtype, device=x.device).view(shape)
    tail = torch.addcmul(run.narrow(dim, n - 1, 1) - run.narrow(dim, n - 2 * r - 1, r),
                         x.narrow(dim, n - 1, 1), right)
    out.narrow(dim, n - r, r).copy_(tail)
    return out


def _search_error(src: Tensor, dst: Tensor, flow: Tensor, radius: int) -> Tensor:
    """:func:`match_error` with the search's box (:func:`_box_many`)."""
    return _box_many((src - backward_warp(dst, flow)).abs().mean(1, keepdim=True), radius)


def _search_step(src: Tensor, dst: Tensor, flow: Tensor, search: int, radius: int
                 ) -> tuple[Tensor, Tensor, Tensor]:
    """The shift (B, 2, H, W) of ``flow`` among the integers within ±search px (per axis)
    that :func:`match_error` scores best, with a sub-pixel offset (±0.5 px per axis) from a
    parabola through the errors of its neighbours on each axis. Also returns the error of
    ``flow`` itself (B, 1, H, W) and the best shift's confidence for :func:`densify`
    (B, 1, H, W): the parabolas' curvature on the weaker axis over the error plus DENSE_EPS.

    The shifts move ``dst`` warped once by ``flow`` rather than re-warping it: exact for a
    flow that is constant over the box, which a smooth flow nearly is over a few pixels."""
    b, c, h, w = src.shape
    side = 2 * search + 1
    warped = F.pad(backward_warp(dst, flow), (search,) * 4, mode="replicate")
    shifts = [(dx, dy) for dy in range(-search, search + 1) for dx in range(-search, search + 1)]
    # the absolute differences of every shift, summed over channels, written into one
    # (B, side², H, W) buffer for the box filter (no per-shift maps, no concatenation)
    diffs = src.new_empty((b, len(shifts), h, w))
    scratch = torch.empty_like(src)
    for j, (dx, dy) in enumerate(shifts):
        torch.sub(src, warped[..., search + dy: search + dy + h, search + dx: search + dx + w],
                  out=scratch)
        torch.sum(scratch.abs_(), 1, out=diffs[:, j])
    err = _box_many(diffs, radius, 1.0 / c)  # [B, side², H, W], channel means
    err += err.new_tensor([SEARCH_TIE_BREAK * (dx * dx + dy * dy)
                           for dx, dy in shifts]).view(1, -1, 1, 1)
    planes = err.unbind(1)  # argmin over channels as a running minimum (here 7x faster)
    best, low = torch.zeros_like(planes[0], dtype=torch.long), planes[0]
    for j in range(1, len(planes)):
        best = torch.where(planes[j] < low, j, best)  # strict: ties keep the first (argmin's)
        low = torch.minimum(low, planes[j])
    best = best.unsqueeze(1)  # [B, 1, H, W], row-major over (dy, dx)
    iy, ix = best // side, best % side

    def at(y: Tensor, x: Tensor) -> Tensor:  # the error of shift (y, x), clamped to the grid
        return err.gather(1, y.clamp(0, side - 1) * side + x.clamp(0, side - 1))

    e0 = low.unsqueeze(1)
    parts, curves = [], []
    for i, lo, hi in ((ix, at(iy, ix - 1), at(iy, ix + 1)), (iy, at(iy - 1, ix), at(iy + 1, ix))):
        curve = lo + hi - 2.0 * e0  # > 0 at an interior minimum
        offset = (0.5 * (lo - hi) / curve.clamp_min(1e-9)).clamp(-0.5, 0.5)
        inside = (i > 0) & (i < side - 1) & (curve > 1e-9)
        parts.append((i - search).to(flow.dtype) + torch.where(inside, offset, 0.0))
        curves.append(curve)
    # the error's own tie-break term is in e0 and the curves alike (+2e-3 per axis): removed
    sharp = (torch.minimum(*curves) - 2.0 * SEARCH_TIE_BREAK).clamp_min_(0.0)
    return torch.cat(parts, 1), planes[len(planes) // 2].unsqueeze(1), sharp / (e0 + DENSE_EPS)


def densify(flow: Tensor, confidence: Tensor, radius: int = DENSE_RADIUS) -> Tensor:
    """Each pixel's flow replaced by the average over its (2r+1)² box of the flows there,
    weighted by their ``confidence`` (from the search: how sharply the box error rises off its
    minimum on the weaker axis, over the error itself). A flow that sits in a sharp, low
    minimum outweighs one in a flat valley, so flat, clipped or noisy regions take the flow of
    the textured regions around them. Where nothing in the box is confident the flow stays.

    Args:
        flow: (B, 2, h, w); confidence: (B, 1, h, w), >= 0.
    """
    # running sums in float64: confidences span many orders of magnitude, and in float32 a
    # box of near-zero confidence next to a confident stretch of the same row is the small
    # difference of two large sums, whose rounding then divides a weighted flow sum of the same
    # rounding into flows of thousands of pixels (seen on a 4K frame)
    wide = confidence.double()
    total = _box_many(wide, radius)
    mean = (_box_many(wide * flow.double(), radius) / total.clamp_min(1e-12)).to(flow.dtype)
    return torch.where(total > 1e-9, mean, flow)


def _shifted(flow: Tensor, dy: int, dx: int) -> Tensor:
    """``flow`` at p + (dy, dx) for every p, edges replicated."""
    h, w = flow.shape[-2:]
    padded = F.pad(flow, (max(-dx, 0), max(dx, 0), max(-dy, 0), max(dy, 0)), mode="replicate")
    return padded[..., max(dy, 0): max(dy, 0) + h, max(dx, 0): max(dx, 0) + w]


def propagate(src: Tensor, other: Tensor, flow: Tensor, steps: tuple[int, ...] = PROPAGATION_STEPS,
              radius: int = SELECT_RADIUS) -> Tensor:
    """Each pixel's flow replaced by the flow found ``step`` px away (left, right, up, down; for
    each step in turn, largest first) where that one's :func:`match_error` is lower (by more
    than :data:`PROPAGATION_MARGIN`); ties keep the pixel's own.

    Args:
        src: (B, C, h, w) the images the flows start from; other: (B, C, h, w) the images they
            point into; flow: (B, 2, h, w).
    """
    b = flow.shape[0]
    best = _search_error(src, other, flow, radius)
    steps = [s for s in steps if s < min(flow.shape[-2:])]
    if steps:  # the four candidates of a step are scored in one batch
        src4, other4 = src.repeat(4, 1, 1, 1), other.repeat(4, 1, 1, 1)
    for step in steps:
        offsets = ((0, step), (0, -step), (step, 0), (-step, 0))
        cands = torch.cat([_shifted(flow, dy, dx) for dy, dx in offsets], 0)
        errs = _search_error(src4, other4, cands, radius)
        for j in range(len(offsets)):
            e, cand = errs[j * b: (j + 1) * b], cands[j * b: (j + 1) * b]
            better = e < best - PROPAGATION_MARGIN  # ties keep the flow the pixel has
            flow, best = torch.where(better, cand, flow), torch.minimum(e, best)
    return flow


def _search_round(src: Tensor, other: Tensor, flow: Tensor, search: int, radius: int
                  ) -> tuple[Tensor, Tensor]:
    """One round of the local search: the best shift of ``flow`` where it matches better,
    and the best shift's confidence (:func:`_search_step`)."""
    shift, err, confidence = _search_step(src, other, flow, search, radius)
    moved = flow + shift
    return torch.where(_search_error(src, other, moved, radius) < err, moved, flow), confidence


def refine_flows(imgs: Tensor, flow: Tensor, search: int = SEARCH_RADIUS,
                 rounds: int = SEARCH_ROUNDS, radius: int = SELECT_RADIUS,
                 dense: int = DENSE_ITERATIONS, levels: int = SEARCH_LEVELS,
                 steps: tuple[int, ...] = PROPAGATION_STEPS, variational: bool = True) -> Tensor:
    """The local search: rounds of block matching around ``flow``, each keeping the shifted
    flow only where it matches better (as :func:`select_flows`: ties keep the old), then
    ``dense`` rounds of :func:`densify` and :func:`propagate` followed by one more search
    round (on the finest grid propagation only in the last); coarse to fine over ``levels``
    halvings of the grid first (each level's result, upsampled, starts the next), so that its
    rounds reach twice as far per level. The shifts are constants of the graph: training
    gradients pass through to ``flow`` unchanged.

    Args:
        imgs: (2B, 3, h, w) the pair's flow inputs, as for :func:`select_flows`.
        flow: (2B, 2, h, w) on the same grid (a->b rows, then b->a).
        search, rounds, radius, dense, levels, steps: :data:`SEARCH_RADIUS`,
            :data:`SEARCH_ROUNDS`, :data:`SELECT_RADIUS`, :data:`DENSE_ITERATIONS`,
            :data:`SEARCH_LEVELS`, :data:`PROPAGATION_STEPS` (``()``: no propagation);
            ``search`` is the reach of the coarser grids' rounds, the finest
            :data:`FINE_SEARCH_GRIDS` reach at most :data:`FINE_SEARCH_RADIUS`.
        variational: end with :func:`variational_refine` on the finest grid, kept where it
            matches better.

    Returns:
        (2B, 2, h, w) the refined flows.
    """
    start = flow.detach()
    with torch.no_grad():  # the search picks shifts; gradients reach the flow it started from
        src = imgs.detach()
        found = _refine_level(src, start, search, rounds, radius, dense, levels, tuple(steps),
                              depth=0)
        if variational:
            b = src.shape[0] // 2
            other = torch.cat([src[b:], src[:b]], 0)
            found = _where_better(src, other, variational_refine(src, other, found), found, radius)
    return flow + (found - start)


def _where_better(src: Tensor, other: Tensor, new: Tensor, old: Tensor, radius: int) -> Tensor:
    """``new`` where its :func:`_search_error` is lower than ``old``'s (ties keep ``old``)."""
    better = _search_error(src, other, new, radius) < _search_error(src, other, old, radius)
    return torch.where(better, new, old)


def refine_on_finer_grid(imgs: Tensor, flow: Tensor, radius: int = SELECT_RADIUS) -> Tensor:
    """The search's end on the grid twice as fine as the one it ran on: a ±FINE_SEARCH_RADIUS
    px round (:func:`_search_round`), then :func:`variational_refine` (FINER_GRID_WARPS x
    FINER_GRID_ITERATIONS) kept where it matches better: the sub-pixel precision the coarse
    grid lacks at 1080p against DIS, which refines on 1/2 of the frame. Gradients pass through
    to ``flow`` unchanged, as in :func:`refine_flows`.

    Args:
        imgs: (2B, 3, h, w) the pair's flow inputs on the finer grid (a rows, then b rows).
        flow: (2B, 2, h, w) on the same grid (a->b rows, then b->a).
    """
    start = flow.detach()
    b = imgs.shape[0] // 2
    found = []
    with torch.no_grad():  # a direction at a time: half the temporaries (4K: 3.85 -> 3.48 GB)
        for src, other, f in ((imgs[:b], imgs[b:], start[:b]), (imgs[b:], imgs[:b], start[b:])):
            f, _ = _search_round(src, other, f, FINE_SEARCH_RADIUS, radius)
            smooth = variational_refine(src, other, f, warps=FINER_GRID_WARPS,
                                        iterations=FINER_GRID_ITERATIONS)
            found.append(_where_better(src, other, smooth, f, radius))
    return flow + (torch.cat(found, 0) - start)


def _four_neighbours(x: Tensor) -> list[Tensor]:
    """Each pixel's neighbours above, below, left and right of (B, C, H, W), edges replicated."""
    p = F.pad(x, (1, 1, 1, 1), mode="replicate")
    return [p[..., :-2, 1:-1], p[..., 2:, 1:-1], p[..., 1:-1, :-2], p[..., 1:-1, 2:]]


def _neighbour_weights(img: Tensor, edge: float) -> list[Tensor]:
    """Weights (B, 1, H, W) of the four neighbours, summing to 1: exp(-d / edge) of each one's
    mean absolute difference d from the pixel over channels, so the smoothness term pulls a
    flow less towards the other side of an image edge (where a motion boundary may be)."""
    weights = [torch.exp(-(q - img).abs().mean(1, keepdim=True) / edge)
               for q in _four_neighbours(img)]
    total = weights[0] + weights[1] + weights[2] + weights[3]
    return [w / total for w in weights]


def _central_gradients(img: Tensor) -> tuple[Tensor, Tensor]:
    """x and y central differences of (B, C, H, W), one-sided at the edges."""
    px = F.pad(img, (1, 1, 0, 0), mode="replicate")
    py = F.pad(img, (0, 0, 1, 1), mode="replicate")
    return 0.5 * (px[..., 2:] - px[..., :-2]), 0.5 * (py[..., 2:, :] - py[..., :-2, :])


def variational_refine(src: Tensor, other: Tensor, flow: Tensor,
                       alpha2: float = VARIATIONAL_SMOOTHNESS, warps: int = VARIATIONAL_WARPS,
                       iterations: int = VARIATIONAL_ITERATIONS,
                       edge: float = VARIATIONAL_EDGE) -> Tensor:
    """Horn-Schunck refinement of ``flow`` (src -> other), as DIS's variational step ends its
    patch search: ``other`` warped by the flow is linearised (brightness constancy over all
    channels), and the increment d minimises sum_c (I_x d_x + I_y d_y + I_t)² + α² |∇(flow +
    d)|², solved per pixel as a 2x2 system by Jacobi iterations (the neighbours' mean for the
    smoothness term, weighted across ``src``'s edges: :func:`_neighbour_weights`); ``warps``
    times, each around the last result. Where block matching gave
    sub-pixel noise (a dark frame gained up, flat texture), the field becomes smooth where the
    data allow; where the frames cannot tell (clipped or flat), the smoothness term fills in
    from around.

    Args:
        src, other: (B, C, h, w) the images the flows start from and point into (canonical
            codes of one exposure after matching); flow: (B, 2, h, w) in px of this grid.
    """
    weights = _neighbour_weights(src, edge)
    for _ in range(warps):
        warped = backward_warp(other, flow)
        gx, gy = _central_gradients(warped)
        it = warped - src
        jxx, jyy = gx.square().sum(1, keepdim=True), gy.square().sum(1, keepdim=True)
        jxy = (gx * gy).sum(1, keepdim=True)
        bx, by = (gx * it).sum(1, keepdim=True), (gy * it).sum(1, keepdim=True)
        a11, a22 = jxx + alpha2, jyy + alpha2
        det = a11 * a22 - jxy.square()  # > 0: α² > 0 and J is positive semi-definite
        d = torch.zeros_like(flow)
        for _ in range(iterations):
            # the neighbours' increments, on average (weighted across image edges)
            mean = sum(w * f for w, f in zip(weights, _four_neighbours(flow + d))) - flow
            rx, ry = alpha2 * mean[:, :1] - bx, alpha2 * mean[:, 1:] - by
            d = torch.cat([a22 * rx - jxy * ry, a11 * ry - jxy * rx], 1) / det
        flow = flow + d
    return flow


def _refine_level(src: Tensor, flow: Tensor, search: int, rounds: int, radius: int, dense: int,
                  levels: int, steps: tuple[int, ...], depth: int) -> Tensor:
    """:func:`refine_flows` on one grid, ``depth`` halvings below the finest, after its coarser
    levels (while the grid halves evenly and stays at least SEARCH_MIN_SIDE px)."""
    h, w = src.shape[-2:]
    coarsest = not (levels > 0 and h % 2 == 0 and w % 2 == 0 and min(h, w) >= 2 * SEARCH_MIN_SIDE)
    if not coarsest:
        half = F.avg_pool2d(src, 2)
        coarse = _refine_level(half, resize_flow(flow, half.shape[-2:]), search, rounds, radius,
                               dense, levels - 1, steps, depth + 1)
        flow = resize_flow(coarse, (h, w))
    if not coarsest and depth < FINE_SEARCH_GRIDS:
        search = min(search, FINE_SEARCH_RADIUS)
    finest = depth == 0
    b = src.shape[0] // 2
    other = torch.cat([src[b:], src[:b]], 0)
    found, confidence = flow, None
    for _ in range(rounds):
        found, confidence = _search_round(src, other, found, search, radius)
    for i in range(dense):
        if confidence is not None:  # (none before the first search round)
            found = densify(found, confidence)
        if steps and (not finest or i == dense - 1):  # the finest grid's is the costliest
            found = propagate(src, other, found, steps, radius)
        found, confidence = _search_round(src, other, found, search, radius)
    return found
