"""Tiled against untiled reconstruction on one frame, as a picture: a crop around a corner where
four tiles meet, tone-mapped, with the difference amplified.

    python benchmarks/seam_crop.py [--size 1280x720] [--tile 320] [--output docs/tiling_seams.png]

A synthetic photo-textured scene moving slowly is exposed on the EV -2/+1 cycle (sRGB, 8 bit)
and reconstructed twice by the shipped model, untiled and with ``Reconstructor(tile=N)``; the
crop (shown 2x) is centred on the most textured interior tile corner. Left to right: untiled, tiled, |tiled -
untiled| x 10,000 (tone-mapped units). Prints the largest relative difference over the frame.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
CROP = 128
AMPLIFY = 10000.0


def main(argv: list[str] | None = None) -> int:
    from hdrnet.data.synthetic import SceneConfig, generate_clip
    from hdrnet.inference import Reconstructor
    from hdrnet.io import write_ldr
    from hdrnet.models.tiling import tile_boxes
    from hdrnet.photometry import expose, tonemapped

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--size", default="1280x720", help="WxH of the frame")
    p.add_argument("--tile", type=int, default=320, help="tile side in pixels")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--output", default=str(ROOT / "docs" / "tiling_seams.png"))
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    w, h = (int(v) for v in args.size.split("x"))
    cycle = [-2.0, 1.0]
    hdr = generate_clip(3, h, w, seed=3,
                        config=SceneConfig(motion="slow", photo_probability=1.0)).hdr
    evs = [cycle[(i + 1) % 2] for i in range(3)]  # bright reference in the middle: the fill runs
    frames = [expose(hdr[i], evs[i], "srgb", bits=8).permute(1, 2, 0).numpy() for i in range(3)]
    untiled = Reconstructor(tile=0).reconstruct(frames, evs, "srgb")[1]
    tiled = Reconstructor(tile=args.tile).reconstruct(frames, evs, "srgb")[1]
    rel = float(((tiled - untiled).abs() / untiled.abs().clamp_min(0.01)).max())
    t_un, t_ti = tonemapped(untiled, min(cycle)), tonemapped(tiled, min(cycle))
    # of the interior corners where four tiles meet, the one with the most texture around it
    corners = {(y1, x1) for _, y1, _, x1 in tile_boxes(h, w, args.tile) if y1 < h and x1 < w}

    def window(c: tuple[int, int]) -> tuple[slice, slice, slice]:
        y0, x0 = min(max(c[0] - CROP // 2, 0), h - CROP), min(max(c[1] - CROP // 2, 0), w - CROP)
        return slice(None), slice(y0, y0 + CROP), slice(x0, x0 + CROP)

    cy, cx = max(sorted(corners), key=lambda c: float(t_un[window(c)].std()))
    crop = window((cy, cx))
    diff = ((t_ti - t_un).abs() * AMPLIFY).clamp(0, 1)
    panel = torch.cat([t_un[crop], t_ti[crop], diff[crop]], 2).clamp(0, 1)
    panel = panel.repeat_interleave(2, 1).repeat_interleave(2, 2)  # 2x, nearest: the pixels
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_ldr(out, np.ascontiguousarray(panel.permute(1, 2, 0).numpy()), bits=8)
    tone_max = float((t_ti - t_un).abs().max())
    print(f"{w}x{h}, tiles of {args.tile} px ({math.ceil(h / args.tile)} x "
          f"{math.ceil(w / args.tile)}): largest relative difference {rel:.2e}, "
          f"largest tone-mapped difference {tone_max:.2e}; crop at the corner ({cx}, {cy}) "
          f"-> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
