"""The exposure cycle and its windows, in one place.

A K-exposure clip repeats K EVs frame by frame. The window of reference frame n holds the
N = 2K - 1 frames n - (K - 1) .. n + (K - 1), reference at N // 2; the missing exposure at cycle
distance d (d = 1..K-1, the exposure of frame n - d) is seen by the neighbours at offsets -d and
K - d, which share that exposure.

The rule at a clip's ends: a neighbour outside the clip is replaced by the nearest frame of the
same exposure inside it (offset moved by K towards the clip), so every frame of a clip of at
least K frames gets a window of the right exposures, and the first and last frames are
reconstructed from the side they have. Inference, ``hdrnet predict`` and the evaluation of real
clips use this rule; training samples of synthetic video are rendered whole, so they never
meet an end.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor

__all__ = ["frames_per_sample", "group_offsets", "window_indices", "check_cycle",
           "check_exposures", "exposure_cycle", "oracle_exposures"]


def frames_per_sample(num_exposures: int) -> int:
    """Frames per window, N = 2K - 1: the reference and K - 1 neighbours on each side."""
    if num_exposures < 2:
        raise ValueError(f"need at least two exposures, got {num_exposures}")
    return 2 * num_exposures - 1


def group_offsets(num_exposures: int) -> list[tuple[int, int]]:
    """Offsets (from the reference) of the two neighbours of each missing exposure d=1..K-1."""
    return [(-d, num_exposures - d) for d in range(1, num_exposures)]


def window_indices(n: int, length: int, num_exposures: int) -> list[int]:
    """Frame indices of the window of reference ``n`` in a clip of ``length`` frames, with the
    module's rule at the clip's ends."""
    k = num_exposures
    if length < k:
        raise ValueError(f"a {k}-exposure clip needs at least {k} frames, got {length}")
    out = []
    for off in range(-(k - 1), k):
        i = n + off
        while i < 0:
            i += k
        while i >= length:
            i -= k
        out.append(i)
    return out


def check_cycle(exposures: Sequence[float], num_exposures: int) -> list[float]:
    """The EVs of a clip as floats, or a one-line ValueError: non-finite values, a number of
    distinct exposures other than K, or a frame whose EV differs from the one K frames back."""
    evs = [float(e) for e in exposures]
    if not all(math.isfinite(e) for e in evs):
        raise ValueError("exposures hold non-finite values")
    k = num_exposures
    distinct = sorted(set(evs))
    if len(distinct) != k:
        raise ValueError(f"the model is for {k} exposures but the clip has {len(distinct)} "
                         f"distinct exposures {distinct}")
    for i in range(k, len(evs)):
        if evs[i] != evs[i - k]:
            raise ValueError(f"frame {i}: exposure {evs[i]} breaks the {k}-exposure cycle "
                             f"(frame {i - k} has {evs[i - k]})")
    return evs


def check_exposures(exposures: Sequence[float]) -> tuple[float, ...]:
    """A training cycle's EVs as a tuple: at least two, distinct and finite (ValueError)."""
    values = tuple(float(v) for v in exposures)
    if len(values) < 2 or len(set(values)) != len(values):
        raise ValueError(f"exposures must be at least two distinct EVs, got {list(values)}")
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"exposures must be finite, got {list(values)}")
    return values


def exposure_cycle(
    exposures: Sequence[float], phase: int, num_frames: int, offset: float = 0.0
) -> Tensor:
    """EVs of N frames around a reference that takes ``exposures[phase]``.

    Frame n gets ``exposures[(phase + n - c) % K] + offset`` with c = N // 2.

    Shape:
        - Output: (num_frames,) float32.
    """
    k, c = len(exposures), num_frames // 2
    return torch.tensor(
        [exposures[(phase + n - c) % k] + offset for n in range(num_frames)], dtype=torch.float32
    )


def oracle_exposures(exposures: Sequence[float], phase: int, offset: float = 0.0) -> Tensor:
    """The reference's missing exposures in order of distance d = 1..K-1 along the cycle:
    the exposure of frame c - d.

    Shape:
        - Output: (K-1,) float32.
    """
    k = len(exposures)
    return torch.tensor(
        [exposures[(phase - d) % k] + offset for d in range(1, k)], dtype=torch.float32
    )
