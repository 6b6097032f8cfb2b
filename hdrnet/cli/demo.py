"""The README's main command (``make demo``): make a synthetic alternating-exposure clip,
reconstruct it with the shipped model, write EXRs and previews, print PSNR-T against the ground
truth.

    hdrnet demo --output demo_out [--frames 12] [--size 384x256] [--seed 7]
    python -m hdrnet.demo ...   (the same, as ``make demo`` runs it)
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from hdrnet.cli.parsing import VALUES_RULE, CommandParser, integer
from hdrnet.metrics import psnr_t
from hdrnet.photometry import tonemapped

__all__ = ["main"]


def main(argv: list[str] | None = None, prog: str = "hdrnet demo") -> int:
    """Run the demo: 0 on success, else the failing step's status."""
    p = CommandParser(prog, __doc__, epilog=VALUES_RULE, raw_description=True)
    p.add_argument("--output", default="demo_out", help="output folder")
    p.add_argument("--frames", type=integer, default=12)
    p.add_argument("--size", default="384x256", help="WxH")
    p.add_argument("--exposures", default="-2,1")
    p.add_argument("--seed", type=integer, default=7)
    p.add_argument("--motion", default="normal")
    p.add_argument("--model", default=None, help="weights (default: the shipped model)")
    args = p.parse_args(argv)

    from hdrnet.cli.reconstruct import main as reconstruct
    from hdrnet.cli.synth import main as synth
    from hdrnet.io import read_exr, write_ldr

    out = Path(args.output)
    clip, hdr_dir = out / "clip", out / "hdr"
    print(f"[1/3] synthetic clip -> {clip}")
    rc = synth(["--output", str(clip), "--frames", str(args.frames), "--size", args.size,
                f"--exposures={args.exposures}", "--seed", str(args.seed), "--motion",
                args.motion, "--response", "srgb"])
    if rc:
        return rc
    print(f"[2/3] hdrnet reconstruct -> {hdr_dir}")
    t = time.perf_counter()
    cmd = [str(clip / "ldr"), "--output", str(hdr_dir), "--response", "srgb", "--preview",
           "--overwrite"]
    if args.model:
        cmd += ["--model", args.model]
    rc = reconstruct(cmd)
    if rc:
        return rc
    elapsed = time.perf_counter() - t

    print("[3/3] PSNR-T against the ground truth")
    scores, rows = [], []
    gts = sorted((clip / "gt").glob("*.exr"))
    for i, gt_path in enumerate(gts):
        gt, attrs = read_exr(gt_path)
        pred, pattrs = read_exr(hdr_dir / gt_path.name)
        gt_t = torch.from_numpy(gt).permute(2, 0, 1)[None]
        pred_t = torch.from_numpy(pred).permute(2, 0, 1)[None]
        ev_min = min(float(e) for e in args.exposures.split(","))
        score = float(psnr_t(pred_t, gt_t, ev_min))
        scores.append(score)
        print(f"  {gt_path.stem}  EV {float(pattrs['ev']):+.1f}  PSNR-T {score:6.2f} dB")
        if i < 4:
            from hdrnet.io import read_ldr

            ldr, _ = read_ldr(clip / "ldr" / f"{gt_path.stem}.png")
            tm = [tonemapped(x, ev_min)[0].permute(1, 2, 0).numpy()
                  for x in (pred_t, gt_t)]
            rows.append(np.concatenate([ldr, *tm], 1))
    sheet = out / "compare.png"
    write_ldr(sheet, np.clip(np.concatenate(rows, 0), 0, 1), bits=8)
    print(f"mean PSNR-T {np.mean(scores):.2f} dB over {len(scores)} frames "
          f"({elapsed:.1f} s for reconstruction and previews)")
    print(f"look at: {sheet} (input | hdrnet | ground truth, tone-mapped), "
          f"{hdr_dir / 'preview.mp4'}, EXRs in {hdr_dir}")
    return 0

