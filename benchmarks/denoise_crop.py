"""The merged frame's noise filter as a picture: one reconstructed frame with and without it,
beside the ground truth, tone-mapped.

    python benchmarks/denoise_crop.py [--size 384x256] [--output docs/denoise_crop.png]

A synthetic photo-textured scene moving slowly is exposed on the EV -2/+1 cycle by an sRGB
camera with the default sensor noise (hdrnet.photometry.NoiseModel: a mid-range phone sensor)
at 8 bits, and reconstructed by the shipped model with ``Reconstructor()`` and with
``Reconstructor(denoise=False)``; the middle frame (a dark reference: its shadows need the
warped bright neighbours) is shown. Left to right, a crop of the most textured 128x128 window,
shown 2x: without the filter, with it, the ground truth. Prints PSNR-T of both against the
ground truth over the whole frame.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
CROP = 128


def main(argv: list[str] | None = None) -> int:
    from hdrnet.data.synthetic import SceneConfig, generate_clip
    from hdrnet.inference import Reconstructor
    from hdrnet.io import write_ldr
    from hdrnet.metrics import psnr_t
    from hdrnet.photometry import NoiseModel, expose, tonemapped

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--size", default="384x256", help="WxH of the frame")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--output", default=str(ROOT / "docs" / "denoise_crop.png"))
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    w, h = (int(v) for v in args.size.split("x"))
    cycle = [1.0, -2.0]
    hdr = generate_clip(3, h, w, seed=5,
                        config=SceneConfig(motion="slow", photo_probability=1.0)).hdr
    evs = [cycle[i % 2] for i in range(3)]  # the dark exposure in the middle
    g = torch.Generator().manual_seed(0)
    frames = [expose(hdr[i], evs[i], "srgb", noise=NoiseModel(), generator=g)
              .permute(1, 2, 0).numpy() for i in range(3)]
    filtered = Reconstructor().reconstruct(frames, evs, "srgb")[1]
    raw = Reconstructor(denoise=False).reconstruct(frames, evs, "srgb")[1]
    ev_min = min(cycle)
    truth = tonemapped(hdr[1], ev_min)
    t_raw, t_filtered = tonemapped(raw, ev_min), tonemapped(filtered, ev_min)
    # the most textured window of the ground truth, on a grid of 32 px
    windows = [(y, x) for y in range(0, h - CROP + 1, 32) for x in range(0, w - CROP + 1, 32)]
    y0, x0 = max(windows, key=lambda c: float(truth[:, c[0]:c[0] + CROP, c[1]:c[1] + CROP].std()))
    crop = (slice(None), slice(y0, y0 + CROP), slice(x0, x0 + CROP))
    panel = torch.cat([t_raw[crop], t_filtered[crop], truth[crop]], 2).clamp(0, 1)
    panel = panel.repeat_interleave(2, 1).repeat_interleave(2, 2)  # 2x, nearest: the pixels
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_ldr(out, np.ascontiguousarray(panel.permute(1, 2, 0).numpy()), bits=8)
    scores = [float(psnr_t(x[None], hdr[1][None], ev_min)[0]) for x in (raw, filtered)]
    print(f"{w}x{h}, dark reference: PSNR-T {scores[0]:.2f} dB without the filter, "
          f"{scores[1]:.2f} dB with it; crop at ({x0}, {y0}) -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
