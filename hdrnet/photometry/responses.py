"""Camera responses f: linear exposure in [0, 1] -> code value in [0, 1], with inverses
(parametric families and tabulated curves)."""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import Tensor

_EPS = 1e-6
#: accepted γ of GammaResponse: γ = 10 already takes code 0.5 to linear 0.001 and γ = 0.1 takes
#: it to 0.93; beyond these nearly every code linearises to 0 or 1 (``gamma:1e-300`` made
#: every pixel 1) and the reconstruction loses the image
GAMMA_LIMITS = (0.1, 10.0)
#: accepted n and σ of SigmoidResponse: the training family is n in 0.7-1.0, σ in 0.5-0.7;
#: these bounds allow an order of magnitude (n) and two (σ) either way
SIGMOID_N_LIMITS = (0.1, 10.0)
SIGMOID_SIGMA_LIMITS = (0.01, 100.0)
#: least rise of a tabulated response's code values from first to last sample: a curve that
#: covers less than half the code range is a wrong column or codes scaled twice (a constant
#: table would linearise every code to one value)
MIN_TABLE_RISE = 0.5
#: slack on the [0, 1] range of table values (text round-off)
_TABLE_SLACK = 1e-6


def _within(name: str, value: float, limits: tuple[float, float]) -> float:
    value = float(value)
    if not (math.isfinite(value) and limits[0] <= value <= limits[1]):
        raise ValueError(f"{name} must be a number from {limits[0]:g} to {limits[1]:g}, "
                         f"got {value:g}")
    return value


class Response:
    """A camera response f: linear exposure in [0, 1] -> code value in [0, 1], with inverse."""

    name = "response"

    def forward(self, x: Tensor) -> Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def inverse(self, y: Tensor) -> Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def __call__(self, x: Tensor) -> Tensor:
        return self.forward(x)

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class LinearResponse(Response):
    """y = x."""

    name = "linear"

    def forward(self, x: Tensor) -> Tensor:
        return x.clamp(0.0, 1.0)

    def inverse(self, y: Tensor) -> Tensor:
        return y.clamp(0.0, 1.0)


def _power(x: Tensor, exponent: float) -> Tensor:
    """x ** exponent for x > 0 as exp(exponent * log x): about 3x faster than ``pow`` on this
    project's CPUs (a 1080p plane: 58 vs 166 ms, one thread), within 1.6e-6 relative of the
    exact value (``pow``: 6e-7); the camera curves run it on every full-resolution frame.
    Callers keep x > 0 (a zero is clamped to the dtype's smallest normal first, whose power
    underflows to 0 with a zero gradient)."""
    return torch.exp(torch.log(x) * exponent)


def _power_fresh(x: Tensor, exponent: float, ceiling: float | None = None) -> Tensor:
    """:func:`_power` of a tensor the caller has just made (e.g. by a clamp) and does not keep,
    then clamped at ``ceiling`` if given: in place where autograd needs none of it
    (inference), which saves an allocation and a pass over fresh memory per step; the same
    values either way."""
    if torch.is_grad_enabled() and x.requires_grad:
        y = _power(x, exponent)
        return y if ceiling is None else y.clamp_max(ceiling)
    y = x.log_().mul_(exponent).exp_()
    return y if ceiling is None else y.clamp_max_(ceiling)


class GammaResponse(Response):
    """y = x^(1/γ); γ = 2.2 unless set."""

    name = "gamma"

    def __init__(self, gamma: float = 2.2) -> None:
        self.gamma = _within("gamma", gamma, GAMMA_LIMITS)

    def forward(self, x: Tensor) -> Tensor:
        # the small offset keeps the gradient finite at 0
        # exp() > 0, so only the ceiling needs clamping after the power
        return _power_fresh(x.clamp(0.0, 1.0).add_(_EPS), 1.0 / self.gamma, ceiling=1.0)

    def inverse(self, y: Tensor) -> Tensor:
        return _power_fresh(y.clamp(torch.finfo(y.dtype).tiny, 1.0), self.gamma)

    def __repr__(self) -> str:
        return f"GammaResponse(gamma={self.gamma})"


class SRGBResponse(Response):
    """The sRGB transfer curve (IEC 61966-2-1)."""

    name = "srgb"

    def forward(self, x: Tensor) -> Tensor:
        x = x.clamp(0.0, 1.0)
        lo = 12.92 * x
        hi = 1.055 * _power(x.clamp_min(0.0031308), 1.0 / 2.4) - 0.055
        return torch.where(x <= 0.0031308, lo, hi)

    def inverse(self, y: Tensor) -> Tensor:
        y = y.clamp(0.0, 1.0)
        lo = y / 12.92
        hi = _power((y.clamp_min(0.04045) + 0.055) / 1.055, 2.4)
        return torch.where(y <= 0.04045, lo, hi)


class SigmoidResponse(Response):
    """The sigmoid family used to augment HDR video training data.

    f(x) = (1 + σ) x^n / (x^n + σ), with n ~ U(0.7, 1.0), σ ~ U(0.5, 0.7) as sampled by
    Chen et al. (ICCV 2021) and HDRFlow (CVPR 2024). f(0) = 0, f(1) = 1, monotone.
    """

    name = "sigmoid"

    def __init__(self, n: float = 0.9, sigma: float = 0.6) -> None:
        self.n = _within("sigmoid n", n, SIGMOID_N_LIMITS)
        self.sigma = _within("sigmoid sigma", sigma, SIGMOID_SIGMA_LIMITS)

    def forward(self, x: Tensor) -> Tensor:
        xn = x.clamp(0.0, 1.0).add(_EPS).pow(self.n)
        return ((1.0 + self.sigma) * xn / (xn + self.sigma)).clamp(0.0, 1.0)

    def inverse(self, y: Tensor) -> Tensor:
        # y (x^n + σ) = (1 + σ) x^n  ->  x^n = σ y / (1 + σ - y)
        y = y.clamp(0.0, 1.0)
        xn = self.sigma * y / (1.0 + self.sigma - y)
        return xn.clamp_min(0.0).pow(1.0 / self.n).clamp(0.0, 1.0)

    def __repr__(self) -> str:
        return f"SigmoidResponse(n={self.n}, sigma={self.sigma})"


class TabulatedResponse(Response):
    """A monotone response given as samples (x_i, y_i), linearly interpolated both ways.

    Args:
        x: increasing linear exposures, shape (K,), from 0 to 1.
        y: increasing code values, shape (K,), from 0 to 1.
    """

    name = "table"

    def __init__(self, x: Sequence[float] | Tensor, y: Sequence[float] | Tensor) -> None:
        xs = torch.as_tensor(x, dtype=torch.float64).flatten()
        ys = torch.as_tensor(y, dtype=torch.float64).flatten()
        if xs.numel() != ys.numel() or xs.numel() < 2:
            raise ValueError("a tabulated response needs at least two (x, y) pairs of equal length")
        if not (torch.isfinite(xs).all() and torch.isfinite(ys).all()):
            raise ValueError("a tabulated response holds non-finite values")
        if (xs.diff() <= 0).any() or (ys.diff() < 0).any():
            raise ValueError("a tabulated response must be increasing in x and non-decreasing in y")
        for name, v in (("x", xs), ("y", ys)):
            if v.min() < -_TABLE_SLACK or v.max() > 1.0 + _TABLE_SLACK:
                raise ValueError(f"tabulated response {name} values span [{float(v.min()):g}, "
                                 f"{float(v.max()):g}], outside [0, 1] (divide 8-bit codes "
                                 "by 255)")
        if float(ys[-1] - ys[0]) < MIN_TABLE_RISE:
            raise ValueError(f"tabulated response rises only from {float(ys[0]):g} to "
                             f"{float(ys[-1]):g}; a camera curve covers the code range "
                             f"(at least {MIN_TABLE_RISE:g} of it)")
        self.x = xs
        self.y = ys

    @staticmethod
    def _interp(v: Tensor, xp: Tensor, fp: Tensor) -> Tensor:
        xp = xp.to(v.device, v.dtype)
        fp = fp.to(v.device, v.dtype)
        v = v.clamp(xp[0], xp[-1])
        idx = torch.searchsorted(xp, v.detach().contiguous(), right=True).clamp(1, xp.numel() - 1)
        x0, x1 = xp[idx - 1], xp[idx]
        f0, f1 = fp[idx - 1], fp[idx]
        t = (v - x0) / (x1 - x0).clamp_min(1e-12)
        return f0 + t * (f1 - f0)

    def forward(self, x: Tensor) -> Tensor:
        return self._interp(x.clamp(0.0, 1.0), self.x, self.y)

    def inverse(self, y: Tensor) -> Tensor:
        # flat stretches in y make the inverse ambiguous; nudging keeps xp strictly increasing
        ys = self.y + torch.arange(self.y.numel(), dtype=self.y.dtype) * 1e-12
        return self._interp(y.clamp(0.0, 1.0), ys, self.x)

    def __repr__(self) -> str:
        return f"TabulatedResponse({self.x.numel()} samples)"


#: the fixed curve of the network's canonical codes: its heads, flow inputs and masks see
#: linear values through it (also ``hdrnet.models.network.CANONICAL``)
CANONICAL = GammaResponse(2.2)
