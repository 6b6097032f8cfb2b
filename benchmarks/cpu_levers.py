"""CPU levers for a 1080p frame, measured: two frames at once, the heads' parts, the unseen fill.

    python benchmarks/cpu_levers.py                 # all three, 1080p, 2 exposures
    python benchmarks/cpu_levers.py --only heads
    python benchmarks/cpu_levers.py --only unseen --frames 9 --rounds 4

- ``streams``: two clips streamed one after the other on ``--threads`` threads, against the same
  two clips streamed at once by two Python threads of one process, one torch thread each (what
  a pipelined stream, one frame's flows beside another frame's heads, would get at best).
- ``heads``: one merge head and one refinement head at 1080p on their 1/4 grid (as
  :func:`hdrnet.inference.auto_scale` runs them): the whole head, its U-Net with the
  downsampling and upsampling around it, the U-Net alone, and the U-Net with oneDNN disabled
  and with channels-last weights. The full-resolution blend is the whole minus the U-Net part.
- ``unseen``: one 2-exposure 1080p clip streamed as shipped (the unseen fill off on the 1/4
  flow grid, :data:`~hdrnet.models.unseen.UNSEEN_FILL_MAX_SCALE`) and with the fill on at
  every grid (the code before), alternated ``--rounds`` times in one process, so that the
  machine's drift falls on both alike; the mean seconds per frame after the first two frames
  (whole exposure cycles) of each round, and their medians.

Run it alone on the machine: every figure is a timing.
"""

from __future__ import annotations

import argparse
import threading
import time

import torch
import torch.nn.functional as F

from hdrnet.inference import Reconstructor, keep_large_allocations, load_model
from hdrnet.models.heads import _run_unet
from hdrnet.models.layers import pad_to_multiple

SIZE = (1080, 1920)


def _clip(frames: int, seed: int) -> tuple[list, list[float]]:
    g = torch.Generator().manual_seed(seed)
    clip = [torch.rand(*SIZE, 3, generator=g).numpy() for _ in range(frames)]
    return clip, [(-2.0, 1.0)[i % 2] for i in range(frames)]


def streams(frames: int, threads: int) -> None:
    rec = Reconstructor(None, num_exposures=2)
    clips = [_clip(frames, seed) for seed in (0, 1)]

    def run(clip: tuple[list, list[float]], n: int) -> None:
        torch.set_num_threads(n)
        for _ in rec.stream(*clip):
            pass

    run(clips[0], threads)  # warm-up
    t = time.perf_counter()
    for clip in clips:
        run(clip, threads)
    one_by_one = (time.perf_counter() - t) / (2 * frames)
    workers = [threading.Thread(target=run, args=(clip, 1)) for clip in clips]
    t = time.perf_counter()
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    at_once = (time.perf_counter() - t) / (2 * frames)
    print(f"streams: two {frames}-frame 1080p clips, {one_by_one:.2f} s per frame one after the "
          f"other on {threads} threads, {at_once:.2f} s per frame at once (one thread each)")


def _ms(fn, repeats: int = 5) -> float:
    fn()
    t = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - t) / repeats * 1000.0


def heads(threads: int) -> None:
    torch.set_num_threads(threads)
    keep_large_allocations()  # as the stream does
    net = load_model(None, 2)
    g = torch.Generator().manual_seed(0)

    def rand(c: int) -> torch.Tensor:
        return torch.rand(1, c, *SIZE, generator=g)

    scale = 4
    with torch.inference_mode():
        hdrs, prior = [rand(3) for _ in range(4)], rand(4)
        feats = [rand(3), rand(3), rand(2), rand(1)]
        gains = torch.tensor([[1.0, 4.0, 4.0, 4.0]])
        small = torch.cat([F.avg_pool2d(pad_to_multiple(f, scale)[0], scale) for f in feats], 1)
        unet = net.merge.net
        rows = {
            "merge head": _ms(lambda: net.merge(hdrs, prior, feats, scale=scale, gains=gains)),
            "its U-Net with down/upsampling": _ms(lambda: _run_unet(unet, feats, scale)),
            "its U-Net alone": _ms(lambda: unet(small)),
        }
        with torch.backends.mkldnn.flags(enabled=False):
            rows["its U-Net alone, oneDNN off"] = _ms(lambda: unet(small))
        net.merge.to(memory_format=torch.channels_last)
        rows["its U-Net alone, channels-last"] = _ms(lambda: unet(small))
        net.merge.to(memory_format=torch.contiguous_format)
        ref, wa, wb, oa, ob = rand(3), rand(3), rand(3), rand(1), rand(1)
        rows["refinement head"] = _ms(lambda: net.refine(ref, wa, wb, oa, ob,
                                                         torch.tensor([-3.0]), scale=scale))
    print(f"heads at 1080p on their 1/{scale} grid, {threads} threads (ms):")
    for name, ms in rows.items():
        print(f"    {name:34s} {ms:7.1f}")


def unseen_fill(frames: int, threads: int, rounds: int) -> None:
    import hdrnet.models.unseen as unseen

    torch.set_num_threads(threads)
    rec = Reconstructor(None, num_exposures=2)
    clip, evs = _clip(frames, 0)
    shipped = unseen.UNSEEN_FILL_MAX_SCALE
    times: dict[str, list[float]] = {"shipped (off on the 1/4 grid)": [], "on at every grid": []}
    try:
        for _ in range(rounds):
            for name, limit in zip(times, (shipped, 64)):
                unseen.UNSEEN_FILL_MAX_SCALE = limit
                it = rec.stream(clip, evs)
                next(it), next(it)  # warm-up: the first window computes every flow
                t, n = time.perf_counter(), 0
                for _ in it:
                    n += 1
                times[name].append((time.perf_counter() - t) / n)
    finally:
        unseen.UNSEEN_FILL_MAX_SCALE = shipped
    print(f"unseen fill: a {frames}-frame 1080p 2-exposure clip, {threads} threads, "
          f"s per frame after two, {rounds} rounds alternated:")
    for name, ts in times.items():
        print(f"    {name:32s} median {sorted(ts)[len(ts) // 2]:.3f}  "
              + " ".join(f"{v:.3f}" for v in ts))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--only", choices=("streams", "heads", "unseen"))
    p.add_argument("--frames", type=int, default=6)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--rounds", type=int, default=3, help="alternations for --only unseen")
    args = p.parse_args()
    if args.only in (None, "heads"):
        heads(args.threads)
    if args.only in (None, "streams"):
        streams(args.frames, args.threads)
    if args.only in (None, "unseen"):
        unseen_fill(args.frames, args.threads, args.rounds)


if __name__ == "__main__":
    main()
