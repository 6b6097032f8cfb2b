"""What an evaluation writes: ``results.csv`` (one row per scored frame), ``summary.md``
(per-exposure-type and overall means) and ``grid.png`` (one row of pictures per scene).

All files are written atomically; ``results.csv`` only ever holds complete scenes, so a
resumed run skips exactly the scenes in it.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from hdrnet.evaluation.protocol import METRICS

__all__ = ["COLUMNS", "GRID_TILE", "TEMPORAL", "format_summary", "grid_row", "mean_psnr_t",
           "read_results", "write_grid", "write_results", "write_summary"]

#: results.csv's identifying columns, then the metrics.
KEYS = ("scene", "frame", "index", "ref_ev", "exposure", "num_exposures", "window")
#: Temporal-stability columns (empty for a scene's first scored frame or after a gap).
TEMPORAL = ("temporal_err", "temporal_err_gt")
COLUMNS = KEYS + METRICS + TEMPORAL
#: Suffix of the separately reported "prediction replaced by the reference where well
#: exposed" metrics.
REPLACED = "_replaced"
#: Long side of a grid tile in pixels.
GRID_TILE = 192
#: Error images in the grid are magnified by this factor.
ERROR_GAIN = 5.0


def columns(replaced: bool) -> tuple[str, ...]:
    return COLUMNS + (tuple(m + REPLACED for m in METRICS) if replaced else ())


def read_results(path: Path) -> list[dict[str, str]]:
    """Rows of an existing results.csv ([] when there is none)."""
    from hdrnet.io import InputError

    if not path.is_file():
        return []
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except (OSError, csv.Error) as exc:
        raise InputError(path, f"cannot read the results to resume ({exc})") from None
    if rows and not set(COLUMNS) <= set(rows[0]):
        raise InputError(path, "is not an hdrnet results.csv (columns differ); move it away")
    return rows


def _text(value: object) -> str:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6f}"
    return str(value)


def write_results(path: Path, rows: Sequence[dict], replaced: bool) -> None:
    """Write every row (dicts keyed by :func:`columns`), atomically."""
    from hdrnet.io import atomic_path

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns(replaced), extrasaction="ignore", restval="")
    w.writeheader()
    for r in rows:
        w.writerow({k: _text(v) for k, v in r.items()})
    with atomic_path(path) as tmp:
        tmp.write_text(buf.getvalue(), encoding="utf-8")


def _mean(rows: Sequence[dict], key: str) -> float:
    vals = [float(r[key]) for r in rows if r.get(key) not in (None, "")]
    vals = [v for v in vals if not math.isnan(v)]
    return sum(vals) / len(vals) if vals else float("nan")


def mean_psnr_t(rows: Sequence[dict]) -> float:
    """Mean PSNR-T over frames."""
    return _mean(rows, "psnr_t")


def _table(rows: Sequence[dict], metrics: Sequence[str]) -> list[str]:
    from hdrnet.data.real.clips import EXPOSURE_TYPES

    out = ["| exposures | reference | frames | " + " | ".join(metrics) + " |",
           "|---" * (3 + len(metrics)) + "|"]
    for k in sorted({int(r["num_exposures"]) for r in rows}):
        of_k = [r for r in rows if int(r["num_exposures"]) == k]
        groups = [(t, [r for r in of_k if r["exposure"] == t]) for t in EXPOSURE_TYPES[k]]
        for name, group in [*groups, ("all", of_k)]:
            if group:
                cells = [f"{_mean(group, m):.4f}" if m.startswith("ssim") else
                         f"{_mean(group, m):.2f}" if "psnr" in m else f"{_mean(group, m):.5f}"
                         for m in metrics]
                out.append(f"| {k} | {name} | {len(group)} | " + " | ".join(cells) + " |")
    return out


def format_summary(rows: Sequence[dict], dataset: str, replaced: bool, unscored: int) -> str:
    """summary.md's text: per-type and overall means, which frames were scored."""
    full = sum(r["window"] == "full" for r in rows)
    ends = len(rows) - full
    lines = [f"# hdrnet evaluation: {dataset}", "",
             f"{len(rows)} frames scored in {len({r['scene'] for r in rows})} scenes; means "
             "over frames.", "",
             *_table(rows, METRICS + TEMPORAL), "",
             f"Frames scored: every frame with its own ground truth; {full} with a full window, "
             f"{ends} at a clip's ends (window completed by the nearest frame of the same "
             "exposure, hdrnet.cycle.window_indices). "
             f"Frames without their own ground truth, not scored: {unscored}.", "",
             "Protocol: HDR in the dataset's units, both divided by max(GT) when it exceeds 1 "
             "and clipped to [0, 1]; PSNR-T with mu = 5000 (peak 1), PSNR-L, SSIM-T "
             "(torchmetrics, 11x11 Gaussian, sigma 1.5), PU21-PSNR (banding_glare, GT peak at "
             "4000 cd/m^2, peak 256); temporal_err: mean mu-law L1 between consecutive outputs "
             "after warping by DIS flow estimated on the ground truth (temporal_err_gt: the "
             "same on the ground truth).", ""]
    if replaced:
        lines += ["## Prediction replaced by the linearised reference where it is well exposed",
                  "", "Reported separately: the practice of some published test scripts, not "
                  "hdrnet's own output.", "",
                  *_table(rows, [m + REPLACED for m in METRICS]), ""]
    return "\n".join(lines)


def write_summary(path: Path, text: str) -> None:
    from hdrnet.io import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _tile(image: Tensor, h: int, w: int) -> Tensor:
    return F.interpolate(image[None].float(), size=(h, w), mode="bilinear", align_corners=False,
                         antialias=True)[0].clamp(0.0, 1.0)


def grid_row(ref_ldr: Tensor, pred_t: Tensor, gt_t: Tensor) -> np.ndarray:
    """One scene's row: reference input | output | ground truth (both μ-law tone-mapped,
    normalised as the metrics are) | |error| x 5.

    Shape:
        - inputs (3, H, W) in [0, 1]; output (h, 4w, 3) float32.
    """
    _, h, w = ref_ldr.shape
    s = GRID_TILE / max(h, w)
    th, tw = max(1, round(h * s)), max(1, round(w * s))
    err = ((pred_t - gt_t).abs() * ERROR_GAIN).clamp(0.0, 1.0)
    row = torch.cat([_tile(x, th, tw) for x in (ref_ldr, pred_t, gt_t, err)], dim=2)
    return row.permute(1, 2, 0).numpy()


def write_grid(path: Path, rows: Sequence[Path]) -> None:
    """Stack per-scene row PNGs (resized to a common width) into ``path``."""
    from hdrnet.io import read_ldr, write_ldr

    images = [torch.from_numpy(read_ldr(p)[0]).permute(2, 0, 1) for p in rows]
    if not images:
        return
    width = max(im.shape[2] for im in images)
    fitted = [_tile(im, max(1, round(im.shape[1] * width / im.shape[2])), width)
              for im in images]
    write_ldr(path, torch.cat(fitted, dim=1), bits=8)
