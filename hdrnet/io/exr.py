"""OpenEXR HDR frames: linear RGB in EV-0 units (shared/DESIGN.md).

Files are single-part scanline EXRs with channels R, G, B, stored as half floats by default
(float32 on request), PIZ-compressed (lossless) by default, with header attributes for the
frame (e.g. ``ev``, ``exposure_time``, ``frame_index``, ``source_file``) and always
``hdrnet_version``. Writes are atomic: a temp file in the destination's folder, renamed into
place, so a crash or an error never leaves a partial EXR.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import OpenEXR
import torch

from hdrnet.io.codec_base import describe, to_hwc
from hdrnet.io.errors import InputError, atomic_path
from hdrnet.io.native import native_stderr_captured

__all__ = ["COMPRESSIONS", "HALF_MAX", "attribute_text", "read_exr", "write_exr"]

#: Compression names accepted by :func:`write_exr`; all but ``dwaa`` are lossless.
COMPRESSIONS = {
    "none": OpenEXR.NO_COMPRESSION,
    "zip": OpenEXR.ZIP_COMPRESSION,
    "piz": OpenEXR.PIZ_COMPRESSION,
    "dwaa": OpenEXR.DWAA_COMPRESSION,
}
#: Largest finite half-float value.
HALF_MAX = 65504.0
#: ``chromaticities`` written into every EXR: the data's primaries and white point, ITU-R BT.709
#: (= sRGB) red, green, blue and D65 white as CIE 1931 (x, y), OpenEXR's 8-tuple order
REC709_CHROMATICITIES = (0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.3290)
# header attributes that describe the file's structure, not the frame
_STRUCTURAL = frozenset({
    "channels", "chunkCount", "compression", "dataWindow", "displayWindow", "lineOrder",
    "name", "pixelAspectRatio", "screenWindowCenter", "screenWindowWidth", "tiles", "type",
    "version",
})
_INT32 = (-(2**31), 2**31 - 1)
#: the first four bytes of every OpenEXR file (the format's magic number 20000630)
_EXR_MAGIC = b"\x76\x2f\x31\x01"


def attribute_text(value: str) -> str:
    """A string as an EXR header stores it: UTF-8, so the undecodable bytes of a non-UTF-8
    file name (lone surrogates in Python) are kept as ``\\xNN`` escapes."""
    return value.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


def _attribute(path: Path, name: object, value: object) -> str | int | float:
    """Check one user attribute and convert it to a type OpenEXR stores."""
    if not isinstance(name, str) or not name:
        raise InputError(path, f"attribute name {name!r} must be a non-empty string")
    if name in _STRUCTURAL:
        raise InputError(path, f"attribute {name!r} is reserved by OpenEXR")
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, os.PathLike):
        value = os.fspath(value)
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, str):
        return attribute_text(value)
    if isinstance(value, int):
        if not _INT32[0] <= value <= _INT32[1]:
            raise InputError(path, f"attribute {name!r} = {value} does not fit a 32-bit int")
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise InputError(path, f"attribute {name!r} is {value}, not a finite number")
        return value
    raise InputError(path, f"attribute {name!r} has type {type(value).__name__}; "
                           "use str, int or float")


def write_exr(
    path: str | os.PathLike[str],
    image: np.ndarray | torch.Tensor,
    *,
    half: bool = True,
    compression: str = "piz",
    attributes: dict[str, str | int | float] | None = None,
) -> Path:
    """Write a linear RGB image as an OpenEXR file, atomically.

    Nothing is clamped: NaN/inf are refused, negative values are written as they are, and
    values beyond the half-float range (65504) are refused when ``half`` is set.

    Args:
        path: destination, e.g. ``out/0001.exr``; its folder is created if needed.
        image: numpy (H, W, 3) or torch (3, H, W) on any device, any real dtype, contiguous
            or not.
        half: store half floats (default) or float32.
        compression: ``"none"``, ``"zip"``, ``"piz"`` (default; lossless) or ``"dwaa"``
            (lossy).
        attributes: extra header attributes, str / int (32-bit) / float (stored as 32-bit
            float), e.g. ``{"ev": -2.0, "exposure_time": 0.01, "frame_index": 3,
            "source_file": "0003.png"}``. ``hdrnet_version`` and ``chromaticities``
            (:data:`REC709_CHROMATICITIES`) are always added.

    Returns:
        The written path.

    Raises:
        InputError: naming ``path``: wrong shape or dtype, NaN/inf values, half overflow,
            unknown compression, a bad attribute, or the file cannot be written. On any
            error nothing is left at ``path`` (an existing file there is untouched) and no
            temp file remains.

    Example:
        >>> write_exr("out/0001.exr", hdr, attributes={"ev": -2.0})  # doctest: +SKIP
    """
    from hdrnet import __version__

    path = Path(path)
    key = str(compression).lower()
    if key not in COMPRESSIONS:
        raise InputError(path, f"unknown EXR compression {compression!r}; "
                               f"use {', '.join(COMPRESSIONS)}")
    arr = to_hwc(image, path)
    finite = np.isfinite(arr)
    if not finite.all():
        bad = int(arr.size - finite.sum())
        raise InputError(path, f"image holds {bad} NaN or infinite values; nothing written")
    if half:
        peak = float(np.abs(arr).max())
        if peak > HALF_MAX:
            raise InputError(path, f"values reach {peak:.6g}, beyond the half-float range "
                                   f"({HALF_MAX:g}); write with half=False")
    header: dict[str, Any] = {"compression": COMPRESSIONS[key], "type": OpenEXR.scanlineimage}
    for name, value in (attributes or {}).items():
        header[name] = _attribute(path, name, value)
    header["hdrnet_version"] = str(__version__)
    header["chromaticities"] = REC709_CHROMATICITIES
    pixels = np.ascontiguousarray(arr, dtype=np.float16 if half else np.float32)  # (H, W, 3)
    with atomic_path(path) as tmp:
        try:
            # a bytes path: a file name that is not UTF-8 cannot pass OpenEXR as str
            OpenEXR.File(header, {"RGB": pixels}).write(os.fsencode(tmp))
        except Exception as exc:  # noqa: BLE001 - OpenEXR raises RuntimeError on I/O errors
            raise InputError(path, f"cannot write the EXR ({describe(exc)})") from None
    return path


def read_exr(path: str | os.PathLike[str]) -> tuple[np.ndarray, dict[str, Any]]:
    """Read an OpenEXR file's RGB image and header attributes (first part only).

    Channels R, G, B are read (A and others ignored); a luminance-only file (channel Y) is
    replicated to RGB.

    Args:
        path: the EXR file.

    Returns:
        ``(image, attributes)``: image float32 (H, W, 3), linear; attributes the header
        entries other than OpenEXR's structural ones (channels, compression, windows, ...),
        e.g. ``{"ev": -2.0, "hdrnet_version": "0.1.0"}``.

    Raises:
        InputError: naming ``path``: missing file, not an EXR, corrupt or truncated file,
            no R/G/B or Y channels, subsampled or integer channels, NaN or inf values.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(path, "no such file")
    if path.is_dir():
        raise InputError(path, "is a folder, not an EXR file")
    try:
        with open(path, "rb") as f:
            is_exr = f.read(4) == _EXR_MAGIC
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror or exc})") from None
    if not is_exr:
        raise InputError(path, "is not an OpenEXR file")
    try:
        # OpenEXR prints its own complaints on fds 1 and 2: kept off the terminal
        with native_stderr_captured(stdout=True), OpenEXR.File(
                os.fsencode(path), separate_channels=True) as exr:
            header = dict(exr.header())
            channels = dict(exr.channels())
    except Exception as exc:  # noqa: BLE001 - any decoder failure is a bad file
        raise InputError(
            path, f"cannot read the EXR; the file is corrupt or truncated ({describe(exc)})"
        ) from None
    if {"R", "G", "B"} <= channels.keys():
        planes = [channels[c] for c in "RGB"]
    elif "Y" in channels:
        planes = [channels["Y"]] * 3
    else:
        found = ", ".join(sorted(channels)[:8]) or "none"
        raise InputError(path, f"has no R, G, B (or Y) channels; found {found}")
    arrays = []
    for ch in planes:
        if ch.xSampling != 1 or ch.ySampling != 1:
            raise InputError(path, f"channel {ch.name} is subsampled "
                                   f"({ch.xSampling}x{ch.ySampling}); hdrnet reads "
                                   "full-resolution RGB")
        pixels = ch.pixels
        if pixels is None or pixels.dtype not in (np.float16, np.float32):
            kind = "no" if pixels is None else f"{pixels.dtype}"
            raise InputError(path, f"channel {ch.name} holds {kind} values; expected half or "
                                   "float")
        arrays.append(pixels)
    image = np.stack(arrays, axis=-1).astype(np.float32, copy=False)  # (H, W, 3)
    finite = np.isfinite(image)
    if not finite.all():
        bad = int(image.size - finite.sum())
        raise InputError(path, f"holds {bad} NaN or infinite values")
    attributes = {k: v for k, v in header.items() if k not in _STRUCTURAL}
    return np.ascontiguousarray(image), attributes
