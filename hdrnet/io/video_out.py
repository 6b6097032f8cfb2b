"""HDR10 video out (10-bit HEVC, PQ, BT.2020) and an SDR preview, from linear HDR frames.

The HDR frames are linear Rec.709 / sRGB-primaries RGB in EV-0 units (shared/DESIGN.md). For
HDR10 each frame goes through, in this order:

1. scale to absolute luminance: ``nits`` cd/m² per EV-0 unit (default :data:`DEFAULT_NITS`:
   1.0, the value at which an EV-0 exposure clips, becomes 100 cd/m², SDR reference white);
2. Rec.709 -> BT.2020 primaries with the ITU-R BT.2087 matrix (linear light);
3. clip to [0, 10000] cd/m² and encode with the SMPTE ST 2084 (PQ) inverse EOTF;
4. R'G'B' -> Y'CbCr with the BT.2020 non-constant-luminance matrix, 10-bit limited ("TV")
   range, chroma averaged over 2x2 blocks (4:2:0);
5. x265 (Main 10) through the ffmpeg binary that imageio-ffmpeg ships, with the colour tags
   (bt2020 / smpte2084 / bt2020nc / tv) in the container and the VUI, and HDR10 static metadata
   in SEI: mastering display (BT.709 primaries, which hold all of the data's colours, D65 white,
   peak = the clip's MaxCLL) and MaxCLL / MaxFALL measured over the whole clip.

Odd frame sizes are padded by one edge-replicated row or column (4:2:0 needs even sizes).

The SDR preview tone-maps the same luminance (1.0 -> ``nits``, 100 cd/m² = SDR white) with an
extended Reinhard curve on luminance whose white point is the clip's saturation point, keeps
the colour ratios, encodes with the sRGB curve and writes H.264 tagged BT.709.
"""

from __future__ import annotations

import contextlib
import re
import subprocess
import tempfile
from fractions import Fraction
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np
import torch

from hdrnet.io.errors import InputError, atomic_path
from hdrnet.photometry import SRGBResponse

__all__ = [
    "DEFAULT_NITS",
    "DEFAULT_FPS",
    "REC709_TO_REC2020",
    "pq_encode",
    "pq_decode",
    "hdr_to_pq",
    "pq_to_ycbcr420",
    "ycbcr420_to_pq",
    "content_light_levels",
    "sdr_tone_map",
    "hdr10_args",
    "write_hdr10_video",
    "write_sdr_video",
    "probe_video",
    "decode_frame_yuv10",
    "ffmpeg_exe",
    "sdr_path",
    "check_video_options",
    "write_videos_from_exrs",
]

#: cd/m² per EV-0 unit: 1.0 (an EV-0 exposure's clipping point) maps to SDR reference white
#: (100 cd/m², ITU-R BT.1886 / sRGB displays); e.g. ``--nits 203`` maps it to BT.2408's HDR
#: reference white instead
DEFAULT_NITS = 100.0
#: frame rate of previews and videos made from a folder of frames when ``--fps`` is not given
DEFAULT_FPS = 30.0
#: SDR reference white in cd/m² (ITU-R BT.1886): the SDR preview's 1.0
SDR_WHITE_NITS = 100.0
#: PQ's absolute peak in cd/m² (SMPTE ST 2084)
PQ_PEAK_NITS = 10000.0
# SMPTE ST 2084 constants, exact rationals from the standard
_PQ_M1 = 2610.0 / 16384.0
_PQ_M2 = 2523.0 / 4096.0 * 128.0
_PQ_C1 = 3424.0 / 4096.0
_PQ_C2 = 2413.0 / 4096.0 * 32.0
_PQ_C3 = 2392.0 / 4096.0 * 32.0
#: linear Rec.709 RGB -> linear BT.2020 RGB (ITU-R BT.2087-0, Eq. 2 with its M matrix)
REC709_TO_REC2020 = np.array([
    [0.627403896, 0.329283039, 0.043313065],
    [0.069097289, 0.919540395, 0.011362316],
    [0.016391439, 0.088013308, 0.895595253],
])
#: BT.2020 non-constant-luminance luma weights (ITU-R BT.2020, Table 4)
_KR, _KB = 0.2627, 0.0593
_KG = 1.0 - _KR - _KB
#: 10-bit limited range (ITU-R BT.2020 Table 5): Y' = 64 + 876 Y, C = 512 + 896 C
_Y_OFFSET, _Y_RANGE, _C_OFFSET, _C_RANGE = 64.0, 876.0, 512.0, 896.0
_CODE_MAX = 1023
#: Rec.709 luminance weights (ITU-R BT.709 Table 3), for the SDR tone curve
_REC709_LUMA = np.array([0.2126, 0.7152, 0.0722])
#: BT.709 primaries and D65 white in x265's master-display units of 0.00002 (G, B, R, WP)
_MASTER_PRIMARIES = "G(15000,30000)B(7500,3000)R(32000,16500)WP(15635,16450)"
#: mastering display black in cd/m² (x265 units of 0.0001 cd/m²)
_MASTER_MIN_NITS = 0.0001
_CONTAINERS = {".mp4": "mp4", ".mov": "mov", ".mkv": "matroska"}


def ffmpeg_exe() -> str:
    """The ffmpeg binary that imageio-ffmpeg ships (nothing is downloaded)."""
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


# ----------------------------------------------------------------------------- colour
def pq_encode(nits: np.ndarray) -> np.ndarray:
    """SMPTE ST 2084 inverse EOTF: absolute luminance (cd/m²) -> PQ signal in [0, 1].

    Values are clipped to [0, 10000] cd/m² first.
    """
    y = np.clip(np.asarray(nits, dtype=np.float64) / PQ_PEAK_NITS, 0.0, 1.0) ** _PQ_M1
    return ((_PQ_C1 + _PQ_C2 * y) / (1.0 + _PQ_C3 * y)) ** _PQ_M2


def pq_decode(signal: np.ndarray) -> np.ndarray:
    """SMPTE ST 2084 EOTF: PQ signal in [0, 1] -> absolute luminance in cd/m²."""
    e = np.clip(np.asarray(signal, dtype=np.float64), 0.0, 1.0) ** (1.0 / _PQ_M2)
    return PQ_PEAK_NITS * (np.maximum(e - _PQ_C1, 0.0) / (_PQ_C2 - _PQ_C3 * e)) ** (1.0 / _PQ_M1)


def _hwc(hdr: np.ndarray | torch.Tensor) -> np.ndarray:
    """(3, H, W) tensor or (H, W, 3) array -> (H, W, 3) float64 array."""
    if torch.is_tensor(hdr):
        hdr = hdr.detach().cpu().numpy()
        if hdr.ndim == 3 and hdr.shape[0] == 3:
            hdr = hdr.transpose(1, 2, 0)
    arr = np.asarray(hdr, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[-1] != 3:
        raise ValueError(f"an HDR frame must be (3, H, W) or (H, W, 3), got {arr.shape}")
    return arr


def hdr_to_pq(hdr: np.ndarray | torch.Tensor, nits: float = DEFAULT_NITS) -> np.ndarray:
    """Linear Rec.709 HDR in EV-0 units -> PQ-encoded BT.2020 R'G'B'.

    Shape:
        hdr (3, H, W) tensor or (H, W, 3) array -> (H, W, 3) float64 in [0, 1].
    """
    lin2020 = _hwc(hdr) @ REC709_TO_REC2020.T * float(nits)
    return pq_encode(lin2020)


def pq_to_ycbcr420(rgb: np.ndarray) -> bytes:
    """PQ R'G'B' -> 10-bit limited-range BT.2020 NCL Y'CbCr 4:2:0, as ffmpeg's yuv420p10le.

    Shape:
        rgb (H, W, 3) in [0, 1], H and W even -> planar bytes (Y H*W, then Cb and Cr (H/2)*(W/2),
        little-endian uint16).
    """
    h, w = rgb.shape[:2]
    if h % 2 or w % 2:
        raise ValueError(f"4:2:0 needs even sizes, got {w}x{h}")
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    y = _KR * r + _KG * g + _KB * b
    cb = (b - y) / (2.0 * (1.0 - _KB))
    cr = (r - y) / (2.0 * (1.0 - _KR))

    def pool(c: np.ndarray) -> np.ndarray:  # [H, W] -> [H/2, W/2], 2x2 block mean
        return c.reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3))

    planes = [_Y_OFFSET + _Y_RANGE * y, _C_OFFSET + _C_RANGE * pool(cb),
              _C_OFFSET + _C_RANGE * pool(cr)]
    return b"".join(np.clip(np.rint(p), 0, _CODE_MAX).astype("<u2").tobytes() for p in planes)


def ycbcr420_to_pq(data: bytes, height: int, width: int) -> np.ndarray:
    """Inverse of :func:`pq_to_ycbcr420` (chroma repeated over each 2x2 block).

    Shape:
        planar yuv420p10le bytes -> (H, W, 3) float64 PQ R'G'B' in [0, 1].
    """
    codes = np.frombuffer(data, dtype="<u2").astype(np.float64)
    n, q = height * width, (height // 2) * (width // 2)
    if codes.size != n + 2 * q:
        raise ValueError(f"{codes.size} samples do not make a {width}x{height} 4:2:0 frame")
    y = (codes[:n].reshape(height, width) - _Y_OFFSET) / _Y_RANGE

    def up(c: np.ndarray) -> np.ndarray:
        c = (c.reshape(height // 2, width // 2) - _C_OFFSET) / _C_RANGE
        return c.repeat(2, axis=0).repeat(2, axis=1)

    cb, cr = up(codes[n:n + q]), up(codes[n + q:])
    r = y + 2.0 * (1.0 - _KR) * cr
    b = y + 2.0 * (1.0 - _KB) * cb
    g = (y - _KR * r - _KB * b) / _KG
    return np.clip(np.stack([r, g, b], axis=-1), 0.0, 1.0)


def _pad_even(arr: np.ndarray) -> np.ndarray:
    """Edge-replicate one row / column where H or W is odd. Shape: (H, W, C) -> (H', W', C)."""
    h, w = arr.shape[:2]
    return np.pad(arr, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")


def content_light_levels(frames: Iterable[np.ndarray | torch.Tensor],
                         nits: float = DEFAULT_NITS) -> tuple[int, int]:
    """MaxCLL and MaxFALL (CTA-861.3) of a clip in cd/m², rounded up to integers.

    MaxCLL is the brightest max(R, G, B) of any pixel, MaxFALL the brightest frame mean of
    max(R, G, B), both on the BT.2020 linear light that is encoded (clipped to PQ's range).

    Shape:
        frames: each (3, H, W) or (H, W, 3), linear Rec.709 in EV-0 units.
    """
    max_cll = max_fall = 0.0
    for frame in frames:
        light = np.clip(_hwc(frame) @ REC709_TO_REC2020.T * float(nits), 0.0, PQ_PEAK_NITS)
        peak = light.max(axis=-1)
        max_cll = max(max_cll, float(peak.max()))
        max_fall = max(max_fall, float(peak.mean()))
    return int(np.ceil(max_cll)), int(np.ceil(max_fall))


def sdr_tone_map(hdr: np.ndarray | torch.Tensor, white: float, nits: float = DEFAULT_NITS
                 ) -> np.ndarray:
    """SDR preview: extended Reinhard on luminance, colour ratios kept, sRGB-encoded.

    L is the Rec.709 luminance in SDR-white units (``hdr * nits / 100``); the curve
    L (1 + L / Lw²) / (1 + L) maps ``white`` (EV-0 units, e.g. the saturation point
    2^-EV_min) to 1 and is near-linear in the shadows. Out-of-gamut results are clipped.

    Shape:
        hdr (3, H, W) or (H, W, 3) -> (H, W, 3) uint8 sRGB codes.
    """
    rgb = _hwc(hdr).clip(0.0, None) * (float(nits) / SDR_WHITE_NITS)
    lw = max(float(white) * float(nits) / SDR_WHITE_NITS, 1e-6)
    lum = rgb @ _REC709_LUMA
    mapped = lum * (1.0 + lum / lw**2) / (1.0 + lum)
    ratio = np.where(lum > 0.0, mapped / np.maximum(lum, 1e-12), 0.0)
    out = np.clip(rgb * ratio[..., None], 0.0, 1.0)
    codes = SRGBResponse().forward(torch.from_numpy(out)).numpy()
    return (codes * 255.0 + 0.5).astype(np.uint8)


# ----------------------------------------------------------------------------- writers
def _rate(fps: float) -> str:
    if not np.isfinite(fps) or fps <= 0:
        raise ValueError(f"frame rate must be a positive number, got {fps}")
    return str(Fraction(float(fps)).limit_denominator(1001))


def _container(path: Path) -> str:
    fmt = _CONTAINERS.get(path.suffix.lower())
    if fmt is None:
        raise InputError(path, f"video must end in {', '.join(_CONTAINERS)}")
    return fmt


def hdr10_args(size: tuple[int, int], fps: float, max_cll: int, max_fall: int, fmt: str,
               crf: float = 18.0, lossless: bool = False, preset: str = "medium") -> list[str]:
    """The ffmpeg command line (without the output file) that encodes raw yuv420p10le frames
    of ``size`` (H, W) read from stdin as HEVC Main 10 HDR10 with the given metadata."""
    peak = max(int(max_cll), 1)
    params = [
        "log-level=error", "colorprim=bt2020", "transfer=smpte2084", "colormatrix=bt2020nc",
        "range=limited", "hdr10=1", "hdr10-opt=1", "repeat-headers=1",
        f"master-display={_MASTER_PRIMARIES}L({peak * 10000},{round(_MASTER_MIN_NITS * 1e4)})",
        f"max-cll={int(max_cll)},{int(max_fall)}",
        "lossless=1" if lossless else f"crf={float(crf):g}",
    ]
    h, w = size
    tags = ["-color_range", "tv", "-color_primaries", "bt2020", "-color_trc", "smpte2084",
            "-colorspace", "bt2020nc"]
    args = [
        ffmpeg_exe(), "-hide_banner", "-loglevel", "error", "-y",
        "-f", "rawvideo", "-pix_fmt", "yuv420p10le", "-s", f"{w + w % 2}x{h + h % 2}",
        "-r", _rate(fps), *tags, "-i", "-",
        "-c:v", "libx265", "-preset", preset, "-pix_fmt", "yuv420p10le", "-profile:v", "main10",
        "-x265-params", ":".join(params), *tags,
    ]
    if fmt in ("mp4", "mov"):
        args += ["-tag:v", "hvc1"]  # the HEVC sample entry Apple players expect
    return args + ["-f", fmt]


def write_hdr10_video(frames: Iterable[np.ndarray | torch.Tensor], path: str | Path,
                      size: tuple[int, int], fps: float, max_cll: int, max_fall: int,
                      nits: float = DEFAULT_NITS, crf: float = 18.0, lossless: bool = False,
                      preset: str = "medium") -> Path:
    """Stream HDR frames into a 10-bit HEVC HDR10 file, atomically (the file appears at
    ``path`` only when every frame was encoded).

    Args:
        frames: the HDR frames in order (an iterator is consumed one frame at a time).
        path: ``.mp4``, ``.mov`` or ``.mkv``.
        size: (H, W) of the frames.
        fps: frame rate.
        max_cll, max_fall: the clip's content light levels (:func:`content_light_levels`),
            written as HDR10 static metadata; the mastering display's peak is ``max_cll``.
        nits: cd/m² per EV-0 unit.
        crf: x265 constant rate factor (lower is better; 18 is visually near-lossless).
        lossless: mathematically lossless HEVC instead (tests, archiving).
        preset: x265 speed preset.

    Shape:
        frames: each (3, H, W) tensor or (H, W, 3) array, linear Rec.709, EV-0 units.
    """
    path = Path(path)
    fmt = _container(path)
    nits = float(nits)
    if not np.isfinite(nits) or nits <= 0:
        raise ValueError(f"nits must be a positive number, got {nits}")
    size = (int(size[0]), int(size[1]))
    args = hdr10_args(size, fps, max_cll, max_fall, fmt, crf, lossless, preset)

    def chunks() -> Iterator[bytes]:
        for i, frame in enumerate(frames):
            arr = _hwc(frame)
            if arr.shape[:2] != size:
                raise ValueError(f"frame {i} is {arr.shape[1]}x{arr.shape[0]}, the video "
                                 f"{size[1]}x{size[0]}")
            yield pq_to_ycbcr420(_pad_even(hdr_to_pq(arr, nits)))

    _encode(path, args, chunks(), "HDR10")
    return path


def _encode(path: Path, args: list[str], chunks: Iterator[bytes], what: str) -> None:
    """Run ffmpeg ``args`` + a temp output, feeding raw frames on stdin; rename on success."""
    with atomic_path(path) as tmp, tempfile.TemporaryFile() as log:
        proc = subprocess.Popen([*args, str(tmp)], stdin=subprocess.PIPE,
                                stdout=subprocess.DEVNULL, stderr=log)
        try:
            for chunk in chunks:
                proc.stdin.write(chunk)
            proc.stdin.close()
        except BrokenPipeError:  # ffmpeg stopped: its message is reported below
            with contextlib.suppress(BrokenPipeError):
                proc.stdin.close()
        except BaseException:
            proc.kill()
            proc.wait()
            raise
        if proc.wait() != 0:
            log.seek(0)
            msg = log.read().decode(errors="replace").strip().splitlines()
            raise InputError(path, f"ffmpeg failed to encode the {what} video"
                                   + (f" ({msg[-1]})" if msg else ""))


def write_sdr_video(frames: Iterable[np.ndarray], path: str | Path, fps: float) -> Path:
    """Encode uint8 sRGB frames (e.g. from :func:`sdr_tone_map`) as H.264, BT.709 Y'CbCr,
    tagged BT.709 primaries / sRGB transfer, atomically.

    Shape:
        frames: each (H, W, 3) uint8, all the same size.
    """
    path = Path(path)
    fmt = _container(path)
    it: Iterator[np.ndarray] = iter(frames)
    first = _pad_even(next(it))  # 4:2:0 needs even sizes
    h, w = first.shape[:2]
    tags = ["-color_range", "tv", "-color_primaries", "bt709", "-color_trc", "iec61966-2-1",
            "-colorspace", "bt709"]
    args = [
        ffmpeg_exe(), "-hide_banner", "-loglevel", "error", "-y",
        "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", _rate(fps), "-i", "-",
        # setparams tags the frames themselves: without it Matroska files lose the tags
        "-vf", "scale=out_color_matrix=bt709:out_range=tv,format=yuv420p,setparams="
               "color_primaries=bt709:color_trc=iec61966-2-1:colorspace=bt709:range=tv",
        "-c:v", "libx264", "-crf", "18", "-preset", "medium",
        "-x264-params", "colorprim=bt709:transfer=iec61966-2-1:colormatrix=bt709:range=tv",
        *tags, "-f", fmt,
    ]

    def chunks() -> Iterator[bytes]:
        yield np.ascontiguousarray(first, dtype=np.uint8).tobytes()
        for frame in it:
            yield np.ascontiguousarray(_pad_even(frame), dtype=np.uint8).tobytes()

    _encode(path, args, chunks(), "SDR")
    return path


# ----------------------------------------------------------------------------- reading back
_STREAM = re.compile(r"Video: (?P<codec>\w+)(?: \((?P<profile>[^)]*)\))?.*?, "
                     r"(?P<pix_fmt>\w+)\((?P<range>tv|pc)?,? ?(?P<colour>[\w/-]+)?")
_FPS = re.compile(r"([\d.]+) fps")
_SIZE = re.compile(r", (\d+)x(\d+)")


def probe_video(path: str | Path) -> dict[str, str | float | int | None]:
    """Stream facts parsed from ``ffmpeg -i`` (ffprobe may be absent) plus the HDR10 SEI of
    the first frame (``showinfo``).

    Returns:
        ``codec``, ``profile``, ``pix_fmt``, ``color_range``, ``colorspace``,
        ``color_primaries``, ``color_trc``, ``fps``, ``width``, ``height``, ``max_cll``,
        ``max_fall``, ``master_max_nits`` (None where absent).
    """
    path = Path(path)
    res = subprocess.run([ffmpeg_exe(), "-hide_banner", "-i", str(path), "-frames:v", "1",
                          "-vf", "showinfo", "-f", "null", "-"], capture_output=True, text=True)
    line = next((ln for ln in res.stderr.splitlines() if "Video:" in ln), None)
    if line is None:
        raise InputError(path, "no video stream found")
    m = _STREAM.search(line)
    colour = (m.group("colour") or "").split("/") if m else []
    colour += [None] * (3 - len(colour))
    if len(colour) == 4 or (colour[0] and colour[1] is None):  # one name for all three
        colour = [colour[0]] * 3
    fps, size = _FPS.search(line), _SIZE.search(line)
    cll = re.search(r"MaxCLL=(\d+), MaxFALL=(\d+)", res.stderr)
    master = re.search(r"max_luminance=([\d.]+)", res.stderr)
    return {
        "codec": m.group("codec") if m else None,
        "profile": m.group("profile") if m else None,
        "pix_fmt": m.group("pix_fmt") if m else None,
        "color_range": m.group("range") if m else None,
        "colorspace": colour[0], "color_primaries": colour[1], "color_trc": colour[2],
        "fps": float(fps.group(1)) if fps else None,
        "width": int(size.group(1)) if size else None,
        "height": int(size.group(2)) if size else None,
        "max_cll": int(cll.group(1)) if cll else None,
        "max_fall": int(cll.group(2)) if cll else None,
        "master_max_nits": float(master.group(1)) if master else None,
    }


def decode_frame_yuv10(path: str | Path, index: int, height: int, width: int) -> bytes:
    """Decode frame ``index`` of a video to raw yuv420p10le bytes, without colour conversion.

    Shape:
        -> H*W*3/2 little-endian uint16 samples (planar Y, Cb, Cr).
    """
    res = subprocess.run(
        [ffmpeg_exe(), "-hide_banner", "-loglevel", "error", "-i", str(path), "-vf",
         f"select=eq(n\\,{int(index)})", "-frames:v", "1", "-f", "rawvideo", "-pix_fmt",
         "yuv420p10le", "-"], capture_output=True)
    expected = height * width * 3 // 2 * 2
    if res.returncode != 0 or len(res.stdout) != expected:
        raise InputError(Path(path), f"cannot decode frame {index} "
                                     f"({res.stderr.decode(errors='replace').strip()[-200:]})")
    return res.stdout


# ----------------------------------------------------------------------------- from EXRs
def sdr_path(video: str | Path) -> Path:
    """Where the SDR preview of an HDR10 video goes: ``out.mp4`` -> ``out.sdr.mp4``."""
    video = Path(video)
    return video.with_name(f"{video.stem}.sdr{video.suffix}")


def check_video_options(path: str | Path, fps: float, nits: float) -> None:
    """Refuse a bad ``--video`` / ``--fps`` / ``--nits`` before any work is done.

    Raises:
        InputError: the video's extension is not a supported container.
        ValueError: fps or nits is not a positive finite number.
    """
    _container(Path(path))
    _rate(fps)
    if not np.isfinite(nits) or nits <= 0:
        raise ValueError(f"--nits must be a positive number of cd/m² per EV-0 unit, got {nits}")


def write_videos_from_exrs(exrs: list[Path], path: str | Path, fps: float, white: float,
                           nits: float = DEFAULT_NITS, lossless: bool = False) -> list[Path]:
    """The HDR10 video at ``path`` and its SDR preview (:func:`sdr_path`) from EXR frames.

    Reads the EXRs once for MaxCLL / MaxFALL, once to encode HDR10 and once for the SDR
    preview, so memory holds one frame at a time.

    Args:
        exrs: the frames in order.
        path: the HDR10 video.
        fps: frame rate.
        white: the SDR tone curve's white point in EV-0 units (e.g. 2^-EV_min).
        nits: cd/m² per EV-0 unit.
        lossless: lossless HEVC.

    Returns:
        [HDR10 video, SDR preview].
    """
    from hdrnet.io.exr import read_exr

    def frames() -> Iterator[np.ndarray]:
        for exr in exrs:
            yield read_exr(exr)[0]

    first = read_exr(exrs[0])[0]
    max_cll, max_fall = content_light_levels(frames(), nits)
    hdr10 = write_hdr10_video(frames(), path, first.shape[:2], fps, max_cll, max_fall, nits,
                              lossless=lossless)
    sdr = write_sdr_video((sdr_tone_map(f, white, nits) for f in frames()), sdr_path(path), fps)
    return [hdr10, sdr]
