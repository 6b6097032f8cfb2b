"""``hdrnet reconstruct INPUT --exposures -2,1 --response srgb --output DIR``.

Writes ``DIR/<input stem>.exr`` for every input frame (linear HDR in EV-0 units, half float,
lossless PIZ by default, exposure attributes). Frames already written are skipped unless
``--overwrite``, so an interrupted run resumes where it stopped; every file is written
atomically. ``--preview`` also writes tone-mapped PNGs (``DIR/preview/``) and ``DIR/preview.mp4``.
"""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

import numpy as np
import torch
from jsonargparse import Namespace

from hdrnet.cli.parsing import (
    VALUES_RULE,
    CommandParser,
    integer,
    positive_int,
    power_of_two,
    real,
)
from hdrnet.photometry import get_response, tonemapped

__all__ = ["build_parser", "main", "tone_map_preview", "write_preview_video"]


def build_parser() -> CommandParser:
    """The options of ``hdrnet reconstruct``."""
    p = CommandParser(
        "hdrnet reconstruct", "Reconstruct linear HDR frames (EXR) from an alternating-exposure LDR clip.",
        epilog=VALUES_RULE)
    p.add_argument("input", help="a folder of frames (PNG/TIFF/JPEG) or a video file")
    p.add_argument("--output", "-o", required=True, help="output folder")
    p.add_argument("--exposures", default=None,
                   help="EV cycle from the first frame, e.g. -2,1 or -2,0,2; 'auto' finds it "
                        "(EXIF exposure times, else the frames; darkest = EV -2); default: "
                        "the exposures sidecar file in the input folder")
    p.add_argument("--exposure-offset", type=integer, default=0,
                   help="position in the cycle of the first frame (default 0)")
    p.add_argument("--response", default="srgb",
                   help="camera response: srgb, linear, gamma[:γ], sigmoid[:n,σ] or a table file")
    p.add_argument("--model", default=None,
                   help="checkpoint or weights file (default: the shipped model)")
    p.add_argument("--device", default="cpu", help="cpu, cuda, cuda:1, ...")
    p.add_argument("--precision", default="fp32", choices=["fp32", "fp16", "bf16"],
                   help="fp16/bf16 use CUDA autocast")
    p.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads")
    p.add_argument("--scale", type=power_of_two, default=None,
                   help="flow/head resolution factor (default: automatic by frame size)")
    p.add_argument("--no-denoise", action="store_true",
                   help="skip the merged frames' noise filter (keeps the cameras' grain)")
    p.add_argument("--float32", action="store_true", help="write float32 EXRs (default half)")
    p.add_argument("--compression", default="piz", choices=["piz", "zip", "dwaa", "none"])
    p.add_argument("--preview", action="store_true",
                   help="also write tone-mapped PNGs and an MP4 preview")
    p.add_argument("--overwrite", action="store_true", help="recompute frames already written")
    p.add_argument("--video", default=None, metavar="OUT.mp4",
                   help="also write a 10-bit HEVC HDR10 video (PQ, BT.2020) there, and its SDR "
                        "preview beside it (OUT.sdr.mp4); .mp4, .mov or .mkv")
    p.add_argument("--nits", type=real, default=None,
                   help="cd/m2 per EV-0 unit in the HDR10 video (default 100: 1.0, where an "
                        "EV-0 exposure clips, is SDR reference white)")
    p.add_argument("--video-lossless", action="store_true",
                   help="lossless HEVC for --video (large files; archiving)")
    p.add_argument("--fps", type=real, default=None,
                   help="frame rate of the preview and video (default: the input video's, "
                        "30 for a folder of frames)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def tone_map_preview(hdr: torch.Tensor, ev_min: float) -> np.ndarray:
    """The metrics' μ-law tone map of (3, H, W) HDR as an (H, W, 3) uint8 image."""
    t = tonemapped(hdr, ev_min)
    return (t.clamp(0, 1).permute(1, 2, 0).numpy() * 255.0 + 0.5).astype(np.uint8)


def write_preview_video(pngs: list[Path], path: Path, fps: float = 12.0) -> None:
    """Encode tone-mapped PNGs into an H.264 MP4 (atomically)."""
    import imageio.v3 as iio
    import imageio_ffmpeg

    from hdrnet.io.errors import atomic_path

    first = iio.imread(pngs[0])
    h, w = first.shape[:2]
    with atomic_path(path) as tmp:  # the temp name has no .mp4: the format is named
        writer = imageio_ffmpeg.write_frames(str(tmp), (w, h), fps=fps, codec="libx264",
                                             pix_fmt_out="yuv420p", macro_block_size=1,
                                             output_params=["-crf", "18", "-f", "mp4"])
        writer.send(None)
        try:
            for png in pngs:
                frame = iio.imread(png)[..., :3]
                writer.send(np.ascontiguousarray(frame))
        finally:
            writer.close()


def main(argv: list[str] | None = None) -> int:
    """Run ``hdrnet reconstruct``: 0 on success, 2 on bad input (one line on stderr), 130
    when interrupted; a bad option exits with status 2 (``SystemExit``) after the usage."""
    args = build_parser().parse_args(argv)
    from hdrnet.io.errors import one_line

    # library warnings (torch, Pillow) never ride along with an error; after a successful
    # run each one is reported on one line
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        code = _run(args)
    if code == 0:
        for text in dict.fromkeys(one_line(w.message) for w in caught):
            print(f"hdrnet reconstruct: warning: {text}", file=sys.stderr)
    return code


def _out_of_memory(exc: BaseException) -> bool:
    text = str(exc)
    return isinstance(exc, MemoryError) or "out of memory" in text or "can't allocate" in text


def _run(args: Namespace) -> int:
    opened: list = []  # the input, closed however the run ends (a video's ffmpeg and pipes)
    try:
        return _reconstruct(args, opened)
    finally:
        for seq in opened:
            seq.close()


def _reconstruct(args: Namespace, opened: list) -> int:
    from hdrnet.inference import CheckpointError, Reconstructor
    from hdrnet.io import InputError, write_ldr
    from hdrnet.io.errors import one_line, remove_stale_temps
    from hdrnet.io.outputs import FrameWriter

    try:
        try:
            response = get_response(args.response)
        except ValueError as exc:
            raise InputError("--response", str(exc)) from None
        seq = _open_sequence(args, response)
        opened.append(seq)
        out_dir = Path(args.output)
        if out_dir.exists() and not out_dir.is_dir():
            raise InputError(out_dir, "is a file; --output must be a folder")
        out_dir.mkdir(parents=True, exist_ok=True)
        writer = FrameWriter.for_sequence(out_dir, seq, half=not args.float32,
                                          compression=args.compression)
        targets = writer.targets
        # resume: verify what is there (readable, right size and attributes), remove the
        # temp files of a killed run
        plan = writer.plan(seq.size, seq.exposures, seq.paths, overwrite=args.overwrite)
        remove_stale_temps(out_dir / "preview")
        todo = plan.todo
        k = len(set(seq.exposures))
        rec = Reconstructor(args.model, num_exposures=k, device=args.device,
                            precision=args.precision, threads=args.threads, scale=args.scale,
                            denoise=not args.no_denoise)
        fps, nits = _video_options(args, seq)
    except (InputError, CheckpointError, ValueError, OSError) as exc:
        print(f"hdrnet reconstruct: error: {one_line(exc)}", file=sys.stderr)
        return 2

    ev_min = min(seq.exposures)
    sources, names = seq.paths, seq.names
    preview_dir = out_dir / "preview"
    skipped = len(targets) - len(todo)
    if skipped and not args.quiet:
        print(f"{skipped} of {len(targets)} frames already in {out_dir}, skipping them "
              f"(--overwrite recomputes)")
    if plan.redo and not args.quiet:
        print(f"{plan.redo} unreadable frame file(s) in {out_dir}: recomputing them")
    from tqdm import tqdm

    bar = tqdm(total=len(todo), unit="frame", disable=args.quiet, desc="reconstruct")
    start = time.perf_counter()
    try:
        for i, hdr in rec.stream(seq, seq.exposures, response, only=todo):
            writer.write(i, hdr, seq.exposures[i], sources[i])
            if args.preview:
                write_ldr(preview_dir / f"{names[i]}.png",
                          tone_map_preview(hdr, ev_min).astype(np.float32) / 255.0, bits=8)
            bar.update(1)
    except (InputError, ValueError, OSError) as exc:
        bar.close()
        print(f"hdrnet reconstruct: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except (MemoryError, RuntimeError) as exc:
        if not _out_of_memory(exc):
            raise
        bar.close()
        print(f"hdrnet reconstruct: error: out of memory at {seq.size[1]}x{seq.size[0]} "
              "(try --scale 2 or 4, or fewer --threads)", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        bar.close()
        print(f"hdrnet reconstruct: interrupted; rerun the same command to resume "
              f"({out_dir})", file=sys.stderr)
        return 130
    bar.close()
    elapsed = time.perf_counter() - start
    if args.preview:
        pngs = [preview_dir / f"{name}.png" for name in names]
        for i in [i for i, p in enumerate(pngs) if not p.exists()]:  # frames of an earlier run
            hdr = _read_back(targets[i])
            write_ldr(pngs[i],
                      tone_map_preview(hdr, ev_min).astype(np.float32) / 255.0, bits=8)
        write_preview_video(pngs, out_dir / "preview.mp4", fps=fps)
    if args.video:
        from hdrnet.io import InputError
        from hdrnet.io.video_out import write_videos_from_exrs

        try:
            written = write_videos_from_exrs(targets, Path(args.video), fps, 2.0 ** -ev_min,
                                             nits, lossless=args.video_lossless)
        except (InputError, ValueError, OSError) as exc:
            print(f"hdrnet reconstruct: error: {one_line(exc)}", file=sys.stderr)
            return 2
        if not args.quiet:
            print(f"wrote {written[0]} (HDR10, {nits:g} cd/m2 per EV-0 unit, {fps:g} fps) and "
                  f"{written[1]} (SDR preview)")
    if not args.quiet:
        rate = f", {elapsed / len(todo):.2f} s/frame" if todo else ""
        print(f"wrote {len(todo)} EXR frames to {out_dir}{rate}")
    return 0


#: decoded frames the input keeps: the Reconstructor holds its own window and reads each frame
#: once, in order but for the first window (frames 1 then 0), so two suffice (a 4K float frame
#: is 100 MB: LDRSequence's default of 8 would hold 800 MB)
FRAME_CACHE = 2


def _open_sequence(args: Namespace, response: object) -> object:
    """The input as an LDRSequence; ``--exposures auto`` finds the exposures (EXIF or frames)."""
    from hdrnet.io import LDRSequence

    if args.exposures is None or args.exposures.strip().lower() != "auto":
        return LDRSequence(args.input, exposures=args.exposures,
                           exposure_offset=args.exposure_offset, cache_size=FRAME_CACHE)
    from hdrnet.exposure_estimation import auto_exposures

    if args.exposure_offset:
        raise ValueError("--exposure-offset does not apply to --exposures auto (the cycle "
                         "starts at the first frame)")
    probe = LDRSequence(args.input, exposures="0,1")  # placeholder: only the frames are read
    found = auto_exposures(probe, response)
    probe.close()
    if not args.quiet:
        print(found.describe())
    return LDRSequence(args.input, exposures=found.evs, cache_size=FRAME_CACHE)


def _video_options(args: Namespace, seq: object) -> tuple[float, float]:
    """Frame rate (--fps, else the input video's, else DEFAULT_FPS) and --nits, checked."""
    from hdrnet.io.video_out import DEFAULT_FPS, DEFAULT_NITS, check_video_options

    fps = args.fps if args.fps is not None else (seq.fps or DEFAULT_FPS)
    nits = DEFAULT_NITS if args.nits is None else args.nits
    if args.fps is not None and not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"--fps must be a positive number, got {args.fps}")
    if args.nits is not None and not args.video:
        raise ValueError("--nits applies only to --video")
    if args.video:
        check_video_options(args.video, fps, nits)
    return float(fps), float(nits)


def _read_back(path: Path) -> torch.Tensor:
    from hdrnet.io import read_exr

    arr, _ = read_exr(path)
    return torch.from_numpy(arr).permute(2, 0, 1)

