"""Quality benchmark on held-out synthetic clips (seeds never used for training).

    python benchmarks/quality.py                 # full: 2- and 3-exposure, slow and fast motion
    python benchmarks/quality.py --sizes 256,720p --samples 8   # a resolution axis
    python benchmarks/quality.py --quick         # tiny, for CI
    python benchmarks/quality.py --paired        # each scene with every exposure as reference
    python benchmarks/quality.py --content pan   # a panning camera (a homography per frame)
    python benchmarks/quality.py --content pan_object   # the same, and an object moving on its own
    python benchmarks/quality.py --noise-scale 0.1      # the same cameras with a tenth of the noise

Motion presets scale with the frame's shorter side (6 / 40 px per frame at 256² for slow /
fast: 17 / 112 px at 720p), as the same scene filmed at a higher resolution moves. Frames above
the training size run the flow CNN and heads at reduced resolution (``auto_scale``), as
``hdrnet reconstruct`` does. Besides the means over all windows, each row reports PSNR-T per
reference exposure (low / high, or low / mid / high: the flicker between frames) and PSNR-L
over the ground truth's brightest 4 % of pixels (the highlights; printed per reference exposure
too, and in the JSON, as PSNR-L is).

Scores PSNR-T, PSNR-L and SSIM-T (shared/DESIGN.md; means over frames) of:
- hdrnet (shipped model) and its ablations: without occlusion fixing, without refinement
  (the heads' priors alone), and the CNN-only flow input (a model trained without exposure
  matching, when its weights are given with --cnn-only-weights);
- the same merge without alignment (zero flow: neighbours used as they are);
- a classical pipeline: OpenCV DIS optical flow between exposure-matched frames, then the same
  occlusion test, refinement and merge;
- the true flow: the renderer's flows in place of hdrnet's, then the same occlusion test,
  refinement and merge (what alignment alone can still gain);
- the oracle: the true missing exposure of the same instant, perfectly aligned, then the same
  merge.
Writes a Markdown table and a PNG grid (inputs, result, ground truth, error, flow).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from hdrnet.inference import auto_scale, load_model
from hdrnet.metrics import hdr_metrics, psnr_l_brightest
from hdrnet.models.candidates import merge_true_exposures
from hdrnet.models.denoise import denoise_merged
from hdrnet.models.inputs import Ablation, Flows, Frames, Scales
from hdrnet.models.network import CANONICAL, HDRNet
from hdrnet.photometry import tonemapped
from hdrnet.viz import flow_to_rgb

#: first seed of the benchmark's clips; training and validation use seeds far below it
BENCH_SEED = 900_000


def dis_flow(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """OpenCV DIS flow a->b of two (H, W) uint8 images, (2, H, W) float32."""
    import cv2

    cv2.setNumThreads(torch.get_num_threads())
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    flow = dis.calc(a, b, None)  # [H, W, 2]
    return np.ascontiguousarray(flow.transpose(2, 0, 1))


def _gray8(lin: torch.Tensor) -> np.ndarray:
    code = CANONICAL.forward(lin.clamp(0, 1)).mean(0)
    return (code.numpy() * 255 + 0.5).astype(np.uint8)


def dis_flows(sample: dict) -> tuple[torch.Tensor, torch.Tensor]:
    """DIS flows reference<->each neighbour, on exposure-matched frames (the darker frame gained
    to the brighter one's EV and clipped). Returns (1, N, 2, H, W) x 2."""
    lin, ev = sample["lin"], sample["ev"]
    n = lin.shape[0]
    c = n // 2
    ref_to, to_ref = torch.zeros(1, n, 2, *lin.shape[-2:]), torch.zeros(1, n, 2, *lin.shape[-2:])
    for i in range(n):
        if i == c:
            continue
        gain_r = 2.0 ** max(float(ev[i] - ev[c]), 0.0)
        gain_i = 2.0 ** max(float(ev[c] - ev[i]), 0.0)
        a, b = _gray8(lin[c] * gain_r), _gray8(lin[i] * gain_i)
        ref_to[0, i] = torch.from_numpy(dis_flow(a, b))
        to_ref[0, i] = torch.from_numpy(dis_flow(b, a))
    return ref_to, to_ref


@torch.no_grad()
def oracle_hdr(net: HDRNet, sample: dict, scales: Scales = Scales(), learned: bool = True
               ) -> torch.Tensor:
    """The same merge with the true missing exposure(s), perfectly aligned, nothing occluded,
    its head at the resolution ``scales`` gives it, then the graph's noise filter by one level
    per tone (no noise map: its candidates are one true exposure three times over, not three
    independent samples; ``learned=False``: the merge's hat prior alone, a classical
    hat-weighted merge of the true exposures, not filtered)."""
    lin, ev = sample["lin"][None], sample["ev"][None]
    c = lin.shape[1] // 2
    hdr = merge_true_exposures(net.merge, lin[:, c], ev[:, c], sample["oracle_lin"][None],
                               sample["oracle_ev"][None], learned=learned,
                               scale=net.merge.scale * scales.heads, exposure_weight=learned)
    return denoise_merged(hdr, lin[:, c], ev[:, c], ev.amin(1)) if learned else hdr


#: ablation rows -> the part of the graph they switch off (no_refinement: the refinement head's
#: prior alone, the merge head as trained)
ABLATIONS = {"no_unseen_fill": Ablation(unseen_fill=False),
             "no_coarse_hypothesis": Ablation(coarse_hypothesis=False),
             "no_local_search": Ablation(local_search=False),
             "no_densify": Ablation(densify=False),
             "no_coarse_search": Ablation(coarse_search=False),
             "no_propagation": Ablation(propagation=False),
             "no_variational": Ablation(variational=False),
             "no_finer_grid": Ablation(finer_grid=False),
             "no_global_motion": Ablation(global_motion=False),
             "no_neighbour_motion": Ablation(neighbour_motion=False),
             "no_brighter_fits": Ablation(brighter_fits=False),
             "no_occlusion_fixing": Ablation(occlusion_fixing=False),
             "no_refinement": Ablation(refinement=False),
             "no_learned_merge": Ablation(learned_merge=False),
             "no_sharp_warp": Ablation(sharp_warp=False),
             "no_clipped_mean": Ablation(clipped_mean=False),
             "no_clip_test": Ablation(clip_test=False),
             "no_exposure_weight": Ablation(exposure_weight=False),
             "no_denoise": Ablation(denoise=False),
             "no_noise_map": Ablation(noise_map=False)}


@torch.no_grad()
def run_method(net: HDRNet, sample: dict, method: str, scales: Scales = Scales()
               ) -> tuple[torch.Tensor, torch.Tensor | None]:
    """HDR (3, H, W) of one sample by one method, and the flow ref->first neighbour it used."""
    frames = Frames(sample["ldr"][None], sample["lin"][None], sample["ev"][None])
    ldr = frames.ldr
    c = ldr.shape[1] // 2
    if method in ("oracle", "oracle_prior"):
        return oracle_hdr(net, sample, scales, learned=method == "oracle")[0], None
    if method in ("hdrnet", "cnn_only"):
        out = net(frames, scales=scales)
    elif method in ABLATIONS:  # the network with one part switched off
        out = net(frames, scales=scales, ablation=ABLATIONS[method])
    elif method == "no_alignment":
        zero = torch.zeros(1, ldr.shape[1], 2, *ldr.shape[-2:])
        out = net(frames, Flows(zero, zero), scales=scales)
    elif method == "dis":
        out = net(frames, Flows(*dis_flows(sample)), scales=scales)
    elif method == "true_flow":  # the renderer's flows: alignment's upper bound, same heads
        out = net(frames, Flows(sample["flow_ref_to"][None], sample["flow_to_ref"][None]),
                  scales=scales)
    else:
        raise ValueError(method)
    return out["hdr"][0], out["flow_ref_to"][0, c - 1]


#: the pans' turn rates: each window draws its rate uniformly within this share of the motion
#: preset, and turns left or right. The preset itself is a whole number of pixels at 384x256
#: (6 and 40 px per frame at the centre), which made every neighbour a pixel-shifted copy of
#: the scene near the centre: the true flow warped it without interpolating and kept all its
#: noise, where a flow a fraction of a pixel off averages the noise away. Real pans move by
#: fractions of a pixel, either way.
PAN_SPREAD = 0.1


def pan_rates(hw: tuple[int, int], motion: str) -> tuple[float, float]:
    """The (lo, hi) turn rates of the benchmark's pans at frame size ``hw`` (H, W), in pixels
    per frame at the frame centre: the motion preset, +-:data:`PAN_SPREAD` of it."""
    from hdrnet.data.synthetic import SceneConfig

    pan = SceneConfig(height=hw[0], width=hw[1], motion=motion).motion_px()
    return pan * (1 - PAN_SPREAD), pan * (1 + PAN_SPREAD)


#: named frame sizes (H, W)
NAMED_SIZES = {"720p": (720, 1280), "1080p": (1080, 1920), "2160p": (2160, 3840)}


def parse_size(text: str) -> tuple[int, int]:
    """(H, W) of "256" (square), "720p"/"1080p"/"2160p" or "WxH"."""
    text = text.strip().lower()
    if text in NAMED_SIZES:
        return NAMED_SIZES[text]
    if "x" in text:
        w, h = text.split("x", 1)
        return int(h), int(w)
    return int(text), int(text)


def _tm(hdr: torch.Tensor, ev_min: float) -> np.ndarray:
    return tonemapped(hdr, ev_min).permute(1, 2, 0).numpy()


def make_grid(rows: list[list[np.ndarray]], path: Path) -> None:
    """Write rows of (H, W, 3) float images as one PNG."""
    from hdrnet.io import write_ldr

    h, w = rows[0][0].shape[:2]
    cols = max(len(r) for r in rows)
    pad = 4
    grid = np.ones(((h + pad) * len(rows), (w + pad) * cols, 3), np.float32)
    for i, row in enumerate(rows):
        for j, img in enumerate(row):
            grid[i * (h + pad):i * (h + pad) + h, j * (w + pad):j * (w + pad) + w] = img
    write_ldr(path, np.clip(grid, 0, 1), bits=8)


#: the benchmark's EV cycles per exposure count
PATTERNS = {2: (-2.0, 1.0), 3: (-2.0, 0.0, 2.0)}


def window_sets(content: str, hw: tuple[int, int], k: int, motion: str, samples: int,
                photos: float, paired: bool, noise_scale: float) -> list:
    """The benchmark's held-out windows of one row: one dataset, or with ``paired`` one per
    reference exposure (every scene once per phase of the cycle, the same scene, camera and
    noise seeds). ``content``: layers, pan or pan_object (``--content``)."""
    from hdrnet.data.datasets import PanningHDRVideoDataset, SyntheticHDRVideoDataset
    from hdrnet.data.synthetic import SceneConfig

    phases = range(k) if paired else [None]
    seed = BENCH_SEED + 1000 * k + (0 if motion == "slow" else 500)
    scene = SceneConfig(photo_probability=photos)
    if content in ("pan", "pan_object"):  # a turning camera over a wide scene
        return [PanningHDRVideoDataset(samples, hw, PATTERNS[k], seed + 100,
                                       pan_range=pan_rates(hw, motion), scene=scene, phase=phase,
                                       moving_object=content == "pan_object",
                                       noise_scale=noise_scale)
                for phase in phases]
    return [SyntheticHDRVideoDataset(samples, size=hw, exposures=PATTERNS[k], seed=seed,
                                     motion=motion, scene=scene, phase=phase,
                                     noise_scale=noise_scale)
            for phase in phases]


def evaluate(args: argparse.Namespace) -> list[dict]:
    torch.set_num_threads(args.threads)
    nets = {}
    for k in (int(v) for v in args.exposures.split(",")):
        try:
            nets[k] = load_model(args.weights.format(k=k) if args.weights else None, k)
        except ValueError as exc:
            print(f"skipping {k} exposures: {exc}", file=sys.stderr)
    cnn_only = load_model(args.cnn_only_weights) if args.cnn_only_weights else None
    results, grid_rows = [], []
    for (k, net), size, motion in itertools.product(nets.items(), args.sizes.split(","),
                                                    args.motions.split(",")):
        hw = parse_size(size)
        # --paired: every scene once per reference exposure (the same scene, camera and noise
        # seeds), so the per-reference means compare like with like
        sets = window_sets(args.content, hw, k, motion, args.samples, args.photos, args.paired,
                           args.noise_scale)
        methods = ["hdrnet", "no_denoise", "no_noise_map", "no_exposure_weight", "no_sharp_warp",
                   "no_clipped_mean", "no_clip_test", "no_occlusion_fixing",
                   "no_refinement", "no_learned_merge", "no_alignment", "dis",
                   "true_flow", "oracle", "oracle_prior"]
        if net.unseen_fill:
            methods.insert(1, "no_unseen_fill")
        if net.coarse_hypothesis:
            methods.insert(1, "no_coarse_hypothesis")
        if net.global_motion:
            methods.insert(1, "no_global_motion")
            methods.insert(2, "no_neighbour_motion")
        if net.refines_finer(net.flow_scale * auto_scale(net, *hw).flow):  # else = hdrnet
            methods.insert(1, "no_finer_grid")
        if net.local_search:
            methods.insert(1, "no_variational")
            methods.insert(1, "no_propagation")
            methods.insert(1, "no_densify")
            methods.insert(1, "no_coarse_search")
            methods.insert(1, "no_local_search")
        if cnn_only is not None and k == cnn_only.num_exposures:
            methods.insert(1, "cnn_only")
        if args.methods:
            methods = [m for m in methods if m in args.methods.split(",")]
        scores: dict[str, dict[str, list[float]]] = {m: {} for m in methods}
        seconds: dict[str, float] = {m: 0.0 for m in methods}
        for s, phase_i, sample in ((s, i, ds[s]) for s in range(args.samples)
                                   for i, ds in enumerate(sets)):
            ev_min = float(sample["ev"].min())
            c = sample["ev"].shape[0] // 2
            # which exposure of the cycle the reference is: 0 = the darkest
            ref_type = int(np.argmin([abs(e - float(sample["ev"][c]))
                                      for e in sorted(PATTERNS[k])]))
            outs = {}
            for m in methods:
                model = cnn_only if m == "cnn_only" else net
                t = time.perf_counter()
                hdr, flow = run_method(model, sample, m, auto_scale(model, *hw))
                seconds[m] += time.perf_counter() - t
                outs[m] = (hdr, flow)
                met = hdr_metrics(hdr[None], sample["hdr"][None], ev_min)
                met["psnr_l_bright"] = psnr_l_brightest(hdr[None], sample["hdr"][None], ev_min)
                met[f"psnr_t_ref{ref_type}"] = met["psnr_t"]
                met[f"psnr_l_ref{ref_type}"] = met["psnr_l"]
                met[f"psnr_l_bright_ref{ref_type}"] = met["psnr_l_bright"]
                for name, v in met.items():
                    scores[m].setdefault(name, []).append(float(v))
            first = s == 0 and phase_i == 0
            if first and len(grid_rows) < 4 and max(hw) <= 512 and {"hdrnet", "dis"} <= set(outs):
                hdr, flow = outs["hdrnet"]
                err = (torch.from_numpy(_tm(hdr, ev_min) - _tm(sample["hdr"], ev_min))
                       .abs().mean(-1, keepdim=True) * 5).clamp(0, 1).expand(-1, -1, 3).numpy()
                grid_rows.append(
                    [sample["ldr"][i].permute(1, 2, 0).numpy() for i in range(len(sample["ldr"]))]
                    + [_tm(hdr, ev_min), _tm(sample["hdr"], ev_min), err,
                       flow_to_rgb(flow).permute(1, 2, 0).numpy(),
                       _tm(outs["dis"][0], ev_min)])
        for m in methods:
            windows = args.samples * len(sets)
            row = {"exposures": k, "size": size, "motion": motion, "method": m,
                   "samples": windows, "s_per_sample": seconds[m] / windows}
            row.update({name: float(np.mean(v)) for name, v in scores[m].items()})
            per_ref = [row[f"psnr_t_ref{i}"] for i in range(k) if f"psnr_t_ref{i}" in row]
            row["ref_spread"] = max(per_ref) - min(per_ref)
            bright = [row[f"psnr_l_bright_ref{i}"] for i in range(k)
                      if f"psnr_l_bright_ref{i}" in row]
            results.append(row)
            print(f"{k}-exp {size:>5s} {motion:6s} {m:22s} PSNR-T {row['psnr_t']:6.2f}  "
                  f"PSNR-L {row['psnr_l']:6.2f}  SSIM-T {row['ssim_t']:.4f}  "
                  f"highlights PSNR-L {row['psnr_l_bright']:6.2f}  "
                  f"per reference {' / '.join(f'{v:.2f}' for v in per_ref)}  "
                  f"highlights per reference {' / '.join(f'{v:.2f}' for v in bright)}")
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    if grid_rows:
        make_grid(grid_rows, out.with_suffix(".png"))
    return results


LABELS = {
    "hdrnet": "hdrnet (shipped model)",
    "no_unseen_fill": "hdrnet without the unseen fill",
    "no_coarse_hypothesis": "hdrnet without the coarse flow hypothesis",
    "no_local_search": "hdrnet without the local flow search",
    "no_densify": "hdrnet, local search without densification",
    "no_propagation": "hdrnet, local search without propagation",
    "no_variational": "hdrnet, local search without its variational refinement",
    "no_finer_grid": "hdrnet, large frames' search without its end on the finer grid",
    "no_global_motion": "hdrnet without the global motion hypothesis",
    "no_neighbour_motion": "hdrnet, the fits where a bright reference clips (no neighbours' motion)",
    "no_coarse_search": "hdrnet, local search on the flow grid only (no coarse level)",
    "cnn_only": "hdrnet, CNN-only flow input (no exposure matching)",
    "no_occlusion_fixing": "hdrnet without occlusion fixing",
    "no_learned_merge": "hdrnet with the merge head's prior alone (a hat-weighted merge)",
    "no_sharp_warp": "hdrnet, bilinear warps where a bright reference clips (not bicubic)",
    "no_clipped_mean": "hdrnet, the learned merge where a bright reference clips (no warps' mean)",
    "no_clip_test": "hdrnet, the fits where a bright reference clips without the clip test",
    "no_exposure_weight": "hdrnet, the merge's prior without its weight on brighter exposures",
    "no_denoise": "hdrnet without the noise filter of the merged HDR",
    "no_noise_map": "hdrnet, the noise filter by one level per tone (no per-pixel map)",
    "no_refinement": "hdrnet without refinement (its prior: visibility-weighted warps)",
    "no_alignment": "same merge, no alignment (zero flow)",
    "dis": "OpenCV DIS flow (exposure-matched) + same merge",
    "true_flow": "the renderer's true flow + same occlusion test and heads",
    "oracle": "oracle: true missing exposure, same merge",
    "oracle_prior": "oracle: true missing exposure, the merge's prior alone (hat-weighted)",
}


def to_markdown(results: list[dict], args: argparse.Namespace) -> str:
    lines = [f"Held-out synthetic clips: {results[0]['samples']} windows per row at "
             f"sizes {args.sizes}, photo textures {args.photos:g}, random cameras"
             f"{f' (noise levels x {args.noise_scale:g})' if args.noise_scale != 1 else ''}, "
             f"dataset seeds {BENCH_SEED}+ (a sample's "
             f"seed is dataset seed x 1,000,003 + index; training uses dataset seed 0, validation "
             f"1, test 2){'; every scene once per reference exposure (--paired)' if args.paired else ''}. "
             f"`python benchmarks/quality.py{' --quick' if args.quick else ''}`.", "",
             "| exposures | size | motion | method | PSNR-T | PSNR-L | SSIM-T | PSNR-L brightest 4 % "
             "| PSNR-T per reference (low / … / high) | s/window (CPU) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        per_ref = " / ".join(f"{r[f'psnr_t_ref{i}']:.2f}" for i in range(r["exposures"])
                             if f"psnr_t_ref{i}" in r)
        lines.append(f"| {r['exposures']} | {r['size']} | {r['motion']} | {LABELS[r['method']]} | "
                     f"{r['psnr_t']:.2f} | {r['psnr_l']:.2f} | {r['ssim_t']:.4f} | "
                     f"{r['psnr_l_bright']:.2f} | {per_ref} | {r['s_per_sample']:.3f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--samples", type=int, default=24, help="windows per pattern and motion")
    p.add_argument("--sizes", default="256",
                   help="comma-separated frame sizes: N (N x N), 720p, 1080p, 2160p or WxH")
    p.add_argument("--motions", default="slow,fast")
    p.add_argument("--content", default="layers", choices=("layers", "pan", "pan_object"),
                   help="layers: the procedural clips (moving layers, a camera that moves in its "
                        "image plane); pan: a camera turning over a wide static scene (its "
                        "image motion at the frame centre within 10 %% of the motion preset, "
                        "either way); pan_object: "
                        "the same with one object moving on its own across it")
    p.add_argument("--methods", default=None,
                   help="comma-separated subset of the rows (e.g. hdrnet,no_unseen_fill,dis)")
    p.add_argument("--photos", type=float, default=0.0,
                   help="chance that a scene layer is textured by a bundled photograph (0-1)")
    p.add_argument("--weights", default=None,
                   help="weights path template with {k} (default: the shipped models)")
    p.add_argument("--cnn-only-weights", default=None,
                   help="a model trained with exposure_matched: false, for the ablation")
    p.add_argument("--exposures", default="2,3", help="exposure counts to score")
    p.add_argument("--paired", action="store_true",
                   help="score every scene once per reference exposure (K windows per sample), "
                        "so that the per-reference means are over the same scenes")
    p.add_argument("--noise-scale", type=float, default=1.0,
                   help="a factor on the random cameras' shot and read noise levels (the same "
                        "scenes and cameras; 0.1: a tenth of the noise, 0: none)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--quick", action="store_true", help="2 windows of 64x64 per row (CI)")
    p.add_argument("--output", default="bench_out/quality.md")
    args = p.parse_args(argv)
    if args.quick:
        args.samples, args.sizes = 2, "64"
    results = evaluate(args)
    if not results:
        print("no model to evaluate", file=sys.stderr)
        return 1
    md = to_markdown(results, args)
    out = Path(args.output)
    out.write_text(md)
    out.with_suffix(".json").write_text(json.dumps(results, indent=1))
    print(md)
    print(f"wrote {out} and {out.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
