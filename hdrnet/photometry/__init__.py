"""Photometry, in EV-0 units (shared/DESIGN.md): responses, exposure, merge, tone map.

Every function here is a pure, differentiable torch function (quantisation uses a
straight-through estimator). Tensors carry colour at dim -3: ``(..., 3, H, W)``.
An exposure ``ev`` is a float or a tensor of shape ``x.shape[:-3]`` (one EV per image).

Conventions:
    code value   y in [0, 1]  = f(clip(x, 0, 1)) with x the linear exposure
    linear value x            = f^-1(y)
    HDR (EV-0)   H            = x / 2**ev

Modules, one job each:

- :mod:`~hdrnet.photometry.responses`: the response families and tabulated curves.
- :mod:`~hdrnet.photometry.response_spec`: :func:`get_response` (specs such as ``gamma:2.4``)
  and :func:`load_response_table` (table files).
- :mod:`~hdrnet.photometry.exposure`: EVs and exposure times, noise, quantisation,
  :func:`expose`, :func:`linearize`, :func:`ldr_to_hdr`.
- :mod:`~hdrnet.photometry.merge`: :func:`match_exposure`, :func:`hat_weight`,
  :func:`clip_consistency`, :func:`clipped_floor`, :func:`reference_band`, :func:`merge_limits`,
  :func:`well_exposedness`, :func:`merge_exposures`.
- :mod:`~hdrnet.photometry.tonemap`: :func:`normalize_hdr`, :func:`mu_law` and its inverse,
  :func:`tonemapped` (the two together: the metrics' domain).

:mod:`hdrnet.camera` re-exports all of it under its old name.
"""

from hdrnet.photometry.exposure import (
    NoiseModel,
    ev_from_exposure_time,
    ev_tensor,
    expose,
    exposure_time_from_ev,
    ldr_to_hdr,
    linearize,
    match_gains,
    quantize,
)
from hdrnet.photometry.merge import (
    REFERENCE_TOLERANCE,
    clip_consistency,
    clipped_floor,
    hat_weight,
    match_exposure,
    merge_exposures,
    merge_limits,
    reference_band,
    well_exposedness,
)
from hdrnet.photometry.response_spec import get_response, load_response_table
from hdrnet.photometry.responses import (
    CANONICAL,
    GAMMA_LIMITS,
    MIN_TABLE_RISE,
    SIGMOID_N_LIMITS,
    SIGMOID_SIGMA_LIMITS,
    GammaResponse,
    LinearResponse,
    Response,
    SigmoidResponse,
    SRGBResponse,
    TabulatedResponse,
)
from hdrnet.photometry.tonemap import (
    MU,
    mu_law,
    mu_law_inverse,
    normalize_hdr,
    saturation_point,
    tonemapped,
)

__all__ = [
    "Response",
    "LinearResponse",
    "GammaResponse",
    "CANONICAL",
    "SRGBResponse",
    "SigmoidResponse",
    "TabulatedResponse",
    "get_response",
    "load_response_table",
    "NoiseModel",
    "ev_tensor",
    "match_gains",
    "ev_from_exposure_time",
    "exposure_time_from_ev",
    "expose",
    "quantize",
    "linearize",
    "ldr_to_hdr",
    "match_exposure",
    "well_exposedness",
    "hat_weight",
    "clip_consistency",
    "clipped_floor",
    "reference_band",
    "REFERENCE_TOLERANCE",
    "merge_exposures",
    "merge_limits",
    "saturation_point",
    "normalize_hdr",
    "mu_law",
    "mu_law_inverse",
    "tonemapped",
    "MU",
    "GAMMA_LIMITS",
    "SIGMOID_N_LIMITS",
    "SIGMOID_SIGMA_LIMITS",
    "MIN_TABLE_RISE",
]

