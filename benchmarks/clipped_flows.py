"""How much of hdrnet's error is its flows where the reference clips: the graph with the
renderer's true flows put in there, against the graph as it is and the true flows everywhere.

    python benchmarks/clipped_flows.py                                 # pans with an object
    python benchmarks/clipped_flows.py --noise-scale 0.25 --motion fast --samples 8
    python benchmarks/clipped_flows.py --content layers --size 1080p --samples 3 --dark-code 0.15

Runs a shipped model on the quality benchmark's windows (the seeds of ``benchmarks/quality.py
--paired --photos 1 --content pan_object|pan|layers``) four ways and prints, per reference
exposure, the mean PSNR-T, PSNR-L and PSNR-L over the brightest 4 %, the share of the frame
in the region (where the reference clips, or with ``--dark-code`` where it is dark), and the
end-point error (px) of the flows reference -> neighbours there:

- ``hdrnet``: the graph as it is;
- ``true_in_region``: the graph's own final flows (after its fills), with the true flows
  where the reference's brightest channel code is at least ``--clip-code`` (or at most
  ``--dark-code``) and, for the
  backward flows, where a neighbour's pixel lands there, then the same heads: what perfect
  flows in that region alone would give;
- ``true_flow``: the true flows everywhere, no fills (the quality benchmark's true-flow row);
- ``true_with_fills``: the true flows with the graph's own fills run on them (its unseen
  fill's neighbour flows and its global motion fits): what the fills cost a right flow;
- ``dis`` (only if asked, ``--ways``): OpenCV DIS flows on exposure-matched frames, as the
  quality benchmark's ``dis`` row, with the same heads.
"""

from __future__ import annotations

import argparse

import numpy as np
import quality as Q  # the benchmark's windows and seeds (this script's own folder)
import torch

from hdrnet.inference import auto_scale, load_model
from hdrnet.metrics import hdr_metrics, psnr_l_brightest
from hdrnet.models.inputs import Flows, Frames
from hdrnet.models.warp import backward_warp

WAYS = ("hdrnet", "true_in_region", "true_flow", "true_with_fills", "dis")
DEFAULT_WAYS = WAYS[:4]


def true_in_region(own: Flows, true: Flows, region: torch.Tensor) -> Flows:
    """``own``'s window flows (1, N, 2, H, W) with ``true``'s where the reference's ``region``
    (1, 1, H, W) in [0, 1] is, and the backward flows where a neighbour's pixel lands in it."""
    n = own.ref_to.shape[1]
    landed = torch.stack([backward_warp(region, own.to_ref[:, j]) for j in range(n)], 1)
    region = region[:, None]
    return Flows(own.ref_to + region * (true.ref_to - own.ref_to),
                 own.to_ref + landed * (true.to_ref - own.to_ref))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--size", default="384x256")
    p.add_argument("--motion", default="slow", choices=("slow", "fast"))
    p.add_argument("--content", default="pan_object", choices=("layers", "pan", "pan_object"))
    p.add_argument("--exposures", type=int, default=2, choices=(2, 3))
    p.add_argument("--samples", type=int, default=8, help="scenes (each once per reference)")
    p.add_argument("--noise-scale", type=float, default=1.0)
    p.add_argument("--clip-code", type=float, default=0.9,
                   help="the reference's brightest channel code from which a pixel counts as clipped")
    p.add_argument("--dark-code", type=float, default=None,
                   help="the region is instead where the reference's brightest channel code is "
                        "at most this (its shadows)")
    p.add_argument("--ways", default=",".join(DEFAULT_WAYS),
                   help=f"comma-separated subset of {','.join(WAYS)}")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    ways = [w for w in WAYS if w in args.ways.split(",")]
    torch.set_num_threads(args.threads)
    hw = Q.parse_size(args.size)
    net = load_model(None, args.exposures)
    scales = auto_scale(net, *hw)
    scores: dict[tuple[str, int], list[list[float]]] = {}
    sets = Q.window_sets(args.content, hw, args.exposures, args.motion, args.samples, 1.0,
                         True, args.noise_scale)
    for phase, ds in enumerate(sets):
        for s in range(args.samples):
            sample = ds[s]
            c = sample["ev"].shape[0] // 2
            ev_min = float(sample["ev"].min())
            frames = Frames(sample["ldr"][None], sample["lin"][None], sample["ev"][None]).stacked()
            true = Flows(sample["flow_ref_to"][None], sample["flow_to_ref"][None])
            top = sample["ldr"][c].amax(0)
            inside = top >= args.clip_code if args.dark_code is None else top <= args.dark_code
            region = inside.to(frames.lin.dtype)[None, None]
            share = float(region.mean())
            with torch.no_grad():
                own, _ = net.window_flows(frames, scales)
                own = own.stacked()
                out = net(frames, own, scales=scales)
                final = Flows(out["flow_ref_to"], out["flow_to_ref"])
                flows = {"hdrnet": final, "true_in_region": true_in_region(final, true, region),
                         "true_flow": true,
                         "true_with_fills": Flows(true.ref_to, true.to_ref, own.between,
                                                  own.motion, own.motion_trust)}
                if "dis" in ways:
                    flows["dis"] = Flows(*Q.dis_flows(sample))
                for way in ways:
                    res = out if way == "hdrnet" else net(frames, flows[way], scales=scales)
                    used = Flows(res["flow_ref_to"], res["flow_to_ref"])
                    hdr, gt = res["hdr"], sample["hdr"][None]
                    met = hdr_metrics(hdr, gt, ev_min)
                    err = (used.ref_to - true.ref_to).norm(dim=2)  # [1, N, H, W]
                    err = torch.cat([err[:, :c], err[:, c + 1:]], 1).mean(1, keepdim=True)
                    epe = float((err * region).sum() / region.sum()) if share > 0 else float("nan")
                    scores.setdefault((way, phase), []).append(
                        [float(met["psnr_t"]), float(met["psnr_l"]),
                         float(psnr_l_brightest(hdr, gt, ev_min)), share, epe])
    print(f"{args.exposures} exposures, {args.content} {args.size}, {args.motion}, noise x "
          f"{args.noise_scale:g}, {args.samples} scenes per reference exposure; region: "
          + (f"reference code >= {args.clip_code:g}" if args.dark_code is None
             else f"reference code <= {args.dark_code:g}"))
    print("| way | reference | PSNR-T | PSNR-L | PSNR-L brightest 4 % | region share | "
          "EPE in the region (px) |")
    print("|---|---|---|---|---|---|---|")
    for way in ways:
        for phase in range(args.exposures):
            m = np.nanmean(np.array(scores[(way, phase)]), 0)
            print(f"| {way} | {phase} | {m[0]:.2f} | {m[1]:.2f} | {m[2]:.2f} | {m[3]:.3f} | "
                  f"{m[4]:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
