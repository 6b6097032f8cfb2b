"""Real (or ``hdrnet synth``-written) alternating-exposure LDR clips with HDR ground truth:
:class:`LDRClipDataset`."""

from __future__ import annotations

import os
from pathlib import Path

import natsort
import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from hdrnet.photometry import Response, get_response, linearize


def _is_sequence(folder: Path) -> bool:
    return (folder / "gt").is_dir()


class LDRClipDataset(Dataset):
    """Real (or ``hdrnet synth``-written) alternating-exposure LDR clips with HDR
    ground truth, for evaluation.

    ``root`` is a sequence, or holds sequence sub-folders. A sequence folder has a ``gt/``
    folder of EXRs (one per LDR frame, same stem) and its LDR frames with an exposures sidecar
    either in an ``ldr/`` sub-folder (the layout ``hdrnet synth`` writes) or in the sequence
    folder itself (read with :class:`hdrnet.io.LDRSequence`). Sample j is the window of N frames
    centred on one frame; only frames with N // 2 neighbours on both sides are references, so a
    clip of M frames gives M - N + 1 samples. ``hdr`` is that frame's EXR as stored (EV-0 units).
    No flow (``has_flow`` False, zeros) and no oracle keys.

    Args:
        root: a sequence folder or a folder of them.
        frames_per_sample: N, odd and >= 3.
        response: the camera response used to linearise (spec for
            :func:`hdrnet.photometry.get_response`, or a Response).
        exposures: None (the sidecar), or a cycle spec such as ``"-2,1"`` for every sequence.

    Raises:
        InputError: no sequence, unreadable sidecar, a missing ground-truth EXR.
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        frames_per_sample: int = 3,
        response: str | Response = "srgb",
        exposures: str | None = None,
    ) -> None:
        from hdrnet.io import InputError, LDRSequence

        n = int(frames_per_sample)
        if n < 3 or n % 2 == 0:
            raise ValueError(f"frames_per_sample must be odd and >= 3, got {n}")
        self.num_frames = n
        self.response = get_response(response)
        self.root = Path(root)
        if not self.root.is_dir():
            raise InputError(self.root, "no such folder of LDR clips")
        if _is_sequence(self.root):
            folders = [self.root]
        else:
            folders = natsort.natsorted(
                [p for p in self.root.iterdir() if p.is_dir() and _is_sequence(p)],
                key=lambda p: p.name,
            )
        if not folders:
            raise InputError(self.root, "holds no clip: a clip folder has LDR frames (in it or "
                                        "in ldr/) with an exposures sidecar, and a gt/ folder")
        self.sequences: list[LDRSequence] = []
        self.gt: list[list[Path]] = []
        self._index: list[tuple[int, int]] = []
        for folder in folders:
            ldr_dir = folder / "ldr" if (folder / "ldr").is_dir() else folder
            seq = LDRSequence(ldr_dir, exposures=exposures)
            gts = [folder / "gt" / f"{name}.exr" for name in seq.names]
            missing = [p for p in gts if not p.is_file()]
            if missing:
                raise InputError(missing[0], f"ground truth missing ({len(missing)} of "
                                             f"{len(gts)} frames have no EXR in gt/)")
            c = n // 2
            s = len(self.sequences)
            self._index += [(s, ref) for ref in range(c, len(seq) - c)]
            self.sequences.append(seq)
            self.gt.append(gts)

    def __len__(self) -> int:
        return len(self._index)

    def reference(self, index: int) -> tuple[Path, str]:
        """The sequence folder and the reference frame's name of sample ``index``."""
        s, ref = self._index[index]
        return self.sequences[s].path, self.sequences[s].names[ref]

    def __getitem__(self, index: int) -> dict[str, Tensor]:
        from hdrnet.io import InputError, read_exr

        s, ref = self._index[index]
        seq, c, n = self.sequences[s], self.num_frames // 2, self.num_frames
        frames = [seq[i] for i in range(ref - c, ref - c + n)]
        ldr = torch.from_numpy(np.stack(frames).transpose(0, 3, 1, 2).copy()).float()
        image, _ = read_exr(self.gt[s][ref])
        if image.shape[:2] != tuple(ldr.shape[-2:]):
            raise InputError(self.gt[s][ref], f"ground truth is {image.shape[1]}x{image.shape[0]}"
                                              f" but the LDR frames are {ldr.shape[-1]}x{ldr.shape[-2]}")
        hdr = torch.from_numpy(image.transpose(2, 0, 1).copy()).float()
        _, _, h, w = ldr.shape
        evs = torch.tensor(seq.exposures[ref - c : ref - c + n], dtype=torch.float32)
        return {
            "ldr": ldr,
            "lin": linearize(ldr, self.response),
            "ev": evs,
            "hdr": hdr,
            "flow_ref_to": torch.zeros(n, 2, h, w),
            "flow_to_ref": torch.zeros(n, 2, h, w),
            "occ_ref_to": torch.zeros(n, 1, h, w),
            "has_flow": torch.tensor(False),
        }
