"""``hdrnet synth``: write one procedural alternating-exposure clip with its ground truth.

Layout of ``--output DIR``::

    DIR/ldr/frame_0000.png ...     LDR frames (8 or 16 bit), the exposure cycle from frame 0
    DIR/ldr/exposures.csv          sidecar: frame,ev
    DIR/gt/frame_0000.exr ...      ground-truth HDR (EV-0 units; attributes ev, frame_index)
    DIR/flow/fwd_0000.npy ...      float32 (2, H, W) flow from frame n to n+1 (pixels; x, y)
    DIR/flow/bwd_0000.npy ...      float32 (2, H, W) flow from frame n+1 to n
    DIR/flow/occ_fwd_0000.png ...  255 where frame n's pixel is not visible in frame n+1
    DIR/flow/occ_bwd_0000.png ...  255 where frame n+1's pixel is not visible in frame n
    DIR/preview/frame_0000.png ... LDR | tone-mapped GT | forward flow, side by side
    DIR/preview.png                contact sheet of a few frames

``DIR`` is itself a clip that :class:`hdrnet.data.datasets.LDRClipDataset` and
``hdrnet reconstruct DIR/ldr`` read.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from jsonargparse import Namespace
from torch import Tensor

from hdrnet.cli.parsing import VALUES_RULE, CommandParser, integer
from hdrnet.data.synthetic import (
    MOTION_PRESETS,
    CameraParams,
    SceneConfig,
    generate_clip,
    random_camera,
    render_exposures,
)
from hdrnet.photometry import NoiseModel, get_response, tonemapped
from hdrnet.viz import flow_to_rgb

__all__ = ["build_parser", "main"]

PROG = "hdrnet synth"
#: Widest contact sheet in pixels.
SHEET_WIDTH = 1536
#: Most frames shown on the contact sheet (evenly spaced over the clip).
SHEET_FRAMES = 6
#: Largest clip size accepted, in pixels per frame times frames (a memory guard: ~8 GB peak).
MAX_PIXELS = 200_000_000


def _size(text: str | tuple[int, int]) -> tuple[int, int]:
    """``WxH`` (or one number for a square) -> (H, W); an (H, W) pair is returned as it is
    (jsonargparse checks a parsed value by converting it again)."""
    if isinstance(text, tuple):
        return text
    m = re.fullmatch(r"\s*(\d+)\s*(?:[xX]\s*(\d+))?\s*", text)
    if not m:
        raise argparse.ArgumentTypeError(f"{text!r} is not a size such as 256x256")
    w = int(m.group(1))
    h = int(m.group(2)) if m.group(2) else w
    if min(h, w) < 32:
        raise argparse.ArgumentTypeError(f"size {w}x{h}: width and height must be >= 32")
    return h, w


def _motion(text: str) -> str:
    key = text.strip().lower()
    if key in MOTION_PRESETS:
        return key
    try:
        value = float(key)
    except ValueError:
        value = math.nan
    if not (value >= 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(
            f"{text!r}: use {', '.join(MOTION_PRESETS)} or pixels per frame (>= 0)")
    return key


def build_parser() -> CommandParser:
    """The argument parser of ``hdrnet synth`` (its errors are one line, status 2)."""
    p = CommandParser(
        PROG, "Write a procedural alternating-exposure LDR clip with ground-truth HDR, "
              "optical flow and occlusion masks.", epilog=VALUES_RULE, one_line_errors=True)
    p.add_argument("--output", required=True, metavar="DIR",
                   help="output folder (created; existing files of the same names are replaced)")
    p.add_argument("--frames", type=integer, default=8, metavar="N", help="frames (>= 2, default 8)")
    p.add_argument("--size", type=_size, default="256x256", metavar="WxH",
                   help="frame size (default 256x256)")
    p.add_argument("--exposures", default="-2,1", metavar="EVS",
                   help="exposure cycle in EV from the first frame (default -2,1)")
    p.add_argument("--seed", type=integer, default=0, help="scene and camera seed (default 0)")
    p.add_argument("--motion", type=_motion, default="normal",
                   help="slow, normal, fast, or pixels per frame (default normal)")
    p.add_argument("--response", default="srgb",
                   help="camera response: srgb, gamma[:g], sigmoid[:n,s], linear, a table file, "
                        "or 'random' for a random training camera (default srgb)")
    p.add_argument("--bits", type=integer, choices=(8, 16), default=8,
                   help="bit depth of the PNG frames (default 8)")
    return p


def _resize(image: Tensor, scale: float) -> Tensor:
    if scale == 1.0:
        return image
    h, w = image.shape[-2:]
    size = (max(1, round(h * scale)), max(1, round(w * scale)))
    return F.interpolate(image[None], size=size, mode="bilinear", align_corners=False,
                         antialias=True)[0].clamp(0.0, 1.0)


def _write_mask(path: Path, mask: Tensor) -> None:
    import imageio.v3 as iio

    from hdrnet.io import atomic_path

    codes = (mask[0] > 0.5).to(torch.uint8).mul(255).numpy()
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, codes, extension=".png")


def _write_npy(path: Path, array: Tensor) -> None:
    from hdrnet.io import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.save(f, array.numpy().astype(np.float32))


def _run(args: Namespace) -> int:
    from hdrnet.io import InputError, parse_exposure_cycle, write_exr, write_ldr, write_sidecar

    if args.frames < 2:
        raise InputError("--frames", f"need at least 2 frames, got {args.frames}")
    h, w = args.size
    if h * w * args.frames > MAX_PIXELS:
        raise InputError("--size", f"{args.frames} frames of {w}x{h} is too large "
                                   f"(at most {MAX_PIXELS:,} pixels in all)")
    cycle = parse_exposure_cycle(args.exposures, source="--exposures")
    if len(set(cycle)) != len(cycle):
        raise InputError("--exposures", f"{args.exposures!r} repeats an exposure; give each "
                                        "EV of the cycle once")
    generator = torch.Generator().manual_seed(args.seed)
    if str(args.response).strip().lower() == "random":
        camera = random_camera(generator)
        camera.bits = args.bits
    else:
        try:
            response = get_response(args.response)
        except ValueError as exc:
            raise InputError("--response", str(exc)) from None
        camera = CameraParams(response=response, noise=NoiseModel(), bits=args.bits)
    scene = SceneConfig(height=h, width=w, motion=args.motion)
    clip = generate_clip(args.frames, seed=args.seed, config=scene)
    n = clip.num_frames
    evs = torch.tensor([cycle[i % len(cycle)] for i in range(n)], dtype=torch.float32)
    ldr = render_exposures(clip.hdr, evs, camera, generator)
    gt = camera.radiance(clip.hdr)

    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise InputError(out, "exists and is not a folder")
    names = [f"frame_{i:04d}" for i in range(n)]
    for i, name in enumerate(names):
        write_ldr(out / "ldr" / f"{name}.png", ldr[i], bits=args.bits)
        write_exr(out / "gt" / f"{name}.exr", gt[i],
                  attributes={"ev": float(evs[i]), "frame_index": i})
    write_sidecar(out / "ldr" / "exposures.csv", [f"{nm}.png" for nm in names], evs.tolist())

    ev_min = float(evs.min())
    tone = tonemapped(gt, ev_min)  # (N, 3, H, W)
    fwd = []
    for i in range(n - 1):
        f_fwd, o_fwd = clip.flow_occlusion(i, i + 1)
        f_bwd, o_bwd = clip.flow_occlusion(i + 1, i)
        _write_npy(out / "flow" / f"fwd_{i:04d}.npy", f_fwd)
        _write_npy(out / "flow" / f"bwd_{i:04d}.npy", f_bwd)
        _write_mask(out / "flow" / f"occ_fwd_{i:04d}.png", o_fwd)
        _write_mask(out / "flow" / f"occ_bwd_{i:04d}.png", o_bwd)
        fwd.append((f_fwd, o_fwd))
    top = max(float(f.norm(dim=0).max()) for f, _ in fwd)
    rows = []
    for i in range(n):
        if i < n - 1:
            f, o = fwd[i]
            viz = flow_to_rgb(f, top) * (1.0 - 0.5 * o)  # occluded pixels darker
        else:
            viz = torch.ones(3, h, w)
        row = torch.cat([ldr[i], tone[i], viz], dim=2)
        write_ldr(out / "preview" / f"{names[i]}.png", row)
        rows.append(row)
    picks = sorted({round(j * (n - 1) / max(min(n, SHEET_FRAMES) - 1, 1))
                    for j in range(min(n, SHEET_FRAMES))})
    scale = min(1.0, SHEET_WIDTH / rows[0].shape[-1])
    sheet = torch.cat([_resize(rows[i], scale) for i in picks], dim=1)
    write_ldr(out / "preview.png", sheet)

    ev_text = ",".join(f"{v:+g}" for v in cycle)
    noise = camera.noise
    noise_text = "no noise" if noise is None else f"noise shot={noise.shot:.2g} read={noise.read:.2g}"
    print(f"{PROG}: {n} frames of {w}x{h}, exposures {ev_text}, seed {args.seed}, "
          f"motion {args.motion}, response {camera.response!r}, {noise_text}, {args.bits}-bit")
    print(f"  {out / 'ldr'}/frame_0000.png .. {names[-1]}.png  LDR frames + exposures.csv")
    print(f"  {out / 'gt'}/frame_0000.exr .. {names[-1]}.exr  ground-truth HDR (EV-0 units)")
    print(f"  {out / 'flow'}/fwd_*.npy, bwd_*.npy  {n - 1} flows each way, float32 (2,H,W) "
          f"px (largest {top:.1f} px); occ_fwd_*.png, occ_bwd_*.png occlusion masks")
    print(f"  {out / 'preview'}/frame_*.png  LDR | tone-mapped GT | forward flow")
    print(f"  {out / 'preview.png'}  contact sheet of {len(picks)} frames")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run ``hdrnet synth``.

    Args:
        argv: arguments without the program name; default ``sys.argv[1:]``.

    Returns:
        0 on success, 2 on bad arguments or input (one line on stderr).
    """
    from hdrnet.io import InputError

    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # the parser has printed the error (or --help)
        return int(exc.code or 0)
    try:
        return _run(args)
    except (InputError, ValueError, OSError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
