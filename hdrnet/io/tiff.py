"""TIFF frames: 8 and 16 bits; grey or RGB, with at most one alpha channel.

tifffile reads the layout and decodes uncompressed and deflate TIFF. Compressions that
tifffile cannot decode without ``imagecodecs`` (LZW, PackBits, ...) go through OpenCV's
libtiff at 16 bits (``IMREAD_UNCHANGED`` keeps uint16) and Pillow at 8 bits.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import imageio.v3 as iio
import numpy as np
import tifffile

from hdrnet.io.codec_base import CHANNEL_HELP, Codec, FrameInfo, cv2_decode_16bit, describe, to_rgb
from hdrnet.io.errors import InputError
from hdrnet.io.native import library_logs_quiet


def _axes(axes: str) -> str:
    """tifffile's axes with colour samples named ``S`` (some versions say ``C``)."""
    return axes.replace("C", "S")


class _Layout(NamedTuple):
    height: int
    width: int
    channels: int
    bits: int
    grey_alpha: bool
    invert: bool  # min-is-white


def _layout(tif: tifffile.TiffFile, path: Path) -> _Layout:
    """Check a TIFF holds one 8/16-bit grey or RGB image and describe its layout."""
    if not tif.series:
        raise InputError(path, "TIFF holds no image")
    series = tif.series[0]
    page = tif.pages[0]
    axes = _axes(series.axes)
    extra = [n for a, n in zip(axes, series.shape) if a not in "YXS" and n > 1]
    if extra or len(tif.series) > 1 or not {"Y", "X"} <= set(axes):
        count = int(np.prod(extra)) if extra else len(tif.series)
        raise InputError(path, f"TIFF holds {count} images; a frame must be a single image")
    dims = dict(zip(axes, series.shape))
    if series.dtype == np.uint8:
        bits = 8
    elif series.dtype == np.uint16:
        bits = 16
    else:
        raise InputError(path, f"TIFF holds {series.dtype} samples; "
                               "an LDR frame holds 8- or 16-bit integers")
    if page.bitspersample != bits:
        raise InputError(path, f"TIFF has {page.bitspersample}-bit samples; "
                               "hdrnet reads 8- or 16-bit TIFF")
    photometric = int(page.photometric)
    if photometric in (0, 1):  # min-is-white, min-is-black
        base = 1
    elif photometric == 2:
        base = 3
    else:
        name = getattr(page.photometric, "name", str(photometric))
        raise InputError(path, f"TIFF has {name} colour; hdrnet reads grey or RGB TIFF")
    channels = page.samplesperpixel
    alpha = tuple(int(e) for e in page.extrasamples)
    if channels == base + 1 and (base == 3 or alpha[:1] in ((1,), (2,))):
        pass  # one extra (alpha) channel, dropped on reading
    elif channels != base:
        raise InputError(path, f"has {channels} channels; {CHANNEL_HELP}")
    return _Layout(
        height=int(dims["Y"]),
        width=int(dims["X"]),
        channels=int(channels),
        bits=bits,
        grey_alpha=base == 1 and channels == 2,
        invert=photometric == 0,
    )


def probe(path: Path) -> FrameInfo:
    """The frame's size, channels and bit depth from its first directory."""
    try:
        with library_logs_quiet("tifffile"), tifffile.TiffFile(path) as tif:
            lay = _layout(tif, path)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - any parser failure is a bad file
        raise InputError(path, f"cannot read the TIFF; the file is corrupt or truncated "
                               f"({describe(exc)})") from None
    return FrameInfo(lay.height, lay.width, lay.channels, lay.bits)


def _decode_cv2(path: Path, layout: _Layout) -> np.ndarray:
    """A compressed 16-bit TIFF through OpenCV, min-is-white inverted as tifffile's path does."""
    codes, _ = cv2_decode_16bit(path, "TIFF")
    if codes is None:
        raise InputError(path, "cannot decode the compressed 16-bit TIFF; the file is corrupt "
                               "or truncated")
    return 65535 - codes if layout.invert else codes


def decode(path: Path, info: FrameInfo) -> tuple[np.ndarray, int]:
    """(codes (H, W, 3), bits) of a TIFF (its layout is read again from the open file, which
    decoding needs anyway; ``info`` is its probed header)."""
    try:
        with library_logs_quiet("tifffile"), tifffile.TiffFile(path) as tif:
            layout = _layout(tif, path)
            axes_read = tif.series[0].axes
            try:
                codes = tif.series[0].asarray()
            except (KeyError, ValueError) as exc:  # a codec that needs imagecodecs
                if "imagecodecs" not in str(exc):
                    raise
                codes = None
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - any decoder failure is a bad file
        raise InputError(
            path, f"cannot read the TIFF; the file is corrupt or truncated ({describe(exc)})"
        ) from None
    if codes is None:
        if layout.bits != 8:
            codes = _decode_cv2(path, layout)
            return to_rgb(codes, path, grey_alpha=layout.grey_alpha), layout.bits
        try:  # Pillow decodes LZW/PackBits/JPEG TIFF at 8 bits
            codes = iio.imread(path, plugin="pillow")
        except Exception as exc:  # noqa: BLE001
            raise InputError(path, f"cannot decode the TIFF ({describe(exc)})") from None
    else:
        axes = _axes(axes_read)
        # drop length-1 axes other than Y, X, S, then order as (Y, X[, S])
        keep = [i for i, a in enumerate(axes) if a in "YXS"]
        codes = codes.reshape([codes.shape[i] for i in keep])
        order = [axes[i] for i in keep]
        codes = np.transpose(codes, [order.index(a) for a in "YXS" if a in order])
        if layout.invert:  # Pillow applies min-is-white itself; tifffile gives raw codes
            codes = (2**layout.bits - 1) - codes
    return to_rgb(codes, path, grey_alpha=layout.grey_alpha), layout.bits


def write(tmp: Path, codes: np.ndarray, bits: int, quality: int) -> None:
    """Write codes as deflate-compressed RGB TIFF (``quality`` unused)."""
    tifffile.imwrite(tmp, codes, photometric="rgb", compression="zlib")


#: classic TIFF and BigTIFF, little- and big-endian
SIGNATURES = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")
CODEC = Codec(name="TIFF", extensions=(".tif", ".tiff"), magic=SIGNATURES,
              write_bits=(8, 16), probe=probe, decode=decode, write=write)
