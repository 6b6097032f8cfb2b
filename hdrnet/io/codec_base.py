"""What every frame codec shares: the :class:`Codec` record the registry holds
(:mod:`hdrnet.io.codecs`), the header summary :class:`FrameInfo`, and the conversions between
decoded integer codes and hdrnet's float images.

Code values are float32 in [0, 1] (shared/DESIGN.md): an integer code v of a b-bit file is
read as v / (2**b - 1). Images are RGB numpy arrays of shape (H, W, 3).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from hdrnet.io.errors import InputError
from hdrnet.io.native import native_stderr_captured

#: largest frame read, in pixels: Pillow's decompression-bomb limit (89.5 Mpx, ten 4K frames),
#: applied to every format from the header so that no decoder warns or runs out of memory
MAX_FRAME_PIXELS = 89_478_485
CHANNEL_HELP = "hdrnet reads grey, grey+alpha, RGB or RGBA frames"


class FrameInfo(NamedTuple):
    """What a frame file's header says, read without decoding the pixels.

    Attributes:
        height: rows.
        width: columns.
        channels: channels stored in the file (1 grey, 2 grey+alpha, 3 RGB, 4 RGBA).
        bits: bits per code value, 8 or 16.
    """

    height: int
    width: int
    channels: int
    bits: int


class Codec(NamedTuple):
    """One frame format in the registry of :mod:`hdrnet.io.codecs`.

    Attributes:
        name: the format's name in messages ("PNG").
        extensions: file extensions, lower case, with the dot.
        magic: the signatures a file of the format starts with (checked before the probe).
        write_bits: the bit depths the writer stores.
        probe: path -> :class:`FrameInfo`, from the header alone.
        decode: (path, its probed :class:`FrameInfo`) -> (integer codes (H, W, 3), bits).
        write: (temporary path, codes (H, W, 3) uint8/uint16, bits, JPEG quality) -> None.
    """

    name: str
    extensions: tuple[str, ...]
    magic: tuple[bytes, ...]
    write_bits: tuple[int, ...]
    probe: Callable[[Path], FrameInfo]
    decode: Callable[[Path, FrameInfo], tuple[np.ndarray, int]]
    write: Callable[[Path, np.ndarray, int, int], None]


def describe(exc: BaseException) -> str:
    """A library exception as one short line."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    text = lines[0] if lines else type(exc).__name__
    if "can not handle the given uri" in text:  # imageio's words for unknown data
        text = "unrecognised image data"
    return text if len(text) <= 200 else text[:197] + "..."


def to_hwc(image: np.ndarray | torch.Tensor, path: str | os.PathLike[str]) -> np.ndarray:
    """An image as a C-contiguous float32 (H, W, 3) numpy array.

    Args:
        image: a numpy array (H, W, 3), or a torch tensor (3, H, W) on any device, of any
            real dtype, contiguous or not.
        path: the file being written (for error messages).

    Returns:
        float32 array (H, W, 3), C-contiguous (a copy where needed).
    """
    if isinstance(image, torch.Tensor):
        if image.ndim != 3 or image.shape[0] != 3:
            raise InputError(path, f"image tensor has shape {tuple(image.shape)}; "
                                   "expected (3, H, W)")
        if image.is_complex() or image.dtype == torch.bool:
            raise InputError(path, f"image tensor has dtype {image.dtype}; expected real numbers")
        arr = image.detach().to(device="cpu", dtype=torch.float32).permute(1, 2, 0).numpy()
    else:
        arr = np.asarray(image)
        if arr.ndim != 3 or arr.shape[2] != 3:
            raise InputError(path, f"image array has shape {arr.shape}; expected (H, W, 3)")
        if arr.dtype == np.bool_ or not (
            np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)
        ):
            raise InputError(path, f"image array has dtype {arr.dtype}; expected real numbers")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise InputError(path, f"image is empty (shape {arr.shape})")
    return np.ascontiguousarray(arr, dtype=np.float32)


def to_rgb(arr: np.ndarray, path: Path, *, grey_alpha: bool) -> np.ndarray:
    """Decoded codes (H, W[, C]) -> (H, W, 3): grey replicated, alpha dropped.

    ``grey_alpha`` says whether a 2-channel image is known to be grey + alpha.
    """
    if arr.ndim == 2:
        arr = arr[..., None]
    if arr.ndim != 3:
        raise InputError(path, f"decodes to an array of shape {arr.shape}, not an image")
    c = arr.shape[2]
    if c == 1 or (c == 2 and grey_alpha):
        return np.repeat(arr[..., :1], 3, axis=2)
    if c in (3, 4):
        return arr[..., :3]
    raise InputError(path, f"has {c} channels; {CHANNEL_HELP}")


def codes_to_float(codes: np.ndarray, bits: int) -> np.ndarray:
    """Integer codes -> float32 in [0, 1], C-contiguous."""
    if codes.dtype == np.bool_:
        return np.ascontiguousarray(codes, dtype=np.float32)
    return np.ascontiguousarray(np.divide(codes, float(2**bits - 1), dtype=np.float32))


def cv2_decode_16bit(path: Path, fmt: str) -> tuple[np.ndarray | None, str]:
    """A file decoded by OpenCV with ``IMREAD_UNCHANGED`` (which keeps 16 bits), colour in
    RGB(A) order; None where it does not decode to 16-bit codes. Also returns the first line
    the native library printed on fd 2 ("" if none).

    Args:
        path: the file.
        fmt: the format's name for messages ("PNG").

    Raises:
        InputError: OpenCV raised while decoding.
    """
    import cv2  # a dependency; imported on use, as it is slow to import

    try:
        data = np.fromfile(path, dtype=np.uint8)
        with native_stderr_captured() as native:  # libpng / libtiff print errors on fd 2
            codes = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    except Exception as exc:  # noqa: BLE001 - any decoder failure is a bad file
        raise InputError(path, f"cannot decode the {fmt} ({describe(exc)})") from None
    if codes is None or codes.dtype != np.uint16:
        return None, native.first_line
    if codes.ndim == 3 and codes.shape[2] >= 3:  # OpenCV orders colour BGR(A)
        codes = codes[..., [2, 1, 0, *range(3, codes.shape[2])]]
    return codes, native.first_line
