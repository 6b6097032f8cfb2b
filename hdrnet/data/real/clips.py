"""One benchmark clip (frames, their EVs, which frames have their own ground truth) and the
torch dataset of reference windows that every benchmark format shares.

Sample contract (the keys :class:`hdrnet.module.HDRVideoModule`'s test step reads, as in
:mod:`hdrnet.data.datasets`, plus what the evaluation needs), N = 2K - 1 frames:

=================  ============  ==========================================================
key                shape         meaning
=================  ============  ==========================================================
``ldr``            (N, 3, H, W)  code values in [0, 1]
``lin``            (N, 3, H, W)  ``linearize(ldr, response)``
``ev``             (N,)          each frame's EV (stops)
``hdr``            (3, H, W)     ground truth of the reference, EV-0 units (``gt / hdr_scale``)
``gt``             (3, H, W)     the same in the dataset's own units, as stored
``hdr_scale``      ()            dataset units per EV-0 unit: pred_dataset = pred * hdr_scale
``scene``          str           scene name
``frame``          str           the reference frame's file stem
``index``          ()            its index in the clip
``full_window``    () bool       False at a clip's ends, where the window is completed by
                                 :func:`hdrnet.inference.window_indices`
``exposure_type``  str           "low" / "high" (2 exposures), "low" / "mid" / "high" (3)
=================  ============  ==========================================================

The window of reference n is ``window_indices(n, len(clip), K)``: a neighbour outside the
clip is replaced by the nearest frame of the same exposure inside it, the one rule that
``hdrnet reconstruct`` uses too.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from hdrnet.cycle import window_indices
from hdrnet.models.network import MIN_SIZE
from hdrnet.photometry import Response, linearize

__all__ = ["EXPOSURE_TYPES", "MODEL_EXPOSURES", "BenchmarkClip", "BenchmarkWindows",
           "exposure_type"]

#: Names of the reference exposure by its rank in the cycle, darkest first.
EXPOSURE_TYPES = {2: ("low", "high"), 3: ("low", "mid", "high")}
#: Exposure counts hdrnet's networks take (hdrnet.models.HDRNet).
MODEL_EXPOSURES = (2, 3)


def exposure_type(ev: float, cycle: Sequence[float]) -> str:
    """"low", "mid" or "high": the rank of ``ev`` among the cycle's distinct EVs."""
    distinct = sorted(set(float(e) for e in cycle))
    return EXPOSURE_TYPES[len(distinct)][distinct.index(float(ev))]


@dataclass
class BenchmarkClip:
    """A clip of a benchmark: alternating-exposure frames, some with their own ground truth.

    Subclasses read the frames; this class holds the bookkeeping.

    Args:
        scene: the scene's name (results are keyed by it).
        names: each frame's file stem, in clip order.
        evs: each frame's EV.
        response: the camera response that linearises the codes.
        hdr_scale: dataset HDR units per EV-0 unit.
        scored: indices of the frames that have their own ground truth.
        source: the file that defines the clip's exposures (named in errors).
    """

    scene: str
    names: list[str]
    evs: list[float]
    response: Response
    hdr_scale: float
    scored: list[int]
    source: Path
    unscored: int = field(default=0)

    def __post_init__(self) -> None:
        from hdrnet.io import InputError

        k = self.num_exposures
        if k not in MODEL_EXPOSURES:
            raise InputError(self.source, f"scene {self.scene!r} has {k} distinct exposures "
                                          f"{sorted(set(self.evs))}; hdrnet's models take 2 or 3")
        if len(self.names) < k:
            raise InputError(self.source, f"scene {self.scene!r} has {len(self.names)} frames; "
                                          f"a {k}-exposure clip needs at least {k}")
        for i in range(k, len(self.evs)):
            if self.evs[i] != self.evs[i - k]:
                raise InputError(self.source, f"scene {self.scene!r}: frame {self.names[i]} has "
                                              f"EV {self.evs[i]}, breaking the {k}-exposure cycle")
        if not self.scored:
            raise InputError(self.source, f"scene {self.scene!r} has no frame with its own "
                                          "ground truth HDR")
        if not (self.hdr_scale > 0 and math.isfinite(self.hdr_scale)):
            raise ValueError(f"hdr_scale must be positive, got {self.hdr_scale}")

    @property
    def num_exposures(self) -> int:
        return len(set(self.evs))

    def __len__(self) -> int:
        return len(self.names)

    def read_ldr(self, i: int) -> np.ndarray:  # pragma: no cover - abstract
        """Frame i's codes, float32 (H, W, 3) in [0, 1]."""
        raise NotImplementedError

    def read_gt(self, i: int) -> np.ndarray:  # pragma: no cover - abstract
        """Frame i's ground truth in the dataset's units, float32 (H, W, 3)."""
        raise NotImplementedError

    def gt_path(self, i: int) -> Path:  # pragma: no cover - abstract
        """Where frame i's ground truth comes from (named in errors)."""
        raise NotImplementedError


def _chw(image: np.ndarray) -> Tensor:
    return torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1))).float()


class BenchmarkWindows(Dataset):
    """One sample per scored frame of every clip (keys in the module docstring).

    Args:
        clips: the clips (all with the same exposure count).
        interior_only: score only references whose window is complete without the clip-end
            rule (K-1 real neighbours on each side), as the DeepHDRVideo test scripts do.
        skip_scenes: scenes to leave out (already scored, when resuming).
    """

    def __init__(self, clips: Sequence[BenchmarkClip], interior_only: bool = False,
                 skip_scenes: Sequence[str] = ()) -> None:
        counts = {c.num_exposures for c in clips}
        if len(counts) > 1:
            raise ValueError(f"clips of one dataset must share the exposure count, got {counts}")
        skip = set(skip_scenes)
        self.clips = [c for c in clips if c.scene not in skip]
        self.items: list[tuple[int, int]] = []
        for ci, clip in enumerate(self.clips):
            k = clip.num_exposures
            for n in clip.scored:
                full = k - 1 <= n <= len(clip) - k
                if full or not interior_only:
                    self.items.append((ci, n))

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, j: int) -> dict:
        from hdrnet.io import InputError

        ci, n = self.items[j]
        clip = self.clips[ci]
        k = clip.num_exposures
        idx = window_indices(n, len(clip), k)
        frames = [clip.read_ldr(i) for i in idx]
        size = frames[0].shape[:2]
        for i, f in zip(idx, frames):
            if f.shape[:2] != size:
                raise InputError(clip.source, f"scene {clip.scene!r}: frame {clip.names[i]} is "
                                              f"{f.shape[1]}x{f.shape[0]} but frame "
                                              f"{clip.names[idx[0]]} is {size[1]}x{size[0]}")
        if min(size) < MIN_SIZE:
            raise InputError(clip.source, f"scene {clip.scene!r}: frames are {size[1]}x{size[0]}; "
                                          f"hdrnet needs at least {MIN_SIZE}x{MIN_SIZE}")
        gt = clip.read_gt(n)
        if gt.shape[:2] != size:
            raise InputError(clip.gt_path(n), f"ground truth is {gt.shape[1]}x{gt.shape[0]} but "
                                              f"the frames are {size[1]}x{size[0]}")
        ldr = torch.stack([_chw(f) for f in frames])
        gt_t = _chw(gt)
        return {
            "ldr": ldr,
            "lin": linearize(ldr, clip.response),
            "ev": torch.tensor([clip.evs[i] for i in idx], dtype=torch.float32),
            "hdr": gt_t / clip.hdr_scale,
            "gt": gt_t,
            "hdr_scale": torch.tensor(clip.hdr_scale, dtype=torch.float64),
            "scene": clip.scene,
            "frame": clip.names[n],
            "index": n,
            "full_window": torch.tensor(k - 1 <= n <= len(clip) - k),
            "exposure_type": exposure_type(clip.evs[n], clip.evs[:k]),
        }


class FileClip(BenchmarkClip):
    """A clip of LDR frame files (PNG/TIFF/JPEG) with ground truth files (.hdr or .exr).

    Args:
        frame_paths: each frame's file, in clip order.
        gt_paths: frame index -> its own ground-truth file (the scored frames).
        **kwargs: the :class:`BenchmarkClip` fields other than ``names`` and ``scored``.
    """

    def __init__(self, frame_paths: Sequence[Path], gt_paths: dict[int, Path], **kwargs) -> None:
        self.frame_paths = [Path(p) for p in frame_paths]
        self.gt_paths = {int(i): Path(p) for i, p in gt_paths.items()}
        super().__init__(names=[p.stem for p in self.frame_paths],
                         scored=sorted(self.gt_paths), **kwargs)

    def read_ldr(self, i: int) -> np.ndarray:
        from hdrnet.io import read_ldr

        return read_ldr(self.frame_paths[i])[0]

    def read_gt(self, i: int) -> np.ndarray:
        return read_hdr_file(self.gt_paths[i])

    def gt_path(self, i: int) -> Path:
        return self.gt_paths[i]


def read_hdr_file(path: Path) -> np.ndarray:
    """A ground-truth HDR file: Radiance ``.hdr`` or OpenEXR, float32 (H, W, 3)."""
    from hdrnet.io import read_exr, read_hdr

    if path.suffix.lower() == ".exr":
        return read_exr(path)[0]
    return read_hdr(path)


def read_list(path: Path, what: str) -> list[list[str]]:
    """Whitespace-separated tokens of each non-empty line of a list file (``#`` comments).

    Raises:
        InputError: the file is missing or empty.
    """
    from hdrnet.io import InputError

    if not path.is_file():
        raise InputError(path, f"no such file ({what})")
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror or exc})") from None
    rows = [line.split("#", 1)[0].split() for line in text.splitlines()]
    rows = [r for r in rows if r]
    if not rows:
        raise InputError(path, f"is empty ({what})")
    return rows


def require_file(path: Path, listed_in: Path) -> Path:
    """``path`` if it is a file, else one clear line naming it and the list that named it."""
    from hdrnet.io import InputError

    if not path.is_file():
        raise InputError(path, f"missing (listed in {listed_in})")
    return path
