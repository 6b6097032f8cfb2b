"""JPEG frames (8 bits; grey and CMYK are converted to RGB), decoded by Pillow.

Pillow rather than OpenCV: OpenCV's CMYK conversion differs from Pillow's by one code
(measured on a CMYK JPEG, Pillow 13 / OpenCV 5.1) and OpenCV applies EXIF orientation
unless told not to, so switching would change decoded frames.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import imageio.v3 as iio
import numpy as np

from hdrnet.io.codec_base import Codec, FrameInfo, describe, to_rgb
from hdrnet.io.errors import InputError


def probe(path: Path) -> FrameInfo:
    """The frame's size from its header (3 channels, 8 bits)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # Pillow's decompression-bomb warning: the size
            props = iio.improps(path, plugin="pillow")  # limit is checked by the registry
    except Exception as exc:  # noqa: BLE001 - any parser failure is a bad file
        raise InputError(path, f"cannot read the JPEG; the file is corrupt or truncated "
                               f"({describe(exc)})") from None
    return FrameInfo(int(props.shape[0]), int(props.shape[1]), 3, 8)


def decode(path: Path, info: FrameInfo) -> tuple[np.ndarray, int]:
    """(codes (H, W, 3), 8) of a JPEG (``info``, its probed header, is not needed)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # Pillow's; the size limit is checked from the header
            codes = iio.imread(path, plugin="pillow", mode="RGB")
    except Exception as exc:  # noqa: BLE001
        raise InputError(
            path, f"cannot decode the JPEG; the file is corrupt or truncated ({describe(exc)})"
        ) from None
    return to_rgb(codes, path, grey_alpha=False), 8


def write(tmp: Path, codes: np.ndarray, bits: int, quality: int) -> None:
    """Write 8-bit codes as JPEG at ``quality`` (1-100)."""
    iio.imwrite(tmp, codes, plugin="pillow", extension=".jpg", quality=int(quality))


CODEC = Codec(name="JPEG", extensions=(".jpg", ".jpeg"), magic=(b"\xff\xd8\xff",),
              write_bits=(8,), probe=probe, decode=decode, write=write)
