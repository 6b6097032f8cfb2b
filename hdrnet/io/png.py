"""PNG frames: 8 (or fewer) and 16 bits; grey, grey+alpha, RGB, RGBA, palette.

The header is read and checked (size, depth, colour type, the closing IEND chunk) before any
decoder runs. 8-bit PNG is decoded by Pillow; 16-bit PNG by OpenCV, because Pillow reduces
16-bit colour PNG to 8 bits.
"""

from __future__ import annotations

import struct
import warnings
import zlib
from pathlib import Path

import imageio.v3 as iio
import numpy as np

from hdrnet.io.codec_base import (
    Codec,
    FrameInfo,
    cv2_decode_16bit,
    describe,
    to_rgb,
)
from hdrnet.io.errors import InputError
from hdrnet.io.native import png_has_end

SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: PNG colour type -> channels: grey, RGB, palette (decoded to RGB), grey+alpha, RGBA
CHANNELS = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}
#: zlib level of every PNG written (0-9): 1, the fastest that compresses. A 1080p preview
#: frame (8-bit RGB, a photo-textured synthetic scene) takes 0.245 s at level 1 and 0.759 s at
#: Pillow's default 6, for a file 12 % larger (3.35 against 2.98 MB; `python
#: benchmarks/write_costs.py`); the reconstruct command writes one per frame with --preview
#: (docs/speed_history.md, "The command's own writes")
PNG_LEVEL = 1


def png_header(path: Path) -> tuple[int, int, int, int]:
    """(height, width, bit depth, colour type) from a PNG's IHDR chunk; the file must also end
    with its IEND chunk (a cut-short file is an interrupted copy: refused, not warned)."""
    try:
        with open(path, "rb") as f:
            head = f.read(33)
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror or exc})") from None
    if head[:8] != SIGNATURE:
        raise InputError(path, "is not a PNG file")
    if len(head) < 33 or head[12:16] != b"IHDR":
        raise InputError(path, "PNG header is corrupt or truncated")
    width, height = struct.unpack(">II", head[16:24])
    depth, colour = head[24], head[25]
    if colour not in CHANNELS or depth not in (1, 2, 4, 8, 16) or not (width and height):
        raise InputError(path, "PNG header is corrupt")
    try:
        complete = png_has_end(path)
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror or exc})") from None
    if not complete:
        raise InputError(path, "PNG is corrupt or truncated: its end (the IEND chunk) is "
                               "missing")
    return height, width, depth, colour


def probe(path: Path) -> FrameInfo:
    """The frame's size, channels and bit depth (8 for depths below 8) from its header."""
    height, width, depth, colour = png_header(path)
    return FrameInfo(height, width, CHANNELS[colour], 16 if depth == 16 else 8)


def decode(path: Path, info: FrameInfo) -> tuple[np.ndarray, int]:
    """(codes (H, W, 3), bits) of a PNG whose header :func:`probe` read as ``info``."""
    if info.bits == 16:
        codes, libpng = cv2_decode_16bit(path, "PNG")
        if codes is None:
            why = f" ({libpng})" if libpng else ""
            raise InputError(path, f"cannot decode the PNG; the file is corrupt or truncated{why}")
        return to_rgb(codes, path, grey_alpha=False), 16  # OpenCV gives grey+alpha as RGBA
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # Pillow's; the size limit is checked from the header
            codes = iio.imread(path, plugin="pillow")
    except Exception as exc:  # noqa: BLE001 - any decoder failure is a bad file
        raise InputError(
            path, f"cannot decode the PNG; the file is corrupt or truncated ({describe(exc)})"
        ) from None
    return to_rgb(codes, path, grey_alpha=info.channels == 2), 8


def write(tmp: Path, codes: np.ndarray, bits: int, quality: int) -> None:
    """Write codes as PNG at zlib level :data:`PNG_LEVEL`: Pillow at 8 bits, OpenCV at 16
    (``quality`` unused)."""
    if bits == 16:
        import cv2

        ok, buf = cv2.imencode(".png", np.ascontiguousarray(codes[..., ::-1]),
                               [cv2.IMWRITE_PNG_COMPRESSION, PNG_LEVEL])
        if not ok:
            raise RuntimeError("OpenCV could not encode the PNG")
        tmp.write_bytes(buf.tobytes())
    else:
        iio.imwrite(tmp, codes, plugin="pillow", extension=".png", compress_level=PNG_LEVEL)


def raw_png(codes: np.ndarray, header_size: tuple[int, int] | None = None) -> bytes:
    """An 8-bit RGB PNG assembled chunk by chunk, with no image library: for crafting test and
    fuzz files byte for byte.

    Args:
        codes: (H, W, 3) uint8.
        header_size: (width, height) to state in the IHDR chunk instead of the real size (a
            header that lies, e.g. a decompression bomb).
    """
    h, w, _ = codes.shape
    width, height = header_size or (w, h)
    raw = b"".join(b"\x00" + codes[r].tobytes() for r in range(h))  # filter type 0 per row

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data)))
    return (SIGNATURE + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


CODEC = Codec(name="PNG", extensions=(".png",), magic=(SIGNATURE,), write_bits=(8, 16),
              probe=probe, decode=decode, write=write)
