"""Procedural training samples with exact flow: :class:`SyntheticHDRVideoDataset`."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import torch
from torch import Tensor

from hdrnet.cycle import frames_per_sample
from hdrnet.data.datasets.sample import _check_size, _random_flip_rotate, _SeededDataset, make_sample
from hdrnet.data.synthetic import SceneConfig, generate_clip, random_camera
from hdrnet.data.synthetic.camera import check_noise_scale, draw_noise_scale


class SyntheticHDRVideoDataset(_SeededDataset):
    """Procedural clips (:mod:`hdrnet.data.synthetic`) with exact flow, re-exposed by a random
    camera (:func:`~hdrnet.data.synthetic.random_camera`).

    Args:
        num_samples: dataset length.
        size: (H, W) or one int for square frames.
        exposures: the exposure cycle in EV, K >= 2 distinct values.
        seed: dataset seed (>= 0); sample i comes from ``seed * SEED_STRIDE + i``.
        motion: "slow", "normal", "fast" or pixels per frame (see :class:`SceneConfig`).
        ev_jitter: a per-sample offset ~ U(-ev_jitter, ev_jitter) added to the whole cycle (the
            gaps stay the same).
        augment: random paired flips and quarter turns (quarter turns for square sizes only).
        scene: scene distribution; size and motion above override its own.
        motion_range: if given, (lo, hi) pixels per frame at the motion reference size (256):
            each sample draws its motion uniformly from it, scaled to ``size`` (overrides
            ``motion``).
        phase: the reference's position in the cycle (0 = the first exposure) for every
            sample; None (default) cycles it with the index. Datasets that differ only in
            ``phase`` hold the same scenes, cameras and noise seeds: each scene seen with
            every exposure as the reference.
        noise_scale: a factor on the random camera's shot and read noise levels (the same
            draws: the same scenes and cameras, only less or more noise; 0: noiseless), or a
            ``(lo, hi)`` range: each sample draws its factor log-uniformly from it.

    Example:
        >>> ds = SyntheticHDRVideoDataset(4, size=64)
        >>> ds[0]["ldr"].shape, ds[0]["flow_ref_to"].shape
        (torch.Size([3, 3, 64, 64]), torch.Size([3, 2, 64, 64]))
    """

    def __init__(
        self,
        num_samples: int,
        size: int | Sequence[int] = (256, 256),
        exposures: Sequence[float] = (-2.0, 1.0),
        seed: int = 0,
        motion: str | float = "normal",
        ev_jitter: float = 0.0,
        augment: bool = False,
        scene: SceneConfig | None = None,
        motion_range: tuple[float, float] | None = None,
        phase: int | None = None,
        noise_scale: float | tuple[float, float] = 1.0,
    ) -> None:
        super().__init__(num_samples, exposures, seed)
        self.noise_scale = check_noise_scale(noise_scale)
        if phase is not None and not (isinstance(phase, int) and 0 <= phase < len(self.exposures)):
            raise ValueError(f"phase must be None or 0..{len(self.exposures) - 1}, got {phase!r}")
        self.phase = phase
        if motion_range is not None:
            lo, hi = (float(v) for v in motion_range)
            if not (0.0 <= lo <= hi and math.isfinite(hi)):
                raise ValueError(f"motion_range must be 0 <= lo <= hi, got {motion_range}")
            motion_range = (lo, hi)
        self.motion_range = motion_range
        self.size = _check_size(size)
        if not (ev_jitter >= 0 and math.isfinite(ev_jitter)):
            raise ValueError(f"ev_jitter must be >= 0, got {ev_jitter}")
        self.ev_jitter = float(ev_jitter)
        self.augment = bool(augment)
        self.scene = replace(
            scene if scene is not None else SceneConfig(),
            height=self.size[0],
            width=self.size[1],
            motion=motion,
        )

    @property
    def num_frames(self) -> int:
        return frames_per_sample(self.num_exposures)

    def __getitem__(self, index: int) -> dict[str, Tensor]:
        index = self._check_index(index)
        seed = self.sample_seed(index)
        # two streams from one sample seed: the scene, and everything else
        generator = torch.Generator().manual_seed(2 * seed + 1)
        n, c = self.num_frames, self.num_frames // 2
        scene = self.scene
        if self.motion_range is not None:
            lo, hi = self.motion_range
            u = float(torch.rand((), generator=torch.Generator().manual_seed(2 * seed)))
            scene = replace(scene, motion=(lo + u * (hi - lo)) * scene.size_scale)
        clip = generate_clip(n, seed=2 * seed, config=scene)
        h, w = self.size
        flow_ref_to = torch.zeros(n, 2, h, w)
        flow_to_ref = torch.zeros(n, 2, h, w)
        occ_ref_to = torch.zeros(n, 1, h, w)
        for i in range(n):
            if i == c:
                continue
            flow_ref_to[i], occ_ref_to[i] = clip.flow_occlusion(c, i)
            flow_to_ref[i] = clip.flow(i, c)
        evs, oracle_ev = self._pattern(index, generator, self.ev_jitter, n)
        camera = random_camera(generator, draw_noise_scale(self.noise_scale, seed))
        sample = make_sample(clip.hdr, evs, oracle_ev, camera, generator,
                             (flow_ref_to, flow_to_ref, occ_ref_to))
        if self.augment:
            sample = _random_flip_rotate(sample, generator)
        return sample
