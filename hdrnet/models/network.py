"""The whole graph (seed Fig. 3): flow CNN -> kornia warps -> occlusion masks and fixing ->
refinement of the missing exposure(s) -> merge to HDR. Training, testing and inference all run
this one forward.

Window convention: a sample holds N = 2K - 1 consecutive frames of a K-exposure cycle with the
reference at c = N // 2. The missing exposure at cycle distance d (d = 1..K-1, the exposure of
frame c-d) is seen by the two neighbours c-d and c+K-d; for K = 2 that is (c-1, c+1), for K = 3
(c-1, c+2) and (c-2, c+1).

Canonical codes: the heads see linear values re-encoded by a fixed gamma 2.2 curve, so they work
whatever the camera's response (the caller linearises with the real response).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from hdrnet.cycle import frames_per_sample, group_offsets
from hdrnet.models import unseen
from hdrnet.models.brighter_fits import fit_brighter_flows
from hdrnet.models.candidates import merge_candidates
from hdrnet.models.flow_net import MultiExposureFlowNet
from hdrnet.models.global_motion import fill_global_motion, window_motions, with_global_candidate
from hdrnet.models.heads import MergeHead, RefineHead
from hdrnet.models.hypotheses import FINER_GRID_MIN_SCALE, refine_flows, refine_on_finer_grid, select_flows
from hdrnet.models.inputs import (
    MIN_SIZE,
    Ablation,
    Flows,
    Frames,
    Scales,
    check_window,
    neighbours_to_window,
    window_frame,
    window_group,
    window_length,
)
from hdrnet.models.layers import crop_to, downsample, pad_to_multiple
from hdrnet.models.occlusion import fb_tolerance, fill_occlusions, warp_with_mask
from hdrnet.models.sharp import clipped_weight, sharpen_clipped
from hdrnet.models.unseen import NEIGHBOUR_SEARCH_ROUNDS, downsampled, fill_unseen, unseen_fields
from hdrnet.models.warp import resize_flow
from hdrnet.photometry import CANONICAL, match_gains

__all__ = ["HDRNet", "CANONICAL", "MIN_SIZE", "group_offsets", "Frames", "Flows", "Scales", "Ablation"]

#: run as trained, every part on
NATIVE = Scales()
FULL = Ablation()


def _config_view(key: str, doc: str | None = None) -> property:
    """A read-only view of ``HDRNet.config[key]``."""
    return property(lambda self: self.config[key], doc=doc)


class HDRNet(nn.Module):
    """HDR video reconstruction network for K alternating exposures.

    Args:
        num_exposures: K, the length of the exposure cycle (2 or 3).
        flow_scale: the flow CNN runs at 1/flow_scale of the frame (power of two).
        exposure_matched: True feeds the flow CNN the darker frame gain-matched to the brighter
            one's EV (as current HDR video methods do); False the raw codes, as the seed's does.
        feature_channels, fusion_channels, max_displacement: flow CNN sizes (:class:`MultiExposureFlowNet`).
        head_scale, head_channels: the heads' resolution (1/head_scale) and U-Net widths.
        occlusion_fixing: fill occluded warps from the other neighbour.
        unseen_fill: where the reference is clipped after exposure matching (its flows are
            guesses there), take its flows from the flow between the two same-exposure
            neighbours of each missing exposure (:mod:`hdrnet.models.unseen`).
        refinement: use the learned refinement head (False: its prior, visibility-weighted warps).
        coarse_hypothesis: also run the flow CNN at half its resolution (twice its reach, for
            large motion) and keep, per pixel, the flow whose warp matches better
            (:mod:`hdrnet.models.hypotheses`); no parameters (any weights run with or without it).
        local_search: refine the flow by block matching within ±2 px, coarse to fine, and
            densify it (:func:`hdrnet.models.hypotheses.refine_flows`); no parameters.
        global_motion: homographies fitted to the flows as hypotheses (:mod:`hdrnet.models.global_motion`):
            after the local search, a pair's flow takes its own fit where that matches better;
            where a bright reference clips, its flows take their fits over the whole frame where
            the two darker neighbours agree better with them; a reference's flows to brighter
            adjacent frames take theirs where they match nearly as well (:mod:`~hdrnet.models.brighter_fits`).

    These are the network's configuration (saved with its weights); a call switches parts off
    for itself with ``forward(..., ablation=Ablation(...))``, the learned merge and the sharp
    warps (:mod:`hdrnet.models.sharp`) included, and runs at coarser resolution with
    ``scales=Scales(...)``. No call changes the network.

    Shape:
        forward(Frames(ldr (B, N, 3, H, W) codes, lin (B, N, 3, H, W) linear, ev (B, N)))
        -> dict with ``hdr`` (B, 3, H, W) in EV-0 units and the intermediate results.
    """

    def __init__(
        self,
        num_exposures: int = 2,
        flow_scale: int = 1,
        exposure_matched: bool = True,
        feature_channels: tuple[int, int, int] = (16, 32, 48),
        fusion_channels: tuple[int, int] = (64, 96),
        max_displacement: int = 4,
        head_scale: int = 2,
        head_channels: tuple[int, int, int] = (24, 32, 48),
        occlusion_fixing: bool = True,
        refinement: bool = True,
        unseen_fill: bool = True,
        coarse_hypothesis: bool = True,
        local_search: bool = True,
        global_motion: bool = True,
    ) -> None:
        super().__init__()
        if num_exposures not in (2, 3):
            raise ValueError(f"num_exposures must be 2 or 3, got {num_exposures}")
        if flow_scale < 1 or flow_scale & (flow_scale - 1):
            raise ValueError(f"flow_scale must be a power of two, got {flow_scale}")
        self.config = {
            "num_exposures": int(num_exposures),
            "flow_scale": int(flow_scale),
            "exposure_matched": bool(exposure_matched),
            "feature_channels": [int(c) for c in feature_channels],
            "fusion_channels": [int(c) for c in fusion_channels],
            "max_displacement": int(max_displacement),
            "head_scale": int(head_scale),
            "head_channels": [int(c) for c in head_channels],
            "occlusion_fixing": bool(occlusion_fixing),
            "refinement": bool(refinement),
            "unseen_fill": bool(unseen_fill),
            "coarse_hypothesis": bool(coarse_hypothesis),
            "local_search": bool(local_search),
            "global_motion": bool(global_motion),
        }
        self.flow_net = MultiExposureFlowNet(tuple(feature_channels), tuple(fusion_channels),
                                             max_displacement)
        self.refine = RefineHead(head_scale, tuple(head_channels))
        self.merge = MergeHead(num_exposures, head_scale, tuple(head_channels))

    # ------------------------------------------------------------------ configuration
    # read-only views of ``config`` (saved with the weights): a call changes resolution and
    # parts with ``scales`` / ``ablation``, never the network
    num_exposures = _config_view("num_exposures")
    flow_scale = _config_view("flow_scale", "The flow CNN runs at 1/flow_scale of the frame "
                              "(times ``Scales.flow``).")
    exposure_matched = _config_view("exposure_matched")
    occlusion_fixing = _config_view("occlusion_fixing")
    refinement = _config_view("refinement")
    unseen_fill = _config_view("unseen_fill")
    coarse_hypothesis = _config_view("coarse_hypothesis")
    local_search = _config_view("local_search")
    global_motion = _config_view("global_motion")

    @property
    def frames_per_sample(self) -> int:
        return frames_per_sample(self.num_exposures)

    # ------------------------------------------------------------------ flow
    def flow_image(self, lin: Tensor, ldr: Tensor, gain: Tensor, flow_scale: int,
                   finer: bool = False) -> Tensor:
        """One frame of a pair as the flow CNN sees it, on its input grid: exposure-matched
        (the darker frame gained by ``gain`` (:func:`match_gains`) up to the brighter one's EV
        and clipped, in canonical codes; CNN-only: the raw codes) at full resolution, padded to
        the CNN's stride and box-averaged by ``flow_scale`` (``finer``: by half of it, padded
        alike: its 2x2 means are the grid's). (B, 3, H, W) -> (B, 3, h, w) (or 2h, 2w).

        Exposure matching comes before the averaging: matching the averaged frames instead
        cost 0.5 dB PSNR-T on 720p photo scenes. A frame meets the same gain in several pairs
        (a streaming reconstructor computes it once: ``pair_flows(..., images=...)``)."""
        img = (CANONICAL.forward((lin * gain.view(-1, 1, 1, 1)).clamp(0.0, 1.0))
               if self.exposure_matched else ldr)  # CNN-only: the raw codes
        return downsample(pad_to_multiple(img, self.flow_net.stride * flow_scale)[0],
                          flow_scale // 2 if finer else flow_scale)

    def refines_finer(self, flow_scale: int, ablation: Ablation = FULL) -> bool:
        """Whether a pair's search ends on the grid twice as fine (``flow_image(finer=True)``)."""
        return (self.local_search and ablation.local_search and ablation.finer_grid
                and flow_scale >= FINER_GRID_MIN_SCALE)

    def pair_flows(self, lin_a: Tensor, ev_a: Tensor, ldr_a: Tensor, lin_b: Tensor, ev_b: Tensor,
                   ldr_b: Tensor, *, flow_scale: int | None = None, levels: bool = False,
                   ablation: Ablation = FULL, images: tuple[Tensor, Tensor] | None = None,
                   on_grid: bool = False, rounds: int | None = None
                   ) -> tuple[Tensor, Tensor, list[Tensor]]:
        """Flows a->b and b->a of a pair of frames, in one batched pass (two: coarse hypothesis).

        Args:
            lin_*, ldr_*: (B, 3, H, W) linear values and codes; ev_*: (B,).
            flow_scale: the flow CNN runs at 1/flow_scale of the frame (default: the
                network's own ``flow_scale``).
            levels: also return every pyramid level upsampled to full resolution (for the
                multi-scale flow loss; the levels of the finer hypothesis).
            ablation: ``coarse_hypothesis=False`` runs the CNN at one resolution only,
                ``local_search=False`` keeps its flow as it is.
            images: the pair's :meth:`flow_image` at this ``flow_scale`` (``finer`` if
                :meth:`refines_finer`), if made (then ``lin_*``, ``ldr_*`` give the size).
            on_grid: the flows on the grid they end on, for :meth:`flow_to_frame` (a stream caches them).
            rounds: the local search's rounds before any densification (default its own).

        Returns:
            flow_ab, flow_ba (B, 2, H, W) in pixels; the levels [(2B, 2, H, W)] coarsest first,
            a->b in the first B rows, b->a in the rest (empty unless ``levels``).
        """
        flow_scale = self.flow_scale if flow_scale is None else int(flow_scale)
        size = lin_a.shape[-2:]
        stride = self.flow_net.stride
        finer = self.refines_finer(flow_scale, ablation)
        if images is None:
            gain_a, gain_b = match_gains(ev_a, ev_b)
            images = (self.flow_image(lin_a, ldr_a, gain_a, flow_scale, finer),
                      self.flow_image(lin_b, ldr_b, gain_b, flow_scale, finer))
        small = torch.cat(images, 0)  # [2B, 3, h, w], the flow CNN's input grid (or the finer)
        fine, small = (small, downsample(small, 2)) if finer else (None, small)
        padded = (small.shape[-2] * flow_scale, small.shape[-1] * flow_scale)
        is_dark = torch.cat([ev_a <= ev_b, ev_b < ev_a])
        pyramid = self._flow_pyramid(small, is_dark)
        if self.coarse_hypothesis and ablation.coarse_hypothesis:
            # both hypotheses onto the input grid, chosen there, the choice upsampled to the
            # frame (at flow_scale > 1 the finer flow is thus interpolated twice, ~0.03 px)
            half, _ = pad_to_multiple(small, 2 * stride)
            coarse = self._flow_pyramid(downsample(half, 2), is_dark)[-1]
            chosen = select_flows(small, [
                resize_flow(pyramid[-1], small.shape[-2:]),
                crop_to(resize_flow(coarse, half.shape[-2:]), small.shape[-2:])])
        else:
            chosen = pyramid[-1]  # straight to the frame, one interpolation
        if self.local_search and ablation.local_search:
            off = {**({} if ablation.densify else {"dense": 0}),
                   **({} if ablation.coarse_search else {"levels": 0}),
                   **({} if ablation.propagation else {"steps": ()}),
                   **({} if ablation.variational else {"variational": False}),
                   **({} if rounds is None else {"rounds": rounds})}
            chosen = refine_flows(small, resize_flow(chosen, small.shape[-2:]), **off)
            if self.fits_motion(ablation):
                chosen = with_global_candidate(small, chosen)
            if finer:
                chosen = refine_on_finer_grid(fine, resize_flow(chosen, fine.shape[-2:]))
        flow = chosen if on_grid else self.flow_to_frame(chosen, size, flow_scale)
        full = [crop_to(resize_flow(p, padded), size) for p in pyramid] if levels else []
        b = lin_a.shape[0]
        return flow[:b], flow[b:], full

    def flow_to_frame(self, flow: Tensor, size: tuple[int, int], flow_scale: int) -> Tensor:
        """A flow from ``pair_flows(on_grid=True)`` upsampled to the frame's ``size`` (H, W)."""
        m = self.flow_net.stride * flow_scale
        padded = (-(-size[0] // m) * m, -(-size[1] // m) * m)
        return crop_to(resize_flow(flow, padded), size)

    def _flow_pyramid(self, small: Tensor, is_dark: Tensor) -> list[Tensor]:
        """The flow CNN's pyramid, coarsest first, for a pair stacked as (2B, 3, h, w) (rows a,
        then b; h, w multiples of its stride): each level on its own grid, rows a->b then b->a."""
        feats = self.flow_net.encode(small, is_dark)
        b = small.shape[0] // 2
        swapped = [torch.cat([f[b:], f[:b]], 0) for f in feats]
        return self.flow_net.decode(feats, swapped)

    def fills_unseen(self, ablation: Ablation = FULL, flow_scale: int = 1) -> bool:
        """Whether the unseen fill runs (configured, on, flow grid <= UNSEEN_FILL_MAX_SCALE)."""
        return self.unseen_fill and ablation.unseen_fill and flow_scale <= unseen.UNSEEN_FILL_MAX_SCALE

    def fits_motion(self, ablation: Ablation = FULL) -> bool:  # configured and not switched off
        return self.global_motion and ablation.global_motion

    def window_fits(self, lin: list[Tensor], ev: Tensor, ref_to: list[Tensor], scales: Scales = NATIVE,
                    ablation: Ablation = FULL) -> tuple[list[Tensor], Tensor | None, Tensor | None]:
        """Frames ``lin`` (B, 3, H, W), ``ev`` (B, N), reference flows ``ref_to`` (its own, zero,
        included) -> the flows, those to brighter neighbours with their fits (:func:`fit_brighter_flows`),
        and :func:`window_motions` where a neighbour is darker (else None, None)."""
        if not self.fits_motion(ablation):
            return list(ref_to), None, None
        grid, c = self.flow_scale * scales.flow, len(lin) // 2
        motion, trust = (window_motions(lin, ev, ref_to, grid, self.group_frames(len(lin)),
                                        neighbour_motion=ablation.neighbour_motion)
                         if bool((ev < ev[:, c:c + 1]).any()) else (None, None))
        if ablation.brighter_fits:
            ref_to = fit_brighter_flows(lin, ev, ref_to, grid)
        return list(ref_to), motion, trust

    # ------------------------------------------------------------------ graph
    def forward(self, frames: Frames, flows: Flows | None = None, *, scales: Scales = NATIVE,
                ablation: Ablation = FULL, tile: int | None = None, flow_levels: bool = False,
                intermediates: bool = True) -> dict[str, Tensor | list[Tensor]]:
        """Reconstruct the HDR frame of the reference (window centre).

        Args:
            frames: the window (:class:`Frames`; N = 2K - 1 frames).
            flows: its flows, if already computed (a streaming reconstructor caches them);
                None computes them here in one batched pass of the flow CNN.
            scales: resolution multipliers of the flow CNN and the heads (:class:`Scales`).
            ablation: which parts run (:class:`Ablation`).
            tile: warps, refinement and merge run on tiles of at most this side plus margins
                (:mod:`hdrnet.models.tiling`), so memory is bounded by the tile; then only
                ``hdr`` is returned. None: the whole frame at once.
            flow_levels: also return the flow pyramid (full resolution) for the flow loss.
            intermediates: False returns ``hdr`` alone (and the flow levels if asked), so no
                intermediate result is stacked or kept beyond its last use (inference).

        Returns:
            dict with ``hdr`` (B, 3, H, W) in EV-0 units and the intermediate results of
            :meth:`reconstruct`.
        """
        if not isinstance(frames, Frames):
            raise ValueError(f"forward takes a Frames(ldr, lin, ev) window, got "
                             f"{type(frames).__name__} (hdrnet.models.Frames)")
        levels: dict[str, list[Tensor]] = {}
        if flows is None:
            if frames.ldr is None:
                raise ValueError("frames.ldr is None: the flow CNN needs the codes (pass them or flows)")
            frames = frames.stacked()
            check_window(frames, self.frames_per_sample, self.num_exposures)  # one-line errors
            flows, levels = self.window_flows(frames, scales, ablation, flow_levels)
        elif flow_levels:
            raise ValueError("flow_levels needs the flows computed here (flows=None)")
        if tile is not None:
            from hdrnet.models.tiling import reconstruct_tiled

            out = {"hdr": reconstruct_tiled(self, frames, flows, tile, scales=scales, ablation=ablation)}
        else:
            if intermediates:  # the intermediate results are window tensors
                frames, flows = frames.stacked(codes=False), flows.stacked()
            out = {**self.reconstruct(frames, flows, scales=scales, ablation=ablation,
                                      intermediates=intermediates), **levels}
        return out

    def window_flows(self, frames: Frames, scales: Scales = NATIVE, ablation: Ablation = FULL,
                     levels: bool = False) -> tuple[Flows, dict[str, list[Tensor]]]:
        """All flows of a stacked window in one batched pass of the flow CNN: reference <-> every
        neighbour and (unseen fill) each missing exposure's two same-exposure neighbours, a <-> b.

        Returns:
            the flows, and with ``levels`` the flow pyramid at full resolution, coarsest first,
            as ``flow_levels_ref_to`` / ``flow_levels_to_ref``: [(B, N, 2, H, W)] (else {}).
        """
        ldr, lin, ev = frames.ldr, frames.lin, frames.ev
        b, n = ldr.shape[:2]
        c = n // 2
        others = [i for i in range(n) if i != c]
        m = len(others)

        def rep(x: Tensor) -> Tensor:  # the reference repeated for every neighbour
            return x[:, c].repeat(m, *([1] * (x.ndim - 2)))

        def nbs(x: Tensor) -> Tensor:  # the neighbours stacked along the batch, neighbour-major
            return x[:, others].transpose(0, 1).reshape(m * b, *x.shape[2:])

        flow_scale = self.flow_scale * scales.flow
        f_src_to, f_to_src, pyramid = self.pair_flows(
            *(rep(x) for x in (lin, ev, ldr)), *(nbs(x) for x in (lin, ev, ldr)),
            flow_scale=flow_scale, levels=levels, ablation=ablation)
        between = None
        if self.fills_unseen(ablation, flow_scale):
            ia, ib = self.group_frames(n)
            k = len(ia)
            ab, ba = self.between_flows(*(window_group(x, ia) for x in (lin, ev, ldr)),
                                        *(window_group(x, ib) for x in (lin, ev, ldr)),
                                        flow_scale=flow_scale, ablation=ablation)
            # [kB, 2, H, W] x 2 -> [B, k, 2 (a->b, b->a), 2, H, W]
            between = torch.stack([f.reshape(k, b, 2, *ldr.shape[-2:]) for f in (ab, ba)], 2).transpose(0, 1)
        ref_to, motion, trust = self.window_fits(list(lin.unbind(1)), ev, list(
            neighbours_to_window(f_src_to, m, b).unbind(1)), scales, ablation)
        flows = Flows(torch.stack(ref_to, 1), neighbours_to_window(f_to_src, m, b), between, motion, trust)
        return flows, {} if not levels else {  # rows: ref->neighbours, then neighbours->ref
            "flow_levels_ref_to": [neighbours_to_window(lv[: m * b], m, b) for lv in pyramid],
            "flow_levels_to_ref": [neighbours_to_window(lv[m * b:], m, b) for lv in pyramid],
        }

    def between_flows(self, lin_a: Tensor, ev_a: Tensor, ldr_a: Tensor, lin_b: Tensor,
                      ev_b: Tensor, ldr_b: Tensor, *, flow_scale: int | None = None,
                      images: tuple[Tensor, Tensor] | None = None, on_grid: bool = False,
                      ablation: Ablation = FULL) -> tuple[Tensor, Tensor]:
        """The unseen fill's flows a->b, b->a between a missing exposure's two same-exposure neighbours:
        the CNN with its coarse hypothesis, NEIGHBOUR_SEARCH_ROUNDS search rounds, no densification."""
        once = Ablation(coarse_hypothesis=ablation.coarse_hypothesis, densify=False,
                        variational=ablation.variational, finer_grid=False)
        return self.pair_flows(lin_a, ev_a, ldr_a, lin_b, ev_b, ldr_b, flow_scale=flow_scale,
                               ablation=once, images=images, on_grid=on_grid,
                               rounds=NEIGHBOUR_SEARCH_ROUNDS)[:2]

    def group_frames(self, n: int) -> tuple[list[int], list[int]]:
        """Window positions of the neighbours a, b of each missing exposure d = 1..K-1."""
        c = n // 2
        offsets = group_offsets(self.num_exposures)
        return [c + oa for oa, _ in offsets], [c + ob for _, ob in offsets]

    def reconstruct(self, frames: Frames, flows: Flows, *, scales: Scales = NATIVE,
                    ablation: Ablation = FULL, intermediates: bool = True,
                    noise_map: bool = False) -> dict[str, Tensor]:
        """Warp, fix occlusions, refine, merge and (``ablation.denoise``) filter a window, given
        its flows. Reads the frames' linear values and EVs only (``frames.ldr`` may be None);
        frames and flows stacked or per frame (:mod:`hdrnet.models.inputs`; ``intermediates``
        needs them stacked).

        Returns:
            dict: ``hdr`` (B, 3, H, W); per missing exposure d = 1..K-1: ``missing`` L
            (B, K-1, 3, H, W) canonical codes, ``missing_ev`` (B, K-1), ``ref_matched``
            (B, K-1, 3, H, W) the reference re-exposed to it, ``warped`` (B, K-1, 2, 3, H, W)
            the occlusion-fixed warped neighbours and ``occlusion`` (B, K-1, 2, 1, H, W) their
            masks (canonical codes); the flows ``flow_ref_to``, ``flow_to_ref`` (B, N, 2, H, W)
            after the unseen fill. ``intermediates=False``: ``hdr`` alone, and with ``noise_map``
            the merge's relative noise map ``noise_map`` (tiles: the frame is filtered later).
        """
        lin, ev = frames.lin, frames.ev
        flow_ref_to, flow_to_ref = flows.ref_to, flows.to_ref
        n = window_length(lin)
        c = n // 2
        ref = window_frame(lin, c)  # [B, 3, H, W]
        b = ref.shape[0]
        k = self.num_exposures - 1
        ia, ib = self.group_frames(n)
        grp = window_group  # [B, N, ...] -> [k*B, ...], group-major (no copy for k = 1)

        def rep(x: Tensor) -> Tensor:  # the reference once per group
            return x if k == 1 else x.repeat(k, 1, 1, 1)

        def grp_motion(x: Tensor, idx: list[int]) -> Tensor:  # [B, N, 3, 3] -> [kB, 3, 3]
            return x[:, idx].transpose(0, 1).reshape(len(idx) * b, 3, 3)

        fa, fb = grp(flow_ref_to, ia), grp(flow_ref_to, ib)
        fa_back, fb_back = grp(flow_to_ref, ia), grp(flow_to_ref, ib)
        ev_ref = ev[:, c]
        ev_k = ev[:, ia].transpose(0, 1).reshape(k * b)  # [kB]
        # only darker neighbours see what the clipped reference cannot (brighter ones clip there too)
        darker = ev_k < ev_ref.repeat(k)  # [kB]
        grid, any_darker = self.flow_scale * scales.flow, bool(darker.any())
        fill_unseen_here = flows.between is not None and self.fills_unseen(ablation, grid) and any_darker
        fill_motion_here = flows.motion is not None and self.fits_motion(ablation) and any_darker
        # both fills test on the flow grid: its images, made once
        small = (downsampled((rep(ref), grp(lin, ia), grp(lin, ib)), grid)
                 if fill_unseen_here or fill_motion_here else None)
        if fill_unseen_here:
            between = flows.between.transpose(0, 1).reshape(k * b, 2, 2, *ref.shape[-2:])
            frac = torch.tensor([(c - i) / self.num_exposures for i in ia], dtype=ref.dtype,
                                device=ref.device).repeat_interleave(b)  # d / K per row
            gain = torch.exp2((ev_ref.repeat(k) - ev_k).clamp_min(0.0))  # a, b matched to ref
            subs, (m_ref, m_a, m_b) = unseen_fields(
                rep(ref), grp(lin, ia), grp(lin, ib), between, frac, darker,
                gain, scale=grid, own=(fa, fb), small_images=small)
            fa, fb = fill_unseen(fa, subs[0], m_ref), fill_unseen(fb, subs[1], m_ref)
            fa_back, fb_back = fill_unseen(fa_back, subs[2], m_a), fill_unseen(fb_back, subs[3], m_b)
        if fill_motion_here:  # where the reference clips, each flow's fit where the darker ones agree
            fa, fb, fa_back, fb_back = fill_global_motion(
                rep(ref), grp(lin, ia), grp(lin, ib), (fa, fb, fa_back, fb_back),
                grp_motion(flows.motion, ia), grp_motion(flows.motion, ib), darker,
                scale=grid, small_images=small, trust=None if flows.motion_trust is None
                else flows.motion_trust.transpose(0, 1).reshape(k * b),
                trusted_only=self.num_exposures > 2,  # a neighbour K - 1 >= 2 frames away
                gain=torch.exp2(ev_ref.repeat(k) - ev_k) if ablation.clip_test else None)
        if small is not None and intermediates:  # the filled flows, for the caller (window tensors)
            flow_ref_to, flow_to_ref = flow_ref_to.clone(), flow_to_ref.clone()
            for g, (i, j) in enumerate(zip(ia, ib)):
                rows = slice(g * b, (g + 1) * b)
                flow_ref_to[:, i], flow_ref_to[:, j] = fa[rows], fb[rows]
                flow_to_ref[:, i], flow_to_ref[:, j] = fa_back[rows], fb_back[rows]
        # the neighbours warped onto the reference; occlusion masks on the flow grid (brighter: looser)
        tol = fb_tolerance(darker).to(ref.dtype)
        warp_a, occ_a = warp_with_mask(grp(lin, ia), fa, fa_back, grid, tol)
        warp_b, occ_b = warp_with_mask(grp(lin, ib), fb, fb_back, grid, tol)
        if ablation.sharp_warp and any_darker:  # bicubic where a bright reference clips
            warp_a, warp_b = sharpen_clipped(warp_a, warp_b, grp(lin, ia), grp(lin, ib), fa, fb,
                                             rep(clipped_weight(ref)) * darker.view(-1, 1, 1, 1))
        if self.occlusion_fixing and ablation.occlusion_fixing:
            warp_a, warp_b = fill_occlusions(warp_a, warp_b, occ_a, occ_b)
        else:  # nothing is occluded for the heads either
            occ_a, occ_b = torch.zeros_like(occ_a), torch.zeros_like(occ_b)
        ref_lin = rep(ref)
        gain = torch.exp2(ev_k - ev_ref.repeat(k)).view(-1, 1, 1, 1)
        ref_matched = CANONICAL.forward((ref_lin * gain).clamp(0.0, 1.0))
        code_a, code_b = CANONICAL.forward(warp_a), CANONICAL.forward(warp_b)
        with_map = ablation.noise_map and (ablation.denoise or noise_map)  # what L is made of, for it
        missing = self.refine(ref_matched, code_a, code_b, occ_a, occ_b, ev_k - ev_ref.repeat(k),
                              learned=self.refinement and ablation.refinement,
                              scale=self.refine.scale * scales.heads, weights=with_map)
        missing, made_of = missing if with_map else (missing, None)
        if not intermediates:
            del ref_matched, ref_lin  # the largest inputs of the refinement, not of the merge

        def per_group(x: Tensor) -> Tensor:  # [kB, ...] -> [B, k, ...]
            return x.reshape(k, b, *x.shape[1:]).transpose(0, 1)

        hdr = self.merge_candidates(
            ref, ev_ref, *map(per_group, (missing, code_a, code_b, occ_a, occ_b, ev_k)),
            learned=ablation.learned_merge, scale=self.merge.scale * scales.heads,
            clipped_mean=ablation.clipped_mean, linear=(per_group(warp_a), per_group(warp_b)),
            exposure_weight=ablation.exposure_weight, denoise=ev.amin(1) if ablation.denoise else None,
            noise_map=ablation.noise_map, return_noise=noise_map,
            refine_weights=None if made_of is None else per_group(made_of))
        hdr, rel = hdr if noise_map else (hdr, None)
        if not intermediates:
            return {"hdr": hdr} if rel is None else {"hdr": hdr, "noise_map": rel}
        return {
            "hdr": hdr,
            "missing": per_group(missing),
            "missing_ev": per_group(ev_k),
            "ref_matched": per_group(ref_matched),
            "warped": torch.stack([per_group(code_a), per_group(code_b)], 2),
            "occlusion": torch.stack([per_group(occ_a), per_group(occ_b)], 2),
            "flow_ref_to": flow_ref_to,
            "flow_to_ref": flow_to_ref,
        }

    def merge_candidates(self, *args, **kwargs) -> Tensor | tuple[Tensor, Tensor | None]:
        """:func:`hdrnet.models.candidates.merge_candidates` with this network's merge head."""
        return merge_candidates(self.merge, *args, **kwargs)
