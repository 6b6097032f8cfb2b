"""EXR sequences (HdM-HDR-2014, LiU HDRv, ...) re-exposed by a camera model for testing.

``root`` holds one folder of EXR frames per sequence (natural sort order), or is one. Frame i
is rendered at EV ``exposures[i % K]`` through ``response`` with ``bits``-bit quantisation and
no noise, so a test set is deterministic. Every frame is its own ground truth (every frame is
scored).

Units: the sources' units are arbitrary, so each sequence is scaled by one factor, from its
first frame: its :data:`~hdrnet.data.datasets.hdr_folder.HDR_PERCENTILE` th percentile (max over
channels) is put at the darkest exposure's saturation point 2^(-EV_min). The ground truth
and the written predictions stay in the EXR's own units (``hdr_scale`` = 1 / factor).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from hdrnet.data.datasets.hdr_folder import HDR_PERCENTILE, _exr_files
from hdrnet.data.real.clips import BenchmarkClip
from hdrnet.photometry import Response, expose, get_response

__all__ = ["ReexposedClip", "exr_clips"]


class ReexposedClip(BenchmarkClip):
    """An EXR sequence rendered into an alternating-exposure clip (module docstring)."""

    def __init__(self, files: Sequence[Path], exposures: Sequence[float], response: Response,
                 bits: int, scene: str) -> None:
        from hdrnet.io import InputError, read_exr

        self.files = list(files)
        self.bits = int(bits)
        first = read_exr(self.files[0])[0]
        level = float(np.percentile(first.max(axis=2), HDR_PERCENTILE))
        if not level > 0:
            raise InputError(self.files[0], "first frame is black; cannot set the exposure")
        self.factor = 2.0 ** (-min(exposures)) / level
        k = len(exposures)
        super().__init__(scene=scene, names=[p.stem for p in self.files],
                         evs=[float(exposures[i % k]) for i in range(len(self.files))],
                         response=response, hdr_scale=1.0 / self.factor,
                         scored=list(range(len(self.files))), source=self.files[0])

    def read_gt(self, i: int) -> np.ndarray:
        from hdrnet.io import read_exr

        return np.maximum(read_exr(self.files[i])[0], 0.0)

    def read_ldr(self, i: int) -> np.ndarray:
        hdr = torch.from_numpy(self.read_gt(i).transpose(2, 0, 1).copy()) * self.factor
        return expose(hdr, self.evs[i], self.response, bits=self.bits).permute(1, 2, 0).numpy()

    def gt_path(self, i: int) -> Path:
        return self.files[i]


def exr_clips(root: str | Path, exposures: Sequence[float] = (-2.0, 1.0),
              response: str | Response = "srgb", bits: int = 8) -> list[ReexposedClip]:
    """The sequences under ``root`` as re-exposed clips.

    Raises:
        InputError: ``root`` missing or with no sequence of at least K EXR frames.
    """
    from hdrnet.io import InputError

    root = Path(root)
    if not root.is_dir():
        raise InputError(root, "no such folder of EXR sequences")
    evs = [float(e) for e in exposures]
    if len(set(evs)) != len(evs) or len(evs) < 2 or not all(math.isfinite(e) for e in evs):
        raise InputError("--exposures", f"must be at least two distinct finite EVs, got {evs}")
    folders = [root] + sorted(p for p in root.iterdir() if p.is_dir() and
                              not p.name.startswith("."))
    clips = [ReexposedClip(files, evs, get_response(response), bits, folder.name)
             for folder in folders if len(files := _exr_files(folder)) >= len(evs)]
    if not clips:
        raise InputError(root, f"holds no sequence of at least {len(evs)} EXR frames (one "
                               "folder of .exr files per sequence)")
    return clips
