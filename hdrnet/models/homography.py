"""Homography algebra for the global motion hypothesis (:mod:`hdrnet.models.global_motion`):
the flow field of a homography, its inverse, its form in a crop's or the flow grid's pixels, its
largest displacement over a box, motions continued at constant velocity, and a motion's powers
(the motion a fraction of the way). Matrices run in float64 outside autocast; pixel coordinates
in at least float32."""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["motion_field", "inverse_homography", "shift_homography", "largest_displacement",
           "constant_velocity", "homography_power"]

#: :func:`homography_power`: Denman-Beavers iterations per square root (quadratic convergence:
#: exact to float64 after about six for the motions of nearby frames), square roots before the
#: logarithm's series (a shift of the frame's half-extent comes to 1/16 of it) and its terms
SQRT_ITERATIONS = 12
POWER_HALVINGS = 4
LOG_TERMS = 12


def _at_least_float32(dtype: torch.dtype) -> torch.dtype:
    """Pixel coordinates need float32: a half-precision 1919 is off by a pixel."""
    return torch.promote_types(dtype, torch.float32)


def motion_field(hom: Tensor, size: tuple[int, int]) -> Tensor:
    """The flow (B, 2, H, W) of homographies (B, 3, 3) over a frame of ``size``: numerators
    and denominator each an outer sum of a row and a column (at least float32)."""
    h, w = size
    hom = hom.to(_at_least_float32(hom.dtype))
    xs = torch.arange(w, dtype=hom.dtype, device=hom.device)
    ys = torch.arange(h, dtype=hom.dtype, device=hom.device)
    rows = hom[..., 0, None] * xs  # [B, 3, W]
    cols = hom[..., 1, None] * ys + hom[..., 2, None]  # [B, 3, H]
    mapped = rows[..., None, :] + cols[..., :, None]  # [B, 3, H, W]
    return torch.stack([mapped[:, 0] / mapped[:, 2] - xs, mapped[:, 1] / mapped[:, 2] - ys[:, None]],
                       1)


def _matrix_op(fn, *mats: Tensor) -> Tensor:
    """``fn`` of 3x3 matrices in float64 outside autocast, back in at least float32."""
    with torch.autocast(mats[0].device.type, enabled=False):
        out = fn(*(m.double() for m in mats))
    return (out / out[..., 2:, 2:]).to(_at_least_float32(mats[0].dtype))


def inverse_homography(hom: Tensor) -> Tensor:
    """Homographies (..., 3, 3) whose field is the backward flow of ``hom``'s: at q, the p - q
    with H [p, 1] ~ [q, 1]."""
    return _matrix_op(torch.linalg.inv, hom)


def shift_homography(hom: Tensor, x0: int, y0: int) -> Tensor:
    """Homographies (..., 3, 3) in the coordinates of a crop whose origin is (x0, y0)."""
    def shifted(m: Tensor) -> Tensor:
        to_frame = torch.eye(3, dtype=m.dtype, device=m.device)
        to_frame[0, 2], to_frame[1, 2] = float(x0), float(y0)
        to_crop = torch.eye(3, dtype=m.dtype, device=m.device)
        to_crop[0, 2], to_crop[1, 2] = -float(x0), -float(y0)
        return to_crop @ m @ to_frame
    return _matrix_op(shifted, hom)


def largest_displacement(hom: Tensor, box: tuple[int, int, int, int]) -> float:
    """The largest flow component of homographies (..., 3, 3) over the pixels of ``box``
    (y0, y1, x0, x1), from a 5x5 lattice over it (the fits are mild: no fold in the frame)."""
    y0, y1, x0, x1 = box
    m = hom.to(_at_least_float32(hom.dtype)).reshape(-1, 3, 3)
    ys = torch.linspace(y0, y1 - 1, 5, dtype=m.dtype, device=m.device)
    xs = torch.linspace(x0, x1 - 1, 5, dtype=m.dtype, device=m.device)
    yy, xx = torch.meshgrid(ys, xs, indexing="ij")
    p = torch.stack([xx.flatten(), yy.flatten(), torch.ones_like(xx).flatten()])  # [3, 25]
    q = (m[..., None] * p[None, None]).sum(2)  # [B', 3, 25], elementwise (no matmul)
    flow = torch.stack([q[:, 0] / q[:, 2] - p[0], q[:, 1] / q[:, 2] - p[1]])
    return float(flow.abs().amax())


def _grid_to_frame(grid: int, device: torch.device) -> Tensor:
    """(3, 3) float64: a flow-grid pixel x is the frame's grid * x + (grid - 1) / 2."""
    return torch.tensor([[grid, 0.0, (grid - 1) / 2], [0.0, grid, (grid - 1) / 2],
                         [0.0, 0.0, 1.0]], dtype=torch.float64, device=device)


def _on_grid(hom: Tensor, grid: int, inverse: bool = False) -> Tensor:
    """Homographies (..., 3, 3) of the frame's pixels in the flow grid's pixels (``inverse``:
    of the grid's in the frame's)."""
    to_frame = _grid_to_frame(grid, hom.device)
    if inverse:
        return _matrix_op(lambda m: to_frame @ m @ torch.linalg.inv(to_frame), hom)
    return _matrix_op(lambda m: torch.linalg.inv(to_frame) @ m @ to_frame, hom)


def constant_velocity(homs: list[Tensor], offsets: list[int], i: int) -> list[Tensor]:
    """The motions (B, 3, 3) that the frames adjacent to the reference predict for frame
    ``i``, ``offsets[i]`` = d frames away, if the camera keeps its velocity: H_s^|d| from the
    adjacent frame on the same side (s = sign d) and H_-s^-|d| from the one on the other. A
    camera turning at a constant rate moves the image by exactly these (the rotations
    compose); ``homs`` and ``offsets`` as for :func:`~hdrnet.models.global_motion.fit_motions`."""
    d = offsets[i]
    step = 1 if d > 0 else -1
    out = []
    for j, off in enumerate(offsets):
        if off == step:
            out.append(_matrix_op(lambda m: torch.linalg.matrix_power(m, abs(d)), homs[j]))
        elif off == -step:
            out.append(_matrix_op(lambda m: torch.linalg.matrix_power(torch.linalg.inv(m), abs(d)),
                                  homs[j]))
    return out


def homography_power(hom: Tensor, p: float, size: tuple[int, int]) -> Tensor:
    """H^p (..., 3, 3) for homographies of a frame of ``size`` (H, W): the motion a fraction
    ``p`` of the way, for a camera that keeps its velocity (a turn K R(t) K^-1 goes to
    K R(p t) K^-1, a shift to p times the shift). exp(p log H), the logarithm from
    :data:`POWER_HALVINGS` square roots (Denman-Beavers iterations) and a series, in
    coordinates centred on the frame and scaled by its half-extent, on H scaled to unit
    determinant. Defined where H has no eigenvalue on the closed negative real axis, as the
    mild motions between nearby frames do not."""
    h, w = size

    def power(m: Tensor) -> Tensor:
        s = max(h, w) / 2
        to_unit = m.new_tensor([[1 / s, 0.0, -(w - 1) / 2 / s], [0.0, 1 / s, -(h - 1) / 2 / s],
                                [0.0, 0.0, 1.0]])
        y = to_unit @ m @ torch.linalg.inv(to_unit)
        y = y / torch.linalg.det(y).abs().pow(1.0 / 3.0)[..., None, None]
        eye = torch.eye(3, dtype=m.dtype, device=m.device)
        for _ in range(POWER_HALVINGS):
            z = eye.expand_as(y)
            for _ in range(SQRT_ITERATIONS):
                y, z = 0.5 * (y + torch.linalg.inv(z)), 0.5 * (z + torch.linalg.inv(y))
        x = y - eye  # small now: log(I + x) as its series
        log, term = torch.zeros_like(x), eye.expand_as(x)
        for k in range(1, LOG_TERMS + 1):
            term = term @ x
            log = log + ((-1) ** (k + 1) / k) * term
        out = torch.linalg.matrix_exp((p * 2 ** POWER_HALVINGS) * log)
        return torch.linalg.inv(to_unit) @ out @ to_unit
    return _matrix_op(power, hom)
