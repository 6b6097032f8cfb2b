"""Video files as frame sequences, through the ffmpeg binary of ``imageio-ffmpeg``: 8-bit
sources decode to 8-bit codes, 9- to 16-bit sources (e.g. ``yuv420p10le``) to 16-bit."""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Generator, Iterator
from pathlib import Path
from typing import Any

import imageio_ffmpeg
import numpy as np

from hdrnet.io.codec_base import codes_to_float
from hdrnet.io.errors import InputError

#: Video file extensions (matched case-insensitively).
VIDEO_EXTENSIONS = (".mp4", ".mov", ".mkv", ".avi")
# ffmpeg pixel formats with more than 8 bits per sample, e.g. yuv420p10le, gray16be, rgb48le
_HIGH_BIT_DEPTH = re.compile(r"(?:p|p0|gray|rgb|bgr|rgba|bgra)(9|1[0-6]|48|64)(?:le|be)")


class VideoFrames:
    """Frames of a video, decoded by ffmpeg in order; seeking back restarts the decoder."""

    def __init__(self, path: Path) -> None:
        self.path = path
        meta = self._meta()
        width, height = (int(v) for v in meta["size"])
        self.size = (height, width)
        self.bits = 16 if _HIGH_BIT_DEPTH.search(str(meta.get("pix_fmt", ""))) else 8
        self.fps = float(meta.get("fps") or 0.0) or None
        try:
            count, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
        except Exception as exc:  # noqa: BLE001
            raise InputError(path, f"cannot count the video's frames ({_ffmpeg_problem(exc)})"
                             ) from None
        if not count:
            raise InputError(path, "video holds no frames")
        self.count = int(count)
        self.paths = [path] * self.count
        self.names = [f"{path.stem}_{i:06d}" for i in range(self.count)]
        self._gen: Generator[Any, None, None] | None = None
        self._next = 0  # index of the frame the open decoder yields next
        self._pid = 0

    def __len__(self) -> int:
        return self.count

    def _open(self) -> Generator[Any, None, None]:
        pix_fmt, bpp = ("rgb48le", 48) if self.bits == 16 else ("rgb24", 24)
        try:
            gen = imageio_ffmpeg.read_frames(
                str(self.path), pix_fmt=pix_fmt, bits_per_pixel=bpp,
                output_params=["-map", "0:v:0"],
            )
            next(gen)  # the meta dict, read on opening
        except Exception as exc:  # noqa: BLE001
            raise InputError(self.path, f"cannot read the video ({_ffmpeg_problem(exc)})"
                             ) from None
        return gen

    def _meta(self) -> dict[str, Any]:
        if not self.path.is_file():
            raise InputError(self.path, "no such file")
        gen = None
        try:
            gen = imageio_ffmpeg.read_frames(str(self.path), output_params=["-map", "0:v:0"])
            return dict(next(gen))
        except Exception as exc:  # noqa: BLE001
            raise InputError(self.path, f"cannot read the video ({_ffmpeg_problem(exc)})"
                             ) from None
        finally:
            if gen is not None:
                _close_decoder(gen)

    def _decode(self, data: bytes) -> np.ndarray:
        h, w = self.size
        codes = np.frombuffer(data, dtype=np.uint8 if self.bits == 8 else "<u2")
        return codes_to_float(codes.reshape(h, w, 3), self.bits)

    def _next_bytes(self, gen: Iterator[Any], index: int) -> bytes:
        try:
            return next(gen)
        except StopIteration:
            raise InputError(self.path, f"video ended after {index} frames; "
                                        f"expected {self.count}") from None
        except Exception as exc:  # noqa: BLE001
            raise InputError(self.path, f"cannot decode frame {index} "
                                        f"({_ffmpeg_problem(exc)})") from None

    def _drop_decoder(self) -> None:
        if self._gen is not None and self._pid == os.getpid():
            _close_decoder(self._gen)
        elif self._gen is not None:
            # inherited through fork: the ffmpeg process belongs to the parent, leave it be
            _ORPHANED_DECODERS.append(self._gen)
        self._gen = None
        self._next = 0

    def read(self, i: int, remember: Callable[[int, np.ndarray], None] | None = None) -> np.ndarray:
        if self._gen is None or self._pid != os.getpid() or i < self._next:
            self._drop_decoder()
            self._gen = self._open()
            self._pid = os.getpid()
        while True:
            index = self._next
            try:
                frame = self._decode(self._next_bytes(self._gen, index))
            except InputError:
                self._drop_decoder()
                raise
            self._next += 1
            if index == i:
                return frame
            if remember is not None:
                remember(index, frame)

    def iterate(self, start: int, stop: int) -> Iterator[np.ndarray]:
        gen = self._open()
        try:
            for index in range(stop):
                data = self._next_bytes(gen, index)
                if index >= start:
                    yield self._decode(data)
        finally:
            _close_decoder(gen)

    def close(self) -> None:
        self._drop_decoder()


def _close_decoder(gen: Generator[Any, None, None]) -> None:
    """Close an ``imageio_ffmpeg.read_frames`` generator and its ffmpeg process's pipes.

    imageio-ffmpeg (0.8.2) closes the pipes only when it stops an ffmpeg that is still
    running; one that has already exited (the video was read to its end) leaves its stdin and
    stdout pipes to the garbage collector, which warns (ResourceWarning: unclosed file) and
    which ``hdrnet reconstruct`` would report after reading a video to its end."""
    frame = gen.gi_frame
    process = frame.f_locals.get("process") if frame is not None else None
    gen.close()
    for pipe in (getattr(process, "stdin", None), getattr(process, "stdout", None)):
        if pipe is not None and not pipe.closed:
            pipe.close()


# decoders inherited by a forked child process; kept referenced so that their clean-up
# (which stops the parent's ffmpeg) never runs in the child
_ORPHANED_DECODERS: list[Generator[Any, None, None]] = []


def _ffmpeg_problem(exc: BaseException) -> str:
    """The informative part of an imageio-ffmpeg error (which embeds ffmpeg's whole log)."""
    text = str(exc)
    if "moov atom" in text:
        return "it has no index (moov atom): not a video, or its recording was interrupted"
    head, _, log = text.partition("=== stderr ===")
    if not log and "\n" in head:  # "FFMPEG call failed with N:\n<log>"
        head, _, log = head.partition("\n")
    lines = [ln.strip() for ln in log.splitlines() if ln.strip()]
    errors = [ln for ln in lines if "rror" in ln or "nvalid" in ln or "not found" in ln]
    if errors:
        problem = re.sub(r"^\[[^]]*\]\s*", "", errors[-1])  # drop "[in#0 @ 0x...]"
    else:
        problem = head.strip().splitlines()[0] if head.strip() else type(exc).__name__
    return problem if len(problem) <= 200 else problem[:197] + "..."


