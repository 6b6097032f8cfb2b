"""LDR sequences: folders of frames in natural order, video files, and their exposures.

Single frames are decoded by the codec registry of :mod:`hdrnet.io.codecs` (whose public names
are re-exported here), videos by :mod:`hdrnet.io.video`.
"""

from __future__ import annotations

import os
import stat
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import natsort
import numpy as np

from hdrnet.io.codecs import (
    IMAGE_EXTENSIONS,
    FrameInfo,
    is_frame_file_name,
    probe_ldr,
    read_ldr,
    write_ldr,
)
from hdrnet.io.errors import InputError
from hdrnet.io.exposures import (
    check_ev,
    exposures_for_frames,
    find_sidecar,
    parse_exposure_cycle,
    read_sidecar,
)
from hdrnet.io.video import VIDEO_EXTENSIONS, VideoFrames

if TYPE_CHECKING:
    from typing_extensions import Self

__all__ = [
    "IMAGE_EXTENSIONS",
    "VIDEO_EXTENSIONS",
    "FrameInfo",
    "LDRSequence",
    "list_frames",
    "probe_ldr",
    "read_ldr",
    "write_ldr",
]


def list_frames(folder: str | os.PathLike[str]) -> list[Path]:
    """The frame files of a folder in natural sort order (``frame2`` before ``frame10``).

    Frames are files with an extension in :data:`IMAGE_EXTENSIONS` (any case); hidden files
    (names starting with ``.``) and sub-folders are ignored. Any other entry with a frame's
    extension (a broken or looping symlink, a device, a pipe) is refused rather than
    skipped, since skipping it would give every later frame the wrong exposure.

    Args:
        folder: the folder.

    Returns:
        Paths of the frames, naturally sorted by file name.

    Raises:
        InputError: the folder is missing, not a folder, holds no frames, or holds a frame
            name that is not a readable regular file.
    """
    folder = Path(folder)
    if not folder.exists():
        raise InputError(folder, "no such folder")
    if not folder.is_dir():
        raise InputError(folder, "is not a folder")
    try:
        entries = list(folder.iterdir())
    except OSError as exc:
        raise InputError(folder, f"cannot list the folder ({exc.strerror or exc})") from None
    frames = [
        p for p in entries
        if is_frame_file_name(p) and not p.name.startswith(".") and not p.is_dir()
    ]
    for p in frames:  # dropping one would shift every later frame's exposure: refuse instead
        _check_regular(p)
    if not frames:
        raise InputError(folder, f"holds no frames ({', '.join(IMAGE_EXTENSIONS)})")
    return natsort.natsorted(frames, key=lambda p: p.name)


def _check_regular(path: Path) -> None:
    """Refuse a frame name that is not a readable regular file (a broken or looping symlink,
    a device, a pipe, a socket)."""
    try:
        mode = path.stat().st_mode
    except OSError as exc:
        kind = "a symlink that leads nowhere" if path.is_symlink() else "unreadable"
        raise InputError(path, f"is {kind} ({exc.strerror or exc}); every frame of the "
                               "folder must be a readable file") from None
    if not stat.S_ISREG(mode):
        raise InputError(path, "is not a regular file (a device, pipe or socket); every "
                               "frame of the folder must be a readable file")


# ----------------------------------------------------------------------------- sequences
def _wxh(height: int, width: int) -> str:
    return f"{width}x{height}"


class _FolderFrames:
    """Frames of a folder; every header is checked against the first frame on open."""

    def __init__(self, folder: Path) -> None:
        self.paths = list_frames(folder)
        self.names = [p.stem for p in self.paths]
        seen: dict[str, Path] = {}
        for p in self.paths:
            if p.stem in seen:
                raise InputError(p, f"has the same name as {seen[p.stem].name}; "
                                    "their output files would clash")
            seen[p.stem] = p
        first = probe_ldr(self.paths[0])
        self.size = (first.height, first.width)
        self.bits = first.bits
        self.fps: float | None = None
        self.validate_headers()

    def __len__(self) -> int:
        return len(self.paths)

    def _check(self, path: Path, height: int, width: int, bits: int) -> None:
        if (height, width) != self.size:
            raise InputError(path, f"frame is {_wxh(height, width)} but the sequence is "
                                   f"{_wxh(*self.size)}")
        if bits != self.bits:
            raise InputError(path, f"frame is {bits}-bit but the sequence is {self.bits}-bit")

    def validate_headers(self) -> None:
        for p in self.paths:
            info = probe_ldr(p)
            self._check(p, info.height, info.width, info.bits)

    def read(self, i: int, remember: Callable[[int, np.ndarray], None] | None = None) -> np.ndarray:
        image, bits = read_ldr(self.paths[i])
        self._check(self.paths[i], image.shape[0], image.shape[1], bits)
        return image

    def iterate(self, start: int, stop: int) -> Iterator[np.ndarray]:
        for i in range(start, stop):
            yield self.read(i)

    def close(self) -> None:
        pass


def _looks_like_sidecar(spec: str) -> bool:
    """Whether an ``exposures`` string names a sidecar file rather than a cycle."""
    if spec.lower().endswith((".txt", ".csv")) or "/" in spec or os.sep in spec:
        return True
    return Path(spec).is_file()


class LDRSequence:
    """An LDR sequence with one exposure (EV) per frame: a folder of frames or a video.

    A folder's frames are its PNG/TIFF/JPEG files in natural sort order; every header is
    checked on opening, so a frame whose size or bit depth differs from the first is refused
    at once, naming that file. A video (.mp4 .mov .mkv .avi) is decoded by ffmpeg: in order
    by :meth:`iter_frames` (memory stays flat however long the video), or by index with
    ``seq[i]``, which decodes forward from the last frame read and restarts the decoder for a
    frame before it. Opening a video counts its frames with one ffmpeg pass (nothing is
    kept). Recently read frames are kept in a small LRU cache either way. A sequence is not
    thread-safe; a pickled copy (e.g. in a DataLoader worker) opens its own decoder.

    Exposures, in order of precedence:
        - ``exposures`` a cycle spec string, e.g. ``"-2,1"`` or ``"-2,0,2"``: frame i gets
          ``cycle[(i + exposure_offset) % len(cycle)]``;
        - ``exposures`` a sequence of floats: one EV per frame, exactly ``len(self)`` of them;
        - ``exposures`` a path (``os.PathLike``, or a string ending in ``.txt``/``.csv`` or
          holding a path separator): a sidecar file, see :mod:`hdrnet.io.exposures`;
        - ``None``: the sidecar found beside the frames (``exposures.txt`` or
          ``exposures.csv`` in the folder; ``<video stem>.exposures.txt``/``.csv`` or
          ``exposures.txt``/``.csv`` beside a video).

    Args:
        path: a folder of frames or a video file.
        exposures: see above.
        exposure_offset: where in the cycle the first frame is (cycle specs only).
        cache_size: decoded frames kept for random access (>= 0).

    Attributes:
        path: the folder or video file.

    Raises:
        InputError: the path is missing or unsupported, a frame is unreadable or differs from
            the first frame in size or bit depth, two frames share a stem, or the exposures
            are missing, malformed, do not cover every frame or hold fewer than two distinct
            values.

    Example:
        >>> seq = LDRSequence("frames", exposures="-2,1")  # doctest: +SKIP
        >>> len(seq), seq.size, seq.bits, seq.exposures[:4]  # doctest: +SKIP
        (120, (720, 1280), 8, [-2.0, 1.0, -2.0, 1.0])
        >>> frame = seq[5]  # (720, 1280, 3) float32 in [0, 1]  # doctest: +SKIP
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        exposures: str | os.PathLike[str] | Sequence[float] | None = None,
        exposure_offset: int = 0,
        *,
        cache_size: int = 8,
    ) -> None:
        self.path = Path(path)
        if cache_size < 0:
            raise ValueError(f"cache_size must be >= 0, got {cache_size}")
        if not self.path.exists():
            raise InputError(self.path, "no such file or folder")
        ext = self.path.suffix.lower()
        self._source: _FolderFrames | VideoFrames
        if self.path.is_dir():
            self._source = _FolderFrames(self.path)
        elif ext in VIDEO_EXTENSIONS:
            self._source = VideoFrames(self.path)
        elif is_frame_file_name(self.path):
            raise InputError(self.path, "is a single image; give the folder that holds the frames")
        else:
            raise InputError(self.path, "is neither a folder of frames nor a video "
                                        f"({', '.join(VIDEO_EXTENSIONS)})")
        self._exposures = self._resolve_exposures(exposures, int(exposure_offset))
        self._cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self._cache_size = int(cache_size)

    # ------------------------------------------------------------------ exposures
    def _sidecar_names(self) -> list[str]:
        if self.is_video:
            return list(self.names)
        return [p.name for p in self.paths]

    def _resolve_exposures(
        self, exposures: str | os.PathLike[str] | Sequence[float] | None, offset: int
    ) -> list[float]:
        n = len(self)
        is_cycle = isinstance(exposures, str) and not _looks_like_sidecar(exposures)
        if offset and not is_cycle:
            raise InputError(self.path, "exposure_offset applies only to an exposure cycle "
                                        "such as '-2,1'")
        if exposures is None:
            sidecar = find_sidecar(self.path)
            if sidecar is None:
                raise InputError(
                    self.path,
                    "no exposures given: pass a cycle such as '-2,1', one EV per frame, or "
                    "put an exposures.txt or exposures.csv sidecar beside the frames",
                )
            return read_sidecar(sidecar, self._sidecar_names())
        if isinstance(exposures, os.PathLike) or (isinstance(exposures, str) and not is_cycle):
            return read_sidecar(exposures, self._sidecar_names())
        if isinstance(exposures, str):
            cycle = parse_exposure_cycle(exposures, source=self.path)
            evs = exposures_for_frames(cycle, n, offset)
        else:
            try:
                evs = [float(v) for v in exposures]
            except (TypeError, ValueError):
                raise InputError(self.path, "exposures must be numbers (EV)") from None
            if len(evs) != n:
                raise InputError(
                    self.path,
                    f"{len(evs)} exposures given for {n} frames; give one EV per frame, or a "
                    "cycle spec such as '-2,1'",
                )
            for i, v in enumerate(evs):
                check_ev(v, self.path, f"exposure of frame {i}")
        if len(set(evs)) < 2:
            raise InputError(self.path, f"the {n} frame(s) cover only one exposure "
                                        f"({evs[0]:+g} EV); hdrnet needs at least two")
        return evs

    # ------------------------------------------------------------------ properties
    @property
    def is_video(self) -> bool:
        """Whether the sequence is a video file (else a folder of frames)."""
        return isinstance(self._source, VideoFrames)

    @property
    def paths(self) -> list[Path]:
        """The file of each frame (for a video, the video file for every frame).

        The sequence's own list, not a copy: do not modify it.
        """
        return self._source.paths

    @property
    def names(self) -> list[str]:
        """Output stem of each frame: the file's stem, or ``<videostem>_%06d`` (from 0).

        The sequence's own list, not a copy: do not modify it.
        """
        return self._source.names

    @property
    def size(self) -> tuple[int, int]:
        """(H, W) of every frame."""
        return self._source.size

    @property
    def bits(self) -> int:
        """Bit depth of the codes: 8 or 16 (16 for a 9- to 16-bit video)."""
        return self._source.bits

    @property
    def fps(self) -> float | None:
        """A video's frame rate, None for a folder or where the video does not say."""
        return self._source.fps

    @property
    def exposures(self) -> list[float]:
        """EV of each frame, ``len(self)`` floats (the sequence's own list: do not modify)."""
        return self._exposures

    def __len__(self) -> int:
        return len(self._source)

    def __repr__(self) -> str:
        kind = "video" if self.is_video else "folder"
        h, w = self.size
        return (f"LDRSequence({str(self.path)!r}, {kind}, {len(self)} frames, {w}x{h}, "
                f"{self.bits}-bit)")

    # ------------------------------------------------------------------ access
    def _remember(self, index: int, frame: np.ndarray) -> None:
        if self._cache_size == 0:
            return
        frame.flags.writeable = False
        self._cache[index] = frame
        self._cache.move_to_end(index)
        while len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)

    def __getitem__(self, index: int) -> np.ndarray:
        """Frame ``index`` (negative counts from the end) as float32 (H, W, 3) in [0, 1].

        The returned array is the caller's own (a copy of the cached frame).
        """
        if not isinstance(index, (int, np.integer)) or isinstance(index, bool):
            raise TypeError(f"frame index must be an integer, got {type(index).__name__}")
        n = len(self)
        i = int(index) + n if index < 0 else int(index)
        if not 0 <= i < n:
            raise IndexError(f"frame {index} is out of range for {n} frames")
        cached = self._cache.get(i)
        if cached is None:
            cached = self._source.read(i, self._remember)
            self._remember(i, cached)
        else:
            self._cache.move_to_end(i)
        return cached.copy()

    def iter_frames(self, start: int = 0, stop: int | None = None) -> Iterator[np.ndarray]:
        """Frames ``start`` to ``stop - 1`` in order, each float32 (H, W, 3) in [0, 1].

        Decodes sequentially (for a video, one pass of a fresh decoder) and bypasses the
        cache, so memory stays flat for any length.
        """
        n = len(self)
        stop = n if stop is None else min(int(stop), n)
        start = max(int(start), 0)
        if start >= stop:
            return iter(())
        return self._source.iterate(start, stop)

    def __iter__(self) -> Iterator[np.ndarray]:
        return self.iter_frames()

    def validate(self, decode: bool = False) -> None:
        """Check every frame against the first.

        Headers (size, bit depth) are checked when a folder is opened; this re-checks them
        and, with ``decode=True``, also decodes every frame, which finds corrupt or
        truncated files (and, for a video, a frame count short of the one announced).

        Raises:
            InputError: naming the first offending file.
        """
        if isinstance(self._source, _FolderFrames):
            self._source.validate_headers()
        if decode:
            for _ in self.iter_frames():
                pass

    def close(self) -> None:
        """Stop a video decoder and drop the cache (the sequence stays usable)."""
        self._source.close()
        self._cache.clear()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __getstate__(self) -> dict[str, Any]:
        # a pickled copy (spawned DataLoader workers) starts without decoder or cache
        state = self.__dict__.copy()
        state["_cache"] = OrderedDict()
        source = state["_source"]
        if isinstance(source, VideoFrames):
            clone = object.__new__(VideoFrames)
            clone.__dict__.update(source.__dict__, _gen=None, _next=0, _pid=0)
            state["_source"] = clone
        return state
