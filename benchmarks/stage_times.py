"""Seconds per stage of a streamed reconstruction, split by the reference's exposure.

    python benchmarks/stage_times.py                      # 1080p, 2 exposures, 2 threads
    python benchmarks/stage_times.py --exposures 3 --size 720p

Streams a noise clip through :class:`hdrnet.inference.Reconstructor` (as benchmarks/speed.py
does) with timers wrapped around the graph's stages, and prints, per reference exposure, the
mean seconds per frame of the whole frame and of each stage. Stages nest (``pair_flows``
contains ``_flow_pyramid``, ``select_flows``, ``refine_flows`` and ``refine_on_finer_grid``;
``reconstruct`` contains the rest, ``merge_candidates`` the noise filter
``denoise_merged``; ``window_fits`` contains ``window_motions`` and ``fit_brighter_flows``,
both of which call ``align_homography``, as ``neighbour_pair`` does), so the rows do not add
up to the frame. The first frame (warm-up) is left out.
"""

from __future__ import annotations

import argparse
import collections
import functools
import time

import torch

SIZES = {"720p": (720, 1280), "1080p": (1080, 1920)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--size", default="1080p", choices=sorted(SIZES))
    p.add_argument("--exposures", type=int, default=2, choices=(2, 3))
    p.add_argument("--frames", type=int, default=9)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()

    import hdrnet.models.network as network
    from hdrnet.inference import Reconstructor

    torch.set_num_threads(args.threads)
    h, w = SIZES[args.size]
    k = args.exposures
    rec = Reconstructor(None, num_exposures=k)
    cycle = [-2.0, 1.0] if k == 2 else [-2.0, 0.0, 2.0]
    evs = [cycle[i % k] for i in range(args.frames)]
    spent: dict[str, float] = collections.defaultdict(float)

    def timed(owner, name: str, label: str | None = None) -> None:
        inner = getattr(owner, name)

        @functools.wraps(inner)
        def wrapper(*a, **kw):
            t = time.perf_counter()
            out = inner(*a, **kw)
            spent[label or name] += time.perf_counter() - t
            return out
        setattr(owner, name, wrapper)

    for name in ("warp_with_mask", "fill_occlusions", "select_flows", "refine_flows",
                 "refine_on_finer_grid",
                 "unseen_fields", "fill_unseen", "fill_global_motion", "with_global_candidate",
                 "window_motions", "fit_brighter_flows",
                 "clipped_weight", "sharpen_clipped"):
        timed(network, name)
    import hdrnet.models.global_motion as global_motion
    for name in ("align_homography", "motion_trust", "neighbour_pair"):
        timed(global_motion, name)
    import hdrnet.models.candidates as candidates
    timed(candidates, "mean_where_clipped")
    timed(candidates, "denoise_merged")  # the noise filter, at the end of the merge
    net = rec.net
    for name in ("pair_flows", "_flow_pyramid", "merge_candidates", "reconstruct", "window_fits"):
        timed(net, name)
    timed(net.refine, "forward", "refine head")
    timed(net.merge, "forward", "merge head")

    def frame(i: int):
        return torch.rand(h, w, 3, generator=torch.Generator().manual_seed(i)).numpy()

    per_ref: dict[float, list[tuple[float, dict[str, float]]]] = collections.defaultdict(list)
    t0 = time.perf_counter()
    for n, _ in rec.stream(frame, evs, length=args.frames):
        if n > 0:
            per_ref[evs[n]].append((time.perf_counter() - t0, dict(spent)))
        spent.clear()
        t0 = time.perf_counter()
    print(f"{args.size}, {k} exposures, {args.threads} threads, {args.frames} frames "
          f"(the first left out)")
    for ev in sorted(per_ref):
        rows = per_ref[ev]
        print(f"reference EV {ev:+.0f}: {sum(r[0] for r in rows) / len(rows):.3f} s/frame "
              f"({len(rows)} frames)")
        for stage in sorted(set().union(*(r[1] for r in rows))):
            print(f"    {stage:18s} {sum(r[1].get(stage, 0.0) for r in rows) / len(rows):.3f} s")


if __name__ == "__main__":
    main()
