"""Seconds per frame of what `hdrnet reconstruct` writes besides computing: the EXR, and with
--preview the tone map and the PNG, at several PNG zlib levels.

    python benchmarks/write_costs.py                        # 1080p, PNG levels 1 and 6
    python benchmarks/write_costs.py --stream 9 --writes thread   # also: a streamed clip

The frame is the ground-truth HDR of a synthetic photo-textured scene (the writes' cost
depends on the content, not on how the frame was made). Each write is timed ``--repeats``
times after one warm-up, median reported. ``--stream N`` then streams an N-frame clip of the
same scene through the shipped model, writing each frame's EXR and preview as the command
does, in the loop (``--writes inline``) or in a background thread (``thread``: a queue of two
frames), and reports the seconds per frame after the first. Compare the two in separate
processes, alternated: this machine's speed drifts between runs.
"""

from __future__ import annotations

import argparse
import queue
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import torch


def _median_seconds(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    import hdrnet.io.png as png
    from hdrnet.cli.reconstruct import tone_map_preview
    from hdrnet.data.synthetic import SceneConfig, generate_clip
    from hdrnet.io import write_exr, write_ldr

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--size", default="1920x1080", help="WxH of the frame")
    p.add_argument("--png-levels", default="1,6", help="zlib levels to time, comma-separated")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--stream", type=int, default=0, metavar="N",
                   help="also stream N frames through the shipped model, writing each")
    p.add_argument("--writes", choices=("inline", "thread"), default="inline",
                   help="--stream's writes: in the loop or in a background thread")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    w, h = (int(v) for v in args.size.split("x"))
    n = max(args.stream, 1)
    clip = generate_clip(n, h, w, seed=3, config=SceneConfig(motion="slow", photo_probability=1.0))
    hdr = clip.hdr[0]
    ev_min = -2.0
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        rows = [("EXR, half, piz", _median_seconds(
            lambda: write_exr(out / "f.exr", hdr, attributes={"ev": 1.0}), args.repeats))]
        rows.append(("preview tone map", _median_seconds(lambda: tone_map_preview(hdr, ev_min),
                                                          args.repeats)))
        img = tone_map_preview(hdr, ev_min).astype(np.float32) / 255.0
        kept = png.PNG_LEVEL
        try:
            for level in (int(v) for v in args.png_levels.split(",")):
                png.PNG_LEVEL = level
                sec = _median_seconds(lambda: write_ldr(out / "f.png", img, bits=8), args.repeats)
                size = (out / "f.png").stat().st_size
                rows.append((f"preview PNG, zlib level {level} ({size:,} bytes)", sec))
        finally:
            png.PNG_LEVEL = kept
        print(f"{w}x{h}, {args.threads} threads, median of {args.repeats}:")
        for name, sec in rows:
            print(f"  {name:48s} {sec:.3f} s")
        if args.stream:
            _stream(clip, out, ev_min, args.stream, args.writes)
    return 0


def _stream(clip, out: Path, ev_min: float, n: int, mode: str) -> None:
    """The clip streamed, its writes inline or in a background thread."""
    from hdrnet.cli.reconstruct import tone_map_preview
    from hdrnet.inference import Reconstructor
    from hdrnet.io import write_exr, write_ldr
    from hdrnet.photometry import expose

    cycle = [-2.0, 1.0]
    evs = [cycle[i % 2] for i in range(n)]
    frames = [expose(clip.hdr[i], evs[i], "srgb", bits=8).permute(1, 2, 0).numpy()
              for i in range(n)]
    rec = Reconstructor(None, num_exposures=2)

    def save(i: int, hdr: torch.Tensor, img: np.ndarray) -> None:
        write_exr(out / f"{i}.exr", hdr, attributes={"ev": evs[i]})
        write_ldr(out / f"{i}.png", img.astype(np.float32) / 255.0, bits=8)

    jobs: queue.Queue = queue.Queue(maxsize=2)

    def worker() -> None:
        while (job := jobs.get()) is not None:
            save(*job)
    thread = threading.Thread(target=worker) if mode == "thread" else None
    if thread is not None:
        thread.start()
    marks = []
    for i, hdr in rec.stream(frames, evs):
        img = tone_map_preview(hdr, ev_min)
        if mode == "thread":
            jobs.put((i, hdr, img))
        else:
            save(i, hdr, img)
        marks.append(time.perf_counter())
    if thread is not None:
        jobs.put(None)
        thread.join()
    end = time.perf_counter()
    print(f"  stream of {n} frames, writes {mode}: "
          f"{(end - marks[0]) / max(n - 1, 1):.3f} s per frame after the first")


if __name__ == "__main__":
    sys.exit(main())
