"""Two CPU levers for a 1080p frame, measured: running two frames at once, and the heads' parts.

    python benchmarks/cpu_levers.py                 # both, 1080p, 2 exposures
    python benchmarks/cpu_levers.py --only heads

- ``streams``: two clips streamed one after the other on ``--threads`` threads, against the same
  two clips streamed at once by two Python threads of one process, one torch thread each (what
  a pipelined stream, one frame's flows beside another frame's heads, would get at best).
- ``heads``: one merge head and one refinement head at 1080p on their 1/4 grid (as
  :func:`hdrnet.inference.auto_scale` runs them): the whole head, its U-Net with the
  downsampling and upsampling around it, the U-Net alone, and the U-Net with oneDNN disabled
  and with channels-last weights. The full-resolution blend is the whole minus the U-Net part.

Run it alone on the machine: both figures are timings.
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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--only", choices=("streams", "heads"))
    p.add_argument("--frames", type=int, default=6)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    if args.only in (None, "heads"):
        heads(args.threads)
    if args.only in (None, "streams"):
        streams(args.frames, args.threads)


if __name__ == "__main__":
    main()
