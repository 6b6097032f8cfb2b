"""The HDR frames a run writes (:class:`FrameWriter`: names, attributes, resume, atomic writes),
and what a resumed run may skip: the output EXRs already in place, verified rather than trusted
by name, and the temp files a killed run left behind.

A frame's EXR counts as done only when it is a readable EXR of the right size whose
``frame_index`` and ``ev`` attributes (and the file name in ``source_file``, where both give
one) are those of the frame it stands for. An EXR that cannot be read (cut short, damaged, not an EXR)
is recomputed; one that reads but belongs to another frame or another input is refused, since
overwriting it may destroy a different run's output; a folder in a frame's place is refused.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import torch

from hdrnet.io.errors import InputError, remove_stale_temps
from hdrnet.io.exr import COMPRESSIONS, attribute_text, read_exr, write_exr

__all__ = ["EV_TOLERANCE", "HDR_UNITS", "ExpectedFrame", "FrameWriter", "ResumePlan",
           "frame_attributes", "plan_resume", "source_file"]

#: how far a stored ``ev`` may differ from the frame's: EXR attributes are 32-bit floats
EV_TOLERANCE = 1e-5
#: ``hdr_units`` of a reconstructed frame: linear, 1.0 = where an EV-0 exposure clips
HDR_UNITS = "linear EV-0"


class ExpectedFrame(NamedTuple):
    """What the EXR of one frame must say.

    Attributes:
        index: the frame's index in the sequence (``frame_index``).
        ev: its exposure (``ev``).
        source: its ``source_file`` attribute as this run writes it, or None not to check.
    """

    index: int
    ev: float
    source: str | None


class ResumePlan(NamedTuple):
    """Attributes:
        todo: indices of the frames to compute, in order.
        redo: how many of them had an unreadable file in their place.
        removed: stale temp files removed from the output folder.
    """

    todo: list[int]
    redo: int
    removed: int


def _check_done(path: Path, size: tuple[int, int], want: ExpectedFrame) -> bool:
    """True if ``path`` is the finished EXR of ``want``; False if it must be recomputed."""
    try:
        image, attrs = read_exr(path)
    except InputError:
        return False
    h, w = image.shape[:2]
    if (h, w) != tuple(size):
        raise InputError(path, f"is {w}x{h} but the input frames are {size[1]}x{size[0]}: it "
                               "belongs to another input; use another --output or --overwrite")
    index, ev = attrs.get("frame_index"), attrs.get("ev")
    if index != want.index or not isinstance(ev, (int, float)) or not math.isclose(
            float(ev), want.ev, abs_tol=EV_TOLERANCE):
        raise InputError(path, f"holds frame_index {index} at EV {ev}, but frame {want.index} "
                               f"is EV {want.ev:+g}: it belongs to another input or exposure "
                               "pattern; use another --output or --overwrite")
    stored = attrs.get("source_file")
    # file names only: a moved input folder, or an older run's absolute path, still match
    if (want.source is not None and isinstance(stored, str)
            and Path(stored).name != Path(attribute_text(want.source)).name):
        raise InputError(path, f"was made from {stored!r}, not {want.source!r}; use another "
                               "--output or --overwrite")
    return True


def plan_resume(targets: Sequence[str | os.PathLike[str]], size: tuple[int, int],
                expected: Sequence[ExpectedFrame], overwrite: bool = False) -> ResumePlan:
    """Which frames a (resumed) run computes, after removing stale temp files.

    Args:
        targets: the output EXR of every frame, in order; all in one folder, or several.
        size: (H, W) of the input frames.
        expected: what each target must hold, one per target.
        overwrite: compute every frame whatever is there.

    Returns:
        :class:`ResumePlan`.

    Raises:
        InputError: naming the file: a folder where a frame's EXR goes, or a readable EXR
            of another frame, size or input.
    """
    paths = [Path(t) for t in targets]
    removed = sum(len(remove_stale_temps(folder)) for folder in {p.parent for p in paths})
    todo: list[int] = []
    redo = 0
    for i, (path, want) in enumerate(zip(paths, expected)):
        if path.is_dir():
            raise InputError(path, "is a folder where the frame's EXR goes; move it away")
        if overwrite or not (path.exists() or path.is_symlink()):
            todo.append(i)
        elif not _check_done(path, size, want):
            todo.append(i)
            redo += 1
    return ResumePlan(todo, redo, removed)


def source_file(source: str | os.PathLike[str], input_path: str | os.PathLike[str]) -> str:
    """A frame's ``source_file`` attribute: its path relative to the input folder, POSIX
    style (a video's frames, or a file outside the folder: the file's name)."""
    input_path = Path(input_path)
    base = input_path if input_path.is_dir() else input_path.parent
    try:
        return Path(source).resolve().relative_to(base.resolve()).as_posix()
    except ValueError:
        return Path(source).name


def frame_attributes(index: int, ev: float, source: str | None = None,
                     hdr_units: str = HDR_UNITS, **extra: str | int | float) -> dict:
    """The header attributes of an output frame: ``ev``, ``frame_index``, ``source_file``
    (where given), ``hdr_units`` and any ``extra`` (e.g. ``scene``); :func:`write_exr` adds
    ``hdrnet_version`` and ``chromaticities``."""
    attrs: dict = {"ev": float(ev), "frame_index": int(index)}
    if source is not None:
        attrs["source_file"] = source
    return {**attrs, "hdr_units": hdr_units, **extra}


class FrameWriter:
    """The EXR products of one reconstruction of a sequence: ``<output>/<stem>.exr`` per frame.

    It owns what every command that reconstructs a clip writes: the file names, the header
    attributes (:func:`frame_attributes`, ``source_file`` relative to the input folder), which
    frames a rerun may skip (:meth:`plan`) and the atomic write (no partial EXR, no temp file
    left on failure).

    Args:
        output: the output folder (created on the first write).
        names: each frame's file stem, e.g. :attr:`hdrnet.io.LDRSequence.names`.
        input_path: the input folder or video file.
        half: half-float EXRs (default), else float32.
        compression: ``piz`` (default), ``zip``, ``dwaa`` or ``none``.

    Example:
        >>> writer = FrameWriter.for_sequence("out", seq)  # doctest: +SKIP
        >>> todo = writer.plan(seq.size, seq.exposures, seq.paths).todo  # doctest: +SKIP
        >>> writer.write(i, hdr, seq.exposures[i], seq.paths[i])  # doctest: +SKIP
    """

    def __init__(self, output: str | os.PathLike[str], names: Sequence[str],
                 input_path: str | os.PathLike[str], *, half: bool = True,
                 compression: str = "piz") -> None:
        if str(compression).lower() not in COMPRESSIONS:
            raise ValueError(f"unknown EXR compression {compression!r}; use "
                             f"{', '.join(COMPRESSIONS)}")
        self.output = Path(output)
        self.input_path = Path(input_path)
        self.half, self.compression = bool(half), str(compression)
        #: the output EXR of every frame, in order
        self.targets = [self.output / f"{name}.exr" for name in names]

    @classmethod
    def for_sequence(cls, output: str | os.PathLike[str], seq: object, **kwargs: object
                     ) -> FrameWriter:
        """The writer for an :class:`hdrnet.io.LDRSequence`'s frames; ``kwargs`` as above."""
        return cls(output, seq.names, seq.path, **kwargs)

    def source_file(self, source: str | os.PathLike[str]) -> str:
        """``source``'s ``source_file`` attribute (:func:`source_file`)."""
        return source_file(source, self.input_path)

    def plan(self, size: tuple[int, int], evs: Sequence[float],
             sources: Sequence[str | os.PathLike[str]], overwrite: bool = False) -> ResumePlan:
        """Which frames to compute (:func:`plan_resume`): the EXRs in place are verified
        against each frame's index, EV and source; temp files of killed runs are removed.

        Args:
            size: (H, W) of the input frames.
            evs, sources: each frame's exposure and file, in order.
            overwrite: compute every frame.
        """
        expected = [ExpectedFrame(i, float(ev), self.source_file(src))
                    for i, (ev, src) in enumerate(zip(evs, sources))]
        return plan_resume(self.targets, size, expected, overwrite=overwrite)

    def write(self, index: int, hdr: torch.Tensor, ev: float,
              source: str | os.PathLike[str]) -> Path:
        """Write frame ``index`` atomically and return its path.

        Args:
            index: the frame's index in the sequence.
            hdr: (3, H, W) linear HDR in EV-0 units, any device and real dtype.
            ev: the frame's exposure.
            source: the frame's input file (a video's frames: the video).

        Raises:
            InputError: naming the EXR: NaN/inf or half-float overflow, or it cannot be
                written; nothing is left of the attempt.
        """
        return write_exr(self.targets[index], hdr, half=self.half, compression=self.compression,
                         attributes=frame_attributes(index, ev, self.source_file(source)))
