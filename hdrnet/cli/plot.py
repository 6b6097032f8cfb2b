"""``hdrnet plot runs/<name>/version_<n>/metrics.csv [--output curves.png]``: training curves.

Draws one panel per metric (by default the validation PSNR-T, PSNR-L, flow EPE and the training
loss, smoothed) against the step, from the CSVLogger's ``metrics.csv``, with OpenCV (no
plotting package needed). Several CSV files overlay, one colour each (e.g. a run and its
resumed continuation, or two runs to compare), named in a legend above the panels: each
run's folder (``name/version_n`` for a CSVLogger's), or ``--labels``.
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import numpy as np

from hdrnet.cli.parsing import CommandParser

__all__ = ["main", "read_metrics", "draw_curves", "run_label"]

DEFAULT_KEYS = ("val/psnr_t", "val/psnr_l", "val/epe", "train/loss")
#: panel size in pixels and the margin around its plot area
PANEL_W, PANEL_H, MARGIN = 420, 280, 48
#: height of the legend band (drawn when several CSV files overlay)
LEGEND_H = 28
#: BGR colours of successive CSV files
COLOURS = ((200, 90, 30), (40, 120, 230), (60, 170, 60), (160, 60, 160))
#: training curves are noisy per step: a centred moving mean over this many logged points
SMOOTH = 9


def read_metrics(path: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every numeric column of a metrics.csv as (steps, values), rows without a value skipped."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ValueError(f"{path}: cannot read a metrics CSV ({exc})") from None
    if not rows or "step" not in rows[0]:
        raise ValueError(f"{path}: not a Lightning CSVLogger metrics.csv (no 'step' column)")
    out: dict[str, tuple[list[float], list[float]]] = {}
    for row in rows:
        try:
            step = float(row["step"])
        except (TypeError, ValueError):
            continue
        for key, value in row.items():
            if key in ("step", "epoch") or not value:
                continue
            try:
                v = float(value)
            except ValueError:
                continue
            if math.isfinite(v):
                out.setdefault(key, ([], []))[0].append(step)
                out[key][1].append(v)
    return {k: (np.asarray(s), np.asarray(v)) for k, (s, v) in out.items()}


def _smooth(v: np.ndarray) -> np.ndarray:
    if len(v) < SMOOTH:
        return v
    kernel = np.ones(SMOOTH) / SMOOTH
    padded = np.pad(v, SMOOTH // 2, mode="edge")
    return np.convolve(padded, kernel, mode="valid")


def _panel(key: str, series: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    import cv2

    img = np.full((PANEL_H, PANEL_W, 3), 255, np.uint8)
    x0, y0, x1, y1 = MARGIN, 24, PANEL_W - 12, PANEL_H - MARGIN
    cv2.rectangle(img, (x0, y0), (x1, y1), (0, 0, 0), 1)
    cv2.putText(img, key, (x0, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    pts = [(s, v) for s, v in series if len(s)]
    if not pts:
        cv2.putText(img, "no data", (x0 + 10, y0 + 40), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    (0, 0, 200), 1, cv2.LINE_AA)
        return img
    s_all = np.concatenate([s for s, _ in pts])
    v_all = np.concatenate([v for _, v in pts])
    s_lo, s_hi = float(s_all.min()), float(max(s_all.max(), s_all.min() + 1))
    v_lo, v_hi = float(v_all.min()), float(v_all.max())
    if v_hi - v_lo < 1e-9:
        v_lo, v_hi = v_lo - 0.5, v_hi + 0.5
    pad = 0.05 * (v_hi - v_lo)
    v_lo, v_hi = v_lo - pad, v_hi + pad

    def xy(s: float, v: float) -> tuple[int, int]:
        return (int(round(x0 + (s - s_lo) / (s_hi - s_lo) * (x1 - x0))),
                int(round(y1 - (v - v_lo) / (v_hi - v_lo) * (y1 - y0))))

    font = cv2.FONT_HERSHEY_SIMPLEX
    for i in range(5):  # ticks
        v = v_lo + (v_hi - v_lo) * i / 4
        y = xy(s_lo, v)[1]
        cv2.line(img, (x0 - 4, y), (x0, y), (0, 0, 0), 1)
        cv2.putText(img, f"{v:.3g}", (2, y + 4), font, 0.35, (0, 0, 0), 1, cv2.LINE_AA)
        s = s_lo + (s_hi - s_lo) * i / 4
        x = xy(s, v_lo)[0]
        cv2.line(img, (x, y1), (x, y1 + 4), (0, 0, 0), 1)
        cv2.putText(img, f"{s:.0f}", (x - 12, y1 + 18), font, 0.35, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "step", (x1 - 30, PANEL_H - 8), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    for j, (s, v) in enumerate(series):
        if not len(s):
            continue
        order = np.argsort(s, kind="stable")
        s, v = s[order], v[order]
        if key.startswith("train/"):
            v = _smooth(v)
        poly = np.array([xy(a, b) for a, b in zip(s, v)], np.int32)
        colour = COLOURS[j % len(COLOURS)]
        cv2.polylines(img, [poly], False, colour, 2 if len(s) < 50 else 1, cv2.LINE_AA)
        if len(s) < 50:
            for p in poly:
                cv2.circle(img, tuple(int(c) for c in p), 3, colour, -1, cv2.LINE_AA)
    return img


def run_label(path: Path) -> str:
    """A run's name from its metrics.csv path: the folder, with the run's name before a
    CSVLogger's ``version_n`` (``runs/finetune_2exp/version_0/metrics.csv`` ->
    ``finetune_2exp/version_0``)."""
    folder = path.resolve().parent
    if folder.name.startswith("version_"):
        return f"{folder.parent.name}/{folder.name}"
    return folder.name


def _legend(labels: list[str], width: int) -> np.ndarray:
    """A white band with a colour swatch and a label per run, in the curves' colours."""
    import cv2

    font, scale = cv2.FONT_HERSHEY_SIMPLEX, 0.45
    band = np.full((LEGEND_H, width, 3), 255, np.uint8)
    x = MARGIN
    for j, label in enumerate(labels):
        colour = COLOURS[j % len(COLOURS)]
        cv2.line(band, (x, LEGEND_H // 2), (x + 24, LEGEND_H // 2), colour, 3, cv2.LINE_AA)
        cv2.putText(band, label, (x + 30, LEGEND_H // 2 + 5), font, scale, (0, 0, 0), 1,
                    cv2.LINE_AA)
        x += 30 + cv2.getTextSize(label, font, scale, 1)[0][0] + 24
    return band


def draw_curves(paths: list[Path], keys: tuple[str, ...] = DEFAULT_KEYS,
                labels: list[str] | None = None) -> np.ndarray:
    """A (H, W, 3) uint8 BGR image: one panel per key, panels in rows of two; above them a
    legend naming each CSV's colour (``labels``, default :func:`run_label`) when there are
    several."""
    data = [read_metrics(p) for p in paths]
    if labels is not None and len(labels) != len(paths):
        raise ValueError(f"{len(labels)} labels for {len(paths)} CSV files")
    panels = [_panel(k, [d.get(k, (np.zeros(0), np.zeros(0))) for d in data]) for k in keys]
    if len(panels) % 2:
        panels.append(np.full_like(panels[0], 255))
    rows = [np.concatenate(panels[i:i + 2], 1) for i in range(0, len(panels), 2)]
    if len(paths) > 1:
        rows.insert(0, _legend(labels or [run_label(p) for p in paths], rows[0].shape[1]))
    return np.concatenate(rows, 0)


def main(argv: list[str] | None = None) -> int:
    """Run ``hdrnet plot``: 0 on success, 2 for an unreadable CSV or an unwritable PNG."""
    p = CommandParser("hdrnet plot", __doc__, raw_description=True)
    p.add_argument("csv", nargs="+", help="CSVLogger metrics.csv file(s)")
    p.add_argument("--output", default=None,
                   help="PNG to write (default: curves.png beside the first CSV)")
    # dest: a jsonargparse Namespace has a keys() method
    p.add_argument("--keys", dest="panel_keys", metavar="KEYS", default=",".join(DEFAULT_KEYS),
                   help="comma-separated metric columns, one panel each")
    p.add_argument("--labels", default=None,
                   help="comma-separated names of the CSV files in the legend (default: each "
                        "run's folder)")
    args = p.parse_args(argv)
    from hdrnet.io.errors import atomic_path

    csvs = [Path(c) for c in args.csv]
    try:
        labels = [v.strip() for v in args.labels.split(",")] if args.labels else None
        img = draw_curves(csvs, tuple(k.strip() for k in args.panel_keys.split(",") if k.strip()),
                          labels)
        out = Path(args.output) if args.output else csvs[0].with_name("curves.png")
        import cv2

        ok, buf = cv2.imencode(".png", img)
        if not ok:
            raise ValueError(f"{out}: PNG encoding failed")
        with atomic_path(out) as tmp:
            Path(tmp).write_bytes(buf.tobytes())
    except (ValueError, OSError) as exc:
        print(f"hdrnet plot: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0

