"""DeepHDRVideo (Chen et al., "HDR Video Reconstruction: A Coarse-to-fine Network and A
Real-world Benchmark Dataset", ICCV 2021): the real and the synthetic test layouts.

Real scenes::

    <root>/scene_all.txt                 one scene folder per line
    <root>/<scene>/Exposures.txt         one EV (stops) per line for the repeating cycle
    <root>/<scene>/img_hdr_list.txt      lines "<frame>.tif <hdr file>"   (or img_list.txt:
                                         "<frame>.tif" only: no ground truth)
    <root>/<scene>/<frame>.tif           16-bit TIFF
    <root>/<scene>/<hdr file>            Radiance .hdr ground truth

Synthetic test scenes::

    <root>/scenes_2expo.txt, scenes_3expo.txt   scene folders under Images/
    <root>/Images/<scene>_2expo/img_list.txt    frame names without extension
    <root>/Images/<scene>_2expo/Exposures.txt
    <root>/Images/<scene>_2expo/<n>.tif, <n>.hdr

Frames are gamma-2.2 codes: linear = code^2.2 / 2^(e - min e), so the HDR is in the darkest
exposure's units. hdrnet's EV-0 units are code^2.2 / 2^e, hence
``dataset = EV-0 * 2^(min e)`` exactly (``hdr_scale``).

Which frames are scored: a frame is scored when it has its own ground truth. Dynamic real
scenes point every frame at the centre frame's HDR; an HDR file named by several frames
belongs to the frame whose stem it carries, else to the middle one of those frames (the
lower middle for an even count), and the others are not scored.
"""

from __future__ import annotations

import math
from pathlib import Path

from hdrnet.data.real.clips import FileClip, read_list, require_file
from hdrnet.photometry import GammaResponse

__all__ = ["DEEPHDRVIDEO_GAMMA", "deephdrvideo_clips", "read_exposures"]

#: The response DeepHDRVideo's frames are encoded with (Chen et al. 2021: gamma 2.2).
DEEPHDRVIDEO_GAMMA = 2.2
_REAL_LIST = "scene_all.txt"
_SYN_LIST = "scenes_{k}expo.txt"


def read_exposures(path: Path) -> list[float]:
    """The EV cycle of an ``Exposures.txt`` (one value in stops per line)."""
    from hdrnet.io import InputError

    rows = read_list(path, "one EV in stops per line")
    try:
        values = [float(r[0]) for r in rows]
    except ValueError:
        raise InputError(path, "holds a line that is not a number (one EV per line)") from None
    if not all(math.isfinite(v) for v in values):
        raise InputError(path, "holds a value that is not finite")
    if len(set(values)) != len(values):
        raise InputError(path, f"repeats an exposure in its cycle {values}")
    return values


def _names_frame(hdr_stem: str, frame_stem: str) -> bool:
    """Whether an HDR file's stem carries a frame's stem (equal, or as a ``_``-separated part)."""
    return (hdr_stem == frame_stem or hdr_stem.startswith(frame_stem + "_")
            or hdr_stem.endswith("_" + frame_stem))


def _owners(hdr_of: list[Path | None], stems: list[str]) -> dict[int, Path]:
    """Frame -> its own ground truth, from each frame's listed HDR (rule in the docstring)."""
    groups: dict[Path, list[int]] = {}
    for i, p in enumerate(hdr_of):
        if p is not None:
            groups.setdefault(p, []).append(i)
    owned: dict[int, Path] = {}
    for path, frames in groups.items():
        named = [i for i in frames if _names_frame(path.stem, stems[i])]
        owner = named[0] if len(named) == 1 else frames[(len(frames) - 1) // 2]
        owned[owner] = path
    return owned


def _with_tif(path: Path) -> Path:
    """A listed frame, with ``.tif`` added where the list leaves the extension out."""
    tif = path.with_name(path.name + ".tif")
    return tif if not path.is_file() and tif.is_file() else path


def _real_scene(root: Path, scene: str) -> FileClip:
    from hdrnet.io import InputError

    folder = root / scene
    if not folder.is_dir():
        raise InputError(root / _REAL_LIST, f"lists scene {scene!r} but {folder} is not a folder")
    exposures_file = folder / "Exposures.txt"
    cycle = read_exposures(exposures_file)
    pairs, lists = folder / "img_hdr_list.txt", folder / "img_list.txt"
    if pairs.is_file():
        rows, listed = read_list(pairs, "lines '<frame>.tif <hdr file>'"), pairs
        if any(len(r) < 2 for r in rows):
            raise InputError(pairs, "each line must be '<frame>.tif <hdr file>'")
        hdr_of: list[Path | None] = [require_file(folder / r[1], pairs) for r in rows]
    elif lists.is_file():
        rows, listed = read_list(lists, "one frame file per line"), lists
        hdr_of = [None] * len(rows)
    else:
        raise InputError(folder, "has neither img_hdr_list.txt nor img_list.txt")
    frames = [require_file(_with_tif(folder / r[0]), listed) for r in rows]
    owned = _owners(hdr_of, [p.stem for p in frames])
    return FileClip(frames, owned, scene=scene, evs=[cycle[i % len(cycle)] for i in
                                                     range(len(frames))],
                    response=GammaResponse(DEEPHDRVIDEO_GAMMA), hdr_scale=2.0 ** min(cycle),
                    source=exposures_file, unscored=len(frames) - len(owned))


def _synthetic_scene(root: Path, entry: str, k: int, list_file: Path) -> FileClip:
    from hdrnet.io import InputError

    entry = entry.rstrip("/")
    folder = root / "Images" / entry
    if not folder.is_dir() and (root / "Images" / f"{entry}_{k}expo").is_dir():
        folder = root / "Images" / f"{entry}_{k}expo"
    if not folder.is_dir():
        raise InputError(list_file, f"lists scene {entry!r} but {folder} is not a folder")
    exposures_file = folder / "Exposures.txt"
    cycle = read_exposures(exposures_file)
    if len(cycle) != k:
        raise InputError(exposures_file, f"has {len(cycle)} exposures but the scene is listed "
                                         f"in {list_file.name}")
    names_file = folder / "img_list.txt"
    names = [Path(r[0]).stem for r in read_list(names_file, "frame names without extension")]
    frames = [require_file(folder / f"{n}.tif", names_file) for n in names]
    gts = {i: folder / f"{n}.hdr" for i, n in enumerate(names) if (folder / f"{n}.hdr").is_file()}
    return FileClip(frames, gts, scene=folder.name,
                    evs=[cycle[i % k] for i in range(len(frames))],
                    response=GammaResponse(DEEPHDRVIDEO_GAMMA), hdr_scale=2.0 ** min(cycle),
                    source=exposures_file, unscored=len(frames) - len(gts))


def deephdrvideo_clips(root: str | Path, num_exposures: int | None = None) -> list[FileClip]:
    """The clips of a DeepHDRVideo root (real layout if ``scene_all.txt`` is there, else the
    synthetic one).

    Args:
        root: the dataset folder.
        num_exposures: keep only scenes with this many exposures (synthetic: read only
            ``scenes_<K>expo.txt``); None keeps all.

    Raises:
        InputError: one line naming the missing or malformed file.
    """
    from hdrnet.io import InputError

    root = Path(root)
    if not root.is_dir():
        raise InputError(root, "no such folder (a DeepHDRVideo root)")
    if (root / _REAL_LIST).is_file():
        clips = [_real_scene(root, r[0].rstrip("/")) for r in
                 read_list(root / _REAL_LIST, "scene folders")]
    else:
        lists = {k: root / _SYN_LIST.format(k=k) for k in (2, 3)}
        present = {k: p for k, p in lists.items() if p.is_file()}
        if not present:
            raise InputError(root, f"is not a DeepHDRVideo root: expected {_REAL_LIST} (real "
                                   "scenes) or scenes_2expo.txt / scenes_3expo.txt (synthetic)")
        if num_exposures is not None:
            if num_exposures not in present:
                raise InputError(lists.get(num_exposures, root), "no such file: no "
                                 f"{num_exposures}-exposure scene list in this root")
            present = {num_exposures: present[num_exposures]}
        clips = [_synthetic_scene(root, r[0], k, p) for k, p in sorted(present.items())
                 for r in read_list(p, "scene folders under Images/")]
    if num_exposures is not None:
        clips = [c for c in clips if c.num_exposures == num_exposures]
    return clips
