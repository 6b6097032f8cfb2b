"""How much detail a warp keeps where a bright reference clips: the renderer's true flows warp
one darker neighbour onto the reference, bilinearly and bicubically, and each warp is scored
against the ground truth over its brightest 4 % of pixels (PSNR-L, visible pixels only).

    python benchmarks/warp_sharpness.py                       # pans with an object, slow
    python benchmarks/warp_sharpness.py --noise-scale 0 --motion fast

Bright-reference windows (2 exposures, EV -2 / +1) of the quality benchmark's pans at
384x256 (the same seeds as ``benchmarks/quality.py --content pan_object --paired``). Alignment
is exact here, so the rows isolate the interpolation; the true missing exposure of the same
instant is the bound.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from quality import window_sets

from hdrnet.metrics import BRIGHTEST_FRACTION, psnr_l_brightest
from hdrnet.models.warp import backward_warp


def brightest_psnr(pred: torch.Tensor, sample: dict, visible: torch.Tensor) -> float:
    """:func:`~hdrnet.metrics.psnr_l_brightest` of ``pred`` (3, H, W, EV-0 units) over the
    ground truth's brightest pixels that are ``visible`` (H, W) in both neighbours."""
    return float(psnr_l_brightest(pred[None], sample["hdr"][None], float(sample["ev"].min()),
                                  weight=visible[None, None]))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--motion", default="slow", choices=("slow", "fast"))
    p.add_argument("--noise-scale", type=float, default=1.0)
    p.add_argument("--samples", type=int, default=8)
    args = p.parse_args()
    hw = (256, 384)
    # quality.py's paired pans with an object, 2 exposures: the bright-reference set
    ds = window_sets("pan_object", hw, 2, args.motion, args.samples, 1.0, True,
                     args.noise_scale)[1]
    scores: dict[str, list[float]] = {}
    for i in range(args.samples):
        s = ds[i]
        ev = s["ev"]
        visible = ((1 - s["occ_ref_to"][0, 0]) * (1 - s["occ_ref_to"][2, 0])).clamp(0, 1)
        for j, name in ((0, "previous"), (2, "next")):
            hdr = s["lin"][j][None] * torch.exp2(-ev[j])
            for mode in ("bilinear", "bicubic"):
                warped = backward_warp(hdr, s["flow_ref_to"][j][None], mode=mode)[0]
                scores.setdefault(f"{name} frame, {mode}", []).append(
                    brightest_psnr(warped, s, visible))
        true = s["oracle_lin"][0] * torch.exp2(-s["oracle_ev"][0])
        scores.setdefault("the true missing exposure", []).append(brightest_psnr(true, s, visible))
    print(f"2 exposures, pans with an object, 384x256, {args.motion}, noise x "
          f"{args.noise_scale:g}, {args.samples} bright-reference windows: PSNR-L (dB) over "
          f"the brightest {BRIGHTEST_FRACTION:.0%}, the true flow")
    for name, v in scores.items():
        print(f"  {name:28s} {np.mean(v):6.2f}")


if __name__ == "__main__":
    main()
