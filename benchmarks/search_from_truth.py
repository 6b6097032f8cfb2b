"""How much the local flow search keeps of a right flow: the search started from the renderer's
true flows instead of the flow CNN's, against the true flows unsearched and the normal graph.

    python benchmarks/search_from_truth.py                     # 720p, fast motion, 8 windows
    python benchmarks/search_from_truth.py --size 256 --motion slow --samples 12

Runs the shipped 2-exposure model on the quality benchmark's photo windows (the same seeds as
``benchmarks/quality.py --photos 1``) three ways, and prints per way the mean end-point error of
the flow reference -> first neighbour (full resolution, px) and the mean PSNR-T:

- ``cnn``: the graph as it is (the flow CNN's flow, then the search);
- ``true_start``: the search of the reference's pairs started from the true flows (the flow
  CNN's flow replaced on the search's grid; the unseen fill's neighbour flow as usual);
- ``true_flow``: the true flows with no search at all (an upper bound for the search).

A search that lost nothing would score ``true_start`` as ``true_flow``.
"""

from __future__ import annotations

import argparse

import numpy as np
import quality as Q  # the benchmark's windows and seeds (this script's own folder)
import torch
import torch.nn.functional as F

import hdrnet.models.network as network
from hdrnet.inference import auto_scale, load_model
from hdrnet.metrics import hdr_metrics
from hdrnet.models.inputs import Frames
from hdrnet.models.warp import resize_flow

WAYS = ("cnn", "true_start", "true_flow")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--size", default="720p")
    p.add_argument("--motion", default="fast", choices=("slow", "fast"))
    p.add_argument("--samples", type=int, default=8)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    hw = Q.parse_size(args.size)
    net = load_model(None, 2)
    ds = Q.window_sets("layers", hw, 2, args.motion, args.samples, 1.0, False, 1.0)[0]
    search = network.refine_flows
    state: dict = {}

    def hooked(imgs: torch.Tensor, flow: torch.Tensor, **kw) -> torch.Tensor:
        state["calls"] += 1
        if state["calls"] > 1 or state["way"] == "cnn":  # later calls: the fill's pair
            return search(imgs, flow, **kw)
        true = state["true"]  # on the unpadded grid: pad as the flow inputs are padded
        true = F.pad(true, (0, imgs.shape[-1] - true.shape[-1], 0, imgs.shape[-2] - true.shape[-2]),
                     mode="replicate")
        return true if state["way"] == "true_flow" else search(imgs, true, **kw)

    network.refine_flows = hooked
    scores: dict[str, list[tuple[float, float]]] = {w: [] for w in WAYS}
    try:
        with torch.no_grad():
            for s in range(args.samples):
                sample = ds[s]
                frames = Frames(sample["ldr"][None], sample["lin"][None], sample["ev"][None])
                scales = auto_scale(net, *hw)
                step = net.flow_scale * scales.flow
                grid = (-(-hw[0] // step), -(-hw[1] // step))
                # the reference's pairs as pair_flows stacks them: ref->each, then each->ref
                true = torch.stack([sample["flow_ref_to"][0], sample["flow_ref_to"][2],
                                    sample["flow_to_ref"][0], sample["flow_to_ref"][2]])
                for way in WAYS:
                    state.update(calls=0, way=way, true=resize_flow(true, grid))
                    out = net(frames, scales=scales)
                    epe = (out["flow_ref_to"][0, 0] - sample["flow_ref_to"][0]).norm(dim=0)
                    psnr = hdr_metrics(out["hdr"], sample["hdr"][None],
                                       float(sample["ev"].min()))["psnr_t"]
                    scores[way].append((float(epe.mean()), float(psnr)))
    finally:
        network.refine_flows = search
    print(f"2 exposures, {args.size}, {args.motion} motion, {args.samples} photo windows")
    for way in WAYS:
        v = np.array(scores[way])
        print(f"{way:11s} end-point error {v[:, 0].mean():6.2f} px   PSNR-T {v[:, 1].mean():6.2f} dB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
