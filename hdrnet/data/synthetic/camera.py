"""The re-exposing camera of training-data synthesis: :class:`CameraParams`, a random camera
and :func:`render_exposures`."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import torch
from torch import Tensor

from hdrnet.data.synthetic.rng import _Rng
from hdrnet.photometry import (
    GammaResponse,
    NoiseModel,
    Response,
    SigmoidResponse,
    SRGBResponse,
    expose,
)

#: Gamma range of random gamma responses.
GAMMA_RANGE = (1.8, 2.6)
#: Sigmoid response parameter ranges (Chen et al. ICCV 2021; HDRFlow CVPR 2024).
SIGMOID_N_RANGE = (0.7, 1.0)
SIGMOID_SIGMA_RANGE = (0.5, 0.7)
#: Shot-noise coefficient range, 1 / (electrons at full well): ~330 to 10,000 e- (log-uniform).
SHOT_NOISE_RANGE = (1e-4, 3e-3)
#: Read-noise standard deviation range relative to full well (log-uniform).
READ_NOISE_RANGE = (3e-4, 4e-3)
#: Probability of an 8-bit camera; the others quantise to 10 bits.
EIGHT_BIT_PROBABILITY = 0.85
#: Global gain jitter (stops, uniform +-).
GAIN_JITTER_STOPS = 0.25
#: Red/blue white-balance jitter (stops, uniform +-), green fixed.
WHITE_BALANCE_JITTER_STOPS = 0.15


@dataclass
class CameraParams:
    """A camera that re-exposes HDR radiance.

    Attributes:
        response: camera response f.
        noise: sensor noise on the linear exposure; None = noiseless.
        bits: quantisation depth; None keeps continuous codes.
        gain: global gain on the scene radiance (a shift of the exposure scale).
        white_balance: per-channel (R, G, B) gain on the scene radiance.
    """

    response: Response = field(default_factory=SRGBResponse)
    noise: NoiseModel | None = field(default_factory=NoiseModel)
    bits: int | None = 8
    gain: float = 1.0
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def radiance(self, hdr: Tensor) -> Tensor:
        """Scene radiance as this camera records it (gain and white balance applied).

        This is the ground truth that matches the camera's exposures: ``f^-1(y) / 2^EV``.

        Shape:
            - hdr: (..., 3, H, W)
            - Output: (..., 3, H, W)
        """
        wb = torch.tensor(self.white_balance, dtype=hdr.dtype, device=hdr.device)
        return hdr * (self.gain * wb)[:, None, None]


def check_noise_scale(noise_scale: float | Sequence[float]) -> float | tuple[float, float]:
    """``noise_scale`` checked: a factor on the random cameras' shot and read noise levels
    (:func:`random_camera`), finite and >= 0, or a ``(lo, hi)`` range with 0 < lo <= hi from
    which each sample draws its factor (:func:`draw_noise_scale`)."""
    if isinstance(noise_scale, (int, float)) and not isinstance(noise_scale, bool):
        if math.isfinite(noise_scale) and noise_scale >= 0:
            return float(noise_scale)
    elif isinstance(noise_scale, (list, tuple)) and len(noise_scale) == 2 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in noise_scale):
        lo, hi = (float(v) for v in noise_scale)
        if 0 < lo <= hi and math.isfinite(hi):
            return lo, hi
    raise ValueError(f"noise_scale must be a finite number >= 0 or a range [lo, hi] with "
                     f"0 < lo <= hi, got {noise_scale!r}")


#: Odd 64-bit constant that spreads sample seeds over the noise-factor stream's seeds (the
#: sample streams are small multiples of the sample seed, so a plain offset would share them).
_NOISE_STREAM_MIX = 0x9E3779B97F4A7C15


def draw_noise_scale(noise_scale: float | tuple[float, float], sample_seed: int) -> float:
    """One sample's noise factor: ``noise_scale`` itself when it is a number; for a
    ``(lo, hi)`` range, log-uniform in it from a stream of its own seeded by ``sample_seed``
    (the sample's scene, camera and noise draws stay as they were)."""
    if not isinstance(noise_scale, tuple):
        return noise_scale
    lo, hi = noise_scale
    seed = (sample_seed * _NOISE_STREAM_MIX + 1) % 2**63
    return _Rng(torch.Generator().manual_seed(seed)).log_uniform(lo, hi)


def random_camera(generator: torch.Generator, noise_scale: float = 1.0) -> CameraParams:
    """A random camera for training-data synthesis.

    The response is, with equal odds, sRGB, a gamma curve (γ ~ U(1.8, 2.6)) or the sigmoid family
    (n ~ U(0.7, 1), σ ~ U(0.5, 0.7)); noise is Poisson-Gaussian with log-uniform shot and read
    levels; 8 bits with probability 0.85, else 10; small gain and white-balance jitter.

    Args:
        generator: torch RNG.
        noise_scale: a factor on the drawn shot and read noise levels (the same draws, so a
            camera differs only in its noise; 0: noiseless).
    """
    noise_scale = check_noise_scale(noise_scale)
    if isinstance(noise_scale, tuple):
        raise ValueError(f"random_camera takes one noise factor, got the range {noise_scale}; "
                         f"draw a sample's factor with draw_noise_scale")
    rng = _Rng(generator)
    kind = rng.randint(0, 2)
    if kind == 0:
        response: Response = SRGBResponse()
    elif kind == 1:
        response = GammaResponse(rng.uniform(*GAMMA_RANGE))
    else:
        response = SigmoidResponse(rng.uniform(*SIGMOID_N_RANGE), rng.uniform(*SIGMOID_SIGMA_RANGE))
    noise = NoiseModel(shot=noise_scale * rng.log_uniform(*SHOT_NOISE_RANGE),
                       read=noise_scale * rng.log_uniform(*READ_NOISE_RANGE))
    bits = 8 if rng.uniform() < EIGHT_BIT_PROBABILITY else 10
    gain = 2.0 ** rng.uniform(-GAIN_JITTER_STOPS, GAIN_JITTER_STOPS)
    wb = (
        2.0 ** rng.uniform(-WHITE_BALANCE_JITTER_STOPS, WHITE_BALANCE_JITTER_STOPS),
        1.0,
        2.0 ** rng.uniform(-WHITE_BALANCE_JITTER_STOPS, WHITE_BALANCE_JITTER_STOPS),
    )
    return CameraParams(response=response, noise=noise, bits=bits, gain=gain, white_balance=wb)


def render_exposures(
    hdr: Tensor,
    evs: Tensor,
    camera: CameraParams,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Render LDR frames of HDR frames at the given exposures (via :func:`hdrnet.photometry.expose`).

    Args:
        hdr: scene radiance in EV-0 units; the camera's gain/white balance are applied first.
        evs: one EV per frame.
        camera: response, noise, bit depth.
        generator: RNG for the noise.

    Returns:
        Code values in [0, 1].

    Shape:
        - hdr: (N, 3, H, W)
        - evs: (N,)
        - Output: (N, 3, H, W)
    """
    if hdr.ndim != 4 or hdr.shape[1] != 3:
        raise ValueError(f"hdr must be (N, 3, H, W), got {tuple(hdr.shape)}")
    evs = torch.as_tensor(evs, dtype=hdr.dtype)
    if evs.shape != hdr.shape[:1]:
        raise ValueError(f"evs must be ({hdr.shape[0]},), got {tuple(evs.shape)}")
    return expose(
        camera.radiance(hdr), evs, camera.response, camera.noise, camera.bits, generator
    )
