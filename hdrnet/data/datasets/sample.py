"""One sample from scene radiance (:func:`make_sample`), paired flips and quarter turns, and the
seeded base of the generated datasets."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from hdrnet.cycle import check_exposures, exposure_cycle, oracle_exposures
from hdrnet.data.synthetic import CameraParams, render_exposures
from hdrnet.photometry import linearize

#: Seed spacing between datasets: a prime above any realistic dataset size.
SEED_STRIDE = 1_000_003


def _check_size(size: int | Sequence[int]) -> tuple[int, int]:
    hw = (int(size), int(size)) if isinstance(size, (int, np.integer)) else tuple(int(s) for s in size)
    if len(hw) != 2 or min(hw) < 8:
        raise ValueError(f"size must be (H, W) with H, W >= 8, got {size}")
    return hw  # type: ignore[return-value]


def flip_rotate(sample: dict[str, Tensor], hflip: bool, vflip: bool, rot90: int) -> dict[str, Tensor]:
    """Apply the same flips, then ``rot90`` quarter turns, to every image, flow and mask.

    Keys starting with ``flow`` are flows (channel dim -3 holds x, y): their vectors are
    transformed with the image. Every other tensor with at least 3 dims whose last two match the
    sample's (H, W) is an image or mask. Others (``ev``, ``has_flow``) pass through. A quarter
    turn (``torch.rot90`` over (H, W), from the row axis towards the column axis) maps a pixel
    (x, y) to (y, W - 1 - x), so a displacement (dx, dy) becomes (dy, -dx).

    Args:
        sample: the sample.
        hflip: mirror left-right (x -> W - 1 - x, flow x negated).
        vflip: mirror top-bottom (y -> H - 1 - y, flow y negated).
        rot90: quarter turns (0-3); odd values swap H and W.

    Returns:
        A new dict.
    """
    hw = None
    for key in ("hdr", "ldr"):
        if key in sample:
            hw = tuple(sample[key].shape[-2:])
            break
    out = {}
    for key, value in sample.items():
        if not isinstance(value, Tensor) or value.ndim < 3 or (hw and tuple(value.shape[-2:]) != hw):
            out[key] = value
            continue
        is_flow = key.startswith("flow")
        if is_flow and value.shape[-3] != 2:
            raise ValueError(f"{key} must have 2 channels at dim -3, got {tuple(value.shape)}")
        if hflip:
            value = value.flip(-1)
            if is_flow:
                value = value * torch.tensor([-1.0, 1.0], dtype=value.dtype)[:, None, None]
        if vflip:
            value = value.flip(-2)
            if is_flow:
                value = value * torch.tensor([1.0, -1.0], dtype=value.dtype)[:, None, None]
        for _ in range(int(rot90) % 4):
            value = torch.rot90(value, 1, dims=(-2, -1))
            if is_flow:
                value = torch.stack([value[..., 1, :, :], -value[..., 0, :, :]], dim=-3)
        out[key] = value.contiguous()
    return out


def _random_flip_rotate(sample: dict[str, Tensor], generator: torch.Generator) -> dict[str, Tensor]:
    """Random paired flips and (for square images) quarter turns."""
    hflip, vflip = (bool(v) for v in torch.randint(0, 2, (2,), generator=generator))
    h, w = sample["ldr"].shape[-2:]
    rot = int(torch.randint(0, 4, (), generator=generator)) if h == w else 0
    return flip_rotate(sample, hflip, vflip, rot)


def make_sample(
    hdr_frames: Tensor,
    evs: Tensor,
    oracle_ev: Tensor,
    camera: CameraParams,
    generator: torch.Generator,
    flows: tuple[Tensor, Tensor, Tensor] | None = None,
) -> dict[str, Tensor]:
    """Assemble one sample from scene radiance: expose, linearise, render the oracle.

    Args:
        hdr_frames: scene radiance of the N frames, EV-0 units.
        evs: each frame's EV.
        oracle_ev: the reference's missing exposures.
        camera: the camera; its gain/white balance are part of the ground truth ``hdr``.
        generator: RNG for the noise.
        flows: ``(flow_ref_to, flow_to_ref, occ_ref_to)``; None fills zeros, ``has_flow`` False.

    Returns:
        The sample (keys in the module docstring).

    Shape:
        - hdr_frames: (N, 3, H, W)
        - evs: (N,)
        - oracle_ev: (K-1,)
        - flows: (N, 2, H, W), (N, 2, H, W), (N, 1, H, W)
    """
    n, _, h, w = hdr_frames.shape
    c = n // 2
    # one call for the frames and the oracle (independent noise: one draw per image)
    ref = hdr_frames[c : c + 1].expand(oracle_ev.numel(), -1, -1, -1)
    both = render_exposures(torch.cat([hdr_frames, ref]), torch.cat([evs, oracle_ev]), camera,
                            generator)
    ldr, oracle_ldr = both[:n], both[n:]
    if flows is None:
        flows = (torch.zeros(n, 2, h, w), torch.zeros(n, 2, h, w), torch.zeros(n, 1, h, w))
        has_flow = False
    else:
        has_flow = True
    response = camera.response
    return {
        "ldr": ldr.float(),
        "lin": linearize(ldr, response).float(),
        "ev": evs.float(),
        "hdr": camera.radiance(hdr_frames[c]).float(),
        "flow_ref_to": flows[0].float(),
        "flow_to_ref": flows[1].float(),
        "occ_ref_to": flows[2].float(),
        "has_flow": torch.tensor(has_flow),
        "oracle_ldr": oracle_ldr.float(),
        "oracle_lin": linearize(oracle_ldr, response).float(),
        "oracle_ev": oracle_ev.float(),
    }


class _SeededDataset(Dataset):
    """Common parts: sample seeds and the exposure pattern."""

    def __init__(self, num_samples: int, exposures: Sequence[float], seed: int) -> None:
        if num_samples < 0:
            raise ValueError(f"num_samples must be >= 0, got {num_samples}")
        if seed < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        self.num_samples = int(num_samples)
        self.exposures = check_exposures(exposures)
        self.seed = int(seed)
        #: the reference's phase in the cycle for every sample; None cycles it with the index
        self.phase: int | None = None

    @property
    def num_exposures(self) -> int:
        return len(self.exposures)

    def sample_seed(self, index: int) -> int:
        """The seed of sample ``index``: ``seed * SEED_STRIDE + index``."""
        return self.seed * SEED_STRIDE + int(index)

    def __len__(self) -> int:
        return self.num_samples

    def _check_index(self, index: int) -> int:
        if not -self.num_samples <= index < self.num_samples:
            raise IndexError(f"sample {index} out of range for {self.num_samples} samples")
        return index % self.num_samples

    def _pattern(self, index: int, generator: torch.Generator, ev_jitter: float,
                 num_frames: int) -> tuple[Tensor, Tensor]:
        """EVs and oracle EVs; the reference's phase cycles with the index so that every phase
        appears equally often (or is ``self.phase`` for every sample)."""
        phase = index % self.num_exposures if self.phase is None else self.phase
        offset = 0.0
        if ev_jitter > 0:
            offset = ev_jitter * (2.0 * float(torch.rand((), generator=generator)) - 1.0)
        evs = exposure_cycle(self.exposures, phase, num_frames, offset)
        return evs, oracle_exposures(self.exposures, phase, offset)
