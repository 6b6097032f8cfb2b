"""Speed and memory benchmark of the whole reconstruction (flow + warps + occlusion + heads).

    python benchmarks/speed.py                  # 720p and 1080p, 2 and 3 exposures, 2 threads
    python benchmarks/speed.py --quick          # a small size, for CI
    python benchmarks/speed.py --device cuda    # also on a GPU when there is one

For each case a fresh subprocess streams a synthetic clip through :class:`Reconstructor` (so the
per-frame cost is the streaming one: one new pair of flows per frame) and reports the median
seconds per frame over at least 5 frames after warm-up, the mean over whole exposure cycles of
them (the clip's throughput: frames of different reference exposures cost differently, e.g. a
bright reference also computes the unseen fill's flows, so the median is one kind of frame), the
peak resident memory of that process, the FLOPs of one frame (torch.utils.flop_counter) and the
achieved GFLOP/s against a float32 matrix-multiply peak measured in the same process. Writes a
Markdown table. The clip's frames are made on demand (a function of the frame index), so, as for
a clip streamed from disk, only the frames of the current window are in memory; peak RSS is read
when the stream ends, before the FLOP count (which runs one untiled frame). ``--tile N`` /
``--tile 0`` force tiling on or off (default: automatic, above 1080p); ``--no-flops`` skips the
FLOP count. ``--baseline hdrflow`` also times, in the same subprocess, size and thread count, an
HDRFlow-architecture network (benchmarks/hdrflow_arch.py, random weights): one frame's whole
forward (flow net, warps, fusion net) on the same number of frames after one warm-up, and adds
its median and the ratio of hdrnet's mean over whole exposure cycles (its throughput: its
frames differ in cost, the baseline's do not) to that median to the table.

    python benchmarks/speed.py --sizes 4k --exposures 2 --frames 7 --threads 1 --no-flops
    python benchmarks/speed.py --quick --baseline hdrflow --threads 1 --no-flops
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

#: --content scene renders the synthetic scene at 1/this of the frame, then upsamples
SCENE_DOWNSCALE = 4
SIZES = {"720p": (720, 1280), "1080p": (1080, 1920), "4k": (2160, 3840), "quick": (96, 128)}


def _matmul_peak(device: str, n: int = 2048, reps: int = 5) -> float:
    """Best achieved GFLOP/s of an n x n float32 matmul."""
    import torch

    a = torch.randn(n, n, device=device)
    b = torch.randn(n, n, device=device)
    best = float("inf")
    for _ in range(reps + 1):
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        t = time.perf_counter()
        a @ b
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        best = min(best, time.perf_counter() - t)
    return 2 * n**3 / best / 1e9


def _baseline(name: str, k: int, h: int, w: int, device: str, frames: int, autocast) -> dict:
    """Median seconds per frame of a baseline network's forward for one output frame: one
    warm-up frame, then ``frames`` timed ones, each on a new window (made outside the timer)."""
    import torch
    from hdrflow_arch import build, frame_inputs  # benchmarks/ is sys.path[0] for this script

    assert name == "hdrflow", name
    net = build(k).to(device)
    times = []
    with torch.inference_mode(), autocast():
        for i in range(frames + 1):
            inputs = [t.to(device) for t in frame_inputs(k, h, w, seed=i)]
            if device.startswith("cuda"):
                torch.cuda.synchronize()
            t = time.perf_counter()
            net(*inputs)
            if device.startswith("cuda"):
                torch.cuda.synchronize()
            times.append(time.perf_counter() - t)
    return {"baseline": name, "baseline_median_s": statistics.median(times[1:]),
            "baseline_params_m": sum(p.numel() for p in net.parameters()) / 1e6}


def _one(size: str, k: int, device: str, precision: str, threads: int, frames: int,
         model: str | None, scale: tuple[int, int] | None = None, tile: int | None = None,
         flops: bool = True, content: str = "noise", baseline: str | None = None) -> dict:
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from hdrnet.inference import Reconstructor, auto_scale
    from hdrnet.models import HDRNet
    from hdrnet.models.inputs import Flows, Frames

    torch.set_num_threads(threads)
    h, w = SIZES[size]
    try:
        rec = Reconstructor(model, num_exposures=k, device=device, precision=precision,
                            scale=scale, tile=tile)
        weights = "shipped" if model is None else model
    except ValueError:
        rec = Reconstructor(HDRNet(num_exposures=k), device=device, precision=precision,
                            scale=scale, tile=tile)
        weights = "untrained (same architecture)"
    cycle = [-2.0, 1.0] if k == 2 else [-2.0, 0.0, 2.0]

    def clip(i: int) -> torch.Tensor:  # frame i, (H, W, 3), made when asked for
        if content == "noise":
            return torch.rand(h, w, 3, generator=torch.Generator().manual_seed(i))
        small = scene.hdr[i : i + 1]  # a real moving scene: flows of realistic size
        big = torch.nn.functional.interpolate(small, size=(h, w), mode="bilinear")
        return expose(big[0], cycle[i % k], "srgb", bits=8).permute(1, 2, 0)

    if content == "scene":
        from hdrnet.data.synthetic import SceneConfig, generate_clip
        from hdrnet.photometry import expose

        scene = generate_clip(frames, h // SCENE_DOWNSCALE, w // SCENE_DOWNSCALE, seed=0,
                              config=SceneConfig(motion="slow"))

    evs = [cycle[i % k] for i in range(frames)]
    times, peaks = [], []
    t = time.perf_counter()
    for _, _hdr in rec.stream(clip, evs, "srgb", length=frames):
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        now = time.perf_counter()
        times.append(now - t)
        peaks.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2)
        t = now
    # steady state: frames whose window is fully inside the clip and that compute their new
    # pairs (the first k-1 frames compute extra flows, the last k-1 reuse cached ones)
    steady = times[k - 1: frames - (k - 1)]
    rss_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # the stream's peak
    tiled = rec._tile(h, w)
    # after the stream's peak RSS is read, before the FLOP count (which also affects RSS)
    base = _baseline(baseline, k, h, w, device, len(steady), rec._autocast) if baseline else {}

    # FLOPs of one steady-state frame: k-1 new pairs of flows (distances 1..k-1) + reconstruct
    net = rec.net
    ldr = torch.rand(1, 2 * k - 1, 3, h, w, device=device)
    ev = torch.tensor([[cycle[i % k] for i in range(2 * k - 1)]], device=device)
    lin = ldr.pow(2.2)
    scale = rec.scale or auto_scale(net, h, w)
    with torch.inference_mode(), FlopCounterMode(display=False) as fc:
        c = k - 1
        for d in range(1, k if flops else 1):
            net.pair_flows(lin[:, c], ev[:, c], ldr[:, c], lin[:, c + d], ev[:, c + d],
                           ldr[:, c + d], flow_scale=net.flow_scale * scale.flow)
        flows = torch.zeros(1, 2 * k - 1, 2, h, w, device=device)
        if flops:
            net(Frames(ldr, lin, ev), Flows(flows, flows), scales=scale)
    flops = fc.get_total_flops() if flops else float("nan")
    med = statistics.median(steady)
    cycles = steady[: len(steady) // k * k] or steady  # each reference exposure equally often
    peak = _matmul_peak(device)
    out = {
        "size": size, "height": h, "width": w, "exposures": k, "device": device,
        "precision": precision, "threads": threads, "weights": weights, "scale": scale,
        "frames_timed": len(steady), "median_s": med, "min_s": min(steady),
        "mean_cycle_s": statistics.fmean(cycles),
        "peak_rss_gb": rss_kb / 1024**2, "gflop_per_frame": flops / 1e9,
        "achieved_gflops": flops / 1e9 / med, "matmul_peak_gflops": peak,
        "params_m": sum(p.numel() for p in net.parameters()) / 1e6,
        "flow_res": net.flow_scale * scale[0], "head_res": net.refine.scale * scale[1],
        "tile": tiled, "content": content, "peak_rss_gb_by_frame": peaks,
    }
    out.update(base)
    if device.startswith("cuda"):
        out["peak_gpu_gb"] = torch.cuda.max_memory_allocated() / 1024**3
    return out


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--sizes", default="720p,1080p", help="comma list of 720p,1080p,4k")
    p.add_argument("--exposures", default="2,3", help="comma list of exposure counts")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--frames", type=int, default=8, help="frames per clip (>= 5 timed)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--precision", default="fp32")
    p.add_argument("--model", default=None, help="weights (default: the shipped model)")
    p.add_argument("--quick", action="store_true", help="one tiny case per exposure count (CI)")
    p.add_argument("--output", default="bench_out/speed.md")
    p.add_argument("--scale", default=None,
                   help="force flow,head multipliers, e.g. 2,2 (default: automatic)")
    p.add_argument("--tile", type=int, default=None,
                   help="tile side in pixels, 0 = never tile (default: automatic above 1080p)")
    p.add_argument("--no-flops", action="store_true", help="skip the FLOP count")
    p.add_argument("--content", default="noise", choices=["noise", "scene"],
                   help="frames of uniform noise (default) or a synthetic scene moving slowly "
                        "(realistic flows, which set the tiles' motion margins)")
    p.add_argument("--baseline", default=None, choices=["hdrflow"],
                   help="also time this network on the same frames (default: none)")
    p.add_argument("--one", nargs=2, metavar=("SIZE", "K"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)

    if args.one:
        scale = tuple(int(v) for v in args.scale.split(",")) if args.scale else None
        res = _one(args.one[0], int(args.one[1]), args.device, args.precision, args.threads,
                   args.frames, args.model, scale, args.tile, not args.no_flops, args.content,
                   args.baseline)
        print("RESULT " + json.dumps(res))
        return 0

    sizes = ["quick"] if args.quick else args.sizes.split(",")
    ks = [int(k) for k in args.exposures.split(",")]
    # at least 5 steady-state frames for every exposure count (see _one)
    results = []
    for size in sizes:
        for k in ks:
            frames = max(args.frames, 5 + 2 * (k - 1))
            cmd = [sys.executable, __file__, "--one", size, str(k), "--threads", str(args.threads),
                   "--frames", str(frames), "--device", args.device,
                   "--precision", args.precision]
            if args.model:
                cmd += ["--model", args.model]
            if args.scale:
                cmd += ["--scale", args.scale]
            if args.tile is not None:
                cmd += ["--tile", str(args.tile)]
            if args.no_flops:
                cmd += ["--no-flops"]
            cmd += ["--content", args.content]
            if args.baseline:
                cmd += ["--baseline", args.baseline]
            env = dict(os.environ, OMP_NUM_THREADS=str(args.threads))
            proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
            line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
            if proc.returncode != 0 or not line:
                print(proc.stdout, proc.stderr, file=sys.stderr)
                return 1
            res = json.loads(line[0][len("RESULT "):])
            results.append(res)
            print(f"{size} {k}-exp: {res['median_s']:.3f} s/frame "
                  f"(mean over whole cycles {res['mean_cycle_s']:.3f}), "
                  f"{res['peak_rss_gb']:.2f} GB peak, {res['gflop_per_frame']:.1f} GFLOP, "
                  f"{res['achieved_gflops']:.1f} GFLOP/s of {res['matmul_peak_gflops']:.0f}; "
                  "peak RSS after each frame (GB): "
                  + " ".join(f"{v:.2f}" for v in res["peak_rss_gb_by_frame"])
                  + (f"; {args.baseline} {res['baseline_median_s']:.3f} s/frame"
                     if args.baseline else ""))
    if args.device == "cpu":
        where = f"{args.device}, {args.threads} threads, {_cpu_name()}"
    else:
        import torch

        where = f"{args.device} ({torch.cuda.get_device_name(args.device)}), {args.precision}"
    lines = [
        f"Machine: {where}; torch {__import__('torch').__version__}.",
        "",
        "| size | exposures | s/frame (median) | mean over cycles | fps | min | peak RSS (GB) | "
        "peak GPU (GB) | "
        "GFLOP/frame | achieved GFLOP/s | matmul peak GFLOP/s | flow, heads run at | tiles | "
        "weights |" + (f" {args.baseline} s/frame (median) | hdrnet (mean over cycles) / "
                       f"{args.baseline} |"
                       if args.baseline else ""),
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|" + "---|---|" * bool(args.baseline),
    ]
    for r in results:
        lines.append(
            f"| {r['size']} ({r['width']}x{r['height']}) | {r['exposures']} | "
            f"{r['median_s']:.3f} | {r['mean_cycle_s']:.3f} | {1.0 / r['median_s']:.1f} | "
            f"{r['min_s']:.3f} | "
            f"{r['peak_rss_gb']:.2f} | "
            + (f"{r['peak_gpu_gb']:.2f}" if "peak_gpu_gb" in r else "–") + " | "
            f"{r['gflop_per_frame']:.1f} | {r['achieved_gflops']:.1f} | "
            f"{r['matmul_peak_gflops']:.0f} | 1/{r['flow_res']}, 1/{r['head_res']} | "
            f"{r['tile'] or 'none'} | {r['weights']} |"
            + (f" {r['baseline_median_s']:.3f} | {r['mean_cycle_s'] / r['baseline_median_s']:.2f} |"
               if args.baseline else ""))
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    (out.with_suffix(".json")).write_text(json.dumps(results, indent=1))
    print("\n".join(lines))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
