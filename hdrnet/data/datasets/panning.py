"""Samples of a panning camera: :class:`PanningHDRVideoDataset`.

A pinhole camera turns about its vertical axis, at a constant rate, in front of a wide static
HDR scene (one frame of a procedural scene, :mod:`hdrnet.data.synthetic`, rendered wider than
the frame and taken as the image plane of the reference's view). A turning camera moves the
image by a homography, H_t = K R(t) K^-1, which no similarity or affine motion matches away
from the frame centre: this is the motion of a panning shot, which the layered clips
(similarity motion) do not have. The flows are exact (analytic, up to bilinear sampling of the
scene); a pixel is occluded only where its ray leaves the frame.

``moving_object=True`` adds what a panning shot of a street or a room usually holds: one
object that moves across the frame on its own (a procedural foreground layer,
:func:`~hdrnet.data.synthetic.generate_clip` with one layer, at about the pan's speed in pixels
per frame but in its own direction), pasted over the panned scene. Its pixels take its own
exact flows, and the scene's pixels it covers in a frame are occluded there.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import torch
import torch.nn.functional as F
from torch import Tensor

from hdrnet.cycle import frames_per_sample
from hdrnet.data.datasets.sample import _check_size, _SeededDataset, make_sample
from hdrnet.data.synthetic import SceneConfig, generate_clip, random_camera
from hdrnet.data.synthetic.camera import check_noise_scale, draw_noise_scale
from hdrnet.models.warp import backward_warp

__all__ = ["PanningHDRVideoDataset", "turning_homography"]

#: horizontal field of view of the camera (degrees)
FIELD_OF_VIEW = 60.0
#: the moving object's radius range, as a fraction of the frame's shorter side (a person or a
#: car in a panning shot; the layered clips' objects are drawn from 0.08-0.3)
OBJECT_RADIUS = (0.15, 0.3)
#: the object's rendered edge ramp (px): hard, so that the pixels its label marks are the
#: object's alone (an anti-aliased rim would carry its clip's own background along)
OBJECT_EDGE = 1e-3
#: Every view samples the wide scene alike: each pixel is the mean of bilinear samples at these
#: offsets (px, per axis) from its centre, which blurs it by nearly the same amount whatever
#: its sub-pixel position (a per-axis variance of 0.19-0.25 px², where one bilinear sample
#: gives 0-0.25), as a lens blurs every frame of a real pan alike; and the scene lies at a
#: sub-pixel offset from the views drawn per sample from U(0, 1)² px (its own random stream:
#: this multiplier on the sample seed). Until git 7749eb5 each pixel was one bilinear sample
#: and the reference view sampled the scene at its own pixels, so the reference had 19-71 %
#: more high-frequency energy than its neighbours in every window (12 windows at 128x192,
#: pans of 1-6 px per frame) and no warp of a neighbour could match its detail
#: (docs/quality_history.md, "Pans whose every view samples the scene alike")
SUPERSAMPLE = (-0.25, 0.25)
SCENE_PHASE_STREAM = 7919


def turning_homography(angle: float, focal: float, centre: tuple[float, float]) -> Tensor:
    """(3, 3) float64: a pixel of the view turned by ``angle`` (radians, about the vertical
    axis) -> the pixel of the unturned view that sees the same ray (K R K^-1)."""
    k = torch.tensor([[focal, 0.0, centre[0]], [0.0, focal, centre[1]], [0.0, 0.0, 1.0]],
                     dtype=torch.float64)
    cos, sin = math.cos(angle), math.sin(angle)
    rot = torch.tensor([[cos, 0.0, sin], [0.0, 1.0, 0.0], [-sin, 0.0, cos]], dtype=torch.float64)
    return k @ rot @ torch.linalg.inv(k)


def _apply(hom: Tensor, size: tuple[int, int], offset: tuple[float, float] = (0.0, 0.0)
           ) -> Tensor:
    """(2, H, W) float64: where ``hom`` maps every pixel (x, y) of a frame of ``size``, or
    the point ``offset`` (dx, dy) px from each."""
    h, w = size
    yy, xx = torch.meshgrid(torch.arange(h, dtype=torch.float64) + offset[1],
                            torch.arange(w, dtype=torch.float64) + offset[0], indexing="ij")
    q = torch.einsum("ij,jhw->ihw", hom, torch.stack([xx, yy, torch.ones_like(xx)]))
    return q[:2] / q[2:]


class PanningHDRVideoDataset(_SeededDataset):
    """A panning camera over a wide static procedural scene, re-exposed by a random camera.

    Args:
        num_samples: number of samples.
        size: (H, W) or an int for square frames.
        exposures: the EV cycle, e.g. (-2, 1).
        seed: dataset seed (see :class:`~hdrnet.data.datasets.SyntheticHDRVideoDataset`).
        pan: the image motion at the frame centre, pixels per frame (the turn rate).
        scene: the scene distribution (its size and motion are set here).
        phase: the reference's position in the cycle for every sample (None: cycling).
        pan_range: if given, (lo, hi) pixels per frame at the frame's size: each sample draws
            its turn rate uniformly from it and turns left or right at random (overrides
            ``pan``; for training).
        ev_jitter: a per-sample offset ~ U(-ev_jitter, ev_jitter) of the whole cycle.
        moving_object: one object moving on its own over the panned scene (module docstring).
        noise_scale: a factor on the random camera's shot and read noise levels, or a
            ``(lo, hi)`` range: each sample draws its factor log-uniformly from it.

    Example:
        >>> ds = PanningHDRVideoDataset(1, (64, 96), (-2.0, 1.0), seed=5, pan=4.0)
        >>> ds[0]["ldr"].shape, ds[0]["flow_ref_to"].shape
        (torch.Size([3, 3, 64, 96]), torch.Size([3, 2, 64, 96]))
    """

    def __init__(self, num_samples: int, size: int | Sequence[int], exposures: Sequence[float],
                 seed: int, pan: float = 6.0, scene: SceneConfig | None = None,
                 phase: int | None = None, pan_range: tuple[float, float] | None = None,
                 ev_jitter: float = 0.0, moving_object: bool = False,
                 noise_scale: float | tuple[float, float] = 1.0) -> None:
        super().__init__(num_samples, exposures, seed)
        self.noise_scale = check_noise_scale(noise_scale)
        self.size = _check_size(size)
        limit = self.size[1] / 4
        if not 0.0 <= float(pan) <= limit:
            raise ValueError(f"pan must be in [0, {limit:g}] px per frame, got {pan}")
        if pan_range is not None:
            lo, hi = (float(v) for v in pan_range)
            if not 0.0 <= lo <= hi <= limit:
                raise ValueError(f"pan_range must be 0 <= lo <= hi <= {limit:g} px per frame, "
                                 f"got {pan_range}")
            pan_range = (lo, hi)
        if not (ev_jitter >= 0 and math.isfinite(ev_jitter)):
            raise ValueError(f"ev_jitter must be a finite number >= 0, got {ev_jitter}")
        self.pan_range, self.ev_jitter = pan_range, float(ev_jitter)
        if phase is not None and not (isinstance(phase, int) and 0 <= phase < len(self.exposures)):
            raise ValueError(f"phase must be None or 0..{len(self.exposures) - 1}, got {phase!r}")
        self.pan, self.phase = float(pan), phase
        self.scene = scene if scene is not None else SceneConfig()
        self.moving_object = bool(moving_object)

    def __getitem__(self, index: int) -> dict[str, Tensor]:
        index = self._check_index(index)
        seed = self.sample_seed(index)
        generator = torch.Generator().manual_seed(2 * seed + 1)
        n = frames_per_sample(self.num_exposures)
        hdr_frames, flows = self.render(index)
        evs, oracle_ev = self._pattern(index, generator, self.ev_jitter, n)
        camera = random_camera(generator, draw_noise_scale(self.noise_scale, seed))
        return make_sample(hdr_frames, evs, oracle_ev, camera, generator, flows)

    def render(self, index: int) -> tuple[Tensor, tuple[Tensor, Tensor, Tensor]]:
        """Sample ``index``'s HDR frames (N, 3, H, W) and their exact flows and occlusions
        (``flow_ref_to``, ``flow_to_ref`` (N, 2, H, W), ``occ_ref_to`` (N, 1, H, W)), before
        any camera."""
        seed = self.sample_seed(self._check_index(index))
        n = frames_per_sample(self.num_exposures)
        c = n // 2
        h, w = self.size
        focal = (w / 2) / math.tan(math.radians(FIELD_OF_VIEW / 2))
        centre = ((w - 1) / 2, (h - 1) / 2)
        pan = self.pan
        if self.pan_range is not None:  # drawn from its own stream: the rest stays as it was
            draw = torch.Generator().manual_seed(2 * seed + 2)
            lo, hi = self.pan_range
            pan = (lo + (hi - lo) * float(torch.rand((), generator=draw)))
            pan = pan if float(torch.rand((), generator=draw)) < 0.5 else -pan
        rate = math.atan(pan / focal)  # radians per frame: `pan` px at the centre
        homs = [turning_homography(rate * (i - c), focal, centre) for i in range(n)]
        # every frame's pixels in the reference view's image plane, and a scene that holds them
        where = [_apply(hom, (h, w)) for hom in homs]
        lo = torch.stack([p.amin((1, 2)) for p in where]).amin(0).floor() - 2
        hi = torch.stack([p.amax((1, 2)) for p in where]).amax(0).ceil() + 2
        wide = (int(hi[1] - lo[1]) + 1, int(hi[0] - lo[0]) + 1)  # (H, W) of the scene
        static = replace(self.scene, height=wide[0], width=wide[1], motion=0.0)
        radiance = generate_clip(1, seed=2 * seed, config=static).hdr  # [1, 3, H', W']
        # the scene lies at a sub-pixel offset from every view, the reference's included
        # (SUPERSAMPLE, SCENE_PHASE_STREAM)
        phase = torch.rand(2, dtype=torch.float64, generator=torch.Generator().manual_seed(
            (seed * SCENE_PHASE_STREAM + 1) % 2**63))
        frames = []
        for hom in homs:  # each pixel the mean of SUPERSAMPLE² samples over its area
            total = 0.0
            for dy in SUPERSAMPLE:
                for dx in SUPERSAMPLE:
                    p = _apply(hom, (h, w), (dx, dy))
                    # grid_sample's normalised coordinates over the wide scene (align_corners)
                    gx = (p[0] - lo[0] + phase[0]) / (wide[1] - 1) * 2 - 1
                    gy = (p[1] - lo[1] + phase[1]) / (wide[0] - 1) * 2 - 1
                    grid = torch.stack([gx, gy], -1)[None].float()
                    total = total + F.grid_sample(radiance, grid, mode="bilinear",
                                                  align_corners=True)[0]
            frames.append(total / len(SUPERSAMPLE) ** 2)
        hdr_frames = torch.stack(frames)
        base = torch.stack(torch.meshgrid(torch.arange(h, dtype=torch.float64),
                                          torch.arange(w, dtype=torch.float64),
                                          indexing="ij")[::-1])
        flow_ref_to, flow_to_ref = torch.zeros(n, 2, h, w), torch.zeros(n, 2, h, w)
        occ_ref_to = torch.zeros(n, 1, h, w)
        for i in range(n):
            if i == c:
                continue
            # frame i's pixel q sees the reference's pixel H_i q; the reference's p, frame i's
            # H_i^-1 p
            flow_to_ref[i] = (where[i] - base).float()
            target = _apply(torch.linalg.inv(homs[i]), (h, w))
            flow_ref_to[i] = (target - base).float()
            outside = ((target[0] < 0) | (target[0] > w - 1) | (target[1] < 0)
                       | (target[1] > h - 1))
            occ_ref_to[i, 0] = outside.float()
        if self.moving_object:
            hdr_frames, flow_ref_to, flow_to_ref, occ_ref_to = self._with_object(
                2 * seed + 3, hdr_frames, flow_ref_to, flow_to_ref, occ_ref_to, abs(pan))
        return hdr_frames, (flow_ref_to, flow_to_ref, occ_ref_to)

    def _with_object(self, seed: int, hdr_frames: Tensor, flow_ref_to: Tensor,
                     flow_to_ref: Tensor, occ_ref_to: Tensor, speed: float
                     ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """The frames with one object of a one-layer clip (seed ``seed``, moving about
        ``speed`` px per frame) pasted over them, and the window's flows and occlusions with
        it: the object's own where it is, the scene's elsewhere, occluded where it covers the
        scene's match."""
        n, _, h, w = hdr_frames.shape
        c = n // 2
        config = replace(self.scene, height=h, width=w, num_layers=(1, 1),
                         motion=max(float(speed), 0.5), layer_radius=OBJECT_RADIUS,
                         edge_width=OBJECT_EDGE)
        clip = generate_clip(n, seed=seed, config=config)
        on = clip.labels >= 1  # [N, H, W] the object's pixels
        frames = torch.where(on[:, None], clip.hdr, hdr_frames)
        flow_ref_to, flow_to_ref, occ_ref_to = flow_ref_to.clone(), flow_to_ref.clone(), occ_ref_to.clone()
        for i in range(n):
            if i == c:
                continue
            own, own_occ = clip.flow_occlusion(c, i)
            # the scene's match of a reference pixel that the object covers in frame i
            covered = backward_warp(on[i][None, None].float(), flow_ref_to[i][None])[0] > 0.5
            occ_ref_to[i] = torch.where(on[c], own_occ,
                                        torch.maximum(occ_ref_to[i], covered.float()))
            flow_ref_to[i] = torch.where(on[c], own, flow_ref_to[i])
            flow_to_ref[i] = torch.where(on[i], clip.flow(i, c), flow_to_ref[i])
        return frames, flow_ref_to, flow_to_ref, occ_ref_to
