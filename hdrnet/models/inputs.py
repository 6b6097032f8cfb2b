"""What the graph takes besides its weights: the frames of a window, optionally their flows, the
resolution the parts run at and which parts run. All are plain values passed to
:meth:`hdrnet.models.HDRNet.forward`; nothing a caller does changes the network itself.

A window holds N = 2K - 1 consecutive frames of a K-exposure cycle with the reference at
N // 2. Per-frame tensors may be given either stacked, (B, N, C, H, W), or as a tuple of the N
(B, C, H, W) tensors: a streaming reconstructor keeps frames and flows per frame, and a tile
then stacks only its crops, so no full-size copy of the window is built.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Sequence

import torch
from torch import Tensor

__all__ = ["Frames", "Flows", "Scales", "Ablation", "Box", "stack_window", "window_frame",
           "window_group", "window_length", "check_window", "neighbours_to_window", "MIN_SIZE"]

PerFrame = Tensor | tuple[Tensor, ...]
#: smallest frame side the graph accepts
MIN_SIZE = 32
#: (y0, y1, x0, x1) of a crop, in pixels
Box = tuple[int, int, int, int]


def stack_window(x: PerFrame, box: Box | None = None) -> Tensor:
    """A window tensor (B, N, C, H, W), or its crop: from the tensor itself, or stacked from
    per-frame (B, C, H, W) tensors along dim 1 (then only the crop is ever copied)."""
    if torch.is_tensor(x):
        if box is None:
            return x
        y0, y1, x0, x1 = box
        return x[..., y0:y1, x0:x1]
    if box is not None:
        y0, y1, x0, x1 = box
        x = tuple(f[..., y0:y1, x0:x1] for f in x)
    return torch.stack(list(x), 1)


def window_frame(x: PerFrame, i: int) -> Tensor:
    """Frame ``i`` (B, C, H, W) of a window, stacked or per frame (a view, never a copy)."""
    return x[:, i] if torch.is_tensor(x) else x[i]


def window_group(x: PerFrame, idx: Sequence[int]) -> Tensor:
    """Frames ``idx`` of a window along the batch, group-major: (len(idx) * B, C, H, W). One
    frame is returned as it is (a view of a stacked window, or the per-frame tensor itself), so
    a 2-exposure stream copies nothing; callers must not write into the result."""
    if len(idx) == 1:
        return window_frame(x, idx[0])
    return torch.cat([window_frame(x, i) for i in idx], 0)


def window_length(x: PerFrame) -> int:
    """N, the frames of a window, stacked or per frame."""
    return x.shape[1] if torch.is_tensor(x) else len(x)


def neighbours_to_window(f: Tensor, m: int, b: int) -> Tensor:
    """[m*B, 2, H, W] neighbour-major flows -> [B, N, 2, H, W] with zero at the reference."""
    c = m // 2
    f = f.reshape(m, b, *f.shape[1:]).transpose(0, 1)
    return torch.cat([f[:, :c], torch.zeros_like(f[:, :1]), f[:, c:]], 1)


def _first(x: PerFrame) -> Tensor:
    return x if torch.is_tensor(x) else x[0]


@dataclass(frozen=True)
class Frames:
    """The frames of a window.

    Attributes:
        ldr: codes in [0, 1], (B, N, 3, H, W) or N x (B, 3, H, W); needed where the flows are
            computed (None where they are given: warps, refinement and merge read ``lin``).
        lin: the codes linearised with the camera's response, same layout.
        ev: (B, N) EVs.
    """

    ldr: PerFrame | None
    lin: PerFrame
    ev: Tensor

    @classmethod
    def of(cls, batch: dict) -> Frames:
        """The ``ldr``, ``lin`` and ``ev`` entries of a data-module batch."""
        return cls(batch["ldr"], batch["lin"], batch["ev"])

    @property
    def size(self) -> tuple[int, int]:
        """(H, W) of the frames."""
        return tuple(_first(self.lin).shape[-2:])

    @property
    def device(self) -> torch.device:
        return _first(self.lin).device

    def stacked(self, box: Box | None = None, codes: bool = True) -> Frames:
        """The same frames as (B, N, 3, H, W) tensors, cropped to ``box`` if given;
        ``codes=False`` leaves the codes out (``ldr`` None: warps, refinement and merge read
        linear values only, so a stream need not copy its codes into a window)."""
        ldr = stack_window(self.ldr, box) if codes and self.ldr is not None else None
        return Frames(ldr, stack_window(self.lin, box), self.ev)


def check_window(frames: Frames, n: int, num_exposures: int) -> None:
    """One-line ValueErrors for a stacked window that does not hold ``n`` frames of
    ``num_exposures`` exposures."""
    ldr, lin, ev = frames.ldr, frames.lin, frames.ev
    if ldr.ndim != 5 or ldr.shape[1] != n or ldr.shape[2] != 3:
        raise ValueError(f"this network takes {n} frames for {num_exposures} exposures: "
                         f"ldr must be (B, {n}, 3, H, W), got {tuple(ldr.shape)}")
    if lin.shape != ldr.shape:
        raise ValueError(f"lin {tuple(lin.shape)} must match ldr {tuple(ldr.shape)}")
    if ev.shape != ldr.shape[:2]:
        raise ValueError(f"ev must be (B, {n}), got {tuple(ev.shape)}")
    if min(ldr.shape[-2:]) < MIN_SIZE:
        raise ValueError(f"frames must be at least {MIN_SIZE}x{MIN_SIZE} px, "
                         f"got {ldr.shape[-1]}x{ldr.shape[-2]}")


@dataclass(frozen=True)
class Flows:
    """Full-resolution flows of a window, in pixels (see :meth:`HDRNet.forward`).

    Attributes:
        ref_to: from the reference to each frame, (B, N, 2, H, W) or N x (B, 2, H, W); zero
            at the reference.
        to_ref: from each frame to the reference, same layout.
        between: (B, K-1, 2, 2, H, W) flows a->b and b->a between the two neighbours of each
            missing exposure, for the unseen fill; None: no fill.
        motion: (B, N, 3, 3) a homography fitted to each reference -> frame flow over the
            whole frame, in the frame's pixel coordinates (the identity at the reference), for
            the global motion hypothesis (:mod:`hdrnet.models.global_motion`); None: none.
        motion_trust: (B, K-1) the fits' :func:`~hdrnet.models.global_motion.motion_trust`
            per missing exposure, over the whole frame; None: the fits never fill where only
            one neighbour sees.
    """

    ref_to: PerFrame
    to_ref: PerFrame
    between: Tensor | None = None
    motion: Tensor | None = None
    motion_trust: Tensor | None = None

    def stacked(self, box: Box | None = None) -> Flows:
        """The same flows as window tensors, cropped to ``box`` if given (the homographies
        then in the crop's coordinates)."""
        between, motion = self.between, self.motion
        if box is not None:
            y0, y1, x0, x1 = box
            if between is not None:
                between = between[..., y0:y1, x0:x1]
            if motion is not None:
                from hdrnet.models.homography import shift_homography

                motion = shift_homography(motion, x0, y0)
        return Flows(stack_window(self.ref_to, box), stack_window(self.to_ref, box), between,
                     motion, self.motion_trust)

    def fields(self) -> Sequence[Tensor]:
        """Every flow field, per frame or stacked (for the largest displacement of a region)."""
        out = [self.ref_to] if torch.is_tensor(self.ref_to) else list(self.ref_to)
        return out + ([self.between] if self.between is not None else [])


class Scales(NamedTuple):
    """Resolution multipliers: the flow CNN runs at 1/(flow_scale * flow) of the frame and the
    heads at 1/(head scale * heads), the network's own scales times these powers of two
    (:func:`hdrnet.inference.auto_scale` picks them per frame size). (1, 1) runs as trained."""

    flow: int = 1
    heads: int = 1


@dataclass(frozen=True)
class Ablation:
    """Which parts of the graph run. False switches a part off for this call; a part that the
    network's configuration leaves out (``HDRNet(unseen_fill=False)``, ...) stays off.

    Attributes:
        unseen_fill: flows of regions the reference cannot see from the neighbours' flow.
        occlusion_fixing: occluded warps filled from the other neighbour.
        refinement: the learned refinement head (off: its prior, visibility-weighted warps).
        learned_merge: the learned merge head (off: its prior, a hat-weighted merge).
        coarse_hypothesis: the flow CNN also at half resolution, chosen per pixel
            (:mod:`hdrnet.models.hypotheses`).
        local_search: the flow refined by block matching around it
            (:func:`hdrnet.models.hypotheses.refine_flows`).
        densify: the local search ends with rounds of confidence-weighted densification
            (:func:`hdrnet.models.hypotheses.densify`), each followed by a search round.
        coarse_search: the local search runs on halved grids first (coarse to fine).
        propagation: the densification rounds also try the flows found a few px away
            (:func:`hdrnet.models.hypotheses.propagate`).
        variational: the local search ends with a variational refinement on its finest grid
            (:func:`hdrnet.models.hypotheses.variational_refine`).
        finer_grid: on large frames (a flow grid at least
            :data:`~hdrnet.models.hypotheses.FINER_GRID_MIN_SCALE` times coarser than the frame)
            the search ends on the grid twice as fine
            (:func:`hdrnet.models.hypotheses.refine_on_finer_grid`).
        global_motion: homographies fitted to the flows as hypotheses: a pair flow's own fit
            as a candidate after the local search, and each reference flow's fit where a bright
            reference is clipped (:mod:`hdrnet.models.global_motion`).
        neighbour_motion: those fits give way to the motion between a missing exposure's two
            neighbours, divided at the reference, where it fits clearly better
            (:func:`hdrnet.models.global_motion.neighbour_pair`).
        brighter_fits: the reference's flows to brighter adjacent frames take their fits
            wherever those match nearly as well (:mod:`hdrnet.models.brighter_fits`).
        sharp_warp: where a bright reference is clipped, its darker neighbours are warped
            bicubically (off: bilinearly everywhere, as the network was trained): see
            :mod:`hdrnet.models.sharp`.
        clipped_mean: where a bright reference is clipped, the merge moves to the mean of each
            darker exposure's two warps where they agree
            (:func:`hdrnet.models.candidates.mean_where_clipped`).
        clip_test: the fits replace a clipped reference's flows only where their warps of the
            darker neighbours clip there too (:func:`hdrnet.models.unseen.clip_agreement`).
        exposure_weight: the merge's prior weighs candidates brighter than the reference up by
            their exposure (:data:`hdrnet.models.candidates.EXPOSURE_WEIGHT`).
        denoise: the merged HDR is filtered by its own noise level (:mod:`hdrnet.models.denoise`).
        noise_map: that noise level, per pixel, follows the merge's weights
            (:data:`hdrnet.models.candidates.NOISE_EV_SLOPE`).
    """

    unseen_fill: bool = True
    occlusion_fixing: bool = True
    refinement: bool = True
    learned_merge: bool = True
    coarse_hypothesis: bool = True
    local_search: bool = True
    densify: bool = True
    coarse_search: bool = True
    propagation: bool = True
    variational: bool = True
    finer_grid: bool = True
    global_motion: bool = True
    neighbour_motion: bool = True
    brighter_fits: bool = True
    sharp_warp: bool = True
    clipped_mean: bool = True
    clip_test: bool = True
    exposure_weight: bool = True
    denoise: bool = True
    noise_map: bool = True
