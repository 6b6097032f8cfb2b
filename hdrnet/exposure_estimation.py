"""``--exposures auto``: the exposure cycle of a clip, from EXIF or from the frames themselves.

From the frames, by matching tones rather than pixels: for a scene of radiance R, frame a
records R * 2^ea and frame b R * 2^eb, so at any rank (quantile p) where both frames are well
exposed, the p-quantiles of their linearised codes differ by exactly eb - ea, however the
content moved between them (a histogram ignores where things are) and whatever is clipped (the
clipped and the near-black pixels only fill the ranks beyond). Each frame's per-channel code
quantiles (at :data:`_PROBS`, on a pixel subsample) are linearised with the camera response,
and the EV step of each consecutive pair is the median of the log2 quantile ratios over the
channels and ranks well exposed (codes in [LOW_CODE, HIGH_CODE]) in both frames. A pair with
fewer than :data:`MIN_QUANTILES` of those is weak and left out. What moves in or out of the
frame changes the histograms a little: a slow drift of the scene's brightness, which the
cycle fit cancels, and noise, which the medians over many pairs average out.

A K-exposure cycle (K = 2 or 3) makes the steps periodic with period K and zero sum over a
period. For each K, every run of K consecutive steps is closed (its mean removed) and each cycle
position takes the median over the runs; the cycle is the K whose fit explains the steps
(confidence = the fraction of closed runs within :data:`STEP_TOLERANCE` of the fit, at least
:data:`MIN_CONFIDENCE`) with exposures at least :data:`MIN_GAP` apart, and its steps'
standard error must be at most :data:`MAX_UNCERTAINTY`. Otherwise, or with fewer than
:data:`MIN_STEPS` usable pairs, the estimate is refused with an :class:`InputError` that names
the frames.

Convention (the common offset is arbitrary, only the gaps are measured): the darkest exposure
is EV :data:`DARKEST_EV` = -2, as in the cycles the shipped models were trained on (-2/+1 and
-2/0/+2), and the first frame starts the cycle.

From EXIF (JPEG/TIFF folders): where every frame has ExposureTime (tag 33434), the relative
exposure is t * ISO / N² (FNumber 33437 and ISO 34855 where every frame has them), and the same
convention sets the offset.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import torch

from hdrnet.io.errors import InputError
from hdrnet.photometry import Response, get_response, linearize

__all__ = [
    "DARKEST_EV",
    "ExposureEstimate",
    "estimate_cycle",
    "tone_quantiles",
    "pair_steps",
    "exif_exposures",
    "auto_exposures",
    "benchmark",
]

#: the EV given to the darkest exposure of a found cycle (the shipped models' training cycles)
DARKEST_EV = -2.0
#: codes outside [LOW_CODE, HIGH_CODE] are too dark (noise, quantisation) or near clipping
LOW_CODE, HIGH_CODE = 0.12, 0.9
#: probabilities at which each channel's code quantiles are compared
_PROBS = np.linspace(0.0025, 0.9975, 399)
#: pixels sampled per frame for its quantiles (a regular stride on larger frames)
MAX_PIXELS = 1 << 19
#: floor of linear values before the log (a code of 0 would give -inf)
_TINY = 1e-12
#: fewest (channel, quantile) pairs well exposed in both frames for a step to count
MIN_QUANTILES = 30
#: a step agrees with a cycle fit when within this many EV
STEP_TOLERANCE = 0.5
#: the largest uncertainty of a found step (standard error or closure error) accepted, in EV
MAX_UNCERTAINTY = 0.05
#: a normal distribution's standard deviation per median absolute deviation
_MAD_TO_SIGMA = 1.4826
#: fewest usable consecutive-frame steps
MIN_STEPS = 4
#: fewest whole cycles of usable steps for the drift-cancelling fit
MIN_RUNS = 3
#: exposures of one cycle must differ by at least this many EV
MIN_GAP = 0.5
#: fraction of steps the cycle must explain
MIN_CONFIDENCE = 0.8
#: frames read for the estimate (the first ones; every used step must fit)
MAX_FRAMES = 48
#: exposure cycles of :func:`benchmark`'s clips (gaps of 2 to 4.5 EV)
BENCHMARK_CYCLES = ((-2.0, 1.0), (-1.5, 1.5), (-3.0, 0.0), (-2.0, 0.0, 2.0), (-3.0, -1.0, 1.5),
                    (-1.0, 1.0), (-2.5, 0.5), (-2.0, -0.5, 1.0))
#: EXIF tags (TIFF/EXIF 2.3): ExposureTime, FNumber, ISOSpeedRatings, and the Exif sub-IFD
EXIF_EXPOSURE_TIME, EXIF_FNUMBER, EXIF_ISO, EXIF_IFD = 33434, 33437, 34855, 0x8769


@dataclass
class ExposureEstimate:
    """A found exposure cycle.

    Attributes:
        evs: EV of every frame of the clip.
        cycle: EVs of one cycle, from the first frame.
        source: ``"exif"`` or ``"frames"``.
        confidence: fraction of the consecutive-frame steps the cycle explains (1.0 for EXIF).
        steps: the measured EV step of each used pair (i, i+1) (frames only).
        spread: the steps' uncertainty (largest standard error), in EV.
    """

    evs: list[float]
    cycle: list[float]
    source: str
    confidence: float
    steps: dict[int, float] = field(default_factory=dict)
    spread: float = 0.0

    def describe(self) -> str:
        """One line for the user."""
        cyc = ", ".join(f"{e:+.2f}" for e in self.cycle)
        gaps = ", ".join(f"{b - a:+.2f}" for a, b in zip(self.cycle, self.cycle[1:]))
        if self.source == "exif":
            return f"exposures from EXIF: cycle [{cyc}] EV (steps {gaps})"
        return (f"exposures found from the frames: {len(self.cycle)}-exposure cycle [{cyc}] EV "
                f"(steps {gaps}; darkest set to {DARKEST_EV:+g}), confidence "
                f"{self.confidence:.2f}, uncertainty {self.spread:.3f} EV ({len(self.steps)} "
                f"frame pairs)")


def tone_quantiles(frames: Iterable[np.ndarray | torch.Tensor]) -> np.ndarray:
    """Per-channel quantiles of each frame's codes at :data:`_PROBS` (each frame on a pixel
    subsample of at most :data:`MAX_PIXELS`; frames are read one at a time).

    Shape:
        frames: each (H, W, 3) codes in [0, 1] -> (T, 3, len(_PROBS)).
    """
    out = []
    for frame in frames:
        arr = np.asarray(frame, dtype=np.float32)
        if arr.ndim != 3 or arr.shape[-1] != 3:
            raise ValueError(f"a frame must be (H, W, 3), got {arr.shape}")
        stride = max(int(np.ceil(np.sqrt(arr.shape[0] * arr.shape[1] / MAX_PIXELS))), 1)
        sub = arr[::stride, ::stride].reshape(-1, 3)
        out.append(np.quantile(sub, _PROBS, axis=0).T)
    return np.stack(out) if out else np.zeros((0, 3, len(_PROBS)))


def _well_exposed(q: np.ndarray) -> np.ndarray:
    return (q >= LOW_CODE) & (q <= HIGH_CODE)


def pair_steps(quantiles: np.ndarray, response: Response | str = "srgb", k: int | None = None
               ) -> tuple[dict[int, float], list[int]]:
    """EV step from frame i to i+1, from the frames' tone quantiles.

    Args:
        quantiles: from :func:`tone_quantiles`, (T, 3, P).
        response: the camera response that linearises the codes.
        k: a cycle length to assume: the content's own change from frame i to i+1 at each
            rank is then taken as 1/k of the change between frame i and the frame of the same
            exposure k later (or k earlier at the end of the clip), and removed. None: no
            correction.

    Returns:
        (steps {i: EV(i+1) - EV(i)} for pairs with at least :data:`MIN_QUANTILES` ranks well
        exposed in both frames (and the correcting frame), the indices i of pairs with too
        few ranks well exposed in both frames).
    """
    response = get_response(response)
    q = np.asarray(quantiles, dtype=np.float64)
    logs = np.log2(np.maximum(linearize(torch.from_numpy(q), response).numpy(), _TINY))
    good = _well_exposed(q)
    steps: dict[int, float] = {}
    weak: list[int] = []
    t = len(q)
    for i in range(t - 1):
        ok = good[i] & good[i + 1]
        if ok.sum() < MIN_QUANTILES:
            weak.append(i)
            continue
        d = logs[i + 1] - logs[i]
        if k is not None:
            j = i + k if i + k < t else i - k
            if j < 0:
                continue
            ok = ok & good[j]
            d = d - (logs[j] - logs[i]) / (j - i)
        if ok.sum() >= MIN_QUANTILES:
            steps[i] = float(np.median(d[ok]))
    return steps, weak


def _fit(steps: dict[int, float], k: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Cycle EVs (first = 0) for cycle length k.

    Every run of k consecutive steps (one whole cycle) is made to close (its mean removed,
    which cancels a slow drift of the scene's brightness), and each cycle position takes the
    median over the runs; where no run is complete, the median step of each position, the
    one unseen step closing the cycle. Fewer than :data:`MIN_RUNS` runs count as none; a
    position seen once has an infinite standard error.

    Returns:
        (EVs (k,), each run's (or step's) deviation from the fit, the largest standard error
        of a position's step in EV).
    """
    runs = [np.array([steps[i + j] for j in range(k)]) for i in sorted(steps)
            if all(i + j in steps for j in range(k))]
    if len(runs) >= MIN_RUNS:
        starts = [i for i in sorted(steps) if all(i + j in steps for j in range(k))]
        # each run's closed steps, rolled so that column j is cycle position j
        cols = np.stack([np.roll(r - r.mean(), i % k) for r, i in zip(runs, starts)])
        med = np.median(cols, axis=0)
        med -= med.mean()
        dev = (cols - med).ravel()
        n = max(len(runs) / k, 1.0)  # overlapping runs share steps: about n independent
        se = float(_MAD_TO_SIGMA * np.median(np.abs(cols - med), axis=0).max() / np.sqrt(n))
    else:
        idx = sorted(steps)
        d = np.array([steps[i] for i in idx])
        pos = np.array([i % k for i in idx])
        med = np.array([np.median(d[pos == j]) if (pos == j).any() else np.nan
                        for j in range(k)])
        med[np.isnan(med)] = -np.nansum(med)
        dev = d - med[pos]
        counts = [int((pos == j).sum()) for j in set(pos.tolist())]
        se = float("inf") if min(counts) < 2 else float(max(
            _MAD_TO_SIGMA * np.median(np.abs(dev[pos == j])) / np.sqrt((pos == j).sum())
            for j in set(pos.tolist())))
    e = np.concatenate([[0.0], np.cumsum(med[:-1])])
    return e, dev, se


def _cycle_step(cycle: Sequence[float], i: int) -> float:
    """The step from frame i to i+1 in a cycle starting at frame 0."""
    k = len(cycle)
    return cycle[(i + 1) % k] - cycle[i % k]


def estimate_cycle(quantiles: np.ndarray, response: Response | str = "srgb",
                   source: str | Path = "frames") -> tuple[list[float], float, float]:
    """The cycle (EVs from the first frame, darkest = DARKEST_EV) that explains the steps
    between consecutive frames.

    Args:
        quantiles: the frames' :func:`tone_quantiles`.
        response: the camera response.
        source: named in errors.

    Returns:
        (cycle, confidence: the fraction of steps within STEP_TOLERANCE of the cycle's,
        uncertainty in EV (see :func:`_fit`)).

    Raises:
        InputError: naming the frames, where the evidence is weak or fits no cycle of 2 or 3.
    """
    def pairs(ids: Sequence[int]) -> str:
        shown = ", ".join(f"{i}-{i + 1}" for i in list(ids)[:6])
        return shown + (", ..." if len(ids) > 6 else "")

    count = len(quantiles)
    steps, weak = pair_steps(quantiles, response)
    if len(steps) < MIN_STEPS:
        raise InputError(source, f"--exposures auto: too little evidence: only {len(steps)} of "
                                 f"{count - 1} consecutive frame pairs share enough well-exposed "
                                 f"tones (weak: frames {pairs(weak)}); give --exposures")
    best = None
    for k in (2, 3):
        ksteps, _ = pair_steps(quantiles, response, k)
        if len(ksteps) < MIN_STEPS or len({i % k for i in ksteps}) < k - 1:
            continue  # each of the k steps of a cycle but one (zero sum) must be seen
        e, res, unc = _fit(ksteps, k)
        e = e - e.min() + DARKEST_EV
        explained = float(np.mean(np.abs(res) <= STEP_TOLERANCE))
        distinct = min(abs(a - b) for j, a in enumerate(e) for b in e[j + 1:]) >= MIN_GAP
        if distinct and (best is None or explained > best[1] + 1e-9):
            best = (list(map(float, e)), explained, unc, res)
    if best is None or best[1] < MIN_CONFIDENCE:
        conf = 0.0 if best is None else best[1]
        bad = [] if best is None else [i for i in sorted(steps)
                                       if abs(steps[i] - _cycle_step(best[0], i))
                                       > STEP_TOLERANCE]
        found = ", ".join(f"{steps[i]:+.2f}" for i in sorted(steps)[:6])
        raise InputError(source, f"--exposures auto: the EV steps between frames ({found}, ...) "
                                 f"fit no 2- or 3-exposure cycle (confidence {conf:.2f}"
                                 + (f"; frames {pairs(bad)} disagree" if bad else "")
                                 + "); give --exposures")
    if best[2] > MAX_UNCERTAINTY:
        raise InputError(source, f"--exposures auto: a {len(best[0])}-exposure cycle fits, but "
                                 f"its steps are uncertain by {best[2]:.2f} EV (over "
                                 f"{len(steps)} frame pairs; weak: frames {pairs(weak)}); "
                                 f"give --exposures")
    return best[0], best[1], best[2]


def _ratio(value: object) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return v if np.isfinite(v) and v > 0 else None


def exif_exposures(paths: Sequence[Path]) -> list[float] | None:
    """Relative exposures t * ISO / N² (log2, darkest = DARKEST_EV) from JPEG/TIFF EXIF, or None
    unless every frame has an ExposureTime."""
    from PIL import Image

    rows = []
    for path in paths:
        if path.suffix.lower() not in (".jpg", ".jpeg", ".tif", ".tiff"):
            return None
        try:
            with Image.open(path) as im:
                exif = im.getexif()
                tags = {**dict(exif), **dict(exif.get_ifd(EXIF_IFD))}
        except Exception:  # noqa: BLE001 - unreadable EXIF means no EXIF
            return None
        t = _ratio(tags.get(EXIF_EXPOSURE_TIME))
        if t is None:
            return None
        iso = tags.get(EXIF_ISO)
        iso = iso[0] if isinstance(iso, tuple) and iso else iso
        rows.append((t, _ratio(tags.get(EXIF_FNUMBER)), _ratio(iso)))
    if not rows:
        return None
    use_n = all(r[1] is not None for r in rows)
    use_iso = all(r[2] is not None for r in rows)
    rel = np.array([np.log2(t * (iso if use_iso else 1.0) / ((n * n) if use_n else 1.0))
                    for t, n, iso in rows])
    return [float(v) for v in rel - rel.min() + DARKEST_EV]


def auto_exposures(seq: object, response: Response | str = "srgb",
                   max_frames: int = MAX_FRAMES) -> ExposureEstimate:
    """The exposure of every frame of an :class:`hdrnet.io.LDRSequence` (opened with any
    placeholder exposures): from EXIF where every frame has it, else from the frames.

    Raises:
        InputError: naming the input and the frames, where the frames do not show a clear
            2- or 3-exposure cycle.
    """
    n = len(seq)
    if not seq.is_video:
        evs = exif_exposures(seq.paths)
        if evs is not None:
            distinct = sorted(set(evs))
            k = next((k for k in (2, 3) if all(evs[i] == evs[i % k] for i in range(n))), None)
            cycle = evs[:k] if k else distinct
            return ExposureEstimate(evs=evs, cycle=cycle, source="exif", confidence=1.0)
    count = min(n, int(max_frames))
    if count < 3:
        raise InputError(seq.path, f"--exposures auto needs at least 3 frames, got {n}")
    quantiles = tone_quantiles(seq.iter_frames(0, count))
    cycle, conf, spread = estimate_cycle(quantiles, response, seq.path)
    k = len(cycle)
    steps, _ = pair_steps(quantiles, response, k)
    return ExposureEstimate(evs=[cycle[i % k] for i in range(n)], cycle=cycle, source="frames",
                            confidence=conf, steps=steps, spread=spread)


def benchmark(clips: int = 48, frames: int = 16, size: tuple[int, int] = (192, 256),
              first_seed: int = 300) -> dict[str, dict[str, float]]:
    """The frames-only estimate on synthetic clips with known exposures, per motion preset.

    Clip ``first_seed + j`` cycles through :data:`BENCHMARK_CYCLES` and the motion presets
    slow / normal / fast, with a random camera (:func:`hdrnet.data.synthetic.random_camera`:
    sRGB / gamma / sigmoid response, Poisson-Gaussian noise, 8 or 10 bits) given to the estimate.

    Returns:
        {motion: {"found", "refused", "wrong" (cycle length wrong or a gap off by > 0.1 EV),
        "max_gap_error" (EV, over the found ones)}}.
    """
    from hdrnet.data.synthetic import SceneConfig, generate_clip, random_camera, render_exposures

    out: dict[str, dict[str, float]] = {}
    for j in range(clips):
        seed = first_seed + j
        cycle = BENCHMARK_CYCLES[seed % len(BENCHMARK_CYCLES)]
        motion = ("slow", "normal", "fast")[seed % 3]
        row = out.setdefault(motion, {"found": 0, "refused": 0, "wrong": 0,
                                      "max_gap_error": 0.0})
        clip = generate_clip(frames, *size, seed=seed, config=SceneConfig(motion=motion))
        camera = random_camera(torch.Generator().manual_seed(seed))
        evs = torch.tensor([cycle[i % len(cycle)] for i in range(frames)])
        ldr = render_exposures(clip.hdr, evs, camera, torch.Generator().manual_seed(seed))
        try:
            found, _, _ = estimate_cycle(tone_quantiles(f.permute(1, 2, 0).numpy() for f in ldr),
                                         camera.response)
        except InputError:
            row["refused"] += 1
            continue
        true = np.array(cycle) - min(cycle) + DARKEST_EV
        err = float(np.abs(np.array(found) - true).max()) if len(found) == len(cycle) else np.inf
        if err > 0.1:
            row["wrong"] += 1
        else:
            row["found"] += 1
            row["max_gap_error"] = max(row["max_gap_error"], err)
    return out
