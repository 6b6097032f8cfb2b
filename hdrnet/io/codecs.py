"""Single LDR frames: the registry of frame codecs, and probing, reading and writing by it.

Every format is one :class:`~hdrnet.io.codec_base.Codec` (its extensions, signatures, header
probe, decoder and writer) in :data:`CODECS`; a file's extension picks its codec. Formats:

- PNG at 8 (or fewer) and 16 bits (:mod:`hdrnet.io.png`);
- TIFF at 8 and 16 bits (:mod:`hdrnet.io.tiff`);
- JPEG, 8 bits (:mod:`hdrnet.io.jpeg`).

Code values are float32 in [0, 1] (shared/DESIGN.md): an integer code v of a b-bit file is
read as v / (2**b - 1) and written as round(y * (2**b - 1)). Images are RGB numpy arrays of
shape (H, W, 3). Grey frames are replicated to three channels and alpha is dropped; anything
else is refused with an :class:`~hdrnet.io.errors.InputError` naming the file. Every header is
probed before its pixels are decoded, so the size limit (:data:`MAX_FRAME_PIXELS`, the
decompression-bomb check) and a PNG cut short are refused before any decoder runs.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from hdrnet.io import jpeg, png, tiff
from hdrnet.io.codec_base import (
    MAX_FRAME_PIXELS,
    Codec,
    FrameInfo,
    codes_to_float,
    describe,
    to_hwc,
)
from hdrnet.io.errors import InputError, atomic_path

__all__ = ["CODECS", "IMAGE_EXTENSIONS", "MAX_FRAME_PIXELS", "Codec", "FrameInfo", "codec_for",
           "is_frame_file_name", "probe_ldr", "read_ldr", "write_ldr"]

#: the frame codecs, in the order their extensions are listed
CODECS: tuple[Codec, ...] = (png.CODEC, tiff.CODEC, jpeg.CODEC)
_BY_EXTENSION = {ext: codec for codec in CODECS for ext in codec.extensions}
#: Frame file extensions (matched case-insensitively).
IMAGE_EXTENSIONS = tuple(_BY_EXTENSION)


def is_frame_file_name(path: str | os.PathLike[str]) -> bool:
    """Whether a codec reads the file's extension (any case); the file is not opened."""
    return Path(path).suffix.lower() in _BY_EXTENSION


def codec_for(path: str | os.PathLike[str]) -> Codec:
    """The codec of a frame file, by its extension (any case).

    Raises:
        InputError: no codec reads the extension.
    """
    path = Path(path)
    codec = _BY_EXTENSION.get(path.suffix.lower())
    if codec is None:
        raise InputError(path, f"unsupported image type {path.suffix!r}; "
                               f"use {', '.join(IMAGE_EXTENSIONS)}")
    return codec


def _check_file(path: Path) -> None:
    if not path.exists():
        raise InputError(path, "no such file")
    if path.is_dir():
        raise InputError(path, "is a folder, not an image file")


def _within_limit(path: Path, info: FrameInfo) -> FrameInfo:
    """``info`` if the frame has at most MAX_FRAME_PIXELS pixels."""
    if info.height * info.width > MAX_FRAME_PIXELS:
        raise InputError(path, f"frame is {info.width}x{info.height} "
                               f"({info.height * info.width / 1e6:.0f} Mpx), beyond the "
                               f"{MAX_FRAME_PIXELS / 1e6:.1f} Mpx hdrnet reads (4K is 8.3 Mpx)")
    return info


def _check_signature(path: Path, codec: Codec) -> None:
    """Refuse a file whose first bytes are not its codec's signature, naming the format they
    are (a JPEG saved as ``.png``) where another codec knows them."""
    try:
        with open(path, "rb") as f:
            head = f.read(max(len(m) for c in CODECS for m in c.magic))
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror or exc})") from None
    if any(head.startswith(m) for m in codec.magic):
        return
    if not head:
        raise InputError(path, "file is empty")
    actual = next((c.name for c in CODECS if any(head.startswith(m) for m in c.magic)), None)
    if actual is not None:
        raise InputError(path, f"is not a {codec.name} file: its content is {actual} (rename it "
                               f"to {next(c for c in CODECS if c.name == actual).extensions[0]})")
    raise InputError(path, f"is not a {codec.name} file (its first bytes are no {codec.name} "
                           "signature)")


def probe_ldr(path: str | os.PathLike[str]) -> FrameInfo:
    """Size, channels and bit depth of a frame file, from its header (pixels not decoded).

    Args:
        path: a PNG, TIFF or JPEG file.

    Returns:
        :class:`FrameInfo` (height, width, channels, bits).

    Raises:
        InputError: missing, unreadable, unsupported or corrupt file, or a frame beyond
            :data:`MAX_FRAME_PIXELS`.
    """
    path = Path(path)
    _check_file(path)
    codec = codec_for(path)
    _check_signature(path, codec)
    return _within_limit(path, codec.probe(path))


def read_ldr(path: str | os.PathLike[str]) -> tuple[np.ndarray, int]:
    """Read an LDR frame.

    Args:
        path: PNG (8 or 16 bit), TIFF (8 or 16 bit) or JPEG file.

    Returns:
        ``(image, bits)``: image float32 (H, W, 3) RGB code values in [0, 1]; bits 8 or 16,
        the file's bit depth.

    Raises:
        InputError: missing, unreadable, unsupported, corrupt or truncated file, or an
            unsupported channel layout (grey, grey+alpha, RGB, RGBA are read).

    Example:
        >>> image, bits = read_ldr("frames/0001.png")  # doctest: +SKIP
        >>> image.shape, image.dtype, bits  # doctest: +SKIP
        ((720, 1280, 3), dtype('float32'), 8)
    """
    path = Path(path)
    info = probe_ldr(path)  # header checks first: size limit, a PNG cut short
    codes, bits = codec_for(path).decode(path, info)
    if codes.shape[0] == 0 or codes.shape[1] == 0:
        raise InputError(path, "image is empty")
    return codes_to_float(codes, bits), bits


def write_ldr(
    path: str | os.PathLike[str],
    image: np.ndarray | torch.Tensor,
    bits: int = 8,
    *,
    quality: int = 95,
) -> Path:
    """Write an LDR frame atomically (temp file in the same folder, then rename).

    The format follows the extension: ``.png`` (8 or 16 bit), ``.tif``/``.tiff`` (8 or 16 bit,
    deflate-compressed), ``.jpg``/``.jpeg`` (8 bit, lossy). Codes are round(y * (2**bits - 1)).

    Args:
        path: destination; its folder is created if needed.
        image: code values in [0, 1]: numpy (H, W, 3) or torch (3, H, W) on any device.
        bits: 8 or 16.
        quality: JPEG quality (1-100); ignored for PNG and TIFF.

    Returns:
        The written path.

    Raises:
        InputError: bad extension or bit depth, wrong shape, NaN/inf or values outside
            [0, 1] (nothing is clamped), or the file cannot be written.
    """
    path = Path(path)
    codec = codec_for(path)
    if bits not in (8, 16):
        raise InputError(path, f"bit depth must be 8 or 16, got {bits}")
    if bits not in codec.write_bits:
        raise InputError(path, f"{codec.name} holds 8-bit codes only; write PNG or TIFF for "
                               "16 bits")
    arr = to_hwc(image, path)
    if not np.isfinite(arr).all():
        bad = int(arr.size - np.isfinite(arr).sum())
        raise InputError(path, f"image holds {bad} NaN or infinite values; nothing written")
    lo, hi = float(arr.min()), float(arr.max())
    if lo < 0.0 or hi > 1.0:
        raise InputError(path, f"code values span [{lo:.6g}, {hi:.6g}], outside [0, 1]; "
                               "nothing written")
    codes = np.round(arr * (2**bits - 1)).astype(np.uint8 if bits == 8 else np.uint16)
    with atomic_path(path) as tmp:
        try:
            codec.write(tmp, codes, bits, quality)
        except (InputError, OSError):
            raise
        except Exception as exc:  # noqa: BLE001
            raise InputError(path, f"cannot write ({describe(exc)})") from None
    return path
