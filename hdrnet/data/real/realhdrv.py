"""Real-HDRV (Shu et al., "Towards Real-World HDR Video Reconstruction: A Large-Scale
Benchmark Dataset and A Two-Stage Alignment Network", CVPR 2024)::

    <root>/<scene>/Input_0/frame_xx.tif     the short exposure
    <root>/<scene>/Input_1/frame_xx.tif     the long exposure (Input_2/ for a third)
    <root>/<scene>/GT/GT_frame_xx.hdr       ground truth of the frames that have one

There is no exposure file: Input_k is EV ``k * ev_gap`` (``ev_gap`` = 3 unless told), so the
short exposure is EV 0 and the ground truth is taken to be in its units (``hdr_scale`` 1; the
same convention as DeepHDRVideo's darkest-exposure units; the public description does not
state the units).

Frame order is the number in the frame's name. Two layouts are read: each number in exactly
one Input_k (the alternating clip as captured), or every number in every Input_k (a stack per
instant): then frame p of the sorted numbers takes Input_(p mod K), starting with the short
exposure. A frame is scored when ``GT/GT_<frame stem>.hdr`` (or ``.exr``) exists.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from hdrnet.data.real.clips import FileClip
from hdrnet.photometry import GammaResponse

__all__ = ["REALHDRV_EV_GAP", "REALHDRV_GAMMA", "realhdrv_clips"]

#: EV gap between Input_k folders unless told (the issue's and the paper's 3-stop pattern).
REALHDRV_EV_GAP = 3.0
#: Assumed response of the TIFF frames (not stated publicly; DeepHDRVideo's gamma 2.2).
REALHDRV_GAMMA = 2.2
_FRAME_EXT = (".tif", ".tiff", ".png")
_NUMBER = re.compile(r"(\d+)$")


def _is_scene(folder: Path) -> bool:
    return (folder / "Input_0").is_dir()


def _frames(folder: Path) -> dict[int, Path]:
    from hdrnet.io import InputError

    out: dict[int, Path] = {}
    for p in sorted(folder.iterdir()):
        if p.suffix.lower() not in _FRAME_EXT or p.name.startswith("."):
            continue
        m = _NUMBER.search(p.stem)
        if m is None:
            raise InputError(p, "frame name has no frame number (expected frame_<n>.tif)")
        n = int(m.group(1))
        if n in out:
            raise InputError(p, f"frame number {n} appears twice in {folder.name}/")
        out[n] = p
    if not out:
        raise InputError(folder, "holds no frames (frame_<n>.tif)")
    return out


def _scene(folder: Path, ev_gap: float, gamma: float) -> FileClip:
    from hdrnet.io import InputError

    inputs = []
    while (folder / f"Input_{len(inputs)}").is_dir():
        inputs.append(_frames(folder / f"Input_{len(inputs)}"))
    k = len(inputs)
    if k < 2:
        raise InputError(folder, "has Input_0/ but no Input_1/ (one folder per exposure)")
    numbers = sorted(set().union(*inputs))
    order: list[tuple[int, Path]] = []  # (exposure index, file) per frame
    if all(len(f) == len(numbers) for f in inputs):  # every instant in every folder
        order = [(p % k, inputs[p % k][n]) for p, n in enumerate(numbers)]
    else:
        for n in numbers:
            where = [j for j in range(k) if n in inputs[j]]
            if len(where) != 1:
                raise InputError(folder / f"Input_{where[1]}" / inputs[where[1]][n].name,
                                 f"frame {n} is in Input_{where[0]}/ and Input_{where[1]}/, but "
                                 "other frames are in one folder only")
            order.append((where[0], inputs[where[0]][n]))
    gt_dir = folder / "GT"
    if not gt_dir.is_dir():
        raise InputError(gt_dir, "no such folder (ground truth GT/GT_<frame>.hdr)")
    gts = {}
    for i, (_, path) in enumerate(order):
        for ext in (".hdr", ".exr"):
            if (gt_dir / f"GT_{path.stem}{ext}").is_file():
                gts[i] = gt_dir / f"GT_{path.stem}{ext}"
                break
    if not gts:
        raise InputError(gt_dir, "holds no GT_<frame stem>.hdr for any frame of the scene")
    return FileClip([p for _, p in order], gts, scene=folder.name,
                    evs=[j * ev_gap for j, _ in order], response=GammaResponse(gamma),
                    hdr_scale=1.0, source=folder / "Input_0", unscored=len(order) - len(gts))


def realhdrv_clips(root: str | Path, ev_gap: float = REALHDRV_EV_GAP,
                   gamma: float = REALHDRV_GAMMA) -> list[FileClip]:
    """The clips of a Real-HDRV root (a folder of scenes, or one scene).

    Raises:
        InputError: one line naming the missing or malformed file or folder.
    """
    from hdrnet.io import InputError

    root = Path(root)
    if not root.is_dir():
        raise InputError(root, "no such folder (a Real-HDRV root)")
    if not (ev_gap > 0 and math.isfinite(ev_gap)):
        raise InputError("--ev-gap", f"must be a positive number of stops, got {ev_gap}")
    scenes = [root] if _is_scene(root) else sorted(
        p for p in root.iterdir() if p.is_dir() and _is_scene(p))
    if not scenes:
        raise InputError(root, "holds no Real-HDRV scene (a scene folder has Input_0/, "
                               "Input_1/ and GT/)")
    return [_scene(s, ev_gap, gamma) for s in scenes]
